"""``hwrom check`` on run directories written as ``hwrom up`` writes them."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from hwrom.cli.main import app

from .histories import ev, fault

runner = CliRunner()


def write(run_dir: Path, *events: dict) -> None:
    by_source: dict[str, list[str]] = {}
    for e in events:
        by_source.setdefault(e["robot"], []).append(json.dumps(e))
    for source, lines in by_source.items():
        (run_dir / f"{source}.events.jsonl").write_text("\n".join(lines) + "\n")


def test_a_clean_run_passes_and_a_lost_task_fails_with_exit_1(tmp_path: Path):
    ok, bad = tmp_path / "ok", tmp_path / "bad"
    ok.mkdir(), bad.mkdir()
    write(ok, ev(0, "r01", "goal_accepted", 1, task="a", team="society"), ev(1, "r01", "goal_done", 1, task="a"))
    write(bad, ev(0, "r01", "goal_accepted", 1, task="a", team="society"), fault(0.5, "kill", "r01"),
          ev(0.51, "r02", "member_down", 1, robot="r01"))
    r = runner.invoke(app, ["check", str(ok), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["violations_total"] == 0
    r = runner.invoke(app, ["check", str(bad), "--json"])
    assert r.exit_code == 1
    report = json.loads(r.stdout)
    assert report["violations"]["no_task_lost"] == 1
    assert report["faults"][0]["detect_s"] is not None
    r = runner.invoke(app, ["check", str(bad)])
    assert r.exit_code == 1 and "no_task_lost" in r.output and "kill r01" in r.output


def test_a_directory_without_events_is_a_one_line_error(tmp_path: Path):
    r = runner.invoke(app, ["check", str(tmp_path)])
    assert r.exit_code == 2 and "no *.events.jsonl" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["check", str(tmp_path / "missing")])
    assert r.exit_code == 2 and "no such directory" in r.output
