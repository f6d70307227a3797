"""``hwrom router``, ``hwrom world``, ``hwrom robot``: one component each, for separate terminals or hosts."""

from __future__ import annotations

import argparse
import sys
import threading
from typing import Annotated, NoReturn

import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .common import LeaseMs, ZenohConfig, err, fail
from .scenario import ScenarioError, load


def router(
    port: Annotated[int, typer.Option("--port", min=1, max=65535)] = 7447,
    host: Annotated[str, typer.Option("--host", help="Address to listen on")] = "127.0.0.1",
    lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Run a Zenoh router (our embedded one) until Ctrl-C: robots and the world connect to it."""
    from hwrom_net.transport import EmbeddedRouter, ListenError, install_stop_handlers

    stop = threading.Event()
    try:
        r = EmbeddedRouter(port=port, host=host, lease_ms=lease_ms, config_file=zenoh_config)
    except ListenError as exc:
        fail(listen_advice(exc, host, "--port", "--host"), 1)
    with r:
        install_stop_handlers(stop.set)
        err.print(f"router listening on {r.endpoint}; Ctrl-C stops it")
        while not stop.wait(0.5):
            pass


def listen_advice(exc, host: str, port_field: str, host_field: str) -> str:
    """One line for a router that cannot listen: taken (another router?) or not this machine's address."""
    if exc.reason == "in use":
        return f"cannot listen on {exc.endpoint}: it is in use (another router?); stop that one or pick another {port_field}"
    return (f"cannot listen on {exc.endpoint}: {host} is not an address of this machine; "
            f"pick one of its own with {host_field}")


def show_help(p: argparse.ArgumentParser, prog: str, doc: str | None) -> NoReturn:
    """The help of a component whose options argparse defines once (``python -m robot_agent`` is the same
    program), laid out as typer lays out every other command's, each option with its default."""
    table = Table(box=box.ROUNDED, show_header=False, title="Options", title_justify="left", expand=True)
    table.add_column(style="bold cyan", no_wrap=True)
    table.add_column(style="yellow", no_wrap=True)
    table.add_column()
    for a in p._actions:  # argparse has no public list of its options
        if not a.option_strings:
            continue
        meta = "" if a.nargs == 0 else (a.metavar or (a.type.__name__ if callable(a.type) else "text")).upper()
        text = a.help or ""
        if a.required:
            text += " [required]"
        elif a.default is not None and a.default is not False and a.default != argparse.SUPPRESS:
            text += f" [default: {a.default}]"
        if a.option_strings == ["-h", "--help"]:
            text = "Show this message and exit."
        table.add_row(", ".join(sorted(a.option_strings, key=len, reverse=True)), meta, escape(text))
    out = Console(width=None if sys.stdout.isatty() else 120)
    out.print(f"\n Usage: {prog} [OPTIONS]\n", highlight=False)
    out.print(" " + escape(" ".join((doc or "").split())) + "\n", highlight=False)
    out.print(table)
    raise typer.Exit(0)


def world(ctx: typer.Context) -> None:
    """Run the world server until Ctrl-C (the options of ``python -m world_server``, plus ``--scenario``:
    take the world and seed from a scenario file or built-in name; --help lists them)."""
    from world_server.__main__ import main, parser

    args = list(ctx.args)
    if any(a in ("-h", "--help") for a in args):
        p = parser()
        p.add_argument("--scenario", "-s", help="take the world and seed from this scenario (file or built-in name)")
        show_help(p, "hwrom world", world.__doc__)
    for flag in ("--scenario", "-s"):
        if flag in args:
            i = args.index(flag)
            if i + 1 >= len(args):
                fail(f"{flag} needs a scenario file or built-in name")
            try:
                sc = load(args[i + 1])
            except ScenarioError as exc:
                fail(str(exc))
            args[i:i + 2] = ["--spec-json", sc.world.model_dump_json()]
            if "--seed" not in args:
                args += ["--seed", str(sc.seed)]
            break
    raise typer.Exit(main(args))


def robot(ctx: typer.Context) -> None:
    """Run one robot process until Ctrl-C (the options of ``python -m robot_agent``; --help lists them)."""
    from robot_agent.__main__ import main

    if any(a in ("-h", "--help") for a in ctx.args):
        from robot_agent.__main__ import parser

        show_help(parser(), "hwrom robot", robot.__doc__)
    raise typer.Exit(main(list(ctx.args)))
