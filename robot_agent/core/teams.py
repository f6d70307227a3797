"""A team survives its leader: replicated team state, and the election of a successor.

Each team leader sends its team's state (``TeamState``: the team's task and
parent, every goal with its holder and state, relations, norms, members) to
its members on every change and every heartbeat (``formation.publish``). A
member keeps the latest one. When the leader is lost (its liveliness token
goes, or no state arrives for ``suspect_s``), the live members elect a
successor in the next team term, as the society elects its leader: the best
live member holding unfinished work of the team, by the paper's competitive
score (organisation, communication, technical ability; ties to the lower id),
stands (the next best if it stays silent), each member casts one vote
per team and term, and a majority of the members the lost leader last named elects. The successor
takes the team over (``Formation.take_over``) without aborting anybody's work.

At most one leader per team and term: one vote per member per term, and a
majority of the same member list (the one the lost leader last replicated),
live or not: a team that lost most of its members cannot elect, and its task
is auctioned again by the level above.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable

from schemas import Candidacy, Elected, TeamState, Vote

from .formation import Formation
from .manager import SUCCESSION_TERMS
from .outbox import Outbox
from .society import ElectionTimes, Society, _rank

MAX_REPLICAS = 32  #: teams whose state one robot keeps (the oldest are forgotten)
MAX_TRIES = SUCCESSION_TERMS  #: elections a member stands in for one team before it lets the level above decide


@dataclass
class _Election:
    term: int
    votes: set[str] = field(default_factory=set)
    retry_at: float = 0.0


class TeamReplicas:
    """The replicated states of the teams this robot is a member of, and their successions."""

    def __init__(self, port: Outbox, society: Society, formation: Formation, alive: set[str],
                 times: ElectionTimes, managed_by: Callable[[str, str], bool] = lambda team, robot: True) -> None:
        self.port = port
        self.me = port.me
        self.society = society
        self.formation = formation
        self.alive = alive
        self.times = times
        #: does this robot manage work we hold in this team? (only a member holding work of the lost leader's
        #: instance of the team stands)
        self.managed_by = managed_by
        self.elected: dict[str, tuple[str, int]] = {}  #: team -> the successor that told us it won, and its term
        self.tries: dict[str, int] = {}
        self.states: OrderedDict[str, TeamState] = OrderedDict()  #: team -> its leader's latest state
        self.heard: dict[str, float] = {}  #: team -> when its leader was last heard
        self.lost: dict[str, tuple[str, float]] = {}  #: team -> the leader being replaced, and since when
        self.voted: dict[tuple[str, int], str] = {}  #: (team, term) -> the candidate we voted for
        self.elections: dict[str, _Election] = {}  #: teams we stand in
        #: teams we left or that finished, with the last (term, version) heard: older states are stale
        self.left: dict[str, tuple[int, int]] = {}
        #: candidacies heard while we still heard the team's leader, with when: members notice a silent
        #: leader a few ms apart, so one heard just before our own suspicion is answered then
        self._deferred: dict[tuple[str, str], tuple[Candidacy, float]] = {}
        self.on_suspect: Callable[[str, float], None] = lambda robot, now: None  #: a silent leader, its token up
        #: a fresh state from a team's leader (the node lets the contractor see which goals it names whose)
        self.on_state: Callable[[TeamState, float], None] = lambda state, now: None
        #: team -> members expected to stand for it that stayed silent a patience (the next best stands)
        self._passed: dict[str, set[str]] = {}

    # --- helpers -------------------------------------------------------------------------
    def successor_expected(self, team: str, lost: str) -> bool:
        """Will ``team`` elect a successor to ``lost`` (we hold its state, with live members left)?"""
        st = self.states.get(team)
        return st is not None and st.sender == lost and bool(self._candidates(st))

    def _candidates(self, st: TeamState) -> list[str]:
        return [m for m in st.members if m in self.alive and m != st.sender]

    def _score(self, robot: str) -> float:
        prof = self.society.profiles.get(robot)
        return round(prof.leadership_score(), 9) if prof is not None else 0.0

    def _best(self, st: TeamState) -> str | None:
        """The best live member that will stand: one holding unfinished work of the team (ourselves by what we
        hold, the others by the state). Before, the best live member stood first whether or not it held any,
        and one holding none does not stand (``_stand``): the others waited a whole patience for it, and the
        parent, past ``HANDOVER_S``, gave the team's task anew and dissolved every member's work."""
        working = {g.holder for g in st.goals if g.holder is not None and g.state not in ("done", "failed")}
        passed = self._passed.get(st.team, set())
        cands = [r for r in self._candidates(st) if r == self.me and self.managed_by(st.team, st.sender)
                 or r != self.me and r in working and r not in passed]
        return max(cands, key=lambda r: _rank(self._score(r), r)) if cands else None

    def _electorate(self, st: TeamState) -> set[str]:
        """Who elects the lost leader's successor: every member its last state named, live or not; the
        leader too while its token is up (it is suspected, not gone: frozen, or cut off by a partition).

        A majority of this fixed list, not of the members one sees: a robot back from an expired session sees
        nobody for a moment, and a majority of the live members elected it alone, in the term the parent had
        meanwhile given a fresh instance of the team (two leaders of one team and term, in the sweep bench).
        Counting a leader that may be alive, a minority cut off from it by a partition cannot elect a second
        leader beside it (in the sweep under a partition, both sides' successors and the leader gave the
        same leaves out)."""
        return set(st.members) - ({st.sender} if st.sender not in self.alive else set())

    def _majority(self, st: TeamState) -> int:
        return len(self._electorate(st)) // 2 + 1

    def may_succeed(self, team: str, robot: str) -> bool:
        """Could ``robot`` lead ``team`` as a successor of the leader whose state we keep: one of the members
        that state names (a successor needs their majority, and is one of them)?"""
        st = self.states.get(team)
        return st is not None and robot != st.sender and robot in st.members

    # --- the leader's state ----------------------------------------------------------------
    def _vouched(self, msg: TeamState) -> bool:
        """Is the sender the team's leader as far as we know: the one whose state we keep, the one that
        manages work we hold in the team, or a successor we voted for or that told us it won?"""
        old = self.states.get(msg.team)
        return ((old is not None and old.sender == msg.sender) or self.managed_by(msg.team, msg.sender)
                or self.voted.get((msg.team, msg.term)) == msg.sender
                or self.elected.get(msg.team) == (msg.sender, msg.term))

    def on_team_state(self, msg: TeamState, now: float) -> None:
        """The leader's latest state (newest by term, then version: deliveries may be reordered). Only the
        team's leader may say it: a forged state would make us take over a team that does not exist."""
        if not self._vouched(msg):
            if self.me in msg.members:
                self.port.refuse("not_team_leader", msg)
            return
        key = (msg.term, msg.version)
        old = self.states.get(msg.team)
        if old is not None and key == (old.term, old.version) and msg.sender == old.sender:
            self.heard[msg.team] = now  # a heartbeat: nothing changed
            return
        if old is not None and msg.auction_id != old.auction_id and msg.term >= old.term:
            old = None  # a new instance of the team (its task awarded anew): its versions start again
        if (old is not None and key < (old.term, old.version)) or key <= self.left.get(msg.team, (-1, -1)):
            self.port.drop("stale", msg)  # an older state, or a deposed leader's
            return
        self.on_state(msg, now)
        if self.me not in msg.members:  # we were a member and are not any more (our award went elsewhere)
            self._forget(msg.team)
            self.left[msg.team] = key
            while len(self.left) > 4 * MAX_REPLICAS:
                self.left.pop(next(iter(self.left)))
            return
        self.states[msg.team] = msg
        self.states.move_to_end(msg.team)
        while len(self.states) > MAX_REPLICAS:
            team, _ = self.states.popitem(last=False)
            self.heard.pop(team, None)
        self.heard[msg.team] = now
        if msg.team in self.lost and msg.sender != self.lost[msg.team][0]:
            self.lost.pop(msg.team)  # a successor leads it now
            self._passed.pop(msg.team, None)
            self.elections.pop(msg.team, None)
        if all(g.state in ("done", "failed") for g in msg.goals):
            self._forget(msg.team)  # the team finished: nothing left to take over
            self.left[msg.team] = key

    def _forget(self, team: str) -> None:
        self._passed.pop(team, None)
        self.tries.pop(team, None)
        self.elected.pop(team, None)
        self.states.pop(team, None)
        self.heard.pop(team, None)
        self.lost.pop(team, None)
        self.elections.pop(team, None)

    def known_term(self, team: str) -> int:
        """The highest term of ``team`` we heard of as a member (0: none)."""
        st = self.states.get(team)
        return max(st.term if st is not None else 0, self.left.get(team, (0, 0))[0])

    def lead(self, team: str, term: int) -> None:
        """We lead ``team`` now, in ``term``: a replica of an earlier instance of it (whose leader we may
        have followed) is superseded, and its states from now on are stale."""
        st = self.states.get(team)
        if st is not None and st.term < term:
            self._forget(team)
        self.left[team] = max(self.left.get(team, (-1, -1)), (term - 1, 1 << 62))

    def leader_lost(self, robot: str, now: float) -> None:
        """``robot`` is gone: every team it led whose state we hold elects a successor."""
        for team, st in list(self.states.items()):
            if st.sender == robot and team not in self.lost:
                self._succeed(team, now, "gone")

    def _succeed(self, team: str, now: float, why: str) -> None:
        st = self.states[team]
        self.lost[team] = (st.sender, now)
        self.port.record("team_leader_lost", st.term, team=team, leader=st.sender, why=why)
        if why != "gone":
            self.on_suspect(st.sender, now)
        if self._best(st) == self.me:
            self._stand(team, self._next_term(team, st), now)
        for key in [k for k in self._deferred if k[0] == team]:
            msg, at = self._deferred.pop(key)
            if now - at <= self._patience():
                self.on_candidacy(msg, now)

    def _next_term(self, team: str, st: TeamState) -> int:
        return max(st.term, max((t for (tm, t) in self.voted if tm == team), default=0)) + 1

    def _stand(self, team: str, term: int, now: float) -> None:
        st = self.states[team]
        self.tries[team] = self.tries.get(team, 0) + 1
        # only a member holding work of this instance of the team stands (a team id is awarded anew after a
        # team gives its task back: work in the new instance under another leader is no claim on the old one)
        if not self.managed_by(team, st.sender) or self.tries[team] > MAX_TRIES:
            self._forget(team)  # nothing of ours to carry on, or no majority answers: the parent re-auctions
            self.left[team] = (st.term, st.version)
            return
        e = self.elections[team] = _Election(term, {self.me}, now + self.times.window_s + self.times.patience_s)
        self.voted[(team, term)] = self.me
        self.port.record("candidacy", term, team=team, score=self._score(self.me))
        for m in self._candidates(st):
            if m != self.me:
                self.port.send(Candidacy(msg_id=self.port.new_id(), sender=self.me, term=term, team=team,
                                         score=self._score(self.me)), "inbox", m)
        self._count(team, e, now)

    def _count(self, team: str, e: _Election, now: float) -> None:
        st = self.states[team]
        if len(e.votes & self._electorate(st)) >= self._majority(st):
            del self.elections[team]
            self.lost.pop(team, None)
            self._passed.pop(team, None)
            self.states.pop(team, None)
            for m in self._candidates(st):
                if m != self.me:
                    self.port.send(Elected(msg_id=self.port.new_id(), sender=self.me, term=e.term, team=team,
                                           score=self._score(self.me), to=m), "inbox", m)
            self.formation.take_over(st, e.term, now)

    # --- election messages (``team`` set to the team) ----------------------------------------
    def on_candidacy(self, msg: Candidacy, now: float) -> None:
        st = self.states.get(msg.team)
        if st is None or msg.sender not in st.members or msg.sender == st.sender:
            self.port.refuse("not_member", msg)
            return
        if msg.term <= st.term or (msg.team, msg.term) in self.voted:
            self.port.drop("stale", msg)
            return
        if msg.team not in self.lost and now - self.heard.get(msg.team, now) < self.times.suspect_s \
                and st.sender in self.alive:
            self.port.drop("leader_alive", msg)  # we still hear the leader: no vote against it (yet)
            self._deferred[(msg.team, msg.sender)] = (msg, now)
            while len(self._deferred) > 4 * MAX_REPLICAS:
                self._deferred.pop(next(iter(self._deferred)))
            return
        self.voted[(msg.team, msg.term)] = msg.sender
        self.port.send(Vote(msg_id=self.port.new_id(), sender=self.me, term=msg.term, team=msg.team, to=msg.sender),
                       "inbox", msg.sender)

    def on_vote(self, msg: Vote, now: float) -> None:
        e = self.elections.get(msg.team)
        if e is None or msg.term != e.term:
            self.port.drop("stale", msg)
            return
        e.votes.add(msg.sender)
        self._count(msg.team, e, now)

    def on_elected(self, msg: Elected, now: float) -> None:
        st = self.states.get(msg.team)
        if st is None or msg.term <= st.term or msg.sender not in st.members:
            self.port.drop("stale", msg)
            return
        self.elected[msg.team] = (msg.sender, msg.term)
        self.elections.pop(msg.team, None)
        self.heard[msg.team] = now  # its state follows

    # --- time ----------------------------------------------------------------------------------
    def handle_timer(self, now: float) -> None:
        for team, st in list(self.states.items()):
            if team not in self.lost and now >= self.heard.get(team, now) + self.times.suspect_s:
                self._succeed(team, now, "no heartbeat")
        for team, e in list(self.elections.items()):
            if now >= e.retry_at and team in self.states:
                self._stand(team, self._next_term(team, self.states[team]), now)  # not won in time: a newer term
        for team, (_, since) in list(self.lost.items()):
            st = self.states.get(team)
            if st is None:
                self.lost.pop(team)
                self._passed.pop(team, None)
            elif team not in self.elections and now >= since + self._patience():
                # the best stayed silent: the next best stands (all of the rest at once split the votes)
                self._passed.setdefault(team, set()).add(self._best(st) or self.me)
                best = self._best(st)
                if best is None or best == self.me:
                    self._stand(team, self._next_term(team, st), now)
                else:
                    self.lost[team] = (self.lost[team][0], now)  # its patience starts now

    def _patience(self) -> float:
        return self.times.window_s + self.times.patience_s

    def next_timer(self) -> float | None:
        times = [self.heard.get(t, 0.0) + self.times.suspect_s for t in self.states if t not in self.lost]
        times += [e.retry_at for e in self.elections.values()]
        times += [since + self._patience() for team, (_, since) in self.lost.items() if team not in self.elections]
        return min(times, default=None)
