"""``hwrom fault ...``: inject one fault into a running society (and record it for ``hwrom check``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from hwrom.harness.faults import PROCESS_ACTIONS, FaultError, Injector
from hwrom_net.eventlog import EventLog
from hwrom_net.transport import Transport

from .attach import Run, resolve
from .cluster import no_replica, read_state, send
from .common import (DEFAULT_CONNECT, Connect, KeysDir, LeaseMs, Member, Society, ZenohConfig, err, fail, keys_for,
                     net_for, refused)
from .runstate import SOCIETY_FILE, ask, pid_in_state

SUPERVISOR_ANSWER_S = 20.0  #: how long a fault waits for the run's supervisor to act on it
#: events files of a run directory that are not a robot's
NOT_ROBOTS = frozenset({"world", "harness", "client", "supervisor"})


def robots_in(run_dir: Path) -> set[str]:
    """The robots that wrote events into ``run_dir`` (``<id>.events.jsonl``): its own evidence of who ran."""
    return {p.name.removesuffix(".events.jsonl") for p in run_dir.glob("*.events.jsonl")} - NOT_ROBOTS

app = typer.Typer(help="Inject a fault into a running society: a signal to a robot process, or a world fault.",
                  no_args_is_help=True)

Robot = Annotated[str, typer.Argument(help="Robot id, e.g. r03")]
RunDir = Annotated[Path | None, typer.Option("--run-dir", help="Record the fault in this run directory "
                                             "(default: the robot's --log-dir, when it has one)")]


def _inject(action: str, robot: str, society: str, connect: list[str], lease_ms: int, zenoh_config: str | None,
            run_dir: Path | None, active: bool = True, value: float | None = None, keys_dir: Path | None = None,
            member: str = "cli", run: Path | None = None) -> None:
    if run is None and not connect and run_dir is not None and (run_dir / SOCIETY_FILE).is_file():
        run = run_dir  # the run directory of a live society (`hwrom view --allow-faults` on one): reach it there
    society, connect, found = resolve(run, society, connect)
    if run_dir is not None and not run_dir.is_dir():
        raise typer.BadParameter(f"{run_dir} is not a directory", param_hint="--run-dir")
    state = found.state if found is not None else None
    if found is not None:
        run_dir = run_dir or found.run_dir
    if state is not None and state.get("kind") == "up":
        # the run's own supervisor injects it: a robot it restarts stays one of its processes
        info = ask(found.run_dir, "fault", SUPERVISOR_ANSWER_S, action=action, target=robot, active=active,
                   value=value)
        if info is None:
            fail(f"the supervisor of {found.run_dir} did not answer within {SUPERVISOR_ANSWER_S:.0f} s", 1)
        if not info.get("ok"):
            fail(str(info.get("error")))
        _say(action, robot, info, active, value, found.run_dir)
        return
    if state is not None and action in ("kill", "restart", "pause", "resume"):
        _cluster_control(found.run_dir, state, action, robot)
        return
    known = robots_in(run_dir) if found is None and run_dir is not None else set()
    if known and robot not in known:  # a finished run's directory (a replayed view): no router to ask
        fail(f"unknown robot {robot} in {run_dir} (its robots: {', '.join(sorted(known))})")
    keys = keys_for(society)
    connect = list(connect or DEFAULT_CONNECT)
    net = net_for(connect, lease_ms, zenoh_config, keys_dir, member, keys.society)
    try:
        transport = Transport(net)
    except Exception as exc:  # noqa: BLE001 - the transport's own error type stays inside hwrom_net
        refused(net, exc, keys_dir, member)
    log = None
    try:
        pid_of = (lambda r: pid_in_state(state, r)) if state is not None else None
        injector = Injector(transport, keys, None, pid_of=pid_of, run_dir=run_dir)
        if run_dir is None:  # recorded in the robot's own run directory
            try:
                _, proc = injector.process(robot)
                run_dir = proc.log_dir() if proc is not None else injector.run_dir
            except FaultError:
                if action in PROCESS_ACTIONS:
                    raise
                run_dir = injector.run_dir  # a world fault needs no process here (the world says if it is unknown)
        log = injector.log = EventLog(run_dir, "harness") if run_dir is not None else None
        info = injector.inject(action, robot, active=active, value=value)
    except FaultError as exc:
        fail(str(exc))
    finally:
        transport.close()
        if log is not None:
            log.close()
    _say(action, robot, info, active, value, run_dir)


def _say(action: str, robot: str, info: dict, active: bool, value: float | None, run_dir: Path | None) -> None:
    what = {"kill": "SIGKILL sent", "pause": "SIGSTOP sent", "resume": "SIGCONT sent"}.get(action)
    if action == "restart":
        what = f"killed and started again as pid {info['new_pid']}"
    elif what is None:
        what = f"{action} fault {'on' if active else 'off'}" + (f" (value {value:g})" if value is not None else "")
    where = f"; recorded in {run_dir}/harness.events.jsonl" if run_dir is not None else ""
    pid = f" (pid {info['pid']})" if "pid" in info else ""
    err.print(f"{robot}{pid}: {what}{where}", highlight=False)


def _cluster_control(run_dir: Path, state: dict, action: str, robot: str) -> None:
    """A cluster's robot is killed, restarted, paused and resumed by the cluster's supervisor: a killed robot is a
    crash its restart policy answers, a restarted one keeps one process of its id (stopped before it starts again),
    and a paused one is not killed by its health check (nor a resume sent elsewhere)."""
    rows = [r for r in state.get("replicas", []) if r.get("id") == robot or r.get("name") == robot]
    if not rows and "." in robot:
        fail(no_replica(robot))
    if not rows:
        fail(f"unknown robot {robot} in cluster {state.get('name')} (have: "
             f"{', '.join(sorted(r.get('id') or r['name'] for r in state.get('replicas', [])))})")
    name, old = rows[0]["name"], rows[0].get("pid")
    if action == "kill" and (rows[0].get("state") != "running" or old is None):
        fail(f"kill {robot}: not running (state {rows[0].get('state')}); `hwrom cluster start {name}` starts it")
    t0 = time.time()
    send(run_dir, action, target=name)

    def done(r: dict) -> bool:
        if action == "kill":  # gone, or already answered by its restart policy
            return r.get("state") != "running" or r.get("pid") != old
        if r.get("state") != "running":
            return False
        if action == "restart":
            return r.get("pid") not in (None, old) and r.get("started_at", 0) >= t0
        return r.get("pid") == old and bool(r.get("paused")) == (action == "pause")

    deadline = time.monotonic() + SUPERVISOR_ANSWER_S
    while time.monotonic() < deadline:
        now = read_state(run_dir) or {}
        row = next((r for r in now.get("replicas", []) if r["name"] == name), {})
        if now.get("updated_at", 0) >= t0 and done(row):
            what = {"kill": "SIGKILL sent by the cluster's supervisor (its restart policy applies)",
                    "restart": f"restarted by the cluster's supervisor as pid {row['pid']}",
                    "pause": "SIGSTOP sent by the cluster's supervisor",
                    "resume": "SIGCONT sent by the cluster's supervisor"}[action]
            log = EventLog(run_dir, "harness")  # for `hwrom check` of the cluster's run
            try:
                log.write_at(t0, "fault", action=action, target=robot, pid=old,
                             **({"new_pid": row["pid"]} if action == "restart" else {}))
            finally:
                log.close()
            err.print(f"{robot} (pid {old}): {what}; recorded in {run_dir}/harness.events.jsonl", highlight=False)
            return
        time.sleep(0.2)
    fail(f"{action} {robot}: the cluster's supervisor did not within {SUPERVISOR_ANSWER_S:.0f} s "
         f"(see `hwrom cluster logs supervisor`)", 1)


def _signal_command(action: str, doc: str):
    def command(robot: Robot, society: Society = "default", connect: Connect = [], lease_ms: LeaseMs = 1000,
                zenoh_config: ZenohConfig = None, run_dir: RunDir = None, keys_dir: KeysDir = None,
                member: Member = "cli", run: Run = None) -> None:
        _inject(action, robot, society, connect, lease_ms, zenoh_config, run_dir, keys_dir=keys_dir, member=member,
                run=run)
    command.__doc__ = doc
    command.__name__ = action
    return command


def _world_command(fault: str, doc: str):
    def command(robot: Robot, society: Society = "default", connect: Connect = [], lease_ms: LeaseMs = 1000,
                zenoh_config: ZenohConfig = None, run_dir: RunDir = None,
                value: Annotated[float | None, typer.Option("--value", help="battery: level to drain to (0..1); "
                                                            "sensor: noise std-dev, m; partition: the radio "
                                                            "group (default 1)")] = None,
                off: Annotated[bool, typer.Option("--off", help="Turn the fault off (repair)")] = False,
                keys_dir: KeysDir = None, member: Member = "cli", run: Run = None) -> None:
        _inject(fault, robot, society, connect, lease_ms, zenoh_config, run_dir, active=not off, value=value,
                keys_dir=keys_dir, member=member, run=run)
    command.__doc__ = doc
    command.__name__ = fault
    return command


for _action, _doc in (("kill", "SIGKILL the robot's process (a crash)."),
                      ("pause", "SIGSTOP the robot's process (a freeze; `resume` ends it)."),
                      ("resume", "SIGCONT a paused robot."),
                      ("restart", "SIGKILL the robot, then start it again with the same id and arguments.")):
    app.command(_action)(_signal_command(_action, _doc))
for _fault, _doc in (("actuator", "The world stops moving the robot's body (--off repairs it)."),
                     ("sensor", "The world makes the robot's sensing noisy (--value: noise std-dev, m)."),
                     ("battery", "The world drains the robot's battery to --value (default 0)."),
                     ("radio", "The robot's radio goes silent (the world's radio model)."),
                     ("partition", "The robot's radio reaches only robots of its radio group (--value, default 1; "
                                   "the others are group 0); --off heals it.")):
    app.command(_fault)(_world_command(_fault, _doc))
