"""Options and helpers shared by the command modules."""

from __future__ import annotations

import logging
import sys
from typing import Annotated, NoReturn

import typer
from rich.console import Console

from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, RouterUnreachable

#: Everything human-readable goes to stderr, so ``--json`` output on stdout stays clean.
err = Console(stderr=True)

Society = Annotated[str, typer.Option("--society", envvar="HWROM_SOCIETY", help="Society name (key prefix)")]
Connect = Annotated[list[str], typer.Option("--connect", envvar="HWROM_CONNECT",
                                            help="Zenoh endpoint of a router (repeatable)")]
ZenohConfig = Annotated[str | None, typer.Option("--zenoh-config", envvar="ZENOH_CONFIG",
                                                 help="Zenoh JSON5 config file; its settings are the base")]
LeaseMs = Annotated[int, typer.Option("--lease-ms", min=100, max=600_000, envvar="HWROM_LEASE_MS",
                                      help="Zenoh link lease (ms): how fast a frozen peer is noticed")]
#: the scenario's ``[failure_detection]`` norms, overridden for one run (``hwrom up``, ``hwrom chaos``)
HeartbeatS = Annotated[float | None, typer.Option(
    "--heartbeat-s", min=0.01, max=60.0, help="Leaders tell their members they are there this often, s "
    "(overrides the scenario's failure_detection.heartbeat_s; default 1)")]
SuspectS = Annotated[float | None, typer.Option(
    "--suspect-s", min=0.01, max=600.0, help="A leader not heard this long is suspected and replaced, s "
    "(overrides failure_detection.suspect_s; default 3; must exceed the heartbeat)")]
DEFAULT_CONNECT = ["tcp/127.0.0.1:7447"]


def given(**flags: object) -> str:
    """`` (with --heartbeat-s 4)``: the command-line overrides an error about the file may be due to."""
    shown = " ".join(f"--{k.replace('_', '-')} {v:g}" if isinstance(v, float) else f"--{k.replace('_', '-')} {v}"
                     for k, v in flags.items() if v is not None)
    return f" (with {shown})" if shown else ""


def fail(message: str, code: int = 2) -> NoReturn:
    """Print a one-line error and exit."""
    err.print(f"[red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def unreachable(exc: RouterUnreachable) -> NoReturn:
    """The one-line error for a command that found no router (exit 1)."""
    fail(f"{exc}: {exc.hint}", 1)


def open_client_or_fail(net: NetConfig, keys: Keys, client_id: str):
    """:func:`hwrom.cli.client.open_client`, or the one-line error when no router answers."""
    from .client import open_client

    try:
        return open_client(net, keys, client_id)
    except RouterUnreachable as exc:
        unreachable(exc)


def keys_for(society: str) -> Keys:
    try:
        return Keys(society)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--society") from None


def net_for(connect: list[str], lease_ms: int, zenoh_config: str | None) -> NetConfig:
    return NetConfig(connect=tuple(connect or DEFAULT_CONNECT), lease_ms=lease_ms, config_file=zenoh_config)


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
