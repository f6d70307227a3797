"""Attaching to a running society on real processes: ``hwrom up -d``, ``ps``, ``org``/``task``/``fault`` by run
directory, ``down``; and two runs of one scenario on one machine that must not hit each other's robots."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import psutil
import pytest

from hwrom.cli.cluster import read_state
from hwrom.cli.supervisor import kill_leftovers, same_process
from hwrom.harness.faults import _state

from ..conftest import run_hwrom, wait_until

pytestmark = pytest.mark.processes
PROC = Path("/proc")


def hwrom(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return run_hwrom(*args, timeout_s=timeout)


class Seen:
    """Every process a run's state ever named (pid and create time), to check and to clean up by pid."""

    def __init__(self) -> None:
        self.rows: dict[int, dict] = {}

    def look(self, run_dir: Path) -> dict:
        state = read_state(run_dir)
        assert state is not None
        for r in [state["supervisor"], *state["replicas"], *state.get("helpers", [])]:
            if r.get("pid"):
                self.rows[r["pid"]] = {"pid": r["pid"], "create_time": r.get("create_time")}
        return state

    def alive(self) -> list[int]:
        return [pid for pid, r in self.rows.items() if same_process(pid, r["create_time"]) is not None]

    def kill_all(self) -> None:
        kill_leftovers(list(self.rows.values()), grace_s=2.0)


def up_detached(runs: Path, society: str, seen: Seen, robots: int = 3) -> dict:
    r = hwrom("up", "-d", "-s", "visit", "-n", str(robots), "--society", society, "--runs-dir", str(runs), "--json")
    if r.stdout.strip():
        seen.look(Path(json.loads(r.stdout)["run_dir"]))
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert f"society {society} up: {robots} robots, router {info['endpoint']}, run dir {info['run_dir']}" in r.stderr
    return info


def pid_of(run_dir: Path, robot: str) -> int:
    (row,) = [r for r in read_state(run_dir)["replicas"] if r["id"] == robot]
    return row["pid"]


def test_up_detached_then_ps_org_task_fault_by_run_dir_and_down_leaves_no_process(tmp_path: Path):
    runs, seen = tmp_path / "runs", Seen()
    try:
        info = up_detached(runs, "attach", seen)
        run = info["run_dir"]
        seen.look(Path(run))
        r = hwrom("ps", "--runs-dir", str(runs), "--json")
        (row,) = json.loads(r.stdout)
        assert (row["run_dir"], row["society"], row["endpoint"], row["kind"], row["robots"]) == \
            (run, "attach", info["endpoint"], "up", 3)
        assert row["pid"] == info["pid"]

        def org_of_three() -> bool:
            r = hwrom("org", "--run", run, "--json")
            return r.returncode == 0 and json.loads(r.stdout)["robots"] == 3
        assert wait_until(org_of_three, 60, 0.5)

        r = hwrom("task", "submit", "--id", "t1", "-p", "x=3", "-p", "y=3", "--run", run)
        assert r.returncode == 0, r.stderr
        assert hwrom("task", "submit", "--id", "t1", "-p", "x=3", "-p", "y=3", "--run", run).returncode == 0
        r = hwrom("task", "submit", "--id", "t1", "-p", "x=4", "-p", "y=3", "--run", run)
        assert r.returncode == 1
        assert r.stderr.strip() == ("error: task t1 rejected: task t1 exists with other params "
                                    "(submit it under a new id)")
        r = hwrom("task", "list", "--run", run, "--json")
        assert r.returncode == 0, r.stderr
        ids = {t["id"] for t in json.loads(r.stdout)["tasks"]}
        assert {"t1", "wp1", "wp8"} <= ids
        r = hwrom("task", "status", "t1", "--run", run)
        assert r.returncode == 0 and json.loads(r.stdout)["kind"] == "visit"
        r = hwrom("task", "status", "t9", "--run", run)
        assert r.returncode == 1 and r.stderr.startswith("error: no task t9 in society attach")

        assert hwrom("task", "submit", "--id", "far", "-p", "x=19", "-p", "y=13", "--run", run).returncode == 0
        r = hwrom("task", "cancel", "far", "--reason", "not needed", "--run", run)
        assert r.returncode == 0, r.stderr
        st = json.loads(hwrom("task", "status", "far", "--run", run).stdout)
        assert st["state"] == "failed" and st["reason"].startswith("cancelled by cli-") and \
            st["reason"].endswith(": not needed"), st
        r = hwrom("task", "cancel", "far", "--run", run)
        assert r.returncode == 1 and r.stderr.strip() == "error: task far not cancelled: task far is failed already"

        r02 = pid_of(Path(run), "r02")
        assert hwrom("fault", "pause", "r02", "--run", run).returncode == 0
        assert wait_until(lambda: _state(PROC, r02) == "T", 5)
        r = hwrom("fault", "resume", "r02", "--run", run)
        assert r.returncode == 0, r.stderr
        assert _state(PROC, r02) not in ("T", None)
        r03 = pid_of(Path(run), "r03")
        r = hwrom("fault", "restart", "r03", "--run", run)
        assert r.returncode == 0, r.stderr
        new = pid_of(Path(run), "r03")
        seen.look(Path(run))
        assert new != r03 and _state(PROC, new) not in (None, "Z") and wait_until(
            lambda: _state(PROC, r03) in (None, "Z"), 10)
        assert f"r03 (pid {r03}): killed and started again as pid {new}" in r.stderr
        r01 = pid_of(Path(run), "r01")
        assert hwrom("fault", "kill", "r01", "--run", run).returncode == 0
        assert wait_until(lambda: _state(PROC, r01) in (None, "Z"), 10)
        faults = [json.loads(line)["data"]["action"] for line in (Path(run) / "harness.events.jsonl").open()]
        assert faults == ["pause", "resume", "restart", "kill"]

        assert len(seen.rows) >= 7  # supervisor, fork server, world, three robots, the restarted one
        r = hwrom("down", run, "--runs-dir", str(runs))
        assert r.returncode == 0, r.stderr
        assert r.stderr.startswith(f"society attach down (run dir {run})")
        assert seen.alive() == []
        assert json.loads(hwrom("ps", "--runs-dir", str(runs), "--json").stdout) == []
        assert json.loads((Path(run) / "report.json").read_text())["society"] == "attach"
    finally:
        seen.kill_all()


def test_two_runs_of_one_scenario_do_not_hit_each_others_robots(tmp_path: Path):
    runs, seen = tmp_path / "runs", Seen()
    try:
        a = up_detached(runs, "twin", seen)
        b = up_detached(runs, "twin", seen)
        ra, rb = Path(a["run_dir"]), Path(b["run_dir"])
        a02, b02 = pid_of(ra, "r02"), pid_of(rb, "r02")
        a01, b01 = pid_of(ra, "r01"), pid_of(rb, "r01")
        by_b = ["--society", "twin", "--connect", b["endpoint"]]
        # by endpoint: the robot is the one that society's own members name, not the first r02 on the machine
        r = hwrom("fault", "pause", "r02", *by_b)
        assert r.returncode == 0, r.stderr
        assert wait_until(lambda: _state(PROC, b02) == "T", 5) and _state(PROC, a02) not in ("T", None)
        r = hwrom("fault", "resume", "r02", *by_b)  # a frozen robot answers nothing: its run dir names its pid
        assert r.returncode == 0, r.stderr
        assert _state(PROC, b02) not in ("T", None)
        assert [json.loads(line)["data"]["pid"] for line in (rb / "harness.events.jsonl").open()] == [b02, b02]
        assert not (ra / "harness.events.jsonl").exists()
        # by run directory
        assert hwrom("fault", "kill", "r01", "--run", str(ra)).returncode == 0
        assert wait_until(lambda: _state(PROC, a01) in (None, "Z"), 10)
        assert _state(PROC, b01) not in (None, "Z", "T")
        r = hwrom("down", "twin", "--runs-dir", str(runs))
        assert r.returncode == 2
        assert r.stderr.strip() == f"error: society twin runs in 2 run directories ({ra}, {rb}): name one"
        for d in (ra, rb):
            assert hwrom("down", str(d), "--runs-dir", str(runs)).returncode == 0
        assert seen.alive() == []
    finally:
        seen.kill_all()


def test_down_of_a_run_whose_supervisor_was_killed_kills_what_is_left(tmp_path: Path):
    runs, seen = tmp_path / "runs", Seen()
    try:
        info = up_detached(runs, "orphan", seen)
        run = Path(info["run_dir"])
        seen.look(run)
        psutil.Process(info["pid"]).kill()  # its children die with it (parent-death signal) or down kills them
        r = hwrom("down", str(run), "--runs-dir", str(runs))
        assert r.returncode == 0, r.stderr
        assert wait_until(lambda: seen.alive() == [], 10)
    finally:
        seen.kill_all()
