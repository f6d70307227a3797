"""Where a client's submissions go: the first to the leader it knows (one robot process wakes, not all),
every repeat to all robots (the leader it knew may be gone)."""

from __future__ import annotations

import queue

from hwrom.cli.client import SocietyClient
from hwrom_net.keys import Keys
from schemas import Task, decode


class RecordingTransport:
    """What SocietyClient uses of a Transport: subscribe, put and an inbox (nothing arrives)."""

    def __init__(self) -> None:
        self.inbox: queue.Queue = queue.Queue()
        self.puts: list[tuple[str, bytes]] = []

    def subscribe(self, key: str, tag: str, **kw) -> None:
        pass

    def put(self, key: str, payload: bytes) -> None:
        self.puts.append((key, payload))

    def get(self, selector: str, timeout_s: float = 2.0) -> list:
        return []  # no world answers: tasks are checked by their kind alone


def test_the_first_submit_goes_to_the_known_leader_and_repeats_to_every_robot() -> None:
    t, keys = RecordingTransport(), Keys("s1")
    client = SocietyClient(t, keys, "cli-1", resubmit_s=0.0)
    client.leader = "r07"
    client.submit(Task(id="v1", kind="visit", params={"x": 1.0, "y": 1.0}))
    client.pump(0)  # not accepted: submitted again
    assert [k for k, _ in t.puts] == [keys.inbox("r07"), keys.submit]
    assert {decode(p).task.id for _, p in t.puts} == {"v1"}


def test_without_a_known_leader_the_first_submit_goes_to_every_robot() -> None:
    t, keys = RecordingTransport(), Keys("s1")
    client = SocietyClient(t, keys, "cli-1")
    client.submit(Task(id="v1", kind="visit", params={"x": 1.0, "y": 1.0}))
    assert [k for k, _ in t.puts] == [keys.submit]


def test_a_capture_the_world_repeats_for_a_late_robot_is_counted_once() -> None:
    """The world sends every capture again (``again``) to each robot that asks for its body; a client hears
    them all: its report lists each capture once, and one first heard as a repeat is kept (it started late)."""
    from hwrom_net.transport import Incoming
    from schemas import WorldEvent, encode

    t, keys = RecordingTransport(), Keys("s1")
    client = SocietyClient(t, keys, "cli-1")
    first = WorldEvent(t=12.5, name="capture", subject="e1", detail={"by": "r03"})
    late = WorldEvent(t=30.0, name="capture", subject="e2", detail={"by": "r04", "again": 1.0})
    for ev in (first, first.model_copy(update={"detail": {**first.detail, "again": 1.0}}), late, late):
        t.inbox.put(Incoming("world", keys.world_events, encode(ev)))
    client.pump(0)
    assert [(e.subject, e.t) for e in client.world_events] == [("e1", 12.5), ("e2", 30.0)]
    assert client.captured() == {"e1", "e2"}
