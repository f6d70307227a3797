"""A secured run on real processes under attack: forged, replayed, revoked-signer, tampered and unsigned
awards reach the robots' inboxes through the router, and each is refused, counted by its reason, and
the run completes.

The attacker holds the router's certificate (the access control lets a router write anywhere: a
compromised second router is the insider that only signatures stop), the signing key of a robot that
was revoked before the run, and that of r06, a member of the run.
"""

from __future__ import annotations

import queue
from pathlib import Path

import pytest

from hwrom.cli.run import RunOptions, robot_ids, run_scenario
from hwrom.cli.scenario import load
from hwrom.secure.keystore import Keystore
from hwrom_net.secure import Identity, tls_pairs
from hwrom_net.signing import REASONS, SIG_LEN, Signer
from hwrom_net.transport import NetConfig, Transport

pytestmark = pytest.mark.processes

ATTACKS = ("replay", "impersonation", "revoked", "bad_signature", "unsigned")


def test_forged_replayed_and_revoked_awards_are_refused_and_the_run_completes(tmp_path: Path) -> None:
    sc = load("visit")
    store = Keystore.init(tmp_path / "keys", sc.society, robot_ids(sc.robots) + ["r99"])
    revoked_seed = bytes.fromhex(store.sign_key("r99").read_text())
    store.revoke("r99")
    forgers = {"impersonation": Signer(sc.society, "r06", bytes.fromhex(store.sign_key("r06").read_text())),
               "revoked": Signer(sc.society, "r99", revoked_seed)}
    sent = dict.fromkeys(ATTACKS, 0)
    state: dict = {}

    def attack(client, group, run_dir, ending: bool = False) -> None:
        if ending:
            return
        if "t" not in state:  # the attacker joins once the run is under way
            t = state["t"] = Transport(NetConfig(connect=client.t.net.connect,
                                                 extra=tls_pairs(Identity(store.root, "router"), listen=False)))
            t.subscribe(f"hwrom/{sc.society}/inbox/**", "sniff", remote_only=True)  # not its own puts
            return
        t: Transport = state["t"]
        while True:
            try:
                item = t.inbox.get_nowait()
            except queue.Empty:
                return
            if b'"kind":"award"' not in item.payload or sum(sent.values()) >= 40:
                continue
            key, sealed = item.key, item.payload
            n = int.from_bytes(sealed[5:7], "big")
            inner = sealed[7 + n:-SIG_LEN]
            t.put(key, sealed)  # the same bytes again
            t.put(key, forgers["impersonation"].seal(inner))  # r06 signs the leader's award
            t.put(key, forgers["revoked"].seal(inner))
            t.put(key, sealed[:7 + n] + inner.replace(b'"price":', b'"price": 0.0, "x":') + sealed[-SIG_LEN:])
            t.put(key, inner)
            for reason in ATTACKS:
                sent[reason] += 1

    try:
        report = run_scenario(sc, RunOptions(runs_dir=tmp_path / "runs", secure=True, keys_dir=store.root),
                              tick=attack)
    finally:
        if "t" in state:
            state["t"].close()
    assert report["result"] == "ok", report["reason"]
    assert sent["replay"] > 0, "no award was ever seen to attack"
    refused = report["messages"]["refused"]
    # the verifier refused for no other reason, and no more than was sent: no legitimate message was refused
    assert set(refused) & REASONS == set(ATTACKS), refused  # (the core counts its own reasons beside the verifier's)
    for reason in ATTACKS:
        assert 1 <= refused[reason] <= sent[reason], (reason, refused, sent)
