"""The society's voters: a roster its leader replicates, changed one member at a time.

A term's leader is the candidate a majority of the roster voted for, and the
leader gives work only while a majority of the roster acknowledged a recent
heartbeat. The robots that are not on the roster are members without a vote
(etcd's learners): they follow, work and are called, but neither vote nor
stand.

Where the first roster comes from (:class:`Quorum`):

- ``voters`` given (the launcher's and the simulator's way: the first
  ``max_voters`` robot ids of the scenario): every robot starts with that
  roster, version ``(0, 0)``, committed by definition. Robots on hosts whose
  routers have not met yet each know the same roster, so each side needs a
  majority of the same list: two sides cannot both elect, in any term.
- ``voters`` empty (a robot started by hand without ``--voters``): the first
  leader is elected, as before the roster, by a majority of the live robots it
  knows, and makes the roster of itself and the best live robots it knows.
  This bootstrap is safe only if the robots see each other when they start;
  docs/protocol.md says so.

A change (one voter added or removed) is proposed by a leader that holds its
lease and has no change pending; it rides on the heartbeats, every robot takes
it at once (as Raft's servers take a configuration entry), and it is committed
when a majority of the old roster and a majority of the new one acknowledged a
heartbeat carrying it. Any majority of two rosters that differ by one member
meet, so a term cannot have two leaders while a change is under way; a robot
never votes for a candidate whose roster (then book) is older than its own
(Raft's up-to-date rule), so a committed roster is never lost by an election.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

#: (term of the leader that made it, version): rosters are compared by this, as Raft compares log entries
RosterKey = tuple[int, int]


@dataclass(frozen=True)
class Quorum:
    """Who votes in the society (policy, the same for every robot of a society).

    Raises:
        ValueError: ``voters`` has more ids than ``max_voters``, a repeated id, or ``max_voters`` < 1.
    """

    voters: tuple[str, ...] = ()  #: the first roster; empty: bootstrapped by the first leader (see module)
    max_voters: int = 5  #: the roster never grows beyond this; the other robots are members without a vote
    #: s a voter's token stays gone before the leader replaces it by a live member without a vote
    replace_after_s: float = 10.0

    def __post_init__(self) -> None:
        if self.max_voters < 1:
            raise ValueError(f"max_voters: must be at least 1, got {self.max_voters}")
        if len(set(self.voters)) != len(self.voters):
            raise ValueError("voters: an id is repeated")
        if len(self.voters) > self.max_voters:
            raise ValueError(f"voters: {len(self.voters)} ids, more than max_voters ({self.max_voters})")


@dataclass(frozen=True)
class Roster:
    voters: frozenset[str]
    key: RosterKey = (0, 0)

    def majority(self) -> int:
        return len(self.voters) // 2 + 1

    def with_change(self, change: tuple[str, str], term: int) -> "Roster":
        op, robot = change
        voters = self.voters | {robot} if op == "add" else self.voters - {robot}
        return Roster(voters, (term, self.key[1] + 1))


def has_majority(voters: frozenset[str], acked: Iterable[str]) -> bool:
    return len(voters & set(acked)) >= len(voters) // 2 + 1


def plan_change(roster: Roster, me: str, members: set[str], eligible: Callable[[str], bool],
                down_since: dict[str, float], now: float, quorum: Quorum,
                rank: Callable[[str], tuple]) -> tuple[str, str] | None:
    """The next change a leader makes to ``roster``, or None: add the best live member without a vote while
    the roster is below its bound, two at a time from an odd size (an even roster tolerates no more lost
    voters than the odd one below it, and a society scaled down again would lose the majority of it); else
    remove a voter whose token has been gone ``replace_after_s`` when a live member can take its place (a
    roster is never shrunk for nothing: a voter back from a restart keeps its seat). The leader itself is
    never removed."""
    learners = [m for m in members if m not in roster.voters and eligible(m)]
    room = quorum.max_voters - len(roster.voters)
    if learners and room > 0 and (len(roster.voters) % 2 == 0 or (len(learners) >= 2 and room >= 2)):
        return ("add", max(learners, key=rank))
    gone = sorted(v for v in roster.voters if v != me and v not in members
                  and now - down_since.get(v, now) >= quorum.replace_after_s)
    if gone and learners:
        return ("remove", gone[0])
    return None


def bootstrap(me: str, members: Iterable[str], quorum: Quorum, rank: Callable[[str], tuple], term: int) -> Roster:
    """The roster a first leader of ``term`` elected without one makes: itself and the best of ``members``."""
    others = sorted((m for m in members if m != me), key=rank, reverse=True)
    return Roster(frozenset([me, *others[:quorum.max_voters - 1]]), (term, 1))
