"""Society membership and the competitive election of the society leader (level 0).

Every robot knows the CR frame of the others from their ``Hello``. The leader
is chosen by competitive bid on organisation, communication and technical
ability: candidates broadcast a ``Candidacy`` for a new term, and after a
window the best (highest score, ties to the lower id) announces ``Elected``.
A robot campaigns only if it knows no better live candidate, so a healthy
society usually elects with one candidacy and one announcement.

Terms only grow. A message of an older term is stale; a leader that hears a
higher term steps down (a resumed zombie leader learns it this way).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from schemas import Candidacy, CooperativeRobot, Elected, Hello

from .port import Port


class Role(enum.Enum):
    FOLLOWER = "follower"
    CANDIDATE = "candidate"
    LEADER = "leader"


@dataclass(frozen=True)
class ElectionTimes:
    """Seconds."""

    grace_s: float = 0.4  #: after start, time to hear hellos and an existing leader
    window_s: float = 0.25  #: time candidacies of one term are collected
    patience_s: float = 0.6  #: a follower waits this long for the best candidate's Elected
    heartbeat_s: float = 1.0  #: a leader re-announces itself this often (two leaders of a term meet)


def _better(a: tuple[float, str], b: tuple[float, str]) -> bool:
    """Is candidate ``a`` (score, id) better than ``b``? Higher score, then lower id."""
    return (a[0], _neg(a[1])) > (b[0], _neg(b[1]))


def _neg(robot_id: str) -> tuple[int, ...]:
    return tuple(-ord(c) for c in robot_id) + (1,)


class Society:
    TEAM = "society"

    def __init__(self, port: Port, profile: CooperativeRobot, times: ElectionTimes = ElectionTimes()) -> None:
        self.port = port
        self.profile = profile
        self.times = times
        self.score = round(profile.leadership_score(), 9)
        self.members: dict[str, CooperativeRobot | None] = {port.me: profile}  #: alive robots
        self.role = Role.FOLLOWER
        self.term = 0
        self.leader: str | None = None
        self.leader_score = 0.0
        self.candidates: dict[str, float] = {}  #: of the term being elected
        self.timer: float | None = None
        self.on_change = None  #: set by the node: called with (old_leader, new_leader)

    # --- helpers -----------------------------------------------------------------
    def _header(self, term: int, to: str | None = None) -> dict:
        d = dict(msg_id=self.port.new_id(), sender=self.port.me, term=term, team=self.TEAM)
        if to is not None:
            d["to"] = to
        return d

    def _score_of(self, robot: str) -> float | None:
        prof = self.members.get(robot)
        return round(prof.leadership_score(), 9) if prof is not None else None

    def _best_known(self) -> str:
        best = (self.score, self.port.me)
        for robot in self.members:
            s = self._score_of(robot)
            if s is not None and _better((s, robot), best):
                best = (s, robot)
        return best[1]

    def _set_leader(self, leader: str | None, term: int, score: float, now: float) -> None:
        old = self.leader
        self.leader, self.term, self.leader_score = leader, term, score
        self.role = Role.LEADER if leader == self.port.me else Role.FOLLOWER
        self.candidates = {}
        self.timer = now + self.times.heartbeat_s if self.role is Role.LEADER else None
        if leader != old or leader == self.port.me:
            self.port.record("elected", term, leader=leader, score=score)
            if self.on_change is not None:
                self.on_change(old, leader, now)

    # --- life --------------------------------------------------------------------
    def start(self, now: float) -> None:
        self.port.send(Hello(**self._header(self.term), profile=self.profile))
        self.timer = now + self.times.grace_s

    def _announce(self) -> None:
        """Tell every robot, and every client watching task status, that we lead this term."""
        self.port.send(Elected(**self._header(self.term), score=self.score))
        self.port.send(Elected(**self._header(self.term), score=self.score), "status")

    def _campaign(self, term: int, now: float) -> None:
        self.role = Role.CANDIDATE
        self.term = term
        self.candidates = {self.port.me: self.score}
        self.port.send(Candidacy(**self._header(term), score=self.score))
        self.port.record("candidacy", term, score=self.score)
        self.timer = now + self.times.window_s

    def handle_timer(self, now: float) -> None:
        if self.timer is None or now < self.timer:
            return
        self.timer = None
        if self.role is Role.LEADER:
            self.port.send(Elected(**self._header(self.term), score=self.score))
            self.timer = now + self.times.heartbeat_s
            return
        if self.role is Role.CANDIDATE:
            best = max(self.candidates.items(), key=lambda kv: (kv[1], _neg(kv[0])))[0]
            if best == self.port.me:
                self._set_leader(self.port.me, self.term, self.score, now)
                self._announce()
            else:
                self.role = Role.FOLLOWER
                self.timer = now + self.times.patience_s  # wait for the better one to announce
            return
        if self.leader is None:
            # no leader known: campaign if nobody better is alive, or if we waited long enough already
            waited = self.role is Role.FOLLOWER and self.term > 0
            if self._best_known() == self.port.me or waited or self._patience_spent:
                self._patience_spent = False
                self._campaign(self.term + 1, now)
            else:
                self._patience_spent = True
                self.timer = now + self.times.patience_s

    _patience_spent = False

    def next_timer(self) -> float | None:
        return self.timer

    # --- messages ------------------------------------------------------------------
    def on_hello(self, msg: Hello, now: float) -> None:
        self.members[msg.sender] = msg.profile
        if msg.to is None:
            # a robot announcing itself: its inbox is surely declared by now, so answer it there
            self.port.send(Hello(**self._header(self.term, msg.sender), profile=self.profile), "inbox", msg.sender)
            if self.role is Role.LEADER:
                self.port.send(Elected(**self._header(self.term, msg.sender), score=self.score), "inbox", msg.sender)

    def on_candidacy(self, msg: Candidacy, now: float) -> None:
        if self.role is Role.LEADER:
            if msg.term > self.term:
                # someone missed us: keep leading, in the newer term, so terms still only grow
                self.term = msg.term
                self.port.record("reasserted", self.term, because=msg.sender)
                self._announce()
                if self.on_change is not None:
                    self.on_change(self.port.me, self.port.me, now)
            else:
                self.port.drop("stale", msg)
                self.port.send(Elected(**self._header(self.term, msg.sender), score=self.score), "inbox", msg.sender)
            return
        if self.leader is not None and self.leader in self.members:
            self.port.drop("leader_alive", msg)  # our leader is alive and will answer the candidate
            return
        if msg.term < self.term:
            self.port.drop("stale", msg)
            return
        if msg.term > self.term or self.role is not Role.CANDIDATE:
            # a new election: answer it with our own candidacy if we could win it
            if _better((self.score, self.port.me), (msg.score, msg.sender)):
                self._campaign(msg.term, now)
            else:
                self.term, self.role = msg.term, Role.FOLLOWER
                self.candidates = {}
                self.timer = now + self.times.window_s + self.times.patience_s
        self.candidates[msg.sender] = msg.score

    def on_elected(self, msg: Elected, now: float) -> None:
        if msg.term < self.term:
            self.port.drop("stale", msg)
            if self.role is Role.LEADER:
                self.port.send(Elected(**self._header(self.term, msg.sender), score=self.score), "inbox", msg.sender)
            return
        if msg.term == self.term and self.leader is not None and self.leader != msg.sender:
            if not _better((msg.score, msg.sender), (self.leader_score, self.leader)):
                if self.role is Role.LEADER:  # two leaders in one term: the better one re-announces
                    self._announce()
                return
        if self.role is Role.LEADER and msg.sender != self.port.me:
            self.port.record("stepped_down", self.term, because=msg.sender)
        self._set_leader(msg.sender, msg.term, msg.score, now)

    def member_up(self, robot: str, now: float) -> None:
        # its profile arrives with its Hello; we answer that Hello, not the token, because a
        # newcomer's token can be visible before its inbox subscription is routed
        self.members.setdefault(robot, None)

    def member_down(self, robot: str, now: float) -> None:
        self.members.pop(robot, None)
        self.candidates.pop(robot, None)
        if robot == self.leader:
            self.port.record("leader_lost", self.term, leader=robot)
            old = self.leader
            self.leader = None
            self.role = Role.FOLLOWER
            if self.on_change is not None:
                self.on_change(old, None, now)
            if self._best_known() == self.port.me:
                self._campaign(self.term + 1, now)
            else:
                self.timer = now + self.times.patience_s
