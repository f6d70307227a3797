"""The Python API: a society on this machine for the length of a with block, as a user's program drives it."""

from __future__ import annotations

import json

import psutil
import pytest

import hwrom

pytestmark = pytest.mark.processes


def test_a_program_starts_a_society_submits_waits_reads_it_breaks_it_and_leaves_nothing_behind(tmp_path):
    sc = hwrom.load_scenario("visit", robots=3)
    with hwrom.LocalSociety(sc, hwrom.RunOptions(runs_dir=tmp_path)) as society:
        meta = json.loads((society.run_dir / "society.json").read_text())
        assert meta["society"] == sc.society and meta["endpoint"] == society.endpoint
        pids = [p.popen.pid for p in society.group.procs]
        society.submit(hwrom.Task(id="t1", kind="visit", params={"x": 4.0, "y": 4.0}))
        assert society.wait(["t1"], timeout_s=60)
        assert society.client.tracks["t1"].state == "done"
        tree = society.org()
        assert tree is not None and tree.level == 0 and "t1" in tree.goals
        leader = tree.leader
        victim = next(r for r in ("r01", "r02", "r03") if r != leader)
        out = society.fault("kill", victim)
        assert out["target"] == victim
        assert any(e["name"] == "done" and e["data"].get("task") == "t1" for e in society.events())
        with pytest.raises(hwrom.TaskRefused):  # a goal outside the world: refused before it is sent
            society.submit(hwrom.Task(id="t2", kind="visit", params={"x": 500.0, "y": 4.0}))
    report = society.report
    assert report["tasks_done"] == 1 and report["result"] == "stopped"
    assert not (society.run_dir / "society.json").exists() and (society.run_dir / "report.json").exists()
    assert not [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
    assert any(e["robot"] == "harness" and e["name"] == "fault" for e in json.loads(
        "[" + ",".join((society.run_dir / "events.jsonl").read_text().split("\n")[:-1]) + "]"))
    with pytest.raises(RuntimeError, match="not running"):
        society.submit(hwrom.Task(id="t3", kind="visit", params={"x": 4.0, "y": 4.0}))


def test_a_society_that_cannot_start_says_why_and_stops_what_it_started(tmp_path):
    sc = hwrom.load_scenario("visit", robots=2)
    opts = hwrom.RunOptions(runs_dir=tmp_path, start_timeout_s=0.01)  # nobody comes up that fast
    with pytest.raises(hwrom.RunFailed, match="came up within"):
        hwrom.LocalSociety(sc, opts).start()
    (run_dir,) = tmp_path.iterdir()
    report = json.loads((run_dir / "report.json").read_text())
    assert report["result"] == "failed" and "came up" in report["reason"]
    assert all(code is not None for code in report["exit_codes"].values())
