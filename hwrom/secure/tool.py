"""A tool's secured session (``hwrom task submit``, ``hwrom org``, ``hwrom fault`` with ``--keys``)."""

from __future__ import annotations

from pathlib import Path

from hwrom_net.secure import Identity
from hwrom_net.transport import NetConfig

from .keystore import Keystore, KeystoreError
from .preflight import check_identity, explain_refusal
from .run import SecureRun


def tool_net(keys_dir: Path, member: str, connect: tuple[str, ...], lease_ms: int, society: str) -> NetConfig:
    """Mutual TLS and signing as ``member`` of the keystore in ``keys_dir``, checked before any session opens.

    Raises:
        KeystoreError: no keystore, another society's, or the member's files would be refused (named).
    """
    store = Keystore.open(keys_dir)
    if store.society != society:
        raise KeystoreError(f"keystore {keys_dir} is society {store.society}'s, not {society}'s "
                            f"(give --society {store.society})")
    check_identity(Identity(store.root, member), store)
    if not all(e.startswith("tls/") for e in connect):
        raise KeystoreError(f"a secured society's routers listen on tls/ endpoints, not {', '.join(connect)}")
    run = SecureRun(store, Path(keys_dir), throwaway=False)
    return NetConfig(connect=connect, lease_ms=lease_ms, extra=run.client_pairs(member), writer=member)


def why_refused(net: NetConfig, keys_dir: Path, member: str) -> str:
    """The reason, as far as it can be known, that a router refused this tool's session."""
    store = Keystore.open(keys_dir)
    return "; ".join(f"{e}: {explain_refusal(e, Identity(store.root, member), store)}" for e in net.connect)
