"""The core's outbox: effects collected during one call, plus ids and counters."""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

from schemas import ProtocolMessage

from .effects import Abort, Channel, Effect, Execute, Record, Send

log = logging.getLogger("hwrom.core")


class Port:
    """Collects effects for the driver and hands out message ids unique to this robot."""

    def __init__(self, me: str) -> None:
        self.me = me
        self.effects: list[Effect] = []
        self.local: list[ProtocolMessage] = []  #: messages to ourselves, handled in the same call
        self.stats: Counter[str] = Counter()
        self._seq = 0

    def new_id(self) -> str:
        self._seq += 1
        return f"{self.me}:{self._seq}"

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

    def drain(self) -> list[Effect]:
        out, self.effects = self.effects, []
        return out
