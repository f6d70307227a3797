"""The ``hwrom`` command line."""

from __future__ import annotations

import signal
from typing import Annotated

import typer

from hwrom_net.lifecycle import die_with_parent

from . import (cmd_bench, cmd_chaos, cmd_check, cmd_cluster, cmd_components, cmd_fault, cmd_keys, cmd_kinds, cmd_org,
               cmd_ps, cmd_task, cmd_up)
from . import cmd_view

app = typer.Typer(help="HWROM: self-organising robot societies on Zenoh.", no_args_is_help=True,
                  pretty_exceptions_enable=False, add_completion=False)
app.command()(cmd_up.up)
app.command()(cmd_up.demo)
app.command()(cmd_ps.ps)
app.command()(cmd_ps.down)
app.command()(cmd_components.router)
app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                               "help_option_names": []})(cmd_components.world)
app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                               "help_option_names": []})(cmd_components.robot)
app.command()(cmd_org.org)
app.command()(cmd_check.check)
app.command()(cmd_kinds.kinds)
app.command()(cmd_chaos.chaos)
for _command in (cmd_view.view, cmd_view.replay, cmd_view.export): app.command()(_command)
app.add_typer(cmd_task.app, name="task")
app.add_typer(cmd_fault.app, name="fault")
app.add_typer(cmd_bench.app, name="bench")
app.add_typer(cmd_cluster.app, name="cluster")
app.add_typer(cmd_keys.app, name="keys")


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            typer.echo(f"hwrom {version('hwrom')}")
        except PackageNotFoundError:  # run from a source tree that was never installed
            typer.echo("hwrom (not installed)")
        raise typer.Exit(0)


@app.callback()
def _root(version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                                help="Print the version and exit")] = False) -> None:
    """HWROM: self-organising robot societies on Zenoh."""


def _terminate(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def main() -> None:
    """The ``hwrom`` entry point: a SIGTERM or a SIGHUP (its terminal closed) leaves through every ``with``
    and ``finally``, as Ctrl-C does, so the processes a command started are stopped and its Zenoh sessions
    closed. Commands that serve until told to stop install their own handlers. Started by a supervisor
    (a cluster's router), it dies with it (:func:`hwrom_net.lifecycle.die_with_parent`)."""
    die_with_parent()
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGHUP, _terminate)
    app()


if __name__ == "__main__":
    main()
