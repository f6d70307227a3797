"""What a client asks of the society leader beside a submit: a resubmission's rule, a cancel, the task list.

Sans-IO, as the rest of the core: these take the leader's :class:`~robot_agent.core.manager.Manager`
(its goals) and ``now``, and send through its port; they do no I/O of their own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from schemas import Cancel, Task, TaskCancel, TaskRejected

from .manager import FINAL, GoalState

if TYPE_CHECKING:
    from .manager import Manager

MAX_LISTED = 2048  #: tasks a leader lists at most (its book's own bound)
#: what names a task; not its reward, which its manager raises after rounds without a taker (so a client's
#: refresh of the task it submitted carries the reward it first gave)
_COMPARED = ("kind", "params")


def resubmit_differs(known: Task, new: Task) -> str | None:
    """Why a submit of ``new`` under a known id is refused: the fields it changes (None: the same task, a
    harmless resubmission)."""
    changed = [f for f in _COMPARED if f in Task.model_fields and getattr(known, f) != getattr(new, f)]
    if not changed:
        return None
    return f"task {new.id} exists with other {', '.join(changed)} (submit it under a new id)"


def cancel_task(m: "Manager", msg: TaskCancel, now: float) -> str | None:
    """Fail the goal ``msg`` names (its holder gets a :class:`Cancel`); returns why not, or None if done.

    A goal that is done or failed already, or that the leader does not have, is not cancelled.
    """
    goal = m.goals.get(msg.task_id)
    if goal is None:
        return f"no task {msg.task_id} in the society"
    if goal.state in FINAL:
        return f"task {msg.task_id} is {goal.state.value} already"
    reason = f"cancelled by {msg.sender}" + (f": {msg.reason}" if msg.reason else "")
    if goal.holder is not None and goal.state in (GoalState.AWARDED, GoalState.CONFIRMED):
        m.port.send(Cancel(**m._header(goal.holder), task_id=goal.task.id, reason=reason), "inbox", goal.holder)
    m._move(goal, GoalState.FAILED, now, reason)
    return None


def on_cancel_task(m: "Manager | None", msg: TaskCancel, term: int, now: float) -> None:
    """The society leader's answer to a client's cancel (``m``: its society manager; None: not the leader,
    so it stays silent, as for a submit): a :class:`TaskRejected` when the cancel cannot be done, else the
    goal's ``failed`` status on the status key."""
    if m is None:
        return
    why = cancel_task(m, msg, now)
    if why is not None:
        m.port.send(TaskRejected(msg_id=m.port.new_id(), sender=m.port.me, term=term, team=m.team, to=msg.sender,
                                 task_id=msg.task_id, reason=why), "inbox", msg.sender)


def task_rows(m: "Manager | None") -> list[dict]:
    """The society's tasks as its leader knows them (``hwrom task list``): id, kind, state, robot, price,
    reason. Empty when ``m`` is None (not the leader)."""
    if m is None:
        return []
    rows = []
    for goal in list(m.goals.values())[-MAX_LISTED:]:
        rows.append({"id": goal.task.id, "kind": goal.task.kind, "state": goal.state.value, "robot": goal.holder,
                     "price": goal.price, "reason": goal.reason})
    return rows
