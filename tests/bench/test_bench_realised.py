"""Realised-cost quality class: drives in the physics, scored against the optimum of what they took."""

from __future__ import annotations

import pytest

from hwrom.bench.realised import ARENA_ROBOTS, drive_time, free_points, realised_instance
from world_server.bench import bench_spec


def test_a_drive_arrives_and_takes_at_least_the_straight_line_time():
    spec = bench_spec(ARENA_ROBOTS, 0)
    a, b = free_points(spec, 0, 2)
    dist = ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5
    t, arrived = drive_time(spec, 0, a, b, limit_s=200.0)
    assert arrived and t >= dist / 1.0 * 0.9  # 1 m/s bodies; the arrival radius saves a little


def test_a_drive_that_cannot_finish_in_time_is_cut_at_the_limit():
    spec = bench_spec(ARENA_ROBOTS, 0)
    a, b = free_points(spec, 0, 2)
    assert drive_time(spec, 0, a, b, limit_s=0.5) == (0.5, False)


def test_an_instance_scores_the_core_on_realised_times_and_is_seeded():
    r = realised_instance(3, 4, 2)
    assert r["ratio"] >= 1.0 - 1e-9 and r["baseline"] >= 1.0 - 1e-9  # nothing beats the optimum
    assert len(r["model_error"]) == 4 * 2 and all(e > -1.0 for e in r["model_error"])
    assert realised_instance(3, 4, 2) == r
    assert r["core"] == pytest.approx(r["ratio"] * r["optimal"])
