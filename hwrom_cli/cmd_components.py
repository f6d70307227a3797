"""``hwrom router``, ``hwrom world``, ``hwrom robot``: one component each, for separate terminals or hosts."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Annotated

import typer
from .common import DEFAULT_CONNECT, Connect, LeaseMs, Society, ZenohConfig, err, fail, keys_for, net_for, setup_logging
from .scenario import ScenarioError, load


def router(
    port: Annotated[int, typer.Option("--port", min=1, max=65535)] = 7447,
    host: Annotated[str, typer.Option("--host", help="Address to listen on")] = "127.0.0.1",
    lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Run a Zenoh router (our embedded one) until Ctrl-C: robots and the world connect to it."""
    from hwrom_net.transport import EmbeddedRouter, install_stop_handlers

    stop = threading.Event()
    with EmbeddedRouter(port=port, host=host, lease_ms=lease_ms, config_file=zenoh_config) as r:
        install_stop_handlers(stop.set)
        err.print(f"router listening on {r.endpoint}; Ctrl-C stops it")
        while not stop.wait(0.5):
            pass


def world(
    scenario: Annotated[str | None, typer.Option("--scenario", "-s", help="Take the world and seed from this scenario")] = None,
    seed: Annotated[int | None, typer.Option("--seed")] = None,
    society: Society = "default",
    connect: Connect = DEFAULT_CONNECT,
    lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None,
    log_dir: Annotated[Path | None, typer.Option("--log-dir")] = None,
    sensing_shard: Annotated[bool, typer.Option("--sensing-shard", help="Sense part of the robots in a second "
                                                "process (pays only with a free core)")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
) -> None:
    """Run the world server (pymunk physics, sensing, faults) until Ctrl-C."""
    from world_server.server import run_world
    from schemas.scenario import WorldSpec

    setup_logging(verbose)
    spec, sc_seed = WorldSpec(), 0
    if scenario is not None:
        try:
            sc = load(scenario)
        except ScenarioError as exc:
            fail(str(exc))
        spec, sc_seed = sc.world, sc.seed
    from hwrom_net.transport import install_stop_handlers

    stop = threading.Event()
    install_stop_handlers(stop.set)
    raise typer.Exit(run_world(spec, seed if seed is not None else sc_seed, net_for(connect, lease_ms, zenoh_config),
                               keys_for(society), stop=stop, log_dir=log_dir, sensing_shard=sensing_shard))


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
