"""Injecting faults into a running society: signals to robot processes, and the world's body faults.

* ``kill`` / ``pause`` / ``resume``: SIGKILL, SIGSTOP, SIGCONT to the robot's process;
* ``restart``: SIGKILL, then the same command line again (same id, same arguments);
* ``actuator`` / ``sensor`` / ``battery`` / ``radio`` / ``partition``: a :class:`schemas.FaultInjection` on the
  world's ``world/fault/<id>`` (``--off`` turns it off; ``value`` as the world documents it).

A robot's pid comes from, in order: the caller (a run that started the process knows it),
the ``pid`` field of the robot's ``stats/<id>`` answer, or a scan of ``/proc`` for the
command line ``python -m robot_agent --id ID --society S``. Every fault injected is recorded
as a ``fault`` event of source ``harness`` (``data.action``, ``data.target``) when a log is given.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from hwrom_net.eventlog import EventLog
from hwrom_net.keys import Keys
from hwrom_net.transport import Transport
from schemas import FaultInjection, encode
from schemas.world import radio_group

SIGNALS = {"kill": signal.SIGKILL, "pause": signal.SIGSTOP, "resume": signal.SIGCONT}
PROCESS_ACTIONS = ("kill", "pause", "resume", "restart")
WORLD_FAULTS = ("actuator", "sensor", "battery", "radio", "partition")
ACTIONS = PROCESS_ACTIONS + WORLD_FAULTS
SOURCE = "harness"


class FaultError(ValueError):
    """A fault cannot be injected; the message is one line (an unknown robot, a process gone)."""


# --- finding robot processes -------------------------------------------------------------------------

@dataclass(frozen=True)
class RobotProcess:
    pid: int
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)
    cwd: str | None = None
    state: str = "R"  #: as /proc shows it: T when stopped (SIGSTOP)

    def option(self, flag: str) -> str | None:
        """The value after ``flag`` in the command line (its last occurrence), or None."""
        value = None
        for a, b in zip(self.argv, self.argv[1:]):
            if a == flag:
                value = b
        return value


def _is_robot(argv: list[str], robot: str, society: str) -> bool:
    if "-m" not in argv or argv.index("-m") + 1 >= len(argv) or argv[argv.index("-m") + 1] != "robot_agent":
        return False
    p = RobotProcess(0, argv)
    return p.option("--id") == robot and (p.option("--society") or "default") == society


def _state(proc_root: Path, pid: int) -> str | None:
    """The process's state letter (``R``, ``S``, ``T`` stopped, ``Z`` zombie...), None if it is gone."""
    try:
        stat = (proc_root / str(pid) / "stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()[0]


def find_robot_processes(robot: str, society: str, proc_root: Path = Path("/proc")) -> list[RobotProcess]:
    """Live (not zombie) ``python -m robot_agent --id robot --society society`` processes on this machine."""
    out = []
    for d in proc_root.iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = [a.decode(errors="replace") for a in (d / "cmdline").read_bytes().split(b"\0") if a]
        except OSError:
            continue
        forked = len(argv) == 1  # a fork server's child shows its command line as one title
        if forked:
            try:
                argv = shlex.split(argv[0])
            except ValueError:
                continue
        state = _state(proc_root, int(d.name)) if _is_robot(argv, robot, society) else None
        if state in (None, "Z", "X"):
            continue
        env: dict[str, str] = {}
        try:
            # a title overwrites the environment block /proc shows: a forked robot's is not its own
            for item in [] if forked else (d / "environ").read_bytes().split(b"\0"):
                k, sep, v = item.decode(errors="replace").partition("=")
                if sep:
                    env[k] = v
            cwd = os.readlink(d / "cwd")
        except OSError:
            cwd = None
        out.append(RobotProcess(int(d.name), argv, env, cwd, state))
    return out


def pid_from_stats(transport: Transport, keys: Keys, robot: str, timeout_s: float = 1.0) -> int | None:
    """The ``pid`` a robot reports on ``stats/<id>``, if it reports one."""
    for _, raw in transport.get(keys.stats(robot), timeout_s=timeout_s):
        try:
            pid = json.loads(raw).get("pid")
        except (ValueError, AttributeError):
            continue
        if isinstance(pid, int) and pid > 0:
            return pid
    return None


def wait_gone(pid: int, timeout_s: float, proc_root: Path = Path("/proc")) -> bool:
    """Wait (bounded) until ``pid`` has exited (gone or a zombie)."""
    deadline = time.monotonic() + timeout_s
    while _state(proc_root, pid) not in (None, "Z", "X"):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.005)
    return True


def respawn(p: RobotProcess) -> int:
    """Start ``p``'s command line again, detached (its own session), output to its ``--log-dir``'s
    ``<id>.log``; returns the new pid."""
    log_dir = p.option("--log-dir")
    out = open(Path(p.cwd or ".", log_dir) / f"{p.option('--id')}.log", "ab") if log_dir else subprocess.DEVNULL
    try:
        child = subprocess.Popen(p.argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                 env=p.env or None, cwd=p.cwd, start_new_session=True)
    finally:
        if out is not subprocess.DEVNULL:
            out.close()
    return child.pid


# --- injecting -------------------------------------------------------------------------------------

class Injector:
    """Injects faults into one society over an open transport, recording each in ``log``.

    ``pid_of(robot)`` and ``restart(robot) -> new pid`` let a run that started the robots
    use what it knows (and keep a restarted robot among the processes it stops); without
    them, pids come from ``stats/<id>`` or ``/proc`` and a restart is a detached process.
    """

    def __init__(self, transport: Transport, keys: Keys, log: EventLog | None = None,
                 pid_of: Callable[[str], int | None] | None = None,
                 restart: Callable[[str], int] | None = None, proc_root: Path = Path("/proc")) -> None:
        self.t = transport
        self.keys = keys
        self.log = log
        self._pid_of = pid_of
        self._restart = restart
        self.proc_root = proc_root

    def alive(self) -> list[str]:
        return sorted(Keys.last_segment(k) for k in self.t.alive_now(self.keys.alive_all, timeout_s=1.0))

    def _unknown(self, robot: str, why: str) -> FaultError:
        alive = self.alive()
        shown = ", ".join(alive[:12]) + (" ..." if len(alive) > 12 else "") if alive else "none"
        return FaultError(f"unknown robot {robot} in society {self.keys.society}: {why} (alive: {shown})")

    def process(self, robot: str) -> tuple[int, RobotProcess | None]:
        """The robot's pid, and its command line when found on this machine.

        Raises:
            FaultError: no such robot process.
        """
        found = find_robot_processes(robot, self.keys.society, self.proc_root)
        pid = self._pid_of(robot) if self._pid_of is not None else None
        if pid is None and not any(p.state == "T" for p in found):  # a frozen robot answers no query
            pid = pid_from_stats(self.t, self.keys, robot) if robot in self.alive() else None
        if pid is None and found:
            pid = found[0].pid
        if pid is None:
            raise self._unknown(robot, f"no process `python -m robot_agent --id {robot}` found")
        return pid, next((p for p in found if p.pid == pid), None)

    def inject(self, action: str, robot: str, *, active: bool = True, value: float | None = None,
               **extra: object) -> dict:
        """Inject one fault now; returns the recorded event's data.

        Raises:
            FaultError: an unknown action or robot, or a process that vanished meanwhile.
        """
        if action in PROCESS_ACTIONS:
            return self._signal(action, robot, **extra)
        if action in WORLD_FAULTS:
            return self._world(action, robot, active, value, **extra)
        raise FaultError(f"unknown fault {action!r}: one of {', '.join(ACTIONS)}")

    def _signal(self, action: str, robot: str, **extra: object) -> dict:
        pid, proc = self.process(robot)
        info: dict = {"action": action, "target": robot, "pid": pid, **extra}
        ts = time.time()
        try:
            os.kill(pid, SIGNALS.get(action, signal.SIGKILL))
        except ProcessLookupError:
            raise FaultError(f"robot {robot}: process {pid} is gone") from None
        if action == "restart":
            if not wait_gone(pid, 10.0, self.proc_root):
                raise FaultError(f"robot {robot}: process {pid} did not exit after SIGKILL")
            if self._restart is not None:
                info["new_pid"] = self._restart(robot)
            elif proc is not None:
                info["new_pid"] = respawn(proc)
            else:
                raise FaultError(f"robot {robot}: killed, but its command line is unknown, so not restarted")
        self._record(ts, info)
        return info

    def _world(self, fault: str, robot: str, active: bool, value: float | None, **extra: object) -> dict:
        if robot not in self.alive():
            raise self._unknown(robot, "no liveliness token")
        if value is not None and fault == "battery" and not 0.0 <= value <= 1.0:
            raise FaultError(f"--value: a battery level is a fraction 0..1, got {value:g}")
        if value is not None and fault == "partition" and radio_group(value) is None:
            raise FaultError(f"--value: a partition's radio group is a whole number 1..1000, got {value:g}")
        if value is not None and fault == "sensor" and not value >= 0.0:
            raise FaultError(f"--value: sensor noise is a std-dev in m (>= 0), got {value:g}")
        try:
            msg = FaultInjection(robot=robot, fault=fault, active=active, value=value)
        except ValueError as exc:
            raise FaultError(f"--value: {str(exc).splitlines()[-1].strip()}") from None
        ts = time.time()
        self.t.put(self.keys.fault(robot), encode(msg))
        info = {"action": fault, "target": robot, "active": active, "value": value, **extra}
        self._record(ts, info)
        return info

    def _record(self, ts: float, info: dict) -> None:
        if self.log is not None:
            self.log.write_at(ts, "fault", **info)
