"""Evaders: fleeing, sliding along walls, capture by surrounding."""

from __future__ import annotations

import math

import numpy as np

from schemas.scenario import EvaderSpec, WorldSpec
from schemas.world import BodyRequest
from world_server import World
from world_server.capture import capture_check
from world_server.sensing import StaticGeometry

OPEN = StaticGeometry.build(100, 100, [], [])


def bodies(w: World) -> dict:
    return {b.id: b for b in w.snapshot().bodies}


def chase(w: World, seconds: float, speed: float = 1.0) -> tuple[float, list[float], list]:
    """Every robot runs straight at the evader ``e``; returns min distance, evader speeds, events."""
    mind, speeds, events = math.inf, [], []
    for _ in range(int(seconds / w.dt)):
        b = bodies(w)
        if "e" not in b:
            break
        e = b["e"]
        speeds.append(math.hypot(e.vx, e.vy))
        for rid in w.robot_ids:
            d = (e.x - b[rid].x, e.y - b[rid].y)
            n = math.hypot(*d)
            mind = min(mind, n)
            w.set_command(rid, speed * d[0] / n, speed * d[1] / n)
        events += w.step()
    return mind, speeds, events


def test_evader_runs_away_from_a_near_pursuer_and_rests_otherwise() -> None:
    w = World(WorldSpec(width=40, height=40, spawn_area=(18, 10, 22, 12),
                        evaders=(EvaderSpec(id="e", x=20, y=20, flee_range=6.0),)), 0)
    w.add_robot(BodyRequest(robot="p"))
    for _ in range(30):
        w.step()
    e = bodies(w)["e"]
    assert (e.vx, e.vy) == (0.0, 0.0)  # the pursuer is 8-10 m away: out of flee range
    chase(w, 6.0)  # now the pursuer has come within range
    e = bodies(w)["e"]
    assert e.y > 21.5 and abs(e.x - 20.0) < 1.0  # fled up, away from the pursuer below
    assert e.vy > 0.5
    assert math.hypot(e.vx, e.vy) <= 1.5 + 1e-9


def test_single_pursuer_never_corners_a_faster_evader() -> None:
    w = World(WorldSpec(width=20, height=20, spawn_area=(1, 1, 19, 5),
                        evaders=(EvaderSpec(id="e", x=10, y=10, max_speed=1.5, flee_range=6.0),)), 0)
    w.add_robot(BodyRequest(robot="p"))
    mind, speeds, events = chase(w, 60.0)
    assert events == []
    assert mind > 0.8  # it slides along walls and leaves corners instead of being pinned
    assert np.mean(np.array(speeds) < 0.3) < 0.2


def test_surrounded_evader_is_captured_announced_and_removed() -> None:
    spec = WorldSpec(width=20, height=20, spawn_area=(1, 1, 19, 4), capture_radius=1.5, capture_count=3,
                     evaders=(EvaderSpec(id="e", x=10, y=10, flee_range=0.01),))  # a sitting evader
    w = World(spec, 1)
    spots = {f"p{i}": (10 + 1.0 * math.cos(a), 10 + 1.0 * math.sin(a))
             for i, a in enumerate((0.5, 0.5 + 2 * math.pi / 3, 0.5 + 4 * math.pi / 3))}
    for rid in spots:
        w.add_robot(BodyRequest(robot=rid))
    events = []
    for _ in range(60 * 20):
        b = bodies(w)
        for rid, (x, y) in spots.items():
            d = (x - b[rid].x, y - b[rid].y)
            n = math.hypot(*d)
            k = min(1.0, n) / max(n, 1e-9)
            w.set_command(rid, d[0] * k, d[1] * k)
        events += w.step()
        if events:
            break
    [ev] = events
    assert ev.name == "capture" and ev.subject == "e" and ev.robots == ("p0", "p1", "p2")
    assert "e" not in bodies(w) and w.evader_ids == []
    assert all(s.targets == () for s in w.sense())


def test_capture_rule_needs_enough_robots_and_no_gap_of_half_a_turn() -> None:
    e = np.array([50.0, 50.0])

    def ring(*deg: float, r: float = 1.0) -> np.ndarray:
        return np.array([[50 + r * math.cos(math.radians(a)), 50 + r * math.sin(math.radians(a))] for a in deg])

    assert capture_check(e, 0.3, ring(0, 120, 240), 1.5, 3, OPEN) == [0, 1, 2]
    assert capture_check(e, 0.3, ring(0, 60, 120), 1.5, 3, OPEN) is None  # all on one side
    assert capture_check(e, 0.3, ring(0, 120), 1.5, 3, OPEN) is None  # too few
    assert capture_check(e, 0.3, ring(0, 120, 240, r=2.0), 1.5, 3, OPEN) is None  # too far
    assert capture_check(e, 0.3, ring(0, 90, 170, 260), 1.5, 3, OPEN) == [0, 1, 2, 3]
    assert capture_check(e, 0.3, ring(10), 1.5, 1, OPEN) == [0]  # one catcher: proximity is enough


def test_walls_close_the_gap_in_a_corner() -> None:
    arena = StaticGeometry.build(20, 20, [], [])
    corner = np.array([0.6, 0.6])
    robots = np.array([[1.6, 0.6], [1.4, 1.4], [0.6, 1.6]])  # all on the open side
    assert capture_check(corner, 0.3, robots, 1.5, 3, arena) == [0, 1, 2]
    middle = np.array([10.0, 10.0])
    assert capture_check(middle, 0.3, robots - corner + middle, 1.5, 3, arena) is None
