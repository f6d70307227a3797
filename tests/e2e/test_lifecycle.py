"""The processes of `hwrom up` end with it, however it ends: SIGKILL (no `finally` runs) and SIGHUP (its
terminal closed)."""

from __future__ import annotations

import signal
from pathlib import Path

import psutil
import pytest

from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, Transport

from ..conftest import wait_until

pytestmark = pytest.mark.processes


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGHUP], ids=["SIGKILL", "SIGHUP"])
def test_every_child_of_up_ends_with_it(spawner, tmp_path: Path, sig: int):
    proc = spawner.spawn("up", "hwrom.cli.main", "up", "--scenario", "visit", "--robots", "2",
                         "--runs-dir", str(tmp_path / "runs"))
    parent = psutil.Process(proc.pid)

    def children() -> list[psutil.Process]:
        try:
            return parent.children(recursive=True)
        except psutil.NoSuchProcess:
            return []

    def started() -> list[psutil.Process]:
        out = []
        for p in children():
            try:
                if p.cmdline()[1:3] == ["-m", "robot_agent"]:  # not the fork server, which preloads it
                    out.append(p)
            except psutil.Error:  # ended between the listing and the read
                pass
        return out

    assert wait_until(lambda: len(started()) == 2, 60, poll_s=0.2), spawner.log("up")[-2000:]
    robot = started()[0].cmdline()
    endpoint = robot[robot.index("--connect") + 1]
    keys = Keys("demo")
    # every child connected to the router `up` holds: a child still starting would fail on its own
    with Transport(NetConfig(connect=(endpoint,))) as t:
        assert wait_until(lambda: len(t.alive_now(keys.alive_all)) == 2 and t.alive_now(keys.world_alive), 60,
                          poll_s=0.2), spawner.log("up")[-2000:]
    kids = children()
    assert any("world_server" in " ".join(p.cmdline()) for p in kids)
    proc.send_signal(sig)
    assert wait_until(lambda: proc.poll() is not None, 30), "hwrom up did not end"
    _, alive = psutil.wait_procs(kids, timeout=15)
    assert not alive, [p.cmdline()[:4] for p in alive]
