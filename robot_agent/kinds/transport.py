"""``transport`` and ``push``: a heavy box that only several robots pushing together can move."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pydantic import Field, model_validator

from schemas import CooperativeRobot, Motion, Sensing, Task
from schemas.robot import BODY_MASS_KG

from .base import Coord, KindParams, Place, Plan, Seen, Steer, TaskKind, all_parallel, subtask_prefix

if TYPE_CHECKING:
    from schemas.scenario import Scenario


class TransportParams(KindParams):
    """Push box ``box`` (``w`` x ``h`` m, now centred at ``x``, ``y``) until its centre is within
    ``tolerance_m`` of (``gx``, ``gy``), with ``pushers`` robots pushing together."""

    box: str = Field(min_length=1, max_length=64)
    x: Coord
    y: Coord
    gx: Coord
    gy: Coord
    w: float = Field(default=2.0, gt=0, le=1e3, allow_inf_nan=False)
    h: float = Field(default=2.0, gt=0, le=1e3, allow_inf_nan=False)
    pushers: int = Field(default=3, ge=1, le=8)
    tolerance_m: float = Field(default=0.5, gt=0.05, le=1e3, allow_inf_nan=False)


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
            # The slots of the y leg run the other way from the face the x leg was pushed on: the pusher
            # nearest the new face takes its far end and leads the way there, so the team rounds the
            # corner in file instead of crossing (a pusher behind another cannot get past it: the
            # controller keeps a clearance between robots, and both wait for good).
            first = p.gx - p.x
            sense = -math.copysign(1.0, first) * math.copysign(1.0, dy) if abs(first) > p.tolerance_m / 2 else 1.0
            d, across, half_along, half_across, left = (0.0, math.copysign(1.0, dy)), (sense, 0.0), p.h / 2, p.w / 2, abs(dy)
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
    pusher stands behind its point of the rear face (or behind a body that
    stands there) and pushes only when the whole team is behind that face: a box too heavy for fewer robots would not
    move anyway, and a push that starts together keeps the box square to its
    path. Done when the box's centre is within the tolerance of the goal.
    """
    if math.hypot(p.gx - box.x, p.gy - box.y) <= p.tolerance_m:
        return Steer(done=True)
    f = _PushFrame.of(p, slot, box, radius)

    # The band is one body deeper than the stage: a pusher whose stage is taken by a body that does not
    # move (a broken robot's) waits behind it and pushes the box through it (undriven bodies roll).
    band = f.touch + PUSH_STAGE_M + PUSH_BAND_M + 2 * radius

    def behind(x: float, y: float) -> bool:  # in the band behind the rear face, within its span
        a, c = f.relative(box, x, y)
        return -band <= a <= -f.half_along and abs(c) <= f.half_across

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

    def places(self, task: Task) -> tuple[Place, ...]:
        """The box where it is to end up (its start is the world's, checked with the world)."""
        p = self.params(task)
        return (Place("params.gx, params.gy", p.gx, p.gy, p.w, p.h),)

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
