"""Loading scenario files: TOML validated by pydantic, one-line errors naming the field."""

from __future__ import annotations

import tomllib
from pathlib import Path

from pydantic import ValidationError

from robot_agent.kinds import kind_of
from schemas.scenario import Scenario

BUILTIN = Path(__file__).parent / "scenarios"


class ScenarioError(ValueError):
    """The scenario file cannot be used; the message is one line and names the field."""


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN.glob("*.toml"))


def resolve(ref: str | Path) -> Path:
    """A path to a scenario file, or the name of a built-in one (``visit``)."""
    p = Path(ref)
    if p.is_file():
        return p
    if p.suffix == "" and (BUILTIN / f"{p.name}.toml").is_file():
        return BUILTIN / f"{p.name}.toml"
    raise ScenarioError(f"scenario {ref}: no such file (built-in scenarios: {', '.join(builtin_names())})")


def load(ref: str | Path, **overrides: object) -> Scenario:
    """Read, parse and validate a scenario; ``overrides`` (not None) replace top-level fields.

    Raises:
        ScenarioError: missing file, bad TOML, or a field that does not validate.
    """
    path = resolve(ref)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "<file>"
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise ScenarioError(f"{path}: field {where}: {err['msg']}{more}") from None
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
