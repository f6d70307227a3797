"""Task kinds from installed packages: the ``hwrom.kinds`` entry-point group.

A package announces its kinds in its own metadata, as pytest plug-ins do (``pytest11``)::

    [project.entry-points."hwrom.kinds"]
    patrol = "hwrom_patrol:Patrol"

The object an entry point names is a :class:`TaskKind` subclass (instantiated with no arguments), an
instance, or a list or tuple of either. Every robot process and every ``hwrom`` command loads them at
start (:func:`load_installed`), into the default registry. A plug-in that fails to import or gives
something else is recorded with a one-line reason and left out: it never stops a robot, and an
unknown kind's error names it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points

from .base import KindRegistry, TaskKind

log = logging.getLogger(__name__)

GROUP = "hwrom.kinds"


@dataclass(frozen=True)
class Loaded:
    """One kind a plug-in gave: its name, and where it came from."""

    kind: str
    entry_point: str  #: ``patrol = hwrom_patrol:Patrol``
    dist: str  #: the installed package that declares it, with its version


@dataclass(frozen=True)
class Broken:
    """A plug-in left out, and why (one line)."""

    entry_point: str
    dist: str
    reason: str

    def __str__(self) -> str:
        return f"plug-in {self.entry_point} (from {self.dist}) not loaded: {self.reason}"


@dataclass(frozen=True)
class Report:
    loaded: tuple[Loaded, ...] = ()
    broken: tuple[Broken, ...] = ()


def _dist(ep: EntryPoint) -> str:
    d = ep.dist
    return f"{d.metadata['Name']} {d.version}" if d is not None else "?"


def _kinds_of(obj: object) -> list[TaskKind]:
    """Raises: TypeError (one line) if ``obj`` is not a kind, a kind class, or a list of them."""
    items = list(obj) if isinstance(obj, (list, tuple)) else [obj]
    out = []
    for item in items:
        if isinstance(item, type) and issubclass(item, TaskKind):
            item = item()
        if not isinstance(item, TaskKind):
            raise TypeError(f"gives {type(item).__name__}, not a TaskKind (a subclass, an instance or a list)")
        name = getattr(item, "name", None)
        if not isinstance(name, str) or not name:
            raise TypeError(f"{type(item).__name__} has no name")
        if not isinstance(getattr(item, "skill", None), str):
            raise TypeError(f"kind {name!r} has no skill")
        out.append(item)
    return out


def load_entry_points(registry: KindRegistry, eps: list[EntryPoint] | None = None) -> Report:
    """Register every kind of the ``hwrom.kinds`` entry points (or of ``eps``) into ``registry``.

    A built-in kind is never replaced by a plug-in (a plug-in naming one is broken). Never raises
    for a plug-in's fault: it is in the report's ``broken``, and logged.
    """
    loaded: list[Loaded] = []
    broken: list[Broken] = []
    builtin = {k.name for k in registry}
    for ep in sorted(eps if eps is not None else entry_points(group=GROUP), key=lambda e: e.name):
        where = f"{ep.name} = {ep.value}"
        try:
            kinds = _kinds_of(ep.load())
            for kind in kinds:
                if kind.name in builtin:
                    raise TypeError(f"kind {kind.name!r} is built in")
        except Exception as exc:  # the plug-in's fault, whatever it is: reported, never fatal
            first = (str(exc).splitlines() or [""])[0]
            b = Broken(where, _dist(ep), f"{type(exc).__name__}: {first}" if first else type(exc).__name__)
            broken.append(b)
            log.warning("%s", b)
            continue
        for kind in kinds:
            registry.register(kind)
            loaded.append(Loaded(kind.name, where, _dist(ep)))
    return Report(tuple(loaded), tuple(broken))


_report: Report | None = None


def load_installed() -> Report:
    """Load the installed plug-ins into the default registry, once per process; the same report after."""
    global _report
    if _report is None:
        from . import DEFAULT_KINDS

        _report = load_entry_points(DEFAULT_KINDS)
    return _report


def broken_for(kind: str) -> Broken | None:
    """The broken plug-in whose entry point bears ``kind``'s name, if any (for an unknown kind's error)."""
    return next((b for b in load_installed().broken if b.entry_point.split(" = ")[0] == kind), None)
