"""``hwrom view --connect ENDPOINT``: a live society seen over Zenoh, subscribing and querying only.

The world publishes its run events (``trace``, ``capture``, ``fault`` ...) on ``events/world``:
they go into the history as they come. The robots do not publish theirs, so the organisation
is queried (``org/*``, what ``hwrom org`` asks) every ``org_every_s`` and each change is turned
into the event the robots would have recorded (``elected``, ``team_formed``, ``team_elected``,
``confirmed``): the same :class:`~hwrom.view.history.History` draws it, to the sampling period.
Nothing is ever put on the society's keys.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from pathlib import Path
from typing import Any, Callable

from hwrom_net.keys import Keys

from .history import History, arena_of

log = logging.getLogger(__name__)
VIEWER = "viewer"  #: the source of the organisation events a view derives from its queries


def org_events(tree: Any, seen: dict, now: float) -> list[dict]:
    """Events for what changed in the assembled organisation ``tree`` (an :class:`schemas.OrgNode`) since
    ``seen`` (updated in place): a new society leader or term, a new team, a team's new leader or term,
    a goal's new holder."""
    out: list[dict] = []

    def ev(robot: str, name: str, term: int, **data: Any) -> None:
        out.append({"ts": now, "robot": robot, "term": term, "name": name, "data": data})

    if tree.leader and seen.get("society") != (tree.leader, tree.term):
        seen["society"] = (tree.leader, tree.term)
        ev(tree.leader, "elected", tree.term, leader=tree.leader)

    def walk(node: Any, parent_leader: str | None) -> None:
        for child in node.children:
            team = child.id_ros.removeprefix("ros-")
            if child.leader is None:
                continue
            leaf = list(child.goals) == [team]
            if leaf:
                if seen.get(("holder", team)) != child.leader:
                    seen[("holder", team)] = child.leader
                    ev(child.leader, "confirmed", child.term, task=team, manager=node.leader)
            else:
                known = seen.get(("team", team))
                if known is None:
                    if child.level == 1 and tree.leader:  # a goal of the society's
                        ev(tree.leader, "adopted", tree.term, task=team, holder=child.leader)
                    ev(child.leader, "team_formed", child.term or 1, team=team, level=child.level,
                       goals=list(child.goals), parent=node.leader)
                elif known != (child.leader, child.term):
                    ev(child.leader, "team_elected", child.term, team=team, leader=child.leader, level=child.level,
                       previous=known[0])
                seen[("team", team)] = (child.leader, child.term)
            walk(child, child.leader)
    walk(tree, tree.leader)
    return out


class ZenohSource:
    """A live society's history from its world's events and its organisation's answers.

    ``transport`` needs ``subscribe``, ``get``, ``inbox`` and ``close`` (a
    :class:`hwrom_net.transport.Transport`); ``assemble`` turns the org replies into one tree.
    """

    def __init__(self, transport: Any, keys: Keys, assemble: Callable[[list[bytes]], Any],
                 org_every_s: float = 1.0, clock: Callable[[], float] = time.time) -> None:
        self.transport, self.keys, self._assemble = transport, keys, assemble
        self.run_dir = Path(f"zenoh:{keys.society}")
        self.lock = threading.Lock()
        self.history = History([], arena_of({}))
        self._seen: dict = {}
        self._clock = clock
        self._org_every = org_every_s
        self._last_org = -1e9
        self._stopped = False
        transport.subscribe(keys.events("world"), "world")

    def poll(self) -> int:
        """Take what the world sent, and ask the organisation when it is due; returns the events added."""
        new: list[dict] = []
        while True:
            try:
                item = self.transport.inbox.get_nowait()
            except queue.Empty:
                break
            try:
                e = json.loads(item.payload)
            except (TypeError, ValueError):
                continue  # malformed: dropped (the world is the only publisher here)
            if isinstance(e, dict) and isinstance(e.get("ts"), (int, float)):
                new.append(e)
                if e.get("name") == "started" and isinstance((e.get("data") or {}).get("spec"), dict):
                    self.history.arena = arena_of({"world": e["data"]["spec"], "name": self.keys.society})
                if e.get("name") == "stopped":
                    self._stopped = True
        now = self._clock()
        if now - self._last_org >= self._org_every:
            self._last_org = now
            try:
                tree = self._assemble([data for _, data in self.transport.get(self.keys.org_all, timeout_s=0.5)])
            except Exception:  # noqa: BLE001 - a society answering badly must not stop the view
                log.exception("organisation query failed")
                tree = None
            if tree is not None:
                new += org_events(tree, self._seen, now)
        if new:
            with self.lock:
                self.history.extend(new)
        return len(new)

    def finished(self) -> bool:
        return self._stopped

    def society(self) -> str | None:
        return self.keys.society

    def close(self) -> None:
        self.transport.close()


def assemble_replies(replies: list[bytes]) -> Any:
    """The org replies (JSON :class:`schemas.OrgNode`) assembled as ``hwrom org`` does; bad ones skipped."""
    from hwrom.cli.org import assemble
    from schemas import OrgNode

    nodes = []
    for data in replies:
        try:
            nodes.append(OrgNode.model_validate_json(data))
        except ValueError:
            continue
    return assemble(nodes)
