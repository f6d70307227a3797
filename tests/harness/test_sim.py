"""The nemesis on the simulated network: seeded, replayable, checked by the same checker."""

from __future__ import annotations

import pytest

from hwrom.harness.nemesis import FaultSpec, Nemesis, load as load_nemesis
from hwrom.harness.sim import SIM_EPOCH, HarnessSimNet, build, history, run_seeds, run_sim
from hwrom.cli.scenario import load
from robot_agent.simnet import make_profile


def test_the_sweep_nemesis_on_many_seeds_finishes_every_sweep_with_no_violation():
    summary = run_seeds(load("sweep"), load_nemesis("sweep"), range(1, 13))
    assert summary["runs"] == 12 and summary["finished"] == 12
    assert summary["failing_seeds"] == [], summary["examples"]
    assert set(summary["faults"]) == {"kill", "pause", "actuator", "radio", "partition"}
    assert summary["faults"]["kill"]["not_recovered"] == 0


def test_a_seed_replays_the_same_faults_and_the_same_history():
    sc, nem = load("sweep"), load_nemesis("sweep")
    a, b = run_sim(sc, nem, 5), run_sim(sc, nem, 5)
    assert a["fired"] == b["fired"] and a["faults"] == b["faults"] and a["sim_s"] == b["sim_s"]
    assert run_sim(sc, nem, 6)["fired"] != a["fired"]


def test_a_kill_in_the_sim_is_detected_and_its_work_taken_up():
    nem = Nemesis(fault=(FaultSpec(action="kill", target="member", at_s=3.0),))
    r = run_sim(load("visit"), nem, 2)
    (f,) = r["faults"]
    assert f["action"] == "kill" and f["detect_s"] is not None
    assert r["finished"] and r["ok"], r["violation_details"]


def sim(n: int = 3) -> HarnessSimNet:
    net = HarnessSimNet(seed=1, lease_s=1.0)
    for i in range(n):
        net.add_robot(f"r{i}", (float(i), 0.0), profile=make_profile(f"r{i}"))
    net.run_for(3.0)
    return net


def test_a_frozen_robot_does_nothing_and_its_peers_see_it_go_after_the_lease():
    net = sim()
    n_before = sum(e.robot == "r2" for e in net.log)
    net.pause("r2")
    net.run_for(0.5)
    assert not any(e.name == "member_down" for e in net.log if e.t > net.now - 0.5)
    net.run_for(1.0)
    assert {e.robot for e in net.log if e.name == "member_down" and e.data.get("robot") == "r2"} == {"r0", "r1"}
    assert sum(e.robot == "r2" for e in net.log) == n_before + 1  # only the "frozen" marker
    net.resume("r2")
    net.run_for(1.0)
    assert any(e.name == "member_up" and e.data.get("robot") == "r2" for e in net.log)


def test_a_silent_radio_hears_nothing_but_keeps_its_liveliness():
    net = sim()
    net.silent.add("r0")
    sent = net.delivered
    net.run_for(2.0)
    assert not any(e.name == "member_down" for e in net.log if e.t > net.now - 2.0)
    assert net.delivered >= sent  # others still talk to each other, r0 hears none of it
    assert not net._reachable("r0", "r1") and net._reachable("r1", "r2")


@pytest.mark.parametrize("scenario", ["pursuit", "transport"])
def test_the_other_shipped_nemesis_files_on_many_seeds_finish_with_no_violation(scenario):
    summary = run_seeds(load(scenario), load_nemesis(scenario), range(1, 9))  # 200 each by hand: docs/harness.md
    assert summary["finished"] == 8 and summary["errors"] == {}
    assert summary["failing_seeds"] == [], summary["examples"]


def test_a_stop_shorter_than_the_lease_goes_unseen():
    net = sim()
    net.pause("r2")
    net.run_for(0.6)
    net.resume("r2")
    net.run_for(2.0)
    assert not any(e.name in ("member_down", "member_up") and e.data.get("robot") == "r2" for e in net.log
                   if e.t > 3.0)


def test_a_robot_resumed_after_its_lease_sees_who_is_still_there_and_who_is_gone():
    net = sim(4)
    net.pause("r3")
    net.run_for(1.5)  # r3's lease ran out
    net.crash("r0")
    net.pause("r1")  # frozen, but its token is still up when r3 comes back
    net.run_for(0.3)
    net.resume("r3")
    net.resume("r1")
    net.run_for(0.5)
    seen = {(e.name, e.data["robot"]) for e in net.log if e.robot == "r3" and e.t > 4.5
            and e.name in ("member_down", "member_up")}
    # the present ones' tokens went and came back within the agent's settling (RESUME_SETTLE_S): never gone
    assert seen == {("member_down", "r0")}, seen
    assert net.robots["r3"].core.alive == {"r1", "r2", "r3"}


def test_the_simulated_robots_run_with_the_scenarios_failure_detection_norms():
    net, _, _ = build(load("visit", failure_detection={"heartbeat_s": 0.2, "suspect_s": 0.7}), 1)
    for r in net.robots.values():
        t = r.core.society.times
        assert (t.heartbeat_s, t.suspect_s) == (0.2, 0.7) and r.core.formation.heartbeat_s == 0.2


def test_a_newcomer_sees_the_token_of_a_robot_frozen_within_its_lease():
    net = sim(3)
    net.pause("r2")
    net.run_for(0.3)
    net.add_robot("r9", (9.0, 0.0), profile=make_profile("r9"))
    net.run_for(0.1)
    assert "r2" in net.robots["r9"].core.alive  # a newcomer's majority counts the frozen robot too
    net.run_for(1.0)  # past r2's lease: gone for everybody, the newcomer too
    assert "r2" not in net.robots["r9"].core.alive


def test_a_holder_resumed_after_its_goal_went_on_without_it_gives_it_up_or_gets_it_back():
    """A holder frozen past its lease: its manager gives the goal to another, which is lost too, and calls
    for it again. The call names a goal the resumed holder still holds (the cancel reached it frozen): it
    says so (a confirm of its award), and the manager cancels it, or gives the goal back to it. Before, it
    refused the calls as busy and worked on beside the next holder (the stateful hypothesis test)."""
    from hwrom.harness.check import Limits, check
    from robot_agent.simnet import Faults
    from schemas import Task

    net = HarnessSimNet(seed=3, lease_s=1.0, faults=Faults(delay=(0.0002, 0.02)))
    for i in range(4):
        net.add_robot(f"r{i}", (3.0 * i, 0.0), profile=make_profile(f"r{i}"))
    net.run_for(1.0)
    (boss,) = net.leaders()
    net.submit(Task(id="g", kind="visit", params={"x": 40.0, "y": 0.0}))
    assert net.run_until(lambda: net.task_state("g") == "confirmed", 10.0)
    holder = next(r for r, x in net.robots.items() if any(h.task.id == "g" for h in x.core.contractor.held))
    assert holder != boss, "seed: the leader holds it itself"
    net.pause(holder)
    assert net.run_until(lambda: any(e.name == "awarded" and e.data["task"] == "g" and e.data["robot"] != holder
                                     for e in net.log), net.now + 10.0)
    (second,) = {e.data["robot"] for e in net.log if e.name == "awarded" and e.data["task"] == "g"} - {holder}
    assert second != boss, "seed: the leader took it itself"
    assert net.run_until(lambda: any(e.name == "confirmed" and e.robot == second for e in net.log), net.now + 5.0)
    net.crash(second)
    assert net.run_until(lambda: any(e.name == "orphaned" and e.data["holder"] == second for e in net.log),
                         net.now + 5.0)
    net.resume(holder)  # during the call for it again: its manager lost two holders of it, the last the other
    assert net.run_until(lambda: net.task_state("g") == "done", net.now + 120.0)
    net.run_for(5.0)
    h = history(net)
    assert not [v.message for v in check(h, Limits(settle_s=2.0)).violations if v.invariant == "single_holder"]


def test_a_robot_stopped_before_the_first_election_stands_beyond_its_term_when_resumed():
    """A robot frozen since before the society's first election, resumed while that leader is frozen in
    turn: newcomers that never heard of term 1's leader elected it in term 1 too (the stateful hypothesis
    test). Resumed, a robot says hello again and hears the terms it missed; and a robot following a leader
    of a term has spent its vote of that term."""
    from hwrom.harness.check import one_leader_per_term

    net = HarnessSimNet(seed=10000, lease_s=1.0)
    for i in range(1, 6):
        net.add_robot(f"r{i:02d}", (3.0 * i, 0.0), profile=make_profile(f"r{i:02d}"))
    net.pause("r03")
    net.run_for(1.9)
    (boss,) = [r for r in net.leaders() if r != "r03"]
    net.pause(boss)
    net.crash(min(r for r in net.robots if r not in (boss, "r03")))  # a smaller electorate for the newcomers
    net.resume("r03")
    for i in range(6, 8):
        net.add_robot(f"r{i:02d}", (3.0 * i, 0.0), profile=make_profile(f"r{i:02d}"))
    net.run_for(2.5)
    net.resume(boss)
    net.run_for(3.0)
    h = history(net)
    assert one_leader_per_term(h) == [], one_leader_per_term(h)[0].message
    # it stands beyond the term it missed (nobody elects it: the voters still follow the frozen boss, and the
    # newcomers have no vote; before the roster, the newcomers elected one of their own)
    assert [e for e in h if e["name"] == "candidacy" and e["robot"] == "r03" and e["term"] > 1]
    assert not [e for e in h if e["name"] == "candidacy" and e["robot"] in ("r06", "r07")]


def _area_under_way() -> HarnessSimNet:
    """Eight robots sweeping `area` (a team of four leaves), every leaf confirmed."""
    from schemas import Task

    net = HarnessSimNet(seed=3, lease_s=1.0)
    for i in range(1, 9):
        net.add_robot(f"r{i:02d}", (1.5 * i, 1.0), profile=make_profile(f"r{i:02d}"))
    net.run_for(1.0)
    net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16, "max_area_alone": 64}))
    assert net.run_until(lambda: all(net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    return net


def test_members_cut_off_from_their_team_leader_by_a_partition_elect_no_successor_beside_it():
    """A team's successor needs a majority of the members the leader last named, the leader among them while
    its token is up (a partition keeps tokens): two of its three other members, cut off from it, are no
    majority. Before, they elected a successor beside the live leader, and both gave leaves out."""
    net = _area_under_way()
    net.run_for(1.5)  # the team's state replicated
    (formed,) = [e for e in net.log if e.name == "team_formed" and e.data["team"] == "area"]
    st = next(r.core.teams.states["area"] for rid, r in net.robots.items() if "area" in r.core.teams.states)
    others = sorted(set(st.members) - {formed.robot})
    assert len(others) == 3, st.members
    cut = set(others[:2])
    t_cut = net.now
    for rid in cut:
        net.groups[rid] = 1
    net.run_for(8.0)  # past the suspicion of the leader's heartbeats
    assert [e for e in net.log if e.t > t_cut and e.name == "team_leader_lost" and e.robot in cut]
    assert not [e for e in net.log if e.t > t_cut and e.name == "team_elected" and e.data["team"] == "area"]
    net.groups.clear()
    assert net.run_until(lambda: net.task_state("area") == "done", net.now + 200.0)


def test_a_member_cut_off_while_its_leaf_went_to_another_lets_it_go_once_it_hears_the_team_again():
    """A leaf's holder, cut off past its manager's supervision asks, loses the leaf (holder_silent) and the
    cancel with it. It is no member any more, but the team's state goes to former members too: the first
    one after the heal names the new holder, and it lets the leaf go."""
    from hwrom.harness.check import Limits, single_holder

    net = _area_under_way()
    (formed,) = [e for e in net.log if e.name == "team_formed" and e.data["team"] == "area"]
    member = next(r for r, x in net.robots.items() if r != formed.robot and not x.core.is_leader and any(
        h.team == "area" for h in x.core.contractor.held))
    (leaf,) = [h.task.id for h in net.robots[member].core.contractor.held if h.team == "area"]
    t_cut = net.now
    net.groups[member] = 1
    assert net.run_until(lambda: any(e.t > t_cut and e.name == "holder_silent" and e.data["task"] == leaf
                                     for e in net.log), net.now + 30.0)
    assert net.run_until(lambda: any(e.t > t_cut and e.name == "confirmed" and e.data["task"] == leaf
                                     and e.robot != member for e in net.log), net.now + 30.0)
    net.groups.clear()
    t_heal = net.now
    assert net.run_until(lambda: any(e.t > t_heal and e.name == "released" and e.robot == member
                                     for e in net.log), net.now + 3.0)
    h = history(net, [{"ts": SIM_EPOCH + t_cut, "robot": "harness", "term": 0, "name": "fault",
                       "data": {"action": "partition", "target": member, "active": True}},
                      {"ts": SIM_EPOCH + t_heal, "robot": "harness", "term": 0, "name": "fault",
                       "data": {"action": "partition", "target": member, "active": False}}])
    assert single_holder(h, Limits(settle_s=2.0)) == []



def _cut(net: HarnessSimNet, side: set[str]) -> list[dict]:
    """Put ``side`` in radio group 1 (tokens stay); the harness's records of it."""
    for rid in side:
        net.groups[rid] = 1
    return [{"ts": SIM_EPOCH + net.now, "robot": "harness", "term": 0, "name": "fault",
             "data": {"action": "partition", "target": rid, "active": True, "value": 1}} for rid in sorted(side)]


def _heal(net: HarnessSimNet) -> list[dict]:
    out = [{"ts": SIM_EPOCH + net.now, "robot": "harness", "term": 0, "name": "fault",
            "data": {"action": "partition", "target": rid, "active": False}} for rid in sorted(net.groups)]
    net.groups.clear()
    return out


def test_a_society_leader_cut_off_in_a_minority_gives_no_work_there():
    """The society's leader and two others are cut off from the five robots that hold the sweep's team. Its
    lease (a majority acknowledged a recent heartbeat) ends before any of the five can suspect it, so it gives
    nothing out on its side: it suspects the team's leader, but calls nobody for its task. Before, it awarded
    the task anew in the minority, while the majority's new leader kept the team: after the heal the two
    trees gave the same parts out in the same terms (sweep nemesis with a partition, seed 254)."""
    from hwrom.harness.check import Limits, check

    net = _area_under_way()
    net.run_for(1.5)
    leader = next(r for r, x in net.robots.items() if x.core.is_leader)
    (formed,) = [e for e in net.log if e.name == "team_formed" and e.data["team"] == "area"]
    assert formed.robot != leader, "seed gave the team to the society's leader"
    # a minority of the roster's voters: the leader and two members without a vote (three of eight robots
    # that held three of the five voters would be the majority that keeps the lease)
    side = {leader} | set(sorted(r for r in net.robots if r not in (leader, formed.robot, *net.roster))[:2])
    t_cut = net.now
    faults = _cut(net, side)
    net.run_for(6.0)  # past every suspicion
    mine = [e for e in net.log if e.t > t_cut and e.robot == leader]
    (lost,) = [e for e in mine if e.name == "lease_lost"]
    assert lost.t - t_cut <= net.robots[leader].core.society.times.lease_s
    assert [e for e in mine if e.name == "orphaned" and e.data["task"] == "area"], "it never suspected the team"
    assert not [e for e in mine if e.name in ("cfp", "awarded") and e.t >= lost.t]
    new = [e for e in net.log if e.t > t_cut and e.name == "elected" and e.robot == e.data["leader"]]
    assert new and new[0].robot not in side and new[0].term > lost.term
    faults += _heal(net)
    assert net.run_until(lambda: net.task_state("area") == "done", net.now + 200.0)
    net.run_for(3.0)
    res = check(history(net, faults), Limits(settle_s=2.0))
    assert res.violations == [], [v.message for v in res.violations]


def test_a_team_leader_cut_off_from_its_parent_gives_nothing_out_until_the_parent_answers():
    """The sweep's team leader and one of its members are cut off from the society's leader, which gives the
    team's task to another team. On the cut-off side the leader suspects its parent: its team goes on with
    what it holds, but calls nobody for the leaves of members it lost, and after the heal its parent's cancel
    ends it. Before, it gave those leaves out again the moment the partition healed, in the same team terms as
    the new team (sweep nemesis with a partition, seed 228)."""
    from hwrom.harness.check import Limits, check

    net = _area_under_way()
    net.run_for(1.5)
    leader = next(r for r, x in net.robots.items() if x.core.is_leader)
    (formed,) = [e for e in net.log if e.name == "team_formed" and e.data["team"] == "area"]
    head = formed.robot
    assert head != leader, "seed gave the team to the society's leader"
    st = net.robots[head].core.teams.states.get("area") or next(
        r.core.teams.states["area"] for r in net.robots.values() if "area" in r.core.teams.states)
    member = sorted(set(st.members) - {head, leader})[0]
    t_cut = net.now
    faults = _cut(net, {head, member})
    assert net.run_until(lambda: any(e.t > t_cut and e.name == "parent_silent" and e.robot == head
                                     for e in net.log), net.now + 6.0)
    (silent,) = [e for e in net.log if e.t > t_cut and e.name == "parent_silent" and e.robot == head]
    net.run_for(4.0)
    gave = [e for e in net.log if e.t >= silent.t and e.robot == head and e.name in ("cfp", "awarded")
            and any(t.startswith("area.") for t in e.data.get("items", [e.data.get("task", "")]))]
    assert [e for e in net.log if e.t > t_cut and e.robot == head and e.name == "orphaned"], "lost no member"
    assert not gave, gave
    faults += _heal(net)
    t_heal = net.now
    assert net.run_until(lambda: any(e.t > t_heal and e.robot == head and e.name == "released"
                                     and e.data["task"] == "area" for e in net.log), net.now + 5.0)
    assert net.run_until(lambda: net.task_state("area") == "done", net.now + 200.0)
    net.run_for(3.0)
    res = check(history(net, faults), Limits(settle_s=2.0))
    assert res.violations == [], [v.message for v in res.violations]


def test_a_society_leader_no_majority_hears_gives_nothing_out_until_one_hears_it_again():
    """Cut off with one other robot of five, the leader's lease ends within ``lease_s`` of the cut, before
    anyone can suspect it. A task submitted then is accepted but waits: no call until the partition heals
    and a majority acknowledges a heartbeat again; then it is done, by the same leader (nobody suspected
    it: the cut was shorter than ``suspect_s``)."""
    from robot_agent.core.society import ElectionTimes
    from schemas import Task

    # (a suspicion of 5 s: the lease, 3 s, ends a heartbeat and more before it, so the heal comes between)
    net = HarnessSimNet(seed=1, lease_s=1.0, times=ElectionTimes(heartbeat_s=1.0, suspect_s=5.0))
    for i in range(5):
        net.add_robot(f"r{i}", (float(i), 0.0), profile=make_profile(f"r{i}"))
    net.run_for(3.0)
    leader = next(r for r, x in net.robots.items() if x.core.is_leader)
    soc = net.robots[leader].core.society
    assert soc.has_quorum(net.now) and soc.times.lease_s == 3.0
    t_cut = net.now
    _cut(net, {leader, sorted(set(net.robots) - {leader})[0]})
    assert net.run_until(lambda: not soc.has_quorum(net.now), net.now + soc.times.lease_s)
    net.run_for(0.01)
    (lost,) = [e for e in net.log if e.t > t_cut and e.robot == leader and e.name == "lease_lost"]
    assert lost.t - t_cut <= soc.times.lease_s
    net.submit(Task(id="v", kind="visit", params={"x": 1.0, "y": 1.0}))
    net.run_for(0.2)
    assert [e for e in net.log if e.robot == leader and e.name == "goal_accepted" and e.data["task"] == "v"]
    assert not [e for e in net.log if e.t > lost.t and e.robot == leader and e.name == "cfp"]
    assert net.now - t_cut < soc.times.suspect_s
    _heal(net)
    assert net.run_until(lambda: net.task_state("v") == "done", net.now + 30.0)
    (held,) = [e for e in net.log if e.t > lost.t and e.robot == leader and e.name == "lease_held"]
    (call,) = [e for e in net.log if e.t > lost.t and e.robot == leader and e.name == "cfp"]
    assert call.t >= held.t and call.data["items"] == ["v"]
    assert not [e for e in net.log if e.t > t_cut and e.name in ("candidacy", "leader_lost")]


def test_a_fault_at_a_time_like_3_1_s_fires_then_and_the_run_returns():
    nem = Nemesis(fault=(FaultSpec(action="kill", target="member", at_s=3.1, duration_s=6.0),))
    r = run_sim(load("visit"), nem, 2)
    start, end = r["fired"]
    assert start["t_s"] == 3.1 and start["targets"] and end["t_s"] == 9.1 and end["action"] == "start"
    assert r["faults"][0]["at_s"] == pytest.approx(3.1 + 2.0, abs=1e-6)  # after the 2 s warm-up
    assert r["guard"] is None and r["finished"]


def test_a_run_that_cannot_finish_ends_by_its_horizon_and_says_so():
    everyone = Nemesis(fault=tuple(FaultSpec(action="kill", target="random", at_s=0.5 + i / 10) for i in range(20)))
    r = run_sim(load("visit", timeout_s=2.0), everyone, 1)
    assert not r["finished"] and not r["ok"] and r["guard"] == "horizon: 20 s simulated"
    assert r["sim_s"] == pytest.approx(20.0, abs=0.6)


def test_the_wall_clock_guard_ends_a_run_and_is_reported():
    r = run_sim(load("sweep"), load_nemesis("sweep"), 1, wall_s=0.0)
    assert not r["finished"] and r["guard"].startswith("wall clock: 0 s of wall time used at 4.0 s simulated")  # its first due time
