"""Recovery benchmark: the nemesis of the scenario mode, the figures, the liveliness floor, one real trial."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.bench.recovery_bench import (
    FAST_DETECTION,
    MEASURES,
    liveliness_floor,
    measure_row,
    scenario_nemesis,
    stats_ms,
    trial_scenario,
)
from hwrom.cli.main import app

runner = CliRunner()


def test_the_scenario_nemesis_fires_every_10_s_and_aims_each_fault_at_leaders_half_the_time():
    nem = scenario_nemesis(horizon_s=165.0, every_s=10.0, seed=3)
    assert nem.seed == 3
    assert [f.at_s for f in nem.fault] == [10.0 * k for k in range(1, 17)]
    assert [f.action for f in nem.fault[:4]] == ["kill", "pause", "actuator", "radio"]
    for action in ("kill", "pause", "actuator", "radio"):
        roles = sorted(f.target for f in nem.fault if f.action == action)
        assert roles == ["member", "member", "society_leader", "team_leader"], action
    assert all(f.level == (1 if f.target == "team_leader" else None) for f in nem.fault)
    assert all(f.duration_s is not None for f in nem.fault)  # each ends: a killed robot is started again
    assert len(scenario_nemesis(horizon_s=85.0).fault) == 8


def test_the_trials_run_with_the_measures_detection_norms():
    pause = next(m for m in MEASURES if m.name == "pause_team_leader")
    sc = trial_scenario(7, pause.detection)
    assert sc.seed == 7 and sc.failure_detection == FAST_DETECTION
    assert sc.failure_detection.suspect_s == 0.5
    assert trial_scenario(1).failure_detection.suspect_s == 3.0
    assert pause.fault().duration_s is not None and next(m for m in MEASURES if m.action == "kill").fault().duration_s is None


def trial(recover: float | None, ok: bool = True, violations: int = 0) -> dict:
    return {"recover_ms": recover, "detect_ms": None if recover is None else recover / 2, "ok": ok,
            "violations": {"single_holder": violations}, "violations_total": violations}


def test_a_measure_keeps_every_sample_and_counts_missed_deadlines_and_violations():
    m = next(m for m in MEASURES if m.name == "kill_member")
    trials = [trial(10.0), trial(40.0), trial(90.0, ok=False, violations=2), trial(None), {"skipped": "no holder",
              "ok": True, "violations": {}, "violations_total": 0}]
    row = measure_row(m, trials)
    assert row["recover_samples_ms"] == [10.0, 40.0, 90.0, None]
    assert (row["faults"], row["skipped"], row["not_recovered"]) == (4, 1, 1)
    assert row["missed_deadline"] == 2  # 90 ms over the 50 ms target, and the one never recovered
    assert row["median_ms"] == 40.0 and row["max_ms"] == 90.0 and row["target_met"] is True
    assert row["runs_not_ok"] == 1 and row["violations"]["single_holder"] == 2
    assert stats_ms([None]) == {"n": 0, "median_ms": None, "p99_ms": None, "max_ms": None}


def test_an_unknown_measure_is_refused_before_anything_starts(tmp_path: Path):
    r = runner.invoke(app, ["bench", "recovery", "--measures", "kill_everyone", "--runs-dir", str(tmp_path / "r")])
    assert r.exit_code == 2 and "kill_everyone" in r.output
    assert not (tmp_path / "r").exists()


def gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] in ("Z", "X")
    except OSError:
        return True


@pytest.mark.processes
def test_the_liveliness_floor_times_each_bare_client_killed():
    with liveliness_floor() as lf:
        samples = lf.sample(2)
        pids = [p.popen.pid for p in lf.group.procs]
        assert len(pids) == 2 and all(gone(p) for p in pids)  # SIGKILLed and reaped, one at a time
    assert len(samples) == 2 and all(s is not None and s > 0 for s in samples)


@pytest.mark.processes
def test_one_trial_writes_its_samples_the_floor_and_the_run_it_came_from(tmp_path: Path):
    out = tmp_path / "recovery.json"
    r = runner.invoke(app, ["bench", "recovery", "--trials", "1", "--measures", "kill_member", "--floor-per-trial",
                            "1", "--runs-dir", str(tmp_path / "runs"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    res = json.loads(out.read_text())
    assert res["benchmark"] == "recovery" and list(res["measures"]) == ["kill_member"]
    assert len(res["floor"]["samples_ms"]) == 1 and res["floor"]["missed"] == 0
    row = res["measures"]["kill_member"]
    (t,) = row["runs"]
    assert os.path.isdir(t["run_dir"]) and t["roles"]["held"] and t["detected_by"]["name"]
    assert row["recover_samples_ms"] == [t["recover_ms"]] and t["recover_ms"] >= t["detect_ms"] > 0
    assert row["missed_deadline"] == (t["recover_ms"] > row["target_ms"])
