"""hwrom bench scale: a sweep sized to N robot processes, its figures read from the run's evidence."""

from __future__ import annotations

import pytest

from hwrom.bench.formation import depth_for
from hwrom.bench.scale import TASK_ID, figures, run_one, scale_scenario


def _ev(ts, robot, name, **data):
    return {"ts": ts, "robot": robot, "name": name, "term": 1, "data": data}


def test_the_scenario_sweeps_inside_a_world_with_room_for_every_robot():
    for n in (12, 100, 300, 1000):
        sc = scale_scenario(n)
        p = sc.tasks[0].params
        assert sc.robots == n and sc.world.width * sc.world.height >= 9.0 * n
        assert 0 < p["x0"] < p["x1"] < sc.world.width and 0 < p["y0"] < p["y1"] < sc.world.height
        assert (p["x1"] - p["x0"]) ** 2 == pytest.approx(64.0 * 4 ** depth_for(n))


def test_figures_time_joins_from_the_common_start_and_count_messages_per_subtask():
    events = [_ev(100.2, "r01", "started"), _ev(100.5, "r02", "started"), _ev(100.9, "stranger", "started"),
              _ev(101.0, "r01", "goal_accepted", task=TASK_ID, team="society"),
              _ev(101.1, "r02", "confirmed", task=TASK_ID)]
    events += [_ev(101.2 + i / 10, "r01", "confirmed", task=f"{TASK_ID}.{i}") for i in range(4)]
    events += [_ev(105.0, "world", "trace", t=1.0), _ev(107.0, "world", "trace", t=2.0),
               _ev(110.0, "r02", "done", task=TASK_ID)]
    out = figures(sorted(events, key=lambda e: e["ts"]), 100.0, ["r01", "r02"], 1,
                  {"messages": {"sent_total": 50}})
    assert out["joined"] == 2 and out["join_ms"] == [200.0, 500.0] and out["join_max_ms"] == 500.0
    assert out["formation_ms"] == pytest.approx(500.0) and out["makespan_s"] == 9.0
    assert out["subtasks"] == 5 and out["messages_per_subtask"] == 10.0
    assert out["world_rtf"] == 0.5  # one simulated second in two wall seconds: the world fell behind


def test_an_unfinished_formation_has_no_figure():
    events = [_ev(1.0, "r01", "goal_accepted", task=TASK_ID, team="society"), _ev(1.1, "r01", "confirmed", task=TASK_ID)]
    out = figures(events, 0.0, ["r01"], 1, {"messages": {"sent_total": 3}})
    assert out["formation_ms"] is None and out["joined"] == 0 and out["makespan_s"] is None


@pytest.mark.processes
def test_a_small_society_joins_forms_and_sweeps_and_is_measured(tmp_path):
    out = run_one(12, tmp_path)
    assert out["result"] == "ok", out["reason"]
    assert out["joined"] == 12 and 0 < out["join_p50_ms"] <= out["join_p99_ms"]
    assert out["formation_ms"] > 0 and out["subtasks"] == 5 and out["messages_per_subtask"] > 0
    assert out["memory_samples"] == 12 and 0 < out["uss_mb_median"] <= out["pss_mb_median"]
    assert out["world_rtf"] is not None and out["world_rtf"] > 0
