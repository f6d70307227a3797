"""Loading scenario files: TOML validated by pydantic, one-line errors naming the field."""

from __future__ import annotations

from pathlib import Path

from robot_agent.kinds import kind_of
from schemas.scenario import Scenario

from . import tomlfile
from .geometry import check_task, check_world

BUILTIN = Path(__file__).parent / "scenarios"
SCENARIO_GROUP = "hwrom.scenarios"


class ScenarioError(ValueError):
    """The scenario file cannot be used; the message is one line and names the field."""


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN.glob("*.toml"))


def installed() -> dict[str, tuple[Path, str]]:
    """Scenario files that installed packages announce (entry-point group ``hwrom.scenarios``): name ->
    (file, where from); see :func:`tomlfile.announced`."""
    return tomlfile.announced(SCENARIO_GROUP)


def resolve(ref: str | Path) -> Path:
    """A path to a scenario file, or the name of a built-in one (``visit``) or an installed one.

    Raises:
        ScenarioError: none of these, naming the built-in and installed ones.
    """
    return tomlfile.resolve_named(ref, BUILTIN, SCENARIO_GROUP, "scenario", ScenarioError)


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
