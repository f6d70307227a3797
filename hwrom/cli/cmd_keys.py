"""``hwrom keys init|add|revoke|ls``: a society's keystore (``docs/security.md``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import err, fail

app = typer.Typer(help="A society's keystore: its CA, one certificate per member, the signed roster.",
                  no_args_is_help=True)

KeysDir = Annotated[Path, typer.Option("--dir", "-d", envvar="HWROM_KEYS", help="The keystore directory")]
DEFAULT_DIR = Path("keys")


def parse_robots(values: list[str]) -> list[str]:
    """``--robots 6`` (r01..r06), ``--robots r1,r2`` or ``--robots r1 --robots r2``: the robot ids.

    Raises:
        typer.BadParameter: a count below 1.
    """
    from .run import robot_ids

    out: list[str] = []
    for v in values:
        for part in (p.strip() for p in v.split(",")):
            if part.isdigit():
                if int(part) < 1:
                    raise typer.BadParameter(f"a count of robots must be at least 1, not {part}",
                                             param_hint="--robots")
                out += robot_ids(int(part))
            elif part:
                out.append(part)
    return list(dict.fromkeys(out))


@app.command()
def init(
    society: Annotated[str, typer.Argument(help="Society name")],
    keys_dir: KeysDir = DEFAULT_DIR,
    robots: Annotated[list[str], typer.Option("--robots", "-r", help="Robot ids, or a count (6: r01..r06)")] = [],
) -> None:
    """Make a society's CA, its roster key, and certificates for the world, a router, the tools and the robots."""
    from hwrom.secure.keystore import Keystore, KeystoreError

    try:
        store = Keystore.init(keys_dir, society, parse_robots(robots))
    except KeystoreError as exc:
        fail(str(exc))
    err.print(f"keystore of society {society} in {keys_dir}: {len(store.members())} members "
              f"(private keys 0600; keep ca.key and society.key off the robots)", highlight=False)


@app.command()
def add(
    member: Annotated[str, typer.Argument(help="The new member's id")],
    cls: Annotated[str, typer.Option("--class", "-c", help="robot, world, router, tool or viewer")] = "robot",
    keys_dir: KeysDir = DEFAULT_DIR,
) -> None:
    """Issue a certificate and a signing key for a new member and sign it into the roster."""
    from hwrom.secure.keystore import Keystore, KeystoreError

    try:
        Keystore.open(keys_dir).add(member, cls)
    except KeystoreError as exc:
        fail(str(exc))
    err.print(f"added {member} ({cls}); restart the routers to load the new access control", highlight=False)


@app.command()
def revoke(
    member: Annotated[str, typer.Argument(help="The id to revoke")],
    keys_dir: KeysDir = DEFAULT_DIR,
) -> None:
    """Revoke a member in the signed roster (receivers refuse it at once) and delete its private keys here."""
    from hwrom.secure.keystore import Keystore, KeystoreError

    try:
        Keystore.open(keys_dir).revoke(member)
    except KeystoreError as exc:
        fail(str(exc))
    err.print(f"revoked {member}; Zenoh's TLS reads no revocation list: restart the routers so their "
              f"access control leaves it out", highlight=False)


@app.command("ls")
def ls(keys_dir: KeysDir = DEFAULT_DIR) -> None:
    """List the members: id, class, state."""
    from hwrom.secure.keystore import Keystore, KeystoreError

    try:
        store = Keystore.open(keys_dir)
        members = store.members()
    except KeystoreError as exc:
        fail(str(exc))
    print(f"society {store.society}, roster version {store.roster().version}")
    for m in members:
        print(f"{m.id:<16} {m.cls:<8} {'revoked' if m.revoked else 'member'}")
