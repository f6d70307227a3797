"""The society's quorum, as one robot's society role holds it: who votes, the leader's lease, the roster.

Mixed into :class:`robot_agent.core.society.Society` (whose state it reads and writes): the voters of an
election and of a lease are the roster's (``roster.py``); the roster rides on the leader's heartbeats,
and each acknowledgement says which roster the follower holds, which is how a change is committed.
"""

from __future__ import annotations

import enum
import math

from schemas import Ack, Elected

from .roster import Quorum, Roster, has_majority, plan_change


class Role(enum.Enum):
    FOLLOWER = "follower"
    CANDIDATE = "candidate"
    LEADER = "leader"


def _rank(score: float, robot_id: str) -> tuple[float, tuple[int, ...]]:
    """Sort key of a candidate: higher is better; ties go to the lower id."""
    return (score, tuple(-ord(c) for c in robot_id) + (1,))


class QuorumRole:
    """The quorum half of the society role (see the module)."""

    def _score_of(self, robot: str) -> float:
        prof = self.profiles.get(robot)
        return round(prof.leadership_score(), 9) if prof is not None else 0.0

    def _electorate(self) -> frozenset[str]:
        """Who elects and whose acks make the lease: the roster's voters; with no roster yet (the bootstrap
        without configured voters), the live robots we know."""
        return self.roster.voters if self.roster is not None else frozenset(self.members)

    def majority(self) -> int:
        return len(self._electorate()) // 2 + 1

    def is_voter(self, robot: str | None = None) -> bool:
        """May ``robot`` (default: we) vote and stand: on the roster (anyone while there is none)."""
        return self.roster is None or (robot or self.me) in self.roster.voters

    def state_key(self) -> tuple[int, int, int, int]:
        """Our replicated state, for the up-to-date rule: the roster's key, then the book's."""
        return (*(self.roster.key if self.roster is not None else (0, 0)), *self.book_key())

    def _roster_fields(self) -> dict:
        if self.roster is None:
            return {}
        return dict(voters=tuple(sorted(self.roster.voters)), roster=self.roster.key, committed=self.committed)

    def lease_until(self) -> float:
        """Until when (our clock) we may give work as leader: a majority of the live robots, counting
        ourselves, acknowledged heartbeats sent at most ``lease_s`` before it (-inf: not leader, or no
        such majority)."""
        if self.role is not Role.LEADER:
            return -math.inf
        voters = self._electorate()
        need = len(voters) // 2 + 1 - (self.me in voters)
        if need <= 0:
            return math.inf  # alone
        sent = sorted((self.acked[r] for r in voters if r in self.acked and r != self.me), reverse=True)
        return sent[need - 1] + self.times.lease_s if len(sent) >= need else -math.inf

    def _set_ack(self, robot: str, sent: float | None) -> None:
        self.acked.pop(robot, None)
        if sent is not None:
            self.acked[robot] = sent

    def _forget_acks(self) -> None:
        self.acked.clear()

    def has_quorum(self, now: float) -> bool:
        return now < self.lease_until()

    def _check_lease(self, now: float) -> bool:
        """Record a lease gained or lost; True if it was just gained."""
        held = self.has_quorum(now)
        if held == self.lease_held:
            return False
        self.lease_held = held
        acked = sum(1 for t in self.acked.values() if now < t + self.times.lease_s)
        self.port.record("lease_held" if held else "lease_lost", self.leader_term, acked=acked,
                         majority=self.majority())
        return held

    def on_ack(self, msg: Ack, now: float) -> bool:
        """A follower heard one of our heartbeats; True if that gave us back the lease (work may go out)."""
        if msg.to != self.me:
            self.port.refuse("not_addressed", msg)
            return False
        if self.role is not Role.LEADER or msg.term != self.leader_term:
            self.port.drop("stale", msg)
            return False
        if msg.sender not in self.members:
            self.port.refuse("not_member", msg)
            return False
        sent = self._beats.get(msg.beat)
        if sent is None:
            self.port.drop("stale", msg)  # a beat too old to remember, or none of ours
            return False
        if sent > self.acked.get(msg.sender, -math.inf):
            self._set_ack(msg.sender, sent)
        if self.roster is not None and msg.roster == self.roster.key:
            self.roster_acked[msg.sender] = msg.roster
            self._check_commit(now)
        # (held: an ack only makes it longer; the timer records its end)
        return False if self.lease_held else self._check_lease(now)

    def set_roster(self, voters: tuple[str, ...], max_voters: int, now: float) -> None:
        """The deployment's first roster, fixed after we were made but before any election (a simulator
        that knows its robots once all are added). Raises ValueError as :class:`Quorum` does."""
        self.quorum = Quorum(voters=voters, max_voters=max_voters, replace_after_s=self.quorum.replace_after_s)
        self.roster = Roster(frozenset(voters))
        self.votes_from = now + self.times.window_s + self.times.patience_s

    def _adopt_roster(self, msg: Elected) -> None:
        """The leader we follow holds this roster: it is ours (even one not committed yet, as Raft's
        followers take a configuration entry at once)."""
        if not msg.voters:
            return
        if self.roster is None or tuple(msg.roster) != self.roster.key or self.roster.voters != set(msg.voters):
            self.roster = Roster(frozenset(msg.voters), tuple(msg.roster))
            self.port.record("roster", msg.term, voters=sorted(msg.voters), key=list(msg.roster))
        self.committed = max(self.committed, min(tuple(msg.committed), self.roster.key))

    def _check_commit(self, now: float) -> None:
        """As leader: a pending roster is committed once a majority of the old and of the new roster hold it."""
        if self.role is not Role.LEADER or self.roster is None or self.committed == self.roster.key:
            return
        holding = {r for r, k in self.roster_acked.items() if k == self.roster.key} | {self.me}
        if has_majority(self.roster.voters, holding) and has_majority(self._old_voters or self.roster.voters,
                                                                       holding):
            self.committed = self.roster.key
            self._old_voters = self.roster.voters
            self.port.record("roster_committed", self.leader_term, voters=sorted(self.roster.voters),
                             key=list(self.roster.key))
            self._plan_roster(now)

    def _plan_roster(self, now: float) -> None:
        """As leader holding the lease, with no change pending: make the next change, if any, and send it."""
        if self.role is not Role.LEADER or self.roster is None or self.committed != self.roster.key \
                or not self.has_quorum(now):
            return
        change = plan_change(self.roster, self.me, self.members,
                             lambda r: r in self.profiles and r not in self.suspected, self.down_since, now,
                             self.quorum, lambda r: _rank(self._score_of(r), r))
        if change is None:
            return
        self._old_voters = self.roster.voters
        self.roster = self.roster.with_change(change, self.leader_term)
        self.roster_acked = {}
        self.port.record("roster_change", self.leader_term, op=change[0], robot=change[1],
                         voters=sorted(self.roster.voters), key=list(self.roster.key))
        self._beat(now)

