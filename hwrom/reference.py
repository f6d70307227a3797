"""The reference part of the docs site, generated from the code so it cannot drift from it.

* ``cli.md``: every ``hwrom`` command and option, from the typer app itself;
* ``messages.md``: every wire message (the codec's union) and record, from the pydantic models'
  JSON Schema;
* ``keys.md``: every key expression, from :class:`hwrom_net.keys.Keys`;
* ``files.md``: the scenario, nemesis and cluster files, from their models.

``python -m hwrom.reference OUT_DIR`` writes them; the docs site's build hook
(``docs/hooks/reference.py``) calls :func:`write_reference` before every ``mkdocs build``.
"""

from __future__ import annotations

import inspect
import sys
import typing
from pathlib import Path

import typer
from pydantic import BaseModel

#: key expressions are built with these valid identifiers, then shown as ``<robot>`` and so on
_PLACEHOLDERS = {"robot": "ROBOT", "participant": "PARTICIPANT", "source": "SOURCE", "pinger": "PINGER",
                 "responder": "RESPONDER"}


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ").strip()


# --- the CLI -----------------------------------------------------------------------------------

def _param_row(p) -> str:
    """One option or argument of a command (typer's vendored click: told apart by duck typing)."""
    if getattr(p, "param_type_name", "") == "argument":
        name = f"`{(p.name or '').upper()}`"
    else:
        name = ", ".join(f"`{o}`" for o in [*p.opts, *p.secondary_opts])
    default = "" if p.default in (None, (), []) or callable(p.default) else f"`{p.default}`"
    if getattr(p, "is_flag", False) and p.default is False:
        default = ""
    envvar = f" (env `{p.envvar}`)" if getattr(p, "envvar", None) else ""
    required = "yes" if p.required else ""
    return f"| {name} | {_md_escape(getattr(p, 'help', '') or '')}{envvar} | {default} | {required} |"


def _command_md(cmd, path: list[str], out: list[str]) -> None:
    title = " ".join(path)
    depth = min(len(path), 4)
    out.append(f"{'#' * (depth + 1)} `{title}`\n")
    doc = inspect.cleandoc(cmd.help or "")
    if doc:
        out.append(doc.replace("\b\n", "") + "\n")
    params = [p for p in cmd.params if p.name != "help" and not getattr(p, "hidden", False)]
    if params:
        out.append("| option | what | default | required |\n|---|---|---|---|")
        out.extend(_param_row(p) for p in params)
        out.append("")
    if hasattr(cmd, "commands"):  # a group
        for name in sorted(cmd.commands):
            sub = cmd.commands[name]
            if not getattr(sub, "hidden", False):
                _command_md(sub, [*path, name], out)


def cli_markdown(app: typer.Typer | None = None) -> str:
    """Every command of the ``hwrom`` app (or ``app``), with its options, as Markdown."""
    if app is None:
        from hwrom.cli.main import app
    out = ["# Command line reference\n",
           "Generated from the `hwrom` typer app at build time (`hwrom/reference.py`); "
           "`hwrom COMMAND --help` prints the same.\n"]
    _command_md(typer.main.get_command(app), ["hwrom"], out)
    return "\n".join(out) + "\n"


# --- models ------------------------------------------------------------------------------------

def _type_of(schema: dict) -> str:
    if "$ref" in schema:
        return schema["$ref"].rsplit("/", 1)[-1]
    if "const" in schema:
        return f"`{schema['const']!r}`"
    if "enum" in schema:
        return " \\| ".join(f"`{v!r}`" for v in schema["enum"])
    for key in ("anyOf", "oneOf"):
        if key in schema:
            return " or ".join(_type_of(s) for s in schema[key])
    t = schema.get("type", "any")
    if t == "array":
        if "prefixItems" in schema:
            return "[" + ", ".join(_type_of(s) for s in schema["prefixItems"]) + "]"
        return f"list of {_type_of(schema.get('items', {}))}"
    if t == "object" and "additionalProperties" in schema and isinstance(schema["additionalProperties"], dict):
        return f"map to {_type_of(schema['additionalProperties'])}"
    bounds = [f"{k} {schema[k]}" for k in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum",
                                           "maxLength") if k in schema]
    if "pattern" in schema:
        bounds.append(f"matching `{schema['pattern']}`")
    return t + (f" ({', '.join(str(b) for b in bounds)})" if bounds else "")


def model_markdown(model: type[BaseModel], heading: str = "###") -> str:
    """One model as a heading, its docstring and a table of its fields (from its JSON Schema)."""
    schema = model.model_json_schema(mode="validation")
    required = set(schema.get("required", []))
    doc = inspect.cleandoc(model.__doc__ or "")
    lines = [f"{heading} {model.__name__}\n"]
    if doc and not doc.startswith("Usage docs"):
        lines.append(doc + "\n")
    props = schema.get("properties", {})
    if props:
        lines.append("| field | type | default | description |\n|---|---|---|---|")
        for name, p in props.items():
            default = "required" if name in required else f"`{p['default']!r}`" if "default" in p else ""
            desc = _md_escape(p.get("description", "") or "")
            lines.append(f"| `{name}` | {_md_escape(_type_of(p))} | {_md_escape(default)} | {desc} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def _union_members(union: object) -> list[type[BaseModel]]:
    out: list[type[BaseModel]] = []
    for arg in typing.get_args(union):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            out.append(arg)
        else:
            out.extend(_union_members(arg))
    return out


def messages_markdown() -> str:
    """Every message of the wire contract (``schemas.codec``'s unions) and the records they carry."""
    import schemas
    from schemas import codec

    out = ["# Messages\n",
           "Every message on the wire is one of these frozen pydantic models, JSON-encoded, told apart by "
           "its `kind` and decoded by one function (`schemas.decode`); generated from the models at build "
           "time. Where each goes and who may send it: [the protocol](../protocol.md).\n"]
    seen: set[type] = set()
    for title, union in (("Protocol messages", codec.ProtocolMessage), ("World messages", codec.WorldMessage)):
        out.append(f"## {title}\n")
        for m in _union_members(union):
            if m not in seen:
                seen.add(m)
                out.append(model_markdown(m))
    out.append("## Records inside messages\n")
    for name in ("CooperativeRobot", "Capability", "Motion", "Resource", "Interface", "Profile", "Task", "Norms",
                 "Relation", "OrgNode", "GoalRecord", "Event"):
        m = getattr(schemas, name, None)
        if isinstance(m, type) and issubclass(m, BaseModel) and m not in seen:
            seen.add(m)
            out.append(model_markdown(m))
    return "\n".join(out)


def keys_markdown() -> str:
    """Every key expression of a society, from :class:`hwrom_net.keys.Keys` with placeholders."""
    from hwrom_net.keys import Keys

    k = Keys("SOCIETY")

    def shown(key: str) -> str:
        for word in ("SOCIETY", *_PLACEHOLDERS.values()):
            key = key.replace(word, f"<{word.lower()}>")
        return key

    out = ["# Key expressions\n",
           "Everything a society says is under `hwrom/<society>/`, so societies can share one Zenoh network. "
           "Generated from `hwrom_net.keys.Keys` at build time.\n",
           "| key expression | what |\n|---|---|"]
    for name, member in sorted(vars(type(k)).items()):
        if name.startswith("_") or name in ("society",) or isinstance(member, (staticmethod, classmethod)):
            continue
        if isinstance(member, property):
            value, doc = getattr(k, name), member.__doc__
        elif inspect.isfunction(member):
            params = list(inspect.signature(member).parameters)[1:]
            if not all(p in _PLACEHOLDERS for p in params):
                continue
            value, doc = member(k, *(_PLACEHOLDERS[p] for p in params)), member.__doc__
        else:
            continue
        if isinstance(value, str):
            out.append(f"| `{shown(value)}` | {_md_escape(inspect.cleandoc(doc or name))} |")
    return "\n".join(out) + "\n"


def files_markdown() -> str:
    """The files a user writes: a scenario, a nemesis, a cluster file, from their models."""
    from hwrom.cli import cluster_file
    from hwrom.harness import nemesis
    from schemas import scenario

    out = ["# File formats\n",
           "Each file is TOML, validated by these models; any error is one line naming the field. "
           "Generated from the models at build time.\n",
           "## Scenario (`hwrom up --scenario FILE`)\n"]
    for m in (scenario.Scenario, scenario.WorldSpec, scenario.FailureDetection, scenario.Rect, scenario.Circle,
              scenario.EvaderSpec, scenario.BoxSpec):
        out.append(model_markdown(m))
    out.append("## Nemesis (`hwrom chaos --nemesis FILE`)\n")
    for m in (nemesis.Nemesis, nemesis.FaultSpec):
        out.append(model_markdown(m))
    out.append("## Cluster file (`hwrom cluster up -f FILE`)\n")
    for name in ("ClusterFile", "HostSpec", "RouterSpec", "WorldSpec", "RobotGroup", "ServiceSpec", "HealthSpec",
                 "BackoffSpec"):
        out.append(model_markdown(getattr(cluster_file, name)))
    return "\n".join(out)


PAGES = {"cli.md": cli_markdown, "messages.md": messages_markdown, "keys.md": keys_markdown,
         "files.md": files_markdown}


def write_reference(out_dir: Path) -> list[Path]:
    """Write every reference page into ``out_dir``; a page whose text is unchanged is not rewritten
    (so ``mkdocs serve`` does not rebuild for ever). Returns the pages."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, make in PAGES.items():
        path = out_dir / name
        text = make()
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_reference(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/reference")):
        print(p)
