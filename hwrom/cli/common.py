"""Options and helpers shared by the command modules."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Annotated, NoReturn

import typer
from rich.console import Console

from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, RouterUnreachable

#: Everything human-readable goes to stderr, so ``--json`` output on stdout stays clean.
err = Console(stderr=True, soft_wrap=True)  # a line to a pipe stays one line (no wrap at 80 columns)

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
#: a secured society's keystore and the tool certificate to speak as (docs/security.md)
KeysDir = Annotated[Path | None, typer.Option("--keys", envvar="HWROM_KEYS",
                                              help="Keystore of a secured society (mutual TLS, signed messages)")]
Member = Annotated[str, typer.Option("--as", help="The keystore's certificate to use (cli, harness, viewer)")]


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


def open_client_or_fail(net: NetConfig, keys: Keys, client_id: str, keys_dir: Path | None = None,
                        member: str = "cli"):
    """:func:`hwrom.cli.client.open_client`, or the one-line error when no router answers (for a secured
    society, ``keys_dir``: the reason its router refused us)."""
    from .client import open_client

    try:
        return open_client(net, keys, client_id)
    except RouterUnreachable as exc:
        if keys_dir is not None:
            refused(net, exc, keys_dir, member)
        unreachable(exc)


def keys_for(society: str) -> Keys:
    try:
        return Keys(society)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--society") from None


def net_for(connect: list[str], lease_ms: int, zenoh_config: str | None, keys_dir: Path | None = None,
            member: str = "cli", society: str = "default") -> NetConfig:
    """How a tool joins; with ``keys_dir``, over mutual TLS as ``member`` (a bad keystore: one line, exit 2)."""
    if keys_dir is None:
        return NetConfig(connect=tuple(connect or DEFAULT_CONNECT), lease_ms=lease_ms, config_file=zenoh_config)
    from hwrom.secure.keystore import KeystoreError
    from hwrom.secure.tool import tool_net

    try:
        return tool_net(keys_dir, member, tuple(connect or DEFAULT_CONNECT), lease_ms, society)
    except KeystoreError as exc:
        fail(f"--keys: {exc}")


def refused(net: NetConfig, exc: Exception, keys_dir: Path | None = None, member: str = "cli") -> NoReturn:
    """Fail with one line saying why no router took the session (for a secured one, the reason it refused)."""
    if keys_dir is not None:
        from hwrom.secure.tool import why_refused

        fail(f"cannot reach a router: {why_refused(net, keys_dir, member)}")
    fail(f"cannot reach a router at {', '.join(net.connect)}: {str(exc).splitlines()[0]}")


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
