"""The Zenoh transport over an embedded router on loopback (one process, real sessions).

The ``router`` fixture (an EmbeddedRouter, closed at teardown) comes from tests/conftest.py.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path
from typing import Callable, Iterator

import pytest

from hwrom_net.transport import EmbeddedRouter, Incoming, NetConfig, Transport

from ..conftest import next_matching

DEADLINE_S = 10.0


@pytest.fixture
def open_transport(router: EmbeddedRouter) -> Iterator[Callable[..., Transport]]:
    """Open client transports to the router; every one is closed at the end."""
    opened: list[Transport] = []

    def make(net: NetConfig | None = None) -> Transport:
        t = Transport(net or NetConfig(mode="client", connect=(router.endpoint,)))
        opened.append(t)
        return t

    try:
        yield make
    finally:
        for t in reversed(opened):
            t.close()


def put_until_heard(sender: Transport, receiver: Transport, key: str, timeout_s: float = DEADLINE_S,
                    payload: bytes = b"probe") -> list[bytes]:
    """Publish ``payload`` until the receiver hears it (a subscription's declaration travels asynchronously,
    and a session starved past its lease under load loses what was sent meanwhile); what it heard before."""
    deadline = time.monotonic() + timeout_s
    before: list[bytes] = []
    while time.monotonic() < deadline:
        sender.put(key, payload)
        try:
            item = receiver.inbox.get(timeout=0.05)
        except queue.Empty:
            continue
        if item.payload == payload:
            return before
        before.append(item.payload)
    raise AssertionError(f"nothing heard on {key}")


def eventually(predicate: Callable[[], bool], timeout_s: float = DEADLINE_S) -> bool:
    """Poll ``predicate`` (each call is itself a bounded network round trip) until true or the deadline."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)  # poll interval, not the wait itself
    return predicate()


def drain(inbox: "queue.Queue[Incoming]") -> None:
    while True:
        try:
            inbox.get_nowait()
        except queue.Empty:
            return


def test_pub_sub_delivers_into_the_inbox_with_the_subscription_tag(open_transport) -> None:
    a, b = open_transport(), open_transport()
    b.subscribe("hwrom/t/topic/one", "one")
    b.subscribe("hwrom/t/topic/*", "any")
    put_until_heard(a, b, "hwrom/t/topic/one")
    a.put("hwrom/t/topic/one", b"first")  # wait for both tags' copies of it
    next_matching(b.inbox, lambda i: i.payload == b"first" and i.tag == "any")
    drain(b.inbox)

    a.put("hwrom/t/topic/one", b"hello")
    a.put("hwrom/t/topic/two", b"world")
    got = set()
    while len(got) < 3:
        item = next_matching(b.inbox, lambda i: i.payload in (b"hello", b"world"))
        got.add((item.tag, item.key, item.payload))
    assert got == {("one", "hwrom/t/topic/one", b"hello"), ("any", "hwrom/t/topic/one", b"hello"),
                   ("any", "hwrom/t/topic/two", b"world")}
    assert item.alive is None and item.query is None


def test_every_publication_declares_json(open_transport) -> None:
    a, b = open_transport(), open_transport()
    b.subscribe("hwrom/t/enc/*", "enc", with_encoding=True)
    put_until_heard(a, b, "hwrom/t/enc/one")
    a.put("hwrom/t/enc/one", b'{"kind":"x"}')
    a.publisher("hwrom/t/enc/two", drop_when_congested=True, express=True).put(b"{}")
    got = {next_matching(b.inbox, lambda i: i.payload in (b'{"kind":"x"}', b"{}")).key for _ in range(2)}
    assert got == {"hwrom/t/enc/one", "hwrom/t/enc/two"}
    drain(b.inbox)
    a.put("hwrom/t/enc/one", b"[1]")
    item = next_matching(b.inbox, lambda i: i.payload == b"[1]")
    assert item.encoding == "application/json"


def test_a_subscription_that_does_not_ask_gets_no_encoding(open_transport) -> None:
    a, b = open_transport(), open_transport()
    b.subscribe("hwrom/t/enc2", "enc")
    put_until_heard(a, b, "hwrom/t/enc2")
    a.put("hwrom/t/enc2", b"{}")
    assert next_matching(b.inbox, lambda i: i.payload == b"{}").encoding is None


def test_a_remote_only_subscription_never_hears_its_own_session(open_transport) -> None:
    me, other = open_transport(), open_transport()
    me.subscribe("hwrom/t/bcast", "proto", remote_only=True)
    put_until_heard(other, me, "hwrom/t/bcast")
    me.put("hwrom/t/bcast", b"mine")
    # zenoh keeps one publisher's order, not two's: wait for theirs, then give mine as long again (each
    # published until heard: once, under the whole suite's load, a single put of theirs never came)
    assert b"mine" not in put_until_heard(other, me, "hwrom/t/bcast", payload=b"theirs")
    assert b"mine" not in put_until_heard(other, me, "hwrom/t/bcast", payload=b"again")


def test_liveliness_put_then_delete_when_the_session_closes(open_transport) -> None:
    watcher = open_transport()
    early = open_transport()
    early.token("hwrom/t/alive/early")
    watcher.watch_alive("hwrom/t/alive/*", "alive")
    # A token declared before the watch replays as PUT.
    next_matching(watcher.inbox, lambda i: i.key == "hwrom/t/alive/early" and i.alive is True)

    robot = open_transport()
    robot.token("hwrom/t/alive/r1")
    put = next_matching(watcher.inbox, lambda i: i.key == "hwrom/t/alive/r1")
    assert (put.tag, put.alive) == ("alive", True)
    # Asked from a session without a liveliness subscriber: on one that has one,
    # zenoh 1.10.2's liveliness get now and then answers [] at once.
    prober = open_transport()
    assert eventually(lambda: "hwrom/t/alive/r1" in prober.alive_now("hwrom/t/alive/*"))

    robot.close()
    gone = next_matching(watcher.inbox, lambda i: i.key == "hwrom/t/alive/r1")
    assert (gone.tag, gone.alive) == ("alive", False)
    assert eventually(lambda: prober.alive_now("hwrom/t/alive/*") == ["hwrom/t/alive/early"])
    robot.close()  # closing twice is harmless


def test_queryable_is_answered_through_get(open_transport) -> None:
    server, client = open_transport(), open_transport()
    server.queryable("hwrom/t/org/r1", "org")
    stop = threading.Event()
    seen: list[Incoming] = []

    def serve() -> None:  # the server's one loop: it owns the replies
        while not stop.is_set():
            try:
                item = server.inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            seen.append(item)
            # item.key is the asker's key expression (may be a wildcard): reply on our own key.
            server.reply(item.query, "hwrom/t/org/r1", b"echo:" + (item.payload or b""))
            server.finish(item.query)

    loop = threading.Thread(target=serve, daemon=True)
    loop.start()
    try:
        deadline = time.monotonic() + DEADLINE_S
        replies: list[tuple[str, bytes]] = []
        while not replies and time.monotonic() < deadline:  # until the queryable is routed
            replies = client.get("hwrom/t/org/*", payload=b"hi", timeout_s=1.0)
        assert replies == [("hwrom/t/org/r1", b"echo:hi")]
        assert (seen[-1].tag, seen[-1].key, seen[-1].payload) == ("org", "hwrom/t/org/*", b"hi")
    finally:
        stop.set()
        loop.join(timeout=5)
    assert client.get("hwrom/t/nobody/*", timeout_s=0.5) == []


USER_CONFIG = """\
// a user's own Zenoh config (JSON5: comments and trailing commas are fine)
{{
  mode: "client",
  connect: {{ endpoints: ["{endpoint}"] }},
  listen: {{ endpoints: [] }},
  scouting: {{ multicast: {{ enabled: false }} }},
  transport: {{ link: {{ tx: {{ lease: 3210, }} }} }},
}}
"""


def test_a_user_config_file_is_honoured(router: EmbeddedRouter, open_transport, tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(USER_CONFIG.format(endpoint=router.endpoint))

    own = NetConfig(config_file=str(path), override=False, connect=("tcp/127.0.0.1:1",))
    assert own.to_zenoh().get_json("transport/link/tx/lease") == "3210"
    # Fields are applied on top when override is on (the default).
    assert NetConfig(config_file=str(path), lease_ms=700).to_zenoh().get_json("transport/link/tx/lease") == "700"

    # The file's endpoint, not NetConfig's unreachable one, is what the session uses.
    a, b = open_transport(own), open_transport()
    b.subscribe("hwrom/t/cfg", "cfg")
    put_until_heard(a, b, "hwrom/t/cfg")


def test_zenoh_config_env_var_names_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "env.json5"
    path.write_text(USER_CONFIG.format(endpoint="tcp/127.0.0.1:7447"))
    monkeypatch.setenv("ZENOH_CONFIG", str(path))
    assert NetConfig.from_env().config_file == str(path)
    assert NetConfig.from_env(config_file="other.json5").config_file == "other.json5"


def test_a_missing_config_file_raises_file_not_found(tmp_path: Path) -> None:
    net = NetConfig(config_file=str(tmp_path / "missing.json5"))
    with pytest.raises(FileNotFoundError):
        net.to_zenoh()
    with pytest.raises(FileNotFoundError):
        Transport(net)
