"""Injecting faults into a running society: signals to robot processes, and the world's body faults.

* ``kill`` / ``pause`` / ``resume``: SIGKILL, SIGSTOP, SIGCONT to the robot's process;
* ``restart``: SIGKILL, then the same command line again (same id, same arguments);
* ``actuator`` / ``sensor`` / ``battery`` / ``radio`` / ``partition``: a :class:`schemas.FaultInjection` on the
  world's ``world/fault/<id>`` (``--off`` turns it off; ``value`` as the world documents it).

A robot's pid comes from the society itself, never from a scan of the machine's command lines
(two runs of one scenario have robots of the same ids): in order, the caller (a run that
started the process knows it), the ``pid`` of the robot's ``stats/<id>`` answer (a member
with a liveliness token, reached through the society's router), or its run directory (the
supervisor's state, or the fault last recorded there: a paused robot answers nothing); the
run directory is the caller's, or a live member's ``--log-dir``. The process found must be
that robot (``--id ID --society S`` on its command line). Every fault injected is recorded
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

from hwrom_net.eventlog import EventLog, read_events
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


# --- the processes of a society's members -------------------------------------------------------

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

    def is_robot(self, robot: str, society: str) -> bool:
        """Whether this is robot ``robot`` of ``society`` (``python -m robot_agent`` or ``hwrom robot``)."""
        return self.option("--id") == robot and (self.option("--society") or "default") == society

    def log_dir(self) -> Path | None:
        d = self.option("--log-dir")
        return Path(self.cwd or ".", d) if d else None


def _state(proc_root: Path, pid: int) -> str | None:
    """The process's state letter (``R``, ``S``, ``T`` stopped, ``Z`` zombie...), None if it is gone."""
    try:
        stat = (proc_root / str(pid) / "stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()[0]


def read_process(pid: int, proc_root: Path = Path("/proc")) -> RobotProcess | None:
    """The live (not zombie) process ``pid``: its command line, environment, working directory and state;
    None if it is gone. One pid named by the society or its run directory, never a scan of the machine."""
    d = proc_root / str(pid)
    state = _state(proc_root, pid)
    if state in (None, "Z", "X"):
        return None
    try:
        argv = [a.decode(errors="replace") for a in (d / "cmdline").read_bytes().split(b"\0") if a]
    except OSError:
        return None
    forked = len(argv) == 1  # a fork server's child shows its command line as one title
    if forked:
        try:
            argv = shlex.split(argv[0])
        except ValueError:
            return None
    env: dict[str, str] = {}
    try:
        # a title overwrites the environment block /proc shows: a forked robot's is not its own
        for item in [] if forked else (d / "environ").read_bytes().split(b"\0"):
            k, sep, v = item.decode(errors="replace").partition("=")
            if sep:
                env[k] = v
        cwd: str | None = os.readlink(d / "cwd")
    except OSError:
        cwd = None
    return RobotProcess(pid, argv, env, cwd, state)


def recorded_pid(run_dir: Path, robot: str, society: str, proc_root: Path = Path("/proc")) -> int | None:
    """The pid of ``robot`` as ``run_dir`` records it: its supervisor's state (``cluster.json``), else the
    last fault injected into it there (a paused robot answers no query); only if that process still is
    that robot."""
    from hwrom.cli.cluster import read_state
    from hwrom.cli.runstate import pid_in_state

    pids = [pid_in_state(read_state(run_dir), robot)]
    try:
        faults = read_events(run_dir / f"{SOURCE}.events.jsonl")
    except OSError:
        faults = []
    pids += [e["data"].get("new_pid") or e["data"].get("pid") for e in reversed(faults)
             if e.get("name") == "fault" and e.get("data", {}).get("target") == robot]
    for pid in pids:
        if isinstance(pid, int):
            p = read_process(pid, proc_root)
            if p is not None and p.is_robot(robot, society):
                return pid
    return None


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
    them, pids come from the society's members (``stats/<id>``) or its ``run_dir`` and a
    restart is a detached process.
    """

    def __init__(self, transport: Transport, keys: Keys, log: EventLog | None = None,
                 pid_of: Callable[[str], int | None] | None = None,
                 restart: Callable[[str], int] | None = None, proc_root: Path = Path("/proc"),
                 run_dir: Path | None = None) -> None:
        self.t = transport
        self.keys = keys
        self.log = log
        self._pid_of = pid_of
        self._restart = restart
        self.proc_root = proc_root
        self.run_dir = run_dir  #: where the society's pids are recorded (found from a member when None)

    def alive(self) -> list[str]:
        return sorted(Keys.last_segment(k) for k in self.t.alive_now(self.keys.alive_all, timeout_s=1.0))

    def _unknown(self, robot: str, why: str) -> FaultError:
        alive = self.alive()
        shown = ", ".join(alive[:12]) + (" ..." if len(alive) > 12 else "") if alive else "none"
        return FaultError(f"unknown robot {robot} in society {self.keys.society}: {why} (alive: {shown})")

    def members_run_dir(self) -> Path | None:
        """The run directory of the society's members on this machine: a live member's ``--log-dir``."""
        for _, raw in self.t.get(self.keys.stats_all, timeout_s=1.0):
            try:
                pid = json.loads(raw).get("pid")
            except (ValueError, AttributeError):
                continue
            p = read_process(pid, self.proc_root) if isinstance(pid, int) else None
            if p is not None and p.log_dir() is not None:
                return p.log_dir()
        return None

    def process(self, robot: str) -> tuple[int, RobotProcess | None]:
        """The robot's pid, and its process (None when it runs on another machine).

        Raises:
            FaultError: no member of that id, or a pid that is not that robot.
        """
        pid = self._pid_of(robot) if self._pid_of is not None else None
        if pid is None and robot in self.alive():
            pid = pid_from_stats(self.t, self.keys, robot)
        if pid is None:  # a frozen robot answers no query: its pid as its run directory recorded it
            self.run_dir = self.run_dir or self.members_run_dir()
            pid = recorded_pid(self.run_dir, robot, self.keys.society, self.proc_root) if self.run_dir else None
        if pid is None:
            raise self._unknown(robot, "no member of that id answered, nor does its run directory name its pid")
        proc = read_process(pid, self.proc_root)
        if proc is not None and not proc.is_robot(robot, self.keys.society):
            raise FaultError(f"robot {robot}: pid {pid} is not robot {robot} of society {self.keys.society} "
                             f"on this machine (it runs elsewhere?)")
        if proc is None and self._pid_of is None:
            raise FaultError(f"robot {robot}: process {pid} is not on this machine (or is gone)")
        return pid, proc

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
                info["new_pid"] = respawn(proc)  # started by hand (`hwrom robot`): started again the same way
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
