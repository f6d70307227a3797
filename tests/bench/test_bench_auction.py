"""Auction benchmark: reading rounds from the leader's events, and one tiny interleaved real run."""

from __future__ import annotations

import json

import pytest

from hwrom.bench.auction import read_rounds, run_auction_bench


def line(name, source, **data):
    return json.dumps({"name": name, "robot": source, "ts": 0.0, "term": 1, "data": data})


def cfp(robot, auction, items, sent_at):
    return line("published", robot, msg="cfp", auction=auction, items=items, to=None, sent_at=sent_at,
                out_at=sent_at + 1e-5)


def award(robot, auction, task, out_at, to="r02"):
    return line("published", robot, msg="award", auction=auction, items=[task], to=to, sent_at=out_at - 1e-5,
                out_at=out_at)


def closed(robot, auction, missing, ms, closed_at):
    return line("auction_closed", robot, auction=auction, bids=3, refusals=0, missing=missing, ms=ms,
                closed_at=closed_at)


def test_a_round_runs_from_the_first_call_out_to_the_award_published():
    lines = [cfp("r01", "a1", ["t1"], 10.000), closed("r01", "a1", 0, 1.5, 10.0015),
             line("awarded", "r01", task="t1", robot="r02", price=1.0), award("r01", "a1", "t1", 10.002)]
    got = read_rounds(lines, ["t1"])["t1"]
    assert got["ms"] == pytest.approx(2.0)
    assert (got["auctions"], got["at_deadline"], got["self_awarded"], got["core_ms"]) == (1, False, False, 1.5)


def test_a_round_closed_at_its_deadline_is_kept_and_counted():
    # two calls for t1: the first closed with a bidder missing, the second awarded
    lines = [cfp("r01", "a1", ["t1"], 1.0), closed("r01", "a1", 2, 5000.0, 6.0),
             cfp("r01", "a2", ["t1"], 6.5), closed("r01", "a2", 0, 1.0, 6.501),
             line("awarded", "r01", task="t1", robot="r03", price=2.0), award("r01", "a2", "t1", 6.502)]
    got = read_rounds(reversed(lines), ["t1"])["t1"]  # order of lines does not matter
    assert got["ms"] == pytest.approx(5502.0)
    assert got["auctions"] == 2 and got["at_deadline"] is True and got["core_ms"] == 1.0


def test_a_self_award_ends_at_the_close_and_is_flagged():
    lines = [cfp("r01", "a1", ["t1"], 3.0), closed("r01", "a1", 0, 0.9, 3.001),
             line("awarded", "r01", task="t1", robot="r01", price=0.5)]
    got = read_rounds(lines, ["t1"])["t1"]
    assert got["ms"] == pytest.approx(1.0) and got["self_awarded"] is True


def test_a_task_never_awarded_has_no_time_and_stamps_of_two_processes_are_never_mixed():
    lines = [cfp("r01", "a1", ["t1"], 1.0), award("r02", "a9", "t1", 2.0), cfp("r01", "a2", ["t2"], 1.0)]
    got = read_rounds(lines, ["t1", "t2", "t3"])
    assert got["t1"]["ms"] is None and got["t2"]["ms"] is None
    assert got["t3"] == {"ms": None, "auctions": 0, "self_awarded": False, "at_deadline": False, "core_ms": None}


@pytest.mark.processes
def test_a_tiny_interleaved_run_reports_every_round_and_the_spread():
    out = run_auction_bench([2], rounds=5, warmup=1, repeats=2)
    row = out["robots"]["2"]
    assert row["rounds"] == 10 and len(row["runs"]) == 2
    assert all(len(r["samples_ms"]) == 5 and len(r["floor_samples_ms"]) == 5 for r in row["runs"])
    assert row["unawarded"] == 0 and row["at_deadline"] == 0 and row["floor_missed"] == 0
    assert row["ratio_min"] <= row["ratio_max"] and row["failed_runs"] == 0
    assert row["median_ms"] > 0 and row["floor_median_ms"] > 0
    assert {r["leader"] for r in row["runs"]} == {"r01"}  # the designated leader always wins the election


@pytest.mark.processes
def test_two_routers_give_a_second_row_beside_the_one_router_row():
    out = run_auction_bench([2], rounds=5, warmup=1, repeats=1, routers=2)
    assert set(out["robots"]) == {"2", "2 via 2 routers"}
    two = out["robots"]["2 via 2 routers"]
    assert two["failed_runs"] == 0 and two["rounds"] == 5 and two["vs_one_router"] > 0


def test_routers_other_than_one_or_two_are_refused():
    with pytest.raises(ValueError, match="routers"):
        run_auction_bench([2], routers=3)
