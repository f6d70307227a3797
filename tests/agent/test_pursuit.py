"""Capture: the encircle kind's steering, closed-loop with the real world physics in-process.

Evaders are faster than pursuers (1.35 vs 1.2 m/s in the demo), so three
pursuers catch one only by ringing it, with walls closing gaps too.
"""

from __future__ import annotations

import math

import pytest

from hwrom.bench.capture import chase as bench_chase
from hwrom.bench.capture import slots as bench_slots
from hwrom.cli.scenario import load
from robot_agent.kinds import Seen, kind_of
from schemas import Task

from .helpers import sensing

SC = load("pursuit")  # the demo's arena, obstacles, evaders and robot profile


def slots(target: str, x: float, y: float, known_map: bool = True) -> list[Task]:
    return bench_slots(SC, target, x, y, known_map)


def chase(evader: int, seed: int, seconds: float = 90.0) -> float | None:
    """Three pursuers from the demo's spawn area after one evader, each driven by the agent's own body
    executor (``hwrom bench capture``'s chase); the capture time (simulated s), or None."""
    return bench_chase(SC, evader, seed, seconds)["captured_s"]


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
    blind = slots("e", 29.0, 10.0, known_map=False)[1]  # without the map the wall is unknown: count robots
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


@pytest.mark.parametrize("corner", [(29.5, 0.5), (29.5, 19.5), (0.5, 19.5), (0.5, 0.5)])
def test_a_closed_ring_in_a_corner_puts_no_two_slots_within_a_robots_width(corner: tuple[float, float]) -> None:
    # clamped one by one to the walls, two slots of a ring in the south-east corner were 0.4 m apart, by the
    # target: one robot was pushed off its goal and wandered from the ring (e1's slowest chases)
    x, y = corner
    inward = (-1.0 if x > 15 else 1.0, -1.0 if y > 10 else 1.0)
    near = [(x + inward[0] * dx, y + inward[1] * dy) for dx, dy in ((2.5, 2.5), (3.5, 0.5), (0.5, 3.5))]
    goals = []
    for s in slots("e", x, y):
        goal = kind_of(s).steer(s, sensing(*near[0], *near[1:]), Seen(x, y), None).goal
        assert math.dist(goal, (x, y)) < 1.5  # about the closed ring (1 m), not the waiting one: it did close
        assert 0.6 - 1e-9 <= goal[0] <= 29.4 + 1e-9 and 0.6 - 1e-9 <= goal[1] <= 19.4 + 1e-9  # inside the walls
        goals.append(goal)
    gaps = [math.dist(a, b) for i, a in enumerate(goals) for b in goals[i + 1:]]
    assert min(gaps) >= 2 * SC.profile.capability.motion.radius, (goals, gaps)


def test_a_closed_ring_in_the_open_is_where_it_always_was() -> None:
    for s in slots("e", 15.0, 5.0):
        assert kind_of(s).closed_slot(s, (15.0, 5.0)) == kind_of(s).slot(s, (15.0, 5.0))  # no wall cuts it
