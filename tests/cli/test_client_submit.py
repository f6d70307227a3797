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
