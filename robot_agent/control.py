"""Velocity controller of a holonomic disc robot: go to a goal, hold, or follow, without collisions.

Pure numpy: no I/O and no clock (world time comes from ``Sensing.t``). The
robot sees walls and obstacles only as range-ray hits and other robots as the
neighbours of its sensing, exactly as a real robot would through a driver.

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
from typing import NamedTuple

import numpy as np

from schemas import Motion, Sensing

from .cost import finite_point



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
        ang = 2.0 * np.pi * np.arange(o.directions) / o.directions
        self._dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        self._speed_fracs = np.array([1.0, 0.7, 0.4, 0.15])
        self.reset()

    def reset(self) -> None:
        """Forget remembered hits, the current goal, detour and arrival."""
        self._mem_pts = np.zeros((0, 2))  # remembered ray hits, world frame, m
        self._mem_t = np.zeros(0)  # world time each was seen, s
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
        pos = np.array([sensing.x, sensing.y])
        static = self._static_points(sensing, pos)
        to_goal = np.array([gx, gy]) - pos
        dist = float(np.hypot(*to_goal))
        o, m = self.options, self.motion

        if dist <= o.arrival_radius:
            self._arrived = True
        elif dist > 2.0 * o.arrival_radius:
            self._arrived = False
        if dist < 1e-9:
            return self._finish(self._choose(sensing, pos, static, np.zeros(2), None),
                                True, Reason.ARRIVED)
        u_goal = to_goal / dist
        speed = min(m.max_speed, math.sqrt(m.max_accel * dist), o.gain * dist)
        if self._arrived:
            # Settle: proportional, never re-planned around, so no hunting at the goal.
            self._mode, self._side = _Mode.DIRECT, 0
            v = self._choose(sensing, pos, static, u_goal * speed, None)
            return self._finish(v, True, Reason.ARRIVED)

        u_pref, reason = self._plan(static, u_goal, dist)
        v_pref = u_pref * speed
        v = self._choose(sensing, pos, static, v_pref, u_goal if self._mode is _Mode.DETOUR else None)
        if reason is Reason.MOVING and np.hypot(*(v - v_pref)) > 0.1 * m.max_speed:
            reason = Reason.AVOIDING
        return self._finish(v, False, reason)

    def follow(self, sensing: Sensing, velocity: tuple[float, float]) -> Command:
        """The velocity closest to ``velocity`` (m/s, world frame) that avoids robots and obstacles.

        Raises:
            ValueError: ``velocity`` is not finite.
        """
        v_des = np.array(finite_point(velocity, "velocity"))
        norm = float(np.hypot(*v_des))
        if norm > self.motion.max_speed:
            v_des *= self.motion.max_speed / norm
        pos = np.array([sensing.x, sensing.y])
        static = self._static_points(sensing, pos)
        return self._finish(self._choose(sensing, pos, static, v_des, None), False, Reason.FOLLOWING)

    # --- planning -----------------------------------------------------------
    def _plan(self, static: np.ndarray, u_goal: np.ndarray, dist: float) -> tuple[np.ndarray, Reason]:
        """Preferred direction and mode: straight, detour to one side, or blocked.

        A detour starts when the line to the goal is blocked at the body's
        clearance and ends only when it is also free at the wider detour
        clearance (but for the last stretch before the goal, which may be near a wall).
        """
        o = self.options
        wide = self._r_static + o.detour_clearance
        lookahead = min(dist - o.arrival_radius, self.motion.max_speed * o.horizon_s)
        free_goal = float(_free_distance(static, u_goal[None, :], self._r_static)[0])
        if self._mode is _Mode.DIRECT:
            clear = free_goal >= lookahead
        else:
            free_wide = float(_free_distance(static, u_goal[None, :], wide)[0])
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
        ok = _free_distance(static, self._dirs, wide) >= need
        if not ok.any():
            ok = _free_distance(static, self._dirs, self._r_static) >= need
        rot = _rotation_to(self._dirs, u_goal)  # signed angle of each direction from the goal's
        if self._side == 0:
            # Go round on the side that needs the smaller turn; ties to the right.
            left = np.where(ok & (rot >= 0), rot, _INF).min()
            right = np.where(ok & (rot <= 0), -rot, _INF).min()
            if not math.isfinite(min(left, right)):
                return u_goal, Reason.DETOUR  # boxed in: let the cost pick a safe velocity
            self._side = 1 if left < right - 1e-9 else -1
        turn = np.where(ok, np.mod(self._side * rot, 2.0 * np.pi), _INF)
        k = int(np.argmin(turn))
        if not math.isfinite(turn[k]):
            return u_goal, Reason.DETOUR
        return self._dirs[k].copy(), Reason.DETOUR

    # --- choosing a velocity ------------------------------------------------
    def _candidates(self, v_pref: np.ndarray, v_now: np.ndarray) -> np.ndarray:
        vmax = self.motion.max_speed
        speeds = self._speed_fracs * vmax
        grid = (self._dirs[None, :, :] * speeds[:, None, None]).reshape(-1, 2)
        s_pref = float(np.hypot(*v_pref))
        extra = [np.zeros(2), v_pref, v_now]
        if s_pref > 1e-9:
            extra += [v_pref * 0.5, v_pref * 0.25]
            grid = np.concatenate([grid, self._dirs * s_pref])
        cand = np.concatenate([grid, np.array(extra, dtype=np.float64).reshape(-1, 2)])
        norm = np.hypot(cand[:, 0], cand[:, 1])
        over = norm > vmax
        cand[over] *= (vmax / norm[over])[:, None]
        return cand

    def _choose(self, sensing: Sensing, pos: np.ndarray, static: np.ndarray,
                v_pref: np.ndarray, u_side: np.ndarray | None) -> np.ndarray:
        o, m = self.options, self.motion
        vmax, a = m.max_speed, m.max_accel
        v_now = np.array([sensing.vx, sensing.vy])
        cand = self._candidates(v_pref, v_now)
        speed = np.hypot(cand[:, 0], cand[:, 1])

        cost = np.hypot(*(cand - v_pref).T) / vmax
        # Pass on the right: a small price for turning left of the preferred heading.
        s_pref = float(np.hypot(*v_pref))
        if s_pref > 1e-9 and o.right_bias > 0:
            cross = (v_pref[0] * cand[:, 1] - v_pref[1] * cand[:, 0]) / s_pref
            cost += o.right_bias * np.maximum(cross, 0.0) / vmax
        if u_side is not None and self._side != 0:
            # Keep to the detour's side of the goal line.
            cross = u_side[0] * cand[:, 1] - u_side[1] * cand[:, 0]
            cost += 0.5 * np.maximum(-self._side * cross, 0.0) / vmax

        # Only hits reachable within the penalised time (1 s) or the stopping time matter here.
        reach = self._r_static + vmax * max(1.0, o.reaction_s + vmax / (2.0 * a))
        static = static[np.hypot(static[:, 0], static[:, 1]) <= reach]
        if len(static):
            tc = _time_to_contact(static, cand, self._r_static)
            stop_s = o.reaction_s + speed / (2.0 * a)
            cost += np.where(tc < stop_s, _INFEASIBLE, 0.0)
            cost += 0.3 * np.maximum(1.0 / np.maximum(tc, 1e-6) - 1.0, 0.0)

        nb = self._neighbour_arrays(sensing, pos)
        if nb is not None:
            rel_pos, vel = nb
            # Reciprocal: each robot takes half of the avoidance (relative velocity 2v - v_now - v_j).
            rel_v = 2.0 * cand[:, None, :] - v_now[None, None, :] - vel[None, :, :]
            tc = _ttc_pairs(rel_pos, rel_v, self._r_nb).min(axis=1)
            cost += np.maximum(o.horizon_s / np.maximum(tc, 1e-6) - 1.0, 0.0)

        return cand[int(np.argmin(cost))]

    def _finish(self, v: np.ndarray, arrived: bool, reason: Reason) -> Command:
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
    def _neighbour_arrays(self, sensing: Sensing, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        if not sensing.neighbours:
            return None
        arr = np.array([(n.x, n.y, n.vx, n.vy) for n in sensing.neighbours], dtype=np.float64)
        rel = arr[:, :2] - pos
        # Only robots that could meet this one within the horizon matter.
        reach = 2.0 * self.motion.max_speed * self.options.horizon_s + self._r_nb
        near = np.hypot(rel[:, 0], rel[:, 1]) <= reach + np.hypot(arr[:, 2], arr[:, 3]) * self.options.horizon_s
        if not near.any():
            return None
        return rel[near], arr[near, 2:]

    def _static_points(self, sensing: Sensing, pos: np.ndarray) -> np.ndarray:
        """Ray hits of this and recent sensings, relative to ``pos`` (m), without the robots'.

        Only hits the body could reach within the horizon are returned.
        """
        o = self.options
        if sensing.t < self._last_t:
            self._mem_pts, self._mem_t = np.zeros((0, 2)), np.zeros(0)  # the world restarted
        self._last_t = sensing.t
        skip = [(nb.x, nb.y, (o.neighbour_radius or self.motion.radius) + _NEIGHBOUR_TOL)
                for nb in sensing.neighbours]
        skip_arr = np.array(skip, dtype=np.float64).reshape(-1, 3)
        skip_arr[:, :2] -= pos

        keep = self._mem_t >= sensing.t - o.memory_s
        old = self._mem_pts[keep] - pos
        old_t = self._mem_t[keep]
        rays = np.asarray(sensing.rays, dtype=np.float64)
        fresh = np.zeros((0, 2))
        if rays.size and sensing.ray_max > 0:
            ang = 2.0 * np.pi * np.arange(rays.size) / rays.size
            dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
            hit = rays < sensing.ray_max - _RAY_EPS
            fresh = rays[hit, None] * dirs[hit]
            fresh = fresh[_outside(fresh, skip_arr)]
            if len(old):
                # Forget remembered hits this sensing sees through (the obstacle moved).
                seen = _seen_through(old, dirs, rays)
                old, old_t = old[~seen], old_t[~seen]
        if len(old) and len(skip_arr):
            out = _outside(old, skip_arr)
            old, old_t = old[out], old_t[out]
        if o.memory_s > 0:
            cap = max(64, rays.size * _MEMORY_FRAMES)
            self._mem_pts = np.concatenate([old, fresh])[-cap:] + pos
            self._mem_t = np.concatenate([old_t, np.full(len(fresh), sensing.t)])[-cap:]
        pts = np.concatenate([old, fresh])
        reach = self.motion.max_speed * o.horizon_s + self._r_static + o.detour_clearance
        return pts[np.hypot(pts[:, 0], pts[:, 1]) <= reach]


def _outside(pts: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """Mask of ``pts`` outside every disc ``(x, y, r)``."""
    if len(discs) == 0 or len(pts) == 0:
        return np.ones(len(pts), dtype=bool)
    d = np.hypot(pts[:, None, 0] - discs[None, :, 0], pts[:, None, 1] - discs[None, :, 1])
    return (d > discs[None, :, 2]).all(axis=1)


def _seen_through(pts: np.ndarray, dirs: np.ndarray, rays: np.ndarray, width: float = 0.05) -> np.ndarray:
    """Mask of points (relative, m) lying on a ray closer than that ray's hit: free space now."""
    along = pts @ dirs.T  # (P, R)
    across = np.abs(pts[:, 0:1] * dirs[None, :, 1] - pts[:, 1:2] * dirs[None, :, 0])
    return ((along > 0) & (across < width) & (along < rays[None, :] - width)).any(axis=1)


def _ttc_pairs(rel_pos: np.ndarray, rel_v: np.ndarray, radius: float) -> np.ndarray:
    """Time until discs touch, ``(K, M)`` s, for relative positions ``(M, 2)`` and velocities ``(K, M, 2)``.

    Bodies already closer than ``radius`` get 0 if closing in, else infinity.
    """
    px, py = rel_pos[None, :, 0], rel_pos[None, :, 1]
    vx, vy = rel_v[..., 0], rel_v[..., 1]
    a = vx * vx + vy * vy
    b = px * vx + py * vy  # > 0: closing in
    c = px * px + py * py - radius * radius
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (b - np.sqrt(np.maximum(disc, 0.0))) / a
    t = np.where((disc >= 0) & (a > 1e-12) & (b > 0), t, _INF)
    return np.where(c <= 0, np.where(b > 0, 0.0, _INF), np.maximum(t, 0.0))


def _time_to_contact(points: np.ndarray, cand: np.ndarray, radius: float) -> np.ndarray:
    """For each candidate velocity ``(K, 2)``, time (s) until the body comes within ``radius`` of a point."""
    rel_v = np.broadcast_to(cand[:, None, :], (len(cand), len(points), 2))
    return _ttc_pairs(points, rel_v, radius).min(axis=1)


def _free_distance(points: np.ndarray, dirs: np.ndarray, radius: float) -> np.ndarray:
    """Distance (m) the body can travel along each unit direction before coming within ``radius`` of a point."""
    if len(points) == 0:
        return np.full(len(dirs), _INF)
    return _time_to_contact(points, dirs, radius)


def _rotation_to(dirs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Signed angle (rad, counter-clockwise positive) from ``u`` to each of ``dirs``."""
    return np.arctan2(u[0] * dirs[:, 1] - u[1] * dirs[:, 0], dirs @ u)
