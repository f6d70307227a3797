"""The raw Zenoh floor of the auction benchmark: the responder's handling, and real responder processes."""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import time
from typing import Callable, Iterator

import pytest

from hwrom.bench.floor import (
    Responder,
    alive_all,
    alive_key,
    cfp_payload,
    measure_floor,
    ping_key,
    pong_key,
    summarise,
)
from hwrom_net.keys import Keys

from ..conftest import next_matching
from hwrom_net.transport import EmbeddedRouter, Incoming, NetConfig, Transport
from schemas import CallForProposals, Propose, Refuse, decode, encode

DEADLINE_S = 20.0


# --- in process: keys, the responder's handling, the summary ---------------------


def test_floor_keys_live_under_the_society_root_apart_from_robot_tokens() -> None:
    keys = Keys("s1")
    assert ping_key(keys) == "hwrom/s1/floor/ping"
    assert pong_key(keys, "p1") == "hwrom/s1/floor/pong/p1"
    assert alive_key(keys, "r1") == "hwrom/s1/floor/alive/r1"
    assert alive_all(keys) == "hwrom/s1/floor/alive/*"
    assert not alive_key(keys, "r1").startswith(keys.alive_all[:-1])
    with pytest.raises(ValueError):
        pong_key(keys, "bad/id")


def test_responder_answers_a_call_with_one_bid_to_the_caller() -> None:
    keys = Keys("s1")
    r = Responder(keys, "r7")
    auction_id, payload = cfp_payload("pinger", 3)
    cfp = decode(payload)
    assert isinstance(cfp, CallForProposals) and cfp.items[0].kind == "visit"
    key, data = r.handle(payload)
    assert key == pong_key(keys, "pinger")
    reply = decode(data)
    assert isinstance(reply, Propose)
    assert (reply.sender, reply.to, reply.auction_id) == ("r7", "pinger", auction_id)
    assert [b.task_id for b in reply.bids] == [cfp.items[0].id]
    assert (r.answered, r.dropped) == (1, 0)


@pytest.mark.parametrize("garbage", [b"", b"\xff\xfe", b"{not json", b'{"kind": "cfp"}', b"[]" * 10,
                                     None, b"x" * (2 << 20)])
def test_responder_counts_and_drops_garbage(garbage) -> None:
    r = Responder(Keys("s1"), "r7")
    assert r.handle(garbage) is None
    assert (r.answered, r.dropped) == (0, 1)
    assert r.handle(cfp_payload("p", 1)[1]) is not None  # and carries on


def test_responder_drops_a_valid_message_that_is_not_a_call() -> None:
    r = Responder(Keys("s1"), "r7")
    other = Refuse(msg_id="m1", sender="x1", to="r7", auction_id="a1")
    assert r.handle(encode(other)) is None and r.dropped == 1


def test_summarise() -> None:
    stats = summarise([float(i) for i in range(1, 101)])
    assert stats["n"] == 100
    assert stats["median_ms"] == pytest.approx(50.5)
    assert stats["p99_ms"] == pytest.approx(99.01)
    with pytest.raises(ValueError):
        summarise([])
    with pytest.raises(ValueError):
        summarise([1.0, math.nan])


def test_measure_floor_rejects_bad_sizes() -> None:
    for n, rounds, warmup in ((0, 1, 0), (1, -1, 0), (1, 1, -1)):
        with pytest.raises(ValueError):
            measure_floor("tcp/127.0.0.1:1", "s1", n, rounds, warmup)


# --- real processes ---------------------------------------------------------------


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.processes
def test_measure_floor_samples_every_round_and_stops_every_responder(router: EmbeddedRouter) -> None:
    pids: list[int] = []
    samples = measure_floor(router.endpoint, "floortest", n=3, rounds=20, warmup=5, on_ready=pids.extend)
    assert len(samples) == 20
    assert all(math.isfinite(s) and s > 0 for s in samples)
    assert len(set(pids)) == 3
    assert all(gone(pid) for pid in pids), "a responder outlived measure_floor"
    stats = summarise(samples)
    assert stats["n"] == 20 and 0 < stats["median_ms"] <= stats["p99_ms"]


def is_reply_to(auction_id: str) -> Callable[[Incoming], bool]:
    def pred(item: Incoming) -> bool:
        if item.tag != "pong":
            return False
        msg = decode(item.payload or b"")
        return isinstance(msg, Propose) and msg.auction_id == auction_id

    return pred


@pytest.fixture
def responder(router: EmbeddedRouter) -> Iterator[tuple[subprocess.Popen[bytes], Transport, Keys]]:
    """One responder process ``g1`` and a tester transport that has seen its token."""
    keys = Keys("floorgarbage")
    proc = subprocess.Popen(
        [sys.executable, "-m", "hwrom.bench.floor", "responder", "--connect", router.endpoint,
         "--society", keys.society, "--id", "g1", "--lease-ms", "1000"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    tester = Transport(NetConfig(mode="client", connect=(router.endpoint,)))
    try:
        tester.subscribe(pong_key(keys, "tester"), "pong")
        tester.watch_alive(alive_key(keys, "g1"), "alive")
        next_matching(tester.inbox, lambda i: i.tag == "alive" and i.alive is True)
        yield proc, tester, keys
    finally:
        tester.close()
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=DEADLINE_S)


def call_until_answered(tester: Transport, keys: Keys, first_round: int) -> int:
    """Send calls until one is answered (routes settle asynchronously); the next free round number."""
    deadline = time.monotonic() + DEADLINE_S
    r = first_round
    while time.monotonic() < deadline:
        auction_id, payload = cfp_payload("tester", r)
        r += 1
        tester.put(ping_key(keys), payload)
        try:
            next_matching(tester.inbox, is_reply_to(auction_id), timeout_s=0.2)
            return r
        except AssertionError:
            continue
    raise AssertionError("the responder never answered")


@pytest.mark.processes
def test_responder_survives_garbage_and_answers_the_next_call(responder) -> None:
    proc, tester, keys = responder
    r = call_until_answered(tester, keys, 0)
    tester.put(ping_key(keys), b"\x00\xffnot a message{")
    tester.put(ping_key(keys), encode(Refuse(msg_id="m1", sender="tester", to="g1", auction_id="a")))
    auction_id, payload = cfp_payload("tester", r)
    tester.put(ping_key(keys), payload)  # same publisher, same key: after the garbage
    reply = decode(next_matching(tester.inbox, is_reply_to(auction_id)).payload)
    assert reply.sender == "g1" and reply.to == "tester"
    assert proc.poll() is None

    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0
    assert b"dropped 2" in err, err.decode(errors="replace")


@pytest.mark.processes
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_responder_exits_cleanly_on_a_stop_signal(responder, sig) -> None:
    proc, tester, keys = responder
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0
    assert b"answered 0, dropped 0" in err  # the loop ended and the transport was closed
    gone_item = next_matching(tester.inbox, lambda i: i.tag == "alive" and i.alive is False)
    assert gone_item.key == alive_key(keys, "g1")
