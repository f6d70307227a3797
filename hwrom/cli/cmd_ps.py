"""``hwrom ps`` and ``hwrom down``: the societies running on this machine, from their run directories.

Both read the supervisor's state (:mod:`hwrom.cli.runstate`) that ``hwrom up`` (foreground or
``-d``) and ``hwrom cluster up`` keep in their run directories: one lifecycle for both.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from .common import err, fail
from .runstate import RunStateError, find_run, live_runs, stop_run

RunsDir = Annotated[Path, typer.Option("--runs-dir", help="Where run directories go")]
table_out = Console(stderr=True, width=None if err.is_terminal else 160)
SERVICES = ("router", "world")


def _age(started: float) -> str:
    s = int(max(0.0, time.time() - started))
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def _row(run_dir: Path, state: dict) -> dict:
    robots = [r for r in state.get("replicas", []) if r.get("service", r.get("name")) not in SERVICES]
    running = [r for r in robots if r.get("state") == "running"]
    started = min([r.get("started_at") or time.time() for r in state.get("replicas", [])] or [time.time()])
    return {"run_dir": str(run_dir), "kind": "cluster" if state.get("kind", "cluster") == "cluster" else "up",
            "society": state.get("society"), "endpoint": state.get("endpoint"), "pid": state["supervisor"]["pid"],
            "robots": len(running), "robots_total": len(robots), "age_s": round(time.time() - started, 1),
            "status": state.get("status")}


def ps(
    runs_dir: RunsDir = Path("runs"),
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object per society, as a list on stdout")] = False,
) -> None:
    """The societies running here (`hwrom up`, `up -d`, `cluster up`): run dir, society, endpoint, pid,
    robots running, age."""
    rows = [_row(d, s) for d, s in live_runs(runs_dir)]
    if as_json:
        print(json.dumps(rows, indent=2))
        return
    if not rows:
        err.print(f"no society running under {runs_dir}")
        return
    t = Table(title_justify="left")
    for col in ("run dir", "kind", "society", "endpoint", "pid", "robots", "age"):
        t.add_column(col)
    for r in rows:
        t.add_row(r["run_dir"], r["kind"], r["society"] or "-", r["endpoint"] or "-", str(r["pid"]),
                  f"{r['robots']}/{r['robots_total']}", _age(time.time() - r["age_s"]))
    table_out.print(t)


def down(
    target: Annotated[str, typer.Argument(metavar="RUN_DIR|SOCIETY", help="A run directory, or the name of a "
                                          "society running under --runs-dir")],
    runs_dir: RunsDir = Path("runs"),
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=1, help="How long the supervisor has to stop "
                                             "before it is killed")] = 30.0,
) -> None:
    """Stop a running society: its supervisor stops every process; whatever of the run is left is killed by pid."""
    try:
        run_dir, state = find_run(target, runs_dir)
    except RunStateError as exc:
        fail(str(exc))
    n, killed = stop_run(run_dir, state, timeout_s)
    err.print(f"society {state.get('society')} down (run dir {run_dir}): {n} processes stopped"
              + (f", {len(killed)} leftovers killed" if killed else ""), highlight=False, soft_wrap=True)
