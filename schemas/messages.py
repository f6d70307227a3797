"""Protocol messages between cooperative robots (contract net, society) and run events.

Contract-net performatives follow FIPA: call for proposals, propose, refuse,
accept (here ``award``), reject, then the contractor's confirm or decline, and
its done or failure; the manager may cancel; a contractor may withdraw.

Every protocol message carries the sender, a message id unique for that
sender, the manager's (or leader's) ``term`` in its ``team`` scope, and the
protocol version. A receiver that has seen a higher term for the scope drops
the message as stale.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from ._base import PROTOCOL_VERSION, FiniteFloat, Frozen, NonNegFloat, RobotId, TaskId
from .robot import CooperativeRobot
from .task import Norms, Relation, Task


class _Protocol(Frozen):
    v: int = PROTOCOL_VERSION
    msg_id: str = Field(min_length=1, max_length=128)
    sender: RobotId
    term: int = Field(default=0, ge=0)
    team: str = Field(default="society", min_length=1, max_length=128)


# --- contract net -----------------------------------------------------------


class Bid(Frozen):
    task_id: TaskId
    price: NonNegFloat  #: the bidder's estimated cost (s of work); least wins


#: m, a position a robot tells others (its sensed pose); bounded like a task kind's coordinates
Position = tuple[Annotated[float, Field(allow_inf_nan=False, ge=-1e6, le=1e6)],
                 Annotated[float, Field(allow_inf_nan=False, ge=-1e6, le=1e6)]]
#: m/s, how fast a robot may move until it speaks again (0: it stays where it is until given work)
Drift = Annotated[float, Field(ge=0.0, le=1e3, allow_inf_nan=False)]
#: s, the largest regret an award carries (the awarding team cannot staff its goals without the robot)
MAX_REGRET_S = 1e9
#: the highest team term an award may name (``Award.team_term``)
MAX_TEAM_TERM = 2**31
#: parts (subtasks at any depth) of one task a record or an award may name as done: a sweep's leaves and
#: the teams above them (``robot_agent/kinds/sweep.MAX_LEAVES`` leaves, a third as many teams)
MAX_DONE_PARTS = 6144
#: ids of a task's parts (at any depth below it) known done: a team formed anew for the task skips them
DoneParts = tuple[TaskId, ...]


class CallForProposals(_Protocol):
    """Broadcast: the manager offers ``items``; bidders answer within ``deadline_s`` seconds."""

    kind: Literal["cfp"] = "cfp"
    auction_id: str
    items: tuple[Task, ...] = Field(min_length=1, max_length=256)
    deadline_s: FiniteFloat = Field(gt=0)
    round: int = Field(default=1, ge=1)
    #: robots the manager waits for; a robot not named stays silent. Empty: every robot
    bidders: tuple[RobotId, ...] = ()
    #: the bidding rules in force for this call
    bid_while_busy: bool = False


#: an answer to a call says, per item, the highest term of the item's team (a team is named by its task)
#: the bidder heard of: a team formed for the item anew starts above it (``Award.team_term``)
KnownTerms = dict[TaskId, Annotated[int, Field(ge=1)]]


class Propose(_Protocol):
    kind: Literal["propose"] = "propose"
    to: RobotId
    auction_id: str
    bids: tuple[Bid, ...] = Field(min_length=1)
    known_terms: KnownTerms = Field(default_factory=dict, max_length=256)
    at: Position | None = None  #: the bidder's pose when it answered (the manager learns who is near)
    drift: Drift | None = None  #: how fast it may move from ``at`` until it speaks again; None: its top speed


class Refuse(_Protocol):
    kind: Literal["refuse"] = "refuse"
    to: RobotId
    auction_id: str
    reason: str = ""
    known_terms: KnownTerms = Field(default_factory=dict, max_length=256)
    at: Position | None = None  #: as in ``propose``
    drift: Drift | None = None


class Award(_Protocol):
    """Accept-proposal: the manager gives ``task`` to the receiver at ``price``."""

    kind: Literal["award"] = "award"
    to: RobotId
    auction_id: str
    task: Task
    price: NonNegFloat
    norms: Norms = Norms()
    relations: tuple[Relation, ...] = ()
    #: the least term a team formed for ``task`` starts in: above every earlier team's for the same task
    team_term: int = Field(default=1, ge=1, le=MAX_TEAM_TERM)
    #: s, how much more the awarding team's assignment costs without the receiver: a robot awarded in two
    #: calls at once keeps the award with the greater regret and declines the other
    regret: float = Field(default=0.0, ge=0.0, le=MAX_REGRET_S, allow_inf_nan=False)
    #: parts of ``task`` already done under an earlier team for it (its leader's word, passed up the tree):
    #: a team the receiver forms for ``task`` does not do them again
    done_parts: DoneParts = Field(default=(), max_length=MAX_DONE_PARTS)
    #: the highest term heard of a team formed for each part of ``task`` (at any depth) under an earlier team
    #: for it: a team formed for the part anew starts above it (and above its successor elections)
    part_terms: KnownTerms = Field(default_factory=dict, max_length=MAX_DONE_PARTS)


class Reject(_Protocol):
    """Reject-proposal, broadcast once when an auction closes.

    Every bidder of ``auction_id`` not named in ``awarded`` has lost and its bids
    are released; one broadcast instead of one message per loser.
    """

    kind: Literal["reject"] = "reject"
    auction_id: str
    awarded: tuple[RobotId, ...] = ()


class Confirm(_Protocol):
    kind: Literal["confirm"] = "confirm"
    to: RobotId
    auction_id: str
    task_id: TaskId


class Decline(_Protocol):
    kind: Literal["decline"] = "decline"
    to: RobotId
    auction_id: str
    task_id: TaskId
    reason: str = ""
    #: we led a team for the task and were replaced while frozen or cut off: this robot leads it now (the
    #: manager gives it the goal, as on its hand-over, if the team it knows names it)
    successor: RobotId | None = None


class Done(_Protocol):
    kind: Literal["done"] = "done"
    to: RobotId
    task_id: TaskId
    result: dict[str, Any] = Field(default_factory=dict)


class Failure(_Protocol):
    kind: Literal["failure"] = "failure"
    to: RobotId
    task_id: TaskId
    reason: str


class Withdraw(_Protocol):
    """The holder cannot or will not finish (breakdown, income or constraints changed)."""

    kind: Literal["withdraw"] = "withdraw"
    to: RobotId
    task_id: TaskId
    reason: str


class Cancel(_Protocol):
    kind: Literal["cancel"] = "cancel"
    to: RobotId
    task_id: TaskId
    reason: str = ""
    #: who holds the goal now, if the manager knows another holder (a team's successor named as another
    #: holder its own predecessor hands the goal over instead of letting its team go)
    holder: RobotId | None = None


# --- society ----------------------------------------------------------------


class Hello(_Protocol):
    """A robot's CR frame: broadcast once on joining, sent directly to each newcomer."""

    kind: Literal["hello"] = "hello"
    profile: CooperativeRobot
    to: RobotId | None = None
    #: the newest society term whose leader the sender heard announced (0: none): a robot started again
    #: never follows a leader older than that, though it knows no leader yet
    leader_term: int = Field(default=0, ge=0)
    at: Position | None = None  #: its pose, if it has one yet (as in ``propose``)
    drift: Drift | None = None


#: a count that orders replicated state (a roster's or a book's term or version)
_Count = Annotated[int, Field(ge=0, le=2**62)]


class Candidacy(_Protocol):
    """Competitive bid to lead the society in ``term``: the highest score wins, ties to the lower id."""

    kind: Literal["candidacy"] = "candidacy"
    score: FiniteFloat
    #: the candidate's replicated state: its roster's (term, version), then its society book's (term,
    #: version); a voter whose own is newer does not vote for it (Raft's up-to-date rule)
    state: tuple[_Count, _Count, _Count, _Count] = (0, 0, 0, 0)


class Vote(_Protocol):
    """A robot's one vote in ``term``: for the best candidate it heard within the voting window."""

    kind: Literal["vote"] = "vote"
    to: RobotId


class Elected(_Protocol):
    """The sender leads ``team`` from ``term`` on; sent to all, and directly to each newcomer."""

    kind: Literal["elected"] = "elected"
    score: FiniteFloat
    to: RobotId | None = None
    #: the society's roster as its leader holds it (empty: a team's leader, or no roster yet), its (term,
    #: version), and the (term, version) of the newest roster a majority of voters acknowledged
    voters: tuple[RobotId, ...] = Field(default=(), max_length=64)
    roster: tuple[_Count, _Count] = (0, 0)
    committed: tuple[_Count, _Count] = (0, 0)


class Ack(_Protocol):
    """A follower heard its society leader's ``beat`` (an ``elected``'s ``msg_id``), in ``term``: the leader
    gives work only while a majority of the society has acknowledged a recent heartbeat (its lease)."""

    kind: Literal["ack"] = "ack"
    to: RobotId
    beat: str = Field(min_length=1, max_length=128)
    roster: tuple[_Count, _Count] = (0, 0)  #: the (term, version) of the roster the follower holds now


class Claim(_Protocol):
    """The first finder of a target organises the task it raises (the paper's rule).

    Broadcast when a robot first senses an unclaimed target; of two claims made
    within one claim window the lower robot id wins. The winner broadcasts again
    with ``organising`` set, and answers any later claim directly with that. The
    society leader adopts the organised task as a goal held by the finder.
    """

    kind: Literal["claim"] = "claim"
    task: Task
    #: false while the claim window is open; true once the sender organises the task, and then
    #: final: a later claim for the same target yields to it, whatever its id
    organising: bool = False


class Sighting(_Protocol):
    """Where a robot working on a target saw it (m, m/s), for team-mates that cannot see it."""

    kind: Literal["sighting"] = "sighting"
    target: str = Field(min_length=1, max_length=64)
    x: FiniteFloat
    y: FiniteFloat
    vx: FiniteFloat = 0.0
    vy: FiniteFloat = 0.0


class TaskSubmit(_Protocol):
    """A client submits a task to the society; repeated until accepted (idempotent by task id)."""

    kind: Literal["submit"] = "submit"
    task: Task


class TaskCancel(_Protocol):
    """A client withdraws a task: the society leader fails it (``reason``) and cancels its holder; an unknown
    or finished task is answered with a :class:`TaskRejected`."""

    kind: Literal["cancel_task"] = "cancel_task"
    task_id: TaskId
    reason: str = Field(default="", max_length=200)


class TaskAccepted(_Protocol):
    kind: Literal["accepted"] = "accepted"
    to: str
    task_id: TaskId


class TaskRejected(_Protocol):
    kind: Literal["rejected"] = "rejected"
    to: str
    task_id: str
    reason: str


TaskState = Literal["pending", "announced", "awarded", "confirmed", "done", "failed"]


class TaskStatus(_Protocol):
    """Broadcast by the task's manager whenever its state changes."""

    kind: Literal["status"] = "status"
    task_id: TaskId
    state: TaskState
    task_kind: str = ""
    robot: RobotId | None = None
    price: NonNegFloat | None = None
    reason: str = ""


# --- replicated state: a team (and the society) survives its leader ---------


class GoalRecord(Frozen):
    """One goal of a manager's book, as its manager knows it."""

    task: Task
    state: TaskState
    holder: RobotId | None = None
    price: NonNegFloat | None = None
    auction_id: str | None = Field(default=None, max_length=128)
    reason: str = Field(default="", max_length=1000)
    #: the holder's team, as its leader last replicated it: who may hand the goal over if the holder is lost
    team: tuple[RobotId, ...] = Field(default=(), max_length=256)
    team_term: int = Field(default=0, ge=0)  #: the highest term of that team heard of
    #: parts of the goal done below it, as its holder's team last replicated them (an open goal only)
    done_parts: DoneParts = Field(default=(), max_length=MAX_DONE_PARTS)
    #: the highest term heard of a team formed for each part below it (an open goal only)
    part_terms: KnownTerms = Field(default_factory=dict, max_length=MAX_DONE_PARTS)


class TeamState(_Protocol):
    """A team leader's state, replicated to each member (and the parent manager) on every change and every
    heartbeat; ``team``/``term`` are the team's. A member that hears none for ``suspect_s`` suspects the
    leader; the members elect a successor from it (candidacy, vote, elected with ``team`` set)."""

    kind: Literal["team_state"] = "team_state"
    to: RobotId
    version: int = Field(ge=0)
    task: Task  #: the team's task, the one its leader decomposed
    parent: RobotId  #: the manager that awarded the team's task
    parent_team: str = Field(min_length=1, max_length=128)
    parent_term: int = Field(ge=0)
    auction_id: str = Field(max_length=128)
    price: NonNegFloat
    goals: tuple[GoalRecord, ...] = Field(default=(), max_length=256)
    relations: tuple[Relation, ...] = Field(default=(), max_length=4096)
    norms: Norms = Norms()
    members: tuple[RobotId, ...] = Field(default=(), max_length=256)  #: who may succeed the leader
    #: the leader's parent was lost or replaced and it waits for the award of the parent's successor (which
    #: answers with the award again: one sent while the leader did not know its sender as leader was lost)
    parent_waits: bool = False


class SocietyBook(_Protocol):
    """The society leader's book of accepted tasks, broadcast on every change: a new leader continues
    every task in it, without a client resubmitting.

    ``base`` None: the whole book. Else a change: only the records that changed since version ``base``
    (one per task id, replacing the older record of it); it applies to a copy at exactly ``base``. The
    whole book follows within a heartbeat of any change, so a robot that missed a change catches up."""

    kind: Literal["book"] = "book"
    version: int = Field(ge=0)
    goals: tuple[GoalRecord, ...] = Field(default=(), max_length=2048)
    base: int | None = Field(default=None, ge=0)


class Handover(_Protocol):
    """A team's successor tells the parent manager it now holds the team's task (``team``/``term`` are the
    parent's), instead of the parent auctioning the whole task again."""

    kind: Literal["handover"] = "handover"
    to: RobotId
    task_id: TaskId
    previous: RobotId  #: the lost leader
    team_term: int = Field(ge=1)  #: the successor's term in the team


class Free(_Protocol):
    """Broadcast when a robot stops holding anything (its work done, given back or cancelled): it is free
    again, at ``at``. Managers call by what they know of who is free and where (docs/protocol.md)."""

    kind: Literal["free"] = "free"
    at: Position | None = None
    drift: Drift | None = None


# --- evidence ---------------------------------------------------------------


class Event(Frozen):
    """A structured event a process records for the run log (not a protocol message)."""

    kind: Literal["event"] = "event"
    v: int = PROTOCOL_VERSION
    ts: float  #: wall-clock seconds since the epoch, for ordering across processes
    robot: str
    term: int = 0
    name: str
    data: dict[str, Any] = Field(default_factory=dict)
