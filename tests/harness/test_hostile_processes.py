"""The forge fault on real processes: ``hwrom chaos --secure`` with an insider and an outsider forging."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom.harness.hostile import CORE_JUDGED, EXPECTED
from hwrom_net.eventlog import read_events

pytestmark = pytest.mark.processes
runner = CliRunner()

SCENARIO = """
name = "forge-small"
society = "forgesmall"
seed = 3
timeout_s = 60
robots = 4
[profile.capability.motion]
max_speed = 1.5
max_accel = 3.0
[world]
width = 14.0
height = 8.0
spawn_area = [1.0, 1.0, 3.0, 7.0]
[norms]
cfp_timeout_s = 0.3
award_timeout_s = 0.5
[[tasks]]
id = "a"
kind = "visit"
params = { x = 12.0, y = 2.0 }
[[tasks]]
id = "b"
kind = "visit"
params = { x = 12.0, y = 6.0 }
"""

NEMESIS = """
name = "forge-small"
seed = 2
[[fault]]
action = "forge"
mode = "insider"
target = "member"
rate_hz = 20.0
at_s = 0.3
duration_s = 4.0
[[fault]]
action = "forge"
mode = "outsider"
target = "member"
rate_hz = 20.0
at_s = 0.3
duration_s = 4.0
"""


def test_a_secured_chaos_run_under_forgery_completes_and_counts_each_refusal_by_reason(tmp_path: Path):
    (tmp_path / "sc.toml").write_text(SCENARIO)
    (tmp_path / "nem.toml").write_text(NEMESIS)
    r = runner.invoke(app, ["chaos", "-s", str(tmp_path / "sc.toml"), "--nemesis", str(tmp_path / "nem.toml"),
                            "--secure", "--runs-dir", str(tmp_path / "runs"), "--json"])
    assert r.exit_code in (0, 1), r.output
    report = json.loads(r.stdout)
    fired = report["nemesis"]["fired"]
    assert [f["action"] for f in fired][:2] == ["forge", "forge"] and all("errors" not in f for f in fired), fired
    hostile = report["hostile"]
    assert hostile["errors"] == [] and hostile["forged_total"] >= 40, hostile
    refused = report["messages"]["refused"]
    # every reason the forgers aim at was counted by the robots themselves, and nothing else was refused
    # by a verifier (a robot's own message refused would show a reason no forgery draws, or break the run)
    aimed = {reason for m in EXPECTED.values() for kind, reason in m.items() if kind not in CORE_JUDGED}
    assert {k for k in refused if k in aimed} == aimed - ({"replay"} if "replay" not in hostile["forged"] else set()), \
        (refused, hostile)
    # each put drew its refusal at least once (a broadcast, once per robot that heard it; a few puts may
    # still be in flight when the robots stop)
    short = {r: (refused.get(r, 0), n) for r, n in hostile["expected"].items() if refused.get(r, 0) < 0.9 * n}
    assert not short, short
    assert report["result"] == "ok" and report["tasks_done"] == report["tasks_total"] == 2, report["reason"]
    assert report["check"]["violations_total"] == 0, report["check"]["violation_details"]
    assert report["ok"] and r.exit_code == 0
    harness = [e for e in read_events(Path(report["run_dir"]) / "events.jsonl") if e["robot"] == "harness"]
    assert [e["data"]["mode"] for e in harness if e["data"]["action"] == "forge"][:2] == ["insider", "outsider"]
