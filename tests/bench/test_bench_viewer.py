"""The auction benchmark's viewer arm: the with/without comparison, and one tiny real run of both arms."""

from __future__ import annotations

import pytest

from hwrom.bench.auction import run_auction_bench
from hwrom.bench.viewer_arm import viewer_effect


def run(samples, floor=(1.0, 1.0, 1.0)):
    return {"samples_ms": list(samples), "floor_samples_ms": list(floor)}


def test_the_ratio_is_the_pooled_median_with_over_without_and_the_spread_is_per_repeat():
    pairs = [(run([10, 10, 10]), run([11, 11, 11])), (run([20, 20, 20]), run([20, 20, 20], floor=[2, 2, 2]))]
    e = viewer_effect(pairs)
    assert e["pair_ratios"] == [1.1, 1.0]
    assert (e["ratio_min"], e["ratio_max"]) == (1.0, 1.1)
    # pooled: without [10,10,10,20,20,20] median 15, with [11,11,11,20,20,20] median 15.5
    assert e["ratio"] == pytest.approx(15.5 / 15, abs=1e-4)
    assert (e["median_without_ms"], e["median_with_ms"]) == (15.0, 15.5)
    assert e["floor_ratio"] == 1.5 and e["rounds_with"] == 6 and e["pairs"] == 2
    assert e["vs_floor"] == pytest.approx(e["ratio"] / 1.5, abs=1e-4)
    assert e["within_goal"] is True


def test_a_slower_arm_with_the_viewer_misses_the_goal():
    e = viewer_effect([(run([10, 10]), run([11.5, 11.5]))])
    assert e["ratio"] == 1.15 and e["within_goal"] is False


def test_a_pair_with_a_failed_run_is_skipped_and_counted():
    e = viewer_effect([(run([10]), {"error": "viewer not ready"}), (run([10]), run([10]))])
    assert (e["pairs"], e["pairs_failed"], e["ratio"]) == (1, 1, 1.0)
    none = viewer_effect([({"error": "x"}, run([1]))])
    assert none["ratio"] is None and none["within_goal"] is None and none["pair_ratios"] == []


def test_viewer_runs_through_two_routers_are_refused():
    with pytest.raises(ValueError, match="routers must be 1"):
        run_auction_bench([2], routers=2, viewer=True)


@pytest.mark.processes
@pytest.mark.timeout(300)
def test_a_tiny_run_reports_both_arms_and_the_viewer_did_its_work():
    out = run_auction_bench([2], rounds=5, warmup=1, repeats=1, viewer=True)
    without, with_ = out["robots"]["2"], out["robots"]["2 with viewer"]
    assert without["failed_runs"] == 0 and with_["failed_runs"] == 0, (without, with_)
    assert without["runs"][0]["viewer"] is None
    seen = with_["runs"][0]["viewer"]
    assert seen["sse_messages"] >= 1 and seen["ready_after_s"] is not None and seen["reader_error"] is None
    assert len(without["runs"][0]["samples_ms"]) == 5 and len(with_["runs"][0]["samples_ms"]) == 5
    effect = out["viewer"]["per_n"]["2"]
    assert effect["pairs"] == 1 and effect["ratio"] == with_["vs_without"] and effect["ratio"] > 0
    assert out["viewer"]["overall"]["ratio"] == effect["ratio"]
