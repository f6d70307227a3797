"""The CLI's rough edges, filed by a new user: one test each."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from typer.testing import CliRunner

from hwrom.cli.main import app

runner = CliRunner()


def test_version():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.strip() == "hwrom 0.1.0"


def test_robot_and_world_help_is_laid_out_with_every_default():
    r = runner.invoke(app, ["robot", "--help"])
    assert r.exit_code == 0
    assert "Usage: hwrom robot [OPTIONS]" in r.stdout
    lease = next(line for line in r.stdout.splitlines() if "--lease-ms" in line)
    assert "[default: 1000]" in lease and "INT" in lease
    assert "[required]" in next(line for line in r.stdout.splitlines() if "--id " in line)
    w = runner.invoke(app, ["world", "--help"])
    assert w.exit_code == 0 and "Usage: hwrom world [OPTIONS]" in w.stdout
    assert "[default: 0]" in next(line for line in w.stdout.splitlines() if "--seed" in line)
    assert any("--scenario" in line for line in w.stdout.splitlines())


def test_minus_f_is_the_cluster_file_in_logs_too(tmp_path: Path):
    f = tmp_path / "c.toml"
    f.write_text('name = "lg"\nsociety = "lg"\n[robots.scouts]\nreplicas = 1\n')
    r = runner.invoke(app, ["cluster", "logs", "-f", str(f), "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 1
    assert r.output.strip() == f"error: cluster lg has no run directory at {tmp_path / 'runs' / 'cluster-lg'}"


def test_check_writes_its_report_to_stdout(tmp_path: Path):
    ev = {"ts": 1000.0, "robot": "r1", "name": "started", "term": 0, "data": {}}
    (tmp_path / "r1.events.jsonl").write_text(json.dumps(ev) + "\n")
    r = runner.invoke(app, ["check", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("1 events from 1 sources over 0.0 s: ok") and r.stderr == ""


def test_progress_in_a_pipe_is_one_plain_line_per_change(capsys):
    from hwrom.cli.cmd_up import say_changes

    task = SimpleNamespace(id="wp1", kind="visit")
    track = SimpleNamespace(task=task, state="submitted", robot=None, price=None, rejected=None)
    client = SimpleNamespace(tracks={"wp1": track}, discovered={}, leader=None, term=0, elapsed=lambda: 1.25)
    seen: dict = {}
    say_changes(client, "running", seen)
    say_changes(client, "running", seen)  # nothing changed: nothing said
    client.leader, client.term = "r02", 1
    track.state, track.robot, track.price = "awarded", "r03", 4.2
    say_changes(client, "running", seen)
    lines = [ln.strip() for ln in capsys.readouterr().err.splitlines()]
    assert lines == ["1.2 s  running", "1.2 s  task wp1 (visit) submitted", "1.2 s  leader r02 term 1",
                     "1.2 s  task wp1 (visit) awarded by r03 at 4.20"]


def test_a_long_line_to_a_pipe_is_one_line(tmp_path: Path):
    """Output to a pipe is not wrapped at 80 columns: a report's line stays one line, whole (errors already were;
    `hwrom fault`'s answer and the others were cut in two)."""
    where = tmp_path / "a-directory-whose-name-alone-runs-past-the-eighty-columns-a-pipe-was-wrapped-at"
    r = runner.invoke(app, ["keys", "init", "demo", "--dir", str(where)])
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(where) in lines[0] and lines[0].startswith("keystore of society demo"), r.output
