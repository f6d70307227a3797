"""Helpers to drive one core object by hand and read what it asked for."""

from __future__ import annotations

from robot_agent.core import Execute, Record, Send
from robot_agent.core.outbox import Outbox


def sent(port: Outbox, kind: str | None = None) -> list:
    """Messages the port was asked to send (and clears nothing)."""
    return [e.msg for e in port.effects if isinstance(e, Send) and (kind is None or e.msg.kind == kind)]


def sends(port: Outbox, kind: str | None = None) -> list[Send]:
    return [e for e in port.effects if isinstance(e, Send) and (kind is None or e.msg.kind == kind)]


def executes(port: Outbox) -> list[str]:
    return [e.task.id for e in port.effects if isinstance(e, Execute)]


def records(port: Outbox, name: str) -> list[dict]:
    return [e.data for e in port.effects if isinstance(e, Record) and e.name == name]


def clear(port: Outbox) -> None:
    """The driver took the effects (and sent them): deadlines made so far may now be armed."""
    port.drain()
    port.local.clear()
