"""deploy/cluster-hosts.toml on three network hosts: `hwrom cluster up --host h -d` on each host starts
that host's router (connected to the others), the world on a, its share of the robots; one society
spans them; a task submitted on host c is done; `down` on each host leaves no process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hwrom.cli.cluster import read_state
from hwrom.cli.cluster_file import load_cluster
from hwrom.cli.supervisor import kill_leftovers, same_process

from .hosts import Hosts, skip_reason

ROOT = Path(__file__).resolve().parents[2]
FILE = ROOT / "deploy" / "cluster-hosts.toml"
pytestmark = [pytest.mark.processes]

_reason = skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)


def test_cluster_file_across_three_hosts(tmp_path):
    cf = load_cluster(FILE)
    addresses = {h: cf.hosts[h].address for h in cf.host_names()}
    runs = tmp_path / "runs"

    def hwrom(hosts: Hosts, host: str, *args: str, timeout: float = 90) -> subprocess.CompletedProcess:
        return subprocess.run([*hosts.wrap(host), sys.executable, "-m", "hwrom.cli.main", *args], capture_output=True,
                              text=True, timeout=timeout, cwd=ROOT, stdin=subprocess.DEVNULL)

    with Hosts(addresses) as hosts:
        seen: list[dict] = []
        try:
            ups = {h: subprocess.Popen([*hosts.wrap(h), sys.executable, "-m", "hwrom.cli.main", "cluster", "up", "-f",
                                        str(FILE), "--host", h, "-d", "--runs-dir", str(runs), "--timeout-s", "60"],
                                       stderr=subprocess.PIPE, text=True, cwd=ROOT, stdin=subprocess.DEVNULL)
                   for h in addresses}
            for h, p in ups.items():
                _, errs = p.communicate(timeout=120)
                assert p.returncode == 0, (h, errs)
            states = {h: read_state(runs / f"cluster-{cf.name}-{h}") for h in addresses}
            for h, s in states.items():
                seen += s["replicas"] + [s["supervisor"]]
                assert s["endpoint"] == f"tcp/{addresses[h]}:{cf.router.port}"
            ids = {r["id"]: h for h, s in states.items() for r in s["replicas"] if "id" in r}
            assert len(ids) == cf.robots["scouts"].replicas and set(ids.values()) == set(addresses)
            # one society over the three hosts: every robot, seen from host a, names the same leader
            r = subprocess.run(
                [*hosts.wrap("a"), sys.executable, "-m", "tests.netns.leaders", "--connect",
                 f"tcp/{addresses['a']}:{cf.router.port}", "--society", cf.society],
                capture_output=True, text=True, timeout=30, cwd=ROOT)
            leaders = json.loads(r.stdout.strip().splitlines()[-1])
            assert set(leaders) == set(ids) and len({v[0] for v in leaders.values()}) == 1, leaders
            done = hwrom(hosts, "c", "task", "submit", "--id", "far", "-p", "x=6", "-p", "y=3", "--wait",
                         "--timeout-s", "45", "--society", cf.society, "--connect", f"tcp/{addresses['c']}:{cf.router.port}")
            assert done.returncode == 0, done.stderr
            assert json.loads(done.stdout.strip().splitlines()[-1])["state"] == "done"
        finally:
            downs = [subprocess.Popen([*hosts.wrap(h), sys.executable, "-m", "hwrom.cli.main", "cluster", "down", "-f",
                                       str(FILE), "--host", h, "--runs-dir", str(runs)], cwd=ROOT,
                                      stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for h in addresses]
            for d in downs:  # all hosts at once, as three operators would
                d.wait(60)
            kill_leftovers(seen)
        assert not [x["pid"] for x in seen if same_process(x.get("pid"), x.get("create_time"))]
