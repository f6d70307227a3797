"""Supervision: a manager re-sends a silent holder its award; a holder that is heard but never answers (it let
the goal go, or holds the team's task from a newer term) loses the goal after SUPERVISE_ASKS asks."""

from __future__ import annotations

from robot_agent.core import manager as manager_mod
from robot_agent.simnet import SimNet
from schemas import Task

from .helpers import events, society


def held_by(net: SimNet, task_id: str) -> list[str]:
    return [rid for rid, r in net.robots.items() if r.alive and any(h.task.id == task_id for h in r.core.contractor.held)]


def test_a_holder_that_drops_the_managers_awards_as_stale_loses_the_goal_to_another() -> None:
    net = society(5, seed=1)
    (boss,) = net.leaders()
    far = Task(id="far", kind="visit", params={"x": 200.0, "y": 1.0})  # long enough to be supervised
    net.submit(far)
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 10.0)
    (holder,) = held_by(net, "far")
    assert holder != boss
    # the holder lets the goal go without a word and believes the society's team is in a newer term: it drops
    # every award of this manager as stale, as the members of a newer team did with a resumed leader's
    c = net.robots[holder].core.contractor
    c.held = [h for h in c.held if h.task.id != "far"]
    c.terms["society"] = net.robots[boss].core.society.leader_term + 1
    asked = net.robots[boss].core.stats["supervision"]
    s = net.robots[boss].core.managers["society"].norms.supervise_s
    assert net.run_until(lambda: bool(events(net, "holder_silent", task="far")), net.now + (manager_mod.SUPERVISE_ASKS + 2) * s)
    assert net.robots[boss].core.stats["supervision"] - asked == manager_mod.SUPERVISE_ASKS
    assert events(net, "holder_silent", task="far")[0].data["holder"] == holder
    assert net.run_until(lambda: net.task_state("far") == "done", net.now + 600.0)
    winner = [e.robot for e in events(net, "confirmed", task="far")][-1]
    assert winner != holder


def test_a_holder_that_answers_supervision_keeps_its_goal() -> None:
    net = society(4, seed=2)
    net.submit(Task(id="far", kind="visit", params={"x": 200.0, "y": 1.0}))
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 10.0)
    assert net.run_until(lambda: net.task_state("far") == "done", 600.0)
    (boss,) = net.leaders()
    assert net.robots[boss].core.stats["supervision"] > manager_mod.SUPERVISE_ASKS  # asked often, answered each time
    assert not events(net, "holder_silent")
    assert len(events(net, "awarded", task="far")) == 1
