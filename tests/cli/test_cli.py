"""CLI input checking in-process: a bad scenario or argument gets a one-line error and starts nothing."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.main import app
from hwrom.cli.scenario import ScenarioError, builtin_names, load

runner = CliRunner()

BAD = [
    ("robots = 0\n", "field robots"),
    ('robots = "many"\n', "field robots"),
    ("[world]\nwidth = -1\n", "field world.width"),
    ("[world]\nrays = 1000\n", "field world.rays"),
    ('[[tasks]]\nid = "a"\nkind = "visit"\nparams = { x = 1 }\n', "field tasks.0.params.y"),
    ('[[tasks]]\nid = "a"\nkind = "jump"\n', "field tasks.0.kind"),
    ('[[tasks]]\nid = "a/b"\nkind = "visit"\n', "field tasks.0.id"),
    ('[[tasks]]\nid = "a"\nkind = "visit"\nparams = { x = 1, y = 1 }\n[[tasks]]\nid = "a"\nkind = "visit"\n'
     'params = { x = 1, y = 1 }\n', "duplicate task id"),
    ("surprise = 1\n", "field surprise"),
    ("[failure_detection]\nheartbeat_s = 1.0\nsuspect_s = 0.5\n", "field failure_detection.suspect_s: must exceed"),
    ("[failure_detection]\nsuspect_s = 1.0\n", "field failure_detection.suspect_s: must exceed"),  # heartbeat 1 s
    ("[failure_detection]\nheartbeat_s = 0\n", "field failure_detection.heartbeat_s"),
    ("robots = [\n", "not valid TOML"),
]


@pytest.mark.parametrize("text,needle", BAD)
def test_bad_scenario_is_refused_with_the_field_named(tmp_path: Path, text: str, needle: str):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    runs = tmp_path / "runs"
    r = runner.invoke(app, ["up", "--scenario", str(f), "--runs-dir", str(runs)])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in r.output, r.output
    assert not runs.exists()  # no run directory, so no process was started


def test_missing_scenario_names_the_built_ins(tmp_path: Path):
    r = runner.invoke(app, ["up", "--scenario", str(tmp_path / "nope.toml")])
    assert r.exit_code == 2 and "visit" in r.output


def test_bad_numbers_are_refused_by_the_option_parser():
    assert runner.invoke(app, ["up", "--robots", "0"]).exit_code == 2
    assert runner.invoke(app, ["bench", "auction", "--robots", "10,x"]).exit_code == 2


def test_builtin_scenarios_load():
    assert "visit" in builtin_names()
    for name in builtin_names():
        sc = load(name)
        assert sc.tasks or sc.world.evaders, name


def test_overrides_replace_file_values():
    sc = load("visit", robots=3, seed=99)
    assert sc.robots == 3 and sc.seed == 99
    with pytest.raises(ScenarioError, match="field robots"):
        load("visit", robots=-1)


def test_a_scenario_with_nothing_to_do_is_refused(tmp_path: Path):
    f = tmp_path / "empty.toml"
    f.write_text("robots = 2\n")
    with pytest.raises(ScenarioError, match="field tasks"):
        load(f)


def test_robot_with_a_bad_profile_names_the_field_and_starts_nothing(tmp_path: Path):
    r = runner.invoke(app, ["robot", "--id", "r1", "--profile", '{"capability": {"organisation": 2}}'])
    assert r.exit_code == 2 and "capability.organisation" in r.output
    f = tmp_path / "p.toml"
    f.write_text("[capability.motion]\nmax_speed = -1\n")
    r = runner.invoke(app, ["robot", "--id", "r1", "--profile", str(f)])
    assert r.exit_code == 2 and "capability.motion.max_speed" in r.output


def test_failure_detection_norms_reach_every_robots_command_line():
    from hwrom.cli.run import RunOptions, robot_args

    sc = load("visit", failure_detection={"suspect_s": 2.5, "heartbeat_s": None})
    assert (sc.failure_detection.heartbeat_s, sc.failure_detection.suspect_s) == (1.0, 2.5)
    args = robot_args("r01", sc, "tcp/127.0.0.1:1", Path("/tmp"), RunOptions())
    assert args[args.index("--heartbeat-s") + 1] == "1.0" and args[args.index("--suspect-s") + 1] == "2.5"


def test_the_defaults_are_the_cores():
    from robot_agent.core import ElectionTimes
    from schemas.scenario import FailureDetection

    d, t = FailureDetection(), ElectionTimes()
    assert (d.heartbeat_s, d.suspect_s) == (t.heartbeat_s, t.suspect_s)


@pytest.mark.parametrize("command", [["up"], ["chaos", "--sim"]])
def test_an_override_that_breaks_the_norms_is_refused_naming_the_field_and_the_flag(tmp_path: Path, command):
    r = runner.invoke(app, [*command, "--scenario", "visit", "--heartbeat-s", "4", "--runs-dir", str(tmp_path / "r")])
    assert r.exit_code == 2, r.output
    assert "field failure_detection.suspect_s: must exceed heartbeat_s (4 s)" in r.output and "--heartbeat-s 4" in r.output
    assert not (tmp_path / "r").exists()


def test_the_robot_command_line_sets_and_checks_heartbeat_and_suspicion(monkeypatch, capsys):
    import robot_agent.__main__ as robot_main

    got = []
    monkeypatch.setattr(robot_main, "run_robot", lambda profile, net, keys, norms, opts, **kw: got.append(opts) or 0)
    assert robot_main.main(["--id", "r1", "--heartbeat-s", "0.1", "--suspect-s", "0.5"]) == 0
    (opts,) = got
    assert (opts.times.heartbeat_s, opts.times.suspect_s) == (0.1, 0.5)
    monkeypatch.setenv("HWROM_SUSPECT_S", "0.4")
    assert robot_main.main(["--id", "r1", "--heartbeat-s", "0.1"]) == 0 and got[1].times.suspect_s == 0.4
    assert robot_main.main(["--id", "r1", "--suspect-s", "0.5"]) == 2  # the heartbeat is 1 s by default
    assert "error: robot r1: --suspect-s: must exceed heartbeat_s (1 s), got 0.5 s" in capsys.readouterr().err
    assert len(got) == 2  # nothing started
