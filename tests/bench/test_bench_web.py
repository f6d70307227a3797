"""``hwrom bench web``: both sides of every seed in one run, "off" untouched by the web, bad options refused."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from hwrom.bench.web import run_sim_once, with_web
from hwrom.cli.main import app
from hwrom.cli.scenario import load


def test_bench_web_runs_off_and_on_with_the_same_seed_and_writes_json(tmp_path: Path):
    out = tmp_path / "web.json"
    r = CliRunner().invoke(app, ["bench", "web", "--scenarios", "web-cluster", "--seeds", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    row = data["scenarios"]["web-cluster"]
    (pair,) = row["runs"]
    assert pair["seed"] == 1 and pair["off"]["finished"] and pair["on"]["finished"]
    assert pair["off"]["web_messages"] == 0 and pair["on"]["web_messages"] > 0
    assert pair["makespan_ratio"] == round(pair["on"]["makespan_s"] / pair["off"]["makespan_s"], 3)
    assert row["makespan_ratio"] == pair["makespan_ratio"]


def test_off_is_the_run_without_the_web_at_all(monkeypatch):
    sc = with_web(load("web-big"), False)
    off = run_sim_once(sc, 3)
    on = run_sim_once(with_web(load("web-big"), True), 3)  # the web, on, does change the run
    assert on["messages"] != off["messages"]
    from robot_agent.core import web

    monkeypatch.setattr(web.Web, "publish", lambda self, now: None)  # the web taken out of the core
    monkeypatch.setattr(web.Web, "next_timer", lambda self: None)
    gone = run_sim_once(sc, 3)
    assert off["makespan_s"] == gone["makespan_s"] and off["messages"] == gone["messages"]


def test_bad_options_get_one_line_naming_the_option():
    r = CliRunner().invoke(app, ["bench", "web", "--seeds", "1,x"])
    assert r.exit_code == 2 and "--seeds" in r.output
    r = CliRunner().invoke(app, ["bench", "web", "--scenarios", "no-such-scenario"])
    assert r.exit_code == 2 and "--scenarios" in r.output
