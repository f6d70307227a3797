"""The manager role of contract net, for one team: announce, select, award, follow up.

One call for proposals offers every pending goal of the team at once; the
selection rule (least reward) is applied jointly: the assignment of bidders to
goals with the least total price, each bidder winning at most one goal per
call (``core/assign.py``: a shortest augmenting path solver in plain Python, over the bid matrix).

Who is called (``_callees``): not every live robot, but the robots that can
bid. From the robot's :class:`~robot_agent.core.directory.Directory` the
manager bounds from below what each free robot would bid for each goal, and
names the robots a least-total assignment of those bounds uses, the next
``MARGIN`` per goal, itself, and every robot it knows nothing of. When every
named robot has answered, the call is *certified*: the assignment over the
real bids and the bounds of the robots not asked must use no robot not asked;
if it does, the call is widened to those robots (same auction id), and the
last widening names every candidate left. A goal no free robot could take is
offered, in a widening, to the robots believed busy (the belief may be stale).
So a call's awards are the ones a call to every free robot would make, as far
as the bounds are true.

States of a goal (all legal transitions are in ``_TRANSITIONS``)::

    pending -> announced -> awarded -> confirmed -> done
       ^           |           |           |
       +-----------+-----------+-----------+  (no taker, declined, withdrew, holder lost)
    any non-final -> failed (rounds exhausted, deadline passed)
"""

from __future__ import annotations

import enum
import heapq
import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from schemas import (
    Award,
    GoalRecord,
    Handover,
    TeamState,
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
from schemas.messages import MAX_DONE_PARTS, MAX_TEAM_TERM

from .assign import NO_BID, least_total
from .directory import Directory
from .outbox import Outbox

log = logging.getLogger("hwrom.core.manager")


class GoalState(enum.Enum):
    PENDING = "pending"
    ANNOUNCED = "announced"
    AWARDED = "awarded"
    CONFIRMED = "confirmed"
    DONE = "done"
    FAILED = "failed"


_TRANSITIONS: dict[GoalState, set[GoalState]] = {
    GoalState.PENDING: {GoalState.ANNOUNCED, GoalState.CONFIRMED, GoalState.FAILED},  # -> confirmed: adopted from its finder
    GoalState.ANNOUNCED: {GoalState.AWARDED, GoalState.PENDING, GoalState.FAILED},
    GoalState.AWARDED: {GoalState.CONFIRMED, GoalState.AWARDED, GoalState.PENDING, GoalState.FAILED},
    GoalState.CONFIRMED: {GoalState.DONE, GoalState.PENDING, GoalState.FAILED},
    GoalState.DONE: set(),
    GoalState.FAILED: set(),
}
FINAL = {GoalState.DONE, GoalState.FAILED}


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
    award_gen: int | None = None  #: outbox generation of an award whose confirmation time is not armed yet
    declined: set[str] = field(default_factory=set)
    offers: list[tuple[float, str]] = field(default_factory=list)  #: (price, robot) of its last call
    regret: float = 0.0  #: s, what the team pays more without its holder (sent with the award)
    reason: str = ""
    confirmed_at: float | None = None
    last_heard: float = 0.0  #: when the holder last confirmed; supervision re-asks after norms.supervise_s
    asks: int = 0  #: supervision asks the holder left unanswered since ``asked_heard``
    asked_heard: float | None = None  #: ``last_heard`` when supervision first asked (another: it answered)
    finished_at: float | None = None
    result: dict = field(default_factory=dict)
    #: the holder's team (its TeamState's members): who may take the goal over if the holder is lost
    team: frozenset[str] = frozenset()
    team_term: int = 0  #: the highest term heard of a team formed for this goal (a new one starts above)
    term_cap: int | None = None  #: how far the bidders' word may raise ``team_term`` (set when first used)
    lost_holder: str | None = None  #: the holder lost last, at what price and under which award it held the goal
    lost_price: float | None = None
    lost_auction: str | None = None
    #: holders lost before ``lost_holder`` (frozen or cut off, they may come back still holding the goal)
    lost_before: set[str] = field(default_factory=set)
    handover_until: float | None = None  #: not announced before this: its team's successor may take it over
    understaffed_at: float | None = None  #: when a round last failed because no live robot may ever take it
    waiting_since: float | None = None  #: pending, with nobody holding it, since then
    #: nobody ever held it, nor any earlier team for it: its first call may go to its bidders' inboxes
    #: only (``Manager._send_call``), since no robot outside the call has a copy of it to give up
    fresh: bool = False
    #: parts of it done below, at any depth (its holders' teams said so): sent with its award, so that a
    #: team formed anew for it does not do them again
    done_parts: frozenset[str] = frozenset()
    #: the highest term heard of a team formed for each part below it (those teams' states said so): a team
    #: formed anew for a part starts above it, as ``team_term`` does for the goal's own team
    part_terms: dict[str, int] = field(default_factory=dict)


@dataclass
class Auction:
    id: str
    items: tuple[str, ...]
    bidders: set[str]
    deadline: float | None  #: None until armed: the call has not left yet (see ``Manager.arm``)
    opened: float
    gen: int = 0  #: outbox generation the call was made in
    answered: set[str] = field(default_factory=set)
    bids: dict[str, dict[str, float]] = field(default_factory=dict)
    refusals: dict[str, str] = field(default_factory=dict)
    offers: dict[str, list[tuple[float, str]]] = field(default_factory=dict)  #: after close
    #: free robots not named yet, and the bounds (s) on their bids (rows; columns as ``items``)
    candidates: list[str] = field(default_factory=list)
    bounds: list[list[float]] | None = None
    believed_busy: set[str] = field(default_factory=set)  #: members not named because we heard they hold work
    widenings: int = 0
    direct: bool = False  #: sent to the named bidders' inboxes, not broadcast (``Manager._send_call``)


COMMITTED_ELSEWHERE = "committed elsewhere"  #: a contractor's decline after winning another call
SUPERSEDED = "superseded"  #: a decline of a goal whose team a successor leads now (``Decline.successor``)
#: a refusal's reason prefix from a robot whose body cannot work now (``unavailable: actuator fault``)
UNAVAILABLE = "unavailable"
#: why a goal waits while the society's leader holds no lease (``Manager.may_give``)
NO_LEASE = "waiting for a majority to hear the leader"

#: s a goal whose holder led a team waits, after the holder is lost, for the team's successor to take it over
HANDOVER_S = 1.0
#: supervision asks a holder that is heard (not suspected) may leave unanswered before its goal is given to
#: another: it does not take this manager's awards any more (it let the goal go, or holds this team's task
#: from a newer term), so it would be asked for ever (a resumed leader gave slots back to robots that had let
#: them go: nobody captured that evader)
SUPERVISE_ASKS = 3
#: earlier lost holders a goal remembers (each is told to stop when it comes back)
MAX_LOST_BEFORE = 8
#: a team term more than this ahead of the highest one seen for the team is refused (terms move by
#: elections, one at a time; a forged huge term would otherwise make every later real call look stale)
MAX_TERM_AHEAD = 16
#: terms a lost team's successor election may take above the team's last term (``teams.MAX_TRIES``): a team
#: formed anew for the same task starts above them, so the two can never lead in one term (in the sweep bench
#: a parent's successor gave a part anew, in term k + 1, while the part's old team elected its successor in k + 1)
SUCCESSION_TERMS = 4
#: s after a goal's adoption in which a lower id's claim may still take it over (two finders at once)
CLAIM_SETTLE_S = 1.0
KEEP_FINAL_RECORDS = 64  #: finished goals a book keeps (so a new manager can answer for them)
#: call only the robots that can bid (``_callees``); off: every free member (``hwrom bench quality`` compares)
LOCAL_CALLS = True
#: a first call goes to the inboxes of the robots it names, not to every robot (``Manager._send_call``)
DIRECT_CALLS = True
#: s, the deferral of a team's first call per sibling team before it (ranked by id): 0, siblings call at once
#: and a robot awarded by two keeps the award with the greater regret (``hwrom bench quality`` compares both)
SIBLING_DEFER_S = 0.0
#: robots named per goal beyond the bounds' least-total assignment (a winner may have moved or be busy)
MARGIN = 1
#: a call is widened at most this many times; the last widening names every candidate left
MAX_WIDENINGS = 2
#: s, an award's regret when its team cannot staff its goals without the robot
MAX_REGRET_S = 1e9
#: calls with more goals or bidders than this price regret by the runner-up, not by solving again
EXACT_REGRET_UP_TO = (16, 64)


def fresh_team_term(known: int) -> int:
    """The first term of a team formed anew for a task whose teams reached term ``known`` (0: none yet), at
    most ``MAX_TEAM_TERM``: a term heard of can be forged as high as anything (a team state's, a part's), and
    an award beyond the bound could not be built, so its goal would never be given out again."""
    return min(known + 1 + SUCCESSION_TERMS, MAX_TEAM_TERM) if known > 0 else 1


def parts_below(task_id: str, ids) -> frozenset[str]:
    """Those of ``ids`` that name a part of ``task_id`` at any depth (a plan's ids start with its task's id
    and a dot: ``kinds.base.subtask_prefix``); at most ``MAX_DONE_PARTS`` of them."""
    prefix = f"{task_id}."
    return frozenset(sorted(i for i in ids if i.startswith(prefix))[:MAX_DONE_PARTS])


def terms_below(task_id: str, terms: dict[str, int]) -> dict[str, int]:
    """Those of ``terms`` (part id -> team term) about parts of ``task_id``, as :func:`parts_below` keeps ids."""
    return {k: terms[k] for k in parts_below(task_id, terms)}


def passing_refusal(reason: str) -> bool:
    """A refusal that says nothing of the task: its robot is busy or broken for now. Not a failed round."""
    return reason == "busy" or reason.startswith(f"{UNAVAILABLE}:")


class Manager:
    """Allocates the goals of one team by contract net.

    Args:
        port: the robot's outbox.
        team: scope of ``term``; ``"society"`` for the society leader.
        term: the manager's term; replies from other terms are stale.
        norms: norms in force in this team.
        relations: cooperation relations between this team's goals (sent with awards).
    """

    def __init__(self, port: Outbox, team: str, term: int, norms: Norms,
                 relations: tuple[Relation, ...] = (), directory: Directory | None = None) -> None:
        self.port = port
        self.directory = directory  #: what the robot knows of the others; None: every call names every member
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
        self.version = 0  #: grows with every change of a goal: the book is replicated when it moves
        #: grows when a holder's team changes (the society's book goes out again; a team's state waits for
        #: its next heartbeat, so that members joining a team below do not ripple states up the tree)
        self.teams_version = 0
        self.called = False  #: has this manager made a call yet (a sibling deferral applies to the first)
        #: may we give work at ``now`` (call, award)? The society's leader may only while it holds its lease
        #: (a majority heard it lately: ``Society.has_quorum``); what waits goes out when the lease is back
        self.may_give: Callable[[float], bool] | None = None

    # --- helpers -------------------------------------------------------------------
    def _move(self, goal: Goal, new: GoalState, now: float, reason: str = "") -> None:
        if new not in _TRANSITIONS[goal.state]:
            raise ProtocolError(f"goal {goal.task.id}: {goal.state.value} -> {new.value} not allowed")
        log.debug("%s goal %s %s -> %s %s", self.port.me, goal.task.id, goal.state.value, new.value, reason)
        self.version += 1
        goal.state = new
        if reason:
            goal.reason = reason
        if new in (GoalState.PENDING, GoalState.FAILED):
            goal.holder, goal.price, goal.award_until, goal.award_gen = None, None, None, None
        if new is GoalState.PENDING and goal.waiting_since is None:
            goal.waiting_since = now
        elif new in (GoalState.AWARDED, GoalState.CONFIRMED) or new in FINAL:
            goal.waiting_since = None
        if new in FINAL:
            goal.finished_at = now
            self.active.pop(goal.task.id, None)
        if new is not GoalState.ANNOUNCED:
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
        return {g.holder for g in self.active.values() if g.holder and g.state in (GoalState.AWARDED, GoalState.CONFIRMED)}

    @property
    def all_final(self) -> bool:
        return not self.active

    # --- deadlines that run from when a message left -------------------------------------
    def arm(self, now: float) -> None:
        """Start the clocks of calls and awards that have left since they were made.

        A call's closing time and an award's confirmation time run from when the
        message leaves, not from the ``now`` of the entry point that made it: the
        driver may block (an import, a slow disk) before it sends. Drivers drain the
        effects after every entry point, so the next entry point's ``now`` is after
        the send; it arms what was drained (outbox generation moved on).
        """
        gen = self.port.generation
        a = self.auction
        if a is not None and a.deadline is None and a.gen < gen:
            a.deadline = now + self.norms.cfp_timeout_s
            if a.widenings == 0:  # a widening re-arms the deadline; the call's time runs from the first
                a.opened = now
        for goal in self.active.values():
            if goal.award_gen is not None and goal.award_gen < gen:
                goal.award_gen = None
                if goal.state is GoalState.AWARDED:
                    goal.award_until = now + self.norms.award_timeout_s

    def waiting_since(self) -> float | None:
        """Since when the longest-waiting goal has been pending with nobody holding it (None: none waits)."""
        return min((g.waiting_since for g in self.active.values()
                    if g.state in (GoalState.PENDING, GoalState.ANNOUNCED) and g.waiting_since is not None),
                   default=None)

    def restart_staff_clock(self, now: float) -> None:
        """Every goal waiting for a robot waits from ``now`` (the team changed how it staffs them)."""
        for g in self.active.values():
            if g.waiting_since is not None:
                g.waiting_since = now

    @property
    def unarmed(self) -> bool:
        """A deadline waits for the next entry point to be armed (the driver should call soon)."""
        return (self.auction is not None and self.auction.deadline is None) or any(
            g.award_gen is not None for g in self.active.values())

    # --- inputs ----------------------------------------------------------------------
    def add_goal(self, task: Task, now: float, announce: bool = True, fresh: bool = False,
                 done_parts: frozenset[str] = frozenset(), part_terms: dict[str, int] | None = None) -> bool:
        """Take responsibility for ``task``; False if it was already known (idempotent). ``fresh``: no robot
        ever held it or a part of it (a new submission, the first team formed for a task); ``done_parts``:
        its parts an earlier team for it did; ``part_terms``: the terms teams for it and its parts reached."""
        if task.id in self.goals:
            return False
        deadline = now + task.deadline_s if task.deadline_s is not None else None
        goal = Goal(task=task, accepted_at=now, deadline_at=deadline, waiting_since=now, fresh=fresh,
                    done_parts=parts_below(task.id, done_parts), part_terms=terms_below(task.id, part_terms or {}),
                    team_term=(part_terms or {}).get(task.id, 0))
        self.goals[task.id] = goal
        self.active[task.id] = goal
        self.version += 1
        self._status(goal)
        self.port.record("goal_accepted", self.term, task=task.id, team=self.team)
        if announce:
            self._maybe_announce(now)
        return True

    def done_before(self, task: Task, now: float) -> None:
        """A goal of a team formed anew that an earlier team for the same task did: done, without a call."""
        if task.id in self.goals:
            return
        goal = Goal(task=task, accepted_at=now, deadline_at=None, state=GoalState.DONE, finished_at=now,
                    reason="done under an earlier team")
        self.goals[task.id] = goal
        self.version += 1
        self.port.record("goal_accepted", self.term, task=task.id, team=self.team)
        self._status(goal, goal.reason)
        self.port.record("goal_done", self.term, task=task.id, robot=None, earlier=True)

    def cancel_all(self, reason: str, now: float) -> None:
        """The team is dissolved: release every holder and fail what is unfinished."""
        for goal in list(self.active.values()):
            if goal.holder is not None and goal.state in (GoalState.AWARDED, GoalState.CONFIRMED):
                self.port.send(Cancel(**self._header(goal.holder), task_id=goal.task.id, reason=reason),
                               "inbox", goal.holder)
            if goal.state not in FINAL:
                self._move(goal, GoalState.FAILED, now, reason)
        self.auction = None

    def cancel_one(self, goal: Goal, reason: str, now: float) -> None:
        """Withdraw ``goal``'s award from its holder (the goal waits for a call again)."""
        if goal.holder is not None:
            self.port.send(Cancel(**self._header(goal.holder), task_id=goal.task.id, reason=reason), "inbox",
                           goal.holder)
        self._move(goal, GoalState.PENDING, now, reason)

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
        elif goal.holder is not None and (goal.team_term > 0 or now > (goal.confirmed_at or now) + CLAIM_SETTLE_S):
            # claims are settled: the holder leads a team for it (a successor, or the first finder), or has
            # held it longer than finders take to agree; a late or stale claim (a deposed leader's, resumed)
            # does not take the goal over, and its claimant lets go
            self.port.stats["dropped.claimed"] += 1
            self.port.send(Cancel(**self._header(holder), task_id=task.id, reason=f"held by {goal.holder}"),
                           "inbox", holder)
            return
        elif goal.state is not GoalState.PENDING:
            self._move(goal, GoalState.PENDING, now, f"claimed by {holder}")
        goal.handover_until = None
        goal.holder, goal.price = holder, task.reward  # never auctioned: the finder is paid the reward
        goal.auction_id = f"claim:{task.id}"
        goal.confirmed_at = goal.last_heard = now
        self._move(goal, GoalState.CONFIRMED, now, f"found and organised by {holder}")
        self.port.record("adopted", self.term, task=task.id, holder=holder)

    def resend_status(self, task_id: str) -> None:
        """A client asked again: tell it where the goal stands."""
        goal = self.goals.get(task_id)
        if goal is not None:
            self._status(goal, goal.reason)

    def member_up(self, robot: str, now: float) -> None:
        if robot not in self.members:
            self.members.add(robot)
            self._holder_back(robot, now)
            self._maybe_announce(now)

    def _holder_back(self, robot: str, now: float) -> None:
        """A holder we lost is back (a partition healed, a radio returned: it may have gone on working).
        A goal still pending is given back to it under its old award, so it carries on, or reports the done
        it kept for us; a goal held by another meanwhile is cancelled at the returning robot, so the two
        settle on one holder."""
        for goal in list(self.active.values()):
            if robot in goal.lost_before and goal.holder != robot:
                # lost before the last holder was: the goal is the last one's to get back, or another's
                goal.lost_before.discard(robot)
                self.port.send(Cancel(**self._header(robot), task_id=goal.task.id,
                                      reason=f"award withdrawn: held by {goal.holder or 'nobody yet'}"), "inbox", robot)
                continue
            if goal.lost_holder != robot:
                continue
            if not self._give_back(goal, robot, now) and goal.state in (GoalState.AWARDED, GoalState.CONFIRMED) \
                    and goal.holder != robot:
                self._cancel_lost(goal, robot)

    def _give_back(self, goal: Goal, robot: str, now: float) -> bool:
        """Give a goal that nobody holds now back to ``robot``, the holder we lost, under its old award."""
        if goal.lost_holder != robot or robot not in self.members or goal.state not in (GoalState.PENDING, GoalState.ANNOUNCED) \
                or goal.lost_price is None or goal.handover_until is not None or self._forbidden(robot, goal.task.id):
            return False
        if goal.state is GoalState.ANNOUNCED:  # called again meanwhile (another robot came back first)
            self._move(goal, GoalState.PENDING, now)  # the call's close skips it
        goal.auction_id = goal.lost_auction or goal.auction_id
        goal.holder, goal.price = robot, goal.lost_price
        self._move(goal, GoalState.CONFIRMED, now, f"holder {robot} back")
        goal.confirmed_at = goal.last_heard = now
        self.port.record("holder_back", self.term, task=goal.task.id, robot=robot)
        self._send_award(goal)  # it follows us (a repeated award), or re-sends the report it kept
        return True

    def _cancel_lost(self, goal: Goal, robot: str) -> None:
        self.port.send(Cancel(**self._header(robot), task_id=goal.task.id,
                              reason=f"award withdrawn: held by {goal.holder}"), "inbox", robot)
        goal.lost_holder = None

    def _suspected(self) -> set[str]:
        return self.directory.suspected if self.directory is not None else set()

    def suspect(self, robot: str, now: float) -> None:
        """``robot``'s heartbeats stopped (its token lingers): the call waits for it no longer, and it is not
        called or awarded until heard again (what it holds is supervised as before)."""
        if robot == self.port.me:
            return
        a = self.auction
        if a is not None and robot in a.bidders and robot not in a.answered:
            a.bidders.discard(robot)
            self._maybe_close(now)
        self._orphan_held(robot, now, suspected=True)
        self._maybe_announce(now)

    def member_down(self, robot: str, now: float) -> None:
        self.members.discard(robot)
        a = self.auction
        if a is not None and robot in a.bidders:
            a.bidders.discard(robot)
            self._maybe_close(now)
        self._orphan_held(robot, now)
        self._maybe_announce(now)

    def _ask_at(self, goal: Goal) -> float:
        """When supervision asks the holder of ``goal`` next: ``supervise_s`` after it was last heard, and
        again after each unanswered ask."""
        asks = goal.asks if goal.asked_heard == goal.last_heard else 0
        return goal.last_heard + self.norms.supervise_s * (1 + asks)

    def _supervise(self, goal: Goal, now: float) -> None:
        """The holder was silent for ``supervise_s``: send its award again (idempotent: it confirms again, or
        re-sends its report); after SUPERVISE_ASKS unanswered asks, give the goal to another."""
        if goal.asked_heard != goal.last_heard:  # heard since the last ask (or never asked)
            goal.asks, goal.asked_heard = 0, goal.last_heard
        if goal.asks < SUPERVISE_ASKS:
            goal.asks += 1
            self._send_award(goal)
            self.port.stats["supervision"] += 1
            return
        robot = goal.holder
        assert robot is not None
        self.port.stats["supervision.gave_up"] += 1
        self.port.record("holder_silent", self.term, task=goal.task.id, holder=robot, asks=goal.asks)
        goal.asks, goal.asked_heard = 0, None
        self.port.send(Cancel(**self._header(robot), task_id=goal.task.id,
                              reason=f"award withdrawn: {SUPERVISE_ASKS} supervision asks unanswered"), "inbox", robot)
        goal.declined.add(robot)
        self._move(goal, GoalState.PENDING, now, f"holder {robot} left {SUPERVISE_ASKS} supervision asks unanswered")
        self._maybe_announce(now)

    def _orphan_held(self, robot: str, now: float, suspected: bool = False) -> None:
        """What ``robot`` holds goes back to pending (its team, if it led one, may hand it over first). A
        suspected holder may be frozen, not dead: it is told to stop, so that on resuming it does not go on
        beside the next holder."""
        for goal in list(self.active.values()):
            if goal.holder == robot and goal.state in (GoalState.AWARDED, GoalState.CONFIRMED):
                self.port.record("orphaned", self.term, task=goal.task.id, holder=robot,
                                 **({"why": "suspected"} if suspected else {}))
                if suspected:
                    self.port.send(Cancel(**self._header(robot), task_id=goal.task.id,
                                          reason="holder suspected: its heartbeats stopped"), "inbox", robot)
                if goal.lost_holder not in (None, robot) and len(goal.lost_before) < MAX_LOST_BEFORE:
                    goal.lost_before.add(goal.lost_holder)
                goal.lost_before.discard(robot)
                goal.lost_holder, goal.lost_price, goal.lost_auction = robot, goal.price, goal.auction_id
                successors = goal.team & self.members - {robot}
                why = f"holder {robot} {'suspected' if suspected else 'lost'}"
                if goal.state is GoalState.CONFIRMED and successors:
                    goal.handover_until = now + HANDOVER_S
                    why += f"; its team ({', '.join(sorted(successors))}) elects a successor"
                self._move(goal, GoalState.PENDING, now, why)

    def on_message(self, msg, now: float) -> None:
        self.arm(now)
        handler = getattr(self, f"_on_{msg.kind}", None)
        if handler is None or not self._current(msg):
            return
        handler(msg, now)

    # --- auction ---------------------------------------------------------------------
    def _gives(self, now: float) -> bool:
        return self.may_give is None or self.may_give(now)

    def _maybe_announce(self, now: float) -> None:
        if not self._gives(now):
            return
        if not self.called and SIBLING_DEFER_S > 0.0 and self.directory is not None and self.retry_at is None:
            rank = self.directory.sibling_rank(self.team)
            if rank:  # a sibling team calls first: its awards and reject are heard before ours
                self.retry_at = now + rank * SIBLING_DEFER_S
                self.called = True
                return
        if self.auction is not None or (self.retry_at is not None and now < self.retry_at):
            return
        pending = [g for g in self.active.values() if g.state is GoalState.PENDING and self._ready(g, now)]
        if not pending:
            return
        pool = self.members if self.norms.bid_while_busy else self.members - self.busy_members()
        pool = pool - self._suspected()  # (never ourselves: RobotCore._suspect skips its own id)
        if not pool:
            return  # everyone is busy or nobody is here: a freed or new robot triggers the next call
        pending.sort(key=lambda g: (-self._priority(g), g.accepted_at))
        items = tuple(g.task for g in pending[:256])
        auction = Auction(
            id=self.port.new_id(), items=tuple(t.id for t in items), bidders=set(),
            deadline=None, opened=now, gen=self.port.generation,
        )
        self.called = True
        self._callees(auction, pool, list(items), now)
        bidders = auction.bidders
        self.auction = auction
        for g in pending[:256]:
            g.auction_id = auction.id
            self._move(g, GoalState.ANNOUNCED, now)
        rnd = 1 + max(g.rounds for g in pending[:256])
        auction.direct = DIRECT_CALLS and 0 < len(bidders) and 2 * len(bidders) <= len(self.members) \
            and all(g.fresh for g in pending[:256])
        for g in pending[:256]:
            g.fresh = False
        self._send_call(auction, CallForProposals(
            msg_id=self.port.new_id(), sender=self.port.me, term=self.term, team=self.team,
            auction_id=auction.id, items=items, deadline_s=self.norms.cfp_timeout_s, round=rnd,
            bidders=tuple(sorted(bidders)), bid_while_busy=self.norms.bid_while_busy,
        ))
        self.port.record("cfp", self.term, auction=auction.id, items=list(auction.items), bidders=len(bidders),
                         pool=len(pool))

    def _send_call(self, a: Auction, call: CallForProposals) -> None:
        """Broadcast ``call``, or put it in the inbox of each robot it names if the auction is direct.

        A broadcast wakes every robot process of the society, most of them only to read that they are not
        named (on 2 cores, 50 processes take about 10 ms to do it). Only a first call may skip them: a call
        for goals some robot held or holds is also how that robot learns that its copy is superseded
        (``Contractor._release_superseded``, ``Formation.parent_calls``), and that needs every robot."""
        if not a.direct:
            self.port.send(call)
            return
        for robot in call.bidders:
            self.port.send(call, "inbox", robot)

    def _callees(self, a: Auction, pool: set[str], items: list[Task], now: float) -> None:
        """Name the robots of ``pool`` the call waits for (``a.bidders``), and keep the others, with the bounds
        on their bids, for the certificate at its close (see the module's docstring)."""
        d = self.directory
        if d is None or not LOCAL_CALLS:
            a.bidders = set(pool)
            return
        me = self.port.me
        if not self.norms.bid_while_busy:
            a.believed_busy = {r for r in pool if r != me and d.believed_busy(r, self.team, now)}
        cands = sorted(pool - a.believed_busy)
        bound, guess, known = d.lower_bounds(cands, items, now)
        index = {r: i for i, r in enumerate(cands)}
        for j, t in enumerate(items):
            for r in self._forbidden_robots(t.id):
                if r in index:
                    bound[index[r]][j] = guess[index[r]][j] = NO_BID
        cost, likely = bound, guess  # finite, or inf (NO_BID) where the robot cannot take the goal
        named = {r for r, k in zip(cands, known) if not k or r == me}  # nobody knows where: ask
        if cands:
            # the assignment the robots' likely bids give, the next MARGIN per goal, and every robot that
            # may (by its bound) bid below what that assignment pays for a goal: the call is then usually
            # certified when it closes, without a widening
            for r, c in self._solve(likely):
                named.add(cands[r])
                pays = likely[r][c]
                named.update([cands[i] for i, row in enumerate(cost) if row[c] < pays])
            for j in range(len(items)):
                # the robots by likely bid, the first of equals first (a stable sort); only the first
                # len(named) + MARGIN can be looked at before MARGIN robots not named yet are found
                col = [row[j] for row in likely]
                extra = 0
                for r in heapq.nsmallest(len(named) + MARGIN, range(len(cands)), key=col.__getitem__):
                    if extra >= MARGIN or col[r] == NO_BID:
                        break
                    if cands[r] not in named:
                        named.add(cands[r])
                        extra += 1
        if not named:  # no free robot's frame says it can: ask them all, their refusals count (step 9)
            a.bidders = set(pool)
            a.believed_busy = set()
            return
        rest = [i for i, r in enumerate(cands) if r not in named]
        a.bidders = named
        a.candidates = [cands[i] for i in rest]
        a.bounds = [cost[i] for i in rest]

    @staticmethod
    def _solve(cost: list[list[float]]) -> list[tuple[int, int]]:
        """The least-total assignment of ``cost`` (robots x goals, ``NO_BID`` where none), as ``least_total``
        gives it, solved over the robots among the ``goals`` cheapest for some goal only: an assignment that
        used another robot for a goal would leave one of those free, and giving it the goal costs no more (so
        a call of a few goals among a thousand robots solves a few dozen rows, not a thousand square)."""
        n = len(cost)
        k = len(cost[0]) if n else 0
        if n <= k * k or k == 0:
            return least_total(cost)
        cheap: set[int] = set()
        for j in range(k):
            cheap.update(heapq.nsmallest(k, range(n), key=[row[j] for row in cost].__getitem__))
        keep = sorted(cheap)
        return [(keep[r], c) for r, c in least_total([cost[r] for r in keep])]

    def _widen(self, a: Auction, now: float) -> bool:
        """Every named robot answered: is the call certified? If not, name more robots (True)."""
        items = [i for i in a.items if self.goals[i].state is GoalState.ANNOUNCED]
        if not items:
            return False
        col = {item: j for j, item in enumerate(a.items)}
        suspected = self._suspected()
        left = [(i, r) for i, r in enumerate(a.candidates)
                if r not in a.bidders and r in self.members and r not in suspected]
        if a.bounds is None:
            left = []
        robots = sorted(a.bids)
        cost = [[a.bids[r][item] if item in a.bids[r] and not self._forbidden(r, item) else NO_BID
                 for item in items] for r in robots]
        cols = [col[item] for item in items]
        cost += [[a.bounds[i][j] for j in cols] for i, _ in left]
        real = self._solve(cost)
        extra: set[str] = set()
        if a.widenings < MAX_WIDENINGS and any(r >= len(robots) for r, _ in real):
            # a robot not asked may bid below what the awards would pay: ask it (the last time, all left)
            extra = ({r for _, r in left} if a.widenings + 1 >= MAX_WIDENINGS
                     else {left[r - len(robots)][1] for r, _ in real if r >= len(robots)})
        elif len(real) < len(items):
            # a goal no free robot we know of can take: ask those we heard hold work (it may be over)
            extra = {r for r in a.believed_busy if r in self.members and r not in a.bidders and r not in suspected}
            a.believed_busy = set()
        if not extra:
            return False
        a.widenings += 1
        a.bidders |= extra
        a.deadline, a.gen = None, self.port.generation  # armed once the widened call has left
        tasks = tuple(self.goals[i].task for i in items)
        self._send_call(a, CallForProposals(
            msg_id=self.port.new_id(), sender=self.port.me, term=self.term, team=self.team,
            auction_id=a.id, items=tasks, deadline_s=self.norms.cfp_timeout_s,
            round=1 + max(self.goals[i].rounds for i in items), bidders=tuple(sorted(extra)),
            bid_while_busy=self.norms.bid_while_busy,
        ))
        self.port.record("cfp_widened", self.term, auction=a.id, bidders=len(extra), widening=a.widenings)
        return True

    # --- relations C -------------------------------------------------------------------
    def _ready(self, goal: Goal, now: float) -> bool:
        """May ``goal`` be announced now? Not while its lost holder's team may still hand it over; a
        sequence successor waits for its predecessor to be done; two goals sharing a resource are never
        out at the same time."""
        if goal.handover_until is not None:
            if now < goal.handover_until:
                return False
            goal.handover_until = None
        active = (GoalState.ANNOUNCED, GoalState.AWARDED, GoalState.CONFIRMED)
        for rel in self.relations:
            if rel.kind == "sequence" and rel.b == goal.task.id:
                pred = self.goals.get(rel.a)
                if pred is not None and pred.state is not GoalState.DONE:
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

    def _understaffed(self, goal: Goal) -> bool:
        """No live member may take ``goal`` while this team holds what it holds: each one holds a goal
        parallel to it (the structure norm). Waiting would be forever; it is a failed round (step 9)."""
        return bool(self.members) and all(self._forbidden(r, goal.task.id) for r in self.members)

    def _forbidden_robots(self, task_id: str) -> set[str]:
        """The robots the structure norm keeps from ``task_id`` (see ``_forbidden``)."""
        if not self.norms.parallel_distinct_robots:
            return set()
        held = (GoalState.AWARDED, GoalState.CONFIRMED, GoalState.DONE)
        return {g.holder for g in (self.goals.get(gid) for gid in self._parallel_siblings(task_id))
                if g is not None and g.holder is not None and g.state in held}

    def _forbidden(self, robot: str, task_id: str) -> bool:
        """Structure norm: a robot holding a goal never also takes one parallel to it."""
        if not self.norms.parallel_distinct_robots:
            return False
        sibs = self._parallel_siblings(task_id)
        return any(g.holder == robot and g.state in (GoalState.AWARDED, GoalState.CONFIRMED, GoalState.DONE)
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
        self._learn_terms(msg, a)
        if self.directory is not None:
            self.directory.heard(msg.sender, msg.at, msg.drift, now, free=None if self.norms.bid_while_busy else True)
        self._maybe_close(now)

    def _on_refuse(self, msg: Refuse, now: float) -> None:
        a = self._answer(msg.sender, msg.auction_id, now)
        if a is None:
            self.port.drop("late", msg)
            return
        a.refusals[msg.sender] = msg.reason
        self._learn_terms(msg, a)
        if self.directory is not None:
            self.directory.heard(msg.sender, msg.at, msg.drift, now, free=msg.reason != "busy")
        self._maybe_close(now)

    def _learn_terms(self, msg: Propose | Refuse, a: Auction) -> None:
        """What the bidders know of earlier teams for the items (a team formed for one anew must start above
        them, or their members take it for stale). A hostile bidder's word cannot run the term away: the
        bidders together raise it at most ``MAX_TERM_AHEAD // 2`` (a member takes a team up to
        ``MAX_TERM_AHEAD`` ahead of what it saw)."""
        for task_id, term in msg.known_terms.items():
            goal = self.goals.get(task_id)
            if goal is not None and task_id in a.items:
                if goal.term_cap is None:  # bidders together raise it this far at most, however often they say
                    goal.term_cap = goal.team_term + MAX_TERM_AHEAD // 2
                goal.team_term = max(goal.team_term, min(term, goal.term_cap))

    def _maybe_close(self, now: float) -> None:
        a = self.auction
        if a is None:
            return
        if a.answered >= a.bidders:
            if not self._widen(a, now):
                self._close(a, now)
        elif a.deadline is not None and now >= a.deadline:
            self._close(a, now)

    def _close(self, a: Auction, now: float) -> None:
        self.auction = None
        robots = sorted(a.bids)
        items = [i for i in a.items if self.goals[i].state is GoalState.ANNOUNCED]
        for item in items:
            a.offers[item] = sorted((a.bids[r][item], r) for r in robots if item in a.bids[r])
            self.goals[item].offers = a.offers[item]
            self.goals[item].declined.clear()
        winners: dict[str, tuple[str, float]] = {}
        regrets: dict[str, float] = {}
        gives = self._gives(now)  # (no lease: every item waits, and no round counts against it)
        if robots and items and gives:
            cost = [[a.bids[r][item] if item in a.bids[r] and not self._forbidden(r, item) else NO_BID
                     for item in items] for r in robots]
            won = least_total(cost)
            for ri, ii in won:
                winners[items[ii]] = (robots[ri], cost[ri][ii])
            regrets = self._regrets(cost, won, items)
        self.port.record("auction_closed", self.term, auction=a.id, bids=len(a.bids), refusals=len(a.refusals),
                         missing=len(a.bidders - a.answered), ms=round((now - a.opened) * 1e3, 3))
        for item in items:
            goal = self.goals[item]
            if item in winners:
                robot, price = winners[item]
                goal.regret = regrets.get(item, 0.0)
                self._award(goal, robot, price, now)
            elif not gives:
                self._move(goal, GoalState.PENDING, now, NO_LEASE)
            else:
                self._no_taker(goal, a, now)
        if not winners and gives:
            self.retry_at = now + self.norms.cfp_timeout_s  # back off: nobody free took anything
        losers = set(a.bids) - {w for w, _ in winners.values()}
        if losers:
            reject = Reject(msg_id=self.port.new_id(), sender=self.port.me, term=self.term, team=self.team,
                            auction_id=a.id, awarded=tuple(sorted(w for w, _ in winners.values())))
            if a.direct:  # nobody else heard the call: its losers are all that wait for its end
                for robot in sorted(losers):
                    self.port.send(reject, "inbox", robot)
            else:
                self.port.send(reject)
        self._maybe_announce(now)

    def _regrets(self, cost: list[list[float]], won: list[tuple[int, int]], items: list[str]) -> dict[str, float]:
        """Per awarded goal (``won``: the call's assignment over ``cost``): how much more the call's
        assignment costs without its winner (s), or ``MAX_REGRET_S`` if without it fewer goals are staffed.
        Large calls: the runner-up's price less the winner's."""
        out: dict[str, float] = {}
        exact = len(items) <= EXACT_REGRET_UP_TO[0] and len(cost) <= EXACT_REGRET_UP_TO[1]
        total = sum(cost[r][c] for r, c in won)
        for r, c in won:
            if exact:
                sub = cost[:r] + cost[r + 1:]
                if not sub:
                    out[items[c]] = MAX_REGRET_S
                    continue
                kept = [sub[i][j] for i, j in self._solve(sub)]
                regret = MAX_REGRET_S if len(kept) < len(won) else sum(kept) - total
            else:
                others = [row[c] for i, row in enumerate(cost) if i != r and row[c] != NO_BID]
                regret = min(others) - cost[r][c] if others else MAX_REGRET_S
            out[items[c]] = min(MAX_REGRET_S, max(0.0, round(regret, 6)))
        return out

    def _no_taker(self, goal: Goal, a: Auction, now: float) -> None:
        """No bid for this goal: a failed round if someone free could have taken it (step 9)."""
        free_refused = any(not passing_refusal(r) for r in a.refusals.values())
        had_bids = bool(a.offers.get(goal.task.id))
        if had_bids or not free_refused:
            self._move(goal, GoalState.PENDING, now, "waiting for a free robot")
            return
        goal.rounds += 1
        reasons = sorted({r for r in a.refusals.values() if not passing_refusal(r)})
        if goal.rounds >= self.norms.max_rounds:
            self._move(goal, GoalState.FAILED, now, f"no robot would take it after {goal.rounds} rounds: {'; '.join(reasons)}")
            self.port.record("failed", self.term, task=goal.task.id, reason=goal.reason)
            return
        # adjust the income offered and try again (the paper's step 9)
        goal.task = goal.task.model_copy(update={"reward": round(goal.task.reward * self.norms.reward_raise, 6)})
        self._move(goal, GoalState.PENDING, now, f"round {goal.rounds} found no taker")
        self.port.record("adjusted", self.term, task=goal.task.id, reward=goal.task.reward, round=goal.rounds)
        self.retry_at = now + self.norms.cfp_timeout_s

    def _award(self, goal: Goal, robot: str, price: float, now: float) -> None:
        goal.holder, goal.price = robot, price
        if goal.lost_holder not in (None, robot) and goal.lost_holder in self.members:
            self._cancel_lost(goal, goal.lost_holder)  # back, and still holding it: it must not go on beside
        goal.award_until, goal.award_gen = None, self.port.generation  # armed once the award has left
        self._move(goal, GoalState.AWARDED, now)
        self._send_award(goal)
        self.port.record("awarded", self.term, task=goal.task.id, robot=robot, price=price)

    def _send_award(self, goal: Goal) -> None:
        assert goal.holder is not None and goal.price is not None
        self.port.send(Award(**self._header(goal.holder), auction_id=goal.auction_id or "", task=goal.task,
                             price=goal.price, norms=self.norms, relations=self.relations,
                             team_term=fresh_team_term(goal.team_term), regret=goal.regret,
                             done_parts=tuple(sorted(goal.done_parts)), part_terms=goal.part_terms), "inbox", goal.holder)

    def _next_best(self, goal: Goal, now: float, why: str) -> None:
        """Award ``goal`` to the next cheapest bidder that is free, else back to pending."""
        busy = self.busy_members() | self._suspected()
        offers = [(price, robot) for price, robot in goal.offers
                  if robot not in goal.declined and robot not in busy and robot in self.members
                  and not self._forbidden(robot, goal.task.id)]
        if offers and self._gives(now):
            price, robot = offers[0]
            goal.regret = round(offers[1][0] - price, 6) if len(offers) > 1 else MAX_REGRET_S
            self._award(goal, robot, price, now)
            return
        self._move(goal, GoalState.PENDING, now, why)
        self._maybe_announce(now)

    def _on_confirm(self, msg: Confirm, now: float) -> None:
        goal = self.goals.get(msg.task_id)
        if goal is not None and goal.holder is None and goal.lost_holder == msg.sender and msg.sender not in self.members:
            # the holder we lost, heard after its token went (its last confirm, or it is back and its token
            # comes a moment later): its token's coming back decides (given back then, if nobody holds it)
            self.port.drop("not_member", msg)
            return
        if goal is not None and goal.holder is None and self._give_back(goal, msg.sender, now):
            return  # a holder we lost says it still holds the goal (it follows a new society leader)
        if goal is not None and goal.holder is None and goal.handover_until is not None and msg.sender in goal.team:
            # the lost holder's team elected this robot, whose hand-over is on its way: the hand-over decides
            # (a cancel here dissolved the successor's whole team, a moment before its hand-over was accepted)
            self.port.drop("early", msg)
            return
        if goal is None or goal.holder != msg.sender or goal.state is not GoalState.AWARDED:
            if goal is not None and goal.state is GoalState.CONFIRMED and goal.holder == msg.sender:
                goal.last_heard = now  # the holder answered supervision: still on it
            else:
                # confirmed too late: the goal went elsewhere, so release that robot
                self.port.drop("late", msg)
                if goal is None or goal.holder != msg.sender:
                    self.port.send(Cancel(**self._header(msg.sender), task_id=msg.task_id, reason="award withdrawn",
                                          holder=goal.holder if goal is not None else None), "inbox", msg.sender)
            return
        goal.confirmed_at = goal.last_heard = now
        goal.award_until, goal.award_gen = None, None
        self._move(goal, GoalState.CONFIRMED, now)

    def _on_decline(self, msg: Decline, now: float) -> None:
        goal = self.goals.get(msg.task_id)
        if goal is None or goal.holder != msg.sender or goal.state not in (GoalState.AWARDED, GoalState.CONFIRMED):
            self.port.drop("late", msg)
            return
        goal.declined.add(msg.sender)
        self.port.record("declined", self.term, task=goal.task.id, robot=msg.sender, reason=msg.reason)
        if msg.successor is not None and self._pass_on(goal, msg.sender, msg.successor, now):
            return
        if msg.reason == COMMITTED_ELSEWHERE or goal.state is GoalState.CONFIRMED:
            if msg.reason == COMMITTED_ELSEWHERE and self.directory is not None:
                self.directory.busy(msg.sender, now)
            # it won in another team's call at the same time: the other bids of our call are as stale,
            # so ask again rather than walk them (that walk cascades through committed robots); a goal given
            # back (confirmed, its call long closed) that its holder declines is called for again too
            self._move(goal, GoalState.PENDING, now, f"declined by {msg.sender}: {msg.reason}")
            self._maybe_announce(now)
            return
        self._next_best(goal, now, f"declined by {msg.sender}: {msg.reason}")

    def _on_done(self, msg: Done, now: float) -> None:
        goal = self.goals.get(msg.task_id)
        if goal is None or goal.holder != msg.sender or goal.state not in (GoalState.CONFIRMED, GoalState.AWARDED):
            self.port.drop("late", msg)
            return
        if goal.state is GoalState.AWARDED:  # the confirm was lost; the done implies it
            self._move(goal, GoalState.CONFIRMED, now)
        goal.result = dict(msg.result)
        if self.directory is not None:
            self.directory.heard(msg.sender, None, None, now, free=True)  # free again, somewhere on its route
        self.income[msg.sender] = self.income.get(msg.sender, 0.0) + (goal.price or 0.0)
        self._move(goal, GoalState.DONE, now)
        self.port.record("goal_done", self.term, task=goal.task.id, robot=msg.sender)
        self._maybe_announce(now)

    def _pass_on(self, goal: Goal, previous: str, successor: str, now: float) -> bool:
        """The holder we gave the goal back to was replaced as its team's leader: the goal is its successor's,
        as on a hand-over, on the holder's own word (the team we know may be older or newer than the one that
        elected it: a partition), if it is a live, unsuspected member; else False. Before, the manager awarded
        it to another and two teams did the task."""
        if successor not in self.members or successor in self._suspected() or successor == previous:
            return False
        if goal.state is GoalState.AWARDED:
            self._move(goal, GoalState.CONFIRMED, now, f"{previous} replaced by {successor}")
        goal.holder = successor
        goal.confirmed_at = goal.last_heard = now
        self.version += 1
        self._status(goal, f"{previous} replaced by {successor}")
        self.port.record("handed_over", self.term, task=goal.task.id, holder=successor, previous=previous,
                         team_term=goal.team_term)
        self._send_award(goal)  # it follows us as its manager
        return True

    def _on_failure(self, msg: Failure, now: float) -> None:
        self._lost_holder(msg.task_id, msg.sender, f"failed at {msg.sender}: {msg.reason}", now, counts=True, msg=msg)

    def _on_withdraw(self, msg: Withdraw, now: float) -> None:
        self._lost_holder(msg.task_id, msg.sender, f"{msg.sender} withdrew: {msg.reason}", now, counts=False, msg=msg)

    def _lost_holder(self, task_id: str, robot: str, why: str, now: float, counts: bool, msg) -> None:
        goal = self.goals.get(task_id)
        if goal is None or goal.holder != robot or goal.state not in (GoalState.CONFIRMED, GoalState.AWARDED):
            self.port.drop("late", msg)
            return
        goal.declined.add(robot)
        if counts:
            goal.rounds += 1
            if goal.rounds >= self.norms.max_rounds:
                self._move(goal, GoalState.FAILED, now, why)
                return
        self._move(goal, GoalState.PENDING, now, why)
        self._maybe_announce(now)

    # --- replication: the book, a team's state, hand-over -----------------------------------
    def records(self) -> tuple[GoalRecord, ...]:
        """The book: every open goal, and the most recently finished ones."""
        final = sorted((g for g in self.goals.values() if g.state in FINAL), key=lambda g: g.finished_at or 0.0)
        keep = list(self.active.values()) + final[-KEEP_FINAL_RECORDS:]
        return tuple(GoalRecord(task=g.task, state=g.state.value, holder=g.holder, price=g.price,
                                auction_id=g.auction_id, reason=g.reason[:300], team=tuple(sorted(g.team)),
                                team_term=g.team_term,
                                done_parts=tuple(sorted(g.done_parts)) if g.state not in FINAL else (),
                                part_terms=g.part_terms if g.state not in FINAL else {})
                     for g in keep)

    def load(self, records: tuple[GoalRecord, ...], lost: str, now: float) -> None:
        """Take over a lost manager's book (as its successor): finished goals stay finished, a goal held
        by a live robot stays with it (the award is re-sent, so the holder follows this manager), the
        rest is auctioned again."""
        for r in records:
            if r.task.id in self.goals:
                continue
            deadline = now + r.task.deadline_s if r.task.deadline_s is not None else None
            goal = Goal(task=r.task, accepted_at=now, deadline_at=deadline, auction_id=r.auction_id, reason=r.reason,
                        team=frozenset(r.team), team_term=r.team_term, done_parts=parts_below(r.task.id, r.done_parts),
                        part_terms=terms_below(r.task.id, r.part_terms))
            self.goals[r.task.id] = goal
            self.port.record("goal_accepted", self.term, task=r.task.id, team=self.team, taken_over_from=lost)
            if r.state in ("done", "failed"):
                goal.state = GoalState(r.state)
                goal.holder, goal.price, goal.finished_at = r.holder, r.price, now
                continue
            self.active[r.task.id] = goal
            if r.state in ("confirmed", "awarded") and r.holder is not None and r.holder != lost \
                    and r.holder in self.members and r.price is not None:
                goal.holder, goal.price = r.holder, r.price
                goal.state = GoalState.CONFIRMED
                goal.confirmed_at = goal.last_heard = now
                self._send_award(goal)  # the holder follows its new manager (a repeated award)
            elif r.holder == lost:
                goal.lost_holder, goal.lost_price, goal.lost_auction = lost, r.price, r.auction_id
                if r.state == "confirmed" and (goal.team - {lost}) & self.members:
                    goal.handover_until = now + HANDOVER_S  # the lost holder's team elects a successor
            elif r.state in ("confirmed", "awarded") and r.holder is not None and r.price is not None:
                # a holder we cannot see (cut off on the other side of a partition): it may go on working
                goal.lost_holder, goal.lost_price, goal.lost_auction = r.holder, r.price, r.auction_id
            self._status(goal, f"taken over from {lost}")
        self.version += 1
        self.port.record("book_loaded", self.term, team=self.team, lost=lost, goals=len(records))

    def merge(self, records: tuple[GoalRecord, ...], sender: str, now: float) -> None:
        """A leader of an older term stepped down for us (a partition healed: each side went on) and sent
        its book. What it saw done is done here too (our holder, if another, is told to stop); what it
        accepted that we never heard of is taken up as on a take-over; the rest is ours already."""
        merged = 0
        unknown = tuple(r for r in records if r.task.id not in self.goals)
        if unknown:
            self.load(unknown, sender, now)
        for r in records:
            goal = self.goals.get(r.task.id)
            if goal is not None and r not in unknown and goal.state not in FINAL:
                self._learn_parts(goal, r.done_parts, r.part_terms.items())
            if goal is not None and r not in unknown and goal.state not in FINAL and r.state == "done":
                if goal.holder is not None and goal.holder != r.holder:
                    self.port.send(Cancel(**self._header(goal.holder), task_id=goal.task.id,
                                          reason=f"done by {r.holder} under {sender}"), "inbox", goal.holder)
                if goal.state in (GoalState.ANNOUNCED, GoalState.AWARDED):
                    self._move(goal, GoalState.PENDING, now)
                goal.holder, goal.price = r.holder, r.price
                if goal.state is GoalState.PENDING:
                    self._move(goal, GoalState.CONFIRMED, now)
                self._move(goal, GoalState.DONE, now, f"done under {sender}")
                self.port.record("goal_done", self.term, task=goal.task.id, robot=r.holder, merged_from=sender)
                merged += 1
        self.port.record("book_merged", self.term, team=self.team, sender=sender, done=merged, new=len(unknown))
        self._maybe_announce(now)

    def on_team_state(self, msg: TeamState, now: float) -> None:
        """The holder of one of our goals leads a team for it: remember who could succeed it."""
        goal = self.goals.get(msg.task.id)
        if goal is None or goal.state in FINAL:
            self.port.drop("late", msg)
            return
        goal.team_term = max(goal.team_term, msg.term)
        if goal.holder is None and goal.lost_holder == msg.sender:
            # the holder we lost (suspected: cut off, or frozen) is heard again and still leads its team: it gets
            # the goal back, as on its confirm, without waiting for a successor's hand-over (a successor's, if
            # one comes, still replaces it). Before, its state was taken for a successor's, the goal was called
            # for when the wait ended, and a new team did the team's work again (pursuit under a fault every
            # 10 s: a capture ring closed while its leader's radio was cut was formed anew; the run timed out)
            waited, goal.handover_until = goal.handover_until, None
            if self._give_back(goal, msg.sender, now):
                return
            goal.handover_until = waited
        if goal.holder is None and goal.handover_until is not None and msg.sender in goal.team:
            return  # the lost holder's successor, its hand-over on the way
        if goal.holder != msg.sender:
            # a deposed team leader (frozen, resumed): the goal has another holder now
            self.port.drop("not_holder", msg)
            self.port.send(Cancel(**self._header(msg.sender), task_id=msg.task.id,
                                  reason=f"award withdrawn: held by {goal.holder}", holder=goal.holder), "inbox",
                           msg.sender)
            return
        if goal.team != frozenset(msg.members):
            goal.team = frozenset(msg.members)
            self.teams_version += 1  # the book says who may hand the goal over
        goal.team_term = max(goal.team_term, msg.term)
        goal.last_heard = now  # the team's heartbeat says its leader is on it
        if msg.parent_waits and goal.state in (GoalState.AWARDED, GoalState.CONFIRMED):
            # it waits for our award (we succeeded its lost manager, or it stepped down as the society's leader
            # and awarded the goal to itself) and its heartbeat keeps supervision from asking: the award again
            self._send_award(goal)
        done = [r.task.id for r in msg.goals if r.state == "done"] + [p for r in msg.goals for p in r.done_parts]
        terms = [(r.task.id, r.team_term) for r in msg.goals if r.team_term > 0]
        terms += [kv for r in msg.goals for kv in r.part_terms.items()]
        self._learn_parts(goal, done, terms, msg)

    def _learn_parts(self, goal: Goal, done: Iterable[str], terms: Iterable[tuple[str, int]],
                     msg: TeamState | None = None) -> None:
        """Remember parts of ``goal`` said done, and the terms teams for its parts reached (they go out with
        its next award, and in the book). A part named that is not below the goal is refused: its sender may
        not speak of it."""
        done, terms = set(done), list(terms)
        said = done | {k for k, _ in terms}
        if msg is not None and len(parts_below(goal.task.id, said)) < len(said):
            self.port.refuse("not_a_part", msg)
        merged = dict(goal.part_terms)
        for k, v in terms:
            merged[k] = max(merged.get(k, 0), v)
        done_parts = parts_below(goal.task.id, goal.done_parts | done)
        part_terms = terms_below(goal.task.id, merged)
        if (done_parts, part_terms) != (goal.done_parts, goal.part_terms):
            goal.done_parts, goal.part_terms = done_parts, part_terms
            self.teams_version += 1  # the book (and our own team's next heartbeat) carries them up

    def _on_handover(self, msg: Handover, now: float) -> None:
        goal = self.goals.get(msg.task_id)
        if goal is None or goal.state in FINAL or msg.sender not in goal.team:
            self.port.refuse("handover", msg)
            if goal is not None and goal.state not in FINAL and goal.holder not in (None, msg.sender) \
                    and (goal.team_term > msg.team_term or goal.holder != msg.previous):
                # a successor in an older term of the team than the holder leads now (the leader it replaced
                # was given the task back and formed the team anew), or of another instance of the team than the
                # holder's (it replaced a leader this book does not name: a new society leader's book, from a
                # minority, names the old instance): it must not go on beside that team. Before, it re-sent its
                # hand-over every heartbeat and kept working until its grace ran out (transport seed 449)
                self.port.send(Cancel(**self._header(msg.sender), task_id=msg.task_id,
                                      reason=f"award withdrawn: held by {goal.holder} in team term {goal.team_term}"),
                               "inbox", msg.sender)
            return
        goal.team_term = max(goal.team_term, msg.team_term)
        if goal.holder == msg.sender and goal.state in (GoalState.CONFIRMED, GoalState.AWARDED):
            self._send_award(goal)  # already ours (a repeated hand-over, or it came another way): the receipt
            return
        if goal.state in (GoalState.PENDING, GoalState.ANNOUNCED) and goal.lost_holder == msg.previous:
            # (during its call, too: the successor found us by that call; the call closes without it)
            price = goal.lost_price if goal.lost_price is not None else 0.0
            if goal.state is GoalState.ANNOUNCED:
                self._move(goal, GoalState.PENDING, now, f"handed over during its call from {msg.previous}")
        elif goal.state is GoalState.CONFIRMED and goal.holder == msg.previous:  # (awarded only: it just won)
            price = goal.price or 0.0  # the hand-over came before we saw the loss
            self._move(goal, GoalState.PENDING, now, f"holder {msg.previous} lost")
        else:  # the task went elsewhere meanwhile: the successor's team must not go on beside the new one
            self.port.drop("late", msg)
            self.port.send(Cancel(**self._header(msg.sender), task_id=msg.task_id,
                                  reason=f"award withdrawn: held by {goal.holder or 'nobody yet'}"), "inbox", msg.sender)
            return
        goal.handover_until = None
        goal.holder, goal.price = msg.sender, price
        goal.confirmed_at = goal.last_heard = now
        self._move(goal, GoalState.CONFIRMED, now, f"handed over from {msg.previous} to {msg.sender}")
        self.port.record("handed_over", self.term, task=goal.task.id, holder=msg.sender, previous=msg.previous,
                         team_term=msg.team_term)
        self._send_award(goal)  # the successor's receipt: it follows us as its manager (and stops re-sending)

    # --- time --------------------------------------------------------------------------
    def handle_timer(self, now: float) -> None:
        self.arm(now)
        a = self.auction
        if a is not None and a.deadline is not None and now >= a.deadline:
            self._close(a, now)
        for goal in list(self.active.values()):
            if goal.state is GoalState.AWARDED and goal.award_until is not None and now >= goal.award_until:
                if goal.holder:
                    goal.declined.add(goal.holder)
                    # its confirmation may have been lost, not its award: it must not go on beside the next
                    self.port.send(Cancel(**self._header(goal.holder), task_id=goal.task.id,
                                          reason="award withdrawn: not confirmed in time"), "inbox", goal.holder)
                self._next_best(goal, now, f"award to {goal.holder} not confirmed in time")
            if goal.state is GoalState.CONFIRMED and now >= self._ask_at(goal):
                self._supervise(goal, now)
            if goal.state not in FINAL and goal.deadline_at is not None and now >= goal.deadline_at:
                if goal.holder is not None:
                    self.port.send(Cancel(**self._header(goal.holder), task_id=goal.task.id,
                                          reason="deadline passed"), "inbox", goal.holder)
                self._move(goal, GoalState.FAILED, now, "deadline passed")
            if goal.handover_until is not None and now >= goal.handover_until:
                # no successor came: the goal may be called (now, or when the call under way closes; left
                # set while a call was open, its past time stayed due: a timer that fired for ever)
                goal.handover_until = None
        for goal in list(self.active.values()):
            if goal.state is not GoalState.PENDING or not self._understaffed(goal):
                goal.understaffed_at = None  # (else its past deadline stays due: a timer that fires for ever)
            elif goal.state is GoalState.PENDING and self._understaffed(goal):
                if goal.understaffed_at is None:
                    goal.understaffed_at = now
                elif now >= goal.understaffed_at + self.norms.cfp_timeout_s:
                    goal.understaffed_at = now
                    self._failed_round(goal, now, "too few robots: every live robot holds a goal parallel to it")
        if self.retry_at is not None and now >= self.retry_at:
            self.retry_at = None
        self._maybe_announce(now)

    def _failed_round(self, goal: Goal, now: float, why: str) -> None:
        goal.rounds += 1
        if goal.rounds >= self.norms.max_rounds:
            self._move(goal, GoalState.FAILED, now, f"{why}, after {goal.rounds} rounds")
            self.port.record("failed", self.term, task=goal.task.id, reason=goal.reason)
        else:
            self.port.record("adjusted", self.term, task=goal.task.id, reward=goal.task.reward, round=goal.rounds,
                             why=why)

    def next_timer(self) -> float | None:
        times = [self.auction.deadline] if self.auction is not None and self.auction.deadline is not None else []
        if self.retry_at is not None:
            times.append(self.retry_at)
        for goal in self.active.values():
            if goal.handover_until is not None and goal.state is GoalState.PENDING:
                times.append(goal.handover_until)
            if goal.state is GoalState.PENDING and goal.understaffed_at is not None:
                times.append(goal.understaffed_at + self.norms.cfp_timeout_s)
            if goal.state is GoalState.AWARDED and goal.award_until is not None:
                times.append(goal.award_until)
            if goal.state is GoalState.CONFIRMED:
                times.append(self._ask_at(goal))
            if goal.state not in FINAL and goal.deadline_at is not None:
                times.append(goal.deadline_at)
        return min(times, default=None)
