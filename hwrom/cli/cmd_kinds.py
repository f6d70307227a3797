"""``hwrom kinds``: the task kinds this installation knows, built in or from a plug-in, and where from."""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.table import Table

from robot_agent.kinds import DEFAULT_KINDS
from robot_agent.kinds.installed import load_installed

from hwrom.harness.nemesis import installed as installed_nemeses

from .common import err
from .scenario import installed


def kinds(as_json: Annotated[bool, typer.Option("--json", help="The list as JSON on stdout")] = False) -> None:
    """List every task kind (built in, or from an installed package's ``hwrom.kinds`` entry point), the
    scenarios and nemeses installed packages bring (``hwrom.scenarios``, ``hwrom.nemeses``), and each
    plug-in that failed to load."""
    report = load_installed()
    source = {k.kind: f"plug-in {k.entry_point} (from {k.dist})" for k in report.loaded}
    rows = [{"kind": k.name, "skill": k.skill, "source": source.get(k.name, f"built in ({type(k).__module__})")}
            for k in DEFAULT_KINDS]
    scenarios = [{"scenario": name, "file": str(f), "source": src} for name, (f, src) in installed().items()]
    nemeses = [{"nemesis": name, "file": str(f), "source": src} for name, (f, src) in installed_nemeses().items()]
    broken = [str(b) for b in report.broken]
    if as_json:
        print(json.dumps({"kinds": rows, "scenarios": scenarios, "nemeses": nemeses, "broken": broken}, indent=2))
        return
    table = Table(title="task kinds", title_justify="left")
    for col in ("kind", "skill", "source"):
        table.add_column(col)
    for r in rows:
        table.add_row(r["kind"], r["skill"], r["source"])
    out = err if err.is_terminal else None
    if out is None:  # a pipe: one plain line each, never wrapped
        for r in rows:
            print(f"{r['kind']}\t{r['skill']}\t{r['source']}")
        for s in scenarios:
            print(f"scenario {s['scenario']}\t{s['file']}\t{s['source']}")
        for n in nemeses:
            print(f"nemesis {n['nemesis']}\t{n['file']}\t{n['source']}")
    else:
        out.print(table)
        for s in scenarios:
            out.print(f"scenario {s['scenario']}: {s['file']} ({s['source']})", highlight=False)
        for n in nemeses:
            out.print(f"nemesis {n['nemesis']}: {n['file']} ({n['source']})", highlight=False)
    for line in broken:
        err.print(f"[yellow]warning:[/] {line}", highlight=False, soft_wrap=True)
