"""Per-fault detect and recover times from synthetic histories."""

from __future__ import annotations

import pytest

from hwrom.harness.recovery import fault_metrics, summary
from hwrom.harness.report import history_report

from .histories import ev, fault, ordered, tick


def test_a_killed_team_leader_is_detected_then_recovered_when_its_team_and_task_are_taken_up():
    h = ordered(ev(0, "r01", "confirmed", 1, task="a", manager="r09"),
                ev(0, "r01", "team_formed", 1, team="a", goals=["a.1"], parent="r09"),
                fault(10, "kill", "r01"),
                ev(10.004, "r02", "member_down", 1, robot="r01"),
                ev(10.03, "r02", "team_elected", 2, team="a", leader="r02", previous="r01"),
                ev(10.05, "r09", "handed_over", 1, task="a", holder="r02", previous="r01"), *tick("r02", 12))
    (m,) = fault_metrics(h)
    assert m["roles"] == {"society_leader_terms": [], "teams": ["a"], "held": ["a"]}
    assert m["detect_s"] == pytest.approx(0.004, abs=1e-6)
    assert m["recover_s"] == pytest.approx(0.03, abs=1e-6)  # the team led again covers its task
    assert m["detected_by"]["name"] == "member_down"


def test_a_killed_society_leader_recovers_at_a_higher_terms_election():
    h = ordered(ev(0, "r01", "elected", 1, leader="r01"), fault(5, "kill", "r01"),
                ev(5.01, "r02", "leader_lost", 1, leader="r01"), ev(5.2, "r02", "elected", 2, leader="r02"),
                *tick("r02", 8))
    (m,) = fault_metrics(h)
    assert m["roles"]["society_leader_terms"] == [1]
    assert (m["detect_s"], m["recover_s"]) == (pytest.approx(0.01, abs=1e-6), pytest.approx(0.2, abs=1e-6))


def test_a_held_task_never_taken_up_is_not_recovered():
    h = ordered(ev(0, "r03", "confirmed", 1, task="a.1", manager="r09"), fault(2, "actuator", "r03", active=True),
                ev(2.04, "r03", "withdrew", 1, task="a.1", reason="actuator fault"), *tick("r09", 8))
    (m,) = fault_metrics(h)
    assert m["detect_s"] == pytest.approx(0.04, abs=1e-6)
    assert m["recover_s"] is None and m["recovered"] == {"task a.1": None}
    s = summary([m])["actuator"]
    assert s["not_recovered"] == 1 and s["detect_median_s"] == pytest.approx(0.04, abs=1e-6)


def test_ending_a_fault_is_not_a_fault_and_an_idle_target_recovers_when_noticed():
    h = ordered(fault(1, "pause", "r04"), ev(2, "r01", "member_down", 1, robot="r04"), fault(3, "resume", "r04"),
                fault(4, "radio", "r05", active=False), *tick("r01", 5))
    (m,) = fault_metrics(h)
    assert m["action"] == "pause" and m["recover_s"] == m["detect_s"] == pytest.approx(1.0, abs=1e-6)
    (m,) = fault_metrics(ordered(fault(1, "radio", "r05", active=True), *tick("r01", 5)))
    assert m["detect_s"] is None and m["recover_s"] == 0.0  # nobody noticed, but nothing was lost


def test_the_report_counts_violations_and_lists_faults():
    h = ordered(ev(0, "r01", "goal_accepted", 1, task="x", team="society"), fault(1, "kill", "r02"), *tick("r01", 3))
    r = history_report(h)
    assert r["ok"] is False and r["violations"]["no_task_lost"] == 1 and r["violations_total"] == 1
    assert len(r["faults"]) == 1 and r["faults"][0]["detect_s"] is None
    assert r["violation_details"][0]["witnesses"][0]["name"] == "goal_accepted"


def test_what_peers_see_while_the_run_shuts_down_is_not_detection():
    h = ordered(fault(1, "actuator", "r05", active=True), ev(50, "r01", "stopped", 1),
                ev(50.01, "r02", "member_down", 1, robot="r05"), ev(50.02, "r05", "stopped", 1))
    (m,) = fault_metrics(h)
    assert m["detect_s"] is None


def test_a_radio_cut_holder_finishing_its_own_task_is_no_recovery_until_its_manager_hears():
    h = ordered(ev(0, "r03", "confirmed", 1, task="a.1", manager="r09"), fault(2, "radio", "r03", active=True),
                ev(3, "r03", "done", 1, task="a.1"), fault(6, "radio", "r03", active=False),
                ev(6.2, "r09", "goal_done", 1, task="a.1", robot="r03"), *tick("r09", 8))
    (m,) = fault_metrics(h)
    assert m["recover_s"] == pytest.approx(4.2, abs=1e-6)


def test_a_members_suspicion_of_its_team_leader_is_detection():
    h = ordered(ev(0, "r01", "team_formed", 1, team="a", goals=["a.1"], parent="r09"), fault(1, "pause", "r01"),
                ev(1.4, "r02", "team_leader_lost", 1, team="a", leader="r01", why="silent"),
                ev(1.5, "r02", "team_elected", 2, team="a", leader="r02", previous="r01"), fault(3, "resume", "r01"),
                *tick("r02", 4))
    (m,) = fault_metrics(h)
    assert m["detect_s"] == pytest.approx(0.4, abs=1e-6) and m["recover_s"] == pytest.approx(0.5, abs=1e-6)


def test_a_partitioned_team_leader_whose_side_kept_its_team_kept_its_role_and_is_not_unrecovered():
    # the minority held r01 and its whole team: nobody needed to take team a up, and r01 still leads it after
    # the heal (before, this fault read "not recovered")
    h = ordered(ev(0, "r01", "confirmed", 1, task="a", manager="r09"),
                ev(0, "r01", "team_formed", 1, team="a", goals=["a.1"], parent="r09"),
                fault(2, "partition", "r01", active=True, value=1),
                ev(2.5, "r09", "suspected", 1, robot="r01"),
                fault(6, "partition", "r01", active=False), *tick("r01", 9))
    (m,) = fault_metrics(h)
    assert m["kept"] == ["team a"] and m["recovered"] == {}  # (its task goes with its team)
    assert m["recover_s"] == m["detect_s"] == pytest.approx(0.5, abs=1e-6)
    assert summary([m])["partition"]["not_recovered"] == 0


def test_a_role_taken_by_another_is_not_kept_and_one_lost_before_the_fault_ends_is_not_recovered():
    formed = (ev(0, "r01", "confirmed", 1, task="a", manager="r09"),
              ev(0, "r01", "team_formed", 1, team="a", goals=["a.1"], parent="r09"))
    h = ordered(*formed, fault(2, "partition", "r01", active=True, value=1),
                ev(4, "r02", "team_elected", 2, team="a", leader="r02", previous="r01"),
                ev(4.1, "r09", "handed_over", 1, task="a", holder="r02", previous="r01"),
                fault(6, "partition", "r01", active=False), *tick("r01", 9))
    (m,) = fault_metrics(h)
    assert m["kept"] == [] and m["recover_s"] == pytest.approx(2.0, abs=1e-6)
    # still cut off at the end of the run: its role is neither taken nor kept
    (m,) = fault_metrics(ordered(*formed, fault(2, "partition", "r01", active=True, value=1), *tick("r01", 9)))
    assert m["kept"] == [] and m["recover_s"] is None
    # it dropped its team while cut off and nobody took it up: not kept
    (m,) = fault_metrics(ordered(*formed, fault(2, "partition", "r01", active=True, value=1),
                                 ev(3, "r01", "team_dissolved", 1, team="a"), ev(3, "r01", "released", 1, task="a"),
                                 fault(6, "partition", "r01", active=False), *tick("r01", 9)))
    assert m["kept"] == [] and m["recover_s"] is None
