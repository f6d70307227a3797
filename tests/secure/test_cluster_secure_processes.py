"""A secured cluster on loopback, on real processes: `keys = "DIR"` in the cluster file, every verb its own
process. Its router listens on tls/ with the society's access control; a task submitted with the CLI's
certificate is done; a submitter without a certificate is refused; a robot started on its own with
`hwrom robot --keys` joins it; `down` leaves no process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hwrom.cli.cluster import read_state
from hwrom.cli.supervisor import kill_leftovers, same_process
from hwrom.secure.keystore import Keystore

from ..conftest import run_hwrom, wait_until

pytestmark = pytest.mark.processes

CLUSTER = """
name = "cs"
society = "cs"
lease_ms = 1000
keys = "keys"
[router]
port = 0
[world]
enabled = false
[robots.scouts]
replicas = 2
restart = "on-failure"
healthcheck = { interval_s = 0.5, retries = 3, start_period_s = 20 }
"""


def hwrom(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_hwrom(*args, timeout_s=timeout)


@pytest.mark.timeout(240)
def test_a_secured_cluster_runs_over_tls_and_admits_only_its_members(tmp_path: Path):
    Keystore.init(tmp_path / "keys", "cs", ["scouts-1", "scouts-2", "extra"])
    file = tmp_path / "cluster.toml"
    file.write_text(CLUSTER)
    runs = tmp_path / "runs"
    run_dir = runs / "cluster-cs"
    seen: list[dict] = []
    extra: subprocess.Popen | None = None

    def verb(name: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
        return hwrom("cluster", name, *args, "-f", str(file), "--runs-dir", str(runs), timeout=timeout)

    try:
        up = verb("up", "-d", "--timeout-s", "90", timeout=120)
        state = read_state(run_dir)
        if state:
            seen += state["replicas"] + [state["supervisor"]]
        assert up.returncode == 0, up.stderr + (run_dir / "supervisor.log").read_text()
        endpoint = state["endpoint"]
        assert endpoint.startswith("tls/127.0.0.1:"), endpoint
        assert [r.get("role") for r in state["replicas"]].count("society leader") == 1, state["replicas"]
        ok = hwrom("task", "submit", "--id", "t1", "-p", "x=1", "-p", "y=1", "--wait", "--timeout-s", "30",
                   "--society", "cs", "--connect", endpoint, "--keys", str(tmp_path / "keys"), timeout=60)
        assert ok.returncode == 0, ok.stderr
        assert json.loads(ok.stdout.strip().splitlines()[-1])["state"] == "done"
        bare = hwrom("task", "submit", "--id", "t2", "-p", "x=1", "-p", "y=1", "--society", "cs",
                     "--connect", endpoint, timeout=60)
        assert bare.returncode != 0 and "error:" in bare.stderr, bare.stderr
        configs = sorted(run_dir.resolve().glob("zenoh-*.json5"))
        assert [c.name for c in configs] == ["zenoh-scouts-1.json5", "zenoh-scouts-2.json5"], configs
        assert not [c for c in configs if "PRIVATE KEY" in c.read_text()], "configs name key files, never hold one"
        extra = subprocess.Popen([sys.executable, "-m", "hwrom.cli.main", "robot", "--keys", str(tmp_path / "keys"),
                                  "--id", "extra", "--society", "cs", "--connect", endpoint, "--fixed-pose", "3,0",
                                  "--log-dir", str(tmp_path)], stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

        def robots_in_org() -> int:
            r = hwrom("org", "--json", "--society", "cs", "--connect", endpoint, "--keys", str(tmp_path / "keys"))
            return json.loads(r.stdout)["robots"] if r.returncode == 0 else 0

        assert wait_until(lambda: robots_in_org() == 3 or extra.poll() is not None, 60, poll_s=1.0), \
            "hwrom robot --keys did not join"
        assert extra.poll() is None, extra.stderr.read().decode()
        pids = [r for r in seen if r.get("pid")]
        down = verb("down")
        assert down.returncode == 0, down.stderr
        assert not [r["pid"] for r in pids if same_process(r["pid"], r.get("create_time"))]
    finally:
        if extra is not None and extra.poll() is None:
            extra.terminate()
            try:
                extra.wait(10)
            except subprocess.TimeoutExpired:
                extra.kill()
                extra.wait()
        state = read_state(run_dir)
        if state:
            seen += state["replicas"] + [state["supervisor"]]
            if same_process(state["supervisor"]["pid"], state["supervisor"]["create_time"]):
                verb("down")
        kill_leftovers(seen)
