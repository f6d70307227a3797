"""``hwrom bench auction`` and ``hwrom bench world``: numbers printed and written as JSON."""

from __future__ import annotations

import json
import platform
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from .common import err

app = typer.Typer(help="Benchmarks: print numbers and write JSON.", no_args_is_help=True)


def _counts(raw: str) -> list[int]:
    try:
        counts = [int(x) for x in raw.split(",") if x.strip()]
    except ValueError:
        raise typer.BadParameter(f"{raw!r}: expected comma-separated integers", param_hint="--robots") from None
    if not counts or any(c < 1 or c > 5000 for c in counts):
        raise typer.BadParameter(f"{raw!r}: counts must be 1..5000", param_hint="--robots")
    return counts


def _emit(name: str, result: dict, as_json: bool, out: Path | None, columns: list[str]) -> None:
    result = {"benchmark": name, "at": datetime.now(timezone.utc).isoformat(), "host": platform.node(),
              "python": platform.python_version(), **result}
    table = Table(title=f"hwrom bench {name}")
    table.add_column("robots")
    for c in columns:
        table.add_column(c)
    for n, row in result["robots"].items():
        table.add_row(str(n), *(str(row.get(c)) for c in columns))
    err.print(table)
    path = out or Path("bench-results") / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    err.print(f"written {path}")
    if as_json:
        print(json.dumps(result, indent=2))


@app.command()
def auction(
    robots: Annotated[str, typer.Option("--robots", help="Comma-separated robot counts")] = "10,30,60",
    rounds: Annotated[int, typer.Option("--rounds", min=5, max=100_000)] = 200,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/auction.json)")] = None,
) -> None:
    """One auction round between real robot processes against the raw Zenoh floor (ratio = median / floor)."""
    from .bench_auction import run_auction_bench

    result = run_auction_bench(_counts(robots), rounds=rounds)
    _emit("auction", result, as_json, out, ["median_ms", "p99_ms", "floor_median_ms", "ratio"])


@app.command()
def world(
    robots: Annotated[str, typer.Option("--robots", help="Comma-separated robot counts")] = "100,1000",
    seconds: Annotated[float, typer.Option("--seconds", min=0.5, max=600, help="Simulated seconds per count")] = 5.0,
    as_json: Annotated[bool, typer.Option("--json", help="Also print the JSON on stdout")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="JSON file (default bench-results/world.json)")] = None,
) -> None:
    """Real-time factor of the world server: 60 Hz physics, 20 Hz sensing with rays, scripted commands."""
    from world_server.bench import run_world_bench

    result = run_world_bench(_counts(robots), sim_seconds=seconds)
    _emit("world", result, as_json, out, ["real_time_factor", "physics_ms_per_step", "sense_ms_per_tick"])
