"""Task kinds, one module each, behind the plug-in contract of :mod:`.base`.

``DEFAULT_KINDS`` is the registry a robot process uses unless told otherwise;
:func:`register` adds a user's kind to it (subclass :class:`TaskKind`, no core
change), :func:`kind_of` looks one up. Kinds of installed packages come through the ``hwrom.kinds``
entry points (:mod:`.installed`): every robot process loads them at start.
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
    """The default registry's kind of ``task``, the installed plug-ins loaded first (once).

    Raises:
        KeyError: no such kind is registered (naming the plug-in of that name that failed to load).
    """
    from .installed import broken_for, load_installed

    load_installed()
    try:
        return DEFAULT_KINDS.get(task)
    except KeyError as exc:
        broken = broken_for(task.kind)
        raise KeyError(f"{exc.args[0]} ({broken})" if broken else exc.args[0]) from None


__all__ = [
    "ORGANISE_PENALTY_S", "BidContext", "Bounds", "Coord", "Discovery", "KindParams", "KindRegistry", "Place", "Plan",
    "Seen", "Steer", "TaskKind", "all_parallel", "subtask_prefix", "Capture", "CaptureParams", "Encircle",
    "EncircleParams", "MAX_LANES", "MAX_LEAVES", "Sweep", "SweepParams", "PUSH_STAGE_M", "Push", "PushParams",
    "Transport", "TransportParams", "push_steer", "Visit", "VisitParams", "DEFAULT_KINDS", "register", "kind_of",
]
