"""Helpers to drive one core object by hand and read what it asked for."""

from __future__ import annotations

from robot_agent.core import Execute, Record, Send
from robot_agent.core.port import Port


def sent(port: Port, kind: str | None = None) -> list:
    """Messages the port was asked to send (and clears nothing)."""
    return [e.msg for e in port.effects if isinstance(e, Send) and (kind is None or e.msg.kind == kind)]


def sends(port: Port, kind: str | None = None) -> list[Send]:
    return [e for e in port.effects if isinstance(e, Send) and (kind is None or e.msg.kind == kind)]


def executes(port: Port) -> list[str]:
    return [e.task.id for e in port.effects if isinstance(e, Execute)]


def records(port: Port, name: str) -> list[dict]:
    return [e.data for e in port.effects if isinstance(e, Record) and e.name == name]


def clear(port: Port) -> None:
    port.effects.clear()
    port.local.clear()
