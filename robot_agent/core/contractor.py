"""The contractor role of contract net: bid, confirm or decline, do, report.

Bidding rule (a norm): a robot holding a task does not bid for another unless
the call says ``bid_while_busy``. A robot that was awarded a task after it
committed elsewhere declines, and the manager awards the next best bid.

Sibling teams call at the same time, so a robot may win two calls at once. An
award that arrives while another call the robot bid in is still open is held
(not confirmed) until every such call has decided (its award or its reject
arrived) or ``HOLD_FRACTION`` of the award's confirmation time has passed;
then the robot keeps the award with the greatest ``regret`` (what its team
would pay more without it) and declines the others as committed elsewhere.

Every answer says where the robot is (``at``) and how fast it may move until
it speaks again (``drift``), and every call and reject it hears tells it who
holds work: its :class:`~robot_agent.core.directory.Directory`, which its
managers use to call only the robots that can bid.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

from typing import Callable

from schemas import (
    Award,
    Bid,
    CallForProposals,
    Cancel,
    Confirm,
    CooperativeRobot,
    Decline,
    Done,
    Failure,
    Free,
    Norms,
    Propose,
    Refuse,
    Reject,
    Relation,
    Task,
    TeamState,
    Withdraw,
)

from ..kinds import DEFAULT_KINDS
from ..kinds.base import LOW_BATTERY, BidContext
from . import fence
from .directory import Directory
from .effects import Abort, Execute
from .manager import COMMITTED_ELSEWHERE, MAX_TERM_AHEAD, SUPERSEDED, UNAVAILABLE, parts_below, terms_below
from .outbox import Outbox
from .plugins import KindGuard, KindRefused

#: s a held task whose manager was lost is kept (and worked on) waiting for the manager's successor, beyond
#: the manager's supervision period (``norms.supervise_s``): the successor re-sends its award, and the first
#: one can be refused (a new society leader's award arrived before its ``elected``: 1.5 s alone then
#: dissolved a whole sweep's tree in the sweep bench, 2 s before supervision asked again)
ORPHAN_GRACE_S = 1.5
#: an award that waits for the robot's other open calls waits at most this part of its confirmation time
#: (0: no award waits, the first one is kept), and never longer than ``MAX_HOLD_S``
HOLD_FRACTION = 0.25
MAX_HOLD_S = 0.25
#: open calls (and awards held back) a contractor keeps track of at most: a flood of calls never grows them
MAX_OPEN_BIDS = 64
#: s, a call we bid in counts as open at most twice this long (whatever deadline it says)
MAX_CALL_S = 10.0
#: m, a sensed pose that moved less than this since the last sensing counts as standing still
STILL_M = 1e-3
#: s after confirming an award before a team state naming another holder of it counts: a state the leader
#: sent before the award may be delivered after it
STATE_SETTLE_S = 1.0
#: team tasks remembered as passed on to the successor that replaced us (``Contractor.passed_on``)
MAX_PASSED_ON = 64
#: a robot that only leads teams may bid in the calls of the teams its own teams formed (see ``busy_for``)
LEADERS_WORK_BELOW = True


@dataclass
class Held:
    """A task this robot confirmed: who gave it, in which team and term."""

    task: Task
    manager: str
    team: str
    term: int
    auction_id: str
    price: float
    norms: Norms = Norms()
    relations: tuple[Relation, ...] = ()
    leading: bool = False  #: decomposed: this robot leads a team for it instead of doing it
    orphaned_at: float | None = None  #: its manager was lost then; the work goes on while a successor may come
    #: we suspected its manager (heartbeats stopped, token up: it froze, or we are cut off from it): the team we
    #: lead for it goes on, but gives no work anew until the manager sends the award again (meanwhile it may
    #: have given the task to another: two teams would give the same parts out in the same terms)
    parent_silent: bool = False
    team_term: int = 1  #: a team formed for it starts in this term at least (the award says)
    #: taken over as a lost leader's successor: the parent manager has not answered the hand-over yet
    awaiting_parent: bool = False
    #: the term of the award (``term`` moves on when the robot follows a new manager of the task)
    awarded_term: int = -1
    held_since: float = -math.inf  #: when we confirmed it (core clock)
    #: parts of it done under an earlier team for it (the award says): a team we form for it skips them
    done_parts: frozenset[str] = frozenset()
    #: the terms teams for its parts reached under an earlier team for it (the award says)
    part_terms: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.awarded_term < 0:
            self.awarded_term = self.term


@dataclass
class BodyState:
    """What the robot knows of its own body, from sensing."""

    pose: tuple[float, float] | None = None
    battery: float = 1.0
    actuator_ok: bool = True


class Contractor:
    """Args:
        kinds: the guarded task kinds (the process's default registry if not given).
        start: called when a confirmed task should begin; returns True if the robot leads a
            team for it (decomposed) rather than doing it with its body. Default: do it.
            It may raise :class:`KindRefused`: the task then fails with that reason.
        stop: called when a started task ends early (cancel, withdraw).
        authority: who may give orders in a team: called with a manager message (cfp, award,
            cancel, reject), returns why it is refused, or None. Default: anyone.
        elected: True for a manager message whose sender and term an election vouches for (the
            society leader in its term): its term is not held against how far ahead it is.
    """

    def __init__(self, port: Outbox, profile: CooperativeRobot, kinds: KindGuard | None = None,
                 start: Callable[[Held, float], bool] | None = None,
                 stop: Callable[[Held, str, float], None] | None = None,
                 authority: Callable[[CallForProposals | Award | Cancel | Reject], str | None] | None = None,
                 elected: Callable[[CallForProposals | Award | Cancel | Reject], bool] | None = None) -> None:
        self.port = port
        self.profile = profile
        self.kinds = kinds if kinds is not None else KindGuard(DEFAULT_KINDS, port.me, port.stats)
        self.body = BodyState()
        self.start = start or self._start_body
        self.stop = stop or self._stop_body
        self.authority = authority or (lambda msg: None)
        self.elected = elected or (lambda msg: False)
        #: the highest term this robot heard of for a team (its own manager messages, and its replicas)
        self.known_term: Callable[[str], int] = lambda team: self.terms.get(team, 0)
        self.held: list[Held] = []  #: the first held task that is not led is being executed
        self.terms: dict[str, int] = {}  #: highest manager term seen per team
        self.income = 0.0
        #: reports (done / failure / withdraw) by (task id, auction id), re-sent when the manager asks again
        self.reports: OrderedDict[tuple[str, str], Done | Failure | Withdraw] = OrderedDict()
        #: team tasks we let go to the successor that replaced us: (task id, auction id) -> the successor; an
        #: award of one again (a manager that gave it back to us, not knowing) is declined, naming it
        self.passed_on: OrderedDict[tuple[str, str], str] = OrderedDict()
        #: what this robot knows of the others (its managers call by it); the node gives it the society's frames
        self.directory = Directory(port.me, self.kinds, {port.me: profile})
        #: calls we bid in that have not decided yet: auction id -> (manager, until when it may still decide)
        self.open_bids: dict[str, tuple[str, float]] = {}
        #: awards waiting for our other open calls to decide (task id -> award), and until when at most
        self.waiting: dict[str, Award] = {}
        self.wait_until: float | None = None
        self._idle_moving = False  #: the body moved while it held nothing (it roams): drift at top speed
        #: world bodies the world says are gone (captured evaders; the node shares its claims' set): a task
        #: about one is done when its execution would start (its ring closed before we held it)
        self.gone: set[str] = set()
        #: is ``team``'s task a goal of a team this robot leads? (the node asks its formation)
        self.leads_parent_of: Callable[[str], bool] = lambda team: False
        #: could this robot lead the team as its leader's successor (a member the team's state names)
        self.may_succeed: Callable[[str, str], bool] = lambda team, robot: False
        #: a cancel of a team task we lead as a successor, naming as the goal's holder the leader we replaced:
        #: the formation hands the task over to the canceller instead (True), as to a parent that had not
        #: heard of the succession
        self.hand_over_again: Callable[[Held, Cancel, float], bool] = lambda h, msg, now: False
        #: the manager of a task we lead a team for, silent for a while, gave us its award again: the team's
        #: waiting work may go out (the node pokes that team's manager)
        self.on_parent_back: Callable[[Held, float], None] | None = None

    # --- helpers ---------------------------------------------------------------
    def _fresh(self, msg: CallForProposals | Award | Cancel | Reject, remember: bool = True) -> bool:
        """Drop a manager message from an older term of its team; refuse one from a sender without
        the authority, or with a term too far ahead; remember a newer term if ``remember``.

        Only messages that act on what this robot holds (an award it takes, a cancel from its
        manager) move the remembered term: a call anyone could forge must not make real ones stale.
        """
        why = self.authority(msg)
        if why is not None:
            self.port.refuse(why, msg)
            return False
        seen = self.terms.get(msg.team, 0)
        if msg.term < seen:
            self.port.drop("stale", msg)
            return False
        if msg.term > max(seen, 1) + MAX_TERM_AHEAD and not self.elected(msg):
            self.port.refuse("term_ahead", msg)
            return False
        if remember:
            self.terms[msg.team] = msg.term
        return True

    def _ctx(self) -> BidContext:
        doing = tuple(h.task for h in self.held if not h.leading)
        return BidContext(
            profile=self.profile,
            pose=self.body.pose,
            battery=self.body.battery,
            actuator_ok=self.body.actuator_ok,
            commitments=doing,
            committed_route=self.kinds.committed_route(doing),
        )

    def whereabouts(self) -> dict:
        """``at`` and ``drift`` for our answers and hellos: where we are and how fast we may move until we
        speak again (0 while we hold nothing and stand still: we stay put until given work)."""
        if self.body.pose is None:
            return {}
        still = not self.held and not self._idle_moving
        return {"at": self.body.pose, "drift": 0.0 if still else self.profile.capability.motion.max_speed}

    def _reply_header(self, msg: CallForProposals | Award) -> dict:
        return dict(msg_id=self.port.new_id(), sender=self.port.me, term=msg.term, team=msg.team, to=msg.sender)

    def busy_for(self, team: str) -> bool:
        """Busy, for the bidding rule: holding body work, or leading teams none of which is ``team`` or
        the team ``team``'s task is a goal of.

        A team leader may still take one goal of its own team, or of a team its own team formed (leaders
        also work: leading takes no body). If ``LEADERS_WORK_BELOW`` is off, only of its own team, and only
        while it leads no other.
        """
        if any(not h.leading for h in self.held):
            return True
        if not LEADERS_WORK_BELOW:
            return any(h.task.id != team for h in self.held)
        return bool(self.held) and not (any(h.task.id == team for h in self.held) or self.leads_parent_of(team))

    def _executing(self) -> Held | None:
        return next((h for h in self.held if not h.leading), None)

    def _start_body(self, h: Held, now: float) -> bool:
        return False

    def _stop_body(self, h: Held, reason: str, now: float) -> None:
        pass

    def holds(self, task_id: str) -> bool:
        return any(h.task.id == task_id for h in self.held)

    # --- manager messages --------------------------------------------------------
    def on_cfp(self, msg: CallForProposals, now: float) -> None:
        if msg.team != "society" and self.authority(msg) is None:
            self.directory.heard_call(msg.sender, msg.team, msg.items, now)  # its leader holds the team's task
        if msg.bidders and self.port.me not in msg.bidders:
            # not for us, but it may offer what we hold: then our copy may be superseded
            offered = {t.id for t in msg.items}
            if any(h.task.id in offered and h.team == msg.team for h in self.held) and self._fresh(msg, remember=False):
                self._release_superseded(msg, now)
            return
        if not self._fresh(msg, remember=False):
            return
        self._release_superseded(msg, now)
        head = self._reply_header(msg)
        known = {t.id: k for t in msg.items for k in (self.known_term(t.id),) if k > 0}
        if known:
            head["known_terms"] = known
        where = self.whereabouts()
        broken = self.broken()
        if broken is not None:  # not a failed round for the manager: the body may be repaired
            self.port.send(Refuse(**head, auction_id=msg.auction_id, reason=f"{UNAVAILABLE}: {broken}", **where),
                           "inbox", msg.sender)
            return
        if self.busy_for(msg.team) and not msg.bid_while_busy:
            self.port.send(Refuse(**head, auction_id=msg.auction_id, reason="busy", **where), "inbox", msg.sender)
            return
        ctx = self._ctx()
        bids, reasons = [], []
        for task in msg.items:
            try:
                why = self.kinds.can_do(ctx, task)
                if why is None:
                    bids.append(Bid(task_id=task.id, price=round(self.kinds.price(ctx, task), 6)))
            except KindRefused as exc:
                why = str(exc)
            if why is not None:
                reasons.append(why)
        if not bids:
            reason = "; ".join(sorted(set(reasons)))[:1000] or "cannot"
            self.port.send(Refuse(**head, auction_id=msg.auction_id, reason=reason, **where), "inbox", msg.sender)
            return
        self.port.send(Propose(**head, auction_id=msg.auction_id, bids=tuple(bids), **where), "inbox", msg.sender)
        self.port.record("bid", msg.term, auction=msg.auction_id, bids={b.task_id: b.price for b in bids})
        # an award or the reject decides it; past the call's deadline and an award's confirmation time, it cannot
        self.open_bids[msg.auction_id] = (msg.sender, now + 2.0 * min(msg.deadline_s, MAX_CALL_S))
        while len(self.open_bids) > MAX_OPEN_BIDS:  # a flood of calls never grows it
            self.open_bids.pop(next(iter(self.open_bids)))

    def _release_superseded(self, msg: CallForProposals, now: float) -> None:
        """A call that offers again a task we hold, in its team, while we wait for our lost manager's
        successor, or from another manager of the team in a newer term (the team was formed again without us:
        our manager was cut off from its parent, which gave the team's task to another): our copy of the work
        stops now (one holder per task). Before, a holder cut off from its silent manager by a partition worked
        on beside the new team's holder until the heal."""
        offered = {t.id for t in msg.items}
        for i in reversed(range(len(self.held))):
            h = self.held[i]
            if h.task.id not in offered or h.team != msg.team:
                continue
            if fence.supersedes(h, msg.team, msg.term, parent=h.manager == msg.sender or self.elected(msg)):
                self._release(i, f"offered again by {msg.sender}: the team formed without us", now)
                # the call acted on what we held: its term is the team's now, and an award of the older instance
                # is stale. Before, at a partition's heal the old leader's supervision sent the part's award again
                # and we took it as new, beside the new team's holder: two leaders of a sweep's part in one team
                # term (seed 594 of 1000), two holders of a crate's part (transport, seed 449)
                self.terms[msg.team] = max(self.terms.get(msg.team, 0), msg.term)

    def on_reject(self, msg: Reject, now: float) -> None:
        """A call closed: the robots it awarded hold work now. If we bid in it and are not named, we lost it
        (a bid binds nobody until an award), so an award we hold back for it may be decided."""
        if self.authority(msg) is not None:
            return
        for robot in msg.awarded:
            self.directory.busy(robot, now)
        bid = self.open_bids.get(msg.auction_id)
        if bid is not None and bid[0] == msg.sender and self.port.me not in msg.awarded:
            del self.open_bids[msg.auction_id]
            self._settle(now)

    def on_award(self, msg: Award, now: float) -> None:
        if msg.to != self.port.me:
            self.port.refuse("not_addressed", msg)  # an award for another robot is never ours to do
            return
        if not self._fresh(msg):
            return
        head = self._reply_header(msg)
        report = self.reports.get((msg.task.id, msg.auction_id)) or self._done(msg.task.id)
        if report is not None:  # our report was lost: say it again
            self._report_again(report, msg.sender, msg.team, msg.term)
            return
        for h in self.held:
            if h.task.id == msg.task.id:  # a repeated award: confirm again, hold once
                if h.manager != msg.sender:  # the goal has a new manager (a successor, an organiser): follow it
                    self.port.record("followed", msg.term, task=h.task.id, manager=msg.sender, previous=h.manager)
                    h.manager, h.team, h.term, h.auction_id = msg.sender, msg.team, msg.term, msg.auction_id
                h.orphaned_at = None
                # the parent's award is our authority again: work our team held back may go out (fence.py)
                back = h.parent_silent or h.awaiting_parent
                h.awaiting_parent = False
                self.port.send(Confirm(**head, auction_id=msg.auction_id, task_id=msg.task.id), "inbox", msg.sender)
                if h.parent_silent:
                    h.parent_silent = False
                    self.port.record("parent_back", msg.term, task=h.task.id, manager=msg.sender)
                if back and self.on_parent_back is not None:
                    self.on_parent_back(h, now)
                return
        successor = self.passed_on.get((msg.task.id, msg.auction_id))
        if successor is not None:  # our old award: the team we led for it is our successor's now
            self.port.send(Decline(**head, auction_id=msg.auction_id, task_id=msg.task.id,
                                   reason=f"{SUPERSEDED}: {successor} leads its team", successor=successor),
                           "inbox", msg.sender)
            return
        bid = self.open_bids.get(msg.auction_id)
        if bid is not None and bid[0] == msg.sender:
            del self.open_bids[msg.auction_id]
        if HOLD_FRACTION > 0.0 and len(self.waiting) < MAX_OPEN_BIDS and (self.waiting or self._others_open(msg, now)):
            # another call we bid in has not decided: wait for it, then keep the award with the greater regret
            if msg.task.id not in self.waiting:
                until = now + min(HOLD_FRACTION * msg.norms.award_timeout_s, MAX_HOLD_S)
                self.wait_until = until if self.wait_until is None else min(self.wait_until, until)
                self.port.record("award_held", msg.term, task=msg.task.id, regret=msg.regret,
                                 open=sorted(self.open_bids))
            self.waiting[msg.task.id] = msg
            self._settle(now)
            return
        self._take(msg, now)

    def _others_open(self, msg: Award, now: float) -> bool:
        return (not self.busy_for(msg.team) or msg.norms.bid_while_busy) and any(
            until > now for aid, (_, until) in self.open_bids.items() if aid != msg.auction_id)

    def _settle(self, now: float) -> None:
        """Decide the awards held back, once no other call we bid in is open (or we waited long enough):
        keep the one whose team loses most without us, decline the rest as committed elsewhere."""
        if not self.waiting:
            self.wait_until = None  # (an award held back may have been withdrawn meanwhile: no wake-up left)
            return
        open_ = any(until > now for _, until in self.open_bids.values())
        if open_ and self.wait_until is not None and now < self.wait_until:
            return
        awards = sorted(self.waiting.values(), key=lambda a: (-a.regret, a.auction_id))
        self.waiting.clear()
        self.wait_until = None
        best, rest = awards[0], awards[1:]
        for other in rest:
            self.port.send(Decline(**self._reply_header(other), auction_id=other.auction_id, task_id=other.task.id,
                                   reason=COMMITTED_ELSEWHERE), "inbox", other.sender)
            self.port.record("declined", other.term, task=other.task.id, reason=COMMITTED_ELSEWHERE,
                             regret=other.regret, kept=best.task.id, kept_regret=best.regret)
        self._take(best, now)

    def _take(self, msg: Award, now: float) -> None:
        """A new award: confirm and begin it, or decline it (busy elsewhere, or the task is not for us)."""
        head = self._reply_header(msg)
        if self.busy_for(msg.team) and not msg.norms.bid_while_busy:
            self.port.send(Decline(**head, auction_id=msg.auction_id, task_id=msg.task.id, reason=COMMITTED_ELSEWHERE),
                           "inbox", msg.sender)
            self.port.record("declined", msg.term, task=msg.task.id, reason=COMMITTED_ELSEWHERE)
            return
        try:
            why = self.kinds.can_do(self._ctx(), msg.task)  # a malformed task is declined, never executed
        except KindRefused as exc:
            why = str(exc)
        if why is not None:
            self.port.send(Decline(**head, auction_id=msg.auction_id, task_id=msg.task.id, reason=why), "inbox", msg.sender)
            return
        done_parts, part_terms = parts_below(msg.task.id, msg.done_parts), terms_below(msg.task.id, msg.part_terms)
        if len(done_parts) < len(set(msg.done_parts)) or len(part_terms) < len(msg.part_terms):
            self.port.refuse("not_a_part", msg)  # parts named that are not the task's: those are ignored
        h = Held(msg.task, msg.sender, msg.team, msg.term, msg.auction_id, msg.price, msg.norms, msg.relations,
                 team_term=msg.team_term, held_since=now, done_parts=done_parts, part_terms=part_terms)
        self.held.append(h)
        self.port.send(Confirm(**head, auction_id=msg.auction_id, task_id=msg.task.id), "inbox", msg.sender)
        self.port.record("confirmed", msg.term, task=msg.task.id, manager=msg.sender, price=msg.price)
        self._begin(h, now)

    def _begin(self, h: Held, now: float) -> None:
        """Lead a team for ``h`` or do it with the body; a plan the kind cannot build fails the task."""
        try:
            h.leading = self.start(h, now)
        except KindRefused as exc:
            self.finished(h.task.id, False, str(exc), {}, now)
            return
        if not h.leading and self._executing() is h:
            self._execute(h, now)

    def _execute(self, h: Held, now: float) -> None:
        """Hand ``h`` to the body, or finish it at once if the body it is about is gone. Before, a slot given
        again after its holder froze as the ring closed went to a robot that chased a captured evader, which the
        world had taken out, until the run timed out (pursuit under a fault every 10 s, seed 9)."""
        target = self.kinds.target(h.task)
        if target is not None and target in self.gone:
            self.port.record("target_gone", h.term, task=h.task.id, target=target)
            self.finished(h.task.id, True, "", {"captured": target}, now)
            return
        self.port.execute(Execute(h.task))

    def on_cancel(self, msg: Cancel, now: float) -> None:
        if msg.to != self.port.me:
            self.port.refuse("not_addressed", msg)
            return
        for i, h in enumerate(self.held):
            # from its manager; or, while we wait for a lost manager's successor, from whoever leads the team now;
            # or from a member of the team in a newer term: its successor, elected where we did not hear it (a
            # partition), that gave our goal to another (we would go on beside the new holder)
            # or, while our hand-over waits for its receipt, from the society's leader we hand over to
            ours = h.manager == msg.sender or h.orphaned_at is not None or (
                msg.term > h.term and self.may_succeed(h.team, msg.sender)) or (h.awaiting_parent and self.elected(msg))
            if h.task.id == msg.task_id and ours and h.team == msg.team:
                if not self._fresh(msg):
                    return
                if h.leading and msg.holder is not None and self.hand_over_again(h, msg, now):
                    return
                self._release(i, f"cancelled: {msg.reason}", now)
                return
        waiting = self.waiting.get(msg.task_id)
        if waiting is not None and waiting.sender == msg.sender and waiting.team == msg.team and self._fresh(msg):
            del self.waiting[msg.task_id]  # withdrawn before we decided
            return
        self.port.drop("not_held", msg)

    def adopt(self, h: Held, now: float) -> None:
        """Hold a task nobody awarded: one this robot found and organises itself."""
        if self.holds(h.task.id):
            return
        self.held.append(h)
        self._begin(h, now)

    def release(self, index: int, reason: str, now: float) -> Held:
        """Give up ``held[index]`` without a report (its organiser changed)."""
        return self._release(index, reason, now)

    def manager_suspected(self, robot: str) -> None:
        """We suspect ``robot``: the teams we lead for what it gave us wait for its award again."""
        for h in self.held:
            if h.manager == robot and h.leading and not h.parent_silent:
                h.parent_silent = True
                self.port.record("parent_silent", h.term, task=h.task.id, manager=robot)

    def manager_lost(self, robot: str, now: float, successor: Callable[[Held], bool] = lambda h: False) -> None:
        """The manager of some held tasks is gone. Where ``successor(held)`` says one will come (the
        society elects a new leader, a team its successor from the replicated state), the work goes on for
        the manager's supervision period and ``ORPHAN_GRACE_S``; the successor's award makes the robot follow
        it. Otherwise the contract is void."""
        for i in reversed(range(len(self.held))):
            h = self.held[i]
            if h.manager != robot:
                continue
            if successor(h):
                h.orphaned_at = now
                self.port.record("manager_lost", h.term, task=h.task.id, manager=robot)
                continue
            self._release(i, f"manager {robot} lost", now, record=False)
            self.port.record("orphaned", h.term, task=h.task.id, manager=robot)

    # --- own execution -------------------------------------------------------------
    def _say_free(self) -> None:
        """Holding nothing any more: say where we are, so that calls find us (nobody goes on believing us
        busy). After the report that freed us, if there is one."""
        if not self.held and self.body.pose is not None and self.broken() is None:
            self.port.send(Free(msg_id=self.port.new_id(), sender=self.port.me, term=0, **self.whereabouts()))

    def _release(self, index: int, abort_reason: str | None, now: float, record: bool = True,
                 free: bool = True) -> Held:
        """Stop holding ``held[index]``; with an ``abort_reason`` its work stops (and, if ``record``,
        a ``released`` event says why; callers that record their own event pass False). Callers that send
        a report next pass ``free=False`` and say they are free after it."""
        was_executing = self._executing() is self.held[index]
        h = self.held.pop(index)
        if free:
            self._say_free()
        if abort_reason is not None and record:
            self.port.record("released", h.term, task=h.task.id, reason=abort_reason)
        if abort_reason is not None:
            if h.leading:
                self.stop(h, abort_reason, now)
            elif was_executing:
                self.port.execute(Abort(h.task.id, abort_reason))
        if was_executing:
            nxt = self._executing()
            if nxt is not None:
                self._execute(nxt, now)
        return h

    def finished(self, task_id: str, ok: bool, reason: str, result: dict, now: float) -> None:
        """The body finished (or failed) the head task; report it to its manager."""
        for i, h in enumerate(self.held):
            if h.task.id == task_id:
                break
        else:
            return
        h = self._release(i, None, now, free=False)
        head = dict(msg_id=self.port.new_id(), sender=self.port.me, term=h.term, team=h.team, to=h.manager)
        if ok:
            self.income += h.price
            self._report(h, Done(**head, task_id=task_id, result=result))
            self.port.record("done", h.term, task=task_id, income=h.price)
        else:
            self._report(h, Failure(**head, task_id=task_id, reason=reason))
            self.port.record("failed", h.term, task=task_id, reason=reason)
        self._say_free()

    def _done(self, task_id: str) -> Done | None:
        """Our done of ``task_id`` under any award: a task done is not done again, whoever awards it now (a
        team's successor holds its task under the award the lost leader had; the parent's award of it, after
        the done was lost, named its own auction: the successor took the task again and formed a second team
        for it in a term the team had meanwhile, in the sweep under a fault every 10 s)."""
        return next((r for (t, _), r in reversed(self.reports.items()) if t == task_id and r.kind == "done"), None)

    def _report_again(self, report: Done | Failure | Withdraw, to: str, team: str, term: int) -> None:
        """A report that was lost, to whoever manages the goal now (in its team and term)."""
        again = report.model_copy(update={"msg_id": self.port.new_id(), "to": to, "term": term, "team": team})
        self.port.send(again, "inbox", to)

    def _report(self, h: Held, msg: Done | Failure | Withdraw) -> None:
        self.reports[(h.task.id, h.auction_id)] = msg
        while len(self.reports) > 256:
            self.reports.popitem(last=False)
        self.port.send(msg, "inbox", h.manager)

    def broken(self) -> str | None:
        """Why the body cannot work now (an actuator fault, a flat battery), or None."""
        if not self.body.actuator_ok:
            return "actuator fault"
        if self.body.battery <= LOW_BATTERY:
            return "battery low"
        return None

    def update_body(self, pose: tuple[float, float], battery: float, actuator_ok: bool, now: float) -> None:
        """New sensing. A robot that broke down withdraws from the body work it holds (step 7).

        The teams it leads stay led: leading takes no body, only the radio, and a team given back for a
        broken wheel would cancel every member's work below it. Its own share of a team it leads is body
        work like any other: withdrawn to its manager (itself), which awards it again."""
        last = self.body.pose
        self._idle_moving = not self.held and last is not None and (
            abs(pose[0] - last[0]) > STILL_M or abs(pose[1] - last[1]) > STILL_M)
        was_broken = self.broken() is not None and last is not None
        self.body = BodyState(pose, battery, actuator_ok)
        self.directory.own_pose = pose
        why = self.broken()
        if why is not None and any(not h.leading for h in self.held):
            self.withdraw_body_work(why, now)
        elif why is None and was_broken:
            self.port.record("repaired", 0)
            self._say_free()  # repaired: the calls it refused may wait for it

    def withdraw(self, task_id: str, reason: str, now: float) -> None:
        """Give one held task back to its manager (step 7): it is auctioned again, not a failed round."""
        for i, h in enumerate(self.held):
            if h.task.id == task_id:
                break
        else:
            return
        h = self._release(i, f"withdrew: {reason}", now, record=False, free=False)
        head = dict(msg_id=self.port.new_id(), sender=self.port.me, term=h.term, team=h.team, to=h.manager)
        self._report(h, Withdraw(**head, task_id=h.task.id, reason=reason))
        self.port.record("withdrew", h.term, task=h.task.id, reason=reason)
        self._say_free()

    def withdraw_body_work(self, reason: str, now: float) -> None:
        """Give back every held task that is not led (step 7)."""
        while (i := next((i for i, h in enumerate(self.held) if not h.leading), None)) is not None:
            h = self._release(i, f"withdrew: {reason}", now, record=False, free=False)
            head = dict(msg_id=self.port.new_id(), sender=self.port.me, term=h.term, team=h.team, to=h.manager)
            self._report(h, Withdraw(**head, task_id=h.task.id, reason=reason))
            self.port.record("withdrew", h.term, task=h.task.id, reason=reason)
        self._say_free()

    def handle_timer(self, now: float) -> None:
        for aid in [a for a, (_, until) in self.open_bids.items() if until <= now]:
            del self.open_bids[aid]
        self._settle(now)
        for i in reversed(range(len(self.held))):
            h = self.held[i]
            if h.orphaned_at is not None and now >= self._orphan_until(h):
                self._release(i, f"manager {h.manager} lost, no successor", now, record=False)
                self.port.record("orphaned", h.term, task=h.task.id, manager=h.manager)

    @staticmethod
    def _orphan_until(h: Held) -> float:
        assert h.orphaned_at is not None
        return h.orphaned_at + h.norms.supervise_s + ORPHAN_GRACE_S

    def next_timer(self) -> float | None:
        times = [self._orphan_until(h) for h in self.held if h.orphaned_at is not None]
        if self.wait_until is not None:
            times.append(self.wait_until)
        if self.open_bids:
            times.append(min(until for _, until in self.open_bids.values()))
        return min(times, default=None)

    def team_state(self, state: TeamState, now: float) -> None:
        """A fresh state of a team we hold work in, from that work's manager: a goal it names as another
        robot's is not ours any more (its cancel was lost: we were cut off, or frozen past the supervision
        asks). Not within ``STATE_SETTLE_S`` of our confirm: a state sent before our award may come after it."""
        records = {g.task.id: g for g in state.goals}
        for r in state.goals:
            report = self.reports.get((r.task.id, r.auction_id)) if r.holder == self.port.me else None
            if report is not None and report.kind == "done" and r.state in ("awarded", "confirmed") \
                    and report.team == state.team:
                # the team's state still waits for what we did: our done was lost (its manager was cut off or
                # frozen when it left). Before, a new team for the task did the work again: a capture ring
                # closed while its leader's radio was cut was called for anew, and the evader got away
                self._report_again(report, state.sender, state.team, state.term)
        for i in reversed(range(len(self.held))):
            h = self.held[i]
            r = records.get(h.task.id)
            if h.team != state.team or h.manager != state.sender or h.term > state.term or r is None:
                continue
            if r.holder not in (None, self.port.me) and r.state in ("awarded", "confirmed") \
                    and now - h.held_since >= STATE_SETTLE_S:
                self._release(i, f"held by {r.holder} in the state of team {state.team}", now)

    def superseded(self, team: str, state, now: float) -> None:
        """We led ``team`` and a successor leads it now (``state``, its TeamState): the team's task is the
        successor's (no report: the successor reports it); our own share of the team follows the successor
        if its state still counts us as the holder, else it stops."""
        holders = {g.task.id: g.holder for g in state.goals}
        for i in reversed(range(len(self.held))):
            h = self.held[i]
            if h.task.id == team:  # no abort: the team goes on under the successor
                self.passed_on[(h.task.id, h.auction_id)] = state.sender
                while len(self.passed_on) > MAX_PASSED_ON:
                    self.passed_on.popitem(last=False)
                self._release(i, None, now)
                self.port.record("released", h.term, task=team, reason=f"superseded: {state.sender} leads the team")
            elif h.team == team and holders.get(h.task.id) == self.port.me:
                h.manager, h.term = state.sender, state.term
                self.terms[team] = max(self.terms.get(team, 0), state.term)
                self.port.record("followed", state.term, task=h.task.id, manager=state.sender, previous=self.port.me)
            elif h.team == team:
                self._release(i, f"superseded: {state.sender} leads the team in term {state.term}", now)

    def take_over(self, h: Held) -> None:
        """Hold a team's task as its elected successor (its team is already formed)."""
        if not self.holds(h.task.id):
            h.leading = True
            self.held.append(h)
