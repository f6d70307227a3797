"""The keys of one secured local run (``hwrom up --secure``): a keystore given, or throwaway keys.

A run's processes take their TLS settings from one Zenoh config file each, in the run directory,
naming the key files by path (no key is ever copied into a config file or a log). Throwaway keys
live in ``<run dir>/keys`` with private files 0600; the CA's and the roster's signing keys are
deleted as soon as the members are issued, so nothing in the run directory can issue another member.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from hwrom_net.secure import Identity, router_pairs, tls_pairs, write_config
from hwrom_net.signing import SigningFiles
from hwrom_net.transport import NetConfig

from .keystore import Keystore, KeystoreError
from .preflight import check_identity

#: ids every secured run needs beside its robots: the run's router, the world, and the CLI that submits
RUN_MEMBERS = ("router", "world", "cli")


@dataclass(frozen=True)
class SecureRun:
    """What a secured run's router, world, robots and client need; build with :meth:`prepare`."""

    store: Keystore
    config_dir: Path
    throwaway: bool

    @classmethod
    def prepare(cls, run_dir: Path, society: str, robots: list[str], keys_dir: Path | None,
                members: tuple[str, ...] = RUN_MEMBERS) -> "SecureRun":
        """Open ``keys_dir`` (or make throwaway keys in ``run_dir/keys``) and check every member the run needs:
        ``members`` (default the router, the world and the CLI) and ``robots``.

        Raises:
            KeystoreError: the keystore is another society's, or a member is missing, revoked, expired or
                not the CA's (one line naming it).
        """
        if keys_dir is None:
            store = Keystore.init(run_dir / "keys", society, robots)
            for signing in ("ca.key", "society.key"):
                (store.root / signing).unlink()
        else:
            store = Keystore.open(keys_dir)
            if store.society != society:
                raise KeystoreError(f"keystore {keys_dir} is society {store.society}'s, not {society}'s "
                                    f"(give --society {store.society}, or another --keys)")
        for mid in (*members, *robots):
            check_identity(Identity(store.root, mid), store)
        return cls(store, run_dir, keys_dir is None)

    def ident(self, member: str) -> Identity:
        return Identity(self.store.root, member)

    def router_kwargs(self) -> dict:
        """Keyword arguments of :class:`hwrom_net.transport.EmbeddedRouter` for the run's router."""
        return {"protocol": "tls", "extra": router_pairs(self.ident("router"), self.store.roster())}

    def client_pairs(self, member: str) -> tuple[tuple[str, str], ...]:
        """Mutual TLS, and the signing files in the config's metadata: every protocol message signed."""
        files = SigningFiles(self.store.society, member, str(self.ident(member).sign_key.resolve()),
                             str(self.store.roster_path.resolve()), str(self.store.society_pub.resolve()))
        return tls_pairs(self.ident(member), listen=False) + (("metadata", json.dumps(files.as_metadata())),)

    def client_net(self, endpoint: str, lease_ms: int, member: str = "cli") -> NetConfig:
        return NetConfig(connect=(endpoint,), lease_ms=lease_ms, extra=self.client_pairs(member), writer=member)

    def config_for(self, member: str) -> str:
        """A Zenoh config file for ``member``'s process (``--zenoh-config``), written once."""
        path = self.config_dir / f"zenoh-{member}.json5"
        if not path.exists():
            write_config(path, self.client_pairs(member))
        return str(path)
