"""``--run RUN_DIR``: how ``org``, ``task``, ``fault`` and ``view`` reach a society by its run directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import fail
from .runstate import Attached, RunStateError, attach

Run = Annotated[Path | None, typer.Option(
    "--run", envvar="HWROM_RUN", help="Run directory of a running society (`hwrom ps`): its society and "
    "router's endpoint are read there, in place of --society and --connect")]


def resolve(run: Path | None, society: str, connect: list[str]) -> tuple[str, list[str], Attached | None]:
    """The society and endpoints to use: ``run``'s when given (a one-line error if it names no running
    society), else ``society`` and ``connect`` as given."""
    if run is None:
        return society, connect, None
    try:
        found = attach(run)
    except RunStateError as exc:
        fail(str(exc))
    if found.secure:
        fail(f"--run: {run} is a secured society: reach it with --keys and --connect {found.endpoint}")
    return found.society, [found.endpoint], found
