"""Society membership and the competitive election of the society leader (level 0).

Every robot knows the CR frame of the others from their ``Hello``. The voters
are the society's roster (``roster.py``: a bounded list its leader replicates
and changes one member at a time); the other robots are members without a
vote. The leader is chosen by competitive bid on organisation, communication
and technical ability (:meth:`CooperativeRobot.leadership_score`), among the
voters:

1. A voter that knows no live leader, and no better live voter, broadcasts a
   ``Candidacy`` for a new term, with its replicated state (its roster's and
   its book's term and version); the others wait a little longer before they do.
2. Each voter that hears candidacies for a term casts its single ``Vote`` of
   that term for the best candidate it heard (highest score, ties to the lower
   id) whose state is no older than its own (Raft's up-to-date rule): at once
   when that candidate is the best live voter it knows (nobody better can
   still stand) and the society had a leader before, else after one voting
   window. A candidacy heard while our leader still seems alive is kept for a
   window and counted as soon as we lose the leader too (followers notice a
   loss a few ms apart). A robot that starts (maybe a restart that forgot its
   votes) votes only after a window and a patience, when any election it
   could have voted in is over.
3. A candidate with votes from a majority of the roster (live or not) leads the
   term and announces ``Elected``; as leader it re-announces every heartbeat,
   with the roster.
4. Each follower answers every heartbeat of its leader with an ``Ack`` naming
   the roster it holds. The leader gives work (calls, awards) only while it
   holds a lease: a majority of the roster (itself among them) acknowledged a
   heartbeat sent less than ``lease_s`` ago. A follower that heard a heartbeat
   suspects its leader no earlier than ``suspect_s`` later, and ``lease_s`` is
   shorter, so a leader cut off in a minority stops giving work before the
   majority can elect another (Raft's check-quorum, as a lease: it keeps
   leading its side, and steps down when it hears the newer leader).

One vote per voter per term and a majority of one roster mean at most one
leader per term, whoever is alive and whatever a partition cuts: two majorities
of one roster (or of two rosters one change apart) share a voter. Terms only
grow. A follower with a live leader does not vote, so a confused newcomer
cannot depose a working leader: the leader answers it directly.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

from schemas import Ack, Candidacy, CooperativeRobot, Elected, Hello, Vote

from .outbox import Outbox
from .quorum import QuorumRole, Role, _rank
from .roster import Quorum, Roster, RosterKey, bootstrap

#: a society term more than this ahead of the highest one seen is refused: terms move by elections,
#: one at a time, and a forged huge term must not become everyone's
MAX_TERM_AHEAD = 64
MAX_HEARD_LEADERS = 256  #: leaderships remembered (see ``Society.heard_leaders``)
#: CR frames kept at most; beyond, only the members' (and our own) are kept
MAX_PROFILES = 4096
#: our heartbeats a leader remembers the sending time of (an ack names one; an older one is stale)
MAX_BEATS = 8


@dataclass(frozen=True)
class ElectionTimes:
    """Seconds."""

    grace_s: float = 0.4  #: after start, time to hear hellos and an existing leader
    window_s: float = 0.2  #: a voter waits this long for candidacies of a term before it votes
    patience_s: float = 0.6  #: an election not won in window + patience is tried again
    heartbeat_s: float = 1.0  #: a leader re-announces itself this often
    #: a follower that hears no heartbeat of its leader this long suspects it: frozen, cut off by a
    #: partition or a dead radio (its liveliness token lingers until the Zenoh lease ends), or a
    #: leader someone forged; it then stands or votes as if the leader were lost
    suspect_s: float = 3.0

    @property
    def lease_s(self) -> float:
        """A leader gives work while a majority acknowledged a heartbeat it sent less than this ago: midway
        between the heartbeat (an ack a little late is no lapse) and the suspicion (a follower that heard a
        heartbeat votes for another leader no earlier than ``suspect_s`` after it)."""
        return (self.heartbeat_s + self.suspect_s) / 2.0


class Society(QuorumRole):
    TEAM = "society"

    def __init__(self, port: Outbox, profile: CooperativeRobot, times: ElectionTimes = ElectionTimes(),
                 quorum: Quorum = Quorum()) -> None:
        self.port = port
        self.quorum = quorum
        #: the voters (see roster.py); None: none configured and no leader made one yet (bootstrap)
        self.roster: Roster | None = Roster(frozenset(quorum.voters)) if quorum.voters else None
        self.committed: RosterKey = (0, 0)  #: the newest roster key a majority acknowledged, as we know it
        self._old_voters: frozenset[str] = frozenset()  #: as leader: the roster a pending change replaces
        self.roster_acked: dict[str, RosterKey] = {}  #: as leader: follower -> the roster key it holds
        self.down_since: dict[str, float] = {}  #: voters whose token went, and when
        #: a restarted robot forgets how it voted: it votes again only after any election it could have
        #: voted in is over (set at start)
        self.votes_from = -math.inf
        #: a robot that just started follows no leader before this (its grace: the hellos' answers say which
        #: leaderships there were); the newest ``elected`` heard meanwhile is followed then. A restarted robot
        #: followed the first it heard, a resumed leader of term 1, and its terms went back when term 2's came
        self.follow_from = -math.inf
        self._early_elected: Elected | None = None
        #: the society book's (term, version) as we hold it (set by the node), for the up-to-date rule
        self.book_key = lambda: (0, 0)
        self.me = port.me
        self.profile = profile
        self.times = times
        self.score = round(profile.leadership_score(), 9)
        #: the live robots (liveliness is the authority) and the CR frames heard from them
        self.members: set[str] = {self.me}
        self.profiles: dict[str, CooperativeRobot] = {self.me: profile}
        self.role = Role.FOLLOWER
        self.term = 0  #: the highest term seen
        self.leader: str | None = None
        self.leader_term = 0  #: the term the current leader was elected in
        self.leader_score = 0.0
        self.leader_heard = 0.0  #: when the leader's last heartbeat arrived (driver's clock)
        self.candidates: dict[str, float] = {}  #: heard for ``self.term``
        #: the replicated state each candidate of ``self.term`` said it holds: the vote goes to the newest, then
        #: by rank (only the up-to-date can gather a majority: voters with older state voting by rank alone,
        #: themselves first, would leave it without one, and the society without a leader for ever)
        self.candidate_states: dict[str, tuple[int, ...]] = {}
        self.votes: set[str] = set()  #: received for ``self.term`` while a candidate
        self.voted: dict[int, str] = {}  #: term -> the candidate we voted for
        self.vote_at: float | None = None
        self.timer: float | None = None
        self._waited = False
        #: robots whose heartbeats stopped while their liveliness token lingers (frozen, cut off): shared with
        #: the node, which forgets a robot here as soon as it hears from it again
        self.suspected: set[str] = set()
        self.on_suspect = None  #: set by the node: called with (robot, now) when a leader is suspected
        #: candidacies heard while our leader seemed alive, with when: counted if we lose it within a window
        self._deferred: dict[str, tuple[Candidacy, float]] = {}
        #: (leader, term) of every leadership we heard announced, even one we did not follow (a side of a
        #: partition): such a leader's book may be merged into ours when it steps down
        self.heard_leaders: OrderedDict[tuple[str, int], None] = OrderedDict()
        #: the newest term of a leadership heard announced, or named by a member's hello: a leader of an older
        #: term is deposed, and we never follow it (a robot started again, knowing no leader, followed a
        #: resumed leader of term 1 after the society had elected one of term 3: its terms went back)
        self.top_leader_term = 0
        self.on_change = None  #: set by the node: called with (old_leader, new_leader, now)
        #: as leader: our recent heartbeats' ids, with when each was sent (the entry point's ``now``: it leaves
        #: after that, so a lease counted from it ends early, never late)
        self._beats: OrderedDict[str, float] = OrderedDict()
        #: as leader: follower -> when the newest heartbeat it acknowledged was sent (members only); the lease
        #: is read off the voters' entries, a handful (the roster's bound)
        self.acked: dict[str, float] = {}
        self.lease_held = False  #: as last recorded (``lease_held`` / ``lease_lost`` events)
        self.whereabouts = dict  #: set by the node: ``at`` and ``drift`` for our hellos (where we are)

    # --- helpers -----------------------------------------------------------------
    def _header(self, term: int, to: str | None = None) -> dict:
        d = dict(msg_id=self.port.new_id(), sender=self.me, term=term, team=self.TEAM)
        if to is not None:
            d["to"] = to
        return d

    def _best_known(self) -> str:
        """The best live candidate we know the frame of (maybe ourselves)."""
        live = [(round(self.profiles[r].leadership_score(), 9), r) for r in self.members
                if r in self.profiles and (r not in self.suspected or r == self.me) and self.is_voter(r)]
        return max(live, key=lambda sr: _rank(*sr))[1] if live else ""

    def _too_far_ahead(self, msg: Hello | Candidacy | Elected) -> bool:
        """Refuse (and count) a term no election could have reached yet."""
        if msg.term > self.term + MAX_TERM_AHEAD:
            self.port.refuse("term_ahead", msg)
            return True
        return False

    def _leader_alive(self) -> bool:
        return self.leader is not None and self.leader in self.members

    def _heard_leader(self, leader: str, term: int) -> None:
        self.heard_leaders[(leader, term)] = None
        self.top_leader_term = max(self.top_leader_term, term)
        while len(self.heard_leaders) > MAX_HEARD_LEADERS:
            self.heard_leaders.popitem(last=False)

    def _set_leader(self, leader: str, term: int, score: float, now: float) -> None:
        self._heard_leader(leader, term)
        old = self.leader
        if self.role is Role.LEADER and leader != self.me:
            self.port.record("stepped_down", self.term, because=leader)
        if not (self.role is Role.LEADER and leader == self.me and term == self.leader_term):
            self._beats.clear()
            self._forget_acks()  # a lease is of one leadership: this one starts with the acks of its first beat
            self.lease_held = False
            self.roster_acked = {}
            # a roster inherited uncommitted is committed by a majority of itself acknowledging our term's
            # heartbeats (Raft's leader commits an entry of its own term before it changes the configuration)
            self._old_voters = self.roster.voters if self.roster is not None else frozenset()
        self.leader, self.leader_term, self.leader_score = leader, term, score
        self.leader_heard = now
        self.term = max(self.term, term)
        # following a leader of a term spends our vote of it: a robot that learned the leader from its
        # Elected (a newcomer, one that was stopped) must not help elect a second leader of that term
        self.voted.setdefault(term, leader)
        self.role = Role.LEADER if leader == self.me else Role.FOLLOWER
        self.vote_at = None
        self._waited = False
        self.timer = now + self.times.heartbeat_s if self.role is Role.LEADER else None
        if leader != old:
            self.port.record("elected", term, leader=leader, score=score)
            if self.on_change is not None:
                self.on_change(old, leader, now)

    def _announce(self, now: float, to: str | None = None) -> None:
        """Tell every robot (or one), and the clients watching task status, that we lead."""
        self._beat(now, to)
        if to is None:
            self.port.send(Elected(**self._header(self.leader_term), score=self.score, **self._roster_fields()),
                           "status")

    def _beat(self, now: float, to: str | None = None) -> None:
        """An ``Elected`` as heartbeat, with the roster: to all, or to one robot; each follower acknowledges it."""
        msg = Elected(**self._header(self.leader_term, to), score=self.score, **self._roster_fields())
        self._beats[msg.msg_id] = now
        while len(self._beats) > MAX_BEATS:
            self._beats.popitem(last=False)
        if to is None:
            self.port.send(msg)
        else:
            self.port.send(msg, "inbox", to)

    def _ack(self, msg: Elected) -> None:
        key = self.roster.key if self.roster is not None else (0, 0)
        self.port.send(Ack(**self._header(msg.term, msg.sender), beat=msg.msg_id, roster=key), "inbox", msg.sender)

    # --- life --------------------------------------------------------------------
    def start(self, now: float) -> None:
        self.follow_from = now + self.times.grace_s
        if self.roster is not None:
            self.votes_from = now + self.times.window_s + self.times.patience_s
        self.port.send(Hello(**self._header(self.term), profile=self.profile, leader_term=self.top_leader_term,
                                **self.whereabouts()))
        self.timer = now + self.times.grace_s

    def hello_again(self, now: float) -> None:
        """Resumed after a stop: announce ourselves again; with no leader we know, wait a grace for the
        answers (the terms and the leader we missed) before standing. As leader, what our followers
        acknowledged before the stop is no lease: our clock left the stop out, theirs did not, and they
        may have elected another meanwhile: a heartbeat goes out now, and its acks (or a newer leader's
        ``elected``) decide."""
        self._forget_acks()
        self._check_lease(now)
        if self.role is Role.LEADER:
            self._beat(now)
        self.port.send(Hello(**self._header(self.term), profile=self.profile, leader_term=self.top_leader_term,
                                **self.whereabouts()))
        if self.role is Role.FOLLOWER and self.leader is None and self.vote_at is None:
            self.timer = max(self.timer or now, now + self.times.grace_s)

    def _campaign(self, term: int, now: float) -> None:
        if not self.is_voter():
            self._join_election(term, now)  # a member without a vote follows whoever the voters elect
            return
        self.role = Role.CANDIDATE
        self.term = term
        self.candidates = {self.me: self.score}
        self.candidate_states = {self.me: self.state_key()}
        self.votes = set()
        self.port.send(Candidacy(**self._header(term), score=self.score, state=self.state_key()))
        self.port.record("candidacy", term, score=self.score)
        self.vote_at = now + self.times.window_s
        self.timer = now + self.times.window_s + self.times.patience_s
        # our own vote waits the window: a robot that just started or resumed may know too few members yet,
        # and a majority of those must not elect it alone (the others' votes are not held back)

    def _join_election(self, term: int, now: float) -> None:
        """Candidacies for a new term arrived: vote after the window."""
        self.term = term
        self.role = Role.FOLLOWER
        self.candidates = {}
        self.candidate_states = {}
        self.votes = set()
        self.vote_at = now + self.times.window_s
        self.timer = now + self.times.window_s + self.times.patience_s

    def _cast_vote(self, now: float) -> None:
        self.vote_at = None
        if self.term in self.voted or not self.candidates or not self.is_voter():
            return
        if now < self.votes_from:
            self.vote_at = self.votes_from
            return
        best = max(self.candidates.items(),
                   key=lambda kv: (self.candidate_states.get(kv[0], ()), _rank(kv[1], kv[0])))[0]
        self.voted[self.term] = best
        for old in [t for t in self.voted if t < self.term - 8]:
            del self.voted[old]
        if best == self.me:
            self._count_vote(self.me, now)
        else:
            self.port.send(Vote(**self._header(self.term, best)), "inbox", best)

    def _count_vote(self, voter: str, now: float) -> None:
        self.votes.add(voter)
        if self.role is Role.CANDIDATE and len(self.votes & self._electorate()) >= self.majority():
            if self.roster is None:
                self.roster = bootstrap(self.me, self.members - self.suspected, self.quorum,
                                        lambda r: _rank(self._score_of(r), r), self.term)
                self.committed = self.roster.key
                self.port.record("roster", self.term, voters=sorted(self.roster.voters), key=list(self.roster.key))
            self._set_leader(self.me, self.term, self.score, now)
            self._announce(now)
            self._check_lease(now)

    def _suspect_at(self) -> float | None:
        if self.role is Role.FOLLOWER and self.leader is not None and self.leader != self.me:
            return self.leader_heard + self.times.suspect_s
        return None

    def handle_timer(self, now: float) -> None:
        self._check_lease(now)
        if self._early_elected is not None and now >= self.follow_from:
            early, self._early_elected = self._early_elected, None
            if self.leader is None:
                self.on_elected(early, now)  # the newest leadership heard in our grace
        if self.vote_at is not None and now >= self.vote_at:
            self._cast_vote(now)
        suspect = self._suspect_at()
        if suspect is not None and now >= suspect:
            self._lose_leader("no heartbeat", now)
        if self.timer is None or now < self.timer:
            return
        self.timer = None
        if self.role is Role.LEADER:
            self._beat(now)
            self.timer = now + self.times.heartbeat_s
            self._plan_roster(now)
            return
        if self._leader_alive():
            return
        # no leader: campaign if nobody better is alive, or once we have waited a patience already
        if self._best_known() == self.me or self._waited:
            self._waited = False
            self._campaign(self.term + 1, now)
        else:
            self._waited = True
            self.role = Role.FOLLOWER
            self.timer = now + self.times.patience_s

    def next_timer(self) -> float | None:
        times = [t for t in (self.timer, self.vote_at, self._suspect_at()) if t is not None]
        if self._early_elected is not None:
            times.append(self.follow_from)
        until = self.lease_until() if self.lease_held else math.inf
        if math.isfinite(until):
            times.append(until)  # (to record its end as it ends)
        return min(times, default=None)

    # --- messages ------------------------------------------------------------------
    def on_hello(self, msg: Hello, now: float) -> None:
        if msg.profile.id != msg.sender:
            self.port.refuse("profile_of_another", msg)
            return
        if self._too_far_ahead(msg):
            return
        self.profiles[msg.sender] = msg.profile
        if len(self.profiles) > MAX_PROFILES:  # ids come and go: keep the frames of members (and ours)
            for robot in [r for r in self.profiles if r not in self.members and r != self.me and r != msg.sender]:
                del self.profiles[robot]
        if msg.term > self.term and self.role is Role.FOLLOWER:
            self.term = msg.term  # learn how far terms have gone, so a new election goes beyond
        # (a hello's own term bounds the leadership it names: none is newer than an election it saw)
        self.top_leader_term = max(self.top_leader_term, min(msg.leader_term, msg.term))
        if msg.to is None:
            # a robot announcing itself: its inbox is surely declared by now, so answer it there
            self.port.send(Hello(**self._header(self.term, msg.sender), profile=self.profile,
                                     leader_term=self.top_leader_term, **self.whereabouts()),
                           "inbox", msg.sender)
            if self.role is Role.LEADER:
                self._announce(now, msg.sender)

    def on_candidacy(self, msg: Candidacy, now: float) -> None:
        if msg.sender not in self.members:
            self.port.refuse("not_member", msg)  # liveliness is the authority on who may stand
            return
        if self._too_far_ahead(msg):
            return
        if self.role is Role.LEADER:
            self.port.drop("leader_alive", msg)
            self._announce(now, msg.sender)  # someone missed us: tell it directly who leads
            return
        if self._leader_alive():
            self.port.drop("leader_alive", msg)  # our leader is alive and answers the candidate
            if msg.term > self.term:  # unless we lose it too in a moment: then this candidacy counts
                self._deferred[msg.sender] = (msg, now)
            return
        if msg.term < self.term:
            self.port.drop("stale", msg)
            return
        if not self.is_voter(msg.sender) or tuple(msg.state) < self.state_key():
            # a member without a vote does not stand; a candidate that missed state we hold must not lead
            # (it could undo a committed roster or book): no vote, but the term moves on, and we may stand
            self.port.drop("not_voter" if not self.is_voter(msg.sender) else "not_up_to_date", msg)
            if msg.term > self.term:
                self._campaign(msg.term, now)
            return
        if msg.term > self.term:
            if _rank(self.score, self.me) > _rank(msg.score, msg.sender):
                self._campaign(msg.term, now)  # we could win this one: stand too
            else:
                self._join_election(msg.term, now)
        elif self.vote_at is None and self.term not in self.voted:
            self.vote_at = now + self.times.window_s
        self.candidates[msg.sender] = msg.score
        self.candidate_states[msg.sender] = tuple(msg.state)
        if self.vote_at is not None and msg.sender != self.me and self.leader_term > 0 \
                and self._best_known() == msg.sender:
            # the best live robot we know stands to succeed a leader: nobody better can, so vote now (not in
            # the society's first election: robots still coming up, on hosts whose routers have not met
            # yet, must be heard within the window, or each group elects its own leader of term 1)
            self._cast_vote(now)

    def on_vote(self, msg: Vote, now: float) -> None:
        if msg.to != self.me:
            self.port.refuse("not_addressed", msg)
            return
        if msg.term != self.term or self.role is not Role.CANDIDATE:
            self.port.drop("stale", msg)
            return
        self._count_vote(msg.sender, now)

    def on_elected(self, msg: Elected, now: float) -> None:
        self._on_elected(msg, now)
        if self.role is Role.FOLLOWER and self.leader == msg.sender and self.leader_term == msg.term:
            self._adopt_roster(msg)
            self._ack(msg)  # a heartbeat of the leader we follow (maybe the one that made us follow it)

    def _on_elected(self, msg: Elected, now: float) -> None:
        if msg.sender == self.leader and msg.term == self.leader_term:
            self.leader_heard = now
            return  # heartbeat
        if msg.sender not in self.members:
            self.port.refuse("not_member", msg)
            return
        if self._too_far_ahead(msg):
            return
        if msg.term < self.top_leader_term and self.role is not Role.LEADER:
            self.port.drop("stale", msg)  # a newer leadership was announced: this one is deposed
            return
        if now < self.follow_from and self.leader is None and self.role is Role.FOLLOWER:
            if self._early_elected is None or msg.term >= self._early_elected.term:
                self._early_elected = msg
            self.voted.setdefault(msg.term, msg.sender)  # (as following it would: no vote for another of it)
            self.port.drop("early", msg)
            return
        self._heard_leader(msg.sender, msg.term)
        if msg.term < self.leader_term and self.role is not Role.LEADER:
            self.port.drop("stale", msg)  # a leader older than the last we followed (terms never go back)
            return
        newer = msg.term > self.leader_term if self.leader is not None else True
        if self.role is Role.LEADER:
            if msg.term > self.leader_term or (
                    msg.term == self.leader_term and _rank(msg.score, msg.sender) > _rank(self.score, self.me)):
                # a newer term, or a better leader of the same term (robots that started apart each
                # elected one before they heard of the other): step down
                self._set_leader(msg.sender, msg.term, msg.score, now)
            else:
                self.port.drop("stale", msg)
                self._announce(now, msg.sender)  # an older or worse leader: tell it
            return
        same_term_better = (msg.term == self.leader_term and self.leader is not None and
                            _rank(msg.score, msg.sender) > _rank(self.leader_score, self.leader))
        if msg.term > self.term or (msg.term == self.term and (self.leader is None or same_term_better or newer)) or (
                newer and not self._leader_alive()):
            # (a leader of the term we last voted in replaces one of an older term, even one heard again:
            # a frozen leader that resumed before it heard of its successor)
            self._set_leader(msg.sender, msg.term, msg.score, now)
        else:
            self.port.drop("stale", msg)

    def _lose_leader(self, why: str, now: float) -> None:
        """The leader is gone (``why`` "gone") or suspected: stand if nobody better is alive, else wait."""
        self.port.record("leader_lost", self.term, leader=self.leader, why=why)
        old, self.leader = self.leader, None
        self.role = Role.FOLLOWER
        if why != "gone" and old is not None and old != self.me:
            # its token lingers: the node suspects it (no candidate, no bidder, until heard again) unless it
            # still hears other messages of it; alone (no node), suspect it here
            if self.on_suspect is not None:
                self.on_suspect(old, now)
            else:
                self.suspected.add(old)
        if self.on_change is not None:
            self.on_change(old, None, now)
        deferred = [msg for msg, at in self._deferred.values() if now - at <= self.times.window_s + self.times.patience_s]
        self._deferred.clear()
        if self._best_known() == self.me:
            self._campaign(self.term + 1, now)
        else:
            self._waited = False
            self.timer = now + self.times.patience_s
        for msg in sorted(deferred, key=lambda m: m.term):
            if msg.sender in self.members:
                self.on_candidacy(msg, now)  # heard a moment before we noticed the loss ourselves

    def member_up(self, robot: str, now: float) -> None:
        # its profile arrives with its Hello; we answer that Hello, not the token, because a
        # newcomer's token can be visible before its inbox subscription is routed
        self.members.add(robot)
        self.down_since.pop(robot, None)

    def member_down(self, robot: str, now: float) -> None:
        self.members.discard(robot)
        if self.roster is not None and robot in self.roster.voters:
            self.down_since.setdefault(robot, now)
        self._set_ack(robot, None)  # (what it acknowledged counts only while its token is up)
        # its profile stays: a token that goes and comes back (a lease missed under load: every token of the
        # society goes at once for the robot whose session missed it) brings no new hello, and a robot whose
        # frame is unknown is called on every call (it cannot be bounded); a changed frame comes with a hello
        self.candidates.pop(robot, None)
        self.candidate_states.pop(robot, None)
        if robot == self.leader:
            self._lose_leader("gone", now)
        elif self.role is Role.CANDIDATE and self.votes and self.roster is None:
            self._count_vote(next(iter(self.votes)), now)  # (bootstrap) fewer live robots: maybe a majority now
