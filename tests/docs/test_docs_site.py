"""The docs site: its reference pages come from the code, and it builds with no warning."""

from __future__ import annotations

import inspect
import subprocess
import sys
import typing
from pathlib import Path

import pytest
import typer

from hwrom.cli.main import app
from hwrom.reference import cli_markdown, files_markdown, keys_markdown, messages_markdown
from hwrom_net.keys import Keys
from schemas import codec

ROOT = Path(__file__).resolve().parents[2]


def _commands(cmd, path):
    yield " ".join(path)
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, [*path, name])


def test_every_command_and_option_of_the_cli_is_in_its_reference():
    text = cli_markdown()
    root = typer.main.get_command(app)
    for path in _commands(root, ["hwrom"]):
        assert f"`{path}`" in text, path
    up = root.commands["up"]
    for p in up.params:
        for opt in p.opts:
            if opt.startswith("-"):
                assert f"`{opt}`" in text, opt


def _members(union):
    for arg in typing.get_args(union):
        if isinstance(arg, type):
            yield arg
        else:
            yield from _members(arg)


def test_every_message_of_the_codec_is_in_the_reference_with_its_fields():
    text = messages_markdown()
    for m in [*_members(codec.ProtocolMessage), *_members(codec.WorldMessage)]:
        assert f"### {m.__name__}\n" in text, m
        for field in m.model_fields:
            assert f"| `{field}` |" in text, (m, field)


def test_every_key_expression_is_in_the_reference():
    text = keys_markdown()
    k = Keys("SOCIETY")
    assert "`hwrom/<society>/alive/<robot>`" in text
    for name, member in inspect.getmembers(Keys):
        if isinstance(member, property) and name not in ("society",):
            value = getattr(k, name)
            if isinstance(value, str):
                assert value.replace("SOCIETY", "<society>") in text, name


def test_the_files_a_user_writes_are_in_the_reference():
    text = files_markdown()
    for heading in ("### Scenario", "### WorldSpec", "### Nemesis", "### FaultSpec", "### ClusterFile"):
        assert heading in text


@pytest.mark.timeout(300)
def test_the_site_builds_in_strict_mode_with_the_generated_pages(tmp_path):
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)], cwd=ROOT,
                       capture_output=True, text=True, timeout=280, env={"NO_MKDOCS_2_WARNING": "1",
                                                                         "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "hwrom bench scale" in (site / "reference" / "cli" / "index.html").read_text()
    assert "CallForProposals" in (site / "reference" / "messages" / "index.html").read_text()
    assert "SocietyClient" in (site / "reference" / "api" / "index.html").read_text()
