"""``--secure`` on the auction, startup and recovery benchmarks: the comparisons, and one tiny real run."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from hwrom.bench.auction import SECURE_GOAL, run_auction_bench
from hwrom.bench.recovery_bench import secure_effect as recovery_effect
from hwrom.bench.startup import TARGET_SECURE_JOIN_DELTA_MS, secure_effect as startup_effect
from hwrom.cli.main import app
from hwrom_net.signing import REASONS


def started(joined: float, per: float = 10.0, pss: float = 20.0, uss: float = 9.0) -> dict:
    return {"joined_ms_median": joined, "per_process_ms": per, "pss_mb_median": pss, "uss_mb_median": uss}


def test_the_join_delta_is_secured_minus_plain_and_judged_against_20_ms():
    e = startup_effect(started(300.0), started(315.5, per=12.0, pss=20.5))
    assert e["join_delta_ms"] == 15.5 and e["join_ratio"] == round(315.5 / 300.0, 3)
    assert e["per_process_delta_ms"] == 2.0 and e["pss_delta_mb"] == 0.5 and e["within_goal"]
    late = startup_effect(started(300.0), started(300.0 + TARGET_SECURE_JOIN_DELTA_MS + 0.1))
    assert not late["within_goal"]


def row(median, detect, refused=None, violations=0) -> dict:
    return {"median_ms": median, "detect_median_ms": detect, "violations": {"one_leader": violations},
            "runs_not_ok": 0, "runs": [{"refused": refused or {}}]}


def test_the_recovery_effect_gives_deltas_ratios_and_the_secured_refusals():
    e = recovery_effect(row(40.0, 20.0), row(50.0, 25.0, {"replay": 2}, violations=1))
    assert e["recover_delta_ms"] == 10.0 and e["recover_ratio"] == 1.25 and e["detect_delta_ms"] == 5.0
    assert e["refused_secured"] == {"replay": 2} and e["violations_secured"] == 1
    none = recovery_effect(row(None, None), row(50.0, 25.0))
    assert none["recover_delta_ms"] is None and none["recover_ratio"] is None


def test_secure_with_two_routers_or_the_viewer_is_refused():
    with pytest.raises(ValueError, match="routers must be 1"):
        run_auction_bench([2], routers=2, secure=True)
    with pytest.raises(ValueError, match="one thing at a time"):
        run_auction_bench([2], viewer=True, secure=True)
    r = CliRunner().invoke(app, ["bench", "auction", "--secure", "--routers", "2"])
    assert r.exit_code == 2 and "--secure" in r.output
    r = CliRunner().invoke(app, ["bench", "recovery", "--secure", "--scenarios"])
    assert r.exit_code == 2 and "--secure" in r.output


@pytest.mark.processes
@pytest.mark.timeout(300)
def test_a_tiny_run_compares_a_plain_arm_with_a_secured_one_that_refuses_nothing():
    out = run_auction_bench([2], rounds=5, warmup=1, repeats=1, secure=True)
    plain, secured = out["robots"]["2"], out["robots"]["2 secured"]
    assert plain["failed_runs"] == 0 and secured["failed_runs"] == 0, (plain, secured)
    assert plain["runs"][0]["endpoint"].startswith("tcp/") and plain["runs"][0]["refused"] is None
    assert secured["runs"][0]["endpoint"].startswith("tls/")
    # the verifiers refuse no legitimate message (the core's own refusals, a message from a robot not yet
    # known at the start, come in plain runs too: under a loaded CI, refused.not_member 1)
    by_verifier = {k: n for k, n in secured["runs"][0]["refused"].items() if k.removeprefix("refused.") in REASONS}
    assert by_verifier == {}, secured["runs"][0]["refused"]
    assert len(secured["runs"][0]["samples_ms"]) == 5
    effect = out["secure"]["per_n"]["2"]
    assert effect["goal"] == SECURE_GOAL and effect["pairs"] == 1 and effect["ratio"] == secured["vs_plain"] > 0
