"""Starting and always stopping the processes of a local run (by pid, even on failure).

A thin face of :class:`hwrom.cli.supervisor.Supervisor` (the one supervisor) for runs
that start everything at once and stop it at the end: ``hwrom up``, the benchmarks, the
tests. The supervisor itself is at ``.supervisor`` for callers that want restarts.
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

from .supervisor import Replica, Spec, Supervisor

#: a started process: ``.name``, ``.popen`` (subprocess.Popen), ``.log_path``
Proc = Replica
EXIT_SEEN_S = 5.0  #: how long :meth:`ProcessGroup.start_again` waits for a killed child's exit to be seen


class ProcessGroup:
    """Child processes started with ``subprocess``, robots forked from a fork server (never a fork of a
    process with Zenoh open: :mod:`hwrom.cli.forkserver`).

    Use as a context manager: leaving it stops every child, SIGTERM first and
    SIGKILL after ``grace_s``. Nothing is restarted (policy ``no``).
    """

    def __init__(self, log_dir: Path, grace_s: float = 5.0, spawn: str | None = None) -> None:
        """``spawn``: ``fork`` or ``exec`` for the robots (:class:`Supervisor`; default :func:`default_spawn`)."""
        self.log_dir = log_dir
        self.supervisor = Supervisor(log_dir, grace_s=grace_s, spawn=spawn)

    @property
    def procs(self) -> list[Proc]:
        return list(self.supervisor.replicas.values())

    def spawn(self, name: str, args: list[str], env: dict[str, str] | None = None) -> Proc:
        """Start ``python -m <args...>`` now, stdout and stderr to ``<log_dir>/<name>.log``."""
        return self.supervisor.add(Spec(name, list(args), dict(env or {})), start=True)

    def start_again(self, name: str) -> Proc:
        """Start the child ``name`` again, same command line and log, after it ended (killed): a new pid.

        Raises: KeyError for a name never spawned; ValueError if it is still running after ``EXIT_SEEN_S``.
        """
        rep = self.supervisor.replicas[name]
        if rep.alive():
            try:  # a child just killed ends a moment later here (a forked one's exit comes from the fork server)
                rep.popen.wait(EXIT_SEEN_S)
            except subprocess.TimeoutExpired:
                raise ValueError(f"{name} is still running (pid {rep.pid})") from None
        rep.restarts += 1
        self.supervisor.start(name)
        return rep

    def exited(self) -> list[Proc]:
        return self.supervisor.exited()

    def stop(self, proc: Proc, sig: int = signal.SIGTERM) -> None:
        """Send ``sig`` (SIGTERM, SIGKILL, SIGSTOP...) to one child; it is not restarted."""
        self.supervisor.signal(proc.name, sig)

    def stop_all(self) -> dict[str, int]:
        """Stop every child; returns each one's exit code (negative: killed by that signal)."""
        return self.supervisor.stop_all()

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
