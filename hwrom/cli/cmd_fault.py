"""``hwrom fault ...``: inject one fault into a running society (and record it for ``hwrom check``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hwrom.harness.faults import FaultError, Injector, find_robot_processes
from hwrom_net.eventlog import EventLog
from hwrom_net.transport import Transport

from .common import Connect, KeysDir, LeaseMs, Member, Society, ZenohConfig, err, fail, keys_for, net_for, refused

app = typer.Typer(help="Inject a fault into a running society: a signal to a robot process, or a world fault.",
                  no_args_is_help=True)

Robot = Annotated[str, typer.Argument(help="Robot id, e.g. r03")]
#: without --connect (and HWROM_CONNECT), a robot running on this machine is reached through its own router
RunDir = Annotated[Path | None, typer.Option("--run-dir", help="Record the fault in this run directory "
                                             "(default: the robot's --log-dir, when it has one)")]


def _inject(action: str, robot: str, society: str, connect: list[str], lease_ms: int, zenoh_config: str | None,
            run_dir: Path | None, active: bool = True, value: float | None = None, keys_dir: Path | None = None,
            member: str = "cli") -> None:
    keys = keys_for(society)
    found = find_robot_processes(robot, keys.society)
    if not connect and found and found[0].option("--connect"):
        connect = [found[0].option("--connect")]  # the router the robot itself uses (an `hwrom up` run's)
    if run_dir is None:
        log_dir = found[0].option("--log-dir") if found else None
        run_dir = Path(found[0].cwd or ".", log_dir) if log_dir else None
    if run_dir is not None and not run_dir.is_dir():
        raise typer.BadParameter(f"{run_dir} is not a directory", param_hint="--run-dir")
    if not connect and not found:
        fail(f"unknown robot {robot} in society {keys.society}: no process `python -m robot_agent --id {robot} "
             f"--society {keys.society}` on this machine (give --connect to reach a society's router)")
    net = net_for(connect, lease_ms, zenoh_config, keys_dir, member, keys.society)
    try:
        transport = Transport(net)
    except Exception as exc:  # noqa: BLE001 - the transport's own error type stays inside hwrom_net
        refused(net, exc, keys_dir, member)
    log = EventLog(run_dir, "harness") if run_dir is not None else None
    try:
        info = Injector(transport, keys, log).inject(action, robot, active=active, value=value)
    except FaultError as exc:
        fail(str(exc))
    finally:
        transport.close()
        if log is not None:
            log.close()
    what = {"kill": "SIGKILL sent", "pause": "SIGSTOP sent", "resume": "SIGCONT sent"}.get(action)
    if action == "restart":
        what = f"killed and started again as pid {info['new_pid']}"
    elif what is None:
        what = f"{action} fault {'on' if active else 'off'}" + (f" (value {value:g})" if value is not None else "")
    where = f"; recorded in {run_dir}/harness.events.jsonl" if run_dir is not None else ""
    pid = f" (pid {info['pid']})" if "pid" in info else ""
    err.print(f"{robot}{pid}: {what}{where}", highlight=False)


def _signal_command(action: str, doc: str):
    def command(robot: Robot, society: Society = "default", connect: Connect = [], lease_ms: LeaseMs = 1000,
                zenoh_config: ZenohConfig = None, run_dir: RunDir = None, keys_dir: KeysDir = None,
                member: Member = "cli") -> None:
        _inject(action, robot, society, connect, lease_ms, zenoh_config, run_dir, keys_dir=keys_dir, member=member)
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
                keys_dir: KeysDir = None, member: Member = "cli") -> None:
        _inject(fault, robot, society, connect, lease_ms, zenoh_config, run_dir, active=not off, value=value,
                keys_dir=keys_dir, member=member)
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
