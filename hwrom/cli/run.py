"""A local run: embedded router, world server, N robot processes, tasks, and a report.

:class:`LocalSociety` is a society on this machine for as long as a ``with`` block (the Python API,
``hwrom.LocalSociety``); :func:`run_scenario` runs a scenario to its end on one (``hwrom up``,
``hwrom demo``, ``hwrom chaos``, the benchmarks and the real-process tests).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from hwrom_net.eventlog import read_run, write_merged
from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, NetConfig, Transport
from schemas import Profile, Task
from schemas.scenario import Scenario

from .client import SocietyClient, TaskTrack
from .org import assemble, levels
from .procs import ProcessGroup
from .runstate import ACKS_KEPT, ControlReader, local_state, write_state

if TYPE_CHECKING:
    from hwrom.secure.run import SecureRun


@dataclass(frozen=True)
class RunOptions:
    runs_dir: Path = Path("runs")
    lease_ms: int = 1000
    zenoh_config: str | None = None
    start_timeout_s: float = 60.0
    with_world: bool = True  #: False: robots hold fixed poses and finish tasks at once
    spawn: str | None = None  #: ``fork`` or ``exec`` for the robots; None: the supervisor's default
    secure: bool = False  #: mutual TLS and the society's access control on every link (docs/security.md)
    keys_dir: Path | None = None  #: the keystore of a secured run; None: throwaway keys in the run directory
    run_dir: Path | None = None  #: an empty run directory made already (``hwrom up -d``); None: a new one
    detached: bool = False  #: served by a detached supervisor (``hwrom up -d``), as its state says


class RunFailed(RuntimeError):
    pass


def new_run_dir(base: Path) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    d = base / stamp
    d.mkdir(parents=True, exist_ok=False)
    return d


def robot_ids(n: int) -> list[str]:
    width = max(2, len(str(n)))
    return [f"r{i:0{width}d}" for i in range(1, n + 1)]


def robot_args(robot_id: str, sc: Scenario, endpoint: str, run_dir: Path, opts: RunOptions,
               fixed_pose: tuple[float, float] | None = None, profile: Profile | None = None,
               voters: list[str] | None = None, secure: "SecureRun | None" = None) -> list[str]:
    """``voters``: the society's first roster (default: the scenario's first ``voters`` ids, when the robot
    is one of the scenario's ids; else none, and the first leader makes one: docs/protocol.md).
    ``secure``: the run's keys, for a secured society (its Zenoh config with the robot's certificate)."""
    if voters is None:
        ids = robot_ids(sc.robots)
        voters = ids[:sc.voters] if robot_id in ids else []
    args = ["robot_agent", "--id", robot_id, "--society", sc.society, "--connect", endpoint,
            "--lease-ms", str(opts.lease_ms), "--log-dir", str(run_dir),
            "--profile", (profile or sc.profile).model_dump_json(),
            "--norms", sc.norms.model_dump_json(),
            "--heartbeat-s", repr(sc.failure_detection.heartbeat_s),
            "--suspect-s", repr(sc.failure_detection.suspect_s)]
    if sc.web.enabled:
        args += ["--web", sc.web.model_dump_json()]
    if voters:
        args += ["--voters", ",".join(voters[:sc.voters]), "--max-voters", str(sc.voters)]
    if opts.zenoh_config:
        args += ["--zenoh-config", opts.zenoh_config]
    if secure is not None:
        args += ["--zenoh-config", secure.config_for(robot_id)]
    if fixed_pose is not None:
        args += ["--fixed-pose", f"{fixed_pose[0]},{fixed_pose[1]}"]
    w = sc.world
    args += ["--capture-pursuers", str(w.capture_count), "--capture-ring-m", str(round(0.6 * w.capture_radius, 3)),
             "--arena", f"0,0,{w.width},{w.height}"]
    if sc.idle == "wander":
        margin = 1.0
        args += ["--wander", f"{margin},{margin},{w.width - margin},{w.height - margin}"]
    return args


def world_args(sc: Scenario, endpoint: str, run_dir: Path, opts: RunOptions,
               secure: "SecureRun | None" = None) -> list[str]:
    args = ["world_server", "--connect", endpoint, "--society", sc.society, "--seed", str(sc.seed),
            "--spec-json", sc.world.model_dump_json(), "--log-dir", str(run_dir), "--lease-ms", str(opts.lease_ms)]
    if secure is not None:
        args += ["--zenoh-config", secure.config_for("world")]
    return args


Progress = Callable[[SocietyClient, str], None]
#: called on every turn of the run's loop once the tasks are submitted, and once more with
#: ``ending=True`` when the loop ends (before the processes stop): the fault harness's hook
Tick = Callable[..., None]  # (client, group, run_dir, ending: bool = False) -> None
ORG_EVERY_S = 1.0  #: how often a run samples the organisation tree for its history


def _record_org(client: SocietyClient, history: list[dict]) -> None:
    """Append the organisation tree to ``history`` if it changed since the last sample."""
    tree = assemble(client.org_nodes(timeout_s=0.5))
    if tree is None:
        return
    dumped = tree.model_dump(mode="json")
    if not history or history[-1]["tree"] != dumped:
        history.append({"t": round(client.elapsed(), 3), "levels": levels(tree), "tree": dumped})


#: snapshot periods to wait, after the end, for the world's next snapshot (at most 10 s)
SNAPSHOT_WAIT_PERIODS = 1.5


class LocalSociety:
    """A society on this machine: an embedded router, the world server and the scenario's robots, each
    robot its own process, for as long as the ``with`` block (or until :meth:`close`).

    ::

        from hwrom import LocalSociety, load_scenario, Task

        with LocalSociety(load_scenario("visit", robots=3)) as society:
            society.submit(Task(id="t1", kind="visit", params={"x": 4, "y": 4}))
            society.wait(["t1"], timeout_s=60)
            print(society.org())
        print(society.report["tasks_done"])

    The scenario's own tasks are not submitted: :func:`run_scenario` does that. Leaving the block stops
    every process the society started (by pid, robots first), merges their events into the run
    directory's ``events.jsonl`` and writes ``report.json`` (:attr:`report`). ``society.json`` in the run
    directory names the society and its router's endpoint while it runs, for ``hwrom org``, ``task`` and
    ``fault`` started elsewhere.

    Raises (on entering): RunFailed when a process exits during start-up or the robots are not all up
    within ``opts.start_timeout_s`` (everything started is stopped again first); KeystoreError for a
    secured run whose keys cannot be made or read.
    """

    def __init__(self, sc: Scenario, opts: RunOptions = RunOptions(), progress: Progress | None = None) -> None:
        self.scenario, self.opts = sc, opts
        self.keys = Keys(sc.society)
        self.run_dir = opts.run_dir if opts.run_dir is not None else new_run_dir(opts.runs_dir)
        self.stop_requested = False  #: ``hwrom down`` asked (through ``control.jsonl``)
        self._control = ControlReader(self.run_dir)
        self._acks: dict[str, dict] = {}
        self.report: dict | None = None  #: the run's report, once closed
        self.client: SocietyClient | None = None
        self.group: ProcessGroup | None = None
        self.endpoint: str | None = None
        self.org_history: list[dict] = []
        self._say = progress or (lambda c, msg: None)
        self._router: EmbeddedRouter | None = None
        self._transport: Transport | None = None
        self._injector = None
        self._started_at = datetime.now(timezone.utc)
        self._t0 = time.monotonic()

    # --- life ----------------------------------------------------------------------------------
    def start(self) -> "LocalSociety":
        """Start the router, the world and the robots; return once every robot and the world are up.

        Raises: RunFailed, as the class says; the society is closed by then.
        """
        try:
            self._start()
        except BaseException as exc:
            self.close("failed", str(exc) if isinstance(exc, RunFailed) else f"{type(exc).__name__}: {exc}",
                       stats={})
            raise
        return self

    def _start(self) -> None:
        sc, opts = self.scenario, self.opts
        ids = robot_ids(sc.robots)
        (self.run_dir / "scenario.json").write_text(sc.model_dump_json(indent=2))
        secure = None
        if opts.secure:  # raises KeystoreError, naming the member, before any process starts
            from hwrom.secure.run import SecureRun

            secure = SecureRun.prepare(self.run_dir, sc.society, ids, opts.keys_dir)
        self._router = EmbeddedRouter(lease_ms=opts.lease_ms, config_file=None,
                                      **(secure.router_kwargs() if secure else {})).__enter__()
        self.endpoint = self._router.endpoint
        net = secure.client_net(self.endpoint, opts.lease_ms) if secure else \
            NetConfig(connect=(self.endpoint,), lease_ms=opts.lease_ms, config_file=opts.zenoh_config)
        self._transport = Transport(net)
        self.client = client = SocietyClient(self._transport, self.keys, "hwrom-up")
        (self.run_dir / "society.json").write_text(json.dumps(
            {"society": sc.society, "endpoint": self.endpoint, "secure": opts.secure}))
        self.group = group = ProcessGroup(self.run_dir, spawn=opts.spawn)
        if opts.with_world:
            group.spawn("world", world_args(sc, self.endpoint, self.run_dir, opts, secure))
        for i, rid in enumerate(ids):
            pose = None if opts.with_world else (float(i), 0.0)
            group.spawn(rid, robot_args(rid, sc, self.endpoint, self.run_dir, opts, pose, secure=secure))
        self.write_state("starting")
        self._say(client, f"starting {len(ids)} robots")
        up = client.wait_for(lambda: len(client.alive_robots()) >= len(ids) and
                             (not opts.with_world or client.world_up()) or bool(group.exited()),
                             opts.start_timeout_s, poll_s=0.2)
        if group.exited():
            dead = ", ".join(f"{p.name} (exit {p.popen.returncode}, see {p.log_path})" for p in group.exited())
            raise RunFailed(f"process exited during start-up: {dead}")
        if not up:
            raise RunFailed(f"only {len(client.alive_robots())} of {len(ids)} robots came up "
                            f"within {opts.start_timeout_s:.0f} s")
        self.write_state("running")

    def close(self, result: str = "stopped", reason: str = "", org=None, stats: dict | None = None) -> dict:
        """Stop every process, merge the events, write and return the report (once; later calls return it).

        ``result`` and ``reason`` are the report's; ``org`` and ``stats`` what was read at the end (read
        here when not given and the society is up).
        """
        if self.report is not None:
            return self.report
        exit_codes: dict[str, int] = {}
        try:
            if self.client is not None and self.group is not None and org is None and stats is None \
                    and not self.group.exited():
                org, stats = assemble(self.client.org_nodes()), self.client.stats()
        finally:
            if self.group is not None:
                self.write_state("stopping")
                exit_codes = self.group.stop_all()
            if self._transport is not None:
                self._transport.close()
            if self._router is not None:
                self._router.__exit__(None, None, None)
            (self.run_dir / "society.json").unlink(missing_ok=True)
            self.write_state("down")
        events = write_merged(self.run_dir)  # every process's events, ordered by time, into events.jsonl
        report = build_report(self.scenario, self.run_dir, self._started_at, time.monotonic() - self._t0, result,
                              reason, self.client, org, stats or {}, events, exit_codes)
        report["organisation_history"] = self.org_history
        (self.run_dir / "report.json").write_text(json.dumps(report, indent=2))
        self.report = report
        return report

    def __enter__(self) -> "LocalSociety":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- what a user does with it ----------------------------------------------------------------
    def _up(self) -> SocietyClient:
        if self.client is None or self.report is not None:
            raise RuntimeError("the society is not running (use it inside its with block)")
        return self.client

    def submit(self, task: Task) -> TaskTrack:
        """Submit ``task`` (at least once, idempotent by id); its track follows its state.

        Raises: TaskRefused when it goes out of the world or into an obstacle (nothing is sent).
        """
        return self._up().submit(task)

    def wait(self, task_ids: list[str] | None = None, timeout_s: float = 60.0) -> bool:
        """Wait until the tasks named (default: every task submitted) are done or failed; True if they are."""
        client = self._up()

        def final() -> bool:
            tracks = [client.tracks[t] for t in task_ids if t in client.tracks] if task_ids else \
                list(client.tracks.values())
            return bool(tracks) and len(tracks) == len(task_ids or tracks) and all(t.final for t in tracks)

        return client.wait_for(final, timeout_s)

    def org(self, timeout_s: float = 2.0):
        """The organisation as it stands (an :class:`schemas.OrgNode` tree), or None before any leader."""
        return assemble(self._up().org_nodes(timeout_s=timeout_s))

    def events(self) -> list[dict]:
        """Every event every process of the society wrote so far, ordered by time."""
        return read_run(self.run_dir)

    def fault(self, action: str, robot: str, *, active: bool = True, value: float | None = None) -> dict:
        """Inject a fault (``kill``, ``pause``, ``resume``, ``restart``, ``actuator``, ``sensor``,
        ``battery``, ``radio``, ``partition``) as ``hwrom fault`` does, recorded in the run's history.

        Raises: FaultError for a robot this society does not have.
        """
        client = self._up()
        if self._injector is None:
            from hwrom.harness.faults import Injector
            from hwrom_net.eventlog import EventLog

            self._injector = Injector(client.t, client.keys, EventLog(self.run_dir, "harness"),
                                      pid_of=self._pid_of, restart=self._restart)
        return self._injector.inject(action, robot, active=active, value=value)

    def _pid_of(self, robot: str) -> int | None:
        procs = [p for p in (self.group.procs if self.group else []) if p.name == robot]
        return procs[-1].popen.pid if procs and procs[-1].popen.poll() is None else None

    def _restart(self, robot: str) -> int:
        assert self.group is not None
        pid = self.group.start_again(robot).popen.pid
        self.write_state("running")  # the new pid, for `hwrom fault` and `hwrom down` from elsewhere
        return pid

    # --- other terminals: the run directory's state and commands ---------------------------------
    def write_state(self, status: str) -> None:
        """Write the supervisor's state (``cluster.json``: pids, endpoint) for ``hwrom ps``, ``down``, ``fault``."""
        write_state(self.run_dir, local_state(self.run_dir, self.scenario.society, self.endpoint,
                                              self.scenario.name, status, self.group.supervisor if self.group
                                              else None, self._acks, self.opts.detached))

    def poll_control(self) -> None:
        """Act on the commands other terminals appended to ``control.jsonl`` since the last call: ``down``
        (sets :attr:`stop_requested`) and ``fault`` (injected here, through this society's own processes, so
        a restarted robot stays one of them); each answered in the state's ``acks``."""
        from hwrom.harness.faults import FaultError

        for cmd in self._control.commands():
            op, cid = cmd.get("op"), str(cmd.get("id", ""))
            if op == "down":
                self.stop_requested = True
                continue
            if op != "fault" or not cid:
                continue
            try:
                value = cmd.get("value")
                info = self.fault(str(cmd.get("action")), str(cmd.get("target")), active=bool(cmd.get("active", True)),
                                  value=float(value) if value is not None else None)
                ack = {"ok": True, **info}
            except (FaultError, ValueError, TypeError) as exc:
                ack = {"ok": False, "error": str(exc)}
            self._acks[cid] = ack
            while len(self._acks) > ACKS_KEPT:
                self._acks.pop(next(iter(self._acks)))
            self.write_state("running")


def run_scenario(sc: Scenario, opts: RunOptions = RunOptions(), progress: Progress | None = None,
                 tick: Tick | None = None) -> dict:
    """Run ``sc`` to the end: start its society, submit its tasks, wait for them (and every evader's
    capture) or its ``timeout_s``; returns the report (also written to ``<run dir>/report.json``).

    The report's ``result`` is ``"ok"`` only when every task is done.
    """
    soc = LocalSociety(sc, opts, progress)
    try:
        soc.start()
    except RunFailed:
        return soc.report
    client, group, run_dir, say = soc.client, soc.group, soc.run_dir, soc._say
    result, reason, org, stats = "failed", "", None, {}
    try:
        say(client, "submitting tasks")
        for task in sc.tasks:
            client.submit(task)
        evaders = {e.id for e in sc.world.evaders}
        deadline = time.monotonic() + sc.timeout_s

        def finished() -> bool:
            return client.all_final and evaders <= client.captured()

        last_org = 0.0
        while not finished() and time.monotonic() < deadline and not soc.stop_requested:
            client.pump(0.1)
            soc.poll_control()
            if tick is not None:
                tick(client, group, run_dir)
            say(client, "running")
            if time.monotonic() - last_org >= ORG_EVERY_S:
                last_org = time.monotonic()
                _record_org(client, soc.org_history)
        if tick is not None:
            tick(client, group, run_dir, ending=True)
        say(client, "finished")
        if opts.with_world:  # the report shows the world as it ended, not as it was up to a snapshot ago
            last = client.snapshot.step if client.snapshot is not None else -1
            client.wait_for(lambda: client.snapshot is not None and client.snapshot.step > last,
                            min(10.0, SNAPSHOT_WAIT_PERIODS / sc.world.snapshot_hz))
        tracks = list(client.tracks.values()) + list(client.discovered.values())
        if soc.stop_requested:
            reason = "stopped by `hwrom down`"
        elif not finished():
            missing = sorted(evaders - client.captured())
            reason = f"timeout after {sc.timeout_s:.0f} s: " + ", ".join(
                [f"{t.task.id} {t.state}" for t in tracks if not t.final] + [f"{e} not captured" for e in missing])
        elif all(t.state == "done" for t in tracks):
            result = "ok"
        else:
            reason = "; ".join(f"{t.task.id}: {t.rejected or t.reason}" for t in tracks if t.state != "done")
        _record_org(client, soc.org_history)
        org = assemble(client.org_nodes())
        stats = client.stats()
        client.pump(0.0)
    finally:
        report = soc.close(result, reason, org, stats)
    return report


def build_report(sc: Scenario, run_dir: Path, started: datetime, duration_s: float, result: str, reason: str,
                 client: SocietyClient | None, org, stats: dict[str, dict], events: list[dict],
                 exit_codes: dict[str, int]) -> dict:
    sent: Counter[str] = Counter()
    dropped: Counter[str] = Counter()
    refused: Counter[str] = Counter()
    kind_errors: Counter[str] = Counter()
    malformed = core_errors = 0
    final_counters = {e["robot"]: e["data"].get("counters", {}) for e in events if e.get("name") == "stopped"}
    for robot, counters in (final_counters or {r: s.get("counters", {}) for r, s in stats.items()}).items():
        for k, v in counters.items():
            if k.startswith("sent."):
                sent[k[5:]] += v
            elif k.startswith("dropped."):
                dropped[k[8:]] += v
            elif k.startswith("refused."):
                refused[k[8:]] += v
            elif k.startswith("kind_error."):
                kind_errors[k[11:]] += v
            elif k == "malformed":
                malformed += v
            elif k == "core_error":
                core_errors += v
    tasks = []
    income = {r: s.get("income", 0.0) for r, s in sorted(stats.items())}
    paid = {team: v for s in stats.values() for team, v in s.get("paid", {}).items()}
    for track in (list(client.tracks.values()) + list(client.discovered.values()) if client else []):
        tasks.append({
            "id": track.task.id, "kind": track.task.kind, "state": track.state if not track.rejected else "rejected",
            "robot": track.robot, "price": track.price, "reason": track.rejected or track.reason,
            "times_s": {k: round(v, 4) for k, v in track.times.items()},
        })
    world = None
    if client is not None and client.snapshot is not None:
        s = client.snapshot
        world = {"t": s.t, "step": s.step, "commands_applied": s.commands_applied,
                 "commands_rejected": s.commands_rejected, "malformed": s.malformed,
                 "boxes": {b.id: {"x": round(b.x, 3), "y": round(b.y, 3)} for b in s.bodies if b.kind == "box"}}
    return {
        "scenario": sc.name, "society": sc.society, "seed": sc.seed, "robots": sc.robots,
        "run_dir": str(run_dir), "started_at": started.isoformat(), "duration_s": round(duration_s, 3),
        "result": result, "reason": reason,
        "leader": client.leader if client else None, "term": client.term if client else 0,
        "tasks": tasks,
        "tasks_done": sum(t["state"] == "done" for t in tasks), "tasks_total": len(tasks),
        "messages": {"sent_by_kind": dict(sorted(sent.items())), "sent_total": sum(sent.values()),
                     "dropped": dict(sorted(dropped.items())), "malformed": malformed,
                     #: well-formed but refused: wrong sender, ``to`` or term (hostile, or stale beyond a term)
                     "refused": dict(sorted(refused.items())), "refused_total": sum(refused.values()),
                     #: task kinds (plug-ins) that raised or built what the core would not act on
                     "kind_errors": dict(sorted(kind_errors.items())),
                     #: inputs whose handling raised inside a robot (logged with the input; the robot went on)
                     "core_errors": core_errors},
        "income": income,  #: EU each robot earned (its winning prices of work done)
        "team_income": dict(sorted(paid.items())),  #: EU each team's manager paid its members
        "organisation": org.model_dump(mode="json") if org is not None else None,
        "levels": levels(org),
        "world": world,
        "world_events": [e.model_dump(mode="json") for e in (client.world_events if client else [])],
        "captured": sorted(client.captured()) if client else [],
        "events": len(events), "exit_codes": exit_codes,
    }
