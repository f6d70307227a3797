"""A client's cancel, a resubmission under a known id, and the leader's task list (robot_agent/core/clientops.py)."""

from __future__ import annotations

from robot_agent.core import clientops
from schemas import Task, TaskCancel

from .helpers import society

FAR = Task(id="far", kind="visit", params={"x": 40.0, "y": 1.0})


def _answers(net, task_id: str, kind: str) -> list:
    return [m for m in net.clients.get("client", []) if getattr(m, "task_id", None) == task_id and m.kind == kind]


def _leader(net):
    return net.robots[net.leaders()[0]].core


def test_a_cancel_fails_the_task_and_frees_its_robot():
    net = society(3)
    net.submit(FAR)
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 10.0)
    holder = _leader(net).managers["society"].goals["far"].holder
    assert any(h.task.id == "far" for h in net.robots[holder].core.contractor.held)
    net.inject(TaskCancel(msg_id="c:1", sender="client", task_id="far", reason="changed my mind"), sender="client")
    assert net.run_until(lambda: net.task_state("far") == "failed", 5.0)
    goal = _leader(net).managers["society"].goals["far"]
    assert goal.reason == "cancelled by client: changed my mind"
    assert net.run_until(lambda: not any(h.task.id == "far" for h in net.robots[holder].core.contractor.held), 5.0)
    assert not _answers(net, "far", "rejected")


def test_a_cancel_of_an_unknown_or_finished_task_is_refused():
    net = society(3)
    net.clients.setdefault("client", [])
    net.inject(TaskCancel(msg_id="c:1", sender="client", task_id="nope"), sender="client")
    assert net.run_until(lambda: bool(_answers(net, "nope", "rejected")), 5.0)
    assert _answers(net, "nope", "rejected")[0].reason == "no task nope in the society"
    net.submit(FAR)
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 10.0)
    net.inject(TaskCancel(msg_id="c:2", sender="client", task_id="far"), sender="client")
    assert net.run_until(lambda: net.task_state("far") == "failed", 5.0)
    net.inject(TaskCancel(msg_id="c:3", sender="client", task_id="far"), sender="client")
    assert net.run_until(lambda: bool(_answers(net, "far", "rejected")), 5.0)
    assert _answers(net, "far", "rejected")[0].reason == "task far is failed already"


def test_a_resubmission_with_other_params_is_refused_and_the_same_one_is_harmless():
    net = society(3)
    net.submit(FAR)
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 10.0)
    net.submit(FAR, tries=3)  # the same task again: accepted again, nothing else
    other = FAR.model_copy(update={"params": {"x": 2.0, "y": 1.0}})
    net.submit(other, client="other", tries=0)
    assert net.run_until(lambda: any(m.kind == "rejected" for m in net.clients.get("other", [])), 5.0)
    (why,) = [m.reason for m in net.clients["other"] if m.kind == "rejected"]
    assert why == "task far exists with other params (submit it under a new id)"
    assert not _answers(net, "far", "rejected")
    assert _leader(net).managers["society"].goals["far"].task == FAR


def test_the_leader_lists_the_societys_tasks():
    net = society(3)
    net.submit(FAR)
    assert net.run_until(lambda: net.task_state("far") == "confirmed", 10.0)
    leader = _leader(net)
    (row,) = clientops.task_rows(leader.managers["society"])
    assert row["id"] == "far" and row["kind"] == "visit" and row["state"] == "confirmed" and row["robot"]
    assert clientops.task_rows(None) == []


def test_resubmit_differs_names_the_fields_and_ignores_the_reward_its_manager_raised():
    assert clientops.resubmit_differs(FAR, FAR) is None
    raised = FAR.model_copy(update={"reward": 1.5})  # rounds without a taker raise it at the manager
    assert clientops.resubmit_differs(raised, FAR) is None
    assert clientops.resubmit_differs(FAR, FAR.model_copy(update={"params": {"x": 1.0}, "kind": "sweep"})) == \
        "task far exists with other kind, params (submit it under a new id)"
