"""One process of a secured society started on its own: ``hwrom router``, ``robot``, ``world`` with
``--keys DIR``, and each process of a secured cluster.

A component takes a keystore member's files as a Zenoh config file (:meth:`SecureRun.config_for`:
mutual TLS, and the signing files in its metadata) written to a directory of the caller's; the
config names the key files by path and holds no key. Every check runs before a session opens and
fails with one line naming the member or the endpoint (:class:`KeystoreError`).
"""

from __future__ import annotations

from pathlib import Path

from hwrom_net.secure import Identity, router_pairs

from .keystore import Keystore, KeystoreError
from .preflight import check_identity
from .run import SecureRun


def open_store(keys_dir: Path, society: str) -> Keystore:
    """The keystore in ``keys_dir``, which must be ``society``'s.

    Raises:
        KeystoreError: no keystore there, or another society's.
    """
    store = Keystore.open(keys_dir)
    if store.society != society:
        raise KeystoreError(f"keystore {keys_dir} is society {store.society}'s, not {society}'s "
                            f"(give --society {store.society}, or another --keys)")
    return store


def check_tls(connect: list[str] | tuple[str, ...]) -> None:
    """Raises: KeystoreError: an endpoint that is not ``tls/`` (a secured router listens on nothing else)."""
    plain = [e for e in connect if not e.startswith("tls/")]
    if plain:
        raise KeystoreError(f"a secured society's routers listen on tls/ endpoints, not {', '.join(plain)}")


def member_config(keys_dir: Path, member: str, society: str, connect: list[str] | tuple[str, ...],
                  out_dir: Path, cls: str | None = None) -> str:
    """The path of a Zenoh config file for ``member`` of the keystore, written in ``out_dir``.

    ``cls``: the class the member must be of (``robot``, ``world``); None: any.

    Raises:
        KeystoreError: another society's keystore, a non-``tls/`` endpoint, a member that is missing,
            revoked, expired, not the CA's, or of another class (one line naming it).
    """
    store = open_store(keys_dir, society)
    check_tls(connect)
    check_identity(Identity(store.root, member), store)
    if cls is not None and (have := store.roster().class_of(member)) != cls:
        raise KeystoreError(f"{member} is a {have} of the keystore, not a {cls}")
    return SecureRun(store, Path(out_dir), throwaway=False).config_for(member)


def router_extra(keys_dir: Path, member: str = "router") -> tuple[tuple[str, str], ...]:
    """Mutual TLS as ``member`` (a router certificate) and the society's access control, generated from the
    keystore's roster as it is now, for :class:`hwrom_net.transport.EmbeddedRouter`'s ``extra``.

    Raises:
        KeystoreError: no keystore, or ``member`` is missing, revoked, or not a router.
    """
    store = Keystore.open(keys_dir)
    check_identity(Identity(store.root, member), store)
    roster = store.roster()
    if roster.class_of(member) != "router":
        raise KeystoreError(f"{member} is a {roster.class_of(member)} of the keystore, not a router "
                            f"(give --as with a router's id: hwrom keys ls)")
    return router_pairs(Identity(store.root, member), roster)
