"""Formation, the paper's steps 3, 4, 8 and 9: a robot that cannot do a task alone leads a team for it.

A confirmed task's kind is asked for a plan (through the guard): none, and the
robot does it with its body; a plan, and the robot becomes the team's leader:
a :class:`Manager` for the team auctions the subtasks (the second round of
bidding), and winners whose subtasks decompose again lead the next level.
A team reports up when its goals are final; a failed team re-decomposes
``MAX_REPLANS`` times before it reports the failure to the level above.
"""

from __future__ import annotations

import zlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

from schemas import CallForProposals, Cancel, CooperativeRobot, Handover, Norms, Relation, TeamState

from ..kinds.base import Plan
from . import fence
from .contractor import Contractor, Held
from .manager import FINAL, MAX_TERM_AHEAD, GoalState, Manager, fresh_team_term, parts_below
from .outbox import Outbox
from .plugins import KindGuard, KindRefused

MAX_REPLANS = 1  #: a failed team re-decomposes its task this many times before it reports failure up
#: finished teams a robot keeps (in its organisation view, and their managers for late messages);
#: older ones are forgotten, so a long-lived society's robots do not grow without bound
KEEP_FINISHED_TEAMS = 16


@dataclass
class Team:
    """A team this robot leads: the task it decomposed and the plan."""

    held: Held
    plan: Plan
    reported: bool = False
    attempt: int = 0  #: re-decompositions so far
    sent_version: int = -1  #: the manager's version last replicated to the members
    sent_to: frozenset[str] = frozenset()  #: who got it: a member dropped from the team is told once more
    next_beat: float = 0.0  #: when the team's state is sent again even if unchanged (its heartbeat)
    #: as an elected successor: the leader we replaced (told our state while it lives, so that a frozen
    #: one that resumes steps down), and the hand-over re-sent to the parent until the parent answers
    previous: str | None = None
    handover: Handover | None = None
    #: every robot our state ever named a member (who may be elected our successor)
    known: frozenset[str] = frozenset()


class Formation:
    """The teams one robot leads. ``managers`` is the robot's table of managers by team id (shared with
    the node, which routes replies by it); ``contractor`` is set once it exists."""

    def __init__(self, port: Outbox, profile: CooperativeRobot, kinds: KindGuard, managers: dict[str, Manager],
                 alive: set[str], heartbeat_s: float = 1.0) -> None:
        self.port = port
        self.profile = profile
        self.kinds = kinds
        self.managers = managers
        self.alive = alive
        self.heartbeat_s = heartbeat_s
        self.contractor: Contractor | None = None
        #: told when this robot starts leading a team in a term (the node forgets older replicas of it)
        self.on_lead: Callable[[str, int], None] = lambda team, term: None
        #: the highest term of a team this robot heard of as a member (its replicas)
        self.known_term: Callable[[str], int] = lambda team: 0
        #: who manages a held task's team now, and in which term (the society's team: its current leader)
        self.parent_of: Callable[[Held], tuple[str | None, int]] = lambda h: (h.manager, h.term)
        self.teams: dict[str, Team] = {}  #: teams this robot leads, by team id (= the decomposed task's id)
        self._finished: OrderedDict[str, None] = OrderedDict()  #: reported teams, oldest first
        #: those not yet reported up, checked after every input (a dict: ordered, so runs repeat)
        self._open: dict[str, None] = {}

    def start_task(self, held: Held, now: float) -> bool:
        """A confirmed task: do it alone (False), or decompose it and lead a team (True).

        Raises:
            KindRefused: the kind cannot plan it (the task fails with that reason).
        """
        plan = self.kinds.plan(held.task, self.profile)
        if plan is None:
            return False
        team_id = held.task.id
        norms = held.norms.combine(plan.norms) if plan.norms is not None else held.norms
        # above every earlier team for this task: the parent's word, and what this robot itself has seen
        assert self.contractor is not None
        earlier = self.managers.get(team_id)  # an earlier instance we led (dissolved, or re-awarded to us)
        # (and above the terms its old instance's successor election may take: fresh_team_term)
        term = max(held.team_term, fresh_team_term(self.contractor.terms.get(team_id, 0)),
                   fresh_team_term(self.known_term(team_id)), fresh_team_term(earlier.term) if earlier is not None else 0)
        # what an earlier team for the task did, and how far its parts' teams went (the award's word, and our own
        # earlier instance's)
        done, terms = held.done_parts, dict(held.part_terms)
        if earlier is not None:
            done = parts_below(team_id, done | {g.task.id for g in earlier.goals.values() if g.state is GoalState.DONE}
                               | {p for g in earlier.goals.values() for p in g.done_parts})
            for g in earlier.goals.values():
                for k, v in [(g.task.id, g.team_term), *g.part_terms.items()]:
                    terms[k] = max(terms.get(k, 0), v)
        m = self._manager(team_id, term, norms, plan.relations, held)
        self.teams[team_id] = Team(held, plan)
        self.on_lead(team_id, term)
        self._open[team_id] = None
        self.port.record("team_formed", term, team=team_id, level=held.task.level + 1,
                         goals=[t.id for t in plan.subtasks], parent=held.manager, award=held.auction_id,
                         done_before=sorted(t.id for t in plan.subtasks if t.id in done))
        # no earlier team for this task anywhere we could know of
        first = term == 1 and earlier is None and not done and not terms
        for sub in plan.subtasks:
            if sub.id in done:
                m.done_before(sub, now)  # an earlier team for the task did it: not again
            else:
                m.add_goal(sub, now, announce=False, fresh=first, done_parts=done, part_terms=terms)
        m.handle_timer(now)  # one call for every goal of the new team
        return True

    def stop_team(self, held: Held, reason: str, now: float) -> None:
        """The team's task ended early: release every member, and end their replicas of the team with its
        final state (every goal failed). A member whose part was done kept the replica of a dissolved team;
        when a new instance of the team was formed and this leader went silent, it stood for the old one in
        the term of the new: two leaders of the team in one term."""
        team_id = held.task.id
        team, m = self.teams.get(team_id), self.managers.get(team_id)
        if team is not None and m is not None:
            m.cancel_all(reason, now)
            team.next_beat = now
            self.publish(now, only=team_id)
        self.teams.pop(team_id, None)
        self._open.pop(team_id, None)
        self.managers.pop(team_id, None)
        if team is None or m is None:
            return
        self.port.record("team_dissolved", m.term, team=team_id, reason=reason)

    def _staff_deadline(self, team_id: str, m: Manager) -> float | None:
        """When the team gives its task back for want of robots (staggered per team, so that teams holding
        each other's robots do not all let go and form again at the same moment)."""
        since = m.waiting_since()
        if since is None:
            return None
        return since + m.norms.staff_wait_s * (1.0 + (zlib.crc32(team_id.encode()) % 8) / 8.0)

    def close_teams(self, now: float) -> bool:
        """Report each finished team to the level above; True if anything changed (step 8, and 9).

        A team that cannot staff a goal within its staff deadline gives its task back (a withdrawal:
        the level above auctions it again later, when robots are free) and releases its members.
        """
        assert self.contractor is not None
        changed = False
        for team_id in list(self._open):
            m = self.managers.get(team_id)
            due = self._staff_deadline(team_id, m) if m is not None else None
            team = self.teams[team_id]
            if due is not None and now >= due and not team.reported:
                self.port.record("team_understaffed", m.term, team=team_id, attempt=team.attempt)
                changed = True
                goals = [m.goals[t.id] for t in team.plan.subtasks if t.id in m.goals]
                begun = any(g.holder is not None or g.state in FINAL for g in goals)
                if not begun and team.attempt < MAX_REPLANS and self._replan(team, m, {}, now, fewer=True):
                    continue  # step 9: a plan that needs fewer robots (only before any part began: it starts over)
                if self._serialise(team, m, now):
                    continue  # step 9: parallel parts done one after another, by the robots there are
                if any(g.holder is not None and g.state not in FINAL for g in goals):
                    m.restart_staff_clock(now)  # its own holders take the rest as they finish: nothing under way is lost
                    continue
                self.contractor.withdraw(team_id, "cannot staff its team: its goals wait for robots held elsewhere",
                                         now)
        for team_id in list(self._open):
            team = self.teams[team_id]
            m = self.managers.get(team_id)
            goals = [m.goals[t.id] for t in team.plan.subtasks if t.id in m.goals] if m is not None else []
            if m is None or team.reported or not goals or not all(g.state in FINAL for g in goals):
                continue
            failed = {g.task.id: g.reason for g in goals if g.state is GoalState.FAILED}
            changed = True
            if failed and team.attempt < MAX_REPLANS and self._replan(team, m, failed, now):
                continue
            team.reported = True
            team.next_beat = now  # the members hear the final state, then forget the team
            self.publish(now, only=team_id)
            self._open.pop(team_id, None)
            self._forget_old(team_id)
            if failed:
                self.port.record("team_failed", m.term, team=team_id, failed=failed)
                why = "; ".join(f"{k}: {v}" for k, v in sorted(failed.items()))
                self.contractor.finished(team_id, False, f"subtasks failed ({why})"[:1000], {}, now)
            else:
                self.port.record("team_done", m.term, team=team_id, income=sum(m.income.values()))
                self.contractor.finished(team_id, True, "", {"subtasks": len(goals)}, now)
        return changed

    def _serialise(self, team: Team, m: Manager, now: float) -> bool:
        """Turn the team's parallel parts into a sequence (the paper: sequence tasks may go to the same
        robot), those under way first; False if nothing is parallel any more."""
        if not any(r.kind == "parallel" for r in m.relations):
            return False
        open_goals = [m.goals[t.id] for t in team.plan.subtasks if t.id in m.active]
        order = sorted(open_goals, key=lambda g: g.state is GoalState.PENDING)  # stable: plan order kept
        chain = tuple(Relation(kind="sequence", a=x.task.id, b=y.task.id) for x, y in zip(order, order[1:]))
        m.relations = tuple(r for r in m.relations if r.kind != "parallel") + chain
        m.restart_staff_clock(now)
        m.version += 1
        self.port.record("serialised", m.term, team=team.held.task.id, order=[g.task.id for g in order])
        return True

    def _replan(self, team: Team, m: Manager, failed: dict[str, str], now: float, fewer: bool = False) -> bool:
        """Step 9: decompose the task again (fresh goals); False if the kind has no other plan (or, with
        ``fewer``, none with fewer subtasks: then the team's open goals are given up for the new plan)."""
        try:
            plan = self.kinds.plan(team.held.task, self.profile, team.attempt + 1)
        except KindRefused:
            return False
        if plan is None or {t.id for t in plan.subtasks} & set(m.goals):
            return False
        if fewer:
            if len(plan.subtasks) >= len(team.plan.subtasks):
                return False
            m.cancel_all("re-decomposed: too few robots for the team", now)
        team.attempt += 1
        team.plan = plan
        m.relations = plan.relations
        self.port.record("replanned", m.term, team=team.held.task.id, attempt=team.attempt,
                         goals=[t.id for t in plan.subtasks], failed=sorted(failed))
        for sub in plan.subtasks:
            m.add_goal(sub, now, announce=False)
        m.handle_timer(now)
        return True

    # --- replication and succession -------------------------------------------------------
    def publish(self, now: float, only: str | None = None) -> None:
        """Send each open team's state to its members and its parent manager when it changed, and every
        ``heartbeat_s`` anyway: members that stop hearing it elect a successor from it."""
        for team_id in ([only] if only is not None else list(self._open)):
            team, m = self.teams[team_id], self.managers.get(team_id)
            if m is None or (m.version == team.sent_version and now < team.next_beat):
                continue
            team.sent_version, team.next_beat = m.version, now + self.heartbeat_s
            h = team.held
            self._send_handover(team)
            members = sorted({g.holder for g in m.goals.values() if g.holder is not None} | {self.port.me})
            goals = m.records()
            told, team.sent_to = team.sent_to, frozenset(members) | {h.manager}
            team.known |= frozenset(members)
            previous = {team.previous} if team.previous is not None else set()
            # to ourselves only as our own parent manager (the society leader leading a team of its own)
            ours = {self.port.me} if h.manager == self.port.me else set()
            # and to every former member: one whose goal went to another while it was cut off (its cancel
            # lost) learns from the state that it is not its goal any more, and stops (else it works on beside
            # the new holder, in a sweep under a partition)
            former = team.known - team.sent_to
            for to in sorted((team.sent_to | told | previous | former) - {self.port.me} | ours):
                if to not in self.alive:
                    continue
                self.port.send(TeamState(
                    msg_id=self.port.new_id(), sender=self.port.me, term=m.term, team=team_id, to=to,
                    version=m.version, task=h.task, parent=h.manager, parent_team=h.team, parent_term=h.term,
                    auction_id=h.auction_id, price=h.price, goals=goals, relations=m.relations, norms=m.norms,
                    members=tuple(members), parent_waits=h.orphaned_at is not None or h.parent_silent), "inbox", to)

    def _send_handover(self, team: Team) -> None:
        """Tell the parent manager (as it is now: a lost society leader's successor) that we hold the team's
        task; again on every heartbeat until its award (the receipt) makes the contractor follow it."""
        h = team.held
        if team.handover is None or not h.awaiting_parent:
            team.handover = None
            return
        parent, term = self.parent_of(h)
        if parent is None or (parent not in self.alive and parent != self.port.me):
            return  # the parent's successor is not known yet: the next heartbeat tries again
        team.handover = team.handover.model_copy(update={"msg_id": self.port.new_id(), "to": parent, "term": term})
        self.port.send(team.handover, "inbox", parent)

    def hand_over_again(self, held: Held, cancel: Cancel, now: float) -> bool:
        """Our parent's manager cancels the team's task we hold as an elected successor, naming the leader we
        replaced as its holder: it never accepted our hand-over (a new society leader, whose book names our
        predecessor, heard our confirm as a stranger's). Hand the task over to it again, instead of letting the
        team go (that dissolved a successor's whole tree while its predecessor stepped down for it: two trees,
        simulated sweep with a partition, seed 57). False if the named holder is not our predecessor."""
        team = self.teams.get(held.task.id)
        m = self.managers.get(held.task.id)
        if team is None or m is None or team.previous is None or cancel.holder != team.previous:
            return False
        held.manager, held.term, held.awaiting_parent = cancel.sender, cancel.term, True
        team.handover = Handover(msg_id=self.port.new_id(), sender=self.port.me, term=cancel.term, team=cancel.team,
                                 to=cancel.sender, task_id=held.task.id, previous=team.previous, team_term=m.term)
        self.port.record("handover_again", m.term, team=held.task.id, parent=cancel.sender, previous=team.previous)
        self._send_handover(team)
        return True

    def member_up(self, robot: str, now: float) -> None:
        """A robot (re)appeared: a leader we replaced hears our state at once (it steps down)."""
        for team_id in self._open:
            if self.teams[team_id].previous == robot:
                self.teams[team_id].next_beat = now

    def parent_calls(self, msg: CallForProposals, now: float) -> None:
        """A call for the task of a team we took over, from its parent team in a newer term: the parent's
        own leader was lost too (one robot led both), and this is its successor, auctioning the task it
        found without a live holder. Our hand-over goes to it now (it takes the task out of the call);
        we had no way to know it before. Only a live, unsuspected caller, for our parent team, in a term
        at least the parent's we know."""
        assert self.contractor is not None
        if msg.team == "society" or msg.sender not in self.alive or msg.sender in self.contractor.directory.suspected:
            return
        offered = {t.id for t in msg.items}
        for team_id in self._open:
            team = self.teams[team_id]
            h = team.held
            if team.handover is None or not h.awaiting_parent or h.task.id not in offered or h.team != msg.team \
                    or h.manager == msg.sender or msg.term < h.term:
                continue
            self.port.record("parent_found", msg.term, team=team_id, parent=msg.sender, previous=h.manager)
            h.manager, h.term = msg.sender, msg.term
            self._send_handover(team)

    def parent_changed(self, now: float) -> None:
        """The society has a new leader: hand-overs waiting for it go out at once."""
        for team_id in self._open:
            if self.teams[team_id].handover is not None:
                self.teams[team_id].next_beat = now

    def step_down(self, state: TeamState, now: float) -> bool:
        """A successor leads our team in a newer term (we were frozen or cut off and were replaced): stop
        leading it without undoing the successor's work. Awards of ours that the successor does not know
        (made while we were cut off) are cancelled; our own share follows the successor if it still counts us
        as its holder, else stops. False if ``state`` does not come from a robot that may succeed us."""
        assert self.contractor is not None
        team_id = state.team
        team, m = self.teams.get(team_id), self.managers.get(team_id)
        if team is None or m is None or team_id not in self._open or state.term <= m.term:
            return False
        if (state.sender not in team.known or state.auction_id != team.held.auction_id
                or state.term > m.term + MAX_TERM_AHEAD):
            # not one of our members, not our award, or a term no election could have reached yet
            self.port.refuse("not_successor", state)
            return False
        holders = {g.task.id: g.holder for g in state.goals}
        for goal in m.active.values():
            holder = goal.holder
            if holder is None or holder == self.port.me or holders.get(goal.task.id) == holder:
                continue
            if goal.state in (GoalState.AWARDED, GoalState.CONFIRMED):
                m.cancel_one(goal, f"superseded: {state.sender} leads the team in term {state.term}", now)
        self.teams.pop(team_id)
        self._open.pop(team_id, None)
        self.managers.pop(team_id)
        self.port.record("stepped_down", m.term, team=team_id, successor=state.sender, successor_term=state.term)
        self.contractor.superseded(team_id, state, now)
        return True

    def next_timer(self) -> float | None:
        times = [self.teams[t].next_beat for t in self._open]
        times += [d for t in self._open if t in self.managers
                  for d in (self._staff_deadline(t, self.managers[t]),) if d is not None]
        return min(times, default=None)

    def take_over(self, state: TeamState, term: int, now: float) -> None:
        """Lead ``state``'s team as its elected successor, in ``term``: the members keep their work (each
        gets its award again from us and follows), the lost leader's own share is auctioned again, and the
        parent manager is asked to let us hold the team's task (a hand-over, not a new auction)."""
        assert self.contractor is not None
        team_id = state.team
        held = Held(state.task, state.parent, state.parent_team, state.parent_term, state.auction_id, state.price,
                    state.norms, leading=True)
        m = self._manager(team_id, term, state.norms, state.relations, held, elected_at=now)
        handover = Handover(msg_id=self.port.new_id(), sender=self.port.me, term=state.parent_term,
                            team=state.parent_team, to=state.parent, task_id=state.task.id,
                            previous=state.sender, team_term=term)
        self.teams[team_id] = Team(held, Plan(tuple(g.task for g in state.goals), state.relations),
                                   previous=state.sender, handover=handover)
        self._open[team_id] = None
        self.on_lead(team_id, term)
        held.awaiting_parent = True
        self.contractor.take_over(held)
        self.port.record("team_elected", term, team=team_id, leader=self.port.me, previous=state.sender,
                         level=state.task.level + 1, award=state.auction_id)
        m.load(state.goals, state.sender, now)
        self._send_handover(self.teams[team_id])
        m.handle_timer(now)

    def _manager(self, team_id: str, term: int, norms: Norms, relations: tuple[Relation, ...], held: Held,
                 elected_at: float | None = None) -> Manager:
        """The manager of a team we lead for ``held``: it gives work anew only under the parent's authority
        (``fence.may_give``); ``elected_at``: when we took the team over as a successor (s, core clock)."""
        assert self.contractor is not None
        m = Manager(self.port, team_id, term, norms, relations, directory=self.contractor.directory)
        m.members = set(self.alive)
        m.may_give = lambda now: fence.may_give(held, elected_at, now)
        self.managers[team_id] = m
        return m

    def ask_parent(self, robot: str, now: float) -> None:
        """``robot`` is heard again: each team we lead for work it gave us, waiting for its award, sends its
        state now (it says ``parent_waits``: the award comes back, or a cancel if the task went to another)."""
        for team_id in self._open:
            team = self.teams[team_id]
            if team.held.manager == robot and team.held.parent_silent:
                team.next_beat = min(team.next_beat, now)

    def _forget_old(self, finished: str) -> None:
        """Keep the ``KEEP_FINISHED_TEAMS`` most recently finished teams; drop the rest entirely."""
        self._finished[finished] = None
        while len(self._finished) > KEEP_FINISHED_TEAMS:
            old, _ = self._finished.popitem(last=False)
            if old in self._open:  # re-opened since (a resubmitted task): still live
                continue
            self.teams.pop(old, None)
            self.managers.pop(old, None)
