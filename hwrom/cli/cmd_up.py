"""``hwrom up`` and ``hwrom demo``: a whole local run."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.live import Live
from rich.table import Table

from .client import SocietyClient
from .common import HeartbeatS, LeaseMs, SuspectS, ZenohConfig, err, fail, given, setup_logging
from .org import as_rich
from .run import RunOptions, run_scenario
from .scenario import ScenarioError, load
from schemas import OrgNode
from hwrom.view.live import ViewProcess


def _progress_table(client: SocietyClient, phase: str) -> Table:
    tracks = list(client.tracks.values()) + list(client.discovered.values())
    done = sum(t.state == "done" for t in tracks)
    table = Table(title=f"{phase}: {done}/{len(tracks)} tasks done, leader {client.leader} term {client.term}, "
                        f"{client.elapsed():.1f} s", title_justify="left")
    for col in ("task", "kind", "state", "robot", "price"):
        table.add_column(col)
    for t in tracks:
        colour = {"done": "green", "failed": "red"}.get(t.state, "yellow")
        table.add_row(t.task.id, t.task.kind, f"[{colour}]{t.rejected and 'rejected' or t.state}[/]",
                      t.robot or "-", f"{t.price:.2f}" if t.price is not None else "-")
    return table


def say_changes(client: SocietyClient, phase: str, seen: dict[str, tuple]) -> None:
    """One plain line on stderr per change (a phase, a leader, a task's state): what a pipe or a log file
    gets instead of the live table, as it happens."""
    lines = []
    if seen.get("") != (phase, client.leader, client.term):
        if seen.get("", (None,))[0] != phase:
            lines.append(phase)
        if client.leader is not None and seen.get("", (None, None))[1:] != (client.leader, client.term):
            lines.append(f"leader {client.leader} term {client.term}")
        seen[""] = (phase, client.leader, client.term)
    for t in list(client.tracks.values()) + list(client.discovered.values()):
        state = ("rejected" if t.rejected else t.state, t.robot)
        if seen.get(t.task.id) != state:
            seen[t.task.id] = state
            by = f" by {t.robot}" if t.robot else ""
            price = f" at {t.price:.2f}" if t.price is not None else ""
            lines.append(f"task {t.task.id} ({t.task.kind}) {state[0]}{by}{price}")
    for line in lines:
        print(f"{client.elapsed():7.1f} s  {line}", file=sys.stderr, flush=True)


def _run(sc, opts: RunOptions, progress, tick=None) -> dict:
    """``run_scenario``, a keystore that cannot serve the run ending it with one line (``--secure``)."""
    if not opts.secure:
        return run_scenario(sc, opts, progress, tick)
    from hwrom.secure.keystore import KeystoreError

    try:
        return run_scenario(sc, opts, progress, tick)
    except KeystoreError as exc:
        fail(f"--keys: {exc}" if opts.keys_dir else str(exc))


def run_and_report(scenario: str, robots: int | None, seed: int | None, society: str | None, as_json: bool,
                   runs_dir: Path, lease_ms: int, zenoh_config: str | None, verbose: bool,
                   heartbeat_s: float | None = None, suspect_s: float | None = None, secure: bool = False,
                   keys_dir: Path | None = None, view: bool = False) -> None:
    setup_logging(verbose)
    try:
        sc = load(scenario, robots=robots, seed=seed, society=society,
                  failure_detection={"heartbeat_s": heartbeat_s, "suspect_s": suspect_s})
    except ScenarioError as exc:
        fail(str(exc) + given(heartbeat_s=heartbeat_s, suspect_s=suspect_s))
    opts = RunOptions(runs_dir=runs_dir, lease_ms=lease_ms, zenoh_config=zenoh_config,
                      secure=secure or keys_dir is not None, keys_dir=keys_dir)
    evaders = f", {len(sc.world.evaders)} evaders" if sc.world.evaders else ""
    err.print(f"[bold]hwrom up[/] scenario [cyan]{sc.name}[/]: {sc.robots} robots, {len(sc.tasks)} tasks{evaders}, "
              f"seed {sc.seed}, society {sc.society}", soft_wrap=not err.is_terminal)
    # A terminal gets a live table; a pipe or a file (``make demo | tee``) gets the final table once,
    # and no line is wrapped mid-sentence: lines stay whole for whoever reads the log.
    wrap = not err.is_terminal
    if wrap:
        err.width = max(err.width, 200)  # a file has no width: lay the tree out whole
    last_table: list[Table] = []
    tick = ViewProcess(lambda m: err.print(m, highlight=False, soft_wrap=True)) if view else None
    if err.is_terminal:
        with Live(console=err, refresh_per_second=4, transient=False) as live:
            last = [0.0]

            def progress(client: SocietyClient, phase: str) -> None:
                if client.elapsed() - last[0] >= 0.25 or client.all_final:
                    last[0] = client.elapsed()
                    live.update(_progress_table(client, phase))

            report = _run(sc, opts, progress, tick)
    else:
        seen: dict[str, tuple] = {}

        def progress(client: SocietyClient, phase: str) -> None:
            say_changes(client, phase, seen)
            if phase == "finished":
                last_table[:] = [_progress_table(client, phase)]

        report = _run(sc, opts, progress, tick)
        for table in last_table:
            err.print(table, soft_wrap=True)
    if tick is not None:
        tick.finish(interactive=err.is_terminal)
    err.print()
    if report.get("organisation"):
        err.print(as_rich(OrgNode.model_validate(report["organisation"])), soft_wrap=wrap)
    m = report["messages"]
    err.print(f"{report['tasks_done']}/{report['tasks_total']} tasks done in {report['duration_s']:.1f} s; "
              f"{m['sent_total']} messages, {m['malformed']} malformed, {m['refused_total']} refused; "
              f"run dir {report['run_dir']}", soft_wrap=wrap, highlight=False)
    if as_json:
        print(json.dumps(report, indent=2))
    if report["result"] != "ok":
        err.print(f"[red]failed:[/] {report['reason']}", highlight=False, soft_wrap=wrap)
        raise typer.Exit(1)
    err.print("[green]every task done[/]")


def up(
    scenario: Annotated[str, typer.Option("--scenario", "-s", help="Scenario TOML file or built-in name")] = "visit",
    robots: Annotated[int | None, typer.Option("--robots", "-n", min=1, max=1000, help="Robots (overrides the file)")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="World seed (overrides the file)")] = None,
    society: Annotated[str | None, typer.Option("--society", help="Society name (overrides the file)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print only the report on stdout")] = False,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where run directories go")] = Path("runs"),
    lease_ms: LeaseMs = 1000,
    heartbeat_s: HeartbeatS = None,
    suspect_s: SuspectS = None,
    zenoh_config: ZenohConfig = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    secure: Annotated[bool, typer.Option("--secure", help="Mutual TLS and the society's access control on every "
                                         "link; without --keys, throwaway keys in the run directory")] = False,
    keys_dir: Annotated[Path | None, typer.Option("--keys", help="A keystore (hwrom keys init) for a secured "
                                                  "run; implies --secure")] = None,
    view: Annotated[bool, typer.Option("--view", help="Serve the run to a browser (hwrom view) and print the URL")]
    = False,
    detach: Annotated[bool, typer.Option("--detach", "-d", help="Leave the society running, served by a detached "
                                         "supervisor, until `hwrom down RUN_DIR`; print its run dir and endpoint")]
    = False,
) -> None:
    """Start a router, the world and N robots; run the scenario's tasks; write runs/<time>/report.json."""
    if detach:
        if secure or keys_dir is not None or view:
            fail("--detach does not take --secure, --keys or --view (run those in the foreground)")
        up_detached(scenario, robots, seed, society, as_json, runs_dir, lease_ms, zenoh_config, heartbeat_s,
                    suspect_s)
        return
    run_and_report(scenario, robots, seed, society, as_json, runs_dir, lease_ms, zenoh_config, verbose,
                   heartbeat_s, suspect_s, secure, keys_dir, view)


def up_detached(scenario: str, robots: int | None, seed: int | None, society: str | None, as_json: bool,
                runs_dir: Path, lease_ms: int, zenoh_config: str | None, heartbeat_s: float | None,
                suspect_s: float | None, start_timeout_s: float = 60.0) -> None:
    """``hwrom up -d``: the society's supervisor runs detached (:mod:`hwrom.cli.detach`); return once it is up."""
    from . import detach
    from .cluster import SUPERVISOR_LOG
    from .run import new_run_dir

    try:
        sc = load(scenario, robots=robots, seed=seed, society=society,
                  failure_detection={"heartbeat_s": heartbeat_s, "suspect_s": suspect_s})
    except ScenarioError as exc:
        fail(str(exc) + given(heartbeat_s=heartbeat_s, suspect_s=suspect_s))
    run_dir = new_run_dir(runs_dir)
    (run_dir / "scenario.json").write_text(sc.model_dump_json(indent=2))
    proc = detach.start(run_dir, lease_ms, zenoh_config, start_timeout_s)
    state = detach.wait_up(run_dir, proc, start_timeout_s + 30.0)
    if state is None:
        if proc.poll() is None:  # not up in time: nothing of it is left running
            from .cluster import read_state
            from .runstate import stop_run

            stop_run(run_dir, read_state(run_dir) or {"supervisor": {"pid": proc.pid}}, 10.0)
        fail(f"the society did not come up; see {run_dir / SUPERVISOR_LOG}", 1)
    info = {"run_dir": str(run_dir), "society": sc.society, "endpoint": state["endpoint"],
            "pid": state["supervisor"]["pid"], "robots": sc.robots}
    err.print(f"society {sc.society} up: {sc.robots} robots, router {state['endpoint']}, run dir {run_dir}, "
              f"supervisor pid {proc.pid}; `hwrom down {run_dir}` stops it", highlight=False, soft_wrap=True)
    if as_json:
        print(json.dumps(info))


def demo(
    as_json: Annotated[bool, typer.Option("--json", help="Print only the report on stdout")] = False,
    runs_dir: Annotated[Path, typer.Option("--runs-dir")] = Path("runs"),
) -> None:
    """The built-in demo: pursuit-evasion, 12 robots capture 3 evaders (what `make demo` runs)."""
    run_and_report("pursuit", None, None, None, as_json, runs_dir, 1000, None, False)
