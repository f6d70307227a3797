"""Capture quality: how long a ring of pursuers takes to catch an evader, in-process: ``hwrom bench capture``.

Each sample is one chase: ``pursuers`` robots from seeded scattered starts in the scenario's
spawn area after one of its evaders, each driven by the agent's own
:class:`~robot_agent.body.BodyExecutor` (the ``encircle`` kind's steering) against the world's
physics, evader policy and capture rule (:class:`world_server.World`), with no network: team-mates
share sightings at once, as the cores do. Time is the world's simulated time, so a chase is
deterministic in its seed and no machine's load moves it.

The baseline of the same chase is its travel floor: the slowest pursuer's straight drive to the
evader's start at full speed (an evader that never moved would be caught no sooner). Every sample
is kept, the uncaught ones too (``None``), with how many took more than twice the evader's median.
"""

from __future__ import annotations

import math
import random
import statistics
import time

from robot_agent.body import BodyExecutor
from robot_agent.kinds import kind_of
from schemas import CooperativeRobot, Interface, Task
from schemas.scenario import Scenario
from schemas.world import BodyRequest
from world_server import World

SENSE_EVERY = 3  #: physics steps per sensing (60 Hz physics, 20 Hz sensing, as the world server runs them)
SPAWN_CLEARANCE_M = 0.8  #: starts at least this far apart


def slots(sc: Scenario, target: str, x: float, y: float, known_map: bool = True) -> list[Task]:
    """The ``encircle`` slots of a capture of ``target`` at (``x``, ``y``), planned by the ``capture`` kind,
    with the arena's walls known (``known_map``) as a scenario's robots know them."""
    w = sc.world
    task = Task(id="c", kind="capture", params={
        "target": target, "x": x, "y": y, "pursuers": w.capture_count, "ring_m": 1.0,
        **({"bounds": [0.0, 0.0, w.width, w.height]} if known_map else {})})
    return list(kind_of(task).plan(task, None).subtasks)


def chase(sc: Scenario, evader: int, seed: int, seconds: float = 120.0) -> dict:
    """One chase of ``sc``'s evader number ``evader`` from the starts drawn by ``seed``: ``captured_s`` (the
    world's simulated time, or None if not caught within ``seconds``) and ``floor_s`` (the travel floor)."""
    ev = sc.world.evaders[evader]
    world = World(sc.world.model_copy(update={"evaders": (ev,)}), seed)
    motion = sc.profile.capability.motion
    rng = random.Random(seed * 7 + evader)
    x0, y0, x1, y1 = sc.world.spawn_area
    bodies: dict[str, BodyExecutor] = {}
    starts = []
    for k, sub in enumerate(slots(sc, ev.id, ev.x, ev.y)):
        while True:
            at = (rng.uniform(x0 + 1.0, x1), rng.uniform(y0 + 1.0, y1 - 1.0))
            if all(math.dist(at, (b.x, b.y)) > SPAWN_CLEARANCE_M for b in world.snapshot().bodies):
                break
        starts.append(at)
        world.add_robot(BodyRequest(robot=f"p{k}", motion=motion, sensing_range=sc.profile.capability.sensing_range,
                                    at=at))
        profile = CooperativeRobot(id=f"p{k}", capability=sc.profile.capability, interface=Interface(key_prefix="b"))
        bodies[f"p{k}"] = BodyExecutor(profile)
        if bodies[f"p{k}"].execute(sub) is not None:
            raise RuntimeError(f"the body refused {sub.id}")
    floor_s = max(math.dist(a, (ev.x, ev.y)) for a in starts) / motion.max_speed
    sightings: dict[str, tuple[float, float, float, float, float]] = {}
    captured = None
    for step in range(int(seconds / world.dt)):
        if step % SENSE_EVERY == 0:
            sensed = world.sense(list(bodies))
            for s in sensed:  # team-mates share sightings: anyone who sees it tells the others
                for t in s.targets:
                    sightings[t.id] = (t.x, t.y, t.vx, t.vy, world.t)
            for s in sensed:
                out = bodies[s.robot].step(s, sightings, world.t)
                if out.finished is not None:
                    raise RuntimeError(f"{s.robot} finished by itself ({out.finished}): only the world's capture ends it")
                if out.velocity is not None:
                    world.set_command(s.robot, *out.velocity)
        if world.step():
            captured = round(world.t, 3)
            break
    return {"seed": seed, "captured_s": captured, "floor_s": round(floor_s, 3)}


def _row(samples: list[dict]) -> dict:
    times = [s["captured_s"] for s in samples if s["captured_s"] is not None]
    ratios = [s["captured_s"] / s["floor_s"] for s in samples if s["captured_s"] is not None]
    med = statistics.median(times) if times else None
    ordered = sorted(times)
    return {
        "chases": len(samples), "captured": len(times), "uncaught": len(samples) - len(times),
        "median_s": round(med, 3) if med is not None else None,
        "p90_s": ordered[min(len(ordered) - 1, int(0.9 * len(ordered)))] if ordered else None,
        "max_s": ordered[-1] if ordered else None,
        "over_2x_median": sum(t > 2 * med for t in times) if med is not None else 0,
        "ratio_to_floor_median": round(statistics.median(ratios), 3) if ratios else None,
        "samples": samples,
    }


def run_capture_bench(sc: Scenario, seeds: range, seconds: float = 120.0, say=lambda line: None) -> dict:
    """Every evader of ``sc`` chased from each seed's starts (see the module doc); per evader and over all."""
    out: dict[str, dict] = {}
    every: list[dict] = []
    t0 = time.monotonic()
    for i, ev in enumerate(sc.world.evaders):
        samples = [chase(sc, i, s, seconds) for s in seeds]
        every += samples
        out[ev.id] = _row(samples)
        row = out[ev.id]
        say(f"{ev.id}: {row['captured']}/{row['chases']} caught, median {row['median_s']} s, "
            f"p90 {row['p90_s']} s, max {row['max_s']} s, {row['over_2x_median']} over 2x the median")
    total = _row(every)
    total.pop("samples")
    return {"scenario": sc.name, "seeds": [seeds.start, seeds.stop - 1], "seconds": seconds,
            "pursuers": sc.world.capture_count, "evaders": out, "all": total,
            "wall_s": round(time.monotonic() - t0, 1),
            "time": "the world's simulated seconds from the start to the world's capture"}
