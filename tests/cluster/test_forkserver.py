"""The fork server: robots forked from one parent that imported everything, each its own process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from hwrom.cli.forkserver import ForkServer, fork_supported
from hwrom.cli.supervisor import Spec, Supervisor
from hwrom.harness.faults import read_process
from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, NetConfig, Transport

pytestmark = pytest.mark.skipif(not fork_supported(), reason="no fork here")

FAKE = "tests.cluster.fake_proc"
ROOT = str(Path(__file__).resolve().parents[2])


def _gone(pid: int, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
                return True
        except psutil.NoSuchProcess:
            return True
        time.sleep(0.02)
    return False


def _started(count: Path, n: int, timeout_s: float = 10.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if count.exists() and len(pids := [int(x) for x in count.read_text().split()]) >= n:
            return pids
        time.sleep(0.02)
    raise AssertionError(f"fewer than {n} children started")


@pytest.fixture
def server(tmp_path):
    fs = ForkServer(tmp_path / "forkserver.log", preload=("json",))
    try:
        yield fs
    finally:
        fs.close()


def test_a_forked_child_is_its_own_process_with_its_exit_code_log_and_environment(server, tmp_path):
    count = tmp_path / "count"
    env = {**os.environ, "FAKE_COUNT_FILE": str(count), "PYTHONPATH": ROOT}
    p = server.spawn(FAKE, ["exit", "3"], env, tmp_path / "a.log")
    assert p.wait(10) == 3
    assert p.pid != server.pid and p.pid != os.getpid()
    assert _started(count, 1) == [p.pid]  # it ran, under the environment it was given


def test_a_signal_reaches_the_child_and_its_code_says_so(server, tmp_path):
    count = tmp_path / "count"
    p = server.spawn(FAKE, ["sleep"], {**os.environ, "FAKE_COUNT_FILE": str(count)}, tmp_path / "s.log")
    _started(count, 1)
    p.send_signal(signal.SIGKILL)
    assert p.wait(10) == -signal.SIGKILL
    q = server.spawn(FAKE, ["sleep"], {**os.environ, "FAKE_COUNT_FILE": str(count)}, tmp_path / "t.log")
    _started(count, 2)
    q.terminate()
    assert q.wait(10) == 0  # fake_proc exits 0 on SIGTERM: the handler it installed ran
    with pytest.raises(subprocess.TimeoutExpired):
        server.spawn(FAKE, ["sleep"], dict(os.environ), tmp_path / "u.log").wait(0.2)


def test_a_child_that_fails_leaves_its_traceback_in_its_log(server, tmp_path):
    p = server.spawn("no_such_module_here", [], dict(os.environ), tmp_path / "bad.log")
    assert p.wait(10) == 1
    assert "No module named no_such_module_here" in (tmp_path / "bad.log").read_text()


def test_children_die_with_the_server_and_the_server_with_its_client(tmp_path):
    count = tmp_path / "count"
    client = textwrap.dedent(f"""
        import os, sys, time
        from pathlib import Path
        from hwrom.cli.forkserver import ForkServer
        fs = ForkServer(Path({str(tmp_path / 'fs.log')!r}), preload=("json",))
        env = {{**os.environ, "FAKE_COUNT_FILE": {str(count)!r}}}
        for i in range(3):
            fs.spawn({FAKE!r}, ["sleep"], env, Path({str(tmp_path)!r}) / f"c{{i}}.log")
        print(fs.pid, flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", client], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": ROOT})
    try:
        server_pid = int(proc.stdout.readline())
        children = _started(count, 3)
        proc.kill()  # SIGKILL: no clean-up of its own runs
        proc.wait(10)
        assert _gone(server_pid), "the fork server outlived its client"
        assert all(_gone(c) for c in children), "a forked child outlived its fork server"
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in _started(count, 0, 0.1) if count.exists() else []:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_children_die_with_a_server_killed_outright(server, tmp_path):
    count = tmp_path / "count"
    env = {**os.environ, "FAKE_COUNT_FILE": str(count)}
    procs = [server.spawn(FAKE, ["sleep"], env, tmp_path / f"k{i}.log") for i in range(2)]
    _started(count, 2)
    os.kill(server.pid, signal.SIGKILL)  # no clean-up of its own: only the kernel's parent-death signal
    assert all(_gone(p.pid) for p in procs), "a forked child outlived its fork server"
    assert all(p.wait(10) == -signal.SIGKILL for p in procs)  # the client reads the server's end as theirs
    with pytest.raises(RuntimeError, match="gone"):
        server.spawn(FAKE, ["sleep"], env, tmp_path / "late.log")


def test_the_supervisor_forks_robots_only_and_stops_them(tmp_path, monkeypatch):
    monkeypatch.setattr("hwrom.cli.supervisor.FORKABLE", (FAKE,))
    with Supervisor(tmp_path, grace_s=2.0, spawn="fork") as sup:
        forked = sup.add(Spec("r1", [FAKE, "sleep"]), start=True)
        execed = sup.add(Spec("w", [FAKE, "sleep"], wrap=["env"]), start=True)  # wrapped: never forked
        assert sup._forker is not None and forked.popen.pid in {c.pid for c in
                                                                 psutil.Process(sup._forker.pid).children()}
        assert isinstance(execed.popen, subprocess.Popen)
    assert forked.popen.returncode is not None and sup._forker is None
    with Supervisor(tmp_path, spawn="exec") as sup:
        assert isinstance(sup.add(Spec("r2", [FAKE, "exit", "0"]), start=True).popen, subprocess.Popen)
        assert sup._forker is None


@pytest.mark.processes
def test_a_forked_robot_joins_a_society_and_the_fault_harness_finds_it_by_id(tmp_path):
    society = "forked"
    with EmbeddedRouter() as router, Transport(NetConfig(connect=(router.endpoint,))) as t, \
            Supervisor(tmp_path, spawn="fork") as sup:
        rep = sup.add(Spec("f1", ["robot_agent", "--id", "f1", "--society", society, "--connect",
                                  router.endpoint, "--fixed-pose", "0,0", "--log-dir", str(tmp_path)]), start=True)
        keys = Keys(society)
        deadline = time.monotonic() + 30
        while "f1" not in {Keys.last_segment(k) for k in t.alive_now(keys.alive_all, timeout_s=0.5)}:
            assert time.monotonic() < deadline, (tmp_path / "f1.log").read_text()
        found = read_process(rep.popen.pid)
        assert found is not None and found.is_robot("f1", society)  # its title is a robot's command line
        assert found.option("--connect") == router.endpoint and found.env == {}
