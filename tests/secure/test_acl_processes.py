"""A secured router on loopback: mutual TLS keeps outsiders out, and the society's access control lets
through exactly the cells of the policy table below, for every class of certificate.

The table is written here by hand from ``docs/security.md``, not read from ``hwrom_net.secure``, so a
change to the generated ACL that lets one more (or one fewer) cell through fails this test.
"""

from __future__ import annotations

import queue
import shutil
import time
from pathlib import Path
from typing import Iterator

import pytest
import zenoh

from hwrom.secure.keystore import Keystore
from hwrom.secure.preflight import explain_refusal, probe
from hwrom_net.roster import Roster
from hwrom_net.secure import Identity, router_pairs, tls_pairs
from hwrom_net.transport import EmbeddedRouter, NetConfig, RouterUnreachable, Transport

pytestmark = pytest.mark.processes

SOC = "acl"
ROOT = f"hwrom/{SOC}"
WAIT_S = 10.0
#: how long a cell that should not get through is given to show up anyway (a bounded wait on an event)
QUIET_S = 1.5

#: key (under ROOT unless absolute) -> the certificates whose puts on it get through
PUTS: dict[str, set[str]] = {
    "bcast/r01": {"r01", "router"},
    "bcast/r02": {"router"},
    "bcast": {"router"},
    "inbox/r02/r01": {"r01", "router"},
    "inbox/r01/r02": {"router"},
    "inbox/r01/cli": {"cli", "router"},
    "inbox/r01": {"router"},
    "tasks/status/r01": {"r01", "router"},
    "tasks/status": {"router"},
    "tasks/submit/cli": {"cli", "router"},
    "tasks/submit/harness": {"harness", "router"},
    "tasks/submit/r01": {"router"},
    "tasks/submit": {"router"},
    "world/fault/r01": {"cli", "harness", "router"},
    "world/cmd/r01": {"r01", "router"},
    "world/cmd/r02": {"router"},
    "world/body/r01": {"r01", "router"},
    "world/sense/r01": {"world", "router"},
    "world/snapshot": {"world", "router"},
    "world/events": {"world", "router"},
    "events/world": {"world", "router"},
    "events/r01": {"r01", "router"},
    "org/r01": {"router"},
    "hwrom/other/bcast/r01": set(),
}
#: liveliness token key (under ROOT) -> the certificates whose tokens get through
TOKENS: dict[str, set[str]] = {
    "alive/r01": {"r01", "router"},
    "alive/r02": {"router"},
    "world/alive": {"world", "router"},
}
#: an allowed put each writer ends with: the router delivers one session's puts in order, so once it is
#: heard every put before it has been delivered or dropped
SENTINEL = {"r01": "bcast/r01", "world": "world/snapshot", "router": "bcast", "cli": "tasks/submit/cli",
            "harness": "tasks/submit/harness"}
ACTORS = ("r01", "world", "router", "cli", "harness", "viewer", "r03")  # r03: revoked, its key kept by a thief


def full(key: str) -> str:
    return key if key.startswith("hwrom/") else f"{ROOT}/{key}"


@pytest.fixture(scope="module")
def society(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Keystore, EmbeddedRouter, Path]]:
    d = tmp_path_factory.mktemp("keys")
    store = Keystore.init(d / "ks", SOC, ["r01", "r02", "r03"])
    stolen = d / "stolen"
    shutil.copytree(store.member_dir("r03"), stolen)
    store.revoke("r03")
    shutil.copy(stolen / "key.pem", store.key("r03"))  # the revoked robot's key, as a thief kept it
    with EmbeddedRouter(protocol="tls", extra=router_pairs(Identity(store.root, "router"), store.roster())) as r:
        yield store, r, d


def client(store_root: Path, member: str | None, endpoint: str) -> Transport:
    extra = tls_pairs(Identity(store_root, member), listen=False) if member else (
        ("transport/link/tls/root_ca_certificate", f'"{store_root / "ca.pem"}"'),)
    return Transport(NetConfig(connect=(endpoint,), extra=extra))


def _sees_subscriber(t: Transport, key: str, timeout_s: float) -> bool:
    """Whether the writer's session learns of the observer's subscription within ``timeout_s`` (a client
    may not send what nobody it knows of subscribes to, which would pass for a refusal)."""
    pub = t._session.declare_publisher(key)
    try:
        deadline = time.monotonic() + timeout_s
        while not pub.matching_status.matching:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)
        return True
    finally:
        pub.undeclare()


def test_outsiders_cannot_connect(society, tmp_path: Path) -> None:
    store, router, _ = society
    with pytest.raises((zenoh.ZError, RouterUnreachable)):  # zenoh says only "Unable to connect"
        client(store.root, None, router.endpoint).close()
    other = Keystore.init(tmp_path / "other", SOC, ["r01"])
    with pytest.raises((zenoh.ZError, RouterUnreachable)):  # zenoh says only "Unable to connect"
        client(other.root, "r01", router.endpoint).close()
    # the reason Zenoh does not give, named by our own handshake
    assert "does not verify against our CA" in explain_refusal(router.endpoint, Identity(other.root, "r01"))
    assert "refused our certificate" in probe(router.endpoint, None) or \
        "closed the handshake" in probe(router.endpoint, None)
    assert probe(router.endpoint, Identity(store.root, "r01")) == "ok"
    assert "not a TLS endpoint" in probe(router.endpoint.replace("tls/", "tcp/"), Identity(store.root, "r01"))


def test_only_the_tables_cells_get_through(society) -> None:
    store, router, _ = society
    observer = client(store.root, "viewer", router.endpoint)
    try:
        observer.subscribe(f"{ROOT}/**", "seen")
        got: dict[tuple[str, str], bool] = {}
        tokens: dict[tuple[str, str], bool] = {}
        for actor in ACTORS:
            t = client(store.root, actor, router.endpoint)
            try:
                # a revoked certificate connects (Zenoh reads no revocation list) and then receives nothing,
                # not even the declaration of a subscriber
                if actor == "r03":
                    assert not _sees_subscriber(t, full("bcast/r01"), QUIET_S)
                else:
                    assert _sees_subscriber(t, full("bcast/r01"), WAIT_S), actor
                for key in TOKENS:
                    t.token(full(key))
                for key in PUTS:
                    t.put(full(key), f"{actor}|{key}".encode())
                end = f"{actor}|end".encode()
                if actor in SENTINEL:
                    t.put(full(SENTINEL[actor]), end)
                heard = _drain_until(observer, end if actor in SENTINEL else None)
                for key in PUTS:
                    got[(actor, key)] = f"{actor}|{key}".encode() in heard
                alive = set(observer.alive_now(f"{ROOT}/**", timeout_s=2.0))
                for key in TOKENS:
                    tokens[(actor, key)] = full(key) in alive
            finally:
                t.close()
            _wait_tokens_gone(observer)
        want = {(a, k): a in who for k, who in PUTS.items() for a in ACTORS}
        want_tokens = {(a, k): a in who for k, who in TOKENS.items() for a in ACTORS}
        assert {c for c, v in got.items() if v != want[c]} == set()
        assert {c for c, v in tokens.items() if v != want_tokens[c]} == set()
        assert sum(got.values()) == sum(len(w) for w in PUTS.values())  # the allowed cells really arrived
    finally:
        observer.close()


def _drain_until(observer: Transport, end: bytes | None) -> set[bytes]:
    """Payloads heard until ``end`` arrives (it must, within WAIT_S), or for QUIET_S when there is none."""
    heard: set[bytes] = set()
    deadline = time.monotonic() + (WAIT_S if end is not None else QUIET_S)
    while time.monotonic() < deadline:
        try:
            item = observer.inbox.get(timeout=0.05)
        except queue.Empty:
            continue
        heard.add(item.payload)
        if end is not None and item.payload == end:
            return heard
    assert end is None, "the writer's own allowed sentinel never arrived"
    return heard


def _wait_tokens_gone(observer: Transport) -> None:
    deadline = time.monotonic() + WAIT_S
    while observer.alive_now(f"{ROOT}/**", timeout_s=1.0):
        assert time.monotonic() < deadline, "a closed session's tokens stayed"


def test_the_roster_verifies_with_the_society_key_only(society, tmp_path: Path) -> None:
    store, _, _ = society
    roster = Roster.load(store.roster_path, store.society_pub)
    assert roster.is_revoked("r03") and roster.verify_key("r03") is None and roster.verify_key("r01") is not None
    other = Keystore.init(tmp_path / "o", SOC)
    with pytest.raises(ValueError, match="does not verify"):
        Roster.load(store.roster_path, other.society_pub)
