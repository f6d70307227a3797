"""The horizontal web: cooperation between sibling team leaders (the paper's relation C of a ROS).

The vertical relation is control (a manager awards, its holders report); this is the horizontal
one, between the leaders of the goals one manager gave out (siblings: one ``group``, the team
that called for their tasks). They talk peer to peer, never through their parent:

* every leader broadcasts its load (``web_load``) when it changes, at most once per
  ``policy.period_s``: how many of its parts wait for robots (a team that could not staff its
  parallel parts ran them in sequence: ``Formation._serialise``), the work in them (s, by
  their routes), and, once its own goals are all done, the idle members it offers (the robots
  that did its goals and are free again, itself included);
* a leader whose parts wait asks a sibling that offers robots for as many as those parts need
  (``web_borrow``), for the parts that would otherwise wait for at least ``cost_threshold_s`` of
  work ahead of them in the sequence (the norm's cost threshold), at most once per ``cooldown_s``;
* the lender grants those still idle (``web_lend``): they leave its roster first (it never
  offers them again within ``min_stay_s``), then the borrower takes its waiting parts out of the
  sequence, as many as the robots lent can staff (at least one), and calls for them: a robot
  joins the borrower's team by the contract net's own award, never by the web. A borrowed robot
  is not offered on by its borrower within ``min_stay_s`` either (no thrash).

So the web changes only which goals a team calls for, and when: who holds what is still decided
by calls, bids, awards and confirmations, and every invariant of those holds with it on. Every
move is a history event: ``web_asked``, ``web_lent``, ``web_borrowed``, ``web_refused``.
Sans-IO: messages and ``now`` in, messages and one timer out; nothing happens unless
``policy.enabled``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import TYPE_CHECKING

from schemas import CooperativeRobot, Relation, Task, WebBorrow, WebLend, WebLoad, WebPolicy
from schemas.web import MAX_WEB_ROBOTS

from ..cost import route_time
from .directory import HEARSAY_BUSY_S, Directory
from .manager import GoalState, Manager
from .outbox import Outbox
from .plugins import KindGuard, KindRefused

if TYPE_CHECKING:
    from .contractor import Contractor
    from .formation import Formation, Team

WEB_KINDS = frozenset({"web_load", "web_borrow", "web_lend"})
#: siblings' offers a robot keeps (the newest per team; the oldest are forgotten)
MAX_OFFERS = 256
#: leaves counted in one part's need at most (a part's plan is walked this deep and no further)
MAX_NEED = 64
#: robots remembered as lent or borrowed at most
MAX_MOVES = 1024
#: tasks whose need and work are kept (a long-lived society's tasks never grow them beyond)
MAX_CACHED = 4096


class Web:
    """The cooperation relation of the teams this robot leads, with their siblings' leaders."""

    def __init__(self, port: Outbox, policy: WebPolicy, formation: "Formation", managers: dict[str, Manager],
                 contractor: "Contractor", directory: Directory, kinds: KindGuard, profile: CooperativeRobot) -> None:
        self.port = port
        self.policy = policy
        self.formation = formation
        self.managers = managers
        self.contractor = contractor
        self.directory = directory
        self.kinds = kinds
        self.profile = profile
        #: sibling team -> its leader's last load, and when we heard it (core clock, s)
        self.offers: OrderedDict[str, tuple[WebLoad, float]] = OrderedDict()
        self.lent: OrderedDict[str, float] = OrderedDict()  #: robot we lent -> when
        self.borrowed: OrderedDict[str, float] = OrderedDict()  #: robot we borrowed -> when
        self.last_borrow: dict[str, float] = {}  #: our team -> when it last asked
        self.asking: dict[str, float] = {}  #: our team -> until when its ask waits for an answer
        self._sent: dict[str, tuple[tuple, float]] = {}  #: our team -> (load last broadcast, when)
        self._due: float | None = None
        self._need: dict[str, int] = {}
        self._work: dict[str, float] = {}

    # --- what a team's load is -------------------------------------------------------
    def waiting(self, team: "Team", m: Manager) -> list:
        """The team's pending goals held back by the sequence its serialisation added, in chain order."""
        added = [r for r in m.relations if r.kind == "sequence" and r not in team.plan.relations]
        blocked = {r.b for r in added if (p := m.goals.get(r.a)) is not None and p.state is not GoalState.DONE}
        return [m.goals[t] for t in _chain(added) if t in blocked and m.goals[t].state is GoalState.PENDING]

    def worth(self, team: "Team", m: Manager) -> list:
        """The waiting goals worth moving robots for (the norm's cost threshold): each would otherwise wait for
        at least ``cost_threshold_s`` of work ahead of it in the sequence (s, by routes), in chain order."""
        added = [r for r in m.relations if r.kind == "sequence" and r not in team.plan.relations]
        waiting = {g.task.id: g for g in self.waiting(team, m)}
        out, ahead = [], 0.0
        for t in _chain(added):
            g = m.goals.get(t)
            if g is None or g.state is GoalState.DONE:
                continue
            if t in waiting and ahead >= self.policy.cost_threshold_s:
                out.append(g)
            ahead += self.work_s(g.task)
        return out

    def need(self, task: Task) -> int:
        """Robots ``task`` can use at once: the leaves of its plan (1 if done alone), at most ``MAX_NEED``."""
        if task.id not in self._need:
            if len(self._need) >= MAX_CACHED:
                self._need.clear()
            self._need[task.id] = min(MAX_NEED, sum(1 for _ in self._leaves(task, MAX_NEED)))
        return self._need[task.id]

    def work_s(self, task: Task) -> float:
        """s of work in ``task``: the routes of its leaves at this robot's speed (0 if a kind cannot say)."""
        if task.id not in self._work:
            if len(self._work) >= MAX_CACHED:
                self._work.clear()
            total = 0.0
            for leaf in self._leaves(task, MAX_NEED):
                try:
                    route = self.kinds.route(leaf)
                    total += route_time(route[0], route, self.profile.capability.motion) if route else 0.0
                except (KindRefused, ValueError):
                    pass
            self._work[task.id] = total
        return self._work[task.id]

    def _leaves(self, task: Task, most: int):
        todo, n = [task], 0
        while todo and n < most:
            t = todo.pop(0)
            try:
                plan = self.kinds.plan(t, self.profile)
            except KindRefused:
                plan = None
            if plan is None:
                n += 1
                yield t
            else:
                todo.extend(plan.subtasks)

    def idle(self, team: "Team", m: Manager, now: float) -> tuple[str, ...]:
        """The members a team that ran out of work offers (none of its goals waits for a robot any more, though
        some may still be under way): who did its goals (and its leader, once it holds nothing) and is free
        now, less the robots lent or borrowed within the minimum stay."""
        if any(g.state in (GoalState.PENDING, GoalState.ANNOUNCED) for g in m.active.values()):
            return ()
        stay = self.policy.min_stay_s
        out = set()
        done = {g.holder for g in m.goals.values() if g.holder is not None and g.state is GoalState.DONE}
        held = {g.holder for g in m.active.values() if g.state is not GoalState.DONE}
        for r in (done - held) | {self.port.me}:
            if now - self.lent.get(r, -math.inf) < stay or now - self.borrowed.get(r, -math.inf) < stay:
                continue
            if r == self.port.me:
                if not self.contractor.held:
                    out.add(r)
                continue
            k = self.directory.known.get(r)
            if r in self.directory.suspected or (self.directory.members is not None and r not in self.directory.members):
                continue
            if k is None or k.busy_since is None or now - k.busy_since > HEARSAY_BUSY_S:
                out.add(r)
        return tuple(sorted(out))[:MAX_WEB_ROBOTS]

    # --- the core's entry points -------------------------------------------------------
    def publish(self, now: float) -> None:
        """After every input: broadcast each led team's load if it changed (rate-limited), and ask a sibling
        for robots where parts wait."""
        if not self.policy.enabled:
            return
        self._due = None
        for team_id, team in list(self.formation.teams.items()):
            m = self.managers.get(team_id)
            if m is None:
                continue
            waiting = [] if team.reported else self.waiting(team, m)
            load = (team.held.team, len(waiting), round(sum(self.work_s(g.task) for g in waiting), 3),
                    self.idle(team, m, now))
            last = self._sent.get(team_id)
            if last is None and not load[1] and not load[3]:
                pass  # nothing to say yet: a team with no waiting part and no idle robot stays silent
            elif last is None or last[0] != load:
                if last is not None and now < last[1] + self.policy.period_s:
                    self._wake(last[1] + self.policy.period_s)
                else:
                    self._sent[team_id] = (load, now)
                    self.port.send(WebLoad(msg_id=self.port.new_id(), sender=self.port.me, term=m.term, team=team_id,
                                           group=load[0], waiting=load[1], remaining_s=load[2], idle=load[3]))
            if waiting:
                self._maybe_borrow(team_id, team, m, waiting, now)
        for table in (self._sent, self.asking, self.last_borrow):  # teams we no longer lead are forgotten
            for team_id in [t for t in table if t not in self.formation.teams]:
                del table[team_id]

    def _maybe_borrow(self, team_id: str, team: "Team", m: Manager, waiting: list, now: float) -> None:
        p = self.policy
        if now < self.asking.get(team_id, -math.inf):
            self._wake(self.asking[team_id])
            return
        if now < self.last_borrow.get(team_id, -math.inf) + p.cooldown_s:
            self._wake(self.last_borrow[team_id] + p.cooldown_s)
            return
        worth = self.worth(team, m)
        if not worth:
            return
        want = sum(self.need(g.task) for g in worth)
        best: tuple[str, WebLoad, list[str]] | None = None
        busy = m.busy_members()
        for sib, (load, _) in self.offers.items():
            if sib == team_id or load.group != team.held.team or load.sender == self.port.me:
                continue
            free = [r for r in load.idle if r not in busy and r not in self.directory.suspected]
            if free and (best is None or len(free) > len(best[2])):
                best = (sib, load, free)
        if best is None:
            return
        sib, load, free = best
        robots = tuple(free[:min(want, MAX_WEB_ROBOTS)])
        self.asking[team_id] = now + 2 * p.period_s + 1.0
        self.last_borrow[team_id] = now
        self._wake(self.asking[team_id])
        self.port.record("web_asked", m.term, team=team_id, lender=sib, to=load.sender, robots=list(robots),
                         waiting=[g.task.id for g in waiting])
        self.port.send(WebBorrow(msg_id=self.port.new_id(), sender=self.port.me, term=m.term, team=team_id,
                                 to=load.sender, lender=sib, robots=robots), "inbox", load.sender)

    def on_message(self, msg: WebLoad | WebBorrow | WebLend, now: float) -> None:
        if not self.policy.enabled:
            self.port.drop("web_off", msg)
            return
        if msg.kind == "web_load":
            self.offers.pop(msg.team, None)
            self.offers[msg.team] = (msg, now)
            while len(self.offers) > MAX_OFFERS:
                self.offers.popitem(last=False)
        elif msg.kind == "web_borrow":
            self._on_borrow(msg, now)
        else:
            self._on_lend(msg, now)

    def _on_borrow(self, msg: WebBorrow, now: float) -> None:
        team = self.formation.teams.get(msg.lender)
        m = self.managers.get(msg.lender)
        # only a sibling may borrow: a team called for by the team that gave our task (as its call named it,
        # or as its own load said)
        said = self.offers.get(msg.team)
        group = self.directory.parent.get(msg.team) or (said[0].group if said is not None else None)
        if team is None or m is None or group != team.held.team:
            self.port.refuse("web_not_a_sibling", msg)
            self.port.record("web_refused", 0, lender=msg.lender, team=msg.team, by=msg.sender, why="not a sibling")
            return
        idle = set(self.idle(team, m, now))
        grant = tuple(r for r in msg.robots if r in idle)
        for r in grant:  # they leave our roster before they may join the borrower's
            self.lent.pop(r, None)
            self.lent[r] = now
        while len(self.lent) > MAX_MOVES:
            self.lent.popitem(last=False)
        self.port.record("web_lent", m.term, team=msg.lender, to_team=msg.team, to=msg.sender, robots=list(grant),
                         asked=list(msg.robots))
        self.port.send(WebLend(msg_id=self.port.new_id(), sender=self.port.me, term=m.term, team=msg.team,
                               to=msg.sender, lender=msg.lender, robots=grant), "inbox", msg.sender)

    def _on_lend(self, msg: WebLend, now: float) -> None:
        team = self.formation.teams.get(msg.team)
        m = self.managers.get(msg.team)
        if team is None or m is None or msg.team not in self.asking:
            self.port.drop("web_unasked", msg)
            return
        del self.asking[msg.team]
        waiting = [] if team.reported else self.worth(team, m)
        if not msg.robots or not waiting:
            self.port.record("web_borrowed", m.term, team=msg.team, lender=msg.lender, robots=list(msg.robots),
                             lifted=[])
            return
        for r in msg.robots:
            self.borrowed.pop(r, None)
            self.borrowed[r] = now
        while len(self.borrowed) > MAX_MOVES:
            self.borrowed.popitem(last=False)
        lifted, used = [], 0
        for g in waiting:
            n = self.need(g.task)
            if lifted and used + n > len(msg.robots):
                break
            lifted.append(g.task.id)
            used += n
        lift(team, m, set(lifted), now)
        self.port.record("web_borrowed", m.term, team=msg.team, lender=msg.lender, robots=list(msg.robots),
                         lifted=lifted)
        m.handle_timer(now)  # its call for the parts lifted goes out now

    def next_timer(self) -> float | None:
        return self._due if self.policy.enabled else None

    def _wake(self, t: float) -> None:
        self._due = t if self._due is None else min(self._due, t)


def _chain(seq: list[Relation]) -> list[str]:
    """The goals of sequence relations in chain order (each chain from its head)."""
    nxt = {r.a: r.b for r in seq}
    heads = [r.a for r in seq if r.a not in {x.b for x in seq}]
    order: list[str] = []
    for h in heads:
        x: str | None = h
        while x is not None and x not in order:
            order.append(x)
            x = nxt.get(x)
    return order


def lift(team: "Team", m: Manager, goals: set[str], now: float) -> None:
    """Take ``goals`` out of the sequence the team's serialisation made (the chain closes over them), and
    give them back their plan's parallel relations: the team may call for them at once."""
    added = [r for r in m.relations if r.kind == "sequence" and r not in team.plan.relations]
    kept = [x for x in _chain(added) if x not in goals]
    chain = [Relation(kind="sequence", a=x, b=y) for x, y in zip(kept, kept[1:])]
    rest = [r for r in m.relations if r not in added]
    parallel = [r for r in team.plan.relations if r.kind == "parallel" and (r.a in goals or r.b in goals)
                and r.a in m.goals and r.b in m.goals and r not in rest]
    m.relations = tuple(rest + parallel + chain)
    m.restart_staff_clock(now)
    m.version += 1
