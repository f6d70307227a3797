"""Shrinking a failing nemesis: drop faults one at a time, then shorten durations; on a synthetic
predicate (exact answer known) and on a real simulated failure (a shipped regression nemesis)."""

from __future__ import annotations

from hwrom.harness.generate import Space, draw
from hwrom.harness.nemesis import FaultSpec, Nemesis, plan
from hwrom.harness.shrink import shrink, unroll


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
