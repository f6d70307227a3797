"""A real local cluster driven as a user would from separate terminals: each verb is its own process.

Robots hold fixed poses (world disabled), so tasks finish at once and the test stays short.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest

from hwrom.cli.cluster import read_state
from hwrom.cli.supervisor import kill_leftovers, same_process

from ..conftest import run_hwrom, wait_until

pytestmark = pytest.mark.processes

CLUSTER = """
name = "ct"
society = "ct"
lease_ms = 1000
[router]
port = 0
[world]
enabled = false
[robots.scouts]
replicas = 2
restart = "on-failure"
backoff = { initial_s = 0.2, max_s = 1 }
healthcheck = { interval_s = 0.5, retries = 3, start_period_s = 15 }
[robots.movers]
replicas = 1
restart = "always"
healthcheck = { interval_s = 0.5, retries = 3, start_period_s = 15 }
"""


def hwrom(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_hwrom(*args, timeout_s=timeout)


class Cluster:
    def __init__(self, tmp: Path) -> None:
        self.file = tmp / "cluster.toml"
        self.file.write_text(CLUSTER)
        self.runs = tmp / "runs"
        self.run_dir = self.runs / "cluster-ct"
        self.seen: list[dict] = []  #: every replica row ever read, to check nothing is left

    def __call__(self, verb: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
        flag = "--file" if verb == "logs" else "-f"
        return hwrom("cluster", verb, *args, flag, str(self.file), "--runs-dir", str(self.runs), timeout=timeout)

    def state(self) -> dict:
        s = read_state(self.run_dir)
        if s:
            self.seen += s["replicas"] + [s["supervisor"]]
        return s

    def rows(self) -> dict[str, dict]:
        return {r["name"]: r for r in self.state()["replicas"]}

    def leader(self) -> str | None:
        leaders = {r.get("leader") for r in self.rows().values() if r["state"] == "running" and "id" in r}
        return leaders.pop() if len(leaders) == 1 else None

    def submit(self, task_id: str) -> dict:
        r = hwrom("task", "submit", "--id", task_id, "-p", "x=1", "-p", "y=1", "--wait", "--timeout-s", "30",
                  "--society", "ct", "--connect", self.state()["endpoint"], timeout=60)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])

    def teardown(self) -> None:
        s = self.state()
        if s and same_process(s["supervisor"]["pid"], s["supervisor"]["create_time"]):
            self("down", timeout=60)
        kill_leftovers(self.seen)


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.teardown()


def org_ids(c: Cluster) -> set[str]:
    """The ids of the robots that answered ``hwrom org --json`` (each names itself the leader of its own nodes)."""
    r = hwrom("org", "--json", "--society", "ct", "--connect", c.state()["endpoint"], timeout=30)
    assert r.returncode == 0, r.stderr
    return set(json.loads(r.stdout)["ids"])


def healthy(c: Cluster, n: int):
    return lambda: sum(r["state"] == "running" and r["health"] in ("healthy", "-") for r in c.rows().values()) == n


def test_cluster_lifecycle_from_separate_terminals(cluster):
    c = cluster
    up = c("up", "-d", "--timeout-s", "60", timeout=90)
    assert up.returncode == 0, up.stderr + (c.run_dir / "supervisor.log").read_text()
    assert "scouts-1" in up.stderr and "society leader" in up.stderr
    again = c("up", "-d")
    assert again.returncode == 1 and "already running" in again.stderr
    assert len(c.rows()) == 4  # no copy started

    ps = c("ps", "--json")
    state = json.loads(ps.stdout)
    assert {r["id"] for r in state["replicas"] if "id" in r} == {"scouts-1", "scouts-2", "movers-1"}
    assert [r.get("role") for r in state["replicas"]].count("society leader") == 1
    robots = [r for r in state["replicas"] if r["service"] not in ("router", "world")]
    assert [r["name"] for r in robots] == [r["id"] for r in robots]  # one name: the robot id
    assert {r["name"] for r in robots} == org_ids(c)
    assert c.submit("t1")["state"] == "done"

    # stop the society leader: another robot takes over and the society goes on
    leader = c.leader()
    name = next(n for n, r in c.rows().items() if r.get("id") == leader)
    r = c("stop", name)
    assert r.returncode == 0, r.stderr
    assert wait_until(lambda: c.leader() not in (None, leader), 30)
    assert c.submit("t2")["state"] == "done"
    r = c("start", name)
    assert r.returncode == 0, r.stderr
    assert wait_until(healthy(c, 4), 30), c.rows()
    assert c.rows()[name]["id"] == leader  # it rejoined under its own id

    # a crash is restarted by its policy, with the same id
    victim = c.rows()["scouts-2"]
    os.kill(victim["pid"], signal.SIGKILL)
    assert wait_until(lambda: c.rows()["scouts-2"]["restarts"] == victim["restarts"] + 1 and c.rows()["scouts-2"]["health"] == "healthy", 30)
    assert c.rows()["scouts-2"]["id"] == "scouts-2" and c.rows()["scouts-2"]["pid"] != victim["pid"]

    # scale up and down
    r = c("scale", "scouts=3")
    assert r.returncode == 0, r.stderr
    assert c.rows()["scouts-3"]["health"] == "healthy"
    r = c("scale", "scouts=1")
    assert r.returncode == 0, r.stderr
    assert {n for n in c.rows() if n.startswith("scouts")} == {"scouts-1"}
    assert c.submit("t3")["state"] == "done"

    logs = c("logs", "supervisor")
    assert "scale scouts: 3 -> 1" in logs.stdout and logs.stdout.startswith("supervisor | ")

    pids = [r for r in c.seen if r.get("pid")]
    down = c("down")
    assert down.returncode == 0, down.stderr
    assert "leftovers" not in down.stderr  # the supervisor stopped everything itself
    assert not [r["pid"] for r in pids if same_process(r["pid"], r.get("create_time"))]
    assert c("ps").returncode == 1
