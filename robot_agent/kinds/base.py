"""The plug-in contract of a task kind: what a task needs, what it costs, how it is done or decomposed.

A kind is a plug-in: subclass :class:`TaskKind`, give it a ``name``, a
``skill`` and a pydantic ``Params`` model, and register it in a
:class:`KindRegistry` (``robot_agent.kinds.register`` adds it to the default
registry every robot of this process uses). The protocol core receives the
registry as an argument and calls a kind only through one guarded place
(``robot_agent.core.plugins``): whatever a kind raises or builds is checked
there, and a kind's error is its own or the remote party's fault, never the
robot's.

What the core asks of a kind: :meth:`TaskKind.params`, :meth:`TaskKind.can_do`,
:meth:`TaskKind.plan` (the paper's step 3: ``None`` means the robot does the
task alone; a :class:`Plan` is the decomposition's subtasks, relations C and
norms), :meth:`TaskKind.price` and :meth:`TaskKind.discovered` (what a target
the robot finds becomes). What the body executor asks: :meth:`TaskKind.waypoints`,
or, for a kind that ``tracks_target``, :meth:`TaskKind.steer`. What scenario
loading asks: :meth:`TaskKind.complete`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, ClassVar, Iterable

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from schemas import CooperativeRobot, Norms, Relation, Sensing, Task

from ..cost import route_time, travel_time

if TYPE_CHECKING:
    from schemas.scenario import Scenario

#: seconds a leader's bid grows per missing unit of organisation ability (0..1)
ORGANISE_PENALTY_S = 10.0
#: m, the largest coordinate a kind accepts: keeps every route and area finite and well-conditioned
MAX_COORD_M = 1e6
#: battery fraction at or below which a robot takes no body work: the reserve it keeps to withdraw in time
LOW_BATTERY = 0.05


@dataclass(frozen=True)
class BidContext:
    """What a contractor knows of itself when it prices a task."""

    profile: CooperativeRobot
    pose: tuple[float, float] | None  #: m, from the latest sensing; None before the first
    battery: float = 1.0
    actuator_ok: bool = True
    commitments: tuple[Task, ...] = field(default=())
    #: m, the places its commitments still take it through, in order (priced before a new task)
    committed_route: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class Discovery:
    """How a robot raises tasks for what it finds itself (evaders): passed to :meth:`TaskKind.discovered`."""

    pursuers: int = 3  #: ring size of a capture: the world's capture count
    ring_m: float = 1.0  #: m, inside the world's capture radius
    claim_window_s: float = 0.2  #: a lower id's claim within this window wins
    share_every_s: float = 0.5  #: a robot that sees a claimed target shares where, this often
    capture_reward: float = 10.0
    capture_deadline_s: float | None = None
    #: the arena's walls (x0, y0, x1, y1) m from the known map, if any: a capture ring counts them
    bounds: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class Plan:
    """A decomposition: the team's goals T, relations C and local norms R."""

    subtasks: tuple[Task, ...]
    relations: tuple[Relation, ...] = ()
    norms: Norms | None = None


@dataclass(frozen=True)
class Seen:
    """Where the task's target is, as the robot knows it now (m, m/s)."""

    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0


@dataclass(frozen=True)
class Steer:
    """What a tracking kind wants the body to do until the next sensing.

    Exactly one of ``goal`` (drive there, avoiding robots and obstacles) and
    ``velocity`` (m/s, world frame), unless ``done``.
    """

    goal: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None
    #: False: drive ``velocity`` as it is, into contact (pushing a box shoulder to shoulder);
    #: True: the nearest velocity that avoids robots and obstacles
    avoid: bool = True
    done: bool = False  #: the task is finished: the robot reports it done


@dataclass(frozen=True)
class Place:
    """Somewhere a task sends a robot or a body, checked against the world's walls and obstacles before
    the task is accepted (at scenario load and by a client of a running society): a point
    (``w`` = ``h`` = 0) or a ``w`` x ``h`` m rectangle centred at ``x``, ``y`` (m)."""

    field: str  #: the params it comes from, as an error names them: ``params.x, params.y``
    x: float
    y: float
    w: float = 0.0
    h: float = 0.0
    #: True: an area the robots cover (a sweep): it must lie in the world and may hold obstacles;
    #: False: a place to reach or to put a body: it must lie in the world, clear of every obstacle
    covered: bool = False


def subtask_prefix(task: Task, attempt: int) -> str:
    """Ids of a plan's subtasks start with this: a re-decomposition (``attempt`` > 0) gets fresh ids."""
    return f"{task.id}." if attempt == 0 else f"{task.id}.r{attempt}-"


def all_parallel(subtasks: tuple[Task, ...]) -> tuple[Relation, ...]:
    """Every pair of ``subtasks`` parallel: done together, each by a different robot."""
    return tuple(Relation(kind="parallel", a=a.id, b=b.id) for a, b in itertools.combinations(subtasks, 2))


class KindParams(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Bounds(BaseModel):
    """An axis-aligned box ``[x0, x1] x [y0, y1]`` m (a known arena's walls)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    x0: Coord
    y0: Coord
    x1: Coord
    y1: Coord

    @model_validator(mode="before")
    @classmethod
    def _from_sequence(cls, v: object) -> object:
        if isinstance(v, (list, tuple)):
            if len(v) != 4:
                raise ValueError("bounds are [x0, y0, x1, y1]")
            return dict(zip(("x0", "y0", "x1", "y1"), v))
        return v

    @model_validator(mode="after")
    def _ordered(self) -> "Bounds":
        if self.x1 <= self.x0 or self.y1 <= self.y0:
            raise ValueError("bounds need x0 < x1 and y0 < y1")
        return self

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x1, self.y1)

#: a finite coordinate (m) within ``MAX_COORD_M`` of the origin
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_COORD_M, le=MAX_COORD_M)]


class TaskKind:
    """Base class of a task kind."""

    name: ClassVar[str]
    skill: ClassVar[str]  #: a robot needs this skill in its Capability
    Params: ClassVar[type[KindParams]] = KindParams
    tracks_target: ClassVar[bool] = False  #: steered by :meth:`steer` around a target, not along waypoints
    #: a tracked target that moves by itself: unseen for long, it is searched for, not driven to
    target_moves: ClassVar[bool] = True

    def params(self, task: Task) -> KindParams:
        """The task's params, validated.

        Raises:
            ValueError: with the offending field named (``<kind> task <id>: params.<field>: <why>``).
        """
        try:
            return self.Params.model_validate(task.params)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"])
            where = f"params.{where}" if where else "params"
            raise ValueError(f"{task.kind} task {task.id}: {where}: {err['msg']}") from None

    def can_do(self, ctx: BidContext, task: Task) -> str | None:
        """None if this robot can take ``task`` (alone or as its organiser), else the reason it cannot."""
        if self.skill not in ctx.profile.capability.skills:
            return f"lacks skill {self.skill}"
        if not ctx.actuator_ok:
            return "actuator fault"
        if ctx.battery <= LOW_BATTERY:
            return "battery low"
        if ctx.pose is None:
            return "no pose yet"
        if self.plan(task, ctx.profile) is not None and ctx.profile.capability.organisation <= 0.0:
            return "cannot organise"
        return None

    def plan(self, task: Task, profile: CooperativeRobot, attempt: int = 0) -> Plan | None:
        """Step 3: None if ``profile``'s robot does ``task`` alone, else its decomposition.

        ``attempt`` counts re-decompositions after a failed team (step 9).
        """
        return None

    def discovered(self, target: str, target_kind: str, x: float, y: float, discovery: Discovery) -> Task | None:
        """The task a robot raises for a ``target`` of ``target_kind`` it sensed at (x, y) m, or None.

        The first finder organises it (the paper's pursuit-evasion example); the
        core knows no kind by name and asks every registered kind.
        """
        return None

    def complete(self, task: Task, scenario: "Scenario") -> Task:
        """``task`` with what ``scenario`` already says filled in (a box's place and size).

        Raises:
            ValueError: the task names something the world does not have, or asks for what its
                robots cannot do (``<kind> task <id>: params.<field>: <why>``).
        """
        return task

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        """The places (m) a robot doing ``task`` alone drives through, in order."""
        return []

    def places(self, task: Task) -> tuple[Place, ...]:
        """Where ``task`` sends a robot or a body, for the check against the world (none by default).

        Raises:
            ValueError: as :meth:`params`.
        """
        return ()

    def reach(self, task: Task) -> float:
        """How near (m) a waypoint of ``task`` counts as reached when the robot cannot get nearer (a
        broken robot's body stands on it). 0: only arrival counts (a place to be at); a sweep can pass
        a lane's end a lane's spacing off."""
        return 0.0

    def target(self, task: Task) -> str | None:
        """The id of the world body the task is about (a tracking kind steers around it)."""
        return None

    def steer(self, task: Task, sensing: Sensing, target: Seen, profile: CooperativeRobot) -> Steer:
        """Tracking kinds: what to do now, given the robot's sensing and where the target is."""
        raise NotImplementedError(f"kind {self.name} does not track a target")

    def anchor(self, task: Task) -> tuple[float, float] | None:
        """Where the task is (m): used to cost the trip to it and what comes after."""
        wps = self.waypoints(task)
        return wps[0] if wps else None

    def price(self, ctx: BidContext, task: Task) -> float:
        """Estimated cost (s) to this robot, after its commitments: least reward wins.

        Alone: the route through its commitments, then to and through the task's
        waypoints. As organiser: the trip to the task plus a penalty that falls
        with the robot's organisation ability (the best organiser wins).
        """
        assert ctx.pose is not None
        motion = ctx.profile.capability.motion
        route = list(ctx.committed_route)
        busy_s = route_time(ctx.pose, route, motion) if route else 0.0
        here = route[-1] if route else ctx.pose
        anchor = self.anchor(task) or here
        if self.plan(task, ctx.profile) is not None:
            return busy_s + travel_time(here, anchor, motion) + ORGANISE_PENALTY_S * (
                1.0 - ctx.profile.capability.organisation)
        return busy_s + route_time(here, self.waypoints(task) or [anchor], motion)



class KindRegistry:
    """The task kinds one robot knows, by name. Passed to the core; registering needs no core change."""

    def __init__(self, kinds: Iterable[TaskKind] = ()) -> None:
        self._kinds: dict[str, TaskKind] = {}
        for kind in kinds:
            self.register(kind)

    def register(self, kind: TaskKind) -> TaskKind:
        """Add ``kind`` (a later registration of the same name wins)."""
        self._kinds[kind.name] = kind
        return kind

    def get(self, task: Task) -> TaskKind:
        """The kind of ``task``.

        Raises:
            KeyError: no such kind is registered (the message names the known ones).
        """
        try:
            return self._kinds[task.kind]
        except KeyError:
            raise KeyError(f"unknown task kind {task.kind!r}; known: {sorted(self._kinds)}") from None

    def __iter__(self):
        return iter(list(self._kinds.values()))

    def __contains__(self, name: object) -> bool:
        return name in self._kinds
