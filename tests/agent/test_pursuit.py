"""Capture: the encircle kind's steering, closed-loop with the real world physics in-process.

Evaders are faster than pursuers (1.35 vs 1.2 m/s in the demo), so three
pursuers catch one only by ringing it, with walls closing gaps too.
"""

from __future__ import annotations

import math
import random

import pytest

from robot_agent.body import BodyExecutor
from robot_agent.kinds import Seen, kind_of
from schemas import CooperativeRobot, Interface, Task
from schemas.world import BodyRequest
from hwrom_cli.scenario import load
from world_server import World

from .helpers import sensing

SC = load("pursuit")  # the demo's arena, obstacles, evaders and robot profile
BOUNDS = (0.0, 0.0, SC.world.width, SC.world.height)


def slots(target: str, x: float, y: float, bounds=BOUNDS) -> list[Task]:
    task = Task(id="c", kind="capture", params={"target": target, "x": x, "y": y, "pursuers": 3, "ring_m": 1.0,
                                                 **({"bounds": bounds} if bounds else {})})
    return list(kind_of(task).plan(task, None).subtasks)


def chase(evader: int, seed: int, seconds: float = 90.0) -> float | None:
    """Three pursuers from the demo's spawn area after one evader, each driven by the agent's own body
    executor; the capture time (s), or None."""
    ev = SC.world.evaders[evader]
    world = World(SC.world.model_copy(update={"evaders": (ev,)}), seed)
    motion = SC.profile.capability.motion
    rng = random.Random(seed * 7 + evader)
    bodies: dict[str, BodyExecutor] = {}
    for k, sub in enumerate(slots(ev.id, ev.x, ev.y)):
        while True:
            at = (rng.uniform(2, 6), rng.uniform(2, 18))
            if all(math.dist(at, (b.x, b.y)) > 0.8 for b in world.snapshot().bodies):
                break
        world.add_robot(BodyRequest(robot=f"p{k}", motion=motion, sensing_range=8.0, at=at))
        profile = CooperativeRobot(id=f"p{k}", capability=SC.profile.capability, interface=Interface(key_prefix="t"))
        bodies[f"p{k}"] = BodyExecutor(profile)
        assert bodies[f"p{k}"].execute(sub) is None
    sightings: dict[str, tuple[float, float, float, float, float]] = {}
    for step in range(int(seconds / world.dt)):
        if step % 3 == 0:
            sensed = world.sense(list(bodies))
            # team-mates share sightings: anyone who sees it tells the others (as the cores do)
            for s in sensed:
                for t in s.targets:
                    sightings[t.id] = (t.x, t.y, t.vx, t.vy, world.t)
            for s in sensed:
                out = bodies[s.robot].step(s, sightings, world.t)
                assert out.finished is None, out.finished  # only the world's capture ends it
                if out.velocity is not None:
                    world.set_command(s.robot, *out.velocity)
        if world.step():
            return world.t
    return None


@pytest.mark.parametrize("evader", [0, 1, 2])
def test_three_pursuers_capture_each_demo_evader_from_scattered_starts(evader: int) -> None:
    times = [chase(evader, seed) for seed in range(2)]
    assert all(t is not None for t in times), times


def test_a_clump_arriving_from_one_side_does_not_close_the_ring() -> None:
    first = slots("e", 15.0, 10.0)[0]  # slot at bearing 0: east of the target
    clump = [(9.5, 10.0), (9.8, 10.6), (9.8, 9.4)]  # all three 5-6 m west of it
    goal = kind_of(first).steer(first, sensing(*clump[0], *clump[1:]), Seen(15.0, 10.0), None).goal
    assert math.dist(goal, (15.0, 10.0)) > 3.0  # it keeps waiting out of flee range...
    assert goal[1] != pytest.approx(10.0)  # ...going round the ring, not straight past the target


def test_the_ring_closes_once_every_sector_is_held() -> None:
    first, second, third = slots("e", 15.0, 10.0)
    ring = [(15.0 + 5.5 * math.cos(a), 10.0 + 5.5 * math.sin(a)) for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
    goal = kind_of(first).steer(first, sensing(*ring[0], *ring[1:]), Seen(15.0, 10.0), None).goal
    assert math.dist(goal, (16.0, 10.0)) < 1e-9  # the closed ring's slot, 1 m east


def test_a_wall_holds_the_sector_it_blocks_but_is_not_a_pursuer() -> None:
    # target 1 m from the east wall: the slot at bearing 0 cannot be held by a robot, the wall holds it
    first, second, third = slots("e", 29.0, 10.0)
    ring = [(29.0 + 5.5 * math.cos(a), 10.0 + 5.5 * math.sin(a)) for a in (2 * math.pi / 3, 4 * math.pi / 3)]
    closed = (29.0 + math.cos(2 * math.pi / 3), 10.0 + math.sin(2 * math.pi / 3))
    goal = kind_of(second).steer(second, sensing(*ring[0], ring[1], (24.0, 10.0)), Seen(29.0, 10.0), None).goal
    assert math.dist(goal, closed) < 1e-9
    # two robots and the wall: the world's capture takes three robots, so the ring waits for a third (before,
    # the two closed in and the target ran along the wall, a minute's chase)
    goal = kind_of(second).steer(second, sensing(*ring[0], ring[1]), Seen(29.0, 10.0), None).goal
    assert math.dist(goal, (29.0, 10.0)) > 5.0
    blind = slots("e", 29.0, 10.0, bounds=None)[1]  # without the map the wall is unknown: count robots
    far = kind_of(blind).steer(blind, sensing(*ring[0], ring[1]), Seen(29.0, 10.0), None).goal
    assert math.dist(far, (29.0, 10.0)) > 3.0


def test_a_robot_goes_round_the_waiting_ring_the_long_way_when_the_short_one_meets_a_wall() -> None:
    # target 1 m off the south wall, a robot east of it whose slot (bearing 240 degrees) is the short way round
    # through the wall: it goes round by the north, on the waiting ring (before, clamped to the wall it drove
    # along it 3.6 m behind the target, inside its flee range, and chased it round the arena)
    at, me = (15.0, 1.0), (20.4, 0.6)
    third = slots("e", *at)[2]
    goal = kind_of(third).steer(third, sensing(*me), Seen(*at), None).goal
    assert goal[1] > at[1] + 3.0 and math.dist(goal, at) == pytest.approx(5.5)


@pytest.mark.parametrize("evader, seed", [(0, 5), (1, 13), (1, 32)])
def test_a_target_that_runs_along_the_walls_is_caught_within_a_chase_of_the_usual_length(evader: int, seed: int):
    # the seeds of the longest chases before (70, 60 and 61 s: each target ran along a wall ahead of the ring);
    # simulated time, deterministic: the median chase of these starts is 27 to 33 s
    t = chase(evader, seed, 120.0)
    assert t is not None and t < 45.0, t
