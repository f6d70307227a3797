"""The benchmark runs and reports its fields (no timing is asserted)."""

from __future__ import annotations

from world_server.bench import bench_spec, run_world_bench


def test_bench_reports_every_field_for_each_count() -> None:
    out = run_world_bench([3, 7], sim_seconds=0.25, seed=1)
    assert set(out["robots"]) == {3, 7} and out["config"]["rays"] == 8
    for r in out["robots"].values():
        assert r["steps"] == 15 and r["real_time_factor"] > 0 and r["sense_ms_per_tick"] > 0
        assert r["physics_ms_per_step"] > 0 and r["bytes_per_tick"] > 0


def test_bench_arena_keeps_density_and_has_obstacles() -> None:
    for n in (100, 1000):
        spec = bench_spec(n)
        assert spec.width * spec.height == 4.0 * n
        assert len(spec.obstacles) >= 4
