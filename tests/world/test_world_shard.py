"""The sensing shard: any split of a frame's rows gives the bytes of one process sensing them all."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from schemas.scenario import BoxSpec, EvaderSpec
from schemas.world import BodyRequest, FaultInjection
from world_server import World
from world_server.bench import bench_spec
from world_server.frame import sense_rows
from world_server.shard import SensingShard, ShardError
from world_server.wire import encode_sensing


def _busy_world(robots: int, seed: int) -> World:
    """A bench world with an evader, a box and every kind of sensing fault."""
    spec = bench_spec(robots, seed).model_copy(update={
        "evaders": (EvaderSpec(id="e1", x=3.0, y=3.0),),
        "boxes": (BoxSpec(id="b1", x=6.0, y=4.0),)})
    w = World(spec, seed)
    for i in range(robots):
        w.add_robot(BodyRequest(robot=f"r{i:03d}"))
    for rid, fault in (("r001", "sensor"), ("r002", "radio"), ("r003", "actuator"), ("r005", "sensor")):
        w.apply_fault(FaultInjection(robot=rid, fault=fault, active=True))
    rng = np.random.default_rng(seed)
    for rid in w.robot_ids:
        vx, vy = rng.uniform(-1, 1, 2)
        w.set_command(rid, float(vx), float(vy))
    for _ in range(6):
        w.step()
    return w


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 1000), cuts=st.lists(st.floats(0.0, 1.0), max_size=3))
def test_any_split_of_a_frame_encodes_the_bytes_of_one_process(seed: int, cuts: list[float]) -> None:
    one, split = _busy_world(40, seed), _busy_world(40, seed)
    want = one.sense_encoded().payloads
    frame = split.sense_frame()
    n = len(frame.rows)
    bounds = [0, *sorted(int(c * n) for c in cuts), n]
    got = []
    for lo, hi in zip(bounds, bounds[1:]):
        got += encode_sensing(**sense_rows(frame, lo, hi), quoted_ids=frame.quoted_ids).payloads
    assert got == want


@pytest.fixture
def shard():
    s = SensingShard(main_share=0.3)
    try:
        yield s
    finally:
        s.close()
        if s.pid is not None:  # reaped by close; make sure, by pid, even if close failed
            with pytest.raises(ProcessLookupError):
                os.kill(s.pid, 0)


def test_the_shard_process_senses_its_share_with_the_same_bytes(shard: SensingShard) -> None:
    one, other = _busy_world(60, 3), _busy_world(60, 3)
    for tick in range(5):
        want = one.sense_encoded()
        got = shard.sense_encoded(other.sense_frame())
        assert got.payloads == want.payloads and got.robots == want.robots
        assert got.neighbours == want.neighbours
        for _ in range(3):
            one.step()
            other.step()
        if tick == 2:  # a robot joins: the shard learns only the new id
            for w in (one, other):
                w.add_robot(BodyRequest(robot="late"))
    assert shard.ticks == 5 and shard.cpu_s > 0
    assert 0.05 <= shard.main_share <= 0.95


def test_a_subset_of_robots_through_the_shard(shard: SensingShard) -> None:
    one, other = _busy_world(30, 4), _busy_world(30, 4)
    ids = ["r007", "r001", "r020", "r002"]
    assert shard.sense_encoded(other.sense_frame(ids)).payloads == one.sense_encoded(ids).payloads


def test_a_dead_shard_is_an_error_not_a_hang() -> None:
    s = SensingShard()
    try:
        s.wait_ready()
        os.kill(s.pid, 9)
        s._proc.join(10)
        with pytest.raises(ShardError):
            s.sense_encoded(_busy_world(5, 1).sense_frame())
    finally:
        s.close()
