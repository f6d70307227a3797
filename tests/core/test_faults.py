"""Faults the society survives (issue 8), on the simulated network with a manual clock.

A team survives its leader: its members keep working, elect a successor in a
higher team term, and the successor takes the team's task over from the parent
(a hand-over, not a new auction). The society survives its leader too: a new
leader continues the replicated book, so a task accepted by a leader that then
dies completes although its client is gone.
"""

from __future__ import annotations

import pytest

from robot_agent.simnet import SimNet, make_profile
from schemas import Claim, Task

from .helpers import clear, events, records, sends, sent, society

AREA = Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16, "max_area_alone": 64})


def one_leader_per_team_term(net: SimNet) -> None:
    leaders: dict[tuple[str, int], set[str]] = {}
    for e in net.log:
        if e.name in ("team_formed", "team_elected"):
            leaders.setdefault((e.data["team"], e.term), set()).add(e.robot)
    assert all(len(v) == 1 for v in leaders.values()), leaders


def team_leader_of(net: SimNet, team: str) -> str:
    (formed,) = events(net, "team_formed", team=team)
    return formed.robot


def test_a_killed_team_leaders_members_keep_working_and_a_successor_takes_the_team_over() -> None:
    net = society(8, seed=1)
    net.submit(AREA)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="area")) and all(
        net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    leader = team_leader_of(net, "area")
    members = {e.robot for e in events(net, "confirmed") if e.data["task"].startswith("area.")} - {leader}
    net.run_for(0.5)
    t_kill = net.now
    net.crash(leader)
    assert net.run_until(lambda: net.task_state("area") == "done", 120.0), net.task_state("area")
    (elected,) = events(net, "team_elected", team="area")
    assert elected.term == 2 and elected.data["previous"] == leader and elected.robot in members
    assert elected.t - t_kill < 0.05  # liveliness detection (5 ms here) plus one vote
    (handed,) = events(net, "handed_over", task="area")
    assert handed.data["holder"] == elected.robot
    # nobody's leaf was aborted because its leader died, and the whole task was never auctioned again
    assert not [e for e in net.log if e.name in ("released", "orphaned") and e.robot in members and e.t > t_kill
                and e.data.get("task", "").startswith("area.")]
    assert len(events(net, "awarded", task="area")) == 1
    one_leader_per_team_term(net)


def test_a_frozen_team_leader_is_replaced_and_on_resume_its_team_is_not_done_twice() -> None:
    net = society(8, seed=2)
    net.submit(AREA)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="area")) and all(
        net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    leader = team_leader_of(net, "area")
    net.pause(leader)  # SIGSTOP: its token lingers, only its silence tells
    assert net.run_until(lambda: bool(events(net, "team_elected", team="area")), net.now + 10.0)
    (elected,) = events(net, "team_elected", team="area")
    assert elected.robot != leader and elected.term == 2
    net.run_for(2.0)
    net.resume(leader)
    assert net.run_until(lambda: net.task_state("area") == "done", net.now + 120.0), net.task_state("area")
    net.run_for(5.0)
    one_leader_per_team_term(net)
    # the resumed leader learnt it was replaced (its successor's state, or the parent withdrawing the award)
    # and stopped leading, without cancelling what the successor's members do
    down = [e for e in net.log if e.robot == leader and (e.name, e.data.get("team", e.data.get("task")))
            in (("stepped_down", "area"), ("released", "area"))]
    assert down and down[-1].name == "released"
    for e in down[:-1]:
        assert e.name == "stepped_down" and e.data["successor"] == elected.robot and e.data["successor_term"] == 2
    done = [e for e in events(net, "done") if e.data["task"].startswith("area.")]
    assert len({e.data["task"] for e in done}) == len(done) or all(
        e.robot == done[0].robot for e in done if e.data["task"] == done[0].data["task"])


def test_the_society_leader_dies_after_its_client_left_and_the_task_still_completes() -> None:
    net = society(6, seed=3)
    leader = net.leaders()[0]
    far = Task(id="far", kind="visit", params={"x": 30.0, "y": 30.0})
    net.submit(far, tries=0)  # submit once, like `hwrom task submit` without --wait: nobody resubmits
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 5.0)
    holder = next(e.robot for e in events(net, "confirmed", task="far"))
    if holder == leader:  # make the test about a leader that only manages the task
        return
    net.crash(leader)  # at once: the confirmation may wait in the leader (BOOK_DELAY_S), the award does not
    assert net.run_until(lambda: net.task_state("far") == "done", 120.0), net.task_state("far")
    new = net.leaders()
    assert len(new) == 1 and new[0] != leader
    assert events(net, "book_loaded", team="society")
    assert len(events(net, "awarded", task="far")) == 1  # the holder kept it: never auctioned again


def test_society_leader_killed_with_many_tasks_in_flight_nothing_is_lost() -> None:
    for seed in range(5):
        net = society(7, seed=10 + seed)
        leader = net.leaders()[0]
        tasks = [Task(id=f"t{i}", kind="visit", params={"x": 3.0 * i, "y": 12.0}) for i in range(6)]
        for t in tasks:
            net.submit(t, tries=0)
        net.run_for(0.6)
        net.crash(leader)
        assert net.run_until(lambda: all(net.task_state(t.id) in ("done", "failed") for t in tasks), 200.0), \
            (seed, {t.id: net.task_state(t.id) for t in tasks})
        assert {net.task_state(t.id) for t in tasks} == {"done"}, seed


def test_a_team_with_no_live_member_left_is_auctioned_again_by_the_level_above() -> None:
    net = society(6, seed=4)
    pair = Task(id="pair", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 8, "max_area_alone": 64,
                                                 "split": 2})
    net.submit(pair)
    assert net.run_until(lambda: all(net.task_state(f"pair.{i}") == "confirmed" for i in (1, 2)), 20.0)
    leader = team_leader_of(net, "pair")
    team = {leader} | {e.robot for e in events(net, "confirmed") if e.data["task"].startswith("pair.")}
    if net.leaders()[0] in team:
        return  # this seed's society leader is in the team: the society case is tested above
    for rid in sorted(team):
        net.crash(rid)
    assert net.run_until(lambda: net.task_state("pair") == "done", 200.0), net.task_state("pair")
    assert not events(net, "team_elected", team="pair") and not events(net, "handed_over", task="pair")
    assert len(events(net, "awarded", task="pair")) == 2  # nobody could succeed: the parent called again


def test_terms_of_every_team_only_grow_at_every_robot() -> None:
    net = society(8, seed=5)
    net.submit(AREA)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="area")), 20.0)
    net.run_for(1.0)
    net.crash(team_leader_of(net, "area"))
    assert net.run_until(lambda: net.task_state("area") == "done", 120.0)
    for rid, r in net.robots.items():
        per_team: dict[str, list[int]] = {}
        for e in net.log:
            if e.robot == rid and e.name in ("confirmed", "followed") and e.data.get("task", "").startswith("area."):
                per_team.setdefault("area", []).append(e.term)
        for terms in per_team.values():
            assert terms == sorted(terms), (rid, terms)



def test_a_society_leader_that_led_a_team_itself_dies_and_the_new_leader_takes_the_hand_over():
    """The society leader finds an evader, so it organises the capture team itself (the finder's rule).
    When it dies, the team elects a successor, which hands the team's task over to whoever leads the society
    now (re-sent until that leader answers); the new leader waits for it, from the book, and never auctions
    the task again."""
    net = society(8, seed=4)
    (boss,) = net.leaders()
    net.sight(boss, "e1", 6.0, 5.0)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="capture-e1")) and all(
        net.task_state(f"capture-e1.{i}") == "confirmed" for i in range(3)), 20.0)
    assert team_leader_of(net, "capture-e1") == boss
    net.run_for(1.5)  # the team's state (and the book with the team in it) replicated
    t_kill = net.now
    net.crash(boss)
    # the successor's hand-over, or its claim as the task's organiser now (whichever reaches the new
    # leader first): either way the new leader gives the task to the successor, and to nobody else
    def taken_up() -> list:
        return [e for e in net.log if e.t > t_kill and e.name in ("handed_over", "adopted")
                and e.data["task"] == "capture-e1"]
    assert net.run_until(lambda: bool(taken_up()), net.now + 10.0)
    (elected,) = [e for e in events(net, "team_elected", team="capture-e1") if e.t > t_kill]
    net.run_for(10.0)
    assert taken_up() and all(e.data["holder"] == elected.robot for e in taken_up())
    assert all(net.robots[e.robot].core.is_leader and e.robot != boss for e in taken_up())
    assert not [e for e in net.log if e.t > t_kill and e.name in ("awarded", "cfp")
                and "capture-e1" in (e.data.get("task"), *e.data.get("items", ()))]
    assert {net.robots[r].core.managers["capture-e1"].term for r in net.robots
            if net.robots[r].alive and "capture-e1" in net.robots[r].core.formation.teams} == {elected.term}
    one_leader_per_team_term(net)



def test_robots_that_still_see_the_target_of_a_lost_organiser_do_not_claim_it_again() -> None:
    """The finder that organised a capture dies (here it also led the society) while the others still see the
    evader. The goal is in the society's book and its team elects a successor: claiming the target again
    raced that succession (`hwrom bench recovery --scenarios`, pursuit: the claim's winner formed a second
    capture team in the successor's team term, and the successor yielded its team to a claim)."""
    net = society(8, seed=4)
    (boss,) = net.leaders()
    net.sight(boss, "e1", 6.0, 5.0)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="capture-e1")) and all(
        net.task_state(f"capture-e1.{i}") == "confirmed" for i in range(3)), 20.0)
    net.run_for(1.5)
    t_kill = net.now
    net.crash(boss)
    for k in range(40):  # everybody's sensing goes on seeing it
        for rid in net.robots:
            if rid != boss:
                net.sight(rid, "e1", 6.0, 5.0, delay=0.005 + 0.05 * k)
    net.run_for(3.0)
    after = [e for e in net.log if e.t > t_kill]
    assert [e for e in after if e.name == "team_elected" and e.data["team"] == "capture-e1"]
    assert not [e for e in after if e.name in ("claim", "organising", "team_formed")], [
        (e.robot, e.name) for e in after if e.name in ("claim", "organising", "team_formed")]
    assert not [e for e in after if e.name == "released" and "organised by" in e.data["reason"]]
    one_leader_per_team_term(net)
    # a robot that has no book yet (started again) still claims: the successor holds the goal, so it
    # answers as its organiser, and never yields its team to a claim
    (elected,) = [e for e in after if e.name == "team_elected" and e.data["team"] == "capture-e1"]
    heir = net.robots[elected.robot].core
    (goal,) = [h.task for h in heir.contractor.held if h.task.id == "capture-e1"]
    late = min(r for r in net.robots if r != boss)
    assert late < elected.robot, "seed: the successor is the lowest live id, no lower claim to try"
    heir.receive(Claim(msg_id=f"{late}:c", sender=late, term=heir.society.leader_term, task=goal), net.now)
    assert any(h.task.id == "capture-e1" for h in heir.contractor.held)
    assert [e for e in sends(heir.outbox, "claim") if e.msg.organising and e.to == late]
    assert net.run_until(lambda: net.task_state("capture-e1") in ("done", "confirmed"), net.now + 5.0)

# --- how soon: the election's own share of a recovery ------------------------------------------------------
def _elected_after(net: SimNet, t0: float) -> list:
    return [e for e in events(net, "elected") if e.t > t0 and e.data["leader"] == e.robot]


def test_a_killed_society_leader_is_succeeded_in_a_message_round_not_a_voting_window() -> None:
    """Voters answer the best live robot's candidacy at once (nobody better can still stand), and a
    candidacy heard a moment before the voter noticed the loss itself is counted when it does."""
    for seed in range(4):
        net = society(7, seed=20 + seed)
        (boss,) = net.leaders()
        t_kill = net.now
        net.crash(boss)
        assert net.run_until(lambda: bool(_elected_after(net, t_kill)), net.now + 5.0)
        (won,) = _elected_after(net, t_kill)
        assert won.robot != boss and won.term == 2
        assert won.t - t_kill < net.times.window_s / 2, (seed, won.t - t_kill)
        net.run_for(1.0)
        assert {r.core.society.leader for r in net.robots.values() if r.alive} == {won.robot}


def test_a_frozen_society_leader_is_succeeded_right_after_the_suspicion() -> None:
    """A frozen leader's token lingers, so it would still rank best: it is suspected, and the next best
    stands at once (not a patience later)."""
    net = society(7, seed=24)
    (boss,) = net.leaders()
    t_pause = net.now
    net.pause(boss)
    assert net.run_until(lambda: bool(_elected_after(net, t_pause)), net.now + 10.0)
    (won,) = _elected_after(net, t_pause)
    assert won.robot != boss
    assert won.t - t_pause < net.times.suspect_s + 0.1, won.t - t_pause
    net.resume(boss)
    net.run_for(2.0)
    assert {r.core.society.leader for r in net.robots.values()} == {won.robot}  # the resumed one follows


def test_a_frozen_team_leaders_own_leaf_is_re_awarded_without_waiting_for_its_bid() -> None:
    """The successor calls for the frozen leader's share; the frozen robot (token still up) is suspected, so
    the call neither names it nor waits its deadline for it. (Five robots for four leaves: the leader holds
    one.)"""
    net = society(5, seed=2)
    net.submit(AREA)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="area")) and all(
        net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    leader = team_leader_of(net, "area")
    (own,) = [e.data["task"] for e in events(net, "confirmed") if e.robot == leader and
              e.data["task"].startswith("area.")]
    net.run_for(0.3)
    t_pause = net.now
    net.pause(leader)
    assert net.run_until(lambda: bool([e for e in events(net, "awarded", task=own) if e.t > t_pause]),
                         net.now + 10.0)
    (award,) = [e for e in events(net, "awarded", task=own) if e.t > t_pause]
    assert award.data["robot"] != leader
    assert award.t - t_pause < net.times.suspect_s + net.norms.cfp_timeout_s / 2, award.t - t_pause
    calls = [e for e in net.log if e.name == "cfp" and e.t > t_pause and own in e.data["items"]]
    assert calls and all(leader in net.robots[c.robot].core.suspected for c in calls)
    assert not [e for e in net.log if e.name == "auction_closed" and e.t > t_pause and e.data.get("missing")]
    one_leader_per_team_term(net)



def test_a_team_candidacy_heard_just_before_our_own_suspicion_gets_our_vote_when_we_suspect() -> None:
    """Members notice a silent team leader a few ms apart: a candidacy that arrives while we still hear the
    leader is refused then, and answered the moment we suspect the leader too (not a retry later)."""
    from schemas import Candidacy

    from tests.core.helpers import clear, sent

    net = society(5, seed=2)
    net.submit(AREA)
    assert net.run_until(lambda: all(net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    net.run_for(0.5)  # the team's state replicated to its members
    leader = team_leader_of(net, "area")
    st = next(r.core.teams.states["area"] for r in net.robots.values() if "area" in r.core.teams.states)
    candidate, voter = [m for m in sorted(st.members) if m != leader][:2]
    core = net.robots[voter].core
    clear(core.outbox)
    heard = core.teams.heard["area"]
    msg = Candidacy(msg_id="c1", sender=candidate, term=st.term + 1, team="area", score=0.5)
    core.receive(msg, heard + net.times.suspect_s - 0.005)  # we still hear the leader: no vote yet
    assert not [v for v in sent(core.outbox, "vote") if v.team == "area"]
    core.handle_timer(heard + net.times.suspect_s + 0.001)  # now we suspect it too
    (vote,) = [v for v in sent(core.outbox, "vote") if v.team == "area"]
    assert vote.to == candidate and vote.term == st.term + 1
    assert leader in core.suspected


def test_a_team_leader_still_heard_elsewhere_is_not_suspected_when_one_team_falls_silent() -> None:
    """A team's state can end unheard (a dropped message, a team dissolved in a re-plan): its members elect a
    successor, but a robot we heard from within the suspicion time is no frozen robot. Before, one team's
    silence made the robot suspected everywhere, and each of its managers cancelled what it held (a whole
    subtree thrown away, seen under a fault every 10 s on real processes)."""
    from schemas import Hello

    from tests.core.helpers import clear, records

    net = society(5, seed=2)
    net.submit(AREA)
    assert net.run_until(lambda: all(net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    net.run_for(0.5)
    leader = team_leader_of(net, "area")
    st = next(r.core.teams.states["area"] for r in net.robots.values() if "area" in r.core.teams.states)
    member = next(m for m in sorted(st.members) if m != leader)
    core = net.robots[member].core
    clear(core.outbox)
    heard = core.teams.heard["area"]
    profile = net.robots[leader].core.profile
    core.receive(Hello(msg_id="still-here", sender=leader, term=core.society.term, profile=profile),
                 heard + net.times.suspect_s - 0.5)  # it talks, but no state of team area comes any more
    core.handle_timer(heard + net.times.suspect_s + 0.001)
    assert [r["team"] for r in records(core.outbox, "team_leader_lost")] == ["area"]
    assert leader not in core.suspected and not records(core.outbox, "suspected")
    (dropped,) = records(core.outbox, "suspicion_dropped")
    assert dropped["robot"] == leader and dropped["heard_s_ago"] == 0.501


def test_a_frozen_society_leaders_own_leaf_is_re_awarded_on_suspicion_and_it_stops_it_on_resume() -> None:
    """Its manager is a member of the society too: it suspects the silent leader, re-awards its leaf without
    waiting for the Zenoh lease, and tells it to stop, so the resumed robot does not do the leaf twice."""
    net = society(5, seed=2)
    (boss,) = net.leaders()
    net.submit(AREA)
    assert net.run_until(lambda: all(net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    mine = [e.data["task"] for e in events(net, "confirmed") if e.robot == boss and e.data["task"].startswith("area.")]
    assert len(mine) == 1, mine
    (leaf,) = mine
    net.run_for(0.3)
    t_pause = net.now
    net.pause(boss)
    assert net.run_until(lambda: bool([e for e in events(net, "awarded", task=leaf) if e.t > t_pause]), net.now + 5.0)
    (award,) = [e for e in events(net, "awarded", task=leaf) if e.t > t_pause]
    assert award.data["robot"] != boss and award.t - t_pause < net.times.suspect_s + 0.1, award.t - t_pause
    net.run_for(0.5)  # resumed before its lease runs out: its token never went
    t_resume = net.now
    net.resume(boss)
    assert net.run_until(lambda: net.task_state("area") == "done", net.now + 120.0), net.task_state("area")
    (released,) = [e for e in net.log if e.robot == boss and e.name == "released" and e.data.get("task") == leaf
                   and e.t > t_pause]
    assert released.t == t_resume and "suspected" in released.data["reason"]  # the first thing it hears
    assert {e.robot for e in events(net, "done", task=leaf)} == {award.data["robot"]}


def test_after_a_partition_heals_every_task_is_done_once_by_one_holder() -> None:
    """Three of eight robots are cut off while six far visits are held; their side elects its own
    leader (a higher term), takes the book over and gives the other side's tasks to its idle robots.
    After the heal the higher term leads; a holder from the other side that kept working is given its
    task back (it was still pending) or told to stop (it went to another robot meanwhile), and the one
    it follows now hears its `done`: no task is done twice, none is lost."""
    for seed in range(3):
        net = society(8, seed=seed)
        tasks = [Task(id=f"wp{i}", kind="visit", params={"x": 4.0 * i, "y": 20.0}) for i in range(1, 7)]
        for t in tasks:
            net.submit(t, tries=0)
        assert net.run_until(lambda: all(net.task_state(t.id) == "confirmed" for t in tasks), 10.0)
        ids = sorted(net.robots)
        cut = set(ids[-3:])
        t_cut = net.now
        net.partition(set(ids) - cut, cut)
        net.run_for(3.0)
        net.heal()
        assert net.run_until(lambda: all(net.task_state(t.id) in ("done", "failed") for t in tasks),
                             net.now + 200.0), (seed, {t.id: net.task_state(t.id) for t in tasks})
        assert {net.task_state(t.id) for t in tasks} == {"done"}, seed
        done: dict[str, list[str]] = {}
        for e in events(net, "done"):
            done.setdefault(e.data["task"], []).append(e.robot)
        assert all(len(v) == 1 for v in done.values()), (seed, done)
        assert [e for e in net.log if e.t > t_cut and e.name == "holder_back"], seed  # the pending ones
        leaders: dict[int, set[str]] = {}
        for e in events(net, "elected"):
            leaders.setdefault(e.term, set()).add(e.data["leader"])
        assert all(len(v) == 1 for v in leaders.values()), leaders


def test_a_leader_that_steps_down_after_a_heal_hands_its_book_to_the_new_one() -> None:
    """The leader is cut off for 12 s with two members without a vote: its side is no majority of the
    roster, so it gives no work; the other side (four of the five voters) elects a leader of a higher term
    and works the book it holds. When the old leader hears it after the heal it steps down and sends its
    book: what it saw done is done at the new leader too (no `done` after the merge). Before the roster,
    a minority cut off from its leader elected one of its own; now only a majority of the voters can."""
    net = society(8, seed=1)
    ids = sorted(net.robots)
    old_id = next(iter(net.leaders()))
    cut = {old_id, ids[-2], ids[-1]}
    tasks = [Task(id=f"wp{i}", kind="visit", params={"x": 1.5 * (i + 1), "y": 12.0}) for i in range(1, 7)]
    for t in tasks:
        net.submit(t, tries=0)
    assert net.run_until(lambda: all(net.task_state(t.id) == "confirmed" for t in tasks), 10.0)
    net.partition(set(ids) - cut, cut)
    net.run_for(12.0)
    # the cut-off side elected nobody; the majority did, in a higher term
    assert not [e for e in events(net, "elected") if e.robot in cut and e.data["leader"] != old_id]
    assert [e for e in events(net, "elected") if e.robot not in cut and e.data["leader"] not in cut]
    net.heal()
    assert net.run_until(lambda: bool(events(net, "book_merged")), net.now + 10.0)
    (merge,) = events(net, "book_merged")
    assert merge.robot not in cut and merge.data["sender"] == old_id
    merged = {e.data["task"] for e in events(net, "goal_done") if e.data.get("merged_from")}
    assert len(merged) == merge.data["done"]
    # the old leader has the new one's book as soon as it follows it (it answered the merged book with its
    # own). Before, none until the book next changed: elected again, it knew only its own old book, and
    # cancelled or re-auctioned what others held
    old = net.robots[old_id].core
    assert net.run_until(lambda: old.society.leader == merge.robot, net.now + 5.0)
    assert old.book is not None and (old.book.sender, old.book.term) == (merge.robot, merge.term)
    assert net.run_until(lambda: all(net.task_state(t.id) == "done" for t in tasks), net.now + 200.0)
    assert not [e for e in events(net, "done") if e.t > merge.t and e.data["task"] in merged]


BIG = Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 32, "y1": 32, "max_area_alone": 64})


@pytest.mark.parametrize("seed", [2, 5])
def test_a_robot_leading_a_team_and_its_own_part_killed_one_team_goes_on_with_each_part(seed: int) -> None:
    """One robot led the level-1 team and, below it, the team of its own part. Killed, each team elects a
    successor; the lower successor's hand-over went to the dead parent and never arrived, so the upper
    successor auctioned the part again and two teams swept it (two holders of each leaf, two leaders of
    one team term). Now the lower successor hears the call for its task, hands over to the caller, and
    the call closes without it."""
    from hwrom.harness.check import Limits, check
    from hwrom.harness.sim import SIM_EPOCH
    from robot_agent.core import ElectionTimes
    from robot_agent.simnet import make_profile

    net = SimNet(seed=seed, times=ElectionTimes(grace_s=0.2))
    for i in range(12):
        rid = f"r{i + 1:02d}"
        net.add_robot(rid, (3.0 * (i % 5), 3.0 * (i // 5)), profile=make_profile(rid))
    net.run_for(2.0)
    net.submit(BIG)

    def leads() -> dict[str, str]:
        return {t: rid for rid, r in net.robots.items() for t in r.core.formation._open}

    net.run_for(30.5)  # formed (with a re-plan on these seeds) and sweeping
    top = leads()["area"]
    assert any(rid == top and t.count(".") == 1 for t, rid in leads().items())  # it leads a part's team too
    net.crash(top)
    assert net.run_until(lambda: net.task_state("area") == "done", 600.0)
    history = [{"ts": SIM_EPOCH + e.t, "robot": e.robot, "term": e.term, "name": e.name, "data": dict(e.data)}
               for e in net.log]
    res = check(sorted(history, key=lambda e: e["ts"]), Limits(settle_s=2.0, reaward_s=600.0))
    assert [v.message for v in res.violations] == []
    assert events(net, "parent_found")


def test_a_team_formed_anew_starts_above_the_team_term_the_societys_book_knows() -> None:
    """A finder that never was a member of an evader's capture team formed a second one in the first team's
    term (it knew term 1 only): two leaders of one team term (`hwrom chaos -s pursuit` on real processes, a
    leader paused while a claim was adopted). The society's book says how far each goal's team went."""
    from schemas import GoalRecord, SocietyBook

    net = society(3, seed=2)
    (boss,) = net.leaders()
    follower = next(r for r in sorted(net.robots) if r != boss)
    core = net.robots[follower].core
    task = Task(id="capture-e3", kind="visit", params={"x": 1.0, "y": 1.0})
    assert core.formation.known_term("capture-e3") == 0
    book = SocietyBook(msg_id="b1", sender=boss, term=core.society.leader_term, version=99,
                       goals=(GoalRecord(task=task, state="confirmed", holder=boss, price=1.0, auction_id="a1",
                                         team=(boss,), team_term=2),))
    core.receive(book, net.now)
    assert core.book is not None and core.formation.known_term("capture-e3") == 2


def test_a_team_leader_whose_actuator_breaks_keeps_leading_and_gives_back_only_its_own_leaf() -> None:
    """Leading takes no body: a broken wheel costs the team the leader's own leaf, not the team (before,
    the leader gave its team's task back and every member's leaf below it was cancelled)."""
    net = society(8, seed=3)
    net.submit(AREA)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="area")) and all(
        net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    leader = team_leader_of(net, "area")
    net.run_for(0.2)
    t_break = net.now
    net.body(leader, 1.0, False)
    withdrew = [e for e in net.log if e.name == "withdrew" and e.robot == leader and e.t >= t_break]
    led = {e.data["team"] for e in events(net, "team_formed") if e.robot == leader}
    assert all(e.data["task"] not in led for e in withdrew), withdrew  # only body work is given back
    net.run_for(3.0)  # the broken robot refuses every call meanwhile, and no round fails for it
    assert net.robots[leader].core.contractor.broken() == "actuator fault"
    net.body(leader, 1.0, True)
    assert net.run_until(lambda: net.task_state("area") == "done", 200.0), net.task_state("area")
    assert not [e for e in net.log if e.name == "team_dissolved" and e.t >= t_break]
    assert not [e for e in net.log if e.name in ("failed", "adjusted") and e.t >= t_break]
    assert len(events(net, "awarded", task="area")) == 1
    assert [e.robot for e in events(net, "repaired")] == [leader]


def test_a_robot_that_was_stopped_suspects_nobody_for_its_own_silence() -> None:
    """The driver tells the core how long its process did not run (``resumed``): its clock leaves that out,
    so what arrived meanwhile is handled before any peer is suspected. Before, a resumed robot's timers
    came first: it suspected the leaders it had stopped hearing and stood in terms already passed."""
    net = society(4, seed=5)
    leader = net.leaders()[0]
    told, untold = sorted(r for r in net.robots if r != leader)[:2]
    for r in (told, untold):
        net.pause(r)
    net.run_for(5.0)  # longer than suspect_s (3 s): both heard nothing of the leader meanwhile
    lost = {}
    for r, stopped_s in ((told, 5.0), (untold, 0.0)):
        core = net.robots[r].core
        core.drain()
        core.resumed(stopped_s, net.now)  # the agent's loop: its wait overran its timeout by 5 s (or not told)
        core.handle_timer(net.now)  # in a real process the timers may come before the buffered messages
        lost[r] = [e.name for e in core.drain() if getattr(e, "name", None) in ("leader_lost", "suspected")]
    assert not lost[told] and "leader_lost" in lost[untold], lost
    assert net.robots[told].core.next_timer() > net.now  # nothing of its own is due for a silence that was its own


def test_a_dissolved_team_ends_every_members_copy_of_it_also_of_a_member_whose_part_is_done() -> None:
    """A team dissolved (its task cancelled) sends its members its final state: every replica of it ends,
    so no member can later stand for it. Before, a member whose part was done kept its copy; when the task
    was awarded anew, a new team of the same id formed, and the old leader went silent, that member stood
    for the old instance in the new one's term (two leaders of one team and term, in the sweep bench)."""
    net = society(8, seed=1)
    net.submit(AREA)
    assert net.run_until(lambda: any(e.name == "goal_done" and e.data["task"].startswith("area.") for e in net.log), 60.0)
    leader = team_leader_of(net, "area")
    (done,) = [e for e in net.log if e.name == "done" and e.data["task"].startswith("area.")][:1]
    member = done.robot
    assert member != leader and "area" in net.robots[member].core.teams.states
    boss = net.leaders()[0]
    m = net.robots[boss].core.managers["society"]
    m.cancel_one(m.goals["area"], "test: cancelled", net.now)  # the society takes the task back
    net._after(boss)
    assert net.run_until(lambda: bool(events(net, "team_dissolved", team="area")), net.now + 1.0)
    net.run_for(0.1)
    assert "area" not in net.robots[member].core.teams.states
    assert all("area" not in r.core.teams.states for r in net.robots.values())


def test_a_robot_started_again_has_the_societys_book_before_anything_changes() -> None:
    """A robot that missed the leadership's books (restarted, or back after its session expired) gets the
    whole book from the leader when its token comes up, and keeps it although it does not follow that
    leader yet. Before, it had none until the book changed: elected leader next, it knew no task and
    cancelled every holder (the whole tree of a sweep, in the sweep bench)."""
    net = society(8, seed=1)
    net.submit(AREA)
    assert net.run_until(lambda: all(net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    net.run_for(1.0)
    idle = sorted(r for r, x in net.robots.items() if not x.core.contractor.held and not x.core.is_leader)[0]
    net.crash(idle)
    net.run_for(0.5)
    net.add_robot(idle, (1.0, 1.0))
    # past its grace (a started robot follows the newest leadership it heard by then); no change of the book
    # meanwhile: it holds nothing, the task is under way
    net.run_for(0.5)
    book = net.robots[idle].core.book
    assert book is not None and "area" in {g.task.id for g in book.goals}
    assert book.sender == net.robots[idle].core.society.leader


def test_a_member_that_sees_its_whole_team_go_cannot_elect_itself_alone() -> None:
    """A team's successor needs a majority of the members its lost leader last named, live or not. A robot
    back from an expired Zenoh session sees every token go for a moment: with a majority of the members it
    saw alive it elected itself at once, in the term in which the parent had given the team anew to another
    (two leaders of one team and term, in the sweep bench)."""
    net = society(8, seed=1)
    net.submit(AREA)
    assert net.run_until(lambda: all(net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    leader = team_leader_of(net, "area")
    member = next(r for r, x in net.robots.items() if r != leader and "area" in x.core.teams.states)
    core = net.robots[member].core
    st = core.teams.states["area"]
    assert len(set(st.members) - {leader}) >= 3
    for other in sorted(set(net.robots) - {member, leader}) + [leader]:  # its session expired: every token goes
        core.member_down(other, net.now)
    names = [getattr(e, "name", None) for e in core.drain()]
    assert "team_leader_lost" in names and "candidacy" in names
    assert "team_elected" not in names


@pytest.mark.parametrize("state_says_done", [True, False])
def test_the_best_member_whose_part_is_done_does_not_hold_up_the_successor_election(state_says_done: bool) -> None:
    """Only a member holding unfinished work of the team stands, so the best such member stands at once.
    Before, the best live member was expected to stand whether or not it held any: when its part was done
    it did not, the others waited a whole patience (0.8 s) for it and then all stood at once, splitting the
    votes, past the parent's wait for a hand-over (in the sweep bench: the team's task was given anew and
    every member's work ended). Where the members' state does not say yet that its part is done, the next
    best stands alone after one patience."""
    net = SimNet(seed=1)
    for i in range(1, 9):  # r08 leads the society (and takes the team); r06, the best of the rest, is fastest
        rid = f"r{i:02d}"
        org = {"r08": 1.0, "r06": 0.9}.get(rid)
        net.add_robot(rid, (1.5 * i, 1.0), profile=make_profile(rid, organisation=org) if org else None)
    assert net.run_until(lambda: len(net.leaders()) == 1, 5.0)
    net.submit(AREA)
    assert net.run_until(lambda: any(e.name == "done" and e.data["task"].startswith("area.") for e in net.log), 60.0)
    leader = team_leader_of(net, "area")
    (first,) = [e.robot for e in net.log if e.name == "done" and e.data["task"].startswith("area.")][:1]
    assert first == "r06" and leader != "r06" and "r06" in net.robots["r01"].core.teams.states["area"].members
    if state_says_done:
        net.run_for(0.2)
    t_kill = net.now
    net.crash(leader)
    assert net.run_until(lambda: bool(events(net, "team_elected", team="area")), net.now + 5.0)
    (elected,) = events(net, "team_elected", team="area")
    assert elected.robot != "r06" and elected.t - t_kill < (0.1 if state_says_done else 0.9)
    assert len({e.robot for e in events(net, "candidacy", team="area")}) == 1  # one stood: no split vote
    assert net.run_until(lambda: net.task_state("area") == "done", 200.0), net.task_state("area")
    assert len(events(net, "awarded", task="area")) == 1  # handed over, never given anew


def test_a_holder_whose_old_leaders_goal_the_followed_leaders_book_gives_another_lets_it_go() -> None:
    """A leader of a newer society term that never heard of our award (it refused the deposed leader's book:
    it never heard that leadership announced) gives the goal anew when the client resubmits. Its book names
    the new holder; the old one lets the goal go (before, both worked on it till the old one finished: a
    leader resumed beside newcomers, in the stateful hypothesis test)."""
    from schemas import Elected, GoalRecord, SocietyBook

    net = society(5, seed=2)
    (boss,) = net.leaders()
    net.submit(Task(id="t", kind="visit", params={"x": 20.0, "y": 20.0}))
    assert net.run_until(lambda: net.task_state("t") == "confirmed", 10.0)
    (holder,) = [r for r, x in net.robots.items() if any(h.task.id == "t" for h in x.core.contractor.held)]
    core = net.robots[holder].core
    (held,) = [h for h in core.contractor.held if h.task.id == "t"]
    heir, other = [r for r in sorted(net.robots) if r not in (boss, holder)][:2]
    term = core.society.leader_term + 1
    core.receive(Elected(msg_id=f"{heir}:e", sender=heir, term=term, score=1e9), net.now)
    assert core.society.leader == heir
    record = GoalRecord(task=held.task, state="confirmed", holder=holder, price=1.0, auction_id="a1")
    core.receive(SocietyBook(msg_id=f"{heir}:b1", sender=heir, term=term, version=1, goals=(record,)), net.now)
    assert any(h.task.id == "t" for h in core.contractor.held)  # the book names us: ours still
    moved = record.model_copy(update={"holder": other, "auction_id": "a2"})
    core.receive(SocietyBook(msg_id=f"{heir}:b2", sender=heir, term=term, version=2, goals=(moved,)), net.now)
    assert not any(h.task.id == "t" for h in core.contractor.held)
    assert [e for e in records(core.outbox, "released") if e["task"] == "t" and other in e["reason"]]


def test_a_robot_that_followed_a_leader_of_a_term_never_votes_for_another_in_it() -> None:
    """Following a leader of term t spends our vote of t (Raft's one vote per term, for a robot that learned
    the leader from its Elected without voting: a newcomer, or one that was stopped): a candidate of t heard
    after that leader is lost gets no vote."""
    from robot_agent.core.outbox import Outbox
    from robot_agent.core.society import Society
    from schemas import Candidacy, Elected, Hello

    port = Outbox("n")
    soc = Society(port, make_profile("n"))
    for r in ("a", "b", "n"):
        soc.member_up(r, 0.0)
    soc.start(0.0)
    for r in ("a", "b"):  # both better than us (ties go to the lower id): we do not stand
        soc.on_hello(Hello(msg_id=f"{r}:h", sender=r, term=0, to="n", profile=make_profile(r)), 0.05)
    soc.on_elected(Elected(msg_id="a:1", sender="a", term=3, score=0.5), 0.1)
    soc.handle_timer(soc.times.grace_s)  # (a started robot follows the newest leadership heard in its grace)
    assert soc.leader == "a" and soc.leader_term == 3
    soc.member_down("a", 0.5)
    clear(port)
    soc.on_candidacy(Candidacy(msg_id="b:1", sender="b", term=3, score=0.5), 0.51)
    soc.handle_timer(5.0)
    assert not [m for m in sent(port, "vote") if m.term == 3]


def test_a_leader_heard_in_a_started_robots_grace_spends_its_vote_of_that_term() -> None:
    """Not followed yet (the grace), the leader of term 3 heard all the same: a candidate of term 3 heard
    after it is lost gets no vote (two leaders of term 3 otherwise)."""
    from robot_agent.core.outbox import Outbox
    from robot_agent.core.society import Society
    from schemas import Candidacy, Elected

    port = Outbox("n")
    soc = Society(port, make_profile("n"))
    for r in ("a", "b", "n"):
        soc.member_up(r, 0.0)
        soc.profiles[r] = make_profile(r)
    soc.start(0.0)
    soc.on_elected(Elected(msg_id="a:1", sender="a", term=3, score=0.5), 0.1)
    soc.member_down("a", 0.2)
    soc.on_candidacy(Candidacy(msg_id="b:1", sender="b", term=3, score=0.5), 0.21)
    soc.handle_timer(5.0)
    assert not [m for m in sent(port, "vote") if m.term == 3]


def test_a_holder_whose_cancel_was_lost_lets_the_goal_go_on_its_leaders_book() -> None:
    """Frozen past its lease, a holder's goal went to another; the cancel it got when its token came back was
    dropped. The leader's book names the new holder: the old one lets the goal go, but not within
    STATE_SETTLE_S of its confirm (a book sent before its award may arrive after it)."""
    from robot_agent.core.contractor import STATE_SETTLE_S
    from schemas import GoalRecord, SocietyBook

    net = society(5, seed=2)
    (boss,) = net.leaders()
    net.submit(Task(id="t", kind="visit", params={"x": 20.0, "y": 20.0}))
    assert net.run_until(lambda: net.task_state("t") == "confirmed", 10.0)
    (holder,) = [r for r, x in net.robots.items() if any(h.task.id == "t" for h in x.core.contractor.held)]
    assert holder != boss, "seed: the leader holds it itself"
    core = net.robots[holder].core
    (held,) = [h for h in core.contractor.held if h.task.id == "t"]
    other = next(r for r in sorted(net.robots) if r not in (boss, holder))
    term = core.society.leader_term
    moved = GoalRecord(task=held.task, state="confirmed", holder=other, price=1.0, auction_id="a2")
    soon = held.held_since + STATE_SETTLE_S / 2
    core.receive(SocietyBook(msg_id=f"{boss}:b1", sender=boss, term=term, version=10**6, goals=(moved,)), soon)
    assert any(h.task.id == "t" for h in core.contractor.held)  # too soon after our confirm: not yet
    later = held.held_since + STATE_SETTLE_S + 0.1
    core.receive(SocietyBook(msg_id=f"{boss}:b2", sender=boss, term=term, version=10**6 + 1, goals=(moved,)), later)
    assert not any(h.task.id == "t" for h in core.contractor.held)


def test_a_team_leader_whose_book_names_its_successor_leaves_the_team_to_it() -> None:
    """A team leader replaced while frozen may read the society's book, naming its successor as the goal's
    holder, before the successor's state: the team is the successor's now, and must go on. Letting the goal
    go as if another robot had been given it dissolved the team and cancelled its members' work (the sweep
    bench); the successor's state makes it step down instead."""
    from robot_agent.core.contractor import STATE_SETTLE_S
    from schemas import GoalRecord, SocietyBook

    net = society(8, seed=3)
    (boss,) = net.leaders()
    net.submit(AREA)
    assert net.run_until(lambda: bool(events(net, "team_formed", team="area")) and all(
        net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    leader = team_leader_of(net, "area")
    assert leader != boss, "seed: the society leader leads the team itself"
    core = net.robots[leader].core
    (held,) = [h for h in core.contractor.held if h.task.id == "area"]
    heir = next(r for r in sorted(core.formation.teams["area"].known) if r != leader)
    record = GoalRecord(task=held.task, state="confirmed", holder=heir, price=1.0, auction_id=held.auction_id)
    book = SocietyBook(msg_id=f"{boss}:b", sender=boss, term=core.society.leader_term, version=10**6, goals=(record,))
    core.receive(book, held.held_since + STATE_SETTLE_S + 1.0)
    assert any(h.task.id == "area" for h in core.contractor.held) and "area" in core.formation.teams
    assert not [e for e in records(core.outbox, "team_dissolved") if e["team"] == "area"]


@pytest.mark.parametrize("seed", [4, 6])
def test_a_team_formed_anew_for_a_task_does_not_do_its_done_parts_again(seed: int) -> None:
    """A team with no live member left is auctioned again by the level above; the team formed anew used to
    decompose the task from scratch and sweep its done parts again (a sweep under a fault every 10 s formed
    its whole tree anew three times and timed out). The parent knows from the lost team's state which parts
    were done: the new team starts with them done and calls for the rest only."""
    # the roster's voters are the robots at the far end of the line: the team is most of the society, and a
    # society that lost most of its voters for good elects nobody (and must not)
    net = society(9, seed=seed, voters=("r09", "r08", "r07", "r06", "r05"))
    net.submit(AREA)
    leaves = [f"area.{i}" for i in range(1, 5)]
    assert net.run_until(lambda: any(net.task_state(t) == "done" for t in leaves), 120.0)
    net.run_for(1.5)  # the team's state, naming what is done, reaches the society's leader, and its book
    done = {t for t in leaves if net.task_state(t) == "done"}
    net.run_for(1.5)  # (a part done just now reaches the book too)
    assert done == {t for t in leaves if net.task_state(t) == "done"}, "seed: a part was done meanwhile"
    assert done != set(leaves), "seed: every part was done before the crash"
    leader = team_leader_of(net, "area")
    team = {leader} | {e.robot for e in events(net, "confirmed") if e.data["task"] in leaves}
    assert len(team & set(net.roster)) < 3, "seed: the team holds most of the voters"
    for rid in sorted(team):  # (the society's leader too, if it did a part: its successor has the book)
        net.crash(rid)
    assert net.run_until(lambda: net.task_state("area") == "done", 300.0), net.task_state("area")
    first, again = events(net, "team_formed", team="area")
    assert first.data["done_before"] == [] and set(again.data["done_before"]) == done
    for t in leaves:  # what was done is never awarded again; the rest is
        assert len(events(net, "awarded", task=t)) == (1 if t in done else 2), t
    one_leader_per_team_term(net)


@pytest.mark.parametrize("seed", [1, 2])
def test_a_team_leader_orphaned_by_a_frozen_society_leader_follows_its_successor_and_keeps_its_team(seed) -> None:
    """The society's leader froze past its lease; its successor loaded the book and sent the holder of `area`
    its award again, at the moment of its election: the holder, not yet knowing it as leader, refused it.
    The holder's team state (the new leader is a member of the team) kept supervision from asking again, so
    the holder's grace ran out and it dissolved its whole team, to form it anew from scratch (the sweep bench,
    after a society leader paused). A team state now says that its leader waits for its parent, and the
    parent answers it with the award."""
    from hwrom.harness.sim import HarnessSimNet

    net = HarnessSimNet(seed=seed, lease_s=1.0)
    for i in range(1, 6):
        net.add_robot(f"r{i:02d}", (1.5 * i, 1.0))
    assert net.run_until(lambda: len(net.leaders()) == 1, 5.0)
    (boss,) = net.leaders()
    net.submit(AREA)
    assert net.run_until(lambda: net.task_state("area") == "confirmed", 20.0)
    holder = team_leader_of(net, "area")
    assert holder != boss, "seed: the society's leader leads the team itself"
    net.run_for(1.0)
    net.pause(boss)
    net.run_for(3.0)  # past its lease: its token goes, and the society elects a successor
    net.resume(boss)
    assert net.run_until(lambda: net.task_state("area") == "done", net.now + 200.0), net.task_state("area")
    (successor,) = {e.data["leader"] for e in events(net, "elected") if e.robot == holder and e.data["leader"] != boss}
    assert events(net, "followed", task="area", manager=successor)
    assert not [e for e in net.log if e.robot == holder and e.name in ("orphaned", "released", "team_dissolved")
                and "area" in (e.data.get("task"), e.data.get("team"))]
    assert len(events(net, "team_formed", team="area")) == 1


def test_a_team_formed_anew_awards_its_parts_above_the_terms_their_earlier_teams_reached() -> None:
    """A society's leader gave `area` anew after a partition; its new leader awarded `area.3` in team term 1,
    while the part's earlier team, cut off, still led in term 1: two leaders of one team and term (`hwrom
    chaos -s sweep --sim` with a partition added, seed 93). The award names how far each part's teams went,
    and the new team's awards start above (``fresh_team_term``), as for the task's own team."""
    from robot_agent.core.manager import fresh_team_term

    big = Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 32, "y1": 32, "max_area_alone": 64})
    net = society(12, seed=2)
    (boss,) = net.leaders()
    # the goal as a new society leader has it from its book: what the earlier tree did, how far its teams went
    net.robots[boss].core.managers["society"].add_goal(big, net.now, done_parts=frozenset({"area.2", "area.3.4"}),
                                                       part_terms={"area.3": 4, "area.3.1": 2})
    net._after(boss)
    assert net.run_until(lambda: all(events(net, "team_formed", team=t) for t in ("area.1", "area.3")), 30.0)
    (formed,) = events(net, "team_formed", team="area")
    assert formed.data["done_before"] == ["area.2"]
    (formed,) = events(net, "team_formed", team="area.3")
    assert formed.term == fresh_team_term(4) and formed.data["done_before"] == ["area.3.4"]
    (first,) = events(net, "team_formed", team="area.1")  # a part no earlier team led starts at 1
    assert first.term == 1


def test_a_successor_cancelled_as_a_stranger_by_a_parent_that_names_its_predecessor_hands_over_again() -> None:
    """A new society leader whose book names the lost team leader as the holder heard its successor's confirm
    as a stranger's and cancelled it: the successor dissolved its whole team while the predecessor stepped
    down for it, and the task was given anew (two trees: simulated sweep with a partition, seed 57). A cancel
    naming the predecessor as the holder makes the successor hand over to the canceller instead."""
    from schemas import Cancel

    far = Task(id="area", kind="sweep", params={"x0": 14, "y0": 0, "x1": 30, "y1": 16, "max_area_alone": 64})
    net = society(8, seed=1)
    (boss,) = net.leaders()
    net.submit(far)
    assert net.run_until(lambda: all(net.task_state(f"area.{i}") == "confirmed" for i in range(1, 5)), 20.0)
    leader = team_leader_of(net, "area")
    assert leader != boss, "seed: the society's leader leads the team itself"
    net.crash(leader)
    assert net.run_until(lambda: bool(events(net, "handed_over", task="area")), net.now + 5.0)
    (elected,) = events(net, "team_elected", team="area")
    assert elected.robot != boss, "seed: the society's leader is the successor"
    successor = net.robots[elected.robot].core
    cancel = Cancel(msg_id=f"{boss}:c1", sender=boss, term=successor.society.leader_term, team="society",
                    to=elected.robot, task_id="area", reason=f"award withdrawn: held by {leader}", holder=leader)
    successor.receive(cancel, net.now)
    net._after(elected.robot)
    (again,) = events(net, "handover_again", team="area")
    assert again.data == {"team": "area", "parent": boss, "previous": leader}
    assert net.run_until(lambda: net.task_state("area") == "done", net.now + 120.0), net.task_state("area")
    assert not events(net, "team_dissolved", team="area") and len(events(net, "team_formed", team="area")) == 1
    one_leader_per_team_term(net)
