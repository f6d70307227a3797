"""A child process that dies with its parent, whatever kills the parent.

A supervisor (``hwrom up``, the cluster loop) sets ``HWROM_PARENT_PID`` in the
environment of each child it starts; the child calls :func:`die_with_parent`
first thing in its ``main``. On Linux this asks the kernel for a parent-death
signal (``prctl(PR_SET_PDEATHSIG)``), so a SIGKILL of the supervisor, which
runs no ``finally``, still ends its robots, world and router.

The signal is SIGKILL, not SIGTERM: a child paused by a fault (SIGSTOP) would
hold a SIGTERM pending for ever, and every process writes its events as they
happen, so nothing of a run is lost to a kill. The kernel sends the signal when
the *thread* that started the child ends: supervisors start children from
their main thread only.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PARENT_ENV = "HWROM_PARENT_PID"
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Arrange to receive ``sig`` when the parent named by ``HWROM_PARENT_PID`` ends.

    The variable is removed from ``os.environ``, so this process's own children
    (which it may supervise itself) do not inherit a parent that is not theirs.
    If the parent already ended before the request took effect (the race between
    fork and here), the signal is raised now.

    Returns:
        True if the request is in place, False when there is no such variable or
        the platform has no parent-death signal (not Linux).
    """
    raw = os.environ.pop(PARENT_ENV, None)
    if raw is None or not raw.isdigit():
        return False
    return die_with(int(raw), sig)


def die_with(parent_pid: int, sig: int = signal.SIGKILL) -> bool:
    """Arrange to receive ``sig`` when ``parent_pid``, our parent, ends; raise it now if it already has.

    Returns:
        True if the request is in place, False where there is no parent-death signal (not Linux).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent_pid:  # reparented already: the parent died before the prctl
        os.kill(os.getpid(), sig)
    return True
