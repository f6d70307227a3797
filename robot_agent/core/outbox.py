"""The core's outbox: effects collected during one call, plus message ids and counters."""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

from schemas import ProtocolMessage

from .effects import Abort, Channel, Effect, Execute, Record, Send

log = logging.getLogger("hwrom.core")


class Outbox:
    """Collects effects for the driver, hands out message ids unique to this robot, and counts.

    ``generation`` grows by one each time the driver drains the effects: a deadline
    that must run from when a message *left* (an award's confirmation time, a call's
    closing time) is armed only at the first entry point after a drain, with that
    entry's ``now`` (see ``Manager.arm``).
    """

    def __init__(self, me: str, incarnation: str = "") -> None:
        self.me = me
        #: this process's life (a restarted robot has a new one): message ids of one life never repeat
        #: those of another, which receivers still hold in their duplicate window
        self._prefix = f"{me}:{incarnation}." if incarnation else f"{me}:"
        self.effects: list[Effect] = []
        self.local: list[ProtocolMessage] = []  #: messages to ourselves, handled in the same call
        self.stats: Counter[str] = Counter()
        self.generation = 0
        self._seq = 0

    def new_id(self) -> str:
        self._seq += 1
        return f"{self._prefix}{self._seq}"

    def send(self, msg: ProtocolMessage, channel: Channel = "bcast", to: str | None = None) -> None:
        self.stats[f"sent.{msg.kind}"] += 1
        if channel == "inbox" and to == self.me:
            self.local.append(msg)
            return
        self.effects.append(Send(msg, channel, to))
        if channel == "bcast":
            self.local.append(msg)  # the network never echoes our own broadcast back

    def execute(self, effect: Execute | Abort) -> None:
        self.effects.append(effect)

    def record(self, name: str, term: int = 0, **data: Any) -> None:
        log.debug("%s %s term=%s %s", self.me, name, term, data)
        self.effects.append(Record(name, term, data))

    def drop(self, why: str, msg: ProtocolMessage) -> None:
        """Count and log a message the protocol ignores (late, stale, duplicate, ...)."""
        self.stats[f"dropped.{why}"] += 1
        log.debug("%s dropped %s %s from %s", self.me, why, msg.kind, msg.sender)

    def refuse(self, why: str, msg: ProtocolMessage) -> None:
        """Count and log a message refused as hostile or unauthorised (wrong sender, ``to`` or term).

        The log is rate-limited per reason (the first three, then every hundredth): a flood of forged
        messages must not turn into a flood of disk writes; the counters keep every one.
        """
        n = self.stats[f"refused.{why}"] = self.stats[f"refused.{why}"] + 1
        self.stats["refused"] += 1
        level = logging.INFO if n <= 3 or n % 100 == 0 else logging.DEBUG
        log.log(level, "%s refused %s from %s: %s (%d so far)", self.me, msg.kind, msg.sender, why, n)

    def drain(self) -> list[Effect]:
        out, self.effects = self.effects, []
        self.generation += 1
        return out
