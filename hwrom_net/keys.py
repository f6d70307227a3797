"""Every Zenoh key expression of a society, built in one place.

All keys live under ``hwrom/<society>/`` so that several societies can share one
Zenoh network. ``docs/protocol.md`` documents this table; keep the two in step.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from schemas import IDENT_PATTERN

_IDENT = re.compile(IDENT_PATTERN)  #: the wire contract's identifier rule, one definition (schemas)
#: Keys every member writes to: each put goes one level down, under its writer's id (``bcast/<from>``,
#: ``inbox/<to>/<from>``, ``tasks/status/<from>``, ``tasks/submit/<from>``), so a router's access
#: control can pin every writer (``docs/security.md``); subscribers take ``<key>/**``, which also
#: matches the key itself, so a writer that names no id is still heard.
_PINNED = re.compile(r"^hwrom/[^/]+/(bcast|tasks/status|tasks/submit|inbox/(?!\*\*$)[^/]+)$")


def check_ident(value: str, what: str) -> str:
    """Return ``value`` if it is safe inside a key expression, else raise ValueError."""
    if not _IDENT.match(value):
        raise ValueError(f"{what} {value!r} must match {_IDENT.pattern}")
    return value


@dataclass(frozen=True)
class Keys:
    """Key expressions of one society."""

    society: str = "default"

    def __post_init__(self) -> None:
        check_ident(self.society, "society")

    @property
    def root(self) -> str:
        return f"hwrom/{self.society}"

    # --- membership -----------------------------------------------------------
    def alive(self, robot: str) -> str:
        """Liveliness token of a robot."""
        return f"{self.root}/alive/{check_ident(robot, 'robot id')}"

    @property
    def alive_all(self) -> str:
        return f"{self.root}/alive/*"

    # --- protocol ------------------------------------------------------------
    @property
    def bcast(self) -> str:
        """Protocol messages for every robot: calls for proposals, hello, elections, status."""
        return f"{self.root}/bcast"

    def inbox(self, participant: str) -> str:
        """Protocol messages addressed to one robot or client."""
        return f"{self.root}/inbox/{check_ident(participant, 'participant id')}"

    @property
    def submit(self) -> str:
        """Task submissions from clients, answered on the client's inbox."""
        return f"{self.root}/tasks/submit"

    @property
    def status(self) -> str:
        """Task status changes, published by each task's manager for observers."""
        return f"{self.root}/tasks/status"

    def events(self, source: str) -> str:
        """Structured run events of one process."""
        return f"{self.root}/events/{check_ident(source, 'event source')}"

    @property
    def events_all(self) -> str:
        return f"{self.root}/events/*"

    def org(self, robot: str) -> str:
        """Queryable: the robot's own organisation node."""
        return f"{self.root}/org/{check_ident(robot, 'robot id')}"

    @property
    def org_all(self) -> str:
        return f"{self.root}/org/*"

    def stats(self, source: str) -> str:
        """Queryable: a process's counters (messages by kind, dropped, malformed)."""
        return f"{self.root}/stats/{check_ident(source, 'stats source')}"

    @property
    def stats_all(self) -> str:
        return f"{self.root}/stats/*"

    # --- world ---------------------------------------------------------------
    def sense(self, robot: str) -> str:
        return f"{self.root}/world/sense/{check_ident(robot, 'robot id')}"

    def cmd(self, robot: str) -> str:
        return f"{self.root}/world/cmd/{check_ident(robot, 'robot id')}"

    @property
    def cmd_all(self) -> str:
        return f"{self.root}/world/cmd/*"

    def body(self, robot: str) -> str:
        return f"{self.root}/world/body/{check_ident(robot, 'robot id')}"

    @property
    def body_all(self) -> str:
        return f"{self.root}/world/body/*"

    def fault(self, robot: str) -> str:
        return f"{self.root}/world/fault/{check_ident(robot, 'robot id')}"

    @property
    def fault_all(self) -> str:
        return f"{self.root}/world/fault/*"

    @property
    def snapshot(self) -> str:
        return f"{self.root}/world/snapshot"

    @property
    def world_events(self) -> str:
        return f"{self.root}/world/events"

    @property
    def world_spec(self) -> str:
        """Queryable of the world server: its WorldSpec (walls, obstacles, boxes) as JSON."""
        return f"{self.root}/world/spec"

    @property
    def world_alive(self) -> str:
        """Liveliness token of the world server."""
        return f"{self.root}/world/alive"

    # --- benchmark floor (hwrom bench auction) ---------------------------------
    @property
    def floor_ping(self) -> str:
        """The floor's call for proposals, pinger to every responder."""
        return f"{self.root}/floor/ping"

    def floor_pong(self, pinger: str) -> str:
        """Each responder's proposal back to one pinger."""
        return f"{self.root}/floor/pong/{check_ident(pinger, 'pinger id')}"

    def floor_alive(self, responder: str) -> str:
        """Liveliness of a floor responder, apart from robots' tokens."""
        return f"{self.root}/floor/alive/{check_ident(responder, 'responder id')}"

    @property
    def floor_alive_all(self) -> str:
        return f"{self.root}/floor/alive/*"

    @staticmethod
    def written_by(key: str, writer: str | None) -> str:
        """The key a put on ``key`` by ``writer`` goes to: one level down for a shared key, else ``key``."""
        return f"{key}/{writer}" if writer is not None and _PINNED.match(key) else key

    @staticmethod
    def heard_on(key: str) -> str:
        """The key expression a subscription to ``key`` takes, so it hears every writer of a shared key."""
        return f"{key}/**" if _PINNED.match(key) else key

    @staticmethod
    def last_segment(key: str) -> str:
        return key.rsplit("/", 1)[-1]
