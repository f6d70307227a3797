"""The world's trace: the history a replay draws (rate, velocity, thinning beyond 1000 bodies)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hwrom_net.eventlog import EventLog
from hwrom_net.keys import Keys
from schemas.codec import encode
from schemas.scenario import WorldSpec
from schemas.world import BodyRequest, VelocityCommand
from tests.world.test_world_driver import FakeTransport, feed
from world_server import World
from world_server import server
from world_server.server import WorldDriver

K = Keys("t")


def _run(tmp_path: Path, spec: WorldSpec, robots: int, steps: int, cmd: tuple[float, float] | None = None) -> list[dict]:
    world = World(spec, 0)
    events = EventLog(tmp_path, "world")
    driver = WorldDriver(world, FakeTransport(), K, events)  # type: ignore[arg-type]
    driver.declare()
    for i in range(robots):
        feed(driver, "body", K.body(f"r{i}"), encode(BodyRequest(robot=f"r{i}")))
    if cmd is not None:
        feed(driver, "cmd", K.cmd("r0"), encode(VelocityCommand(robot="r0", vx=cmd[0], vy=cmd[1])))
    for _ in range(steps):
        world.step()
        driver.after_step()
    events.close()
    return [json.loads(x) for x in (tmp_path / "world.events.jsonl").read_text().splitlines()]


def test_the_trace_defaults_to_5_hz_and_carries_velocity(tmp_path: Path) -> None:
    lines = _run(tmp_path, WorldSpec(width=20, height=20), robots=1, steps=120, cmd=(0.5, 0.0))
    traces = [e["data"] for e in lines if e["name"] == "trace"]
    assert len(traces) == 10  # two seconds at 5 Hz
    assert [round(t["t"], 3) for t in traces[:2]] == [0.2, 0.4]
    row = traces[-1]["bodies"][0]
    assert row[:2] == ["r0", "robot"] and len(row) == 6
    assert row[4] == pytest.approx(0.5, abs=0.01) and row[5] == pytest.approx(0.0, abs=0.01)
    assert not [e for e in lines if e["name"] == "trace_thinned"]


def test_beyond_the_full_rate_bodies_every_kth_trace_is_kept_and_said(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(server, "TRACE_FULL_BODIES", 2)  # 5 bodies at most 2 a trace: every 3rd
    lines = _run(tmp_path, WorldSpec(width=20, height=20), robots=5, steps=180)
    traces = [e["data"] for e in lines if e["name"] == "trace"]
    thinned = [e["data"] for e in lines if e["name"] == "trace_thinned"]
    assert thinned[-1] == {"bodies": 5, "every": 3, "hz": pytest.approx(5 / 3, abs=0.001)}
    # 15 traces were due in 3 s; once the fifth robot joined (before the first step) every 3rd is kept
    assert len(traces) == 5 and all(len(t["bodies"]) == 5 for t in traces)
