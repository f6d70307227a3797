"""Starting and always stopping the processes of a local run (by pid, even on failure)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log_path: Path


@dataclass
class ProcessGroup:
    """Child processes started with ``subprocess`` (never fork after zenoh is open).

    Use as a context manager: leaving it stops every child, SIGTERM first and
    SIGKILL after ``grace_s``.
    """

    log_dir: Path
    grace_s: float = 5.0
    procs: list[Proc] = field(default_factory=list)

    def spawn(self, name: str, args: list[str], env: dict[str, str] | None = None) -> Proc:
        """Start ``python -m <args...>`` with stdout and stderr to ``<log_dir>/<name>.log``."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        fh = open(log_path, "ab")
        try:
            popen = subprocess.Popen([sys.executable, "-m", *args], stdout=fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env={**os.environ, **(env or {})})
        finally:
            fh.close()
        proc = Proc(name, popen, log_path)
        self.procs.append(proc)
        return proc

    def exited(self) -> list[Proc]:
        return [p for p in self.procs if p.popen.poll() is not None]

    def stop(self, proc: Proc, sig: int = signal.SIGTERM) -> None:
        if proc.popen.poll() is None:
            proc.popen.send_signal(sig)

    def stop_all(self) -> dict[str, int]:
        """Stop every child; returns each one's exit code (negative: killed by that signal)."""
        for p in self.procs:
            self.stop(p)
        deadline = time.monotonic() + self.grace_s
        for p in self.procs:
            try:
                p.popen.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.popen.kill()
                p.popen.wait()
        return {p.name: p.popen.returncode for p in self.procs}

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
