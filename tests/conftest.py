"""Shared fixtures: a loopback Zenoh router, bounded waiting, and processes that are always stopped."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

import pytest
from hypothesis import settings

from hwrom_net.transport import EmbeddedRouter, Incoming

# The suite's hypothesis tests replay the same examples on every run (a red run is a change's fault, not a
# draw's); `HYPOTHESIS_PROFILE=explore` draws new ones on every run: what looks for new bugs.
settings.register_profile("suite", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "suite"))


def run_hwrom(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    """``hwrom ARGS`` as a user types it, in a process of its own (stdin closed, output captured)."""
    return subprocess.run([sys.executable, "-m", "hwrom.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout_s, stdin=subprocess.DEVNULL)


def wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll ``predicate`` until it holds or ``timeout_s`` passes (never a bare sleep as a wait)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def next_matching(inbox: "queue.Queue[Incoming]", pred: Callable[[Incoming], bool],
                  timeout_s: float = 20.0) -> Incoming:
    """The first item in ``inbox`` that satisfies ``pred``; others are discarded.

    Raises:
        AssertionError: none arrived within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError("no matching item before the deadline")
        try:
            item = inbox.get(timeout=left)
        except queue.Empty:
            continue
        if pred(item):
            return item


@pytest.fixture
def router() -> Iterator[EmbeddedRouter]:
    with EmbeddedRouter() as r:
        yield r


class Spawner:
    """Starts ``python -m ...`` children and stops every one of them by pid at teardown."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def spawn(self, name: str, *args: str, stdout: Path | None = None) -> subprocess.Popen:
        """Start ``python -m args``; stderr (and stdout unless ``stdout`` names a file) to ``<name>.log``."""
        log = open(self.log_dir / f"{name}.log", "ab")
        out = open(stdout, "wb") if stdout is not None else log
        try:
            # a session of its own, so that teardown also stops whatever the child started
            p = subprocess.Popen([sys.executable, "-m", *args], stdout=out, stderr=log,
                                 stdin=subprocess.DEVNULL, env={**os.environ}, start_new_session=True)
        finally:
            log.close()
            out.close()
        self.procs.append((name, p))
        return p

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")

    def stop_all(self) -> None:
        for _, p in self.procs:
            _signal_group(p, signal.SIGTERM)
        for _, p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                pass
            _signal_group(p, signal.SIGKILL)  # the child and anything it left behind
            p.wait()


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


@pytest.fixture
def spawner(tmp_path: Path) -> Iterator[Spawner]:
    s = Spawner(tmp_path)
    try:
        yield s
    finally:
        s.stop_all()
