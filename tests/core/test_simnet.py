"""The whole core on the simulated network: seeded drop, duplicate, delay, crashes."""

from __future__ import annotations

import random

import pytest

from robot_agent.simnet import Faults, SimNet, make_profile
from schemas import Task


def tasks(n: int, rng: random.Random) -> list[Task]:
    return [Task(id=f"t{i}", kind="visit", params={"x": rng.uniform(0, 20), "y": rng.uniform(0, 20)}) for i in range(n)]


def society(n: int, seed: int = 0, faults: Faults | None = None, **kw) -> tuple[SimNet, random.Random]:
    rng = random.Random(seed)
    net = SimNet(seed=seed, faults=faults, **kw)
    for i in range(n):
        net.add_robot(f"r{i:02d}", (rng.uniform(0, 20), rng.uniform(0, 20)))
    return net, rng


def all_final(net: SimNet, ts: list[Task]) -> bool:
    return all(net.task_state(t.id) in ("done", "failed") for t in ts)


def leader_terms(net: SimNet) -> dict[int, set[str]]:
    """Every robot that believed itself leader, per term, from the recorded events."""
    out: dict[int, set[str]] = {}
    for e in net.log:
        if e.name == "elected" and e.data.get("leader") == e.robot:
            out.setdefault(e.term, set()).add(e.robot)
    return out


def test_six_robots_six_waypoints_all_done():
    net, rng = society(6)
    ts = tasks(6, rng)
    for t in ts:
        net.submit(t)
    assert net.run_until(lambda: all_final(net, ts), 120)
    assert all(net.task_state(t.id) == "done" for t in ts)
    assert len(net.leaders()) == 1
    holders = {s.robot for s in net.status if getattr(s, "state", "") == "done"}
    assert len(holders) == 6  # one waypoint each: parallel work, not one robot doing all


def test_the_leader_is_the_best_organiser():
    net = SimNet(seed=1)
    for i, org in enumerate([0.2, 0.9, 0.5]):
        net.add_robot(f"r{i}", profile=make_profile(f"r{i}", organisation=org))
    net.run_for(3.0)
    assert net.leaders() == ["r1"]


@pytest.mark.parametrize("seed", range(12))
def test_hostile_network_loses_nothing(seed):
    rng = random.Random(1000 + seed)
    faults = Faults(drop=rng.choice([0.02, 0.1]), duplicate=rng.choice([0.0, 0.2]),
                    delay=(0.0002, rng.choice([0.003, 0.08, 0.3])))
    net, rng = society(rng.randint(3, 10), seed, faults)
    ts = tasks(rng.randint(3, 12), rng)
    for t in ts:
        net.submit(t)
    assert net.run_until(lambda: all_final(net, ts), 900), [net.task_state(t.id) for t in ts]
    assert all(net.task_state(t.id) == "done" for t in ts)
    assert all(len(v) == 1 for v in leader_terms(net).values()), leader_terms(net)
    assert net.leader_overlaps() == []
    dropped = sum(v for r in net.robots.values() for k, v in r.core.stats.items() if k.startswith("dropped."))
    if faults.duplicate:
        assert dropped > 0  # duplicates were seen and counted


def test_holder_crash_reauctions_its_task():
    net, rng = society(4, seed=3)
    net.run_for(2.0)
    far = Task(id="far", kind="visit", params={"x": 500.0, "y": 500.0})
    net.submit(far)
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 30)
    holder = next(s.robot for s in reversed(net.status) if getattr(s, "task_id", "") == "far")
    leader = net.leaders()[0]
    if holder == leader:
        pytest.skip("seed gave the task to the leader; covered by the leader test")
    net.crash(holder)
    assert net.run_until(lambda: net.task_state("far") == "done", 2000)
    doers = [s.robot for s in net.status if getattr(s, "task_id", "") == "far" and s.state == "done"]
    assert doers and holder not in doers
    assert any(e.name == "orphaned" for e in net.log)


def test_leader_crash_elects_a_new_leader_in_a_higher_term_and_nothing_is_lost():
    net, rng = society(5, seed=4)
    net.run_for(2.0)
    (old,) = net.leaders()
    old_term = net.robots[old].core.society.term
    ts = tasks(8, rng)
    for t in ts:
        net.submit(t)
    net.run_for(0.5)
    net.crash(old)
    assert net.run_until(lambda: all_final(net, ts), 600)
    assert all(net.task_state(t.id) == "done" for t in ts)
    (new,) = net.leaders()
    assert new != old and net.robots[new].core.society.term > old_term


def test_a_newcomer_does_not_depose_a_working_leader():
    net, rng = society(4, seed=5)
    net.run_for(3.0)
    (leader,) = net.leaders()
    term = net.robots[leader].core.society.term
    net.add_robot("r00a", (1.0, 1.0), profile=make_profile("r00a", organisation=0.99))
    net.run_for(3.0)
    assert net.leaders() == [leader]
    assert net.robots["r00a"].core.society.leader == leader
    assert net.robots["r00a"].core.society.term >= term


def test_terms_only_grow_at_every_robot():
    net, rng = society(6, seed=6, faults=Faults(drop=0.05))
    ts = tasks(5, rng)
    for t in ts:
        net.submit(t)
    net.run_for(1.0)
    net.crash(net.leaders()[0])
    net.run_until(lambda: all_final(net, ts), 600)
    last: dict[str, int] = {}
    for e in net.log:
        if e.name in ("elected", "candidacy"):
            assert e.term >= last.get(e.robot, 0), e
            last[e.robot] = e.term


def test_unknown_kind_is_rejected_to_the_client():
    net, _ = society(2)
    net.submit(Task(id="x", kind="teleport"))
    assert net.run_until(lambda: any(m.kind == "rejected" for m in net.clients["client"]), 10)
    (rej,) = {m.reason for m in net.clients["client"] if m.kind == "rejected"}
    assert "teleport" in rej


def test_same_seed_same_history():
    def history(seed: int) -> list[tuple]:
        net, rng = society(5, seed, Faults(drop=0.05, duplicate=0.1))
        ts = tasks(6, rng)
        for t in ts:
            net.submit(t)
        net.run_until(lambda: all_final(net, ts), 300)
        return [(round(e.t, 9), e.robot, e.name) for e in net.log]

    assert history(11) == history(11)
    assert history(11) != history(12)


def test_robots_that_start_apart_elect_nobody_until_they_meet():
    """Both are voters of the first roster (hosts whose routers have not met yet): neither is a majority of
    it, so neither leads until they meet. Before the roster, each elected itself in term 1 (two leaders of
    one term) and the worse stepped down when they met."""
    net = SimNet(seed=9)
    net.add_robot("r05")
    net.add_robot("r02")
    net.partition({"r05"}, {"r02"})
    net.run_for(3.0)
    assert net.leaders() == [] and net.roster == ("r05", "r02")
    net.heal()
    net.run_for(3.0)
    assert net.leaders() == ["r02"]  # same score: the lower id is the better candidate
    assert net.robots["r05"].core.society.leader == "r02"
    assert net.leader_overlaps() == []


def test_a_robot_restarted_with_its_id_is_heard_not_dropped_as_a_duplicate():
    """A new life counts its message ids from 1 again; they must not repeat the old life's, which its peers
    still hold in their duplicate window. Before, a restarted robot's hellos, votes, bids and heartbeats were
    dropped as duplicates until its counter passed the old one (seen on real processes as false suspicions
    of a restarted society leader, every few seconds, for minutes)."""
    net, rng = society(3, seed=6)
    net.run_for(2.0)
    (leader,) = net.leaders()
    again = next(r for r in sorted(net.robots) if r != leader)
    net.run_for(30.0)  # its first life sends hellos, heartbeats of its own teams, bids: ids r0X:1, r0X:2 ...
    net.crash(again)
    net.run_for(2.0)
    peers = [r for r in net.robots if r != again]
    dup = {r: net.robots[r].core.stats["dropped.duplicate"] for r in peers}
    net.add_robot(again, (1.0, 1.0), profile=net.robots[again].core.profile)
    ts = tasks(4, rng)
    for t in ts:
        net.submit(t)
    assert net.run_until(lambda: all_final(net, ts), 600)
    assert {r: net.robots[r].core.stats["dropped.duplicate"] for r in peers} == dup
    assert net.robots[leader].core.society.profiles.get(again) is not None  # its new hello was heard


def test_every_robot_process_draws_a_new_life_for_its_message_ids():
    from hwrom_net.keys import Keys
    from robot_agent.agent import AgentOptions, RobotAgent
    from schemas import Norms

    ids = [RobotAgent(make_profile("r01"), Keys("t"), Norms(), AgentOptions()).core.outbox.new_id() for _ in range(2)]
    assert ids[0] != ids[1] and all(i.startswith("r01:") and i.endswith(".1") for i in ids)


def test_a_robot_restarted_within_the_detection_time_is_seen_up_after_its_old_life_went():
    """Peers see the old life's token go (after ``detect_s``) before the new life's comes, as a killed
    process's socket closes before its successor starts: before, the new life was seen up at once, then
    gone for ever when the old life's departure arrived, and nobody heard its leadership or its votes."""
    net, _ = society(4, seed=1, faults=Faults(detect_s=0.3))
    net.run_for(2.0)
    net.crash("r02")
    net.run_for(0.1)
    net.add_robot("r02", (1.0, 1.0))
    net.run_for(1.0)
    assert all("r02" in r.core.alive for rid, r in net.robots.items() if rid != "r02")
