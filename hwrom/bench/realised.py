"""Allocation quality on what robots actually do: realised travel times in the world's physics.

The other quality classes compare the core's awards with an optimum of the same
cost model the bids come from (``route_time``), so one level is exact by
construction. Here, on seeded ``visit`` instances in an arena with obstacles:

* ``predicted[i, j]``: robot i's bid for visit j (``route_time`` from its pose,
  the kind's cost model, the price the real contractor sends);
* ``realised[i, j]``: the seconds robot i really needs to reach visit j, alone,
  in the world server's physics (:class:`world_server.physics.World`, pymunk
  contacts), steered by the robot's own :class:`robot_agent.control.Controller`
  on 20 Hz sensing with range rays, as the agent does; a drive that has not
  arrived after ``3 * predicted + 10`` s is cut there and counted in ``cut``.

Then per instance: the core's awards (the real manager and contractors of one
call, :func:`hwrom.bench.quality.core_single_call`) cost ``realised`` of the pairs
they chose; the ratio is that over the optimum of the ``realised`` matrix
(scipy, independent of the product's solver). The baseline (sequential
single-item auctions on the bids) is scored the same way. The cost model's
error is ``(predicted - realised) / realised`` over every (robot, visit) pair.
Everything runs in this process, in simulated time: deterministic for a seed.
"""

from __future__ import annotations

import random

import numpy as np

from robot_agent.control import Controller
from schemas import BodyRequest, Motion, Task
from world_server.bench import bench_spec
from world_server.physics import World

from .quality import core_single_call, optimal_cost, travel_matrix

MOTION = Motion()
ARENA_ROBOTS = 225  #: bench_spec sized for this many robots: a 30 m square with 9 obstacles


def drive_time(spec, seed: int, pose: tuple[float, float], goal: tuple[float, float], limit_s: float
               ) -> tuple[float, bool]:
    """(seconds until the controller says arrived, arrived?) for one robot alone, cut at ``limit_s``.

    Raises:
        world_server.physics.BodyRejected: ``pose`` is not free.
    """
    world = World(spec, seed=seed)
    world.add_robot(BodyRequest(robot="driver", motion=MOTION, at=pose))
    ctl = Controller(MOTION)
    steps_per_sense = max(1, round(spec.physics_hz / spec.sensing_hz))
    while world.t < limit_s:
        cmd = ctl.command(world.sense(["driver"])[0], goal)
        if cmd.arrived:
            return world.t, True
        world.set_command("driver", cmd.vx, cmd.vy)
        for _ in range(steps_per_sense):
            world.step()
    return limit_s, False


def free_points(spec, seed: int, count: int) -> list[tuple[float, float]]:
    """``count`` seeded places where a robot body fits (the world's own spawn rule)."""
    world = World(spec, seed=seed)
    return [world.add_robot(BodyRequest(robot=f"p{i}", motion=MOTION)) for i in range(count)]


def realised_instance(seed: int, n: int, k: int) -> dict:
    """One instance: ``n`` robots, ``k`` visits in the obstacle arena of ``bench_spec``."""
    spec = bench_spec(ARENA_ROBOTS, seed)
    points = free_points(spec, seed, n + k)
    rng = random.Random(seed)
    rng.shuffle(points)
    poses, goals = points[:n], points[n:]
    tasks = [Task(id=f"v{j:03d}", kind="visit", params={"x": gx, "y": gy}) for j, (gx, gy) in enumerate(goals)]
    predicted = travel_matrix(poses, tasks)
    realised = np.zeros_like(predicted)
    cut = 0
    for i, pose in enumerate(poses):
        for j, goal in enumerate(goals):
            realised[i, j], arrived = drive_time(spec, seed, pose, goal, 3.0 * predicted[i, j] + 10.0)
            cut += not arrived
    awards = core_single_call(poses, tasks)
    index = {f"q{i:03d}": i for i in range(n)}
    core = sum(realised[index[robot], int(tid[1:])] for tid, (robot, _) in awards.items())
    free, base = set(range(n)), 0.0
    for j in range(k):  # sequential single-item auctions on the bids, scored on what they then take
        r = min(free, key=lambda i: (predicted[i, j], i))
        free.discard(r)
        base += realised[r, j]
    opt = optimal_cost(realised)
    err = (predicted - realised) / realised
    return {"seed": seed, "robots": n, "tasks": k, "core": float(core), "optimal": opt, "ratio": float(core / opt),
            "baseline": float(base / opt), "cut": cut, "model_error": err.ravel().tolist()}


def realised_class(instances: int, seed: int) -> dict:
    """``instances`` seeded instances (4 to 8 robots, 2 to 5 visits): ratios and the cost model's error."""
    rng = random.Random(seed)
    rows = []
    for i in range(instances):
        n = rng.randint(4, 8)
        rows.append(realised_instance(seed * 100_003 + i, n, rng.randint(2, min(5, n))))
    ratios = [r["ratio"] for r in rows]
    base = [r["baseline"] for r in rows]
    err = np.asarray([e for r in rows for e in r["model_error"]])

    def stats(xs: list[float]) -> dict:
        return {"ratio_mean": round(float(np.mean(xs)), 6), "ratio_worst": round(float(np.max(xs)), 6),
                "ratio_best": round(float(np.min(xs)), 6)}

    return {"instances": len(rows), **stats(ratios), "target": 1.0, "baseline": stats(base),
            "cut_drives": sum(r["cut"] for r in rows), "drives": int(err.size),
            "cost_model_error": {
                "mean": round(float(err.mean()), 4), "mean_abs": round(float(np.abs(err).mean()), 4),
                "p5": round(float(np.percentile(err, 5)), 4), "p95": round(float(np.percentile(err, 95)), 4),
                "worst_under": round(float(err.min()), 4), "worst_over": round(float(err.max()), 4),
                "meaning": "(predicted - realised) / realised; negative: the bid promised less time than the "
                           "drive took"},
            "instances_detail": [{k: v for k, v in r.items() if k != "model_error"} for r in rows]}
