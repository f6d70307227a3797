"""Formation benchmark: reading rounds from events, the simulated part, and a small real run."""

from __future__ import annotations

import math
import os

import pytest

from hwrom.bench.formation import (
    depth_for,
    real_rounds,
    round_figures,
    run_real,
    sim_rounds,
    summarise_rounds,
    sweep_task,
)
from robot_agent.kinds import kind_of
from robot_agent.simnet import make_profile


def leaves(task):
    plan = kind_of(task).plan(task, make_profile("p"))
    return [task] if plan is None else [x for s in plan.subtasks for x in leaves(s)]


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_sweep_of_depth_d_has_4_to_the_d_leaves_with_d_dots(depth):
    ls = leaves(sweep_task("t", depth))
    assert len(ls) == 4 ** depth
    assert {x.id.count(".") for x in ls} == {depth}


def test_depth_grows_with_the_number_of_robots():
    assert depth_for(10) == 1 and depth_for(100) == 2 and depth_for(1000) == 3


def ev(name, t, **data):
    return {"name": name, "ts": t, "data": data}


def test_round_figures_from_accepted_to_the_last_leaf_confirmed():
    events = [
        ev("goal_accepted", 10.000, task="a", team="society"),
        ev("goal_accepted", 10.004, task="a.1", team="a"),  # the team's own goals do not start the clock
        ev("confirmed", 10.003, task="a"),
        *[ev("confirmed", 10.006 + i / 1000, task=f"a.{i}") for i in range(1, 5)],
        ev("confirmed", 10.5, task="b.1"),  # another round
    ]
    f = round_figures(events, "a", 1)
    assert f is not None
    assert math.isclose(f["total_ms"], 10.0, abs_tol=1e-6)
    assert [round(x, 6) for x in f["levels_ms"]] == [3.0, 7.0]
    assert round_figures(events[:-2], "a", 1) is None  # a leaf missing: incomplete
    s = summarise_rounds([f, f], 1)
    assert s["levels"] == 3 and s["rounds"] == 2 and set(s["per_level"]) == {"1", "2"}


def test_simulated_rounds_are_positive_three_levels_and_seeded():
    a = sim_rounds(10, rounds=2, depth=1, seed=3)
    b = sim_rounds(10, rounds=2, depth=1, seed=3)
    assert a["levels"] == 3 and a["rounds"] == 2
    assert 0 < a["median_ms"] <= a["p99_ms"]
    assert a["messages_per_subtask"] > 0
    assert {k: v for k, v in a.items() if "wall" not in k} == {k: v for k, v in b.items() if "wall" not in k}


def test_charged_rounds_take_at_least_the_delay_only_time_and_count_the_cpu():
    plain = sim_rounds(10, rounds=2, depth=1, seed=3)
    charged = sim_rounds(10, rounds=2, depth=1, seed=3, charge_cpu=True)
    assert charged["cpu_charged"] is True and plain["cpu_charged"] is False
    assert charged["charged_cpu_s"] > 0 and charged["levels"] == 3 and charged["rounds"] == 2
    # the CPU charge only ever delays a robot's sends and its next message
    assert charged["median_ms"] >= plain["median_ms"]


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:  # a zombie is gone for our purposes
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.processes
def test_four_real_processes_form_three_levels(router, tmp_path):
    pids: list[int] = []
    try:
        res = real_rounds(router.endpoint, 4, rounds=2, warmup=0, log_dir=tmp_path, seed=1, on_ready=pids.extend)
    finally:
        assert len(pids) == 4
    assert all(gone(p) for p in pids)
    assert res["failed"] == [] and len(res["figures"]) == 2
    s = summarise_rounds(res["figures"], 1)
    assert s["levels"] == 3
    assert s["median_ms"] > 0 and all(v["median_ms"] > 0 for v in s["per_level"].values())


@pytest.mark.processes
def test_run_real_reports_the_floor_and_the_ratio_per_level():
    out = run_real([4], rounds=2, warmup=0, floor_rounds=5)
    row = out["4"]
    for key in ("levels", "median_ms", "p99_ms", "rounds", "per_level", "floor_median_ms", "ratio_per_level"):
        assert key in row
    assert row["levels"] == 3 and row["floor_median_ms"] > 0 and row["ratio_per_level"] > 0


def test_the_formation_bench_marks_each_count_against_its_goal(monkeypatch):
    import hwrom.bench.formation as f

    rows = {"10": {"median_ms": 20.0}, "50": {"median_ms": 61.5}, "100": {"median_ms": 99.0}}
    monkeypatch.setattr(f, "run_real", lambda counts, **kw: {k: dict(v) for k, v in rows.items()})
    out = f.run_formation_bench([10, 50, 100], [])
    got = {n: (r["goal_ms"], r["meets_goal"]) for n, r in out["robots"].items()}
    assert got == {"10": (None, None), "50": (50.0, False), "100": (100.0, True)}
