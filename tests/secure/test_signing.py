"""The signed envelope: what a verifier lets through and what it refuses, by reason (in-process)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, strategies as st

from hwrom.secure.keystore import Keystore
from hwrom_net.signing import MAGIC, TOOL_SESSIONS, WINDOW, Signer, Verifier


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Keystore:
    return Keystore.init(tmp_path_factory.mktemp("s") / "k", "demo", ["r01", "r02", "r03"])


def signer(store: Keystore, mid: str, society: str = "demo", incarnation: int = 1) -> Signer:
    return Signer(society, mid, bytes.fromhex(store.sign_key(mid).read_text()), incarnation)


def verifier(store: Keystore, clock: Clock | None = None) -> Verifier:
    return Verifier("demo", store.roster_path, store.society_pub, clock=clock or Clock())


def award(sender: str, to: str = "r02", term: int = 1) -> bytes:
    return json.dumps({"kind": "award", "sender": sender, "to": to, "term": term}).encode()


def test_a_sealed_message_opens_once_and_its_replay_is_refused(store: Keystore) -> None:
    v, s = verifier(store), signer(store, "r01")
    sealed = s.seal(award("r01"))
    assert sealed.startswith(MAGIC)
    assert v.open(sealed) == award("r01")
    assert v.open(sealed) is None
    assert v.counters == {"refused.replay": 1}


@pytest.mark.parametrize("forge, reason", [
    (lambda st, p: p.replace(b"\"term\": 1", b"\"term\": 9"), "bad_signature"),  # the term changed in flight
    (lambda st, p: signer(st, "r03").seal(award("r01")), "impersonation"),  # r03 signs r01's award
    (lambda st, p: signer(st, "r01", society="other").seal(award("r01")), "other_society"),
    (lambda st, p: award("r01"), "unsigned"),
    (lambda st, p: MAGIC + b"\xff\xff{", "bad_envelope"),
    (lambda st, p: p.replace(b'"c":1', b'"c":2'), "bad_signature"),  # a replay given a fresh counter
])
def test_forgeries_are_refused_by_reason(store: Keystore, forge, reason: str) -> None:
    v = verifier(store)
    sealed = signer(store, "r01").seal(award("r01"))
    assert v.open(forge(store, sealed)) is None
    assert v.counters == {f"refused.{reason}": 1}


def test_a_stranger_and_a_tool_speaking_for_a_member_are_refused(store: Keystore) -> None:
    v = verifier(store)
    stranger = Signer("demo", "r99", bytes(32), 1)
    assert v.open(stranger.seal(award("r99"))) is None
    cli = signer(store, "cli")
    assert v.open(cli.seal(json.dumps({"kind": "submit", "sender": "my-client", "term": 0}).encode())) is not None
    assert v.open(cli.seal(award("r01"))) is None
    assert v.counters == {"refused.unknown_sender": 1, "refused.impersonation": 1}


def test_a_revoked_member_is_refused_once_the_roster_is_read_again(tmp_path: Path) -> None:
    st = Keystore.init(tmp_path / "k", "demo", ["r01", "r02"])
    clock = Clock()
    v, s = verifier(st, clock), signer(st, "r02")
    assert v.open(s.seal(award("r02"))) is not None
    st.revoke("r02")
    clock.t += 1.5
    assert v.open(s.seal(award("r02"))) is None
    assert v.counters == {"refused.revoked": 1}


def test_the_window_takes_reordering_but_not_old_counters_or_incarnations(store: Keystore) -> None:
    v, s = verifier(store), signer(store, "r01", incarnation=10)
    msgs = [s.seal(award("r01")) for _ in range(WINDOW + 5)]
    assert v.open(msgs[3]) and v.open(msgs[1]) and v.open(msgs[2])  # out of order within the window
    assert v.open(msgs[WINDOW + 4])
    assert v.open(msgs[4]) is None  # fell below the window
    assert v.open(msgs[WINDOW + 3])
    older = signer(store, "r01", incarnation=9)
    assert v.open(older.seal(award("r01"))) is None  # a message of a previous life
    newer = signer(store, "r01", incarnation=11)
    assert v.open(newer.seal(award("r01")))  # restarted: its counter begins again
    assert v.counters == {"refused.replay": 2}


def submit() -> bytes:
    return json.dumps({"kind": "submit", "sender": "client-7"}).encode()


def test_sessions_of_one_tool_key_sign_side_by_side_and_each_replay_is_refused(store: Keystore) -> None:
    """A run's client and an operator's ``hwrom task submit`` both sign as ``cli``: the newer session
    must not lock the older one out (a robot's newer incarnation does end its older one)."""
    v = verifier(store)
    run, operator = signer(store, "cli", incarnation=10), signer(store, "cli", incarnation=20)
    first = run.seal(submit())
    assert v.open(first) and v.open(operator.seal(submit()))
    assert v.open(run.seal(submit())) and v.open(operator.seal(submit()))
    assert v.open(first) is None  # a replay in either session is still refused
    assert v.counters == {"refused.replay": 1}


def test_a_tool_keys_forgotten_sessions_stay_refused(store: Keystore) -> None:
    v = verifier(store)
    sessions = [signer(store, "cli", incarnation=i) for i in range(1, TOOL_SESSIONS + 3)]
    for s in sessions[1:]:  # 2 .. TOOL_SESSIONS+2: the last one makes 2 the oldest forgotten
        assert v.open(s.seal(submit()))
    # fresh counters, so that only the sessions' age can refuse them: 2 was forgotten, 1 is older still
    assert v.open(sessions[1].seal(submit())) is None and v.open(sessions[0].seal(submit())) is None
    assert v.open(sessions[2].seal(submit()))  # 3 is kept
    assert v.counters == {"refused.replay": 2}


@given(st.binary(max_size=300))
def test_garbage_never_raises(store: Keystore, data: bytes) -> None:
    v = verifier(store)
    assert v.open(data) is None or data.startswith(MAGIC)
    assert v.open(MAGIC + data) is None
