"""``hwrom router``, ``hwrom world``, ``hwrom robot``: one component each, for separate terminals or hosts."""

from __future__ import annotations

import threading
from typing import Annotated

import typer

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


def world(ctx: typer.Context) -> None:
    """Run the world server until Ctrl-C (the options of ``python -m world_server``, plus ``--scenario``:
    take the world and seed from a scenario file or built-in name; --help lists them)."""
    from world_server.__main__ import main, parser

    args = list(ctx.args)
    if any(a in ("-h", "--help") for a in args):
        p = parser()
        p.prog = "hwrom world"
        p.add_argument("--scenario", "-s", help="take the world and seed from this scenario (file or built-in name)")
        typer.echo(p.format_help())
        raise typer.Exit(0)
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

        p = parser()
        p.prog = "hwrom robot"
        typer.echo(p.format_help())
        raise typer.Exit(0)
    raise typer.Exit(main(list(ctx.args)))
