"""The benchmark runs both configurations and reports its fields and targets (no timing is asserted)."""

from __future__ import annotations

import pytest

from world_server import bench
from world_server.bench import bench_spec, report_lines, run_world_bench


def test_bench_reports_every_field_for_each_count_and_configuration(monkeypatch: pytest.MonkeyPatch) -> None:
    # Goals no run can miss and none can meet, so both verdicts are printed.
    monkeypatch.setattr(bench, "TARGETS", {3: 1e-9, 7: 1e9})
    out = run_world_bench([3, 7], sim_seconds=0.25, seed=1)
    assert set(out["robots"]) == {3, 7} and out["config"]["rays"] == 8
    assert out["targets"] == {3: 1e-9, 7: 1e9}
    for n, row in out["robots"].items():
        assert row["headline_config"] == "one_process" and set(row["configs"]) == {"one_process", "sensing_shard"}
        for r in row["configs"].values():
            assert r["steps"] == 15 and r["real_time_factor"] > 0 and r["sense_ms_per_tick"] > 0
            assert r["physics_ms_per_step"] > 0 and r["bytes_per_tick"] > 0
            assert len(r["tick_ms"]) == 5 and all(t > 0 for t in r["tick_ms"])  # every sensing period kept
        # Same seed, same world: both configurations publish the same bytes.
        assert row["configs"]["one_process"]["bytes_per_tick"] == row["configs"]["sensing_shard"]["bytes_per_tick"]
        assert row["sensing_shard_real_time_factor"] == row["configs"]["sensing_shard"]["real_time_factor"]
    assert out["robots"][3]["target_met"] and out["robots"][3]["sensing_shard_target_met"]
    assert not out["robots"][7]["target_met"] and not out["robots"][7]["sensing_shard_target_met"]
    text = "\n".join(report_lines(out))
    assert "target >= 1e-09x real time" in text and " met;" in text
    assert "target >= 1e+09x real time" in text and "NOT MET" in text


def test_bench_one_configuration_only() -> None:
    out = run_world_bench([4], sim_seconds=0.25, configs=("one_process",))
    assert set(out["robots"][4]["configs"]) == {"one_process"}
    assert "sensing_shard_real_time_factor" not in out["robots"][4]
    with pytest.raises(ValueError):
        run_world_bench([4], sim_seconds=0.25, configs=("gpu",))


def test_bench_arena_keeps_density_and_has_obstacles() -> None:
    for n in (100, 1000):
        spec = bench_spec(n)
        assert spec.width * spec.height == 4.0 * n
        assert len(spec.obstacles) >= 4
