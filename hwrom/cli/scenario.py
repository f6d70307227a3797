"""Loading scenario files: TOML validated by pydantic, one-line errors naming the field."""

from __future__ import annotations

import logging
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType

from robot_agent.kinds import kind_of
from schemas.scenario import Scenario

from . import tomlfile
from .geometry import check_task, check_world

BUILTIN = Path(__file__).parent / "scenarios"
SCENARIO_GROUP = "hwrom.scenarios"
log = logging.getLogger(__name__)


class ScenarioError(ValueError):
    """The scenario file cannot be used; the message is one line and names the field."""


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN.glob("*.toml"))


def installed() -> dict[str, tuple[Path, str]]:
    """Scenario files that installed packages announce (entry-point group ``hwrom.scenarios``): name ->
    (file, where from). An entry point names a path (a file, or a directory of ``*.toml``) or a module
    (its directory); each file is a scenario by its stem. A broken one is logged and left out."""
    out: dict[str, tuple[Path, str]] = {}
    for ep in sorted(entry_points(group=SCENARIO_GROUP), key=lambda e: e.name):
        dist = f"{ep.dist.metadata['Name']} {ep.dist.version}" if ep.dist is not None else "?"
        try:
            obj = ep.load()
            base = Path(obj.__file__).parent if isinstance(obj, ModuleType) else Path(obj)
        except Exception as exc:  # the plug-in's fault: it is left out, never fatal
            log.warning("scenario plug-in %s = %s (from %s) not loaded: %s", ep.name, ep.value, dist, exc)
            continue
        for f in [base] if base.is_file() else sorted(base.glob("*.toml")):
            out.setdefault(f.stem, (f, f"plug-in {ep.name} = {ep.value} (from {dist})"))
    return out


def resolve(ref: str | Path) -> Path:
    """A path to a scenario file, or the name of a built-in one (``visit``) or an installed one.

    Raises:
        ScenarioError: none of these, naming the built-in and installed ones.
    """
    p = Path(ref)
    if not p.is_file() and p.suffix == "" and not (BUILTIN / f"{p.name}.toml").is_file():
        found = installed()
        if p.name in found:
            return found[p.name][0]
        if found:
            names = ", ".join(builtin_names() + sorted(found))
            raise ScenarioError(f"scenario {ref}: no such file (built-in and installed: {names})")
    return tomlfile.resolve(ref, BUILTIN, "scenario", ScenarioError)


def load(ref: str | Path, **overrides: object) -> Scenario:
    """Read, parse and validate a scenario; ``overrides`` (not None) replace top-level fields, and a
    dict overrides a table key by key (``failure_detection={"suspect_s": 0.5}`` keeps the file's
    ``heartbeat_s``; None values in it are left out).

    Raises:
        ScenarioError: missing file, bad TOML, or a field that does not validate.
    """
    path = resolve(ref)
    data = tomlfile.read(path, ScenarioError)
    for key, value in overrides.items():
        if isinstance(value, dict):
            given = {k: v for k, v in value.items() if v is not None}
            if given and isinstance(data.get(key, {}), dict):  # a non-table stays, for the error to name
                data[key] = data.get(key, {}) | given
        elif value is not None:
            data[key] = value
    return from_data(data, path)


def from_data(data: dict, path: str | Path = "<scenario>") -> Scenario:
    """A scenario from its parsed TOML (a dict), validated as a file's is (``path`` names it in errors);
    each task completed and checked by its kind, and every place a task or a body is put checked against the
    world's walls and obstacles (:mod:`.geometry`).

    Raises:
        ScenarioError: a field that does not validate.
    """
    scenario = tomlfile.validate(Path(path), data, Scenario, ScenarioError)
    if not scenario.tasks and not scenario.world.evaders:
        raise ScenarioError(f"{path}: field tasks: a scenario needs tasks or world.evaders, or nothing would finish")
    try:
        check_world(scenario.world)
    except ValueError as exc:
        raise ScenarioError(f"{path}: field {exc}") from None
    tasks = []
    for i, task in enumerate(scenario.tasks):
        try:
            task = kind_of(task).complete(task, scenario)
            kind_of(task).params(task)
        except KeyError as exc:
            raise ScenarioError(f"{path}: field tasks.{i}.kind: {exc.args[0]}") from None
        except ValueError as exc:
            detail = str(exc).split(": ", 1)[-1]
            raise ScenarioError(f"{path}: field tasks.{i}.{detail}") from None
        try:
            check_task(task, scenario.world)
        except ValueError as exc:  # already "params.x, params.y: ...": no kind's prefix to drop
            raise ScenarioError(f"{path}: field tasks.{i}.{exc}") from None
        tasks.append(task)
    return scenario.model_copy(update={"tasks": tuple(tasks)})
