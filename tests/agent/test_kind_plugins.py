"""Kinds from entry points (`hwrom.kinds`): a good one is registered with where it came from; a broken one
is one line naming it and left out, never an exception."""

from __future__ import annotations

from importlib.metadata import EntryPoint

from robot_agent.kinds import DEFAULT_KINDS, KindRegistry, Visit
from robot_agent.kinds.installed import GROUP, load_entry_points
from schemas import Task


class Loiter(Visit):
    name = "loiter"


def _ep(name: str, value: str) -> EntryPoint:
    return EntryPoint(name=name, value=value, group=GROUP)


def test_a_good_plugin_is_registered_and_a_broken_one_is_reported_in_one_line():
    reg = KindRegistry(list(DEFAULT_KINDS))
    report = load_entry_points(reg, [
        _ep("loiter", f"{__name__}:Loiter"),
        _ep("missing", "no_such_package_hwrom:Kind"),
        _ep("notakind", "json:dumps"),
        _ep("clash", "robot_agent.kinds:Visit"),
    ])
    assert [(k.kind, k.entry_point) for k in report.loaded] == [("loiter", f"loiter = {__name__}:Loiter")]
    assert reg.get(Task(id="t", kind="loiter", params={"x": 1, "y": 1})).name == "loiter"
    assert [str(b) for b in report.broken] == [
        "plug-in clash = robot_agent.kinds:Visit (from ?) not loaded: TypeError: kind 'visit' is built in",
        "plug-in missing = no_such_package_hwrom:Kind (from ?) not loaded: ModuleNotFoundError: No module named "
        "'no_such_package_hwrom'",
        "plug-in notakind = json:dumps (from ?) not loaded: TypeError: gives function, not a TaskKind (a subclass, "
        "an instance or a list)",
    ]
    assert type(reg.get(Task(id="v", kind="visit", params={"x": 1, "y": 1}))) is Visit  # never replaced
