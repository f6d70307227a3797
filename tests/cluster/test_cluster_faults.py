"""``hwrom fault`` on a cluster's run directory goes through the cluster's supervisor: a paused robot is not
killed by its health check and resumes as the same process; a restarted one keeps one process of its id; a
killed one is a crash its restart policy answers."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from hwrom.harness.faults import _state

from ..conftest import wait_until
from .test_cluster_processes import Cluster, healthy, hwrom

pytestmark = pytest.mark.processes


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.teardown()


def test_pause_resume_and_restart_go_through_the_clusters_supervisor(cluster):
    c = cluster
    up = c("up", "-d", "--timeout-s", "60", timeout=90)
    assert up.returncode == 0, up.stderr
    run = str(c.run_dir)
    frozen = c.rows()["scouts-1"]
    r = hwrom("fault", "pause", "scouts-1", "--run", run)
    assert r.returncode == 0, r.stderr
    assert wait_until(lambda: _state_of(frozen["pid"]) == "T", 5)
    # well past its health check's retries (3 probes, 0.5 s apart) as the supervisor's state shows
    paused_at = time.time()
    assert wait_until(lambda: c.state()["updated_at"] > paused_at + 4.0, 20)
    row = c.rows()["scouts-1"]
    assert (row["pid"], row["restarts"], row["paused"]) == (frozen["pid"], frozen["restarts"], True)
    assert _state_of(frozen["pid"]) == "T"
    r = hwrom("fault", "resume", "scouts-1", "--run", run)
    assert r.returncode == 0, r.stderr
    assert _state_of(frozen["pid"]) not in ("T", None)
    assert wait_until(healthy(c, 4), 30) and c.rows()["scouts-1"]["pid"] == frozen["pid"]

    old = c.rows()["scouts-2"]
    r = hwrom("fault", "restart", "scouts-2", "--run", run)
    assert r.returncode == 0, r.stderr
    new = c.rows()["scouts-2"]
    assert new["pid"] != old["pid"] and wait_until(lambda: _state_of(old["pid"]) in (None, "Z"), 10)
    assert [n for n in c.rows() if n.startswith("scouts")] == ["scouts-1", "scouts-2"]
    actions = [json.loads(line)["data"]["action"] for line in (c.run_dir / "harness.events.jsonl").open()]
    assert actions == ["pause", "resume", "restart"]


def _state_of(pid: int) -> str | None:
    return _state(Path("/proc"), pid)


def robot_pids(run_dir: Path, robot: str) -> list[int]:
    """Live processes of ``robot`` in this run, from /proc command lines (``--id ROBOT ... --log-dir RUN``)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or _state_of(int(d.name)) in (None, "Z"):
            continue
        try:
            argv = (d / "cmdline").read_bytes().decode(errors="replace").replace("\0", " ").split()
        except OSError:
            continue
        pairs = set(zip(argv, argv[1:]))
        if ("--id", robot) in pairs and any(k == "--log-dir" and Path(v).resolve() == run_dir for k, v in pairs):
            out.append(int(d.name))
    return out


def test_kill_and_restart_go_through_the_supervisor_and_keep_one_process_of_an_id(cluster):
    c = cluster
    up = c("up", "-d", "--timeout-s", "60", timeout=90)
    assert up.returncode == 0, up.stderr
    run, real = str(c.run_dir), c.run_dir.resolve()
    old = c.rows()["scouts-2"]
    assert robot_pids(real, "scouts-2") == [old["pid"]]  # the cmdline scan sees the robot

    r = hwrom("fault", "restart", "scouts-2", "--run", run)
    assert r.returncode == 0, r.stderr
    new = c.rows()["scouts-2"]
    assert new["pid"] != old["pid"] and wait_until(lambda: _state_of(old["pid"]) in (None, "Z"), 10)
    assert robot_pids(real, "scouts-2") == [new["pid"]]

    r = hwrom("fault", "kill", "scouts-1", "--run", run)  # on-failure: the supervisor starts it again
    assert r.returncode == 0, r.stderr
    assert "by the cluster's supervisor" in r.stderr
    assert wait_until(lambda: c.rows()["scouts-1"]["restarts"] == 1 and c.rows()["scouts-1"]["state"] == "running",
                      20)
    assert len(robot_pids(real, "scouts-1")) == 1
    assert "kill scouts-1" in (c.run_dir / "supervisor.log").read_text()
    faults = [json.loads(line)["data"] for line in (c.run_dir / "harness.events.jsonl").open()]
    assert [(f["action"], f["target"]) for f in faults] == [("restart", "scouts-2"), ("kill", "scouts-1")]

    r = hwrom("fault", "kill", "scouts.1", "--run", run)
    assert r.returncode == 2 and "no replica scouts.1: replicas are named by robot id, e.g. scouts-1" in r.stderr

    down = c("down")
    assert down.returncode == 0, down.stderr
    assert [robot_pids(real, rid) for rid in ("scouts-1", "scouts-2", "movers-1")] == [[], [], []]
