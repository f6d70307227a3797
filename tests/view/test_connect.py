"""`hwrom view --connect`: a live society's history from the world's events and org queries, with no put."""

from __future__ import annotations

import json
import queue
from types import SimpleNamespace

from hwrom.view.connect import ZenohSource, assemble_replies
from hwrom_net.keys import Keys
from schemas import OrgNode

K = Keys("s")


class QueryOnly:
    """A transport that can subscribe and query, and nothing else (a put would raise AttributeError)."""

    def __init__(self) -> None:
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.subscribed: list[str] = []
        self.org: list[OrgNode] = []

    def subscribe(self, key: str, tag: str) -> None:
        self.subscribed.append(key)

    def get(self, selector: str, timeout_s: float = 2.0) -> list[tuple[str, bytes]]:
        assert selector == K.org_all
        return [(f"s/org/{n.leader}", n.model_dump_json().encode()) for n in self.org]

    def close(self) -> None:
        pass


def world(ts: float, name: str, **data) -> SimpleNamespace:
    e = {"kind": "event", "v": 1, "ts": ts, "robot": "world", "term": 0, "name": name, "data": data}
    return SimpleNamespace(tag="world", key=K.events("world"), payload=json.dumps(e).encode())


def society(leader: str, term: int, team_leader: str, team_term: int) -> list[OrgNode]:
    team = OrgNode(id_ros="ros-capture-e1", leader=team_leader, level=1, term=team_term,
                   goals=("capture-e1.0", "capture-e1.1"),
                   children=(OrgNode(id_ros="ros-capture-e1.0", leader=team_leader, level=2, goals=("capture-e1.0",)),
                             OrgNode(id_ros="ros-capture-e1.1", leader="r05", level=2, goals=("capture-e1.1",))))
    root = OrgNode(id_ros="society", leader=leader, level=0, term=term, goals=("capture-e1",),
                   children=(OrgNode(id_ros="ros-capture-e1", leader=team_leader, level=1),))
    return [root, team]


def test_the_world_and_the_organisation_over_zenoh_make_the_same_history() -> None:
    tr, clock = QueryOnly(), [100.0]
    src = ZenohSource(tr, K, assemble_replies, org_every_s=1.0, clock=lambda: clock[0])
    assert tr.subscribed == [K.events("world")]
    tr.inbox.put(world(100.0, "started", spec={"width": 30.0, "height": 20.0}))
    tr.inbox.put(world(100.2, "trace", step=12, t=0.2, bodies=[["r02", "robot", 1.0, 2.0, 0.5, 0.0],
                                                              ["r05", "robot", 3.0, 2.0, 0.0, 0.0]]))
    tr.inbox.put(SimpleNamespace(tag="world", key="x", payload=b"not json"))  # dropped
    tr.org = society("r01", 1, "r02", 1)
    src.poll()
    s = src.history.state_at(src.history.duration)
    assert src.history.arena["width"] == 30.0
    (team,) = s["tree"]["children"]
    assert (s["society"]["leader"], team["leader"], team["term"]) == ("r01", "r02", 1)
    assert {b["id"]: b["team"] for b in s["bodies"]} == {"r02": "capture-e1", "r05": "capture-e1"}
    # r02 is killed: r05 leads the team in term 2; the next query shows it
    clock[0] = 101.5
    tr.org = society("r01", 1, "r05", 2)
    tr.inbox.put(world(101.4, "trace", step=84, t=1.4, bodies=[["r05", "robot", 3.5, 2.0, 0.5, 0.0]]))
    src.poll()
    s = src.history.state_at(src.history.duration)
    (team,) = s["tree"]["children"]
    assert (team["leader"], team["term"]) == ("r05", 2)
    assert [e["text"] for e in src.history.timeline() if e["name"] == "team_elected"] == \
        ["r05 leads capture-e1 after r02"]
    clock[0] = 101.7  # not due: no second query, no repeated event
    assert src.poll() == 0
