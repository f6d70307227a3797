"""The ``hwrom`` command line."""

from __future__ import annotations

import typer

from . import cmd_bench, cmd_chaos, cmd_check, cmd_cluster, cmd_components, cmd_fault, cmd_org, cmd_task, cmd_up

app = typer.Typer(help="HWROM: self-organising robot societies on Zenoh.", no_args_is_help=True,
                  pretty_exceptions_enable=False, add_completion=False)
app.command()(cmd_up.up)
app.command()(cmd_up.demo)
app.command()(cmd_components.router)
app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                               "help_option_names": []})(cmd_components.world)
app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                               "help_option_names": []})(cmd_components.robot)
app.command()(cmd_org.org)
app.command()(cmd_check.check)
app.command()(cmd_chaos.chaos)
app.add_typer(cmd_task.app, name="task")
app.add_typer(cmd_fault.app, name="fault")
app.add_typer(cmd_bench.app, name="bench")
app.add_typer(cmd_cluster.app, name="cluster")

if __name__ == "__main__":
    app()
