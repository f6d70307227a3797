"""The velocity controller, closed-loop in a tiny kinematic world (no pymunk).

The world here is deliberately independent of the controller: discs that
integrate their commanded velocity under the acceleration limit, range rays
cast analytically against the arena walls, axis-aligned boxes and the other
discs, and neighbours within radio range. Commands act one physics step after
the sensing they answer (actuation latency), sensing runs at a third of the
physics rate, as in the world server's defaults (60 Hz physics, 20 Hz sensing).
Nothing is random unless seeded; every run is bounded in simulated time.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_agent.control import (Command, ControlOptions, Controller, Reason, _seen_through, _time_to_contact,
                                 _time_to_contact_around, _unit_circle)
from schemas import Motion, Neighbour, Sensing

MOTION = Motion(max_speed=1.0, max_accel=2.0, radius=0.3)


# --- the test world -----------------------------------------------------------


@dataclass(frozen=True)
class Box:
    x0: float
    y0: float
    x1: float
    y1: float

    def clearance(self, x: float, y: float) -> float:
        """Distance from a point to the box (0 inside)."""
        dx = max(self.x0 - x, 0.0, x - self.x1)
        dy = max(self.y0 - y, 0.0, y - self.y1)
        return math.hypot(dx, dy)

    def ray(self, ox: float, oy: float, dx: float, dy: float) -> float:
        """Slab test: distance along a unit ray to the box, inf if missed."""
        t_near, t_far = -math.inf, math.inf
        for o, d, lo, hi in ((ox, dx, self.x0, self.x1), (oy, dy, self.y0, self.y1)):
            if abs(d) < 1e-12:
                if o < lo or o > hi:
                    return math.inf
                continue
            t1, t2 = (lo - o) / d, (hi - o) / d
            t_near, t_far = max(t_near, min(t1, t2)), min(t_far, max(t1, t2))
        if t_near > t_far or t_far < 0:
            return math.inf
        return max(t_near, 0.0)


@dataclass
class Run:
    """What a closed-loop run leaves behind."""

    t: float
    pos: np.ndarray
    vel: np.ndarray
    arrived_at: list[float | None]
    commands: list[list[Command]]
    min_wall_clearance: float  #: body surface to arena walls and boxes, m (< 0: penetration)
    min_robot_gap: float  #: surface to surface between robots, m (< 0: overlap)
    max_cmd_speed: float


@dataclass
class World:
    width: float = 20.0
    height: float = 20.0
    boxes: tuple[Box, ...] = ()
    n_rays: int = 8
    ray_max: float = 6.0
    radio: float = 15.0
    motion: Motion = MOTION
    dt: float = 1.0 / 60.0
    sense_every: int = 3
    pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    vel: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def add(self, x: float, y: float) -> int:
        self.pos = np.vstack([self.pos, [x, y]])
        self.vel = np.vstack([self.vel, [0.0, 0.0]])
        return len(self.pos) - 1

    def cast(self, i: int) -> tuple[float, ...]:
        ox, oy = self.pos[i]
        r = self.motion.radius
        out = []
        for k in range(self.n_rays):
            a = 2.0 * math.pi * k / self.n_rays
            dx, dy = math.cos(a), math.sin(a)
            best = self.ray_max
            # Arena walls, from inside.
            if dx > 1e-12:
                best = min(best, (self.width - ox) / dx)
            elif dx < -1e-12:
                best = min(best, -ox / dx)
            if dy > 1e-12:
                best = min(best, (self.height - oy) / dy)
            elif dy < -1e-12:
                best = min(best, -oy / dy)
            for box in self.boxes:
                best = min(best, box.ray(ox, oy, dx, dy))
            for j in range(len(self.pos)):
                if j == i:
                    continue
                fx, fy = ox - self.pos[j, 0], oy - self.pos[j, 1]
                b = fx * dx + fy * dy
                c = fx * fx + fy * fy - r * r
                disc = b * b - c
                if c < 0:
                    best = 0.0
                elif disc >= 0 and -b - math.sqrt(disc) >= 0:
                    best = min(best, -b - math.sqrt(disc))
            out.append(max(0.0, best))
        return tuple(out)

    def sense(self, i: int, t: float, seq: int) -> Sensing:
        x, y = self.pos[i]
        nbs = tuple(
            Neighbour(id=f"r{j}", x=float(self.pos[j, 0]), y=float(self.pos[j, 1]),
                      vx=float(self.vel[j, 0]), vy=float(self.vel[j, 1]))
            for j in range(len(self.pos))
            if j != i and math.dist(self.pos[i], self.pos[j]) <= self.radio
        )
        return Sensing(robot=f"r{i}", seq=seq, t=t, x=float(x), y=float(y),
                       vx=float(self.vel[i, 0]), vy=float(self.vel[i, 1]),
                       neighbours=nbs, rays=self.cast(i), ray_max=self.ray_max)

    def step(self, cmd: np.ndarray) -> None:
        dv = cmd - self.vel
        norm = np.hypot(dv[:, 0], dv[:, 1])
        lim = self.motion.max_accel * self.dt
        scale = np.where(norm > lim, lim / np.maximum(norm, 1e-12), 1.0)
        self.vel = self.vel + dv * scale[:, None]
        self.pos = self.pos + self.vel * self.dt

    def wall_clearance(self) -> float:
        r = self.motion.radius
        worst = math.inf
        for x, y in self.pos:
            worst = min(worst, x - r, self.width - x - r, y - r, self.height - y - r)
            for box in self.boxes:
                worst = min(worst, box.clearance(x, y) - r)
        return worst

    def robot_gap(self) -> float:
        n = len(self.pos)
        if n < 2:
            return math.inf
        d = np.hypot(*(self.pos[:, None, :] - self.pos[None, :, :]).transpose(2, 0, 1))
        d[np.arange(n), np.arange(n)] = np.inf
        return float(d.min()) - 2.0 * self.motion.radius

    def run(self, controllers: list[Controller], goals: list[tuple[float, float]],
            t_max: float, until_all_arrived: bool = True, settle_s: float = 2.0) -> Run:
        """Close the loop until every robot has arrived and settled, or ``t_max`` (s)."""
        n = len(self.pos)
        cmd = np.zeros((n, 2))
        arrived_at: list[float | None] = [None] * n
        log: list[list[Command]] = [[] for _ in range(n)]
        wall, gap, vmax = self.wall_clearance(), self.robot_gap(), 0.0
        steps = int(round(t_max / self.dt))
        done_at = None
        for k in range(steps):
            t = k * self.dt
            if k % self.sense_every == 0:
                new = np.zeros((n, 2))
                for i in range(n):
                    c = controllers[i].command(self.sense(i, t, k // self.sense_every), goals[i])
                    log[i].append(c)
                    new[i] = (c.vx, c.vy)
                    vmax = max(vmax, math.hypot(c.vx, c.vy))
                    if c.arrived and arrived_at[i] is None:
                        arrived_at[i] = t
                if until_all_arrived and done_at is None and all(a is not None for a in arrived_at):
                    done_at = t
                self.step(cmd)  # the previous command still acts for this step: latency
                cmd = new
            else:
                self.step(cmd)
            wall, gap = min(wall, self.wall_clearance()), min(gap, self.robot_gap())
            if done_at is not None and t >= done_at + settle_s:
                break
        return Run(t=t, pos=self.pos.copy(), vel=self.vel.copy(), arrived_at=arrived_at, commands=log,
                   min_wall_clearance=wall, min_robot_gap=gap, max_cmd_speed=vmax)


def sensing_at(x: float, y: float, **kw) -> Sensing:
    return Sensing(robot="r0", seq=0, t=kw.pop("t", 0.0), x=x, y=y, **kw)


def settled(run: Run, world: World, goals: list[tuple[float, float]], tol: float) -> None:
    """Every robot arrived, ended within ``tol`` (m) of its goal at rest, and never sped."""
    assert run.max_cmd_speed <= world.motion.max_speed
    for i, goal in enumerate(goals):
        assert run.arrived_at[i] is not None, f"robot {i} never arrived; ended at {run.pos[i]}"
        assert math.dist(run.pos[i], goal) <= tol, f"robot {i} ended {math.dist(run.pos[i], goal):.3f} m off"
        assert math.hypot(*run.vel[i]) < 0.05, f"robot {i} still moving at {run.vel[i]}"


class StraightLine:
    """A controller with no avoidance at all: the world must catch what it does."""

    def command(self, sensing: Sensing, goal: tuple[float, float]) -> Command:
        dx, dy = goal[0] - sensing.x, goal[1] - sensing.y
        d = math.hypot(dx, dy)
        k = min(MOTION.max_speed, d) / d if d > 1e-9 else 0.0
        return Command(dx * k, dy * k, d < 0.15, Reason.MOVING)


# --- closed loop --------------------------------------------------------------


def test_the_world_catches_a_controller_without_avoidance() -> None:
    world = World(boxes=(Box(8.0, 7.0, 10.0, 13.0),))
    world.add(3.0, 10.0)
    assert world.run([StraightLine()], [(15.0, 10.0)], t_max=30.0).min_wall_clearance < 0
    world = World()
    world.add(4.0, 10.0)
    world.add(16.0, 10.0)
    run = world.run([StraightLine(), StraightLine()], [(16.0, 10.0), (4.0, 10.0)], t_max=30.0)
    assert run.min_robot_gap < 0


@pytest.mark.parametrize("seed", range(5))
def test_reaches_random_goals_in_an_empty_arena(seed: int) -> None:
    rng = random.Random(seed)
    world = World()
    world.add(rng.uniform(1, 19), rng.uniform(1, 19))
    goal = (rng.uniform(1, 19), rng.uniform(1, 19))
    ctl = Controller(MOTION)
    start = tuple(world.pos[0])
    run = world.run([ctl], [goal], t_max=40.0)
    settled(run, world, [goal], tol=ctl.options.arrival_radius)
    # Simulated time, not wall time: straight there at nearly full speed.
    assert run.arrived_at[0] <= math.dist(start, goal) / MOTION.max_speed + 3.0
    assert run.min_wall_clearance > 0
    assert run.max_cmd_speed <= MOTION.max_speed


def test_settles_at_the_goal_without_oscillating() -> None:
    world = World()
    world.add(2.0, 2.0)
    goal = (12.0, 9.0)
    run = world.run([Controller(MOTION)], [goal], t_max=40.0, settle_s=5.0)
    flags = [c.arrived for c in run.commands[0]]
    first = flags.index(True)
    assert all(flags[first:]), "arrived flag flickered after arrival"
    # After arriving, the body stays inside the arrival radius and comes to rest.
    assert math.dist(run.pos[0], goal) <= 0.15
    assert math.hypot(*run.vel[0]) < 0.02
    speeds = [math.hypot(c.vx, c.vy) for c in run.commands[0][first + 20:]]
    assert max(speeds) < 0.1


@pytest.mark.parametrize("n_rays", [8, 16])
@pytest.mark.parametrize("offset", [0.0, 0.4, -0.7])
def test_goes_round_a_box_between_it_and_the_goal(n_rays: int, offset: float) -> None:
    box = Box(8.0, 7.0 + offset, 10.0, 13.0 + offset)
    world = World(boxes=(box,), n_rays=n_rays)
    world.add(3.0, 10.0)
    goal = (15.0, 10.0)
    run = world.run([Controller(MOTION)], [goal], t_max=60.0)
    settled(run, world, [goal], tol=0.15)
    assert run.min_wall_clearance > 0, f"penetrated an obstacle by {-run.min_wall_clearance:.3f} m"
    reasons = {c.reason for c in run.commands[0]}
    assert Reason.DETOUR in reasons


def test_goes_round_a_wall_segment_and_then_a_second_one() -> None:
    boxes = (Box(6.0, 4.0, 6.5, 14.0), Box(11.0, 6.0, 11.5, 16.0))
    world = World(boxes=boxes, n_rays=8)
    world.add(2.0, 10.0)
    goal = (17.0, 10.0)
    run = world.run([Controller(MOTION)], [goal], t_max=90.0)
    settled(run, world, [goal], tol=0.15)
    assert run.min_wall_clearance > 0


def test_two_robots_swap_head_on_without_touching() -> None:
    world = World()
    world.add(4.0, 10.0)
    world.add(16.0, 10.0)
    goals = [(16.0, 10.0), (4.0, 10.0)]
    run = world.run([Controller(MOTION), Controller(MOTION)], goals, t_max=60.0)
    settled(run, world, goals, tol=0.15)
    assert run.min_robot_gap > 0, f"robots overlapped by {-run.min_robot_gap:.3f} m"


@pytest.mark.parametrize("seed", range(3))
def test_six_robots_cross_through_the_centre(seed: int) -> None:
    rng = random.Random(seed)
    world = World()
    goals = []
    phase = rng.uniform(0, 2 * math.pi)
    for k in range(6):
        a = phase + 2 * math.pi * k / 6 + rng.uniform(-0.05, 0.05)
        world.add(10 + 6 * math.cos(a), 10 + 6 * math.sin(a))
        goals.append((10 - 6 * math.cos(a), 10 - 6 * math.sin(a)))
    ctls = [Controller(MOTION) for _ in range(6)]
    run = world.run(ctls, goals, t_max=120.0)
    settled(run, world, goals, tol=0.15)
    assert run.min_robot_gap > 0, f"robots overlapped by {-run.min_robot_gap:.3f} m"
    assert run.min_wall_clearance > 0
    assert run.max_cmd_speed <= MOTION.max_speed


def test_robots_crossing_among_boxes() -> None:
    boxes = (Box(8.5, 8.5, 11.5, 11.5),)
    world = World(boxes=boxes, n_rays=16)
    starts = [(3.0, 3.0), (17.0, 17.0), (3.0, 17.0), (17.0, 3.0)]
    goals = [(17.0, 17.0), (3.0, 3.0), (17.0, 3.0), (3.0, 17.0)]
    for x, y in starts:
        world.add(x, y)
    run = world.run([Controller(MOTION) for _ in starts], goals, t_max=120.0)
    settled(run, world, goals, tol=0.15)
    assert run.min_robot_gap > 0
    assert run.min_wall_clearance > 0


def test_goal_outside_the_arena_ends_blocked_at_the_wall() -> None:
    world = World()
    world.add(10.0, 10.0)
    goal = (25.0, 12.0)  # beyond the east wall at x = 20
    ctl = Controller(MOTION)
    run = world.run([ctl], [goal], t_max=60.0, until_all_arrived=False)
    assert run.arrived_at[0] is None
    assert run.min_wall_clearance > 0
    last = run.commands[0][-1]
    assert last.reason is Reason.BLOCKED and not last.arrived
    # It rests against the wall near the point closest to the goal.
    assert math.hypot(*run.vel[0]) < 0.05
    assert 20.0 - run.pos[0, 0] < MOTION.radius + ctl.options.safety_margin + 0.3
    assert abs(run.pos[0, 1] - 12.0) < 1.0


def test_goal_taken_by_a_resting_robot_is_approached_without_touching() -> None:
    world = World()
    world.add(4.0, 10.0)
    world.add(12.0, 10.0)
    ctls = [Controller(MOTION), Controller(MOTION)]
    goals = [(12.0, 10.0), (12.0, 10.0)]
    run = world.run(ctls, goals, t_max=30.0, until_all_arrived=False)
    assert run.min_robot_gap > 0
    assert run.max_cmd_speed <= MOTION.max_speed
    assert math.dist(run.pos[0], goals[0]) < 1.5  # it got close and waits


def test_follow_keeps_the_given_velocity_in_free_space_and_stops_at_a_wall() -> None:
    world = World()
    world.add(10.0, 10.0)
    ctl = Controller(MOTION)
    free = ctl.follow(world.sense(0, 0.0, 0), (0.5, 0.2))
    assert free.reason is Reason.FOLLOWING
    assert (free.vx, free.vy) == pytest.approx((0.5, 0.2), abs=1e-9)
    # Follow east at full speed for long enough to hit the wall, if it would.
    cmd = np.zeros((1, 2))
    for k in range(60 * 20):
        if k % world.sense_every == 0:
            c = ctl.follow(world.sense(0, k * world.dt, k), (1.0, 0.3))
            world.step(cmd)
            cmd = np.array([[c.vx, c.vy]])
        else:
            world.step(cmd)
        assert world.wall_clearance() > 0
    assert math.hypot(c.vx, c.vy) <= MOTION.max_speed


# --- single calls and bad inputs ---------------------------------------------


def test_already_at_the_goal() -> None:
    ctl = Controller(MOTION)
    c = ctl.command(sensing_at(3.0, 4.0), (3.0, 4.0))
    assert c.arrived and c.reason is Reason.ARRIVED
    assert (c.vx, c.vy) == (0.0, 0.0)


@pytest.mark.parametrize("goal", [(math.nan, 1.0), (1.0, math.inf), (1.0,), "ab", None])
def test_bad_goal_raises_value_error(goal) -> None:
    with pytest.raises(ValueError):
        Controller(MOTION).command(sensing_at(1.0, 1.0), goal)


def test_bad_follow_velocity_raises_value_error() -> None:
    with pytest.raises(ValueError):
        Controller(MOTION).follow(sensing_at(1.0, 1.0), (math.nan, 0.0))


def test_follow_clips_to_max_speed() -> None:
    c = Controller(MOTION).follow(sensing_at(1.0, 1.0), (30.0, 40.0))
    assert math.hypot(c.vx, c.vy) <= MOTION.max_speed
    assert c.vx == pytest.approx(0.6, abs=1e-6) and c.vy == pytest.approx(0.8, abs=1e-6)


@pytest.mark.parametrize("kw", [dict(arrival_radius=0.0), dict(safety_margin=-1.0),
                                dict(horizon_s=math.nan), dict(directions=3)])
def test_bad_options_raise_value_error(kw) -> None:
    with pytest.raises(ValueError):
        ControlOptions(**kw)


def test_far_goal_is_approached_at_full_speed_and_never_faster() -> None:
    c = Controller(MOTION).command(sensing_at(1.0, 1.0), (1e6, -1e6))
    assert math.hypot(c.vx, c.vy) == pytest.approx(MOTION.max_speed, rel=1e-6)
    assert math.hypot(c.vx, c.vy) <= MOTION.max_speed


@pytest.mark.parametrize("seed", range(20))
def test_random_sensings_give_finite_bounded_commands(seed: int) -> None:
    rng = random.Random(seed)
    motion = Motion(max_speed=rng.uniform(0.2, 3.0), max_accel=rng.uniform(0.5, 5.0),
                    radius=rng.uniform(0.1, 0.6))
    ctl = Controller(motion)
    for k in range(30):
        n = rng.choice([0, 4, 8, 16, 33])
        ray_max = rng.choice([0.0, 3.0, 6.0])
        rays = tuple(rng.uniform(0, ray_max) if rng.random() < 0.5 else ray_max for _ in range(n))
        nbs = tuple(Neighbour(id=f"n{j}", x=rng.uniform(-2, 2), y=rng.uniform(-2, 2),
                              vx=rng.uniform(-2, 2), vy=rng.uniform(-2, 2)) for j in range(rng.randint(0, 5)))
        s = Sensing(robot="r0", seq=k, t=0.05 * k, x=0.0, y=0.0, vx=rng.uniform(-1, 1),
                    vy=rng.uniform(-1, 1), neighbours=nbs, rays=rays, ray_max=ray_max)
        goal = (rng.uniform(-50, 50), rng.uniform(-50, 50))
        for c in (ctl.command(s, goal), ctl.follow(s, (rng.uniform(-9, 9), rng.uniform(-9, 9)))):
            assert math.isfinite(c.vx) and math.isfinite(c.vy)
            assert math.hypot(c.vx, c.vy) <= motion.max_speed


def test_two_identical_runs_are_equal() -> None:
    def once() -> np.ndarray:
        world = World(boxes=(Box(8.0, 8.0, 10.0, 12.0),))
        world.add(3.0, 10.0)
        world.add(15.0, 10.5)
        return world.run([Controller(MOTION), Controller(MOTION)], [(15.0, 10.0), (3.0, 10.0)], t_max=10.0,
                         until_all_arrived=False).pos

    assert np.array_equal(once(), once())


# --- the shortcuts of the pure-Python kernels ----------------------------------
# The controller visits only the pairs of directions and points that can meet; these check that
# the shortcuts give what the plain loops over every pair give.

_n_dirs = st.sampled_from([8, 16, 33, 48, 720])


@st.composite
def _points(draw, n: int, radius: float) -> list[tuple[float, float]]:
    """Points anywhere, exactly on one of the ``n`` directions (as ray hits are), or exactly at ``radius``."""
    out = []
    for _ in range(draw(st.integers(0, 25))):
        d = draw(st.floats(0.0, 6.0))
        pick = draw(st.integers(0, 2))
        if pick == 0:
            out.append((draw(st.floats(-6.0, 6.0)), draw(st.floats(-6.0, 6.0))))
        elif pick == 1:
            dx, dy = _unit_circle(n)[draw(st.integers(0, n - 1))]
            out.append((d * dx, d * dy))
        else:
            a = draw(st.floats(-math.pi, math.pi))
            out.append((radius * math.cos(a), radius * math.sin(a)))
    return out


@settings(max_examples=400, deadline=None)
@given(data=st.data(), n=_n_dirs, radius=st.floats(0.05, 1.5))
def test_contact_times_around_the_circle_equal_those_of_every_pair(data, n, radius) -> None:
    pts = data.draw(_points(n, radius))
    assert _time_to_contact_around(pts, n, radius) == _time_to_contact(pts, _unit_circle(n), radius)


@pytest.mark.parametrize("n", [8, 16, 33, 720])
def test_a_point_is_seen_through_by_the_same_rays_as_when_every_ray_is_tried(n: int) -> None:
    rng = random.Random(n)
    dirs = _unit_circle(n)
    seen = 0
    for _ in range(20):
        # mostly short rays and a few long ones: whether a point is seen through then depends on which rays are tried
        rays = [rng.uniform(0.0, 6.0) if rng.random() < 0.1 else rng.uniform(0.0, 0.3) for _ in range(n)]
        pts = [(rng.uniform(-d, d), rng.uniform(-d, d)) for d in (6.0, 0.3) for _ in range(50)]
        # and points just beside a ray, where the window matters
        pts += [(d * dx - e * dy, d * dy + e * dx) for (dx, dy) in rng.sample(dirs, min(n, 20))
                for d, e in [(rng.uniform(0.0, 6.0), rng.uniform(-0.06, 0.06))]]
        for p in pts:
            every_ray = any(p[0] * dx + p[1] * dy > 0 and abs(p[0] * dy - p[1] * dx) < 0.05
                            and p[0] * dx + p[1] * dy < r - 0.05 for (dx, dy), r in zip(dirs, rays))
            assert _seen_through(p, dirs, rays) == every_ray, p
            seen += every_ray
    assert 0 < seen < 20 * (100 + min(n, 20))  # both answers were checked


@pytest.mark.parametrize("seed", range(10))
def test_contact_times_of_the_rows_of_speeds_equal_those_of_each_candidate(seed: int) -> None:
    rng = random.Random(seed)
    ctl = Controller(MOTION)
    static = [(rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5)) for _ in range(rng.randint(1, 40))]
    v_pref = (rng.uniform(-1, 1), rng.uniform(-1, 1))
    cand, speeds = ctl._candidates(v_pref, (rng.uniform(-1, 1), rng.uniform(-1, 1)))
    got = ctl._static_contact(static, cand, speeds)
    want = _time_to_contact(static, cand, ctl._r_static)
    assert len(got) == len(want) == len(cand)
    for g, w in zip(got, want):
        assert g == w or g == pytest.approx(w, rel=1e-9, abs=1e-12)
