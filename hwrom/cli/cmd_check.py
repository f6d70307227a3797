"""``hwrom check RUN_DIR``: check a run's history against the harness's invariants."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from hwrom.harness.check import Limits
from hwrom.harness.report import history_report
from hwrom_net.eventlog import event_files, read_run, MERGED

from .common import err, fail


def witness_line(e: dict, t0: float) -> str:
    d = e.get("data") or {}
    brief = " ".join(f"{k}={d[k]}" for k in ("task", "team", "leader", "holder", "manager", "robot", "action",
                                             "target", "reason") if k in d)
    return f"+{float(e['ts']) - t0:.3f} s {e.get('robot')} {e.get('name')} term {e.get('term', 0)} {brief}".rstrip()


def print_report(report: dict, out: Console = err) -> None:
    """The report for a person, on ``out`` (stderr unless told: ``hwrom check`` gives it stdout)."""
    err = out  # every line below goes to ``out``
    t0 = report.get("start_ts", 0.0)
    status = "[green]ok[/]" if report["ok"] else f"[red]{report['violations_total']} violation(s)[/]"
    # every "+N s" below counts from the history's first event
    err.print(f"{report['events']} events from {len(report['sources'])} sources over {report['span_s']:.1f} s: "
              f"{status}", highlight=False)
    for name, n in report["violations"].items():
        err.print(f"  {name:22} {n}", highlight=False)
    for v in report["violation_details"]:
        err.print(f"[red]{v['invariant']}[/] at +{v['at_s']:.3f} s: {v['message']}", highlight=False)
        for w in v["witnesses"]:
            err.print(f"    {witness_line(w, t0)}", highlight=False)
    if report.get("settled_double_holdings"):
        err.print(f"{report['settled_double_holdings']} overlap(s) settled within {report['limits']['settle_s']:g} s "
                  "(no violation: a task awarded twice, or a stale leader that learned):", highlight=False)
        for v in report["settled_details"][:5]:
            err.print(f"  at +{v['at_s']:.3f} s: {v['message']}", highlight=False)
    if report.get("orphans_pending_at_end"):
        err.print(f"{report['orphans_pending_at_end']} orphan(s) too close to the end to judge", highlight=False)
    for f in report["faults"]:
        det = "not detected" if f["detect_s"] is None else f"detected in {f['detect_s'] * 1e3:.1f} ms"
        rec = "not recovered" if f["recover_s"] is None else f"recovered in {f['recover_s'] * 1e3:.1f} ms"
        if f.get("kept"):  # (old reports have no "kept")
            rec += f", kept {', '.join(f['kept'])} through it"
        roles = f["roles"]
        what = ", ".join([f"society leader" for _ in roles["society_leader_terms"][:1]] +
                         [f"leads {t}" for t in roles["teams"]] + [f"holds {t}" for t in roles["held"]]) or "idle"
        err.print(f"fault at +{f['at_s']:.3f} s: {f['action']} {f['target']} ({what}): {det}, {rec}", highlight=False)


def check(
    run_dir: Annotated[Path, typer.Argument(help="A run directory (runs/<time>/) with *.events.jsonl files")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON on stdout")] = False,
    settle_s: Annotated[float, typer.Option("--settle-s", min=0.0, help="Two live holders of a task tolerated "
                                            "this long, s")] = Limits.settle_s,
    reaward_s: Annotated[float, typer.Option("--reaward-s", min=0.001, help="An orphaned task must be taken up "
                                             "again within this, s")] = Limits.reaward_s,
) -> None:
    """Check a run's history (every process's events, and the faults the harness injected): the report on
    stdout (or ``--json``); exit 1 on a violation."""
    if not run_dir.is_dir():
        fail(f"run directory {run_dir}: no such directory")
    if not event_files(run_dir) and not (run_dir / MERGED).is_file():
        fail(f"run directory {run_dir}: no *.events.jsonl files (is it a run directory?)")
    events = read_run(run_dir)
    report = history_report(events, Limits(settle_s=settle_s, reaward_s=reaward_s))
    report["run_dir"] = str(run_dir)
    if as_json:
        print(json.dumps(report, indent=2))
    else:
        print_report(report, Console(width=None if sys.stdout.isatty() else 200, soft_wrap=True))
    if not report["ok"]:
        raise typer.Exit(1)
