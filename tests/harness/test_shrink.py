"""Shrinking a failing nemesis: drop faults one at a time, then shorten durations; on a synthetic
predicate (exact answer known) and on a real simulated failure (a shipped regression nemesis)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hwrom.cli.scenario import load
from hwrom.cli.scenario import builtin_names as scenario_names
from hwrom.harness.generate import Space, draw
from hwrom.harness.nemesis import FaultSpec, Nemesis, load as load_nemesis, plan
from hwrom.harness.shrink import shrink, signature, sim_predicate, unroll
from hwrom.harness.sim import run_sim

#: shrunk failures of the core measured before its fixes (docs/harness.md): regression inputs
NEMESES = Path(__file__).parent / "nemeses"


def needs_leader_kill_and_long_cut(nem: Nemesis) -> bool:
    """Fails when the society leader is killed and a partition of at least 1.5 s runs."""
    return any(f.action == "kill" and f.target == "society_leader" for f in nem.fault) and \
        any(f.action == "partition" and (f.duration_s or 0) >= 1.5 for f in nem.fault)


def test_a_synthetic_failure_shrinks_to_its_two_faults_with_the_shortest_failing_duration():
    drawn = [draw(s, Space(span_s=20.0, levels=(1, 2))) for s in (11, 12, 13)]
    noise = tuple(f for d in drawn for f in d.fault if f.action not in ("kill", "partition"))
    drawn = drawn[0]
    nem = drawn.model_copy(update={"fault": noise + (
        FaultSpec(action="kill", target="society_leader", at_s=5.123, duration_s=4.0),
        FaultSpec(action="partition", target="majority", at_s=6.321, duration_s=9.0, value=1.0))})
    assert needs_leader_kill_and_long_cut(nem) and len(nem.fault) >= 5
    out = shrink(nem, needs_leader_kill_and_long_cut)
    assert needs_leader_kill_and_long_cut(out.nemesis) and not out.exhausted
    assert len(out.nemesis.fault) == 2
    cut = next(f for f in out.nemesis.fault if f.action == "partition")
    assert 1.5 <= cut.duration_s < 3.0  # 9 -> 4.5 -> 2.25 fails; 1.125 does not
    kill = next(f for f in out.nemesis.fault if f.action == "kill")
    assert kill.duration_s == 0.2  # shortened to the least: the predicate does not care


def test_a_shrink_stops_at_its_run_budget_with_the_best_so_far():
    nem = Nemesis(fault=tuple(FaultSpec(action="pause", target="member", at_s=1.0 + i, duration_s=5.0)
                              for i in range(8)))
    out = shrink(nem, lambda n: True, max_runs=3)
    assert out.exhausted and out.runs == 3 and len(out.nemesis.fault) == 5


def test_unroll_turns_a_periodic_line_into_its_starts_in_order():
    nem = Nemesis(fault=(FaultSpec(action="pause", target="member", every_s=7.0, from_s=7.0, duration_s=2.5),
                         FaultSpec(action="kill", target="holder", at_s=14.0)))
    flat = unroll(nem, 30.0)
    assert [(f.at_s, f.action) for f in flat.fault] == [(7.0, "pause"), (14.0, "pause"), (14.0, "kill"),
                                                        (21.0, "pause"), (28.0, "pause")]
    assert [p.t_ms for p in plan(flat, 30.0)] == [p.t_ms for p in plan(nem, 30.0)]


def test_the_regression_nemeses_load_and_name_a_scenario_and_a_seed():
    files = sorted(NEMESES.glob("*.toml"))
    assert len(files) >= 4
    for path in files:
        nem = load_nemesis(path)
        assert path.name.split("-")[0] in scenario_names() and nem.seed > 0 and 1 <= len(nem.fault) <= 20


def test_a_real_simulated_failure_with_noise_added_shrinks_back_and_still_fails():
    path = NEMESES / "visit-random-29.toml"  # (transport-random-15's failure is fixed)
    nem = load_nemesis(path)
    sc = load("visit")
    run = run_sim(sc, nem, nem.seed)
    if run["ok"]:
        pytest.skip(f"{path.name}: the core no longer fails this nemesis (nothing to shrink)")
    noisy = nem.model_copy(update={"fault": nem.fault + (
        FaultSpec(action="sensor", target="member", at_s=0.777, duration_s=3.0, value=1.0),
        FaultSpec(action="actuator", target="member", at_s=29.5, duration_s=1.0))})  # after the run
    fails = sim_predicate(sc, nem.seed, signature(run))
    assert fails(noisy)
    out = shrink(noisy, fails, max_runs=30)
    assert fails(out.nemesis) and not out.exhausted
    assert len(out.nemesis.fault) <= len(nem.fault)
    assert not any(f.action in ("sensor", "actuator") for f in out.nemesis.fault)


def test_a_shrink_judges_unfinished_at_a_quarter_of_the_horizon_and_checks_the_result_on_the_whole():
    from hwrom.harness.shrink import verified

    sc = load("visit", timeout_s=12.0)  # 120 s simulated; a fault-free visit takes 15 to 17
    everyone = Nemesis(seed=1, fault=tuple(FaultSpec(action="kill", target="random", at_s=0.5 + i / 10)
                                           for i in range(8)))
    fails = sim_predicate(sc, 1, {"unfinished"})
    assert fails(everyone) and verified(sc, everyone, {"unfinished"})
    assert not fails(Nemesis(seed=1, fault=(FaultSpec(action="sensor", target="member", at_s=1.0, duration_s=1.0),)))
    run = run_sim(sc.model_copy(update={"timeout_s": 3.0}), everyone, 1)
    assert run["guard"] == "horizon: 30 s simulated"  # the quarter the predicate judges at


def test_a_long_unrolled_nemesis_loses_chunks_first_and_shrinks_within_a_small_budget():
    lines = [FaultSpec(action="pause", target="member", at_s=1.0 + i, duration_s=1.0) for i in range(400)]
    lines[137] = FaultSpec(action="kill", target="society_leader", at_s=138.0, duration_s=4.0)
    lines[311] = FaultSpec(action="partition", target="majority", at_s=312.0, duration_s=2.0, value=1.0)
    out = shrink(Nemesis(fault=tuple(lines)), needs_leader_kill_and_long_cut, max_runs=80)
    assert not out.exhausted and len(out.nemesis.fault) == 2, (out.runs, len(out.nemesis.fault))
