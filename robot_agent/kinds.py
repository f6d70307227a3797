"""Task kinds: what a task needs, what it costs a robot, how it is done alone or decomposed.

A kind is a plug-in: subclass :class:`TaskKind`, give it a ``name``, a
``skill`` and a pydantic ``Params`` model, and :func:`register` it. The
protocol core only calls the methods here; it knows no kind by name.

The paper's step 3 lives in :meth:`TaskKind.plan`: ``None`` means the robot
does the task alone; a :class:`Plan` is the decomposition tactic's subtasks
(each with its organisation income), their relations C and the team's norms.

A kind is also its own controller. Most kinds are done by driving through
:meth:`TaskKind.waypoints`; a kind that ``tracks_target`` (a moving evader, a
box being pushed) is steered each sensing by :meth:`TaskKind.steer`, which
turns what the robot senses into a goal point or a velocity, and says when
the task is done.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from schemas import CooperativeRobot, Motion, Norms, Relation, Sensing, Task
from schemas.robot import BODY_MASS_KG
from schemas.scenario import Scenario

from .cost import route_time, travel_time

#: seconds a leader's bid grows per missing unit of organisation ability (0..1)
ORGANISE_PENALTY_S = 10.0


@dataclass(frozen=True)
class BidContext:
    """What a contractor knows of itself when it prices a task."""

    profile: CooperativeRobot
    pose: tuple[float, float] | None  #: m, from the latest sensing; None before the first
    battery: float = 1.0
    actuator_ok: bool = True
    commitments: tuple[Task, ...] = field(default=())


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
    x0: float = Field(allow_inf_nan=False)
    y0: float = Field(allow_inf_nan=False)
    x1: float = Field(allow_inf_nan=False)
    y1: float = Field(allow_inf_nan=False)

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
        if ctx.battery <= 0.05:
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

    def complete(self, task: Task, scenario: Scenario) -> Task:
        """``task`` with what ``scenario`` already says filled in (a box's place and size).

        Raises:
            ValueError: the task names something the world does not have, or asks for what its
                robots cannot do (``<kind> task <id>: params.<field>: <why>``).
        """
        return task

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        """The places (m) a robot doing ``task`` alone drives through, in order."""
        return []

    def target(self, task: Task) -> str | None:
        """The id of the world body a tracking kind steers around."""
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
        route = [p for held in ctx.commitments for p in kind_of(held).waypoints(held)]
        busy_s = route_time(ctx.pose, route, motion) if route else 0.0
        here = route[-1] if route else ctx.pose
        anchor = self.anchor(task) or here
        if self.plan(task, ctx.profile) is not None:
            return busy_s + travel_time(here, anchor, motion) + ORGANISE_PENALTY_S * (
                1.0 - ctx.profile.capability.organisation)
        return busy_s + route_time(here, self.waypoints(task) or [anchor], motion)


class VisitParams(KindParams):
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    radius: float = Field(default=0.5, gt=0, allow_inf_nan=False)  #: arrival radius, m


class Visit(TaskKind):
    """Go to a waypoint: the spine's task kind."""

    name = "visit"
    skill = "visit"
    Params = VisitParams

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        p = self.params(task)
        return [(p.x, p.y)]


class SweepParams(KindParams):
    """Cover the rectangle [x0, x1] x [y0, y1] (m) with lanes ``lane_m`` apart."""

    x0: float = Field(allow_inf_nan=False)
    y0: float = Field(allow_inf_nan=False)
    x1: float = Field(allow_inf_nan=False)
    y1: float = Field(allow_inf_nan=False)
    lane_m: float = Field(default=2.0, gt=0.1, allow_inf_nan=False)
    #: an area up to this (m^2) is swept by one robot; a larger one is split
    max_area_alone: float = Field(default=64.0, gt=0, allow_inf_nan=False)
    #: parts per split: 2 (halves along the longer side) or 4 (quadrants)
    split: int = Field(default=4, ge=2, le=4)

    @model_validator(mode="after")
    def _ordered(self) -> "SweepParams":
        if self.x1 <= self.x0 or self.y1 <= self.y0:
            raise ValueError("needs x0 < x1 and y0 < y1")
        if self.split == 3:
            raise ValueError("split must be 2 or 4")
        return self


class Sweep(TaskKind):
    """Cover an area; a large one is split recursively, so big areas form deep organisations."""

    name = "sweep"
    skill = "sweep"
    Params = SweepParams

    def plan(self, task: Task, profile: CooperativeRobot, attempt: int = 0) -> Plan | None:
        p = self.params(task)
        if (p.x1 - p.x0) * (p.y1 - p.y0) <= p.max_area_alone * (1 + 1e-9):  # halved floats round
            return None
        xm, ym = (p.x0 + p.x1) / 2, (p.y0 + p.y1) / 2
        split = p.split if attempt % 2 == 0 else 6 - p.split  # a re-decomposition merges (4 -> 2) or splits
        prefix = subtask_prefix(task, attempt)
        if split == 4:
            rects = [(p.x0, p.y0, xm, ym), (xm, p.y0, p.x1, ym), (p.x0, ym, xm, p.y1), (xm, ym, p.x1, p.y1)]
        elif p.x1 - p.x0 >= p.y1 - p.y0:
            rects = [(p.x0, p.y0, xm, p.y1), (xm, p.y0, p.x1, p.y1)]
        else:
            rects = [(p.x0, p.y0, p.x1, ym), (p.x0, ym, p.x1, p.y1)]
        share = task.reward / len(rects)  # income by complexity: equal areas, equal shares
        subtasks = tuple(
            Task(id=f"{prefix}{i}", kind=self.name, reward=round(share, 6), parent=task.id, level=task.level + 1,
                 deadline_s=task.deadline_s,
                 params={**task.params, "x0": r[0], "y0": r[1], "x1": r[2], "y1": r[3]})
            for i, r in enumerate(rects, 1)
        )
        return Plan(subtasks, all_parallel(subtasks))

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        """A lawnmower path: lanes along x, ``lane_m`` apart, half a lane in from the edges."""
        p = self.params(task)
        lanes = max(1, math.ceil((p.y1 - p.y0) / p.lane_m))
        step = (p.y1 - p.y0) / lanes
        inset = min(step / 2, (p.x1 - p.x0) / 2)
        pts = []
        for i in range(lanes):
            y = p.y0 + step * (i + 0.5)
            ends = [(p.x0 + inset, y), (p.x1 - inset, y)]
            pts += ends if i % 2 == 0 else ends[::-1]
        return pts

    def anchor(self, task: Task) -> tuple[float, float]:
        p = self.params(task)
        return ((p.x0 + p.x1) / 2, (p.y0 + p.y1) / 2)


class CaptureParams(KindParams):
    """Capture evader ``target``, last seen at (``x``, ``y``) m, with ``pursuers`` robots around it."""

    target: str = Field(min_length=1, max_length=64)
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    pursuers: int = Field(default=3, ge=1, le=16)
    ring_m: float = Field(default=1.0, gt=0, allow_inf_nan=False)  #: radius of the closed ring, m
    #: radius of the waiting ring, m: slots are held this far out until the ring is complete
    far_m: float = Field(default=5.5, gt=0, allow_inf_nan=False)
    #: the arena (x0, y0, x1, y1) m, if the robots know it: walls close a ring's gaps too
    bounds: Bounds | None = None


class Capture(TaskKind):
    """Pursuit-evasion: an evader faster than any pursuer is caught only by a ring of them.

    Always decomposed: ``pursuers`` encirclement slots at equal angles, all parallel
    (the structure norm sends each to a different robot).
    """

    name = "capture"
    skill = "capture"
    Params = CaptureParams

    def plan(self, task: Task, profile: CooperativeRobot, attempt: int = 0) -> Plan:
        p = self.params(task)
        share = task.reward / p.pursuers
        prefix = subtask_prefix(task, attempt)  # a retry, with fresh goals
        subtasks = tuple(
            Task(id=f"{prefix}{i}", kind="encircle", reward=round(share, 6), parent=task.id,
                 level=task.level + 1, deadline_s=task.deadline_s,
                 params={"target": p.target, "x": p.x, "y": p.y, "ring_m": p.ring_m, "far_m": p.far_m,
                         "of": p.pursuers, "angle": round(2 * math.pi * i / p.pursuers, 9),
                         **({"bounds": list(p.bounds.as_tuple())} if p.bounds is not None else {})})
            for i in range(p.pursuers)
        )
        return Plan(subtasks, all_parallel(subtasks))

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        p = self.params(task)
        return [(p.x, p.y)]


class EncircleParams(KindParams):
    target: str = Field(min_length=1, max_length=64)
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    angle: float = Field(allow_inf_nan=False)  #: rad, the slot's bearing from the target
    ring_m: float = Field(default=1.0, gt=0, allow_inf_nan=False)
    far_m: float = Field(default=5.5, gt=0, allow_inf_nan=False)
    of: int = Field(default=3, ge=1, le=16)  #: slots in the ring
    bounds: Bounds | None = None


class Encircle(TaskKind):
    """Hold one slot of the ring around a moving target until the world declares it captured."""

    name = "encircle"
    skill = "capture"
    Params = EncircleParams
    tracks_target = True  #: the driver steers to the target's live position, not to fixed waypoints
    LOOKAHEAD_S: ClassVar[float] = 0.5  #: aim where the target will be this much later
    JOIN_M: ClassVar[float] = 1.5  #: a robot this far outside the waiting ring counts as having joined it
    #: a robot holds a slot's sector if its bearing from the target is this fraction of half the
    #: angle between slots away from the slot's own bearing
    SECTOR: ClassVar[float] = 0.6
    WALL_MARGIN_M: ClassVar[float] = 0.6  #: slots are kept this far inside known bounds
    ORBIT_STEP: ClassVar[float] = math.pi / 4  #: rad; a robot far round the ring from its slot goes this far at a time

    def target(self, task: Task) -> str:
        return str(self.params(task).target)

    def steer(self, task: Task, sensing: Sensing, target: Seen, profile: CooperativeRobot) -> Steer:
        """Wait on the far ring until every slot's sector is held, then close in together.

        A sector is held by a robot (ourselves or a neighbour, team-mate or not)
        whose bearing from the target, or from where the target will be in
        ``LOOKAHEAD_S`` (the slots' centre), is near the slot's, and that is at
        most ``JOIN_M`` beyond the waiting ring; or by a known wall nearer than
        the waiting ring in that direction. Robots that merely arrive together
        from one side do not close the ring (the target would flee through the
        open side); as the ring closes every robot stays in its sector, so the
        ring does not open again. Each robot decides from its own sensing.
        Capture is the world's decision: the driver ends the task on its event.
        """
        p = self.params(task)
        here = (target.x, target.y)
        ahead = (target.x + target.vx * self.LOOKAHEAD_S, target.y + target.vy * self.LOOKAHEAD_S)
        robots = [(sensing.x, sensing.y)] + [(n.x, n.y) for n in sensing.neighbours]
        reach, width = p.far_m + self.JOIN_M, self.SECTOR * math.pi / p.of
        bearings = [math.atan2(y - c[1], x - c[0]) for x, y in robots if math.dist((x, y), here) <= reach
                    for c in (here, ahead)]

        def held(a: float) -> bool:
            if p.bounds is not None and _to_bounds(here, a, p.bounds.as_tuple()) <= p.far_m:
                return True
            return any(abs(_wrap(b - a)) <= width for b in bearings)

        if p.bounds is None:  # no map: enough robots near the target (they may all be on one side)
            closed = len(bearings) >= 2 * p.of and math.dist(robots[0], here) <= reach
        else:
            closed = all(held(p.angle + 2 * math.pi * k / p.of) for k in range(p.of))
        goal = self.slot(task, ahead, closed)
        mine = math.atan2(sensing.y - here[1], sensing.x - here[0])
        turn = _wrap(p.angle - mine)
        if not closed and abs(turn) > self.ORBIT_STEP and math.dist(robots[0], here) <= reach + self.JOIN_M:
            # Round the waiting ring to our slot, not straight past the target (it would flee).
            a = mine + math.copysign(self.ORBIT_STEP, turn)
            goal = (ahead[0] + p.far_m * math.cos(a), ahead[1] + p.far_m * math.sin(a))
        if p.bounds is not None:
            m = self.WALL_MARGIN_M
            x0, y0, x1, y1 = p.bounds.as_tuple()
            goal = (min(max(goal[0], x0 + m), x1 - m), min(max(goal[1], y0 + m), y1 - m))
        return Steer(goal=goal)

    def slot(self, task: Task, target_xy: tuple[float, float], closed: bool = True) -> tuple[float, float]:
        """The slot's point (m): on the closed ring, or on the waiting ring while it forms."""
        p = self.params(task)
        r = p.ring_m if closed else p.far_m
        return (target_xy[0] + r * math.cos(p.angle), target_xy[1] + r * math.sin(p.angle))

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        p = self.params(task)
        return [self.slot(task, (p.x, p.y))]


class TransportParams(KindParams):
    """Push box ``box`` (``w`` x ``h`` m, now centred at ``x``, ``y``) until its centre is within
    ``tolerance_m`` of (``gx``, ``gy``), with ``pushers`` robots pushing together."""

    box: str = Field(min_length=1, max_length=64)
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    gx: float = Field(allow_inf_nan=False)
    gy: float = Field(allow_inf_nan=False)
    w: float = Field(default=2.0, gt=0, allow_inf_nan=False)
    h: float = Field(default=2.0, gt=0, allow_inf_nan=False)
    pushers: int = Field(default=3, ge=1, le=8)
    tolerance_m: float = Field(default=0.5, gt=0.05, allow_inf_nan=False)


class PushParams(TransportParams):
    slot: int = Field(default=0, ge=0)  #: this robot's place along the rear face, 0 ..``pushers - 1``

    @model_validator(mode="after")
    def _slot_in_range(self) -> "PushParams":
        if self.slot >= self.pushers:
            raise ValueError(f"slot {self.slot} of {self.pushers} pushers")
        return self


#: m a pusher waits behind its contact point until the team is in place
PUSH_STAGE_M = 0.25
PUSH_BAND_M = 0.6  #: m behind the stage points that still counts as being behind the face
PUSH_SLOT_TOLERANCE_M = 0.3  #: m along the face a pusher may be from its slot and push
PUSH_SPEED = 0.5  #: m/s, box speed the pushers aim for
PUSH_LATERAL_GAIN = 2.0  #: 1/s, pull back to one's own slot along the face while pushing


@dataclass(frozen=True)
class _PushFrame:
    """The current leg of a push, in the box's frame: ``d`` along the push, ``across`` it."""

    d: tuple[float, float]
    across: tuple[float, float]
    half_along: float  #: m, half the box's size along ``d``
    half_across: float
    offset: float  #: m, this slot's place along the rear face from its middle
    touch: float  #: m behind the box centre, the centre of a robot touching the rear face
    left: float  #: m still to go on this leg

    @classmethod
    def of(cls, p: TransportParams, slot: int, box: Seen, radius: float) -> "_PushFrame":
        dx, dy = p.gx - box.x, p.gy - box.y
        if abs(dx) > p.tolerance_m / 2:
            d, across, half_along, half_across, left = (math.copysign(1.0, dx), 0.0), (0.0, 1.0), p.w / 2, p.h / 2, abs(dx)
        else:
            d, across, half_along, half_across, left = (0.0, math.copysign(1.0, dy)), (1.0, 0.0), p.h / 2, p.w / 2, abs(dy)
        offset = -half_across + 2 * half_across * (slot + 0.5) / p.pushers
        return cls(d, across, half_along, half_across, offset, half_along + radius, left)

    def relative(self, box: Seen, x: float, y: float) -> tuple[float, float]:
        """(along, across) of a point from the box centre, m."""
        rx, ry = x - box.x, y - box.y
        return rx * self.d[0] + ry * self.d[1], rx * self.across[0] + ry * self.across[1]

    def stage(self, box: Seen) -> tuple[float, float]:
        """Where the pusher waits: ``PUSH_STAGE_M`` behind its point of the rear face."""
        back = self.touch + PUSH_STAGE_M
        return (box.x - self.d[0] * back + self.across[0] * self.offset,
                box.y - self.d[1] * back + self.across[1] * self.offset)


def push_steer(p: TransportParams, slot: int, sensing: Sensing, box: Seen, radius: float) -> Steer:
    """One pusher of a team of ``p.pushers``, slot ``slot`` along the box's rear face.

    The box goes along x until it is within half the tolerance there, then along
    y (contacts are frictionless: a push acts along the face's normal). Each
    pusher stands behind its point of the rear face and pushes only when the
    whole team is behind that face: a box too heavy for fewer robots would not
    move anyway, and a push that starts together keeps the box square to its
    path. Done when the box's centre is within the tolerance of the goal.
    """
    if math.hypot(p.gx - box.x, p.gy - box.y) <= p.tolerance_m:
        return Steer(done=True)
    f = _PushFrame.of(p, slot, box, radius)

    def behind(x: float, y: float) -> bool:  # in the band behind the rear face, within its span
        a, c = f.relative(box, x, y)
        return -(f.touch + PUSH_STAGE_M + PUSH_BAND_M) <= a <= -f.half_along and abs(c) <= f.half_across

    along, side = f.relative(box, sensing.x, sensing.y)
    # Slots can be closer than the clearance the controller keeps between robots, so a pusher may
    # wait a little behind or beside its stage point: anywhere in the band near its slot will do.
    in_place = behind(sensing.x, sensing.y) and abs(side - f.offset) <= PUSH_SLOT_TOLERANCE_M
    team = int(behind(sensing.x, sensing.y)) + sum(behind(n.x, n.y) for n in sensing.neighbours)
    if not (in_place and team >= p.pushers):
        return Steer(goal=f.stage(box))
    speed = min(PUSH_SPEED, max(0.15, 0.8 * f.left))
    lateral = max(-0.3, min(0.3, PUSH_LATERAL_GAIN * (f.offset - side)))
    v = (f.d[0] * speed + f.across[0] * lateral, f.d[1] * speed + f.across[1] * lateral)
    return Steer(velocity=v, avoid=False)  # into the box, shoulder to shoulder


class Transport(TaskKind):
    """A heavy box that only ``pushers`` robots pushing together can move: a tightly coupled task.

    Decomposed into ``pushers`` parallel push slots along the box's rear face;
    with one pusher the robot does it alone.
    """

    name = "transport"
    skill = "push"
    Params = TransportParams
    tracks_target = True
    target_moves = False

    def complete(self, task: Task, scenario: Scenario) -> Task:
        boxes = scenario.world.boxes
        box_id = task.params.get("box")
        box = next((b for b in boxes if b.id == box_id), None)
        where = f"{task.kind} task {task.id}: params"
        if box is None:
            known = ", ".join(b.id for b in boxes) or "none"
            raise ValueError(f"{where}.box: no box {box_id!r} in world.boxes (boxes: {known})")
        task = task.model_copy(update={"params": {"x": box.x, "y": box.y, "w": box.w, "h": box.h, **task.params}})
        p = self.params(task)
        motion = scenario.profile.capability.motion
        push = p.pushers * BODY_MASS_KG * motion.max_accel
        if push <= box.resisting_n():
            raise ValueError(f"{where}.pushers: {p.pushers} robots push {push:.3g} N at most, box {box.id} needs "
                             f"more than {box.resisting_n():.3g} N")
        face = min(p.w, p.h)  # both legs push on a face: the narrower must hold the whole team
        if p.pushers * 2 * motion.radius > face:
            raise ValueError(f"{where}.pushers: {p.pushers} robots of radius {motion.radius:g} m do not fit along "
                             f"the {face:g} m face of box {box.id}")
        if p.pushers > scenario.robots:
            raise ValueError(f"{where}.pushers: {p.pushers} pushers, but the scenario has {scenario.robots} robots")
        return task

    def plan(self, task: Task, profile: CooperativeRobot, attempt: int = 0) -> Plan | None:
        p = self.params(task)
        if p.pushers == 1:
            return None
        share = task.reward / p.pushers
        prefix = subtask_prefix(task, attempt)
        subtasks = tuple(
            Task(id=f"{prefix}{i}", kind="push", reward=round(share, 6), parent=task.id, level=task.level + 1,
                 deadline_s=task.deadline_s, params={**p.model_dump(), "slot": i})
            for i in range(p.pushers))
        return Plan(subtasks, all_parallel(subtasks))

    def target(self, task: Task) -> str:
        return str(self.params(task).box)

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        """Where the pusher first stands: behind its slot of the rear face, for the first leg (a
        robot of the default radius: the route is for pricing, the steering uses the real one)."""
        p = self.params(task)
        box = Seen(p.x, p.y)
        return [_PushFrame.of(p, self._slot(task), box, Motion().radius).stage(box)]

    def anchor(self, task: Task) -> tuple[float, float]:
        p = self.params(task)
        return (p.x, p.y)

    def steer(self, task: Task, sensing: Sensing, target: Seen, profile: CooperativeRobot) -> Steer:
        return push_steer(self.params(task), self._slot(task), sensing, target, profile.capability.motion.radius)

    def _slot(self, task: Task) -> int:
        return 0


class Push(Transport):
    """One slot of a transport team: stand behind the box's rear face, push when the team is there."""

    name = "push"
    Params = PushParams

    def plan(self, task: Task, profile: CooperativeRobot, attempt: int = 0) -> None:
        return None

    def _slot(self, task: Task) -> int:
        return int(self.params(task).slot)


def _wrap(a: float) -> float:
    """An angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def _to_bounds(p: tuple[float, float], a: float, bounds: tuple[float, float, float, float]) -> float:
    """Distance (m) from ``p`` along bearing ``a`` to the edge of ``bounds``."""
    c, s = math.cos(a), math.sin(a)
    x0, y0, x1, y1 = bounds
    tx = (x1 - p[0]) / c if c > 1e-12 else (x0 - p[0]) / c if c < -1e-12 else math.inf
    ty = (y1 - p[1]) / s if s > 1e-12 else (y0 - p[1]) / s if s < -1e-12 else math.inf
    return max(0.0, min(tx, ty))


_REGISTRY: dict[str, TaskKind] = {}


def register(kind: TaskKind) -> TaskKind:
    """Make ``kind`` available to every robot in this process (last registration wins)."""
    _REGISTRY[kind.name] = kind
    return kind


def kind_of(task: Task) -> TaskKind:
    """The registered kind of ``task``.

    Raises:
        KeyError: no such kind is registered.
    """
    try:
        return _REGISTRY[task.kind]
    except KeyError:
        raise KeyError(f"unknown task kind {task.kind!r}; known: {sorted(_REGISTRY)}") from None


def known_kinds() -> list[str]:
    return sorted(_REGISTRY)


register(Visit())
register(Sweep())
register(Capture())
register(Encircle())
register(Transport())
register(Push())
