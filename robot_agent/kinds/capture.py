"""``capture`` and ``encircle``: pursuit-evasion, an evader faster than any pursuer caught by a ring."""

from __future__ import annotations

import math
from typing import ClassVar

from pydantic import Field

from schemas import CooperativeRobot, Sensing, Task

from .base import Bounds, Coord, Discovery, KindParams, Plan, Seen, Steer, TaskKind, all_parallel, subtask_prefix


class CaptureParams(KindParams):
    """Capture evader ``target``, last seen at (``x``, ``y``) m, with ``pursuers`` robots around it."""

    target: str = Field(min_length=1, max_length=64)
    x: Coord
    y: Coord
    pursuers: int = Field(default=3, ge=1, le=16)
    ring_m: float = Field(default=1.0, gt=0, le=1e3, allow_inf_nan=False)  #: radius of the closed ring, m
    #: radius of the waiting ring, m: slots are held this far out until the ring is complete
    far_m: float = Field(default=5.5, gt=0, le=1e3, allow_inf_nan=False)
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

    def discovered(self, target: str, target_kind: str, x: float, y: float, discovery: Discovery) -> Task | None:
        """An evader someone senses becomes ``capture-<evader>``, organised by its first finder."""
        if target_kind != "evader":
            return None
        d = discovery
        return Task(id=f"capture-{target}", kind=self.name, reward=d.capture_reward, deadline_s=d.capture_deadline_s,
                    params={"target": target, "x": round(x, 3), "y": round(y, 3), "pursuers": d.pursuers,
                            "ring_m": d.ring_m, **({"bounds": list(d.bounds)} if d.bounds is not None else {})})

    def target(self, task: Task) -> str:
        return str(self.params(task).target)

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
    x: Coord
    y: Coord
    angle: float = Field(allow_inf_nan=False)  #: rad, the slot's bearing from the target
    ring_m: float = Field(default=1.0, gt=0, le=1e3, allow_inf_nan=False)
    far_m: float = Field(default=5.5, gt=0, le=1e3, allow_inf_nan=False)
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
    #: m; closed slots clamped to walls nearer each other than this are spread round the ring (a robot's width)
    SLOT_GAP_M: ClassVar[float] = 0.6
    ORBIT_STEP: ClassVar[float] = math.pi / 4  #: rad; a robot far round the ring from its slot goes this far at a time

    def target(self, task: Task) -> str:
        return str(self.params(task).target)

    def steer(self, task: Task, sensing: Sensing, target: Seen, profile: CooperativeRobot) -> Steer:
        """Wait on the far ring until every slot's sector is held, then close in together.

        A sector is held by a robot (ourselves or a neighbour, team-mate or not)
        whose bearing from the target, or from where the target will be in
        ``LOOKAHEAD_S`` (the slots' centre), is near the slot's, and that is at
        most ``JOIN_M`` beyond the waiting ring; or by a known wall nearer than
        the waiting ring in that direction. The ring closes only with ``of``
        robots that near: a wall holds a sector but is not a pursuer (the world's
        capture takes ``of`` robots). Robots that merely arrive together
        from one side do not close the ring (the target would flee through the
        open side); as the ring closes every robot stays in its sector, so the
        ring does not open again. A robot goes round the waiting ring to its slot,
        the long way if the short one meets a wall. Each robot decides from its own sensing.
        Capture is the world's decision: the driver ends the task on its event.
        """
        p = self.params(task)
        here = (target.x, target.y)
        ahead = (target.x + target.vx * self.LOOKAHEAD_S, target.y + target.vy * self.LOOKAHEAD_S)
        robots = [(sensing.x, sensing.y)] + [(n.x, n.y) for n in sensing.neighbours]
        reach, width = p.far_m + self.JOIN_M, self.SECTOR * math.pi / p.of
        near = [(x, y) for x, y in robots if math.dist((x, y), here) <= reach]
        bearings = [math.atan2(y - c[1], x - c[0]) for x, y in near for c in (here, ahead)]

        def held(a: float) -> bool:
            if p.bounds is not None and _to_bounds(here, a, p.bounds.as_tuple()) <= p.far_m:
                return True
            return any(abs(_wrap(b - a)) <= width for b in bearings)

        if p.bounds is None:  # no map: enough robots near the target (they may all be on one side)
            closed = len(near) >= p.of and math.dist(robots[0], here) <= reach
        else:
            # walls hold sectors, but the world's capture takes ``of`` robots near the target all the same:
            # before, a target by a wall or in a corner had its ring "closed" by one or two robots, which rushed
            # in alone and chased it along the wall for a minute
            closed = len(near) >= p.of and all(held(p.angle + 2 * math.pi * k / p.of) for k in range(p.of))
        goal = self.closed_slot(task, ahead) if closed else self.slot(task, ahead, closed=False)
        mine = math.atan2(sensing.y - here[1], sensing.x - here[0])
        turn = _wrap(p.angle - mine)
        if not closed and abs(turn) > self.ORBIT_STEP and math.dist(robots[0], here) <= reach + self.JOIN_M:
            # Round the waiting ring to our slot, not straight past the target (it would flee); the long way
            # round if the short one meets a wall (clamped to it, the robot drove the target along the wall
            # from behind, inside its flee range, round the arena)
            short = math.copysign(self.ORBIT_STEP, turn)
            a = mine + short
            if p.bounds is not None and _to_bounds(ahead, a, p.bounds.as_tuple()) < p.far_m \
                    and _to_bounds(ahead, mine - short, p.bounds.as_tuple()) >= p.far_m:
                a = mine - short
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

    def closed_slot(self, task: Task, target_xy: tuple[float, float]) -> tuple[float, float]:
        """The slot's point (m) on the closed ring, kept ``WALL_MARGIN_M`` inside the known bounds.

        Where the slots, each clamped to the walls, are all ``SLOT_GAP_M`` apart or more, that is
        :meth:`slot` (``steer`` clamps it). Where two come nearer (a ring deep in a corner), the ``of``
        slots are spread evenly, in their order round the ring, over the longest arc of it that is
        inside (its ends included): clamped one by one, two slots fell within a robot's width of each
        other, on the target, and one robot was pushed off its goal. If no part of the ring is inside,
        the point is :meth:`slot`'s.
        """
        p = self.params(task)
        if p.bounds is None:
            return self.slot(task, target_xy)
        m, r, (cx, cy) = self.WALL_MARGIN_M, p.ring_m, target_xy
        box = (p.bounds.x0 + m, p.bounds.y0 + m, p.bounds.x1 - m, p.bounds.y1 - m)
        slots = [p.angle + 2 * math.pi * k / p.of for k in range(p.of)]
        clamped = [(min(max(cx + r * math.cos(a), box[0]), box[2]), min(max(cy + r * math.sin(a), box[1]), box[3]))
                   for a in slots]
        if all(math.dist(a, b) >= self.SLOT_GAP_M for i, a in enumerate(clamped) for b in clamped[i + 1:]):
            return self.slot(task, target_xy)
        arc = _inside_arc(target_xy, r, box)
        if arc is None:
            return self.slot(task, target_xy)
        start, width = arc
        mid_gap = start + width / 2 + math.pi  # the middle of the cut-off part: the ring's order starts there
        rank = sorted(range(p.of), key=lambda k: (slots[k] - mid_gap) % (2 * math.pi)).index(0)
        a = start + (width * rank / (p.of - 1) if p.of > 1 else width / 2)
        return (target_xy[0] + p.ring_m * math.cos(a), target_xy[1] + p.ring_m * math.sin(a))

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        p = self.params(task)
        return [self.slot(task, (p.x, p.y))]



def _wrap(a: float) -> float:
    """An angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


#: bearings (rad) at which a ring is tested against the walls: one degree apart
_RING_STEPS = 360


def _inside_arc(c: tuple[float, float], r: float, box: tuple[float, float, float, float]) -> tuple[float, float] | None:
    """The longest arc of the circle of radius ``r`` (m) about ``c`` inside ``box`` (x0, y0, x1, y1) m,
    as (start bearing, width) in rad counter-clockwise; None if the circle is wholly inside or wholly
    outside (the arc is found to within one degree, its ends inside)."""
    x0, y0, x1, y1 = box
    step = 2 * math.pi / _RING_STEPS
    inside = [x0 <= c[0] + r * math.cos(i * step) <= x1 and y0 <= c[1] + r * math.sin(i * step) <= y1
              for i in range(_RING_STEPS)]
    if all(inside) or not any(inside):
        return None
    first = inside.index(False)  # walk round from a bearing outside, so no arc is split at bearing 0
    best, run, run_start = (0, 0), 0, 0
    for j in range(1, _RING_STEPS + 1):
        i = (first + j) % _RING_STEPS
        if inside[i]:
            if run == 0:
                run_start = i
            run += 1
            if run > best[1]:
                best = (run_start, run)
        else:
            run = 0
    return best[0] * step, (best[1] - 1) * step


def _to_bounds(p: tuple[float, float], a: float, bounds: tuple[float, float, float, float]) -> float:
    """Distance (m) from ``p`` along bearing ``a`` to the edge of ``bounds``."""
    c, s = math.cos(a), math.sin(a)
    x0, y0, x1, y1 = bounds
    tx = (x1 - p[0]) / c if c > 1e-12 else (x0 - p[0]) / c if c < -1e-12 else math.inf
    ty = (y1 - p[1]) / s if s > 1e-12 else (y0 - p[1]) / s if s < -1e-12 else math.inf
    return max(0.0, min(tx, ty))


_REGISTRY: dict[str, TaskKind] = {}
