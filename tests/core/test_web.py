"""The horizontal web (robot_agent/core/web.py): the lending protocol and its norms, on the sim."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from hwrom.bench.web import run_sim_once, with_web
from hwrom.cli.scenario import load
from hwrom.harness.sim import WARM_UP_S, build
from robot_agent.core import RobotCore
from robot_agent.core.manager import GoalState
from robot_agent.core.web import _chain, lift
from robot_agent.simnet import make_profile
from schemas import Relation, WebBorrow, WebPolicy


def _run(name: str, seed: int, policy: WebPolicy):
    sc = with_web(load(name), policy.enabled, policy)
    net, _, _ = build(sc, seed)
    net.run_for(WARM_UP_S)
    for t in sc.tasks:
        net.submit(t)
    ids = [t.id for t in sc.tasks]
    assert net.run_until(lambda: all(net.task_state(t) == "done" for t in ids), net.now + 2000.0)
    return net


@pytest.fixture(scope="module")
def big_on():
    return _run("web-big", 2, WebPolicy(enabled=True))


def test_the_unbalanced_sweep_completes_with_the_web_on_and_robots_move(big_on):
    lent = [e for e in big_on.log if e.name == "web_lent" and e.data["robots"]]
    borrowed = [e for e in big_on.log if e.name == "web_borrowed" and e.data["lifted"]]
    assert lent and borrowed
    assert all(big_on.task_state(t) == "done" for t in ("big", "s1", "s2", "s3"))


def test_a_robot_leaves_the_lender_before_it_joins_the_borrower(big_on):
    log = big_on.log
    for i, b in enumerate(log):
        if b.name != "web_borrowed" or not b.data["robots"]:
            continue
        lent = [e for e in log[:i] if e.name == "web_lent" and e.data["to_team"] == b.data["team"]
                and e.data["team"] == b.data["lender"] and e.data["robots"] == b.data["robots"]]
        assert lent, f"borrowed without a lend first: {b}"
        # a lifted part is called for after the borrow, and its award goes through the contract net
        for goal in b.data["lifted"]:
            assert any(e.name == "confirmed" and e.data.get("task") == goal and e.t >= b.t for e in log[i:])


def test_lenders_and_borrowers_are_siblings_of_one_group(big_on):
    formed = {e.data["award"]: e for e in big_on.log if e.name == "team_formed"}
    for e in big_on.log:
        if e.name == "web_lent" and e.data["robots"]:
            # both teams are goals of the same team (the society's here): neither is the other's parent
            assert not e.data["to_team"].startswith(e.data["team"] + ".")
            assert not e.data["team"].startswith(e.data["to_team"] + ".")
    assert formed


def test_min_stay_a_lent_robot_is_not_lent_again_within_it(big_on):
    stay = WebPolicy().min_stay_s
    when: dict[str, list[float]] = {}
    for e in big_on.log:
        if e.name == "web_lent":
            for r in e.data["robots"]:
                when.setdefault(r, []).append(e.t)
    for r, ts in when.items():
        assert all(b - a >= stay for a, b in zip(ts, ts[1:])), (r, ts)


def test_no_thrash_one_team_asks_at_most_once_per_cooldown(big_on):
    cool = WebPolicy().cooldown_s
    asks: dict[str, list[float]] = {}
    for e in big_on.log:
        if e.name == "web_asked":
            asks.setdefault(e.data["team"], []).append(e.t)
    assert asks
    for team, ts in asks.items():
        assert all(b - a >= cool - 1e-9 for a, b in zip(ts, ts[1:])), (team, ts)


def test_the_cost_threshold_keeps_robots_where_they_are():
    net = _run("web-cluster", 1, WebPolicy(enabled=True, cost_threshold_s=1e6))
    assert not [e for e in net.log if e.name in ("web_asked", "web_lent", "web_borrowed")]


def test_off_sends_nothing_of_the_web_and_records_no_move():
    off = run_sim_once(with_web(load("web-cluster"), False), 1)
    assert off["finished"] and off["web_messages"] == 0 and off["web_lent"] == off["web_asked"] == 0
    on = run_sim_once(with_web(load("web-cluster"), True), 1)
    assert on["finished"] and on["web_messages"] > 0


def test_a_borrow_from_a_team_we_do_not_know_as_a_sibling_is_refused():
    core = RobotCore(make_profile("r1"), web=WebPolicy(enabled=True))
    core.start(0.0)
    core.drain()
    core.receive(WebBorrow(msg_id="m1", sender="r2", team="x", to="r1", lender="y", robots=("r3",)), 1.0)
    effects = core.drain()
    assert [e for e in effects if getattr(e, "name", "") == "web_refused"]
    assert not [e for e in effects if getattr(getattr(e, "msg", None), "kind", "") == "web_lend"]
    assert core.stats["refused.web_not_a_sibling"] == 1


def test_web_messages_are_dropped_when_the_web_is_off():
    core = RobotCore(make_profile("r1"))
    core.start(0.0)
    core.receive(WebBorrow(msg_id="m1", sender="r2", team="x", to="r1", lender="y", robots=("r3",)), 1.0)
    assert core.stats["dropped.web_off"] == 1
    assert not [e for e in core.drain() if getattr(e, "name", "").startswith("web_")]


def test_lift_takes_goals_out_of_the_sequence_and_closes_the_chain():
    seq = lambda a, b: Relation(kind="sequence", a=a, b=b)  # noqa: E731
    par = [Relation(kind="parallel", a=a, b=b) for a, b in (("t.1", "t.2"), ("t.1", "t.3"), ("t.2", "t.3"))]
    goals = {g: SimpleNamespace(state=GoalState.PENDING, waiting_since=None) for g in ("t.1", "t.2", "t.3", "t.4")}
    m = SimpleNamespace(relations=(seq("t.1", "t.2"), seq("t.2", "t.3"), seq("t.3", "t.4")), goals=goals,
                        active=goals, version=0, restart_staff_clock=lambda now: None)
    team = SimpleNamespace(plan=SimpleNamespace(relations=tuple(par)))
    assert _chain(list(m.relations)) == ["t.1", "t.2", "t.3", "t.4"]
    lift(team, m, {"t.2"}, 5.0)
    seqs = [r for r in m.relations if r.kind == "sequence"]
    assert _chain(seqs) == ["t.1", "t.3", "t.4"]  # t.3 now waits for t.1, as it waited for t.2
    assert {(r.a, r.b) for r in m.relations if r.kind == "parallel"} == {("t.1", "t.2"), ("t.2", "t.3")}
    assert m.version == 1


def test_a_bad_web_policy_on_the_robot_command_line_is_one_line_naming_the_field(capsys):
    from robot_agent.__main__ import main

    assert main(["--id", "r1", "--society", "s", "--web", '{"period_s": -1}']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "period_s" in err[0]


def test_a_scenario_turns_the_web_on_for_every_robot_of_a_run():
    from hwrom.cli.run import RunOptions, robot_args

    sc = with_web(load("web-big"), True)
    args = robot_args("r01", sc, "tcp/127.0.0.1:7447", Path("/tmp"), RunOptions())
    assert WebPolicy.model_validate_json(args[args.index("--web") + 1]).enabled
    assert "--web" not in robot_args("r01", load("web-big"), "tcp/127.0.0.1:7447", Path("/tmp"), RunOptions())
