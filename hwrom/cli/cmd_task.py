"""``hwrom task submit/list/status/cancel``: the tasks of a running society."""

from __future__ import annotations

import json
import os
import secrets
import time
from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError
from rich.table import Table

from robot_agent.kinds import kind_of
from schemas import Task

from .attach import Run, resolve
from .client import TaskRefused
from .common import (DEFAULT_CONNECT, Connect, KeysDir, LeaseMs, Member, Society, ZenohConfig, err, fail, keys_for,
                     net_for, open_client_or_fail)

app = typer.Typer(help="Tasks of a running society.", no_args_is_help=True)
CANCEL_AGAIN_S = 1.0  #: s, a cancel not answered is sent again this often


def _param(raw: str) -> tuple[str, object]:
    if "=" not in raw:
        raise typer.BadParameter(f"{raw!r}: expected NAME=VALUE", param_hint="--param")
    name, value = raw.split("=", 1)
    try:
        return name, json.loads(value)
    except ValueError:
        return name, value


@app.command()
def submit(
    task_id: Annotated[str, typer.Option("--id", help="Task id (resubmitting the same task is harmless; the "
                                         "same id with other params is refused)")],
    kind: Annotated[str, typer.Option("--kind", help="Task kind, e.g. visit")] = "visit",
    param: Annotated[list[str], typer.Option("--param", "-p", help="NAME=VALUE, value as JSON (repeatable)")] = [],
    reward: Annotated[float, typer.Option("--reward", min=0)] = 1.0,
    deadline_s: Annotated[float | None, typer.Option("--deadline-s", min=0.001)] = None,
    wait: Annotated[bool, typer.Option("--wait/--no-wait", help="Also wait until it is done or failed")] = False,
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=0.1)] = 10.0,
    society: Society = "default",
    connect: Connect = DEFAULT_CONNECT,
    lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None,
    keys_dir: KeysDir = None,
    member: Member = "cli",
    run: Run = None,
) -> None:
    """Submit a task; exits 0 once a society leader accepted it (or it finished, with --wait)."""
    society, connect, _ = resolve(run, society, connect)
    try:
        task = Task(id=task_id, kind=kind, params=dict(_param(p) for p in param), reward=reward, deadline_s=deadline_s)
        kind_of(task).params(task)
    except ValidationError as exc:
        e = exc.errors()[0]
        fail(f"field {'.'.join(str(p) for p in e['loc'])}: {e['msg']}")
    except (KeyError, ValueError) as exc:
        fail(str(exc.args[0] if isinstance(exc, KeyError) else exc))
    # the client's own id names its inbox key: short and unique per run, whatever the task id is
    client_id = f"cli-{os.getpid()}-{secrets.token_hex(4)}"
    net = net_for(connect, lease_ms, zenoh_config, keys_dir, member, keys_for(society).society)
    transport, client = open_client_or_fail(net, keys_for(society), client_id, keys_dir, member)
    try:
        try:
            track = client.submit(task)  # checked against the running world's walls and obstacles first
        except TaskRefused as exc:
            fail(f"field {exc}")
        if not client.wait_for(lambda: track.accepted or track.rejected is not None, timeout_s):
            fail(f"task {task_id} was not accepted within {timeout_s:.1f} s: no society leader answered", 1)
        if track.rejected is not None:
            fail(f"task {task_id} rejected: {track.rejected}", 1)
        err.print(f"task {task_id} accepted by leader {client.leader or '?'}")
        if wait:
            if not client.wait_for(lambda: track.final, timeout_s):
                fail(f"task {task_id} still {track.state} after {timeout_s:.1f} s", 1)
            print(json.dumps({"id": task_id, "state": track.state, "robot": track.robot, "reason": track.reason}))
            if track.state != "done":
                raise typer.Exit(1)
    finally:
        transport.close()


def _tasks(society: str, connect: list[str], lease_ms: int, zenoh_config: str | None, keys_dir: Path | None,
           member: str, timeout_s: float) -> tuple[str, list[dict]]:
    """The leader's id and its list of the society's tasks (a one-line error when no leader answers)."""
    net = net_for(connect, lease_ms, zenoh_config, keys_dir, member, keys_for(society).society)
    transport, client = open_client_or_fail(net, keys_for(society), f"cli-{os.getpid()}-{secrets.token_hex(4)}",
                                            keys_dir, member)
    try:
        leader, tasks = client.leader_tasks(timeout_s)
    finally:
        transport.close()
    if tasks is None:
        fail(f"no society leader of {society} answered within {timeout_s:.1f} s", 1)
    return leader, tasks


def _table(tasks: list[dict]) -> Table:
    t = Table(title_justify="left")
    for col in ("task", "kind", "state", "robot", "price", "reason"):
        t.add_column(col)
    for r in tasks:
        t.add_row(str(r.get("id")), str(r.get("kind")), str(r.get("state")), r.get("robot") or "-",
                  f"{r['price']:.2f}" if isinstance(r.get("price"), (int, float)) else "-", r.get("reason") or "")
    return t


@app.command("list")
def list_(
    as_json: Annotated[bool, typer.Option("--json", help="The list as JSON on stdout")] = False,
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=0.1)] = 2.0,
    society: Society = "default", connect: Connect = DEFAULT_CONNECT, lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None, keys_dir: KeysDir = None, member: Member = "viewer", run: Run = None,
) -> None:
    """The society's tasks as its leader knows them: id, kind, state, robot, price, reason."""
    society, connect, _ = resolve(run, society, connect)
    leader, tasks = _tasks(society, connect, lease_ms, zenoh_config, keys_dir, member, timeout_s)
    if as_json:
        print(json.dumps({"leader": leader, "tasks": tasks}, indent=2))
        return
    err.print(f"{len(tasks)} tasks (leader {leader})")
    if tasks:
        err.print(_table(tasks))


@app.command()
def status(
    task_id: Annotated[str, typer.Argument(metavar="ID", help="Task id")],
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=0.1)] = 2.0,
    society: Society = "default", connect: Connect = DEFAULT_CONNECT, lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None, keys_dir: KeysDir = None, member: Member = "viewer", run: Run = None,
) -> None:
    """One task's state as the society leader knows it (JSON on stdout); exit 1 if it has no such task."""
    society, connect, _ = resolve(run, society, connect)
    _, tasks = _tasks(society, connect, lease_ms, zenoh_config, keys_dir, member, timeout_s)
    row = next((r for r in tasks if r.get("id") == task_id), None)
    if row is None:
        fail(f"no task {task_id} in society {society} ({len(tasks)} tasks: `hwrom task list`)", 1)
    print(json.dumps(row))


@app.command()
def cancel(
    task_id: Annotated[str, typer.Argument(metavar="ID", help="Task id")],
    reason: Annotated[str, typer.Option("--reason", help="Why (shown in its status)")] = "",
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=0.1)] = 10.0,
    society: Society = "default", connect: Connect = DEFAULT_CONNECT, lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None, keys_dir: KeysDir = None, member: Member = "cli", run: Run = None,
) -> None:
    """Cancel a task: the society leader fails it and withdraws it from its robot; exits 0 once it says so."""
    if len(reason) > 200:
        raise typer.BadParameter("at most 200 characters", param_hint="--reason")
    society, connect, _ = resolve(run, society, connect)
    net = net_for(connect, lease_ms, zenoh_config, keys_dir, member, keys_for(society).society)
    transport, client = open_client_or_fail(net, keys_for(society), f"cli-{os.getpid()}-{secrets.token_hex(4)}",
                                            keys_dir, member)
    try:
        def answered() -> bool:
            return task_id in client.refusals or any(
                s.task_id == task_id and s.team == "society" and s.state == "failed" for _, s in client.statuses)

        deadline = time.monotonic() + timeout_s
        while not answered() and time.monotonic() < deadline:  # at least once: a lost cancel is sent again
            client.cancel(task_id, reason)
            client.wait_for(answered, min(CANCEL_AGAIN_S, max(0.0, deadline - time.monotonic())))
    finally:
        transport.close()
    if task_id in client.refusals:
        fail(f"task {task_id} not cancelled: {client.refusals[task_id]}", 1)
    if not answered():
        fail(f"task {task_id} was not cancelled within {timeout_s:.1f} s: no society leader answered", 1)
    err.print(f"task {task_id} cancelled")
