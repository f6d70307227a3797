"""``hwrom task submit``: give a task to a running society and wait until it is accepted."""

from __future__ import annotations

import json
import os
import secrets
from typing import Annotated

import typer
from pydantic import ValidationError

from robot_agent.kinds import kind_of
from schemas import Task

from .client import TaskRefused
from .common import (DEFAULT_CONNECT, Connect, KeysDir, LeaseMs, Member, Society, ZenohConfig, err, fail, keys_for,
                     net_for, open_client_or_fail)

app = typer.Typer(help="Tasks of a running society.", no_args_is_help=True)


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
    task_id: Annotated[str, typer.Option("--id", help="Task id (resubmitting the same id is harmless)")],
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
) -> None:
    """Submit a task; exits 0 once a society leader accepted it (or it finished, with --wait)."""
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
