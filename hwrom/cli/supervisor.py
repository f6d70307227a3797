"""The one supervisor: starts, watches, restarts and always stops HWROM's processes.

``hwrom up`` (through :class:`hwrom.cli.procs.ProcessGroup`), ``hwrom cluster`` and the
fault harness start every process through :class:`Supervisor`. It knows nothing of Zenoh:
whoever can read a process's health (the cluster loop, from liveliness tokens and the
``stats`` queryable) reports it with :meth:`Supervisor.report_health`, and the supervisor
applies the restart policy. It never forks after Zenoh is open: children are started by
``subprocess`` (fork + exec), see ``ZENOH_NOTES.md``. Each child gets ``HWROM_PARENT_PID``,
so it dies with the supervisor whatever kills it (:mod:`hwrom_net.lifecycle`).

Times are seconds: ``time.monotonic()`` for decisions, ``time.time()`` (unix) for what is
shown or saved.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import psutil

from hwrom_net.lifecycle import PARENT_ENV

from . import forkserver

_POLICY = re.compile(r"^(no|always|on-failure)(?::(\d+))?$")
#: modules whose processes are forked from the fork server rather than started by exec
FORKABLE = ("robot_agent",)
SPAWN_MODES = ("fork", "exec")


def default_spawn() -> str:
    """``fork`` (robots forked from a fork server) where it works, else ``exec``; ``HWROM_SPAWN``
    chooses (``exec``: every process its own interpreter, as on hosts with only ``spawn``)."""
    mode = os.environ.get("HWROM_SPAWN", "fork")
    if mode not in SPAWN_MODES:
        raise ValueError(f"HWROM_SPAWN={mode!r}: expected fork or exec")
    return mode if forkserver.fork_supported() else "exec"


@dataclass(frozen=True)
class RestartPolicy:
    """Compose's restart policies: ``no``, ``on-failure[:N]``, ``always``.

    ``on-failure`` restarts a replica that exited with a non-zero code or failed its
    health check, at most ``max_retries`` times in a row (None: without limit);
    ``always`` also restarts one that exited 0. A stop asked for by the user is never
    undone by a restart.
    """

    mode: str = "no"
    max_retries: int | None = None

    @classmethod
    def parse(cls, text: str) -> "RestartPolicy":
        """Raises: ValueError naming the accepted forms."""
        m = _POLICY.match(text.strip())
        if not m or (m.group(2) is not None and m.group(1) != "on-failure"):
            raise ValueError(f"restart policy {text!r}: expected no, always, on-failure or on-failure:N")
        return cls(m.group(1), int(m.group(2)) if m.group(2) is not None else None)

    def wants_restart(self, exit_code: int | None, unhealthy: bool, failures: int) -> bool:
        """``failures``: consecutive failed runs so far, this one included."""
        if self.mode == "no":
            return False
        if self.mode == "always":
            return True
        failed = unhealthy or exit_code != 0
        return failed and (self.max_retries is None or failures <= self.max_retries)

    def __str__(self) -> str:
        return self.mode + (f":{self.max_retries}" if self.max_retries is not None else "")


@dataclass(frozen=True)
class Backoff:
    """Delay before restart number k (1, 2, ...): ``initial_s * factor**(k-1)``, at most ``max_s``.

    A replica that stayed up ``reset_after_s`` starts again from ``initial_s``.
    """

    initial_s: float = 0.5
    factor: float = 2.0
    max_s: float = 10.0
    reset_after_s: float = 10.0

    def delay(self, failures: int) -> float:
        return min(self.max_s, self.initial_s * self.factor ** max(0, failures - 1))


@dataclass(frozen=True)
class HealthCheck:
    """When a replica counts as unhealthy: ``retries`` failed probes in a row once
    ``start_period_s`` has passed since it started (probes before that never count)."""

    interval_s: float = 1.0
    retries: int = 3
    start_period_s: float = 20.0


@dataclass
class Spec:
    """What one replica runs: ``[wrap...] python -m <argv...>`` with ``env`` added to ours."""

    name: str  #: unique: "router", "world", a robot's id "scouts-1"
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)
    restart: RestartPolicy = RestartPolicy()
    backoff: Backoff = Backoff()
    health: HealthCheck | None = None  #: None: a running replica is healthy
    depends_on: dict[str, str] = field(default_factory=dict)  #: service name -> "started" | "healthy"
    service: str = ""  #: the service or group it belongs to (default: its name up to a dot)
    executable: str = sys.executable
    #: run through this first, e.g. ``["ip", "netns", "exec", "ns1"]`` (it must exec the command, so the
    #: pid stays the process's own)
    wrap: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.service = self.service or self.name.split(".")[0]


# states of a replica
CREATED, STARTING, RUNNING, EXITED, STOPPED, WAITING = "created", "starting", "running", "exited", "stopped", "waiting"


@dataclass
class Replica:
    spec: Spec
    log_path: Path
    popen: subprocess.Popen | None = None
    pid: int | None = None
    create_time: float | None = None  #: psutil's, to tell our process from a reused pid
    want_running: bool = True
    state: str = CREATED
    health: str = "-"  #: "-" (no check), "starting", "healthy", "unhealthy"
    restarts: int = 0
    failures: int = 0  #: consecutive failed runs
    bad_probes: int = 0
    started_mono: float = 0.0
    started_at: float = 0.0  #: unix
    exit_code: int | None = None
    next_start: float = 0.0  #: monotonic
    info: dict = field(default_factory=dict)  #: what the health reader learned (role, leader, term)
    paused: bool = False  #: stopped on purpose (SIGSTOP, ``hwrom fault pause``): probes do not count

    @property
    def name(self) -> str:
        return self.spec.name

    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def row(self) -> dict:
        """What ``hwrom cluster ps`` shows, as JSON-able data."""
        up = self.alive()
        info = self.info if up else {**self.info, "role": "-"}  # a stopped robot has no place in the society
        return {"name": self.name, "service": self.spec.service, "pid": self.pid if up else None,
                "create_time": self.create_time, "state": self.state,
                "health": self.health if up or self.health == "unhealthy" else "-",
                "restarts": self.restarts, "started_at": self.started_at, "exit_code": self.exit_code,
                "want_running": self.want_running, "paused": self.paused and up, "log": str(self.log_path), **info}


class Supervisor:
    """Replicas by name. Call :meth:`tick` often (every 0.1 to 0.5 s): it reaps exits,
    applies restart policies and their backoff, starts what waits on its dependencies.

    Leaving the context manager stops every replica: SIGTERM, then SIGKILL after ``grace_s``.
    """

    def __init__(self, log_dir: Path, grace_s: float = 5.0, new_session: bool = False,
                 spawn: str | None = None) -> None:
        self.log_dir = log_dir
        self.grace_s = grace_s
        self.new_session = new_session  #: True: children do not get the terminal's Ctrl-C
        #: ``fork``: robots (:data:`FORKABLE`) are forked from one fork server; ``exec``: every process by exec
        self.spawn = spawn or default_spawn()
        self.replicas: dict[str, Replica] = {}
        self._forker: forkserver.ForkServer | None = None

    # --- declaring --------------------------------------------------------------------
    def add(self, spec: Spec, start: bool = False) -> Replica:
        """Register ``spec`` (started by :meth:`tick` once its dependencies hold, or now).

        Raises: ValueError if the name is taken.
        """
        if spec.name in self.replicas:
            raise ValueError(f"replica {spec.name!r} exists")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        rep = Replica(spec, self.log_dir / f"{spec.name}.log",
                      health="starting" if spec.health else "-")
        self.replicas[spec.name] = rep
        if start:
            self._start(rep)
        return rep

    def remove(self, name: str) -> None:
        """Stop a replica and forget it (scaling down)."""
        rep = self.replicas.get(name)
        if rep is not None:
            self.stop(name)
            del self.replicas[name]

    # --- acting -----------------------------------------------------------------------
    def _start(self, rep: Replica) -> None:
        fh = open(rep.log_path, "ab")
        try:
            fh.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} start {rep.name} (restart {rep.restarts})\n".encode())
            fh.flush()
            env = {**os.environ, **rep.spec.env}
            forker = self._fork_server() if self._forkable(rep.spec) else None
            if forker is not None:
                rep.popen = forker.spawn(rep.spec.argv[0], rep.spec.argv[1:], env, rep.log_path,
                                         new_session=self.new_session)
            else:
                # an exec'd child asks for its own parent-death signal (a forked one has the server's)
                rep.popen = subprocess.Popen([*rep.spec.wrap, rep.spec.executable, "-m", *rep.spec.argv], stdout=fh,
                                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                             env={**os.environ, PARENT_ENV: str(os.getpid()), **rep.spec.env},
                                             start_new_session=self.new_session)
        finally:
            fh.close()
        rep.pid = rep.popen.pid
        try:
            rep.create_time = psutil.Process(rep.pid).create_time()
        except psutil.Error:
            rep.create_time = None  # it exited already: the next tick reaps it
        rep.state, rep.exit_code, rep.paused = RUNNING, None, False
        rep.health = "starting" if rep.spec.health else "-"
        rep.bad_probes = 0
        rep.started_mono, rep.started_at = time.monotonic(), time.time()

    def _forkable(self, spec: Spec) -> bool:
        return (self.spawn == "fork" and bool(spec.argv) and spec.argv[0] in FORKABLE and not spec.wrap
                and spec.executable == sys.executable)

    def _fork_server(self) -> forkserver.ForkServer | None:
        """The fork server, started on first use; None (and ``exec`` from then on) if it cannot start."""
        if self._forker is None:
            try:
                self._forker = forkserver.ForkServer(self.log_dir / "forkserver.log")
            except (RuntimeError, OSError) as exc:
                print(f"warning: {exc}; starting robots by exec", file=sys.stderr)
                self.spawn = "exec"
        return self._forker

    def start(self, name: str) -> None:
        """Start a stopped replica now (``hwrom cluster start``); a running one is left alone."""
        rep = self.replicas[name]
        rep.want_running = True
        rep.failures = 0
        if not rep.alive():
            self._start(rep)

    def signal(self, name: str, sig: int = signal.SIGTERM) -> None:
        """Send ``sig`` to a running replica; its policy decides what follows."""
        rep = self.replicas[name]
        if rep.alive():
            rep.popen.send_signal(sig)

    def stop(self, name: str, wait: bool = True) -> int | None:
        """Stop a replica for good (until :meth:`start`); returns its exit code if it ended."""
        rep = self.replicas[name]
        rep.want_running = False
        if rep.alive():
            rep.popen.send_signal(signal.SIGTERM)
            self._unfreeze(rep)
            if wait:
                self._wait_or_kill([rep])
        self._reap(rep, by_user=True)
        if rep.state in (CREATED, WAITING, EXITED):
            rep.state = STOPPED
        return rep.exit_code

    def kill(self, name: str) -> None:
        """SIGKILL a running replica (``hwrom fault kill``): a crash, so its restart policy applies as for any."""
        self.signal(name, signal.SIGKILL)

    def pause(self, name: str) -> None:
        """Freeze a running replica (SIGSTOP) on purpose: its failed probes do not count until :meth:`resume`,
        so its health check does not kill it."""
        rep = self.replicas[name]
        if rep.alive():
            rep.popen.send_signal(signal.SIGSTOP)
            rep.paused, rep.bad_probes = True, 0

    def resume(self, name: str) -> None:
        """SIGCONT a paused replica (the same process); its probes count again after its start period."""
        rep = self.replicas[name]
        was = rep.paused
        rep.paused = False
        if rep.alive():
            rep.popen.send_signal(signal.SIGCONT)
            if was:  # it has to rejoin (its sessions timed out) before a probe can see it again
                rep.bad_probes, rep.started_mono = 0, time.monotonic()
                rep.health = "starting" if rep.spec.health else "-"

    def restart(self, name: str) -> None:
        """Stop and start again now, keeping the replica's identity (its name, so its robot id)."""
        self.stop(name)
        self.replicas[name].restarts += 1
        self.start(name)

    def report_health(self, name: str, ok: bool, info: dict | None = None) -> None:
        """A probe's result for a running replica (call once per ``health.interval_s``)."""
        rep = self.replicas.get(name)
        if rep is None or not rep.alive() or rep.spec.health is None or rep.paused:
            return
        if info is not None:
            rep.info = info
        if ok:
            rep.health, rep.bad_probes = "healthy", 0
            return
        if time.monotonic() - rep.started_mono < rep.spec.health.start_period_s and rep.health != "healthy":
            return  # still starting: failures do not count yet
        rep.bad_probes += 1
        if rep.bad_probes >= rep.spec.health.retries:
            rep.health = "unhealthy"

    # --- watching ---------------------------------------------------------------------
    def _reap(self, rep: Replica, by_user: bool = False) -> None:
        if rep.popen is None or rep.popen.poll() is None or rep.state in (EXITED, STOPPED, WAITING):
            return
        rep.exit_code = rep.popen.returncode
        rep.state = STOPPED if by_user or not rep.want_running else EXITED
        rep.health = "-" if rep.spec.health is None else rep.health

    def _deps_ok(self, rep: Replica) -> bool:
        for svc, cond in rep.spec.depends_on.items():
            peers = [r for r in self.replicas.values() if r.spec.service == svc]
            if not peers:
                return False
            for p in peers:
                if not p.alive() or (cond == "healthy" and p.health not in ("healthy", "-")):
                    return False
        return True

    def tick(self) -> list[str]:
        """Reap, restart and start what is due; returns one line per thing done (for the log)."""
        now = time.monotonic()
        done = []
        for rep in list(self.replicas.values()):
            if rep.alive() and rep.health == "unhealthy":
                # compose leaves an unhealthy container running (docker/compose#4826); we act on it
                done.append(f"{rep.name} unhealthy: killed")
                rep.popen.kill()
                rep.popen.wait()  # reaped just below, as any exit
            if rep.popen is not None and not rep.alive() and rep.state == RUNNING:
                self._reap(rep)
                if rep.state == EXITED:
                    unhealthy = rep.health == "unhealthy"
                    ran_s = now - rep.started_mono
                    if ran_s >= rep.spec.backoff.reset_after_s and not unhealthy:
                        rep.failures = 0
                    if unhealthy or rep.exit_code != 0:
                        rep.failures += 1
                    if rep.spec.restart.wants_restart(rep.exit_code, unhealthy, rep.failures):
                        delay = rep.spec.backoff.delay(max(1, rep.failures))
                        rep.state, rep.next_start = WAITING, now + delay
                        done.append(f"{rep.name} exited ({rep.exit_code}): restart in {delay:.1f} s")
                    else:
                        done.append(f"{rep.name} exited ({rep.exit_code}): policy {rep.spec.restart}, not restarted")
            if not rep.want_running or rep.alive():
                continue
            if rep.state == CREATED and self._deps_ok(rep):
                self._start(rep)
                done.append(f"{rep.name} started, pid {rep.pid}")
            elif rep.state == WAITING and now >= rep.next_start and self._deps_ok(rep):
                rep.restarts += 1
                self._start(rep)
                done.append(f"{rep.name} restarted (#{rep.restarts}), pid {rep.pid}")
        return done

    def exited(self) -> list[Replica]:
        """Replicas that were started and whose process has ended (whatever comes next)."""
        return [r for r in self.replicas.values() if r.popen is not None and r.popen.poll() is not None]

    @staticmethod
    def _unfreeze(rep: Replica) -> None:
        """A paused process holds a SIGTERM pending: let it run to act on it."""
        if rep.paused:
            rep.paused = False
            rep.popen.send_signal(signal.SIGCONT)

    def _wait_or_kill(self, reps: list[Replica]) -> None:
        deadline = time.monotonic() + self.grace_s
        for r in reps:
            try:
                r.popen.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                r.popen.kill()
                r.popen.wait()

    def stop_all(self, order: list[str] | None = None) -> dict[str, int | None]:
        """Stop every replica (robots first when ``order`` lists services to stop last);
        returns each one's exit code (negative: killed by that signal; None: never started)."""
        last = order or []
        first = [r for r in self.replicas.values() if r.spec.service not in last]
        groups = [first] + [[r for r in self.replicas.values() if r.spec.service == s] for s in last]
        for reps in groups:
            for r in reps:
                r.want_running = False
                if r.alive():
                    r.popen.send_signal(signal.SIGTERM)
                    self._unfreeze(r)
            self._wait_or_kill([r for r in reps if r.popen is not None])
            for r in reps:
                self._reap(r, by_user=True)
        if self._forker is not None:
            self._forker.close()
            self._forker = None
        return {r.name: (r.popen.returncode if r.popen is not None else None) for r in self.replicas.values()}

    def __enter__(self) -> "Supervisor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def same_process(pid: int | None, create_time: float | None) -> psutil.Process | None:
    """The live process ``pid`` if it is the one started at ``create_time`` (not a reused pid)."""
    if pid is None:
        return None
    try:
        p = psutil.Process(pid)
        if create_time is not None and abs(p.create_time() - create_time) > 0.01:
            return None
        if p.status() == psutil.STATUS_ZOMBIE:
            return None
        return p
    except psutil.Error:
        return None


def kill_leftovers(rows: list[dict], grace_s: float = 5.0) -> list[int]:
    """SIGTERM then SIGKILL every still-living process among ``rows`` (pid, create_time),
    e.g. those of a cluster whose supervisor died; returns the pids that were found."""
    procs = [p for p in (same_process(r.get("pid"), r.get("create_time")) for r in rows) if p is not None]
    for p in procs:
        try:
            p.terminate()
        except psutil.Error:
            pass
    _, alive = psutil.wait_procs(procs, timeout=grace_s)
    for p in alive:
        try:
            p.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(alive, timeout=grace_s)
    return [p.pid for p in procs]
