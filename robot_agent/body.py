"""The body executor: how a robot does the task it holds with its body. Sans-IO.

Sensing and ``now`` in; a velocity to command and, when the task ends, a
:class:`Finished` out. It follows a kind's route (waypoints), steers a kind that
tracks a target by the kind's own :meth:`TaskKind.steer` (around the target as
the robot sees it, as team-mates saw it lately, or by searching where it was
last seen), and roams when idle. The robot process, the tests and the
simulated world drive this same object; it does no I/O and reads no clock.

Progress, not only liveness (ALLIANCE's impatience): a robot on a route that
gets no nearer its next waypoint for ``stuck_s`` of world time first side-steps
(a detour point beside the blocked line), and if it is stuck again gives the
task up with the reason, so its manager can give the work to another robot.
A waypoint it has come within the kind's :meth:`TaskKind.reach` of and gets no
nearer for ``near_s`` counts as reached (a sweep's lane spacing: a broken robot's
body stands on the lane's end). An idle robot keeps clear of boxes, so that it never stands on a push
slot that another robot must take.
"""

from __future__ import annotations

import logging
import math
import random
from collections import Counter
from dataclasses import dataclass, field
from typing import Mapping

from schemas import CooperativeRobot, Sensing, Task

from .control import Controller, Reason
from .core.plugins import KindGuard, KindRefused
from .kinds import DEFAULT_KINDS
from .kinds.base import KindRegistry, Seen, TaskKind

log = logging.getLogger("hwrom.body")

SIGHTING_FRESH_S = 1.5  #: a team-mate's sighting older than this sends us searching instead
#: m from a box's centre an idle robot keeps clear of, so that it never stands where pushers must
#: (the stage of a crate's slot is 1.55 m out, its band reaches 2.75 m); it stops this plus 0.5 m out
IDLE_BOX_CLEAR_M = 3.0
#: (x, y, vx, vy, t): where a target was seen, and when (driver's clock), as the core keeps sightings
Sightings = Mapping[str, tuple[float, float, float, float, float]]


@dataclass(frozen=True)
class Finished:
    """The task ended: done (``ok``) or given up, with a reason and a result for the manager."""

    task_id: str
    ok: bool
    reason: str = ""
    result: dict = field(default_factory=dict)


@dataclass(frozen=True)
class BodyStep:
    """What to do until the next sensing: a velocity (m/s, world frame; None: command nothing)."""

    velocity: tuple[float, float] | None
    finished: Finished | None = None


@dataclass(frozen=True)
class ProgressNorms:
    """Seconds of world time and metres."""

    stuck_s: float = 8.0  #: no nearer the next waypoint for this long is no progress
    gain_m: float = 0.1  #: nearer by at least this counts as progress
    side_step_m: float = 1.5  #: how far aside the detour point is
    side_steps: int = 1  #: detours tried before the task is given up
    #: no nearer for this long within the kind's ``reach`` of a waypoint: it counts as reached
    near_s: float = 1.5


class BodyExecutor:
    """Args:
        profile: the robot's CR frame (its motion limits and sensing range).
        kinds: the task kinds (the process default if not given).
        wander: idle robots roam to seeded random points of this box (x0, y0, x1, y1) m.
        progress: when a route counts as stuck.
    """

    def __init__(self, profile: CooperativeRobot, kinds: KindRegistry = DEFAULT_KINDS,
                 wander: tuple[float, float, float, float] | None = None,
                 progress: ProgressNorms = ProgressNorms()) -> None:
        self.profile = profile
        self.stats: Counter[str] = Counter()
        self.kinds = KindGuard(kinds, profile.id, self.stats)
        self.controller = Controller(profile.capability.motion)
        self.wander = wander
        self.progress = progress
        self.task: Task | None = None
        self.route: list[tuple[float, float]] = []  #: waypoints still to drive through, next first
        self._rng = random.Random(profile.id)
        self._roam_to: tuple[float, float] | None = None
        self._best = math.inf  #: m, nearest the next waypoint has been
        self._since: float | None = None  #: world time of the last progress
        self._side_steps = 0
        self._reach = 0.0  #: m, the task's waypoints count as reached this near when no nearer is possible
        self._clearing = False  #: idle and moving away from a box

    # --- orders ---------------------------------------------------------------------------
    def execute(self, task: Task) -> Finished | None:
        """Start ``task``; a Finished at once if it cannot be driven (no valid route)."""
        try:
            kind = self.kinds.kind(task)
            route = [] if kind.tracks_target else self.kinds.route(task)
        except KindRefused as exc:
            return Finished(task.id, False, str(exc))
        if not kind.tracks_target and not route:
            return Finished(task.id, False, f"kind {task.kind} has no route to drive")
        self.task, self.route = task, route
        self._reach = self.kinds.reach(task, self.profile.capability.sensing_range)
        self._clearing = False
        self.controller.reset()
        self._reset_progress()
        self._side_steps = 0
        return None

    def abort(self, task_id: str) -> bool:
        """Stop ``task_id`` if it is the one being done; True if it was."""
        if self.task is None or self.task.id != task_id:
            return False
        self.task, self.route = None, []
        return True

    def target_gone(self, target: str) -> Finished | None:
        """The world says ``target`` is gone (captured): a task about it is done."""
        if self.task is None or self.kinds.target(self.task) != target:
            return None
        task, self.task, self.route = self.task, None, []
        return Finished(task.id, True, result={"captured": target})

    # --- sensing ---------------------------------------------------------------------------
    def step(self, s: Sensing, sightings: Sightings, now: float) -> BodyStep:
        """One sensing: the velocity to command now, and the task's end if it ended."""
        if self.task is None:
            return self._roam(s)
        kind = self.kinds.registry.get(self.task)
        if kind.tracks_target:
            return self._track(kind, s, sightings, now)
        return self._follow(s)

    def _done(self, finished: Finished) -> BodyStep:
        self.task, self.route = None, []
        return BodyStep((0.0, 0.0), finished)

    def _follow(self, s: Sensing) -> BodyStep:
        assert self.task is not None
        cmd = self.controller.command(s, self.route[0])
        if cmd.arrived or self._near_enough(s):
            self.route.pop(0)
            self._reset_progress()
            if not self.route:
                return self._done(Finished(self.task.id, True, result={"x": s.x, "y": s.y}))
            cmd = self.controller.command(s, self.route[0])
        stuck = self._stuck(s, cmd.reason)
        if stuck is not None:
            return stuck
        return BodyStep((cmd.vx, cmd.vy))

    def _near_enough(self, s: Sensing) -> bool:
        """Has been within the kind's reach of the next waypoint and got no nearer for ``near_s``:
        something stands on it (a broken robot's body on a lane's end), and the kind says that near will do."""
        if self._since is None or s.t - self._since < self.progress.near_s or self._best > self._reach:
            return False
        self.stats["waypoint_near"] += 1
        log.info("%s: %s passes a waypoint it got no nearer than %.2f m", self.profile.id,
                 self.task.id if self.task else "-", self._best)
        return True

    def _reset_progress(self) -> None:
        self._best, self._since = math.inf, None

    def _stuck(self, s: Sensing, reason: Reason) -> BodyStep | None:
        """Side-step, or give up, when the next waypoint gets no nearer for ``stuck_s``."""
        assert self.task is not None
        p = self.progress
        d = math.dist((s.x, s.y), self.route[0])
        if self._since is None or d < self._best - p.gain_m:
            self._best, self._since = d, s.t
            return None
        if s.t - self._since < p.stuck_s:
            return None
        self.stats["stuck"] += 1
        if self._side_steps < p.side_steps:
            self._side_steps += 1
            self.route.insert(0, self._side_point(s))
            self.controller.reset()
            self._reset_progress()
            log.info("%s: no progress on %s (%s) for %.1f s: side step", self.profile.id, self.task.id,
                     reason.value, p.stuck_s)
            return None
        why = f"no progress for {p.stuck_s:g} s, {d:.2f} m from a waypoint ({reason.value})"
        return self._done(Finished(self.task.id, False, why))

    def _side_point(self, s: Sensing) -> tuple[float, float]:
        """A point ``side_step_m`` to one side of the line to the next waypoint (the freer side by rays)."""
        gx, gy = self.route[0]
        ux, uy = gx - s.x, gy - s.y
        n = math.hypot(ux, uy) or 1.0
        left, right = (-uy / n, ux / n), (uy / n, -ux / n)

        def clearance(side: tuple[float, float]) -> float:
            a, n_rays = math.atan2(side[1], side[0]), len(s.rays)
            free = [d for i, d in enumerate(s.rays)
                    if abs(math.remainder(2 * math.pi * i / n_rays - a, 2 * math.pi)) < 0.8]
            return min(free, default=math.inf)

        side = left if clearance(left) >= clearance(right) else right
        k = self.progress.side_step_m
        return (s.x + side[0] * k, s.y + side[1] * k)

    def _roam(self, s: Sensing) -> BodyStep:
        """Idle: keep clear of boxes, then wander between seeded random points of the roaming box, or
        command nothing."""
        clear = self._clear_of_boxes(s)
        if clear is not None:
            return clear
        box = self.wander
        if box is None:
            return BodyStep(None)
        if self._roam_to is None:
            self._roam_to = (self._rng.uniform(box[0], box[2]), self._rng.uniform(box[1], box[3]))
        cmd = self.controller.command(s, self._roam_to)
        if cmd.arrived or cmd.reason is Reason.BLOCKED:
            self._roam_to = None
        return BodyStep((cmd.vx, cmd.vy))

    def _clear_of_boxes(self, s: Sensing) -> BodyStep | None:
        """An idle robot near a box moves out to ``IDLE_BOX_CLEAR_M`` + 0.5 m from it, then stops:
        a robot released from a push slot (or resumed there) would otherwise stand where the slot's
        next holder must stand, for good."""
        boxes = [(math.dist((t.x, t.y), (s.x, s.y)), t) for t in s.targets if t.kind == "box"]
        near = min(boxes, key=lambda b: b[0], default=None)
        limit = IDLE_BOX_CLEAR_M + (0.3 if self._clearing else 0.0)  # short of the goal by the arrival radius
        if near is None or near[0] >= limit:
            if self._clearing:
                self._clearing = False
                return BodyStep((0.0, 0.0))
            return None
        d, t = near
        ux, uy = ((s.x - t.x) / d, (s.y - t.y) / d) if d > 1e-6 else (1.0, 0.0)
        out = IDLE_BOX_CLEAR_M + 0.5
        if not self._clearing:
            self._clearing = True
            self.controller.reset()
        cmd = self.controller.command(s, (t.x + ux * out, t.y + uy * out))
        return BodyStep((cmd.vx, cmd.vy))

    def _track(self, kind: TaskKind, s: Sensing, sightings: Sightings, now: float) -> BodyStep:
        """Steer by the task's kind around its target: seen ourselves, else as others saw it lately;
        a moving target not seen for a while is searched for around where it was last seen."""
        task = self.task
        assert task is not None
        target = self.kinds.target(task)
        seen = next((tg for tg in s.targets if tg.id == target), None)
        heard = sightings.get(target) if target is not None else None
        if seen is not None:
            where = Seen(seen.x, seen.y, seen.vx, seen.vy)
        elif heard is not None and (not kind.target_moves or now - heard[4] <= SIGHTING_FRESH_S):
            where = Seen(*heard[:4])
        elif not kind.target_moves:  # never seen yet: it is where the task says
            where = Seen(*(kind.anchor(task) or (s.x, s.y)))
        else:
            return self._search(s, (heard[0], heard[1]) if heard is not None else kind.anchor(task) or (s.x, s.y))
        self._roam_to = None
        try:
            steer = kind.steer(task, s, where, self.profile)
        except Exception as exc:  # the plug-in's error ends its task, never the robot
            self.stats["kind_error.steer"] += 1
            return self._done(Finished(task.id, False, f"steer of {task.id} failed: {exc}"[:300]))
        if steer.done:
            return self._done(Finished(task.id, True, result={"target": target or "", "x": where.x, "y": where.y}))
        if steer.velocity is not None and not steer.avoid:
            vx, vy = steer.velocity
            k = min(1.0, self.profile.capability.motion.max_speed / max(math.hypot(vx, vy), 1e-12))
            return BodyStep((vx * k, vy * k))
        if steer.velocity is not None:
            cmd = self.controller.follow(s, steer.velocity)
        elif steer.goal is not None:
            cmd = self.controller.command(s, steer.goal)
        else:
            self.stats["kind_error.steer"] += 1
            return self._done(Finished(task.id, False, f"kind {kind.name} steered with neither a goal nor a velocity"))
        return BodyStep((cmd.vx, cmd.vy))

    def _search(self, s: Sensing, around: tuple[float, float]) -> BodyStep:
        """Nobody sees the target: visit seeded random points near where it was last seen."""
        r = self.profile.capability.sensing_range
        if self._roam_to is None or math.dist(self._roam_to, around) > 1.5 * r:
            ang = self._rng.uniform(0, 2 * math.pi)
            self._roam_to = (around[0] + 0.7 * r * math.cos(ang), around[1] + 0.7 * r * math.sin(ang))
        cmd = self.controller.command(s, self._roam_to)
        if cmd.arrived or cmd.reason is Reason.BLOCKED:
            self._roam_to = None
        return BodyStep((cmd.vx, cmd.vy))
