"""The README's by-hand flow, run as written (on the default port 7447), robots started before their router;
and a goal inside the running world's obstacle refused by `task submit` with one line."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from hwrom.cli.cmd_cluster import port_problem
from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, Transport

from ..conftest import wait_until

pytestmark = pytest.mark.processes
README = Path(__file__).resolve().parents[2] / "README.md"


def by_hand_commands() -> list[list[str]]:
    text = README.read_text()
    block = re.search(r"By hand, on separate terminals.*?```\n(.*?)```", text, re.S)
    assert block, "the README's by-hand block is gone"
    return [shlex.split(line.split("#")[0]) for line in block.group(1).splitlines() if line.strip()]


def _run(argv: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    assert argv[0] == "hwrom"
    return subprocess.run([sys.executable, "-m", "hwrom.cli.main", *argv[1:]], capture_output=True, text=True,
                          timeout=timeout_s)


def test_the_readme_by_hand_flow_runs_as_written(spawner):
    assert port_problem("127.0.0.1", 7447) is None, "the README's flow needs port 7447 (another router holds it)"
    cmds = by_hand_commands()
    router, world, robot, submit, org = cmds
    assert [c[:2] for c in cmds] == [["hwrom", "router"], ["hwrom", "world"], ["hwrom", "robot"],
                                     ["hwrom", "task"], ["hwrom", "org"]]
    ids = ["r01", "r02", "r03"]  # "# and r02, r03, ..."
    for rid in ids:  # before the router: they wait for it
        argv = [a if a != "r01" else rid for a in robot]
        spawner.spawn(rid, "hwrom.cli.main", *argv[1:])
    spawner.spawn("world", "hwrom.cli.main", *world[1:])
    assert wait_until(lambda: all("waiting up to 30 s" in spawner.log(r) for r in ids), 60), spawner.log("r01")
    spawner.spawn("router", "hwrom.cli.main", *router[1:])
    keys = Keys("demo")
    with Transport(NetConfig(connect=("tcp/127.0.0.1:7447",), wait_router_s=30)) as t:
        assert wait_until(lambda: len(t.alive_now(keys.alive_all)) == 3 and t.alive_now(keys.world_alive), 60), \
            spawner.log("router") + spawner.log("world")

    bad = [a for a in submit if a not in ("--wait",)]
    bad[bad.index("x=16")], bad[bad.index("y=10")] = "x=10", "y=5"  # the visit world's obstacle
    r = _run(bad, 60)
    assert r.returncode == 2
    assert r.stderr.strip() == "error: field params.x, params.y: (10, 5) is inside obstacle 0 (rect at (10, 7), " \
                               "2 x 5 m)"

    def submitted() -> bool:  # the robots elect their leader right after they joined: a first try may miss it
        nonlocal r
        r = _run(submit, 120)
        return r.returncode == 0

    assert wait_until(submitted, 90, poll_s=1.0), r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["state"] == "done"
    r = _run(org, 60)
    assert r.returncode == 0, r.stderr
    assert "t1" in r.stderr and "leader" in r.stderr
