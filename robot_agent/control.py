"""Velocity controller of a holonomic disc robot: go to a goal, hold, or follow, without collisions.

Pure Python, the ``math`` module only: the vectors are pairs and the arrays a
few hundred numbers, so a robot process need not map numpy. No I/O and no
clock (world time comes from ``Sensing.t``). The robot sees walls and
obstacles only as range-ray hits and other robots as the neighbours of its
sensing, exactly as a real robot would through a driver.

How a velocity is chosen (a sampled, reciprocal velocity obstacle):

1. A *preferred* velocity: towards the goal, slowing so the robot can stop at
   it braking at half its acceleration limit (``sqrt(a * d)``, leaving room for
   latency) and, near it, proportional to the distance, which settles without
   oscillating.
2. If the straight line to the goal is blocked by a static obstacle, the
   preferred direction is turned to one side until it is free (a tangent-bug
   detour). The side is kept until the line clears, so the robot does not
   dither in front of a wall; a detour that takes the robot more than
   ``detour_slack`` further from the goal than it has been is given up
   (the goal is behind a wall or inside an obstacle) and the robot rests at
   the nearest point it can reach, reporting ``blocked``.
3. Candidate velocities (directions x speeds) are scored by distance to the
   preferred velocity plus time-to-collision penalties: against ray hits
   (static points, remembered for ``memory_s`` of world time so that the gaps
   between rays fill in as the robot moves) and against neighbours, sharing
   the avoidance half and half with them (RVO), with a small bias to pass on
   the right so two robots meeting head-on turn the same way. A candidate
   that could not stop before a static obstacle is never chosen.

The result always has a finite norm of at most ``Motion.max_speed``.

Limits: rays sample the world sparsely. A convex corner can hide between two
rays (8 rays leave 45 degrees between them), so detours keep an extra
``detour_clearance``; an obstacle thinner than the gap between rays and met
almost edge-on can still be grazed before any ray sees it. More rays (16 or
more) make that rare; nothing here replaces the world's collision response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple, Sequence

from schemas import Motion, Sensing

from .cost import finite_point

Vec = tuple[float, float]  #: a point or a velocity, world axes (m or m/s)


class Reason(str, Enum):
    """Why the controller chose its velocity."""

    MOVING = "moving"  #: heading for the goal on the preferred velocity
    AVOIDING = "avoiding"  #: deviating from the preferred velocity around robots or obstacles
    DETOUR = "detour"  #: going round a static obstacle that blocks the line to the goal
    BLOCKED = "blocked"  #: the goal cannot be reached; resting at the nearest reachable point
    ARRIVED = "arrived"  #: within the arrival radius of the goal
    FOLLOWING = "following"  #: following an externally given velocity


class Command(NamedTuple):
    """Target velocity in the world frame (m/s) and what it means."""

    vx: float
    vy: float
    arrived: bool
    reason: Reason


@dataclass(frozen=True)
class ControlOptions:
    """Tuning of :class:`Controller`. Distances in m, times in s.

    Raises:
        ValueError: a value is not finite or out of range.
    """

    arrival_radius: float = 0.15  #: the goal counts as reached this close; left again at twice it
    safety_margin: float = 0.15  #: clearance kept to walls and obstacles beyond the body radius
    robot_margin: float = 0.15  #: clearance kept to other robots beyond both radii
    neighbour_radius: float | None = None  #: radius of other robots; None: the same as this one
    horizon_s: float = 2.5  #: collisions later than this are not penalised
    reaction_s: float = 0.15  #: sensing-to-actuation latency allowed for when stopping
    gain: float = 1.5  #: 1/s, proportional gain near the goal
    detour_slack: float = 6.0  #: m, how much further from the goal a detour may take the robot
    #: extra clearance (m) kept while going round an obstacle: corners between rays go unseen
    detour_clearance: float = 0.3
    memory_s: float = 1.0  #: world time ray hits are remembered for
    directions: int = 48  #: candidate headings sampled
    right_bias: float = 0.05  #: cost of a left-hand deviation, per unit of max speed

    def __post_init__(self) -> None:
        for name in ("arrival_radius", "horizon_s", "gain", "detour_slack"):
            _check(name, getattr(self, name), positive=True)
        for name in ("safety_margin", "robot_margin", "reaction_s", "memory_s", "right_bias",
                     "detour_clearance"):
            _check(name, getattr(self, name), positive=False)
        if self.neighbour_radius is not None:
            _check("neighbour_radius", self.neighbour_radius, positive=True)
        if not 8 <= self.directions <= 720:
            raise ValueError(f"directions must be in [8, 720], got {self.directions}")


def _check(name: str, value: float, positive: bool) -> None:
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be finite and {'> 0' if positive else '>= 0'}, got {value!r}")


class _Mode(Enum):
    DIRECT = "direct"
    DETOUR = "detour"
    BLOCKED = "blocked"


_INF = math.inf
_INFEASIBLE = 1e6  #: cost added to a candidate that could not stop before a static obstacle
_RAY_EPS = 1e-6  #: m, a ray this close to ``ray_max`` hit nothing
_NEIGHBOUR_TOL = 0.1  #: m, ray hits this close to a neighbour's disc are that neighbour
_MEMORY_FRAMES = 30  #: hits of this many sensings are remembered at most, whatever their times


class Controller:
    """Velocity controller of one robot body.

    Holds only what it derives from its inputs: the ray hits it remembers, the
    detour side, and whether it has arrived (with hysteresis). Call
    :meth:`reset` when the world restarts; a new goal resets the rest itself.

    Args:
        motion: the body's speed, acceleration and radius.
        options: tuning.
    """

    def __init__(self, motion: Motion, options: ControlOptions | None = None) -> None:
        self.motion = motion
        self.options = options or ControlOptions()
        o = self.options
        self._r_static = motion.radius + o.safety_margin
        self._r_nb = motion.radius + (o.neighbour_radius or motion.radius) + o.robot_margin
        self._dirs = _unit_circle(o.directions)
        self._speed_fracs = (1.0, 0.7, 0.4, 0.15)
        self.reset()

    def reset(self) -> None:
        """Forget remembered hits, the current goal, detour and arrival."""
        self._mem_pts: list[Vec] = []  # remembered ray hits, world frame, m
        self._mem_t: list[float] = []  # world time each was seen, s
        self._goal: tuple[float, float] | None = None
        self._mode = _Mode.DIRECT
        self._side = 0  # +1 counter-clockwise (left), -1 clockwise (right)
        self._best_dist = _INF
        self._arrived = False
        self._last_t = -_INF

    # --- public entry points ------------------------------------------------
    def command(self, sensing: Sensing, goal: tuple[float, float]) -> Command:
        """Velocity to drive towards ``goal`` (world frame, m) from ``sensing``.

        Raises:
            ValueError: ``goal`` is not two finite numbers.
        """
        gx, gy = finite_point(goal, "goal")
        if self._goal is None or math.hypot(gx - self._goal[0], gy - self._goal[1]) > 1e-9:
            self._goal = (gx, gy)
            self._mode, self._side, self._best_dist, self._arrived = _Mode.DIRECT, 0, _INF, False
        pos = (sensing.x, sensing.y)
        static = self._static_points(sensing, pos)
        tx, ty = gx - pos[0], gy - pos[1]
        dist = math.hypot(tx, ty)
        o, m = self.options, self.motion

        if dist <= o.arrival_radius:
            self._arrived = True
        elif dist > 2.0 * o.arrival_radius:
            self._arrived = False
        if dist < 1e-9:
            return self._finish(self._choose(sensing, pos, static, (0.0, 0.0), None), True, Reason.ARRIVED)
        u_goal = (tx / dist, ty / dist)
        speed = min(m.max_speed, math.sqrt(m.max_accel * dist), o.gain * dist)
        if self._arrived:
            # Settle: proportional, never re-planned around, so no hunting at the goal.
            self._mode, self._side = _Mode.DIRECT, 0
            v = self._choose(sensing, pos, static, (u_goal[0] * speed, u_goal[1] * speed), None)
            return self._finish(v, True, Reason.ARRIVED)

        u_pref, reason = self._plan(static, u_goal, dist)
        v_pref = (u_pref[0] * speed, u_pref[1] * speed)
        v = self._choose(sensing, pos, static, v_pref, u_goal if self._mode is _Mode.DETOUR else None)
        if reason is Reason.MOVING and math.hypot(v[0] - v_pref[0], v[1] - v_pref[1]) > 0.1 * m.max_speed:
            reason = Reason.AVOIDING
        return self._finish(v, False, reason)

    def follow(self, sensing: Sensing, velocity: tuple[float, float]) -> Command:
        """The velocity closest to ``velocity`` (m/s, world frame) that avoids robots and obstacles.

        Raises:
            ValueError: ``velocity`` is not finite.
        """
        vx, vy = finite_point(velocity, "velocity")
        norm = math.hypot(vx, vy)
        if norm > self.motion.max_speed:
            k = self.motion.max_speed / norm
            vx, vy = vx * k, vy * k
        pos = (sensing.x, sensing.y)
        static = self._static_points(sensing, pos)
        return self._finish(self._choose(sensing, pos, static, (vx, vy), None), False, Reason.FOLLOWING)

    # --- planning -----------------------------------------------------------
    def _plan(self, static: list[Vec], u_goal: Vec, dist: float) -> tuple[Vec, Reason]:
        """Preferred direction and mode: straight, detour to one side, or blocked.

        A detour starts when the line to the goal is blocked at the body's
        clearance and ends only when it is also free at the wider detour
        clearance (but for the last stretch before the goal, which may be near a wall).
        """
        o = self.options
        wide = self._r_static + o.detour_clearance
        lookahead = min(dist - o.arrival_radius, self.motion.max_speed * o.horizon_s)
        free_goal = _free_distance(static, (u_goal,), self._r_static)[0]
        if self._mode is _Mode.DIRECT:
            clear = free_goal >= lookahead
        else:
            free_wide = _free_distance(static, (u_goal,), wide)[0]
            clear = free_goal >= lookahead and free_wide >= lookahead - 2.0 * wide
        if clear:
            self._mode, self._side, self._best_dist = _Mode.DIRECT, 0, _INF
            return u_goal, Reason.MOVING
        if self._mode is _Mode.BLOCKED:
            return u_goal, Reason.BLOCKED
        if self._mode is _Mode.DIRECT:
            self._mode, self._best_dist, self._side = _Mode.DETOUR, dist, 0
        self._best_dist = min(self._best_dist, dist)
        if dist > self._best_dist + o.detour_slack:
            self._mode, self._side = _Mode.BLOCKED, 0
            return u_goal, Reason.BLOCKED
        need = max(2.0 * self._r_static, min(lookahead, self.motion.max_speed * 1.0))
        n = len(self._dirs)
        ok = [f >= need for f in _time_to_contact_around(static, n, wide)]
        if not any(ok):
            ok = [f >= need for f in _time_to_contact_around(static, n, self._r_static)]
        rot = _rotation_to(self._dirs, u_goal)  # signed angle of each direction from the goal's
        if self._side == 0:
            # Go round on the side that needs the smaller turn; ties to the right.
            left = min((r for r, free in zip(rot, ok) if free and r >= 0), default=_INF)
            right = min((-r for r, free in zip(rot, ok) if free and r <= 0), default=_INF)
            if not math.isfinite(min(left, right)):
                return u_goal, Reason.DETOUR  # boxed in: let the cost pick a safe velocity
            self._side = 1 if left < right - 1e-9 else -1
        turn = [(self._side * r) % _TAU if free else _INF for r, free in zip(rot, ok)]
        k = _argmin(turn)
        if not math.isfinite(turn[k]):
            return u_goal, Reason.DETOUR
        return self._dirs[k], Reason.DETOUR

    # --- choosing a velocity ------------------------------------------------
    def _candidates(self, v_pref: Vec, v_now: Vec) -> tuple[list[Vec], list[float]]:
        """Candidate velocities, each clipped to the speed limit, and the speed of each row of directions.

        The candidates are every direction at each speed of the returned list
        (``speeds[0]`` times every direction, then ``speeds[1]`` ...), then
        rest, ``v_pref``, ``v_now`` and, when ``v_pref`` is not rest, its half and quarter.
        """
        vmax = self.motion.max_speed
        speeds = [f * vmax for f in self._speed_fracs]
        s_pref = math.hypot(*v_pref)
        extra = [(0.0, 0.0), v_pref, v_now]
        if s_pref > 1e-9:
            speeds.append(s_pref)
            extra += [(v_pref[0] * 0.5, v_pref[1] * 0.5), (v_pref[0] * 0.25, v_pref[1] * 0.25)]
        cand = [(dx * s, dy * s) for s in speeds for dx, dy in self._dirs]
        cand += extra
        for i, (vx, vy) in enumerate(cand):
            norm = math.hypot(vx, vy)
            if norm > vmax:
                k = vmax / norm
                cand[i] = (vx * k, vy * k)
        return cand, [min(s, vmax) for s in speeds]

    def _choose(self, sensing: Sensing, pos: Vec, static: list[Vec], v_pref: Vec, u_side: Vec | None) -> Vec:
        o, m = self.options, self.motion
        vmax, a = m.max_speed, m.max_accel
        v_now = (sensing.vx, sensing.vy)
        cand, speeds = self._candidates(v_pref, v_now)
        hypot = math.hypot
        pvx, pvy = v_pref

        cost = [hypot(vx - pvx, vy - pvy) / vmax for vx, vy in cand]
        # Pass on the right: a small price for turning left of the preferred heading.
        s_pref = hypot(pvx, pvy)
        if s_pref > 1e-9 and o.right_bias > 0:
            bias = o.right_bias
            for i, (vx, vy) in enumerate(cand):
                cross = (pvx * vy - pvy * vx) / s_pref
                if cross > 0.0:
                    cost[i] += bias * cross / vmax
        if u_side is not None and self._side != 0:
            # Keep to the detour's side of the goal line.
            ux, uy, side = u_side[0], u_side[1], self._side
            for i, (vx, vy) in enumerate(cand):
                off = -side * (ux * vy - uy * vx)
                if off > 0.0:
                    cost[i] += 0.5 * off / vmax

        # Only hits reachable within the penalised time (1 s) or the stopping time matter here.
        reach = self._r_static + vmax * max(1.0, o.reaction_s + vmax / (2.0 * a))
        static = [p for p in static if hypot(p[0], p[1]) <= reach]
        if static:
            tcs = self._static_contact(static, cand, speeds)
            react, brake = o.reaction_s, 2.0 * a
            for i, (tc, (vx, vy)) in enumerate(zip(tcs, cand)):
                if tc < react + hypot(vx, vy) / brake:
                    cost[i] += _INFEASIBLE
                if tc < 1.0:  # else the penalty below is 0
                    cost[i] += 0.3 * max(1.0 / max(tc, 1e-6) - 1.0, 0.0)

        nb = self._neighbours(sensing, pos)
        if nb:
            horizon = o.horizon_s
            for i, tc in enumerate(_reciprocal_contact(nb, cand, v_now, self._r_nb)):
                if tc < horizon:  # else the penalty below is 0
                    cost[i] += max(horizon / max(tc, 1e-6) - 1.0, 0.0)

        return cand[_argmin(cost)]

    def _static_contact(self, static: list[Vec], cand: list[Vec], speeds: list[float]) -> list[float]:
        """Time (s) until each candidate velocity touches a static point (``self._r_static``).

        A velocity ``s * d`` meets a point at ``1 / s`` of the time unit
        velocity ``d`` does, so for the rows of directions each direction is
        solved once for all its speeds. Points already inside the radius are
        checked against each velocity itself: whether the body closes in on one
        moving almost along it is decided by rounding, the same rounding as for
        the other candidates.
        """
        r2 = self._r_static * self._r_static
        inside = [p for p in static if p[0] * p[0] + p[1] * p[1] - r2 <= 0]
        outside = [p for p in static if p[0] * p[0] + p[1] * p[1] - r2 > 0] if inside else static
        per_dir = _time_to_contact_around(outside, len(self._dirs), self._r_static)
        out = [f / s if s * s > 1e-12 else _INF for s in speeds for f in per_dir]
        if inside:
            for i, (vx, vy) in enumerate(cand[:len(out)]):
                if any(px * vx + py * vy > 0 for px, py in inside):
                    out[i] = 0.0
        out += _time_to_contact(static, cand[len(out):], self._r_static)
        return out

    def _finish(self, v: Vec, arrived: bool, reason: Reason) -> Command:
        vx, vy = float(v[0]), float(v[1])
        if not (math.isfinite(vx) and math.isfinite(vy)):
            vx = vy = 0.0
        norm = math.hypot(vx, vy)
        vmax = self.motion.max_speed
        if norm > vmax:
            # Scale a hair under the limit so float rounding can never exceed it.
            k = vmax / norm * (1.0 - 1e-12)
            vx, vy = vx * k, vy * k
        return Command(vx, vy, arrived, reason)

    # --- perception ---------------------------------------------------------
    def _neighbours(self, sensing: Sensing, pos: Vec) -> list[tuple[float, float, float, float]]:
        """``(x, y, vx, vy)`` of the robots that could meet this one within the horizon, positions relative."""
        horizon = self.options.horizon_s
        reach = 2.0 * self.motion.max_speed * horizon + self._r_nb
        out = []
        for n in sensing.neighbours:
            rx, ry = n.x - pos[0], n.y - pos[1]
            if math.hypot(rx, ry) <= reach + math.hypot(n.vx, n.vy) * horizon:
                out.append((rx, ry, n.vx, n.vy))
        return out

    def _static_points(self, sensing: Sensing, pos: Vec) -> list[Vec]:
        """Ray hits of this and recent sensings, relative to ``pos`` (m), without the robots'.

        Only hits the body could reach within the horizon are returned.
        """
        o = self.options
        px, py = pos
        if sensing.t < self._last_t:
            self._mem_pts, self._mem_t = [], []  # the world restarted
        self._last_t = sensing.t
        skip_r = (o.neighbour_radius or self.motion.radius) + _NEIGHBOUR_TOL
        skip = [(nb.x - px, nb.y - py, skip_r) for nb in sensing.neighbours]

        since = sensing.t - o.memory_s
        rays = sensing.rays
        dirs = _unit_circle(len(rays)) if rays and sensing.ray_max > 0 else ()
        fresh: list[Vec] = []
        if dirs:
            limit = sensing.ray_max - _RAY_EPS
            fresh = [p for p in ((r * dx, r * dy) for r, (dx, dy) in zip(rays, dirs) if r < limit)
                     if _outside(p, skip)]
        old: list[Vec] = []
        old_t: list[float] = []
        for (mx, my), t in zip(self._mem_pts, self._mem_t):
            if t < since:
                continue
            p = (mx - px, my - py)
            # Forget remembered hits this sensing sees through (the obstacle moved), and those of robots.
            if (dirs and _seen_through(p, dirs, rays)) or (skip and not _outside(p, skip)):
                continue
            old.append(p)
            old_t.append(t)
        pts = old + fresh
        if o.memory_s > 0:
            cap = max(64, len(rays) * _MEMORY_FRAMES)
            self._mem_pts = [(x + px, y + py) for x, y in pts[-cap:]]
            self._mem_t = (old_t + [sensing.t] * len(fresh))[-cap:]
        reach = self.motion.max_speed * o.horizon_s + self._r_static + o.detour_clearance
        return [p for p in pts if math.hypot(p[0], p[1]) <= reach]


_TAU = 2.0 * math.pi
_CIRCLES: dict[int, tuple[Vec, ...]] = {}
_CIRCLES_KEPT = 8  #: circles cached at most (a sensing's ray count comes from the network)


def _unit_circle(n: int) -> tuple[Vec, ...]:
    """``n`` unit vectors at angles ``2 pi k / n``, counter-clockwise from +x (the rays' order too)."""
    dirs = _CIRCLES.get(n)
    if dirs is None:
        angles = [2.0 * math.pi * k / n for k in range(n)]
        dirs = tuple((math.cos(a), math.sin(a)) for a in angles)
        if len(_CIRCLES) < _CIRCLES_KEPT:
            _CIRCLES[n] = dirs
    return dirs


def _argmin(values: Sequence[float]) -> int:
    """Index of the first smallest value."""
    return min(range(len(values)), key=values.__getitem__)


def _outside(p: Vec, discs: Sequence[tuple[float, float, float]]) -> bool:
    """Whether point ``p`` is outside every disc ``(x, y, r)``."""
    x, y = p
    for dx, dy, r in discs:
        if math.hypot(x - dx, y - dy) <= r:
            return False
    return True


def _seen_through(p: Vec, dirs: Sequence[Vec], rays: Sequence[float], width: float = 0.05) -> bool:
    """Whether point ``p`` (relative, m) lies on a ray closer than that ray's hit: free space now.

    Only rays within ``asin(width / |p|)`` of the point's bearing can pass
    within ``width`` of it, so only those (and one more each side) are tried.
    """
    x, y = p
    dist = math.hypot(x, y)
    lo, hi = _window(math.atan2(y, x), 0.5 * math.pi if dist <= width else math.asin(width / dist), len(dirs))
    n = len(dirs)
    for j in range(lo, hi):
        k = j % n
        dx, dy = dirs[k]
        along = x * dx + y * dy
        if along > 0 and abs(x * dy - y * dx) < width and along < rays[k] - width:
            return True
    return False


def _window(phi: float, half: float, n: int) -> tuple[int, int]:
    """``lo, hi``: ``k % n`` for ``k`` in ``range(lo, hi)`` are the directions of :func:`_unit_circle` within
    ``half`` (rad) of bearing ``phi``, and one more each side (each at most once)."""
    step = 2.0 * math.pi / n
    lo, hi = math.floor((phi - half) / step) - 1, math.ceil((phi + half) / step) + 2
    return (0, n) if hi - lo >= n else (lo, hi)


def _time_to_contact(points: Sequence[Vec], cand: Sequence[Vec], radius: float) -> list[float]:
    """For each velocity of ``cand``, time (s) until the body comes within ``radius`` of one of ``points``.

    Per pair, the smaller root of ``|p - v t| = radius`` (points relative to the
    body); a point already closer than ``radius`` gives 0 if the body closes in
    on it, else it is ignored; a point the body moves away from, or passes wide
    of, gives infinity. The controller's hot loop (candidates x remembered hits),
    written out rather than a call per pair.
    """
    r2 = radius * radius
    pts = [(px, py, px * px + py * py - r2) for px, py in points]
    sqrt = math.sqrt
    out = []
    for vx, vy in cand:
        a = vx * vx + vy * vy
        best = _INF
        for px, py, c in pts:
            b = px * vx + py * vy  # > 0: closing in
            if b <= 0:
                continue
            if c <= 0:
                best = 0.0
                break
            if a <= 1e-12:
                continue
            disc = b * b - a * c
            if disc >= 0:
                t = (b - sqrt(disc)) / a
                if t < best:
                    best = t if t > 0.0 else 0.0
        out.append(best)
    return out


def _time_to_contact_around(points: Sequence[Vec], n: int, radius: float) -> list[float]:
    """:func:`_time_to_contact` for the ``n`` unit velocities of :func:`_unit_circle`, visiting only the pairs that can meet.

    A point at distance ``|p| > radius`` and bearing ``phi`` can be touched
    only by a direction within ``asin(radius / |p|)`` of ``phi``; every other
    direction passes wide of it (infinity). So each point is tried against the
    directions of that window, one more on each side for rounding, instead of
    all ``n``: the same minima, for a fraction of the work when the points are
    the remembered hits of a wall. A point inside the radius is tried against
    the half circle it lies in (and one direction more each side).
    """
    dirs = _unit_circle(n)
    r2 = radius * radius
    sqrt = math.sqrt
    aa = [dx * dx + dy * dy for dx, dy in dirs]
    best = [_INF] * n
    for px, py in points:
        c = px * px + py * py - r2
        dist = math.hypot(px, py)
        lo, hi = _window(math.atan2(py, px), 0.5 * math.pi if dist <= radius else math.asin(radius / dist), n)
        for j in range(lo, hi):
            k = j % n
            dx, dy = dirs[k]
            b = px * dx + py * dy
            if b <= 0:
                continue
            if c <= 0:
                best[k] = 0.0
                continue
            a = aa[k]
            if a <= 1e-12:
                continue
            disc = b * b - a * c
            if disc >= 0:
                t = (b - sqrt(disc)) / a
                if t < best[k]:
                    best[k] = t if t > 0.0 else 0.0
    return best


def _reciprocal_contact(nb: Sequence[tuple[float, float, float, float]], cand: Sequence[Vec], v_now: Vec,
                        radius: float) -> list[float]:
    """For each candidate velocity ``v``, the least time (s) until it touches a neighbour ``(x, y, vx, vy)``.

    Reciprocal: each robot takes half of the avoidance, so the relative velocity
    is ``2 v - v_now - v_j``. Neighbours already closer than ``radius`` give 0 if
    closing in. The second hot loop (candidates x neighbours), written out as :func:`_time_to_contact` is.
    """
    r2 = radius * radius
    nbs = [(px, py, vx, vy, px * px + py * py - r2) for px, py, vx, vy in nb]
    nvx, nvy = v_now
    sqrt = math.sqrt
    out = []
    for cx, cy in cand:
        wx, wy = 2.0 * cx - nvx, 2.0 * cy - nvy
        best = _INF
        for px, py, ux, uy, c in nbs:
            vx, vy = wx - ux, wy - uy
            b = px * vx + py * vy
            if b <= 0:
                continue
            if c <= 0:
                best = 0.0
                break
            a = vx * vx + vy * vy
            if a <= 1e-12:
                continue
            disc = b * b - a * c
            if disc >= 0:
                t = (b - sqrt(disc)) / a
                if t < best:
                    best = t if t > 0.0 else 0.0
        out.append(best)
    return out


def _free_distance(points: Sequence[Vec], dirs: Sequence[Vec], radius: float) -> list[float]:
    """Distance (m) the body can travel along each unit direction before coming within ``radius`` of a point."""
    if not points:
        return [_INF] * len(dirs)
    return _time_to_contact(points, dirs, radius)


def _rotation_to(dirs: Sequence[Vec], u: Vec) -> list[float]:
    """Signed angle (rad, counter-clockwise positive) from ``u`` to each of ``dirs``."""
    ux, uy = u
    return [math.atan2(ux * dy - uy * dx, dx * ux + dy * uy) for dx, dy in dirs]
