"""Task kinds: what a task needs, what it costs a robot, how it is done alone or decomposed.

A kind is a plug-in: subclass :class:`TaskKind`, give it a ``name``, a
``skill`` and a pydantic ``Params`` model, and :func:`register` it. The
protocol core only calls the methods here; it knows no kind by name.

The paper's step 3 lives in :meth:`TaskKind.plan`: ``None`` means the robot
does the task alone; a :class:`Plan` is the decomposition tactic's subtasks
(each with its organisation income), their relations C and the team's norms.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from schemas import CooperativeRobot, Norms, Relation, Task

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


class KindParams(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class TaskKind:
    """Base class of a task kind."""

    name: ClassVar[str]
    skill: ClassVar[str]  #: a robot needs this skill in its Capability
    Params: ClassVar[type[KindParams]] = KindParams
    tracks_target: ClassVar[bool] = False  #: done when the world says so, not on reaching waypoints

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

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        """The places (m) a robot doing ``task`` alone drives through, in order."""
        return []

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
        prefix = f"{task.id}." if attempt == 0 else f"{task.id}.r{attempt}-"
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
        relations = tuple(Relation(kind="parallel", a=a.id, b=b.id) for a, b in itertools.combinations(subtasks, 2))
        return Plan(subtasks, relations)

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
        prefix = f"{task.id}." if attempt == 0 else f"{task.id}.r{attempt}-"  # a retry, with fresh goals
        subtasks = tuple(
            Task(id=f"{prefix}{i}", kind="encircle", reward=round(share, 6), parent=task.id,
                 level=task.level + 1, deadline_s=task.deadline_s,
                 params={"target": p.target, "x": p.x, "y": p.y, "ring_m": p.ring_m, "far_m": p.far_m,
                         "of": p.pursuers, "angle": round(2 * math.pi * i / p.pursuers, 9)})
            for i in range(p.pursuers)
        )
        relations = tuple(Relation(kind="parallel", a=a.id, b=b.id) for a, b in itertools.combinations(subtasks, 2))
        return Plan(subtasks, relations)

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


class Encircle(TaskKind):
    """Hold one slot of the ring around a moving target until the world declares it captured."""

    name = "encircle"
    skill = "capture"
    Params = EncircleParams
    tracks_target = True  #: the driver steers to the target's live position, not to fixed waypoints

    def slot(self, task: Task, target_xy: tuple[float, float], closed: bool = True) -> tuple[float, float]:
        """The slot's point (m): on the closed ring, or on the waiting ring while it forms."""
        p = self.params(task)
        r = p.ring_m if closed else p.far_m
        return (target_xy[0] + r * math.cos(p.angle), target_xy[1] + r * math.sin(p.angle))

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        p = self.params(task)
        return [self.slot(task, (p.x, p.y))]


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
