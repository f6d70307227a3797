"""``hwrom router``, ``hwrom world``, ``hwrom robot``: one component each, for separate terminals or hosts."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path
from typing import Annotated, Callable, NoReturn

import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .common import KeysDir, LeaseMs, ZenohConfig, err, fail
from .scenario import ScenarioError, load


def router(
    port: Annotated[int, typer.Option("--port", min=1, max=65535)] = 7447,
    host: Annotated[str, typer.Option("--host", help="Address to listen on")] = "127.0.0.1",
    lease_ms: LeaseMs = 1000,
    zenoh_config: ZenohConfig = None,
    keys_dir: KeysDir = None,
    member: Annotated[str, typer.Option("--as", help="With --keys: the router certificate to present")] = "router",
) -> None:
    """Run a Zenoh router (our embedded one) until Ctrl-C: robots and the world connect to it. With
    ``--keys`` it listens on ``tls/`` with mutual TLS and the society's access control (docs/security.md)."""
    from hwrom_net.transport import EmbeddedRouter, ListenError, install_stop_handlers

    secured: dict = {}
    if keys_dir is not None:
        from hwrom.secure.component import router_extra
        from hwrom.secure.keystore import KeystoreError

        try:
            secured = {"protocol": "tls", "extra": router_extra(keys_dir, member)}
        except KeystoreError as exc:
            fail(f"--keys: {exc}")
    stop = threading.Event()
    try:
        r = EmbeddedRouter(port=port, host=host, lease_ms=lease_ms, config_file=zenoh_config, **secured)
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


KEYS_HELP = "a secured society's keystore (hwrom keys init): mutual TLS as this process's member, signed messages"


def _pop_keys(args: list[str]) -> Path | None:
    """Take ``--keys DIR`` (or ``--keys=DIR``) out of a component's arguments."""
    for i, a in enumerate(args):
        if a == "--keys":
            if i + 1 >= len(args):
                fail("--keys needs a keystore directory")
            value = args[i + 1]
            del args[i:i + 2]
            return Path(value)
        if a.startswith("--keys="):
            del args[i]
            return Path(a.split("=", 1)[1])
    return None


def _run_secured(args: list[str], keys_dir: Path | None, parse: Callable[[list[str]], argparse.Namespace],
                 member_of: Callable[[argparse.Namespace], str], cls: str, main: Callable[[list[str]], int]) -> int:
    """``main(args)``, with ``--keys``: the member's Zenoh config (mutual TLS, signing) in a private temporary
    directory removed on exit; a keystore that cannot serve it ends the command with one line."""
    if keys_dir is None:
        return main(args)
    from hwrom.secure.component import member_config
    from hwrom.secure.keystore import KeystoreError

    if "--zenoh-config" in args:
        fail("give --keys or --zenoh-config, not both (--keys writes the process's Zenoh config)")
    ns = parse(args)
    env_connect = [e for e in os.environ.get("HWROM_CONNECT", "").split(",") if e]
    connect = ns.connect or env_connect or ["tls/127.0.0.1:7447"]
    out = Path(tempfile.mkdtemp(prefix="hwrom-keys-"))  # 0700: the config names private key files
    try:
        try:
            cfg = member_config(keys_dir, member_of(ns), ns.society, connect, out, cls)
        except KeystoreError as exc:
            fail(f"--keys: {exc}")
        return main([*args, *([] if ns.connect or env_connect else ["--connect", connect[0]]), "--zenoh-config", cfg])
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _parse_known(parser: Callable[[], argparse.ArgumentParser]) -> Callable[[list[str]], argparse.Namespace]:
    def parse(args: list[str]) -> argparse.Namespace:
        try:
            return parser().parse_known_args(args)[0]
        except SystemExit:  # argparse said why on stderr; the component's own parse would say it again
            raise typer.Exit(2) from None
    return parse


def world(ctx: typer.Context) -> None:
    """Run the world server until Ctrl-C (the options of ``python -m world_server``, plus ``--scenario``:
    take the world and seed from a scenario file or built-in name, and ``--keys``: a secured society's
    keystore, as its ``world`` member; --help lists them)."""
    from world_server.__main__ import main, parser

    args = list(ctx.args)
    if any(a in ("-h", "--help") for a in args):
        p = parser()
        p.add_argument("--scenario", "-s", help="take the world and seed from this scenario (file or built-in name)")
        p.add_argument("--keys", help=KEYS_HELP)
        show_help(p, "hwrom world", world.__doc__)
    keys_dir = _pop_keys(args)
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
    raise typer.Exit(_run_secured(args, keys_dir, _parse_known(parser), lambda ns: "world", "world", main))


def robot(ctx: typer.Context) -> None:
    """Run one robot process until Ctrl-C (the options of ``python -m robot_agent``, and ``--keys``: a secured
    society's keystore, as the member named by ``--id``; --help lists them)."""
    from robot_agent.__main__ import main, parser

    if any(a in ("-h", "--help") for a in ctx.args):
        p = parser()
        p.add_argument("--keys", help=KEYS_HELP)
        show_help(p, "hwrom robot", robot.__doc__)
    args = list(ctx.args)
    keys_dir = _pop_keys(args)
    raise typer.Exit(_run_secured(args, keys_dir, _parse_known(parser), lambda ns: ns.id, "robot", main))
