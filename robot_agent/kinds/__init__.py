"""Task kinds, one module each, behind the plug-in contract of :mod:`.base`.

``DEFAULT_KINDS`` is the registry a robot process uses unless told otherwise;
:func:`register` adds a user's kind to it (subclass :class:`TaskKind`, no core
change), :func:`kind_of` looks one up.
"""

from __future__ import annotations

from .base import (
    ORGANISE_PENALTY_S,
    BidContext,
    Bounds,
    Coord,
    Discovery,
    KindParams,
    KindRegistry,
    Place,
    Plan,
    Seen,
    Steer,
    TaskKind,
    all_parallel,
    subtask_prefix,
)
from .capture import Capture, CaptureParams, Encircle, EncircleParams
from .sweep import MAX_LANES, MAX_LEAVES, Sweep, SweepParams
from .transport import PUSH_STAGE_M, Push, PushParams, Transport, TransportParams, push_steer
from .visit import Visit, VisitParams

from schemas import Task

DEFAULT_KINDS = KindRegistry([Visit(), Sweep(), Capture(), Encircle(), Transport(), Push()])


def register(kind: TaskKind) -> TaskKind:
    """Make ``kind`` available to every robot of this process that uses the default registry."""
    return DEFAULT_KINDS.register(kind)


def kind_of(task: Task) -> TaskKind:
    """The default registry's kind of ``task``.

    Raises:
        KeyError: no such kind is registered.
    """
    return DEFAULT_KINDS.get(task)


__all__ = [
    "ORGANISE_PENALTY_S", "BidContext", "Bounds", "Coord", "Discovery", "KindParams", "KindRegistry", "Place", "Plan",
    "Seen", "Steer", "TaskKind", "all_parallel", "subtask_prefix", "Capture", "CaptureParams", "Encircle",
    "EncircleParams", "MAX_LANES", "MAX_LEAVES", "Sweep", "SweepParams", "PUSH_STAGE_M", "Push", "PushParams",
    "Transport", "TransportParams", "push_steer", "Visit", "VisitParams", "DEFAULT_KINDS", "register", "kind_of",
]
