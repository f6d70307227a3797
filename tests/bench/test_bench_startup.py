"""Startup benchmark: memory read from /proc, and one tiny run of robots beside bare Zenoh clients."""

from __future__ import annotations

import os

import pytest

from hwrom.bench.startup import import_ms, memory_detail, memory_mb, run_startup_bench


def test_memory_of_this_process_is_read_from_proc():
    rss, pss = memory_mb(os.getpid())
    assert rss > 1.0 and 0.0 < pss <= rss * 1.01


def test_private_memory_is_at_most_the_resident_set_and_threads_are_counted():
    m = memory_detail(os.getpid())
    assert 0.0 < m["uss_mb"] <= m["pss_mb"] * 1.01 <= m["rss_mb"] * 1.02 and m["threads"] >= 1


def test_memory_of_a_process_that_is_gone_raises():
    with pytest.raises(OSError):
        memory_mb(2 ** 22 + 12345)  # above the default pid_max: never a live process


def test_import_time_is_measured_in_fresh_interpreters():
    assert import_ms("bare", samples=1) > 0.0


@pytest.mark.processes
def test_two_robots_and_two_bare_clients_join_and_are_measured():
    out = run_startup_bench([2])
    row = out["robots"]["2"]
    for side in ("robot", "bare", "fork"):
        assert len(row[side]["joined_ms"]) == 2 and len(row[side]["rss_mb"]) == 2
        assert all(x > 0 for x in row[side]["joined_ms"] + row[side]["rss_mb"] + row[side]["uss_mb"])
        assert row[side]["threads_median"] >= 2  # the interpreter and Zenoh's own
    # a robot imports the product on top of what the bare client has: it cannot be lighter
    assert row["rss_mb"] > row["bare_rss_mb"]
    # a forked robot shares what the fork server imported: less of it is its own than an exec'd robot's
    assert row["fork_uss_mb"] < row["uss_mb"]
    assert set(out["import_ms"]) == {"bare", "robot"} and out["targets"]["rss_mb"] == 45.0
