"""One way to read a TOML file the user wrote: built-in by name, parsed, validated, one-line errors.

Scenario, nemesis and cluster files all go through here, so they fail alike: the
file and the first field that does not validate, in one line, and nothing starts.
"""

from __future__ import annotations

import logging
import re
import tomllib
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType
from typing import Callable, TypeVar

from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)
log = logging.getLogger(__name__)


def announced(group: str) -> dict[str, tuple[Path, str]]:
    """The TOML files installed packages announce in the entry-point ``group`` (``hwrom.scenarios``,
    ``hwrom.nemeses``): name -> (file, where from). An entry point names a path (a file, or a directory
    of ``*.toml``) or a module (its directory); each file is named by its stem, the first announced
    winning. A broken one is logged and left out, never fatal."""
    out: dict[str, tuple[Path, str]] = {}
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        dist = f"{ep.dist.metadata['Name']} {ep.dist.version}" if ep.dist is not None else "?"
        try:
            obj = ep.load()
            base = Path(obj.__file__).parent if isinstance(obj, ModuleType) else Path(obj)
        except Exception as exc:  # the plug-in's fault
            log.warning("%s plug-in %s = %s (from %s) not loaded: %s", group, ep.name, ep.value, dist, exc)
            continue
        for f in [base] if base.is_file() else sorted(base.glob("*.toml")):
            out.setdefault(f.stem, (f, f"plug-in {ep.name} = {ep.value} (from {dist})"))
    return out


def resolve_named(ref: str | Path, builtin: Path, group: str, what: str, error: type[ValueError]) -> Path:
    """:func:`resolve`, with the files of installed packages (:func:`announced`) after the built-in ones.

    Raises:
        error: none of these, naming the built-in and installed ones.
    """
    p = Path(ref)
    if not p.is_file() and p.suffix == "" and not (builtin / f"{p.name}.toml").is_file():
        found = announced(group)
        if p.name in found:
            return found[p.name][0]
        if found:
            names = ", ".join(sorted(q.stem for q in builtin.glob("*.toml")) + sorted(found))
            raise error(f"{what} {ref}: no such file (built-in and installed: {names})")
    return resolve(ref, builtin, what, error)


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
