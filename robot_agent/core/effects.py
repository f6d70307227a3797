"""What the sans-IO core asks its driver to do. The driver does it; the core never does I/O."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from schemas import ProtocolMessage, Task

Channel = Literal["bcast", "inbox", "status"]


@dataclass(frozen=True)
class Send:
    """Publish ``msg``: on the broadcast key, on ``to``'s inbox, or on the status key."""

    msg: ProtocolMessage
    channel: Channel = "bcast"
    to: str | None = None


@dataclass(frozen=True)
class Execute:
    """Start doing ``task`` with the body (drive to its goal, push, encircle ...)."""

    task: Task


@dataclass(frozen=True)
class Abort:
    """Stop doing ``task_id`` now."""

    task_id: str
    reason: str


@dataclass(frozen=True)
class Record:
    """A structured event for the run log; the driver stamps the wall-clock time."""

    name: str
    term: int = 0
    data: dict[str, Any] = field(default_factory=dict)


Effect = Send | Execute | Abort | Record
