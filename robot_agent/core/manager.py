"""The manager role of contract net, for one team: announce, select, award, follow up.

One call for proposals offers every pending goal of the team at once; the
selection rule (least reward) is applied jointly: the assignment of bidders to
goals with the least total price, each bidder winning at most one goal per
call (scipy's ``linear_sum_assignment`` over the bid matrix, imported on first use).

States of a goal (all legal transitions are in ``_TRANSITIONS``)::

    pending -> announced -> awarded -> confirmed -> done
       ^           |           |           |
       +-----------+-----------+-----------+  (no taker, declined, withdrew, holder lost)
    any non-final -> failed (rounds exhausted, deadline passed)
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass, field

import lap
import numpy as np

from schemas import (
    Award,
    CallForProposals,
    Cancel,
    Confirm,
    Decline,
    Done,
    Failure,
    Norms,
    Propose,
    Refuse,
    Reject,
    Relation,
    Task,
    TaskStatus,
    Withdraw,
)

from .port import Port

log = logging.getLogger("hwrom.core.manager")


class GoalState(enum.Enum):
    PENDING = "pending"
    ANNOUNCED = "announced"
    AWARDED = "awarded"
    CONFIRMED = "confirmed"
    DONE = "done"
    FAILED = "failed"


S = GoalState
_TRANSITIONS: dict[GoalState, set[GoalState]] = {
    S.PENDING: {S.ANNOUNCED, S.CONFIRMED, S.FAILED},  # -> confirmed: adopted from its finder
    S.ANNOUNCED: {S.AWARDED, S.PENDING, S.FAILED},
    S.AWARDED: {S.CONFIRMED, S.AWARDED, S.PENDING, S.FAILED},
    S.CONFIRMED: {S.DONE, S.PENDING, S.FAILED},
    S.DONE: set(),
    S.FAILED: set(),
}
FINAL = {S.DONE, S.FAILED}


class ProtocolError(RuntimeError):
    """A transition the state table does not allow: a bug in this process, not the peer's fault."""


@dataclass
class Goal:
    """One goal (task) this manager is responsible for."""

    task: Task
    accepted_at: float
    deadline_at: float | None
    state: GoalState = GoalState.PENDING
    holder: str | None = None
    price: float | None = None
    rounds: int = 0  #: failed bid rounds so far
    auction_id: str | None = None
    award_until: float | None = None
    declined: set[str] = field(default_factory=set)
    offers: list[tuple[float, str]] = field(default_factory=list)  #: (price, robot) of its last call
    reason: str = ""
    confirmed_at: float | None = None
    last_heard: float = 0.0  #: when the holder last confirmed; supervision re-asks after norms.supervise_s
    finished_at: float | None = None
    result: dict = field(default_factory=dict)


@dataclass
class Auction:
    id: str
    items: tuple[str, ...]
    bidders: set[str]
    deadline: float
    opened: float
    answered: set[str] = field(default_factory=set)
    bids: dict[str, dict[str, float]] = field(default_factory=dict)
    refusals: dict[str, str] = field(default_factory=dict)
    offers: dict[str, list[tuple[float, str]]] = field(default_factory=dict)  #: after close


_NO_BID = 1e12
COMMITTED_ELSEWHERE = "committed elsewhere"  #: a contractor's decline after winning another call


def _least_total(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the assignment with the least total cost (each row and column at most once).

    ``cost`` is robots x goals, with ``_NO_BID`` where a robot did not bid. As
    with an exact solver over the raw matrix, the answer first takes as many real
    bids as possible, then the least total of them; pairs on ``_NO_BID`` may be
    returned and are the caller's to skip.

    LAPJV (the ``lap`` C extension, imported with this module so that a robot
    pays for it before it joins, never inside a close). LAPJV loses precision
    beside 1e12 entries (it then misses the optimum), so a no-bid entry is given
    the finite price ``(2 * largest |bid| + 1) * (min(robots, goals) + 1)``: more
    than any two sets of real bids can differ by, which keeps the order above.
    """
    if cost.shape[1] == 1:  # one goal: the cheapest bid
        return np.array([int(np.argmin(cost[:, 0]))]), np.array([0])
    real = cost < _NO_BID
    if not real.any():
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    big = (2.0 * float(np.abs(cost[real]).max()) + 1.0) * (min(cost.shape) + 1)
    _, x, _ = lap.lapjv(np.where(real, cost, big), extend_cost=True)
    rows = np.flatnonzero((x >= 0) & (x < cost.shape[1]))
    return rows, x[rows].astype(np.intp)


class Manager:
    """Allocates the goals of one team by contract net.

    Args:
        port: the robot's outbox.
        team: scope of ``term``; ``"society"`` for the society leader.
        term: the manager's term; replies from other terms are stale.
        norms: norms in force in this team.
        relations: cooperation relations between this team's goals (sent with awards).
    """

    def __init__(self, port: Port, team: str, term: int, norms: Norms,
                 relations: tuple[Relation, ...] = ()) -> None:
        self.port = port
        self.team = team
        self.term = term
        self.first_term = term  #: replies from any term since we took this team are ours
        self.norms = norms
        self.relations = relations
        self.goals: dict[str, Goal] = {}
        self.active: dict[str, Goal] = {}  #: the goals not yet done or failed (what timers and calls look at)
        self.members: set[str] = set()  #: robots that may bid (self included)
        self.auction: Auction | None = None
        self.retry_at: float | None = None
        self.income: dict[str, float] = {}  #: EU paid out per robot

    # --- helpers -------------------------------------------------------------------
    def _move(self, goal: Goal, new: GoalState, now: float, reason: str = "") -> None:
        if new not in _TRANSITIONS[goal.state]:
            raise ProtocolError(f"goal {goal.task.id}: {goal.state.value} -> {new.value} not allowed")
        log.debug("%s goal %s %s -> %s %s", self.port.me, goal.task.id, goal.state.value, new.value, reason)
        goal.state = new
        if reason:
            goal.reason = reason
        if new in (S.PENDING, S.FAILED):
            goal.holder, goal.price, goal.award_until = None, None, None
        if new in FINAL:
            goal.finished_at = now
            self.active.pop(goal.task.id, None)
        if new is not S.ANNOUNCED:
            self._status(goal, reason)

    def _status(self, goal: Goal, reason: str = "") -> None:
        self.port.send(
            TaskStatus(msg_id=self.port.new_id(), sender=self.port.me, term=self.term, team=self.team,
                       task_id=goal.task.id, state=goal.state.value, task_kind=goal.task.kind,
                       robot=goal.holder, price=goal.price, reason=reason),
            "status",
        )

    def _header(self, to: str) -> dict:
        return dict(msg_id=self.port.new_id(), sender=self.port.me, term=self.term, team=self.team, to=to)

    def _current(self, msg: Propose | Refuse | Confirm | Decline | Done | Failure | Withdraw) -> bool:
        if msg.team != self.team or not self.first_term <= msg.term <= self.term:
            self.port.drop("stale", msg)
            return False
        return True

    def busy_members(self) -> set[str]:
        return {g.holder for g in self.active.values() if g.holder and g.state in (S.AWARDED, S.CONFIRMED)}

    @property
    def all_final(self) -> bool:
        return not self.active

    # --- inputs ----------------------------------------------------------------------
    def add_goal(self, task: Task, now: float, announce: bool = True) -> bool:
        """Take responsibility for ``task``; False if it was already known (idempotent)."""
        if task.id in self.goals:
            return False
        deadline = now + task.deadline_s if task.deadline_s is not None else None
        goal = Goal(task=task, accepted_at=now, deadline_at=deadline)
        self.goals[task.id] = goal
        self.active[task.id] = goal
        self._status(goal)
        self.port.record("goal_accepted", self.term, task=task.id, team=self.team)
        if announce:
            self._maybe_announce(now)
        return True

    def cancel_all(self, reason: str, now: float) -> None:
        """The team is dissolved: release every holder and fail what is unfinished."""
        for goal in list(self.active.values()):
            if goal.holder is not None and goal.state in (S.AWARDED, S.CONFIRMED):
                self.port.send(Cancel(**self._header(goal.holder), task_id=goal.task.id, reason=reason),
                               "inbox", goal.holder)
            if goal.state not in FINAL:
                self._move(goal, S.FAILED, now, reason)
        self.auction = None

    def adopt(self, task: Task, holder: str, now: float) -> None:
        """A goal a robot found and organises itself (the first finder's rule): held without a call.

        A claim from a lower robot id for the same goal takes it over.
        """
        goal = self.goals.get(task.id)
        if goal is None:
            self.add_goal(task, now, announce=False)
            goal = self.goals[task.id]
        elif goal.state in FINAL or (goal.holder is not None and goal.holder <= holder):
            return
        elif goal.state is not S.PENDING:
            self._move(goal, S.PENDING, now, f"claimed by {holder}")
        goal.holder, goal.price = holder, 0.0
        goal.auction_id = f"claim:{task.id}"
        goal.confirmed_at = goal.last_heard = now
        self._move(goal, S.CONFIRMED, now, f"found and organised by {holder}")
        self.port.record("adopted", self.term, task=task.id, holder=holder)

    def resend_status(self, task_id: str) -> None:
        """A client asked again: tell it where the goal stands."""
        goal = self.goals.get(task_id)
        if goal is not None:
            self._status(goal, goal.reason)

    def member_up(self, robot: str, now: float) -> None:
        if robot not in self.members:
            self.members.add(robot)
            self._maybe_announce(now)

    def member_down(self, robot: str, now: float) -> None:
        self.members.discard(robot)
        a = self.auction
        if a is not None and robot in a.bidders:
            a.bidders.discard(robot)
            self._maybe_close(now)
        for goal in list(self.active.values()):
            if goal.holder == robot and goal.state in (S.AWARDED, S.CONFIRMED):
                self.port.record("orphaned", self.term, task=goal.task.id, holder=robot)
                self._move(goal, S.PENDING, now, f"holder {robot} lost")
        self._maybe_announce(now)

    def on_message(self, msg, now: float) -> None:
        handler = getattr(self, f"_on_{msg.kind}", None)
        if handler is None or not self._current(msg):
            return
        handler(msg, now)

    # --- auction ---------------------------------------------------------------------
    def _maybe_announce(self, now: float) -> None:
        if self.auction is not None or (self.retry_at is not None and now < self.retry_at):
            return
        pending = [g for g in self.active.values() if g.state is S.PENDING and self._ready(g)]
        if not pending:
            return
        bidders = self.members if self.norms.bid_while_busy else self.members - self.busy_members()
        if not bidders:
            return  # everyone is busy or nobody is here: a freed or new robot triggers the next call
        pending.sort(key=lambda g: (-self._priority(g), g.accepted_at))
        items = tuple(g.task for g in pending[:256])
        auction = Auction(
            id=self.port.new_id(), items=tuple(t.id for t in items), bidders=set(bidders),
            deadline=now + self.norms.cfp_timeout_s, opened=now,
        )
        self.auction = auction
        for g in pending[:256]:
            g.auction_id = auction.id
            self._move(g, S.ANNOUNCED, now)
        rnd = 1 + max(g.rounds for g in pending[:256])
        self.port.send(CallForProposals(
            msg_id=self.port.new_id(), sender=self.port.me, term=self.term, team=self.team,
            auction_id=auction.id, items=items, deadline_s=self.norms.cfp_timeout_s, round=rnd,
            bidders=tuple(sorted(bidders)), bid_while_busy=self.norms.bid_while_busy,
        ))
        self.port.record("cfp", self.term, auction=auction.id, items=list(auction.items), bidders=len(bidders))

    # --- relations C -------------------------------------------------------------------
    def _ready(self, goal: Goal) -> bool:
        """May ``goal`` be announced now? A sequence successor waits for its predecessor to be
        done; two goals sharing a resource are never out at the same time."""
        active = (S.ANNOUNCED, S.AWARDED, S.CONFIRMED)
        for rel in self.relations:
            if rel.kind == "sequence" and rel.b == goal.task.id:
                pred = self.goals.get(rel.a)
                if pred is not None and pred.state is not S.DONE:
                    return False
            elif rel.kind == "resource" and goal.task.id in (rel.a, rel.b):
                other = self.goals.get(rel.b if rel.a == goal.task.id else rel.a)
                if other is not None and other.state in active:
                    return False
        return True

    def _priority(self, goal: Goal) -> int:
        """How many goals this one has priority over: announced first when calls are cut short."""
        return sum(1 for rel in self.relations if rel.kind == "priority" and rel.a == goal.task.id)

    def _parallel_siblings(self, task_id: str) -> set[str]:
        return {rel.b if rel.a == task_id else rel.a for rel in self.relations
                if rel.kind == "parallel" and task_id in (rel.a, rel.b)}

    def _forbidden(self, robot: str, task_id: str) -> bool:
        """Structure norm: a robot holding a goal never also takes one parallel to it."""
        if not self.norms.parallel_distinct_robots:
            return False
        sibs = self._parallel_siblings(task_id)
        return any(g.holder == robot and g.state in (S.AWARDED, S.CONFIRMED, S.DONE)
                   for g in (self.goals.get(gid) for gid in sibs) if g is not None)

    def _answer(self, robot: str, auction_id: str, now: float):
        a = self.auction
        if a is None or a.id != auction_id or robot not in a.bidders:
            return None
        if robot in a.answered:
            return None
        a.answered.add(robot)
        return a

    def _on_propose(self, msg: Propose, now: float) -> None:
        a = self._answer(msg.sender, msg.auction_id, now)
        if a is None:
            self.port.drop("late", msg)
            return
        a.bids[msg.sender] = {b.task_id: b.price for b in msg.bids if b.task_id in a.items}
        self._maybe_close(now)

    def _on_refuse(self, msg: Refuse, now: float) -> None:
        a = self._answer(msg.sender, msg.auction_id, now)
        if a is None:
            self.port.drop("late", msg)
            return
        a.refusals[msg.sender] = msg.reason
        self._maybe_close(now)

    def _maybe_close(self, now: float) -> None:
        a = self.auction
        if a is None:
            return
        if a.answered >= a.bidders or now >= a.deadline:
            self._close(a, now)

    def _close(self, a: Auction, now: float) -> None:
        self.auction = None
        robots = sorted(a.bids)
        items = [i for i in a.items if self.goals[i].state is S.ANNOUNCED]
        for item in items:
            a.offers[item] = sorted((a.bids[r][item], r) for r in robots if item in a.bids[r])
            self.goals[item].offers = a.offers[item]
            self.goals[item].declined.clear()
        winners: dict[str, tuple[str, float]] = {}
        if robots and items:
            cost = np.full((len(robots), len(items)), _NO_BID)
            for ri, r in enumerate(robots):
                for ii, item in enumerate(items):
                    if item in a.bids[r] and not self._forbidden(r, item):
                        cost[ri, ii] = a.bids[r][item]
            rows, cols = _least_total(cost)
            for ri, ii in zip(rows, cols):
                if cost[ri, ii] < _NO_BID:
                    winners[items[ii]] = (robots[ri], float(cost[ri, ii]))
        self.port.record("auction_closed", self.term, auction=a.id, bids=len(a.bids), refusals=len(a.refusals),
                         missing=len(a.bidders - a.answered), ms=round((now - a.opened) * 1e3, 3))
        for item in items:
            goal = self.goals[item]
            if item in winners:
                robot, price = winners[item]
                self._award(goal, robot, price, now)
            else:
                self._no_taker(goal, a, now)
        if not winners:
            self.retry_at = now + self.norms.cfp_timeout_s  # back off: nobody free took anything
        losers = set(a.bids) - {w for w, _ in winners.values()}
        if losers:
            self.port.send(Reject(msg_id=self.port.new_id(), sender=self.port.me, term=self.term, team=self.team,
                                  auction_id=a.id, awarded=tuple(sorted(w for w, _ in winners.values()))))
        self._maybe_announce(now)

    def _no_taker(self, goal: Goal, a: Auction, now: float) -> None:
        """No bid for this goal: a failed round if someone free could have taken it (step 9)."""
        free_refused = any(r != "busy" for r in a.refusals.values())
        had_bids = bool(a.offers.get(goal.task.id))
        if had_bids or not free_refused:
            self._move(goal, S.PENDING, now, "waiting for a free robot")
            return
        goal.rounds += 1
        reasons = sorted({r for r in a.refusals.values() if r != "busy"})
        if goal.rounds >= self.norms.max_rounds:
            self._move(goal, S.FAILED, now, f"no robot would take it after {goal.rounds} rounds: {'; '.join(reasons)}")
            self.port.record("failed", self.term, task=goal.task.id, reason=goal.reason)
            return
        # adjust the income offered and try again (the paper's step 9)
        goal.task = goal.task.model_copy(update={"reward": round(goal.task.reward * self.norms.reward_raise, 6)})
        self._move(goal, S.PENDING, now, f"round {goal.rounds} found no taker")
        self.port.record("adjusted", self.term, task=goal.task.id, reward=goal.task.reward, round=goal.rounds)
        self.retry_at = now + self.norms.cfp_timeout_s

    def _award(self, goal: Goal, robot: str, price: float, now: float) -> None:
        goal.holder, goal.price = robot, price
        goal.award_until = now + self.norms.award_timeout_s
        self._move(goal, S.AWARDED, now)
        self._send_award(goal)
        self.port.record("awarded", self.term, task=goal.task.id, robot=robot, price=price)

    def _send_award(self, goal: Goal) -> None:
        assert goal.holder is not None and goal.price is not None
        self.port.send(Award(**self._header(goal.holder), auction_id=goal.auction_id or "", task=goal.task,
                             price=goal.price, norms=self.norms, relations=self.relations), "inbox", goal.holder)

    def _next_best(self, goal: Goal, now: float, why: str) -> None:
        """Award ``goal`` to the next cheapest bidder that is free, else back to pending."""
        busy = self.busy_members()
        for price, robot in goal.offers:
            if (robot not in goal.declined and robot not in busy and robot in self.members
                    and not self._forbidden(robot, goal.task.id)):
                self._award(goal, robot, price, now)
                return
        self._move(goal, S.PENDING, now, why)
        self._maybe_announce(now)

    def _on_confirm(self, msg: Confirm, now: float) -> None:
        goal = self.goals.get(msg.task_id)
        if goal is None or goal.holder != msg.sender or goal.state is not S.AWARDED:
            if goal is not None and goal.state is S.CONFIRMED and goal.holder == msg.sender:
                goal.last_heard = now  # the holder answered supervision: still on it
            else:
                # confirmed too late: the goal went elsewhere, so release that robot
                self.port.drop("late", msg)
                if goal is None or goal.holder != msg.sender:
                    self.port.send(Cancel(**self._header(msg.sender), task_id=msg.task_id,
                                          reason="award withdrawn"), "inbox", msg.sender)
            return
        goal.confirmed_at = goal.last_heard = now
        goal.award_until = None
        self._move(goal, S.CONFIRMED, now)

    def _on_decline(self, msg: Decline, now: float) -> None:
        goal = self.goals.get(msg.task_id)
        if goal is None or goal.holder != msg.sender or goal.state not in (S.AWARDED, S.CONFIRMED):
            self.port.drop("late", msg)
            return
        goal.declined.add(msg.sender)
        self.port.record("declined", self.term, task=goal.task.id, robot=msg.sender, reason=msg.reason)
        if msg.reason == COMMITTED_ELSEWHERE:
            # it won in another team's call at the same time: the other bids of our call are as stale,
            # so ask again rather than walk them (that walk cascades through committed robots)
            self._move(goal, S.PENDING, now, f"declined by {msg.sender}: {msg.reason}")
            self._maybe_announce(now)
            return
        self._next_best(goal, now, f"declined by {msg.sender}: {msg.reason}")

    def _on_done(self, msg: Done, now: float) -> None:
        goal = self.goals.get(msg.task_id)
        if goal is None or goal.holder != msg.sender or goal.state not in (S.CONFIRMED, S.AWARDED):
            self.port.drop("late", msg)
            return
        if goal.state is S.AWARDED:  # the confirm was lost; the done implies it
            self._move(goal, S.CONFIRMED, now)
        goal.result = dict(msg.result)
        self.income[msg.sender] = self.income.get(msg.sender, 0.0) + (goal.price or 0.0)
        self._move(goal, S.DONE, now)
        self.port.record("goal_done", self.term, task=goal.task.id, robot=msg.sender)
        self._maybe_announce(now)

    def _on_failure(self, msg: Failure, now: float) -> None:
        self._lost_holder(msg.task_id, msg.sender, f"failed at {msg.sender}: {msg.reason}", now, counts=True, msg=msg)

    def _on_withdraw(self, msg: Withdraw, now: float) -> None:
        self._lost_holder(msg.task_id, msg.sender, f"{msg.sender} withdrew: {msg.reason}", now, counts=False, msg=msg)

    def _lost_holder(self, task_id: str, robot: str, why: str, now: float, counts: bool, msg) -> None:
        goal = self.goals.get(task_id)
        if goal is None or goal.holder != robot or goal.state not in (S.CONFIRMED, S.AWARDED):
            self.port.drop("late", msg)
            return
        goal.declined.add(robot)
        if counts:
            goal.rounds += 1
            if goal.rounds >= self.norms.max_rounds:
                self._move(goal, S.FAILED, now, why)
                return
        self._move(goal, S.PENDING, now, why)
        self._maybe_announce(now)

    # --- time --------------------------------------------------------------------------
    def handle_timer(self, now: float) -> None:
        a = self.auction
        if a is not None and now >= a.deadline:
            self._close(a, now)
        for goal in list(self.active.values()):
            if goal.state is S.AWARDED and goal.award_until is not None and now >= goal.award_until:
                if goal.holder:
                    goal.declined.add(goal.holder)
                self._next_best(goal, now, f"award to {goal.holder} not confirmed in time")
            if goal.state is S.CONFIRMED and now >= goal.last_heard + self.norms.supervise_s:
                goal.last_heard = now
                self._send_award(goal)  # idempotent: the holder confirms again, or re-sends its report
                self.port.stats["supervision"] += 1
            if goal.state not in FINAL and goal.deadline_at is not None and now >= goal.deadline_at:
                if goal.holder is not None:
                    self.port.send(Cancel(**self._header(goal.holder), task_id=goal.task.id,
                                          reason="deadline passed"), "inbox", goal.holder)
                self._move(goal, S.FAILED, now, "deadline passed")
        if self.retry_at is not None and now >= self.retry_at:
            self.retry_at = None
        self._maybe_announce(now)

    def next_timer(self) -> float | None:
        times = [self.auction.deadline] if self.auction is not None else []
        if self.retry_at is not None:
            times.append(self.retry_at)
        for goal in self.active.values():
            if goal.state is S.AWARDED and goal.award_until is not None:
                times.append(goal.award_until)
            if goal.state is S.CONFIRMED:
                times.append(goal.last_heard + self.norms.supervise_s)
            if goal.state not in FINAL and goal.deadline_at is not None:
                times.append(goal.deadline_at)
        return min(times, default=None)
