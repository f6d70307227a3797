"""One cooperative robot's protocol core: society, contractor and manager roles together.

Sans-IO: every entry point takes ``now`` (seconds on the driver's monotonic
clock) and returns nothing; the driver collects effects with :meth:`drain` and
re-arms one timer from :meth:`next_timer`. No I/O, no clock reads, no threads.

This module routes: it checks who may say what (``to``, sender, term) once,
then hands each message to the role it is for. The roles live beside it:
``society`` (election), ``contractor`` and ``manager`` (contract net),
``formation`` (teams, steps 3-9), ``claims`` (discovered tasks, sightings),
``orgview`` (the ROS nodes and EU), ``plugins`` (the guarded task kinds).
"""

from __future__ import annotations

import math
from collections import OrderedDict

from schemas import (
    Confirm,
    CooperativeRobot,
    GoalRecord,
    SocietyBook,
    Norms,
    OrgNode,
    ProtocolMessage,
    Task,
    TaskAccepted,
    TaskRejected,
    TaskSubmit,
    WebPolicy,
)

from ..kinds import DEFAULT_KINDS
from ..kinds.base import Discovery, KindRegistry
from . import clientops, orgview
from .claims import Claims
from .contractor import STATE_SETTLE_S, Contractor
from .effects import Effect
from .formation import Formation
from .manager import FINAL, Manager
from .outbox import Outbox
from .plugins import KindGuard, KindRefused
from .roster import Quorum
from .society import MAX_TERM_AHEAD, ElectionTimes, Role, Society
from .teams import TeamReplicas
from .web import WEB_KINDS, Web

_CONTRACTOR_KINDS = {"cfp", "award", "cancel", "reject"}
_MANAGER_KINDS = {"propose", "refuse", "confirm", "decline", "done", "failure", "withdraw", "handover"}
_ELECTION_KINDS = {"candidacy", "vote", "elected"}
_DEDUP_WINDOW = 4096
#: open tasks the society leader takes at most; a submit beyond is rejected (a flood never grows the book)
MAX_OPEN_TASKS = 1024
#: records a replicated book holds at most (as the message's own bound)
MAX_BOOK_RECORDS = 2048
#: s a change of the book that adds no task and names no new holder (a confirmation, a team's members, a task
#: done) waits for later ones before it is broadcast: each wakes every robot process (at 50 processes on 2 cores
#: about 10 ms of a round). A new task's record leaves at once, with the ``accepted`` its client is sent, and so
#: does a new holder's: a successor that called for an awarded goal again found two holders of it (tried)
BOOK_DELAY_S = 0.1
#: s between whole books when nothing changed: a robot that missed the leadership's books (it was stopped, or
#: heard them before it followed the leader) has it within this; with no task at all, the book is not sent
BOOK_REFRESH_S = 10.0
#: whole books of leaderships not yet followed a robot keeps, one per sender (a member claiming ever newer
#: terms holds one slot, and never pushes out the book of the leader elected next)
MAX_EARLY_BOOKS = 8

__all__ = ["RobotCore", "Discovery"]


class RobotCore:
    """The protocol engine of one robot.

    Args:
        profile: the robot's CR frame.
        norms: the society's global norms.
        times: election timing.
        discovery: what found targets become.
        kinds: the task kinds this robot knows (plug-ins); the process default if not given.
        web: the horizontal web's switch and norms (``core/web.py``).
    """

    def __init__(self, profile: CooperativeRobot, norms: Norms = Norms(), times: ElectionTimes = ElectionTimes(),
                 discovery: Discovery | None = None, kinds: KindRegistry = DEFAULT_KINDS,
                 incarnation: str = "", quorum: Quorum = Quorum(), web: WebPolicy = WebPolicy()) -> None:
        self.profile = profile
        self.me = profile.id
        self.norms = norms
        # a robot restarted with the same id must say so in its message ids: its peers drop a repeated
        # (sender, msg_id) as a duplicate, and a new life counting from 1 again repeated the old one's
        self.outbox = Outbox(self.me, incarnation)
        self.kinds = KindGuard(kinds, self.me, self.outbox.stats)
        self.society = Society(self.outbox, profile, times, quorum)
        self.society.on_change = self._leader_changed
        self.alive: set[str] = {self.me}
        self.heard_from: dict[str, float] = {}  #: robot -> when we last received any message of it
        self.managers: dict[str, Manager] = {}
        self.formation = Formation(self.outbox, profile, self.kinds, self.managers, self.alive, times.heartbeat_s)
        self.contractor = Contractor(self.outbox, profile, self.kinds, start=self.formation.start_task,
                                     stop=self.formation.stop_team, authority=self._authority,
                                     elected=lambda msg: msg.team == Society.TEAM)
        self.formation.contractor = self.contractor
        self.directory = self.contractor.directory  #: who is where and who holds work, for local calls
        self.directory.profiles = self.society.profiles
        self.directory.members = self.alive
        self.society.whereabouts = self.contractor.whereabouts
        self.contractor.leads_parent_of = lambda team: any(
            team in self.managers[t].goals for t in self.formation.teams if t in self.managers)
        self.claims = Claims(self.outbox, profile, norms, self.society, self.contractor, self.kinds,
                             discovery or Discovery(), self._adopt_found, self._goal_open)
        self.contractor.gone = self.claims.captured
        self.teams = TeamReplicas(self.outbox, self.society, self.formation, self.alive, times,
                                  managed_by=lambda team, robot: any(h.team == team and h.manager == robot
                                                                     for h in self.contractor.held))
        self.suspected = self.society.suspected  #: silent robots whose tokens linger (see Society.suspected)
        self.directory.suspected = self.suspected
        self.society.on_suspect = self.teams.on_suspect = self._suspect
        self.teams.on_state = self.contractor.team_state
        self.contractor.may_succeed = self.teams.may_succeed
        self.contractor.hand_over_again = self.formation.hand_over_again
        self.contractor.on_parent_back = lambda h, now: self.managers[h.task.id].handle_timer(now) \
            if h.task.id in self.managers else None
        self.formation.on_lead = self.teams.lead
        # a team formed anew (a claim, a second award) starts above every term of it we know: as a member,
        # or from the society's book, whose goals say the highest term their teams reached (a finder that
        # never was a member formed its capture team in the term the first team had: two leaders of it)
        self.formation.known_term = lambda team: max(self.teams.known_term(team), self._book_team_term(team))
        self.contractor.known_term = lambda team: max(self.contractor.terms.get(team, 0), self.teams.known_term(team))
        self.formation.parent_of = lambda h: ((self.society.leader, self.society.leader_term)
                                              if h.team == Society.TEAM else (h.manager, h.term))
        self.book: SocietyBook | None = None  #: the society leader's book, as last replicated to us
        self.society.book_key = self._book_key
        self._book_sent = (-1, -1)  #: the versions of our own book (as leader) last broadcast
        #: as leader: each task's record as last broadcast, the version and term it was sent in, and when the
        #: whole book is due (changes went out as deltas since the last whole book)
        self._book_records: dict[str, GoalRecord] = {}
        self._book_version = -1
        self._book_term = -1
        self._book_full_at: float | None = None
        self._book_delta_at: float | None = None  #: when changes held back (no new task in them) go out
        self._book_index: tuple[SocietyBook | None, dict[str, GoalRecord]] = (None, {})  #: the book, by task id
        #: whole books of leaderships we did not follow yet, by sender (the newest of each), oldest first
        self._early_books: OrderedDict[str, SocietyBook] = OrderedDict()
        self._seen: OrderedDict[tuple[str, str], None] = OrderedDict()
        #: driver time (s) this process was stopped, as the driver saw it (:meth:`resumed`): the core's clock,
        #: which every role's deadline is in, is the driver's less this
        self._stopped_s = 0.0
        #: the horizontal web with sibling team leaders (off unless ``web.enabled``)
        self.web = Web(self.outbox, web, self.formation, self.managers, self.contractor, self.directory, self.kinds, profile)

    @property
    def stats(self):
        return self.outbox.stats

    @property
    def is_leader(self) -> bool:
        return self.society.role is Role.LEADER

    @property
    def sightings(self) -> dict[str, tuple[float, float, float, float, float]]:
        """Where each target was last seen, and when (the driver's clock)."""
        if not self._stopped_s:
            return self.claims.sightings
        return {t: (x, y, vx, vy, at + self._stopped_s) for t, (x, y, vx, vy, at) in self.claims.sightings.items()}

    # --- inputs ----------------------------------------------------------------------
    def start(self, now: float) -> None:
        now = self._enter(now)
        self.society.start(now)
        self._pump(now)

    def resumed(self, stopped_s: float, now: float) -> None:
        """The driver saw its process not run for ``stopped_s`` (SIGSTOP, a starved CPU).

        The core's clock leaves that time out: no peer is suspected, no call closed and no award withdrawn
        for a silence that was ours, and what arrived meanwhile is handled before any deadline fires (before,
        a resumed robot suspected every leader it had stopped hearing and elected itself in a term older
        than the one that had meanwhile replaced it)."""
        if stopped_s <= 0.0 or not math.isfinite(stopped_s):
            return
        self._stopped_s += stopped_s
        self.outbox.record("was_stopped", self.society.term, stopped_s=round(stopped_s, 3))
        # what we missed of the society (terms, its leader) we ask for as a robot starting does: every member
        # answers a hello with its own, the leader with its Elected (before, a robot stopped before the first
        # election stood in that election's term when it resumed, and newcomers elected it: two leaders of it)
        self.society.hello_again(self._enter(now))

    def receive(self, msg: ProtocolMessage, now: float) -> None:
        """A decoded protocol message from the network."""
        now = self._enter(now)
        if msg.sender == self.me:
            return  # our own broadcast, already handled locally
        to = getattr(msg, "to", None)
        if to is not None and to != self.me:
            self.outbox.refuse("not_addressed", msg)
            return
        key = (msg.sender, msg.msg_id)
        if key in self._seen:
            self.outbox.drop("duplicate", msg)
            return
        self._seen[key] = None
        if len(self._seen) > _DEDUP_WINDOW:
            self._seen.popitem(last=False)
        if msg.sender in self.suspected:
            self.suspected.discard(msg.sender)  # heard again: it may be called and may stand again
            self.formation.ask_parent(msg.sender, now)  # and may give back (or take) what we lead for it
        if msg.sender in self.alive:  # (a stranger's forged sender ids must not grow it)
            self.heard_from[msg.sender] = now
        self.outbox.stats[f"recv.{msg.kind}"] += 1
        self._dispatch(msg, now)
        self._pump(now)

    def member_up(self, robot: str, now: float) -> None:
        now = self._enter(now)
        if robot in self.alive:
            return
        self.alive.add(robot)
        self.outbox.record("member_up", self.society.term, robot=robot)
        self.society.member_up(robot, now)
        m = self.managers.get(Society.TEAM)
        if self.is_leader and m is not None and m.goals:
            # a robot started again, or back after its session expired, missed our books: it keeps this one
            # until it follows us (see _on_book)
            self._send_whole_book(m.records(), m.version, self.society.leader_term, now, to=robot)
        self.formation.member_up(robot, now)
        for m in self.managers.values():
            m.member_up(robot, now)
        self._pump(now)

    def member_down(self, robot: str, now: float) -> None:
        now = self._enter(now)
        if robot not in self.alive or robot == self.me:
            return
        self.alive.discard(robot)
        self.suspected.discard(robot)
        self.heard_from.pop(robot, None)
        self.directory.gone(robot, now)
        self.outbox.record("member_down", self.society.term, robot=robot)
        self.society.member_down(robot, now)
        self.contractor.manager_lost(robot, now, successor=lambda h: self._successor_expected(h, robot))
        self.teams.leader_lost(robot, now)
        self.claims.member_down(robot)
        for m in list(self.managers.values()):
            m.member_down(robot, now)
        self._pump(now)

    def _suspect(self, robot: str, now: float) -> None:
        """A society or team leader's heartbeats stopped while its token lingers: suspect it, unless it
        still talks. Its team goes on to elect (that team's state may have ended unheard), but a robot we
        heard anything from after its heartbeats should have told us of a freeze is not frozen or cut
        off, and what it holds elsewhere stays with it (before, one team's silence cancelled the robot's
        whole tree). A robot frozen just after a heartbeat has been silent for suspect_s - heartbeat_s."""
        if robot == self.me:
            return
        times = self.society.times
        if now - self.heard_from.get(robot, -math.inf) < times.suspect_s - times.heartbeat_s:
            self.outbox.record("suspicion_dropped", self.society.term, robot=robot,
                               heard_s_ago=round(now - self.heard_from[robot], 3))
            return
        self.suspected.add(robot)
        self.outbox.record("suspected", self.society.term, robot=robot)
        self.contractor.manager_suspected(robot)
        for m in list(self.managers.values()):
            m.suspect(robot, now)

    def update_body(self, pose: tuple[float, float], battery: float, actuator_ok: bool, now: float) -> None:
        now = self._enter(now)
        self.contractor.update_body(pose, battery, actuator_ok, now)
        self._pump(now)

    def execution_finished(self, task_id: str, ok: bool, now: float, reason: str = "", result: dict | None = None) -> None:
        now = self._enter(now)
        self.contractor.finished(task_id, ok, reason, result or {}, now)
        self._pump(now)

    def target_seen(self, target: str, kind: str, x: float, y: float, vx: float, vy: float, now: float) -> None:
        """Our own sensing saw ``target`` (of the world's ``kind``): share it, claim it if it is a task."""
        now = self._enter(now)
        self.claims.target_seen(target, kind, x, y, vx, vy, now)
        self._pump(now)

    def world_event(self, name: str, subject: str, now: float) -> None:
        now = self._enter(now)
        self.claims.world_event(name, subject)
        self._pump(now)

    def handle_timer(self, now: float) -> None:
        now = self._enter(now)
        self.claims.due(now)
        self.society.handle_timer(now)
        self.contractor.handle_timer(now)
        self.teams.handle_timer(now)
        for m in list(self.managers.values()):
            m.handle_timer(now)
        self._pump(now)  # (also publishes the book's changes and the whole book when they are due)

    # --- outputs ----------------------------------------------------------------------
    def drain(self) -> list[Effect]:
        return self.outbox.drain()

    def next_timer(self) -> float | None:
        """The next time (driver's clock, s) :meth:`handle_timer` is due; ``-inf``: call it at once
        (a deadline waits to be armed from a fresh ``now``)."""
        if any(m.unarmed for m in self.managers.values()):
            return float("-inf")
        times = [self.society.next_timer(), self.contractor.next_timer(), self.claims.next_timer(),
                 self.teams.next_timer(), self.formation.next_timer(), self._book_full_at, self._book_delta_at,
                 self.web.next_timer()]
        times += [m.next_timer() for m in self.managers.values()]
        due = min((t for t in times if t is not None), default=None)
        if due is None or not self._stopped_s:
            return due
        t = due + self._stopped_s  # the driver's clock (-inf stays -inf)
        while t - self._stopped_s < due:  # (rounding: at the driver's t, the core's own clock must be due)
            t = math.nextafter(t, math.inf)
        return t

    def _enter(self, now: float) -> float:
        """The driver's ``now`` as the core's clock (the driver's, less the time it was stopped), with every
        deadline waiting to be armed armed from it."""
        now -= self._stopped_s
        self._arm(now)
        return now

    def _arm(self, now: float) -> None:
        for m in self.managers.values():
            m.arm(now)

    # --- routing ----------------------------------------------------------------------
    def _pump(self, now: float) -> None:
        """Handle the messages we sent to ourselves (the leader bids on its own calls), then
        close the teams whose goals are all final."""
        while True:
            while self.outbox.local:
                msg = self.outbox.local.pop(0)
                self._dispatch(msg, now)
            if not self.formation.close_teams(now):
                break
        self.formation.publish(now)
        self.web.publish(now)
        self._publish_book(now)
        self._publish_whole_book(now)
        while self.outbox.local:  # our own share of what was published (a team state to ourselves as parent)
            self._dispatch(self.outbox.local.pop(0), now)

    def _book_key(self) -> tuple[int, int]:
        """The newest society book we hold, (term, version): the one replicated to us, or our own as leader."""
        mine = (self._book_term, self._book_version) if self._book_term >= 0 else (0, 0)
        held = (self.book.term, self.book.version) if self.book is not None else (0, 0)
        return max(mine, held)

    def _book_team_term(self, team: str) -> int:
        """The highest term of ``team`` (a society goal's team) the society's book knows: ours if we lead."""
        m = self.managers.get(Society.TEAM)
        goal = m.goals.get(team) if m is not None and self.is_leader else None
        if goal is not None:
            return goal.team_term
        if self.book is None:
            return 0
        return max((g.team_term for g in self.book.goals if g.task.id == team), default=0)

    def _publish_book(self, now: float) -> None:
        """As society leader, broadcast what changed in the book of accepted tasks, whenever it changed.

        Every robot decodes every book, so a change carries only the records that changed (the whole book
        of 64 finished tasks cost each of 50 robot processes 0.6 ms per change, several times per task);
        the whole book follows a heartbeat later (:meth:`_publish_whole_book`), for whoever missed one.
        The change that accepts a task leaves in the same drain as the client's ``accepted``."""
        m = self.managers.get(Society.TEAM)
        if not self.is_leader or m is None:
            self._book_delta_at = None
            return
        if (m.version, m.teams_version) == self._book_sent:
            return
        records = m.records()
        term = self.society.leader_term
        if term != self._book_term:  # a new leadership starts with its whole book
            self._book_sent = (m.version, m.teams_version)
            self._send_whole_book(records, m.version, term, now)
            return
        changed = tuple(r for r in records if self._book_records.get(r.task.id) != r)
        if not changed:
            self._book_sent, self._book_delta_at = (m.version, m.teams_version), None
            return
        if all(r.task.id in self._book_records and self._book_records[r.task.id].holder == r.holder
               for r in changed) and (
                self._book_delta_at is None or now < self._book_delta_at):
            # no new task and no new holder: the change may wait a little and go out with the next ones
            # (see BOOK_DELAY_S); a new leader keeps each goal with the holder its book names
            if self._book_delta_at is None:
                self._book_delta_at = now + BOOK_DELAY_S
            return
        self._book_sent = (m.version, m.teams_version)
        self._book_delta_at = None
        self.outbox.send(SocietyBook(msg_id=self.outbox.new_id(), sender=self.me, term=term,
                                     version=m.version, goals=changed, base=self._book_version))
        self._book_records.update((r.task.id, r) for r in changed)
        self._book_version = m.version
        due = now + self.society.times.heartbeat_s
        self._book_full_at = due if self._book_full_at is None else min(self._book_full_at, due)

    def _send_whole_book(self, records: tuple[GoalRecord, ...], version: int, term: int, now: float,
                         to: str | None = None) -> None:
        """The whole book: broadcast (it is due again in ``BOOK_REFRESH_S`` anyway), or to one robot."""
        book = SocietyBook(msg_id=self.outbox.new_id(), sender=self.me, term=term, version=version, goals=records)
        if to is not None:
            self.outbox.send(book, "inbox", to)
            return
        self.outbox.send(book)
        self._book_records = {r.task.id: r for r in records}
        self._book_version, self._book_term, self._book_delta_at = version, term, None
        self._book_full_at = now + BOOK_REFRESH_S

    def _publish_whole_book(self, now: float) -> None:
        """A heartbeat after changes went out as deltas, and every ``BOOK_REFRESH_S`` anyway: the whole book
        (it also drops old finished tasks)."""
        if self._book_full_at is None or now < self._book_full_at:
            return
        m = self.managers.get(Society.TEAM)
        if not self.is_leader or m is None or self.society.leader_term != self._book_term or not m.goals:
            self._book_full_at = None
            return
        self._book_sent = (m.version, m.teams_version)
        self._send_whole_book(m.records(), m.version, self._book_term, now)

    def _successor_expected(self, held, lost: str) -> bool:
        """Will someone take over the contract of ``held`` from its lost manager? The society always
        elects a new leader (who continues its book); a team does if we hold its replicated state."""
        return held.team == Society.TEAM or self.teams.successor_expected(held.team, lost)
    def _authority(self, msg) -> str | None:
        """Who may give orders in the society's own team: its leader, in the term it was elected in
        (so that team's terms are vouched for by the election, however high they went)."""
        if msg.team == Society.TEAM:
            if msg.sender != self.society.leader:
                return "not_society_leader"
            if msg.term != self.society.leader_term:
                return "society_term"
        return None

    def _dispatch(self, msg: ProtocolMessage, now: float) -> None:
        kind = msg.kind
        if kind in _CONTRACTOR_KINDS:
            if kind == "cfp":
                self.formation.parent_calls(msg, now)
            getattr(self.contractor, f"on_{kind}")(msg, now)
        elif kind in _MANAGER_KINDS:
            m = self.managers.get(msg.team)
            if m is None:
                self.outbox.drop("no_manager", msg)
                return
            m.on_message(msg, now)
        elif kind in _ELECTION_KINDS and msg.team != Society.TEAM:
            getattr(self.teams, f"on_{kind}")(msg, now)  # a team elects its leader's successor
        elif kind == "hello":
            self.society.on_hello(msg, now)
            if msg.profile.id == msg.sender:
                self.directory.heard(msg.sender, msg.at, msg.drift, now)
        elif kind == "candidacy":
            self.society.on_candidacy(msg, now)
        elif kind == "elected":
            self.society.on_elected(msg, now)
        elif kind == "vote":
            self.society.on_vote(msg, now)
        elif kind == "ack":
            m = self.managers.get(Society.TEAM)
            if self.society.on_ack(msg, now) and m is not None:
                m.handle_timer(now)  # the lease is back: what waited for it goes out
        elif kind == "team_state":
            if msg.team in self.formation.teams and msg.sender != self.me:
                self.formation.step_down(msg, now)  # we were replaced while frozen or cut off
            parent = self.managers.get(msg.parent_team)
            if parent is not None and msg.task.id in parent.goals:
                parent.on_team_state(msg, now)
            if msg.sender != self.me:  # a parent may be a member of the same team too
                self.teams.on_team_state(msg, now)
        elif kind == "book":
            self._on_book(msg, now)
        elif kind in WEB_KINDS:
            self.web.on_message(msg, now)
        elif kind == "free":
            self.directory.heard(msg.sender, msg.at, msg.drift, now, free=True)
        elif kind == "submit":
            self._on_submit(msg, now)
        elif kind == "cancel_task":
            clientops.on_cancel_task(self.managers.get(Society.TEAM) if self.is_leader else None, msg,
                                     self.society.leader_term, now)
        elif kind == "claim":
            self.claims.on_claim(msg, now)
        elif kind == "sighting":
            self.claims.on_sighting(msg, now)
        # accepted / rejected / status are for clients and observers

    def _on_book(self, msg: SocietyBook, now: float) -> None:
        if self.is_leader and msg.term < self.society.leader_term:
            # a leader of an older term, stepped down for us: merge what it knew (only from a leadership we
            # heard announced: anybody else's book could mark our tasks done)
            if (msg.sender, msg.term) not in self.society.heard_leaders:
                self.outbox.refuse("not_society_leader", msg)
                return
            m = self.managers[Society.TEAM]
            m.merge(msg.goals, msg.sender, now)
            # it follows us now, and missed our books while it led (or was cut off): ours, at once
            self._send_whole_book(m.records(), m.version, self.society.leader_term, now, to=msg.sender)
            return
        if msg.sender != self.society.leader or msg.term != self.society.leader_term:
            if self._keep_early_book(msg):
                self.outbox.drop("book_early", msg)
                return
            self.outbox.refuse("not_society_leader", msg)
            return
        if msg.base is None:
            if self.book is None or (msg.term, msg.version) >= (self.book.term, self.book.version):
                self.book = msg
                self._yield_to_book(now)
            return
        b = self.book
        if b is not None and (b.term, b.version) >= (msg.term, msg.version):
            self.outbox.drop("stale", msg)
            return
        if b is None or b.sender != msg.sender or b.term != msg.term or b.version != msg.base:
            # we missed a change (or the leadership's whole book): its records are still the newest we know,
            # so they go on top of what we have; the whole book comes within a heartbeat
            self.outbox.stats["book_gap"] += 1
        goals = {r.task.id: r for r in (b.goals if b is not None else ())}  # (an older leader's: what it knew)
        goals.update((r.task.id, r) for r in msg.goals)
        if len(goals) > MAX_BOOK_RECORDS:  # finished tasks the whole book would have dropped
            goals = {r.task.id: r for r in msg.goals}
        self.book = msg.model_copy(update={"goals": tuple(goals.values()), "base": None})
        self._yield_to_book(now)

    def _keep_early_book(self, msg: SocietyBook) -> bool:
        """Keep a whole book of a leadership we have not heard announced yet (its Elected may come a moment
        later): it waits for it, and is ours only if we follow that robot in that term. Only a member's, of a
        term no farther ahead than an election may go, and the newest of each sender."""
        if msg.base is not None or msg.sender not in self.alive or msg.sender == self.me:
            return False
        if not self.society.leader_term < msg.term <= self.society.term + MAX_TERM_AHEAD:
            return False
        held = self._early_books.pop(msg.sender, None)
        self._early_books[msg.sender] = msg if held is None or msg.term >= held.term else held
        while len(self._early_books) > MAX_EARLY_BOOKS:
            self._early_books.popitem(last=False)
        return True

    def _goal_open(self, task_id: str) -> bool:
        """Whether the society has ``task_id`` as a goal not yet done or failed, as far as this robot knows:
        its own goals if it leads, else the leader's book."""
        if self.is_leader:
            goal = self.managers[Society.TEAM].goals.get(task_id)
            return goal is not None and goal.state not in FINAL
        record = self._followed_records().get(task_id)
        return record is not None and record.state not in ("done", "failed")

    def _followed_records(self) -> dict[str, GoalRecord]:
        if self._book_index[0] is not self.book:
            self._book_index = (self.book, {r.task.id: r for r in self.book.goals} if self.book else {})
        return self._book_index[1]

    def _yield_to_book(self, now: float) -> None:
        """Let go of a society goal when the book of the leadership we follow gives it to another live robot:
        awarded by an older leadership, that leader never heard of our award (it refused the deposed leader's
        book, or gave the goal anew while we were cut off); awarded by this leader, its cancel was lost (we
        were frozen past our lease, the goal went to another, and a message was dropped). Not within
        ``STATE_SETTLE_S`` of our confirm: a book sent before the award may come after it. (A book naming a
        lost holder is not another's: a successor of that holder hands the goal over.)"""
        b = self.book
        if b is None or (b.sender, b.term) != (self.society.leader, self.society.leader_term):
            return
        records = self._followed_records()
        for i in reversed(range(len(self.contractor.held))):
            h = self.contractor.held[i]
            r = records.get(h.task.id)
            if h.team != Society.TEAM or h.awaiting_parent or r is None:
                continue
            if r.holder in (None, self.me) or r.holder not in self.alive or r.state not in ("awarded", "confirmed"):
                continue
            team = self.formation.teams.get(h.task.id) if h.leading else None
            if team is not None and r.holder in team.known:
                continue  # our team's successor holds it: its state makes us step down, and the team goes on
            if h.awarded_term < b.term or (h.manager == b.sender and now - h.held_since >= STATE_SETTLE_S):
                self.contractor.release(i, f"held by {r.holder} in society term {b.term}", now)

    def _adopt_found(self, task: Task, organiser: str, now: float) -> None:
        if self.is_leader:
            self.managers[Society.TEAM].adopt(task, organiser, now)

    def _leader_changed(self, old: str | None, new: str | None, now: float) -> None:
        team = Society.TEAM
        early = self._early_books.pop(new, None) if new is not None else None
        for rid in [r for r, b in self._early_books.items() if b.term <= self.society.leader_term]:
            del self._early_books[rid]  # of leaderships older than the one followed now: never ours
        if early is not None and new != self.me and early.term == self.society.leader_term and (
                self.book is None or (early.term, early.version) > (self.book.term, self.book.version)):
            self.book = early  # the book of the leadership we follow now, heard a moment before its election
            self._yield_to_book(now)
        if new is not None:
            self.claims.leader_changed(new)
            self.formation.parent_changed(now)
        if new == self.me:
            m = self.managers.get(team)
            if m is None:
                m = self.managers[team] = Manager(self.outbox, team, self.society.leader_term, self.norms,
                                                  directory=self.directory)
                m.may_give = self.society.has_quorum  # only while a majority hears us (the leader's lease)
                m.members = set(self.alive)
                if self.book is not None and self.book.sender != self.me:
                    # continue every task the last leader accepted: no client has to resubmit it
                    m.load(self.book.goals, self.book.sender, now)
            else:
                m.term = self.society.leader_term  # still leading, in a newer term
            m.members = set(self.alive)
            m.handle_timer(now)
        elif team in self.managers:
            # no longer the leader: the new leader's clients resubmit what is unfinished
            m = self.managers[team]
            self.outbox.record("manager_stopped", self.society.term, team=team,
                               unfinished=[g for g, s in m.goals.items() if s.state not in FINAL])
            if new is not None:  # what we saw done, or accepted, that the new leader may not know (a partition)
                self.outbox.send(SocietyBook(msg_id=self.outbox.new_id(), sender=self.me, term=m.term,
                                             version=m.version, goals=m.records()), "inbox", new)
            del self.managers[team]
            # what we awarded ourselves answers to the new leader now: kept while it confirms us (it re-awards
            # what its book gives us), given up after the grace if it does not, at once if it cancels
            for h in self.contractor.held:
                if h.team == team and h.manager == self.me and new is not None:
                    h.manager, h.term, h.orphaned_at = new, self.society.leader_term, now
        if new is not None and new != self.me:
            # what an older society leader awarded us (we heard no loss of it: a partition healed, it was
            # deposed) answers to the new one: it says whether we keep it (it confirms, or gives it back to
            # us) or not (it cancels: somebody else holds it now, or it never heard of it)
            for h in self.contractor.held:
                # (a team's successor awaiting its hand-over's receipt hands over to the new leader instead)
                if h.team == team and h.manager not in (new, self.me) and h.orphaned_at is None \
                        and not h.awaiting_parent:
                    h.manager, h.term = new, self.society.leader_term
                    self.outbox.record("followed", h.term, task=h.task.id, manager=new, previous=old)
                    self.formation.ask_parent(new, now)  # (a team we lead for it waits for its award)
                    self.outbox.send(Confirm(msg_id=self.outbox.new_id(), sender=self.me, term=h.term, team=team,
                                             to=new, auction_id=h.auction_id, task_id=h.task.id), "inbox", new)

    def _on_submit(self, msg: TaskSubmit, now: float) -> None:
        if not self.is_leader:
            self.outbox.stats["submit.not_leader"] += 1
            return
        m = self.managers[Society.TEAM]
        head = dict(msg_id=self.outbox.new_id(), sender=self.me, term=self.society.leader_term, team=Society.TEAM,
                    to=msg.sender)
        known = msg.task.id in m.goals
        why = None
        if not known and len(m.active) >= MAX_OPEN_TASKS:
            why = f"the society has {len(m.active)} open tasks (at most {MAX_OPEN_TASKS})"
        elif known and (differs := clientops.resubmit_differs(m.goals[msg.task.id].task, msg.task)):
            why = differs
        elif not known and msg.task.level != 0:
            why = f"a submitted task starts at level 0, not {msg.task.level}"
        elif not known:
            try:
                self.kinds.check(msg.task, self.profile)  # params, and a plan the society could build
            except KindRefused as exc:
                why = str(exc)
        if why is not None:
            self.outbox.stats["submit.rejected"] += 1
            self.outbox.send(TaskRejected(**head, task_id=msg.task.id, reason=why[:1000]), "inbox", msg.sender)
            return
        if not m.add_goal(msg.task, now, fresh=True):
            m.resend_status(msg.task.id)
        self.outbox.send(TaskAccepted(**head, task_id=msg.task.id), "inbox", msg.sender)

    # --- views --------------------------------------------------------------------------
    def income(self) -> dict:
        """EU accounting: what this robot earned and what each team it manages paid out."""
        return orgview.income(self)

    def org_nodes(self) -> list[OrgNode]:
        return orgview.org_nodes(self)
