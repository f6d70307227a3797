"""``hwrom chaos`` on real processes: a small run under a kill, a pause and an actuator fault."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom_net.eventlog import read_events

pytestmark = pytest.mark.processes
runner = CliRunner()

SCENARIO = """
name = "chaos-small"
society = "chaossmall"
seed = 3
timeout_s = 60
robots = 4
[profile.capability.motion]
max_speed = 1.5
max_accel = 3.0
[world]
width = 12.0
height = 8.0
spawn_area = [1.0, 1.0, 4.0, 7.0]
[norms]
cfp_timeout_s = 0.3
award_timeout_s = 0.5
[[tasks]]
id = "a"
kind = "visit"
params = { x = 10.0, y = 2.0 }
[[tasks]]
id = "b"
kind = "visit"
params = { x = 10.0, y = 6.0 }
[[tasks]]
id = "c"
kind = "visit"
params = { x = 8.0, y = 4.0 }
"""

NEMESIS = """
name = "small"
seed = 4
[[fault]]
action = "kill"
target = "member"
at_s = 1.0
[[fault]]
action = "pause"
target = "random"
at_s = 2.0
duration_s = 1.5
[[fault]]
action = "actuator"
target = "member"
at_s = 2.5
duration_s = 1.0
"""


def test_a_chaos_run_records_every_fault_merges_one_history_and_checks_it(tmp_path: Path):
    (tmp_path / "sc.toml").write_text(SCENARIO)
    (tmp_path / "nem.toml").write_text(NEMESIS)
    r = runner.invoke(app, ["chaos", "-s", str(tmp_path / "sc.toml"), "--nemesis", str(tmp_path / "nem.toml"),
                            "--runs-dir", str(tmp_path / "runs"), "--json"])
    assert r.exit_code in (0, 1), r.output
    report = json.loads(r.stdout)
    run_dir = Path(report["run_dir"])
    fired = report["nemesis"]["fired"]
    assert [f["action"] for f in fired if not f.get("skipped")][:2] == ["kill", "pause"], fired
    assert all("errors" not in f for f in fired), fired
    killed = fired[0]["targets"][0]
    # the killed robot left its history on disk, and the run's exit codes show the SIGKILL
    names = [e["name"] for e in read_events(run_dir / f"{killed}.events.jsonl")]
    assert "started" in names and "stopped" not in names
    assert report["exit_codes"][killed] == -9
    # one merged history: the harness's faults among every process's events
    merged = read_events(run_dir / "events.jsonl")
    assert [e["data"]["action"] for e in merged if e["robot"] == "harness"][:3] == ["kill", "pause", "actuator"]
    assert {e["robot"] for e in merged} >= {"world", "harness", killed}
    check = json.loads((run_dir / "report.json").read_text())["check"]
    kill = next(f for f in check["faults"] if f["action"] == "kill")
    assert kill["target"] == killed and kill["detect_s"] is not None
    assert set(check["violations"]) == {"one_leader_per_term", "terms_monotonic", "single_holder", "no_task_lost",
                                        "orphans_reawarded"}
    assert r.exit_code == (0 if report["ok"] else 1)
    assert report["ok"] == (report["result"] == "ok" and check["violations_total"] == 0)
