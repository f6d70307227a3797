"""One way to read a TOML file the user wrote: built-in by name, parsed, validated, one-line errors.

Scenario, nemesis and cluster files all go through here, so they fail alike: the
file and the first field that does not validate, in one line, and nothing starts.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Callable, TypeVar

from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


def resolve(ref: str | Path, builtin: Path, what: str, error: type[ValueError]) -> Path:
    """A path to a file, or the name of a built-in one in ``builtin`` (``visit``).

    Raises:
        error: no such file, naming the built-in ones.
    """
    p = Path(ref)
    if p.is_file():
        return p
    if p.suffix == "" and (builtin / f"{p.name}.toml").is_file():
        return builtin / f"{p.name}.toml"
    names = ", ".join(sorted(q.stem for q in builtin.glob("*.toml")))
    raise error(f"{what} {ref}: no such file (built-in: {names})")


def read(path: Path, error: type[ValueError]) -> dict:
    """The TOML document at ``path``.

    Raises:
        error: unreadable, or not valid TOML.
    """
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def first_error(exc: ValidationError) -> tuple[str, str]:
    """(the field, what is wrong with it) of a validation error's first complaint; a check across fields
    that names its field first (``field.path: why``) is credited to that field (inside the table the
    check belongs to: ``failure_detection.suspect_s``)."""
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "<file>"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "value_error" and re.match(r"^[\w.]+: ", msg):
        field, msg = msg.split(": ", 1)
        where = field if where == "<file>" else f"{where}.{field}"
    return where, msg


def validate(path: Path, data: dict, model: type[M], error: type[ValueError],
             fixup: Callable[[str], str] = lambda msg: msg) -> M:
    """``data`` as ``model``.

    Raises:
        error: ``<path>: field <field>: <why> (and N more)``.
    """
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        where, msg = first_error(exc)
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise error(f"{path}: field {where}: {fixup(msg)}{more}") from None
