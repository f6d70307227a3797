"""Each invariant on a synthetic history that violates it and on one that does not."""

from __future__ import annotations

import pytest

from hwrom.harness.check import (
    Limits,
    check,
    no_task_lost,
    one_leader_per_term,
    orphans_reawarded,
    single_holder,
    terms_monotonic,
)

from .histories import ev, fault, ordered, tick


# --- one leader per term -----------------------------------------------------------------------

def test_two_society_leaders_of_one_term_alive_together_are_a_violation():
    h = ordered(ev(0, "r01", "elected", 2, leader="r01"), ev(0.1, "r02", "elected", 2, leader="r02"),
                *tick("r03", 3))
    (v,) = one_leader_per_term(h)
    assert "society term 2" in v.message and {w["robot"] for w in v.witnesses} >= {"r01", "r02"}


def test_successive_leaders_in_rising_terms_are_fine():
    h = ordered(ev(0, "r01", "elected", 1, leader="r01"), ev(0, "r02", "elected", 1, leader="r01"),
                fault(1, "kill", "r01"), ev(1.2, "r02", "elected", 2, leader="r02"), *tick("r02", 3))
    assert one_leader_per_term(h) == []


def test_a_term_number_reused_after_its_leader_died_is_not_a_second_leader():
    h = ordered(ev(0, "r01", "elected", 1, leader="r01"), ev(0.5, "r01", "stopped", 1),
                ev(1, "r02", "elected", 1, leader="r02"))
    assert one_leader_per_term(h) == []


def test_two_team_leaders_of_one_team_term_are_a_violation():
    h = ordered(ev(0, "r02", "team_elected", 2, team="area.1", leader="r02", previous="r01"),
                ev(0.01, "r03", "team_elected", 2, team="area.1", leader="r03", previous="r01"), *tick("r04", 2))
    (v,) = one_leader_per_term(h)
    assert "team area.1 term 2" in v.message


def test_a_team_formed_again_after_its_leader_was_killed_is_fine():
    h = ordered(ev(0, "r01", "team_formed", 1, team="area.1", goals=["area.1.1"], parent="r09"),
                fault(1, "kill", "r01"),
                ev(1.1, "r02", "team_formed", 1, team="area.1", goals=["area.1.1"], parent="r09"), *tick("r02", 3))
    assert one_leader_per_term(h) == []


def test_a_team_leader_still_alive_when_a_second_forms_the_same_team_is_a_violation():
    # the double award of issue 8: both robots confirmed the team task and both formed the team
    h = ordered(ev(0, "r01", "team_formed", 1, team="area.1", goals=[], parent="r09"),
                ev(0.005, "r02", "team_formed", 1, team="area.1", goals=[], parent="r09"), *tick("r01", 2))
    assert len(one_leader_per_term(h)) == 1


# --- terms never go backwards ----------------------------------------------------------------------

def test_a_society_term_going_back_at_one_robot_is_a_violation():
    h = ordered(ev(0, "r02", "elected", 3, leader="r03"), ev(1, "r02", "elected", 2, leader="r01"))
    (v,) = terms_monotonic(h)
    assert "r02" in v.message and "from 3 to 2" in v.message


def test_rising_and_repeated_terms_are_fine_and_scopes_are_apart():
    h = ordered(ev(0, "r02", "elected", 1, leader="r01"), ev(1, "r02", "elected", 2, leader="r03"),
                ev(2, "r02", "team_formed", 1, team="t"),  # a team's term is its own scope
                ev(3, "r02", "team_elected", 2, team="t", leader="r02"), ev(4, "r02", "team_done", 2, team="t"),
                ev(5, "r02", "candidacy", 1))  # a candidacy is not an accepted term
    assert terms_monotonic(h) == []


def test_a_team_term_going_back_is_a_violation():
    h = ordered(ev(0, "r02", "team_elected", 3, team="t", leader="r02"), ev(1, "r02", "team_dissolved", 2, team="t"))
    assert len(terms_monotonic(h)) == 1


# --- one live holder ------------------------------------------------------------------------------

def test_two_live_holders_past_the_settling_time_are_a_violation():
    h = ordered(ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"),
                ev(0.005, "r02", "confirmed", 1, task="a.1", manager="r09"), *tick("r09", 5))
    (v,) = single_holder(h, Limits(settle_s=2.0))
    assert "task a.1" in v.message and "r01" in v.message and "r02" in v.message


def test_a_withdrawn_award_released_within_settling_is_fine():
    h = ordered(ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"),
                ev(0.005, "r02", "confirmed", 1, task="a.1", manager="r09"),
                ev(0.6, "r02", "released", 1, task="a.1", reason="cancelled: award withdrawn"), *tick("r09", 5))
    settled: list = []
    assert single_holder(h, Limits(settle_s=2.0), settled=settled) == []
    (s,) = settled  # not a violation, but shown: the task was awarded twice
    assert "a.1" in s.message and "settled" in s.message
    assert len(single_holder(h, Limits(settle_s=0.1))) == 1  # the bound is what decides
    assert check(h).settled and check(h).ok


def test_a_killed_holder_holds_nothing_so_its_successor_is_alone():
    h = ordered(ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"), fault(1, "kill", "r01"),
                ev(1.05, "r09", "orphaned", 1, task="a.1", holder="r01"),
                ev(1.1, "r02", "confirmed", 1, task="a.1", manager="r09"), *tick("r09", 6))
    assert single_holder(h) == []


def test_a_frozen_holder_holds_nothing_actively_until_it_runs_again():
    base = [ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"), fault(1, "pause", "r01"),
            ev(1.1, "r02", "confirmed", 1, task="a.1", manager="r09"), *tick("r09", 12)]
    resumed_and_released = base + [fault(8, "resume", "r01"), ev(8.01, "r01", "released", 1, task="a.1",
                                                                   reason="stale term")]
    assert single_holder(ordered(*resumed_and_released)) == []
    resumed_and_kept = base + [fault(8, "resume", "r01"), ev(8.01, "r01", "bid", 1)]
    (v,) = single_holder(ordered(*resumed_and_kept))
    assert "r01" in v.message  # it went on holding after it resumed: double execution


def test_two_holders_cut_off_from_each_other_are_judged_from_the_heal():
    """A holder on the other side of a partition (or with its radio cut) cannot learn that its goal went to
    another: the settling time runs from when the two can hear each other again."""
    base = [ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"),
            fault(1, "partition", "r01", active=True, value=None), fault(1, "partition", "r05", active=True),
            ev(4, "r02", "confirmed", 1, task="a.1", manager="r09"), *tick("r09", 20)]
    healed_and_released = base + [fault(9, "partition", "r01", active=False), fault(9, "partition", "r05",
                                                                                    active=False),
                                  ev(9.5, "r01", "released", 1, task="a.1", reason="held by r02")]
    assert single_holder(ordered(*healed_and_released)) == []
    healed_and_kept = base + [fault(9, "partition", "r01", active=False), ev(14, "r01", "done", 1, task="a.1")]
    (v,) = single_holder(ordered(*healed_and_kept))
    assert "from +9.000 s for 5.000 s" in v.message, v.message  # judged from the heal on
    same_side = [ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"),
                 fault(1, "partition", "r01", active=True), fault(1, "partition", "r02", active=True, value=1),
                 ev(4, "r02", "confirmed", 1, task="a.1", manager="r09"), ev(9, "r01", "done", 1, task="a.1"),
                 *tick("r09", 20)]
    (v,) = single_holder(ordered(*same_side))  # both in group 1: they hear each other, no excuse
    assert "for 5.000 s" in v.message
    radio = [ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"), fault(1, "radio", "r01", active=True),
             ev(4, "r02", "confirmed", 1, task="a.1", manager="r09"), fault(9, "radio", "r01", active=False),
             ev(9.5, "r01", "released", 1, task="a.1", reason="held by r02"), *tick("r09", 20)]
    assert single_holder(ordered(*radio)) == []


def test_an_old_run_robot_that_went_silent_after_member_down_is_taken_for_dead():
    h = ordered(ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"), ev(0.5, "r01", "bid", 1),
                ev(1.0, "r09", "member_down", 1, robot="r01"),
                ev(1.1, "r02", "confirmed", 1, task="a.1", manager="r09"), *tick("r09", 6))
    assert single_holder(h) == []


def test_a_restarted_robot_holds_nothing_of_its_previous_life():
    h = ordered(ev(0, "r01", "started"), ev(0.1, "r01", "confirmed", 1, task="a.1", manager="r09"),
                ev(1, "r01", "started"), ev(1.1, "r02", "confirmed", 1, task="a.1", manager="r09"),
                *tick("r01", 6, start=1.2))
    assert single_holder(h) == []


def test_a_hand_over_moves_the_holding():
    h = ordered(ev(0, "r01", "confirmed", 1, task="a.1", manager="r09"),
                ev(1, "r09", "handed_over", 1, task="a.1", holder="r02", previous="r01"), *tick("r01", 6))
    assert single_holder(h) == []


# --- no task lost ---------------------------------------------------------------------------------

def test_an_accepted_task_never_finished_is_lost():
    h = ordered(ev(0, "r01", "goal_accepted", 1, task="area", team="society"), *tick("r01", 3))
    (v,) = no_task_lost(h)
    assert "area" in v.message and "never done or failed" in v.message


def test_a_task_failed_without_a_reason_is_a_violation():
    h = ordered(ev(0, "r01", "goal_accepted", 1, task="area", team="society"),
                ev(2, "r01", "failed", 1, task="area", reason=""))
    (v,) = no_task_lost(h)
    assert "without a reason" in v.message


def test_done_tasks_and_failed_with_a_reason_are_not_lost():
    h = ordered(ev(0, "r01", "goal_accepted", 1, task="a", team="society"),
                ev(0, "r01", "goal_accepted", 1, task="b", team="society"),
                ev(1, "r01", "goal_done", 1, task="a", robot="r02"),
                ev(2, "r01", "failed", 1, task="b", reason="no bidder after 3 rounds"),
                ev(0, "r03", "goal_accepted", 1, task="a.1", team="a"))  # a team goal is not the society's
    assert no_task_lost(h) == []


def test_a_task_finished_by_a_new_leader_is_not_lost():
    h = ordered(ev(0, "r01", "goal_accepted", 1, task="a", team="society"), fault(1, "kill", "r01"),
                ev(1.3, "r02", "goal_accepted", 2, task="a", team="society"),
                ev(4, "r02", "goal_done", 2, task="a", robot="r03"))
    assert no_task_lost(h) == []


# --- orphans re-awarded -----------------------------------------------------------------------------

def test_an_orphan_never_taken_up_is_a_violation_and_one_near_the_end_is_pending():
    h = ordered(ev(0, "r09", "orphaned", 1, task="a.1", holder="r01"), *tick("r09", 10))
    vs, pending = orphans_reawarded(h, Limits(reaward_s=5))
    assert len(vs) == 1 and pending == 0 and "a.1" in vs[0].message
    vs, pending = orphans_reawarded(h, Limits(reaward_s=20))
    assert vs == [] and pending == 1


def test_an_orphan_re_awarded_in_time_is_fine_and_one_too_late_is_not():
    h = ordered(ev(0, "r09", "orphaned", 1, task="a.1", holder="r01"),
                ev(0.8, "r09", "awarded", 1, task="a.1", robot="r02"), *tick("r09", 10))
    assert orphans_reawarded(h, Limits(reaward_s=1))[0] == []
    assert len(orphans_reawarded(h, Limits(reaward_s=0.5))[0]) == 1


def test_an_orphan_of_a_team_that_runs_its_parts_in_sequence_waits_for_its_turn():
    """A serialised team's orphan is taken up when the part before it is done: judged at the end, not at
    ``reaward_s`` (no_task_lost judges the task)."""
    form = ev(0, "r05", "team_formed", 1, team="a", goals=["a.1", "a.2"], parent="r09")
    orphan = ev(1, "r02", "orphaned", 1, task="a.2", holder="r03")
    chain = ev(0.5, "r05", "serialised", 1, team="a", order=["a.1", "a.2"])
    late = ev(9, "r05", "awarded", 1, task="a.2", robot="r04")
    assert orphans_reawarded(ordered(form, chain, orphan, late, *tick("r09", 10)), Limits(reaward_s=5.0)) == ([], 0)
    assert orphans_reawarded(ordered(form, chain, orphan, *tick("r09", 10)), Limits(reaward_s=5.0)) == ([], 1)
    assert len(orphans_reawarded(ordered(form, orphan, late, *tick("r09", 10)), Limits(reaward_s=5.0))[0]) == 1


def test_an_orphan_made_moot_by_its_team_ending_or_re_forming_differently_is_fine():
    form = ev(0, "r05", "team_formed", 1, team="a", goals=["a.1", "a.2"], parent="r09")
    orphan = ev(1, "r02", "orphaned", 1, task="a.1", manager="r05")
    moot = [ev(2, "r09", "failed", 1, task="a", reason="replanned"),
            ev(2, "r06", "team_formed", 1, team="a", goals=["a.r1", "a.r2"], parent="r09"),
            ev(2, "r05", "team_dissolved", 1, team="a", reason="cancelled")]
    for m in moot:
        assert orphans_reawarded(ordered(form, orphan, m, *tick("r09", 10)))[0] == [], m["name"]
    # re-formed with the same goals: the orphan itself must be awarded again
    same = ev(2, "r06", "team_formed", 1, team="a", goals=["a.1", "a.2"], parent="r09")
    assert len(orphans_reawarded(ordered(form, orphan, same, *tick("r09", 10)), Limits(reaward_s=5.0))[0]) == 1


# --- all together ---------------------------------------------------------------------------------

def test_check_orders_violations_and_counts_each_invariant():
    h = ordered(ev(0, "r01", "goal_accepted", 1, task="x", team="society"),
                ev(1, "r01", "elected", 2, leader="r01"), ev(1, "r02", "elected", 2, leader="r02"),
                ev(2, "r02", "elected", 1, leader="r01"), *tick("r03", 10))
    res = check(h)
    assert not res.ok
    assert res.counts == {"one_leader_per_term": 1, "terms_monotonic": 1, "single_holder": 0,
                          "no_task_lost": 1, "orphans_reawarded": 0}
    assert [v.at for v in res.violations] == sorted(v.at for v in res.violations)


def test_an_empty_history_holds_every_invariant():
    assert check([]).ok


def test_limits_are_validated():
    with pytest.raises(ValueError):
        Limits(settle_s=-1)


def test_an_orphan_recorded_late_by_a_robot_whose_task_already_went_to_another_is_fine():
    # a frozen holder resumes and only then learns its manager was lost; its task is held elsewhere
    h = ordered(ev(0, "r04", "confirmed", 1, task="wp3", manager="r01"), fault(1, "pause", "r04"),
                ev(2.0, "r01", "orphaned", 1, task="wp3", holder="r04"),
                ev(2.5, "r01", "awarded", 1, task="wp3", robot="r02"),
                ev(2.6, "r02", "confirmed", 1, task="wp3", manager="r01"),
                fault(3, "resume", "r04"), ev(3.1, "r04", "orphaned", 1, task="wp3", manager="r01"), *tick("r01", 12))
    assert orphans_reawarded(h)[0] == []
    assert single_holder(h) == []


def test_a_frozen_team_leader_replaced_in_the_same_term_is_a_violation_only_if_it_leads_on_after_resuming():
    base = [ev(0, "r06", "team_formed", 1, team="crate", goals=["crate.0"], parent="r01"), fault(1, "pause", "r06"),
            ev(2.3, "r07", "team_formed", 1, team="crate", goals=["crate.0"], parent="r01"), fault(3, "resume", "r06"),
            *tick("r01", 6)]
    stepped_aside = ev(3.0, "r06", "team_dissolved", 1, team="crate", reason="manager r01 lost")
    assert one_leader_per_term(ordered(*base, stepped_aside)) == []
    learned_soon = ev(3.014, "r06", "team_dissolved", 1, team="crate", reason="manager r01 lost")
    settled: list = []
    assert one_leader_per_term(ordered(*base, learned_soon), settled=settled) == []
    assert len(settled) == 1 and "settled" in settled[0].message
    led_on = ev(6.0, "r06", "team_dissolved", 1, team="crate", reason="later")
    (v,) = one_leader_per_term(ordered(*base, led_on))
    assert "r06 and r07" in v.message or "r07 and r06" in v.message
    # neither frozen: however short, two leaders of one term are a violation
    h = ordered(ev(0, "r01", "team_formed", 1, team="t", goals=[]), ev(0.5, "r02", "team_formed", 1, team="t", goals=[]),
                ev(0.51, "r01", "team_dissolved", 1, team="t", reason="x"), *tick("r03", 3))
    assert len(one_leader_per_term(h)) == 1


def test_a_dissolved_team_releases_its_members_holdings():
    h = ordered(ev(0, "r06", "team_formed", 1, team="crate", goals=["crate.2"], parent="r01"),
                ev(0.1, "r04", "confirmed", 1, task="crate.2", manager="r06"),
                ev(3.0, "r06", "team_dissolved", 1, team="crate", reason="manager r01 lost"),
                ev(3.0, "r05", "confirmed", 1, task="crate.2", manager="r07"), *tick("r01", 10))
    assert single_holder(h) == []


def test_a_late_confirmation_of_a_dissolved_teams_award_is_no_holding():
    h = ordered(ev(0, "r06", "team_formed", 1, team="crate", goals=["crate.2"], parent="r01"),
                ev(3.0, "r06", "team_dissolved", 1, team="crate", reason="manager r01 lost"),
                ev(3.001, "r04", "confirmed", 1, task="crate.2", manager="r06"),
                ev(3.0, "r05", "confirmed", 1, task="crate.2", manager="r07"), *tick("r01", 10))
    assert single_holder(h) == []


def test_a_lost_task_names_the_pieces_still_held_when_the_run_ended():
    h = ordered(ev(0, "r01", "goal_accepted", 1, task="area", team="society"),
                ev(0.1, "r02", "confirmed", 1, task="area", manager="r01"),
                ev(0.2, "r02", "team_formed", 1, team="area", goals=["area.1", "area.2"], parent="r01"),
                ev(0.3, "r03", "confirmed", 1, task="area.1", manager="r02"),
                ev(0.3, "r04", "confirmed", 1, task="area.2", manager="r02"),
                ev(5, "r04", "done", 1, task="area.2"),
                ev(60, "r01", "stopped", 1), ev(60, "r02", "stopped", 1), ev(60, "r03", "stopped", 1))
    (v,) = no_task_lost(h)
    assert "area.1 by r03 since +0.3 s" in v.message and "area.2" not in v.message.split("end:")[1]
    assert {w["robot"] for w in v.witnesses} == {"r01", "r02", "r03"}
