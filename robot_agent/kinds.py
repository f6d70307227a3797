"""Task kinds: what a kind of task needs, what it costs a robot, where it takes the robot.

A kind is a plug-in: subclass :class:`TaskKind`, give it a ``name`` and a
pydantic ``Params`` model, and :func:`register` it. The protocol core only
calls the methods here; it knows no kind by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from schemas import CooperativeRobot, Task


@dataclass(frozen=True)
class BidContext:
    """What a contractor knows of itself when it prices a task."""

    profile: CooperativeRobot
    pose: tuple[float, float] | None  #: m, from the latest sensing; None before the first
    battery: float = 1.0
    actuator_ok: bool = True
    commitments: tuple[Task, ...] = field(default=())


class KindParams(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class TaskKind:
    """Base class of a task kind."""

    name: ClassVar[str]
    skill: ClassVar[str]  #: a robot needs this skill in its Capability
    Params: ClassVar[type[KindParams]] = KindParams

    def params(self, task: Task) -> KindParams:
        """The task's params, validated.

        Raises:
            ValueError: with the offending field named.
        """
        try:
            return self.Params.model_validate(task.params)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"]) or "params"
            raise ValueError(f"{task.kind} task {task.id}: params.{where}: {err['msg']}") from None

    def can_do(self, ctx: BidContext, task: Task) -> str | None:
        """None if this robot can do ``task`` alone, else the reason it cannot."""
        if self.skill not in ctx.profile.capability.skills:
            return f"lacks skill {self.skill}"
        if not ctx.actuator_ok:
            return "actuator fault"
        if ctx.battery <= 0.05:
            return "battery low"
        if ctx.pose is None:
            return "no pose yet"
        return None

    def price(self, ctx: BidContext, task: Task) -> float:
        """Estimated cost in seconds of work for this robot to do ``task`` after its commitments."""
        raise NotImplementedError

    def goal(self, task: Task) -> tuple[float, float] | None:
        """Where the task takes the robot (m), for costing the commitments after it."""
        return None


class VisitParams(KindParams):
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    radius: float = Field(default=0.5, gt=0, allow_inf_nan=False)  #: arrival radius, m


class Visit(TaskKind):
    """Go to a waypoint: the spine's task kind."""

    name = "visit"
    skill = "visit"
    Params = VisitParams

    def goal(self, task: Task) -> tuple[float, float]:
        p = self.params(task)
        return (p.x, p.y)

    def price(self, ctx: BidContext, task: Task) -> float:
        assert ctx.pose is not None
        motion = ctx.profile.capability.motion
        here = ctx.pose
        busy_s = 0.0
        for held in ctx.commitments:  # the route through what it already holds
            nxt = kind_of(held).goal(held) or here
            busy_s += travel_s(here, nxt, motion.max_speed, motion.max_accel)
            here = nxt
        return busy_s + travel_s(here, self.goal(task), motion.max_speed, motion.max_accel)


def travel_s(a: tuple[float, float], b: tuple[float, float], v_max: float, a_max: float) -> float:
    """Time (s) to go from ``a`` to ``b`` from rest to rest with speed and acceleration limits."""
    d = math.dist(a, b)
    d_ramp = v_max * v_max / a_max  # distance spent speeding up plus slowing down
    if d >= d_ramp:
        return d / v_max + v_max / a_max
    return 2.0 * math.sqrt(d / a_max)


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
