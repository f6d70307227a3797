"""``hwrom bench capture``: in-process chases, every sample kept, beside each chase's travel floor."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from hwrom.bench.capture import _row, run_capture_bench
from hwrom.cli.main import app
from hwrom.cli.scenario import load


def test_each_evader_is_chased_from_each_seed_and_no_chase_beats_its_travel_floor():
    sc = load("pursuit")
    sc = sc.model_copy(update={"world": sc.world.model_copy(update={"evaders": sc.world.evaders[2:]})})  # e3: the nearest
    r = run_capture_bench(sc, range(1, 3))
    (row,) = r["evaders"].values()
    assert [s["seed"] for s in row["samples"]] == [1, 2] and row["captured"] + row["uncaught"] == 2
    for s in row["samples"]:
        assert s["captured_s"] is not None and s["captured_s"] > s["floor_s"] > 0
    assert r["all"]["chases"] == 2 and "samples" not in r["all"]


def test_an_uncaught_chase_is_kept_and_counted_not_dropped():
    row = _row([{"seed": 1, "captured_s": 10.0, "floor_s": 5.0}, {"seed": 2, "captured_s": None, "floor_s": 5.0},
                {"seed": 3, "captured_s": 30.0, "floor_s": 10.0}])
    assert (row["chases"], row["captured"], row["uncaught"]) == (3, 2, 1) and len(row["samples"]) == 3
    assert row["median_s"] == 20.0 and row["max_s"] == 30.0 and row["ratio_to_floor_median"] == 2.5
    assert row["over_2x_median"] == 0


def test_the_command_refuses_a_scenario_without_evaders_naming_the_option(tmp_path: Path):
    r = CliRunner().invoke(app, ["bench", "capture", "-s", "visit", "--out", str(tmp_path / "c.json")])
    assert r.exit_code == 2 and "has no evaders" in r.output and "--scenario" in r.output
    assert not (tmp_path / "c.json").exists()
