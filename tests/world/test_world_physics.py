"""The World: determinism, spawning, command checks, motion limits, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from schemas.codec import encode
from schemas.robot import Motion
from schemas.scenario import Circle, Rect, WorldSpec
from schemas.world import BodyRequest, FaultInjection
from world_server import BodyRejected, World
from world_server.physics import BATTERY_DRAIN_PER_M, UNDRIVEN_DECEL

SPEC = WorldSpec(width=20, height=12, obstacles=(Rect(x=5, y=6, w=2, h=3), Circle(x=14, y=4, r=1.2)))


def scripted_run(seed: int, steps: int = 120, robots: int = 6) -> tuple[list[bytes], list[bytes]]:
    """Snapshots and sensings (bytes) of a run driven by a fixed command sequence."""
    w = World(SPEC, seed)
    for i in range(robots):
        w.add_robot(BodyRequest(robot=f"r{i}"))
    cmd_rng = np.random.default_rng(99)  # the same commands whatever the world seed
    w.apply_fault(FaultInjection(robot="r1", fault="sensor", value=0.3))
    snaps, senses = [], []
    for k in range(steps):
        if k % 3 == 0:
            for rid in w.robot_ids:
                w.set_command(rid, *cmd_rng.uniform(-1.5, 1.5, 2))
            senses += [encode(s) for s in w.sense()]
        w.step()
        if k % 10 == 0:
            snaps.append(encode(w.snapshot()))
    return snaps, senses


def body(w: World, rid: str):
    return next(b for b in w.snapshot().bodies if b.id == rid)


def open_world(**kw) -> World:
    """A single robot in an empty 100 m arena, far from every wall."""
    w = World(WorldSpec(width=100, height=100, spawn_area=(49, 49, 51, 51)), 0)
    w.add_robot(BodyRequest(robot="a", **kw))
    return w


def steps_to_roll_to_a_stop(w: World, speed: float) -> int:
    return math.ceil(speed / UNDRIVEN_DECEL / w.dt) + 1


def test_same_seed_and_commands_give_byte_identical_runs() -> None:
    assert scripted_run(3) == scripted_run(3)


def test_different_seeds_spawn_differently() -> None:
    a, b = World(SPEC, 1), World(SPEC, 2)
    pa = [a.add_robot(BodyRequest(robot=f"r{i}")) for i in range(5)]
    pb = [b.add_robot(BodyRequest(robot=f"r{i}")) for i in range(5)]
    assert all(p != q for p, q in zip(pa, pb))


def test_spawn_is_free_inside_the_spawn_area_and_idempotent() -> None:
    spec = SPEC.model_copy(update={"spawn_area": (2.0, 2.0, 10.0, 10.0)})
    w = World(spec, 4)
    pos = [w.add_robot(BodyRequest(robot=f"r{i}", motion=Motion(radius=0.4))) for i in range(25)]
    for i, (x, y) in enumerate(pos):
        assert 2.4 <= x <= 9.6 and 2.4 <= y <= 9.6
        assert not (4.0 - 0.4 < x < 6.0 + 0.4 and 4.5 - 0.4 < y < 7.5 + 0.4)  # clear of the rect
        for j in range(i):
            assert math.dist(pos[i], pos[j]) >= 0.8
    assert w.add_robot(BodyRequest(robot="r3")) == pos[3]
    assert len(w.robot_ids) == 25


def test_body_requests_that_cannot_be_honoured_are_rejected() -> None:
    w = World(SPEC.model_copy(update={"spawn_area": (0.0, 0.0, 0.5, 0.5)}), 0)
    with pytest.raises(BodyRejected):
        w.add_robot(BodyRequest(robot="big", motion=Motion(radius=1.0)))
    with pytest.raises(BodyRejected):
        World(SPEC, 0).add_robot(BodyRequest(robot="neg", sensing_range=-1.0))
    assert w.robot_ids == []


@pytest.mark.parametrize("vx, vy", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0), (1e6, 0.0),
                                    (2.01, 0.0), (1.5, 1.5)])
def test_bad_commands_are_rejected_counted_and_never_applied(vx: float, vy: float) -> None:
    good, bad = open_world(), open_world()
    for w in (good, bad):
        assert w.set_command("a", 0.5, -0.25) is None
    assert bad.set_command("a", vx, vy) is not None
    assert bad.set_command("ghost", 0.1, 0.1) == "unknown robot"
    for _ in range(90):
        good.step()
        bad.step()
    assert encode(good.snapshot().model_copy(update={"commands_rejected": 2})) == encode(bad.snapshot())
    assert bad.counters.commands_rejected == 2 and bad.counters.commands_applied == 1


def test_a_command_up_to_twice_max_speed_is_accepted_but_speed_is_capped() -> None:
    w = open_world()
    assert w.set_command("a", 1.9, 0.0) is None
    for _ in range(120):
        w.step()
    b = body(w, "a")
    assert b.vx == pytest.approx(1.0) and b.vy == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=12),
       st.floats(0.5, 2.0), st.floats(0.5, 4.0))
def test_speed_and_acceleration_limits_hold(cmds, max_speed: float, max_accel: float) -> None:
    w = open_world(motion=Motion(max_speed=max_speed, max_accel=max_accel))
    prev = (0.0, 0.0)
    for vx, vy in cmds:
        w.set_command("a", vx, vy)
        for _ in range(7):
            w.step()
            b = body(w, "a")
            assert math.hypot(b.vx, b.vy) <= max_speed * (1 + 1e-9)
            assert math.hypot(b.vx - prev[0], b.vy - prev[1]) <= max_accel * w.dt * (1 + 1e-9)
            prev = (b.vx, b.vy)


def test_robot_reaches_commanded_velocity_at_the_accel_limit() -> None:
    w = open_world(motion=Motion(max_speed=1.0, max_accel=2.0))
    w.set_command("a", 0.0, 1.0)
    for _ in range(15):  # 0.25 s at 2 m/s^2: 0.5 m/s
        w.step()
    assert body(w, "a").vy == pytest.approx(0.5)
    for _ in range(30):
        w.step()
    assert body(w, "a").vy == pytest.approx(1.0)


def test_walls_and_obstacles_stop_bodies() -> None:
    w = World(WorldSpec(width=10, height=10, spawn_area=(4, 4, 6, 6)), 0)
    w.add_robot(BodyRequest(robot="a"))
    w.set_command("a", 1.0, 0.0)
    for _ in range(60 * 12):
        w.step()
    b = body(w, "a")
    assert 9.6 < b.x <= 9.72 and abs(b.vx) < 1e-6  # pressed against the wall, within pymunk's slop


def test_actuator_fault_ignores_commands_and_stops_the_body() -> None:
    w = open_world()
    w.set_command("a", 1.0, 0.0)
    for _ in range(60):
        w.step()
    w.apply_fault(FaultInjection(robot="a", fault="actuator"))
    w.set_command("a", -1.0, 0.0)
    w.step()
    assert 0.99 < body(w, "a").vx < 1.0  # undriven: it rolls on, slowing at UNDRIVEN_DECEL
    for _ in range(steps_to_roll_to_a_stop(w, 1.0)):
        w.step()
    b = body(w, "a")
    assert (b.vx, b.vy) == (0.0, 0.0)
    [s] = w.sense()
    assert not s.actuator_ok
    w.apply_fault(FaultInjection(robot="a", fault="actuator", active=False))
    for _ in range(60):
        w.step()
    assert body(w, "a").vx == pytest.approx(-1.0)  # the last accepted command applies again


def test_sensor_fault_adds_seeded_noise_and_flags_it() -> None:
    clean, noisy = open_world(), open_world()
    noisy.apply_fault(FaultInjection(robot="a", fault="sensor", value=0.5))
    [c], [n] = clean.sense(), noisy.sense()
    assert c.sensor_ok and not n.sensor_ok
    assert (n.x, n.y) != (c.x, c.y) and math.dist((n.x, n.y), (c.x, c.y)) < 5.0
    assert all(0.0 <= r <= n.ray_max for r in n.rays)
    again = open_world()
    again.apply_fault(FaultInjection(robot="a", fault="sensor", value=0.5))
    assert again.sense() == [n]  # seeded
    noisy.apply_fault(FaultInjection(robot="a", fault="sensor", active=False))
    [back] = noisy.sense()
    assert back.sensor_ok and (back.x, back.y) == (c.x, c.y)


def test_battery_drains_with_distance_and_stops_the_actuator_at_zero() -> None:
    w = open_world()
    x0 = body(w, "a").x
    w.set_command("a", 1.0, 0.0)
    for _ in range(120):
        w.step()
    travelled = body(w, "a").x - x0
    assert 1.0 - w.battery("a") == pytest.approx(BATTERY_DRAIN_PER_M * travelled, rel=0.05)
    w.apply_fault(FaultInjection(robot="a", fault="battery", value=0.0))
    for _ in range(steps_to_roll_to_a_stop(w, 1.0)):
        w.step()
    [s] = w.sense()
    assert s.battery == 0.0 and not s.actuator_ok and (s.vx, s.vy) == (0.0, 0.0)
    w.apply_fault(FaultInjection(robot="a", fault="battery", active=False))
    assert w.battery("a") == 1.0


def test_radio_fault_empties_neighbours_and_silences_the_robot() -> None:
    w = World(WorldSpec(width=10, height=10), 0)
    for r in ("a", "b", "c"):
        w.add_robot(BodyRequest(robot=r, radio_range=50.0))
    assert all(len(s.neighbours) == 2 for s in w.sense())
    w.apply_fault(FaultInjection(robot="a", fault="radio"))
    by_id = {s.robot: s for s in w.sense()}
    assert not by_id["a"].radio_ok and by_id["a"].neighbours == ()
    assert [n.id for n in by_id["b"].neighbours] == ["c"]


def test_faults_on_unknown_robots_are_refused() -> None:
    assert World(SPEC, 0).apply_fault(FaultInjection(robot="nobody", fault="radio")) == "unknown robot"


def test_a_robot_seen_gone_brakes_and_stays_as_an_obstacle() -> None:
    w = open_world()
    w.set_command("a", 1.0, 0.0)
    for _ in range(60):
        w.step()
    assert w.set_present("a", False)
    assert w.present_robot_ids() == []
    for _ in range(steps_to_roll_to_a_stop(w, 1.0)):
        w.step()
    b = body(w, "a")
    assert (b.vx, b.vy) == (0.0, 0.0)
    w.add_robot(BodyRequest(robot="a"))  # it asks again: present, same body
    assert w.present_robot_ids() == ["a"]


def test_a_working_robot_pushes_a_broken_one_ahead() -> None:
    """An undriven body (its process gone) rolls: a robot driving into it moves it, at most its own speed.
    A broken robot on a lane or a push slot would otherwise stand there for good."""
    w = World(WorldSpec(width=100, height=100), 0)
    w.add_robot(BodyRequest(robot="a", at=(40.0, 50.0)))
    w.add_robot(BodyRequest(robot="dead", at=(41.0, 50.0)))
    assert w.set_present("dead", False)
    for _ in range(int(4.0 / w.dt)):
        w.set_command("a", 0.5, 0.0)
        w.step()
    dead = body(w, "dead")
    assert 41.8 < dead.x < 41.0 + 4 * 0.5 and abs(dead.y - 50.0) < 0.05
    assert body(w, "a").x < dead.x - 0.55  # behind it, in contact (two radii, less pymunk's slop)


def test_a_partition_puts_a_radio_in_a_group_and_healing_takes_it_out() -> None:
    w = open_world()
    assert w.apply_fault(FaultInjection(robot="a", fault="partition")) is None
    assert w.radio_groups == {"a": 1}
    assert w.apply_fault(FaultInjection(robot="a", fault="partition", value=3)) is None
    assert w.radio_groups == {"a": 3}
    for bad in (0.0, 1.5, -2.0, 1e9):
        assert "whole number" in w.apply_fault(FaultInjection(robot="a", fault="partition", value=bad))
    assert w.radio_groups == {"a": 3}
    assert w.apply_fault(FaultInjection(robot="a", fault="partition", active=False)) is None
    assert w.radio_groups == {}
    assert w.apply_fault(FaultInjection(robot="nobody", fault="partition")) == "unknown robot"
