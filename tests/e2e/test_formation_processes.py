"""Issue 3 end to end: recursive formation and pursuit-evasion with real processes on loopback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.client import SocietyClient
from hwrom.cli.main import app
from hwrom.cli.run import robot_args, robot_ids, world_args, RunOptions
from hwrom.cli.scenario import load
from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, Transport

from ..conftest import wait_until

pytestmark = pytest.mark.processes
runner = CliRunner()

PURSUIT = """
name = "pursuit-small"
society = "e2echase"
seed = 4
timeout_s = 60
robots = 6
idle = "wander"
[profile.capability]
sensing_range = 8.0
[profile.capability.motion]
max_speed = 1.2
max_accel = 3.0
[world]
width = 18.0
height = 12.0
spawn_area = [1.0, 1.0, 5.0, 11.0]
capture_radius = 2.0
capture_count = 3
evaders = [{ id = "ev", x = 14.0, y = 3.0, max_speed = 1.35, flee_range = 4.0 }]
"""

TRANSPORT = """
name = "transport-small"
society = "e2epush"
seed = 2
timeout_s = 120
robots = 3
[world]
width = 16.0
height = 10.0
rays = 16
spawn_area = [1.0, 1.0, 4.0, 9.0]
boxes = [{ id = "chest", x = 7.0, y = 5.0, w = 1.5, h = 1.5, mass = 3.0, friction = 0.1 }]
[norms]
cfp_timeout_s = 0.3
[[tasks]]
id = "move-chest"
kind = "transport"
params = { box = "chest", gx = 12.0, gy = 5.0, pushers = 2 }
"""


def test_sweep_with_20_robots_forms_three_levels_as_org_shows(spawner, router, tmp_path: Path):
    sc = load("sweep")
    opts = RunOptions(runs_dir=tmp_path)
    spawner.spawn("world", *world_args(sc, router.endpoint, tmp_path, opts))
    for rid in robot_ids(sc.robots):
        spawner.spawn(rid, *robot_args(rid, sc, router.endpoint, tmp_path, opts))
    common = ["--society", sc.society, "--connect", router.endpoint]
    with Transport(NetConfig(connect=(router.endpoint,))) as t:
        client = SocietyClient(t, Keys(sc.society), "e2e-sweep")
        assert client.wait_for(lambda: len(client.alive_robots()) == sc.robots and client.world_up(), 90, poll_s=0.5)
        track = client.submit(sc.tasks[0])
        assert client.wait_for(lambda: track.state == "confirmed", 30), track
        shown: dict = {}

        def deep() -> bool:
            r = runner.invoke(app, ["org", "--json", "--timeout-s", "1", *common])
            if r.exit_code == 0:
                shown.update(json.loads(r.stdout))
            return shown.get("levels", 0) >= 4  # society, the sweep's team, its parts' teams, their leaves

        assert wait_until(deep, 60, poll_s=1.0), shown
    tree = shown["tree"]
    assert tree["level"] == 0 and tree["goals"] == ["area"]
    (area,) = tree["children"]
    assert area["level"] == 1 and len(area["goals"]) == 4 and area["relations"]  # the four parts run in parallel
    assert any(part["level"] == 2 and part["children"] for part in area["children"])  # a part led a team of its own


def up(spawner, tmp_path: Path, toml: str, timeout_s: float):
    """``hwrom up --json`` on a scenario text, to the end; returns its process and its report."""
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(toml)
    out = tmp_path / "report.json"
    proc = spawner.spawn("up", "hwrom.cli.main", "up", "--scenario", str(scenario), "--json",
                         "--runs-dir", str(tmp_path / "runs"), stdout=out)
    assert wait_until(lambda: proc.poll() is not None, timeout_s, poll_s=0.5), "hwrom up did not finish"
    return proc, json.loads(out.read_text())


def test_pursuit_first_finder_organises_a_ring_team_of_real_processes(spawner, tmp_path: Path):
    """The wiring of pursuit on real processes: a finder claims the evader, leads a capture team, and three
    distinct robots hold its slots. Whether the ring catches the evader in time depends on how loaded the
    machine is, so the outcome itself is tested in-process with the world's physics (tests/agent)."""
    proc, report = up(spawner, tmp_path, PURSUIT, 240)
    events = [json.loads(line) for line in (Path(report["run_dir"]) / "events.jsonl").read_text().splitlines()]
    organiser = {e["robot"] for e in events if e["name"] == "organising" and e["data"]["task"] == "capture-ev"}
    assert organiser, "nobody organised the evader it found"
    teams = [e for e in events if e["name"] == "team_formed" and e["data"]["team"] == "capture-ev"]
    assert teams and teams[0]["data"]["goals"] == ["capture-ev.0", "capture-ev.1", "capture-ev.2"]
    slot_holders = {e["robot"] for e in events if e["name"] == "confirmed" and
                    e["data"]["task"].startswith("capture-ev.")}
    assert len(slot_holders) >= 3  # the parallel norm: a different robot in each slot
    assert any(h["levels"] >= 3 for h in report["organisation_history"])  # society, the finder's team, its slots
    assert report["world"]["commands_applied"] > 0 and report["messages"]["core_errors"] == 0
    if report["captured"] == ["ev"]:
        assert proc.returncode == 0 and report["result"] == "ok"
        assert [t["state"] for t in report["tasks"]] == ["done"]
        (capture,) = report["world_events"]
        assert len(capture["robots"]) >= 3
    else:  # not caught within the scenario's time: said so, and the exit status says it too
        assert proc.returncode == 1 and "ev not captured" in report["reason"]


def test_transport_two_robots_push_a_box_one_cannot_move_to_its_goal(spawner, tmp_path: Path):
    proc, report = up(spawner, tmp_path, TRANSPORT, 200)
    assert proc.returncode == 0 and report["result"] == "ok", report["reason"]
    box = report["world"]["boxes"]["chest"]  # the world's own account, not the robots'
    assert abs(box["x"] - 12.0) <= 0.7 and abs(box["y"] - 5.0) <= 0.3
    team = report["organisation"]["children"][0]
    assert team["goals"] == ["move-chest.0", "move-chest.1"]
    assert {k["kind"] for k in team["relations"]} == {"parallel"}
    pushers = {leaf["leader"] for leaf in team["children"]}
    assert len(pushers) == 2  # the parallel norm: two distinct robots, pushing together
