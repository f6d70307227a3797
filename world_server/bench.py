"""World server benchmark: real-time factor of physics + sensing, without network.

Runs the work the world process does per simulated second (60 Hz physics,
20 Hz sensing with 8 rays for every robot, each Sensing encoded to bytes by
the driver's path :meth:`World.sense_encoded`, every robot's VelocityCommand
decoded by the driver's path :func:`world_server.wire.decode_command` and
applied each sensing tick), against a scripted
command source: each robot drives to seeded random waypoints. The command
source's own work (building and encoding the commands, what robot processes
would do) is not timed; nor is the network.

    python -m world_server.bench --robots 100,1000 --seconds 5 [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from schemas.codec import encode
from schemas.scenario import Circle, Rect, WorldSpec
from schemas.world import BodyRequest, VelocityCommand

from .physics import World
from .wire import decode_command

AREA_PER_ROBOT = 4.0  #: m^2, so density is the same at every robot count
AREA_PER_OBSTACLE = 100.0  #: m^2


def bench_spec(robots: int, seed: int = 0, max_neighbours: int | None = None) -> WorldSpec:
    """A square arena of ``AREA_PER_ROBOT`` m^2 per robot with seeded rect and circle obstacles."""
    side = max(10.0, math.sqrt(AREA_PER_ROBOT * robots))
    rng = np.random.default_rng(seed + 7919)
    cells = max(1, int(side * side / AREA_PER_OBSTACLE))
    per_row = max(1, int(math.sqrt(cells)))
    pitch = side / per_row
    obstacles: list[Rect | Circle] = []
    # One obstacle per grid cell, jittered inside it, so they never overlap each other.
    for k in range(per_row * per_row):
        cx, cy = (k % per_row + 0.5) * pitch, (k // per_row + 0.5) * pitch
        jx, jy = rng.uniform(-0.2, 0.2, 2) * pitch
        if k % 2 == 0:
            w, h = rng.uniform(0.8, 2.0, 2)
            obstacles.append(Rect(x=cx + jx, y=cy + jy, w=float(w), h=float(h)))
        else:
            obstacles.append(Circle(x=cx + jx, y=cy + jy, r=float(rng.uniform(0.4, 1.0))))
    extra = {} if max_neighbours is None else {"max_neighbours": max_neighbours}
    return WorldSpec(width=side, height=side, physics_hz=60.0, sensing_hz=20.0, rays=8,
                     obstacles=tuple(obstacles), **extra)


def bench_one(robots: int, sim_seconds: float = 5.0, seed: int = 0,
              max_neighbours: int | None = None) -> dict[str, float]:
    """Measure one robot count; see :func:`run_world_bench` for the fields."""
    spec = bench_spec(robots, seed, max_neighbours)
    world = World(spec, seed)
    ids = [f"r{i:04d}" for i in range(robots)]
    for rid in ids:
        world.add_robot(BodyRequest(robot=rid))
    rng = np.random.default_rng(seed)
    lo, hi = 1.0, spec.width - 1.0
    waypoints = rng.uniform(lo, hi, (robots, 2))
    steps = int(round(sim_seconds * spec.physics_hz))
    every = int(round(spec.physics_hz / spec.sensing_hz))
    wall = {"physics": 0.0, "sense": 0.0, "decode": 0.0, "apply": 0.0}
    cpu = dict(wall)
    ticks = sent_bytes = neighbours = 0

    def timed(part: str, fn):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall[part] += time.perf_counter() - w0
        cpu[part] += time.process_time() - c0
        return out

    for step in range(steps):
        timed("physics", world.step)
        if (step + 1) % every:
            continue
        sensed = timed("sense", world.sense_encoded)  # what the driver publishes: rays to bytes
        ticks += 1
        sent_bytes += sum(map(len, sensed.payloads))
        neighbours += sensed.neighbours
        # Scripted robots (untimed): head for the waypoint, pick a new one on arrival.
        pos = world.positions()  # no sensor faults here: the reported pose is the true one
        d = waypoints - pos
        dist = np.hypot(d[:, 0], d[:, 1])
        arrived = dist < 0.5
        waypoints[arrived] = rng.uniform(lo, hi, (int(arrived.sum()), 2))
        vel = d / np.maximum(dist, 1e-9)[:, None]
        raw = [encode(VelocityCommand(robot=rid, seq=ticks, vx=v[0], vy=v[1])) for rid, v in zip(ids, vel.tolist())]
        # The world's side of a command: decode it, then check and apply it.
        cmds = timed("decode", lambda: [decode_command(b) for b in raw])
        timed("apply", lambda: [world.set_command(r, vx, vy) for r, vx, vy in cmds])
    sim = steps * world.dt
    total, total_cpu = sum(wall.values()), sum(cpu.values())
    return {
        "real_time_factor": sim / total,
        "real_time_factor_cpu": sim / total_cpu,
        "real_time_factor_without_decode": sim / (total - wall["decode"]),
        "steps": steps,
        "wall_s": total,
        "cpu_s": total_cpu,
        "physics_ms_per_step": 1e3 * wall["physics"] / steps,
        "sense_ms_per_tick": 1e3 * wall["sense"] / max(ticks, 1),
        "decode_ms_per_tick": 1e3 * wall["decode"] / max(ticks, 1),
        "apply_ms_per_tick": 1e3 * wall["apply"] / max(ticks, 1),
        "neighbours_per_sensing": neighbours / max(ticks * robots, 1),
        "bytes_per_tick": sent_bytes / max(ticks, 1),
        "arena_m": spec.width,
        "obstacles": len(spec.obstacles),
    }


def run_world_bench(robot_counts: list[int], sim_seconds: float = 5.0, seed: int = 0,
                    max_neighbours: int | None = None) -> dict:
    """Real-time factor of the world server's work at each robot count.

    ``max_neighbours`` overrides the WorldSpec default (neighbours per sensing).
    ``real_time_factor`` is simulated seconds per wall second of the world's
    own work: physics steps, sensing (rays, neighbours, targets, messages) and
    encoding every Sensing, decoding and applying every command.
    ``real_time_factor_cpu`` divides by this process's CPU time instead (less
    sensitive to other load on a shared machine); ``..._without_decode``
    leaves out decoding the commands.

    Returns:
        ``{"config": {...}, "robots": {N: {"real_time_factor", "steps", "wall_s",
        "sense_ms_per_tick", "physics_ms_per_step", ...}}}``; times are wall
        clock, ``wall_s`` and ``cpu_s`` the timed world work only, s.
    """
    out: dict = {"config": {"physics_hz": 60.0, "sensing_hz": 20.0, "rays": 8, "sim_seconds": sim_seconds,
                            "seed": seed, "area_per_robot_m2": AREA_PER_ROBOT,
                            "max_neighbours": bench_spec(1, seed, max_neighbours).max_neighbours},
           "robots": {}}
    for n in robot_counts:
        out["robots"][n] = bench_one(n, sim_seconds, seed, max_neighbours)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m world_server.bench", description="world server real-time factor")
    p.add_argument("--robots", default="100,1000", help="comma-separated robot counts")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per count")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-neighbours", type=int, default=None, help="override WorldSpec.max_neighbours")
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    a = p.parse_args(argv)
    result = run_world_bench([int(x) for x in a.robots.split(",") if x], a.seconds, a.seed, a.max_neighbours)
    for n, r in result["robots"].items():
        print(f"{n:5d} robots: {r['real_time_factor']:6.2f}x real time ({r['real_time_factor_cpu']:.2f}x by CPU time,"
              f" {r['real_time_factor_without_decode']:.2f}x without command decoding)"
              f"  physics {r['physics_ms_per_step']:.3f} ms/step  sensing+encode {r['sense_ms_per_tick']:.2f} ms/tick"
              f"  commands {r['decode_ms_per_tick']:.2f}+{r['apply_ms_per_tick']:.2f} ms/tick"
              f"  ({r['neighbours_per_sensing']:.1f} neighbours, {r['bytes_per_tick'] / 1e3:.0f} kB per tick)")
    if a.json:
        a.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
