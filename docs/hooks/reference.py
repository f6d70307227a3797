"""mkdocs hook: the reference pages are generated from the code before every build (hwrom/reference.py)."""

from pathlib import Path

from hwrom.reference import write_reference


def on_pre_build(config, **kwargs) -> None:
    write_reference(Path(config["docs_dir"]) / "reference")
