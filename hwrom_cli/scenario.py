"""Loading scenario files: TOML validated by pydantic, one-line errors naming the field."""

from __future__ import annotations

from pathlib import Path

from robot_agent.kinds import kind_of
from schemas.scenario import Scenario

from . import tomlfile

BUILTIN = Path(__file__).parent / "scenarios"


class ScenarioError(ValueError):
    """The scenario file cannot be used; the message is one line and names the field."""


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN.glob("*.toml"))


def resolve(ref: str | Path) -> Path:
    """A path to a scenario file, or the name of a built-in one (``visit``)."""
    return tomlfile.resolve(ref, BUILTIN, "scenario", ScenarioError)


def load(ref: str | Path, **overrides: object) -> Scenario:
    """Read, parse and validate a scenario; ``overrides`` (not None) replace top-level fields.

    Raises:
        ScenarioError: missing file, bad TOML, or a field that does not validate.
    """
    path = resolve(ref)
    data = tomlfile.read(path, ScenarioError)
    data.update({k: v for k, v in overrides.items() if v is not None})
    scenario = tomlfile.validate(path, data, Scenario, ScenarioError)
    if not scenario.tasks and not scenario.world.evaders:
        raise ScenarioError(f"{path}: field tasks: a scenario needs tasks or world.evaders, or nothing would finish")
    tasks = []
    for i, task in enumerate(scenario.tasks):
        try:
            task = kind_of(task).complete(task, scenario)
            kind_of(task).params(task)
            tasks.append(task)
        except KeyError as exc:
            raise ScenarioError(f"{path}: field tasks.{i}.kind: {exc.args[0]}") from None
        except ValueError as exc:
            detail = str(exc).split(": ", 1)[-1]
            raise ScenarioError(f"{path}: field tasks.{i}.{detail}") from None
    return scenario.model_copy(update={"tasks": tuple(tasks)})
