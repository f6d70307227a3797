"""World server benchmark: real-time factor of physics + sensing, without network.

Runs the work the world process does per simulated second (60 Hz physics,
20 Hz sensing with 8 rays for every robot, each Sensing encoded to bytes by
the driver's path, every robot's VelocityCommand
decoded by the driver's path :func:`world_server.wire.decode_command` and
applied each sensing tick), against a scripted
command source: each robot drives to seeded random waypoints. The command
source's own work (building and encoding the commands, what robot processes
would do) is not timed; nor is the network.

Each count runs twice in the same run: the World sensing every robot itself
(:meth:`World.sense_encoded`, the baseline), then with a sensing shard
process sensing part of the rows (:class:`world_server.shard.SensingShard`).
The targets of :data:`TARGETS` are judged on both and printed beside the
numbers; every sensing period's time is kept.

    python -m world_server.bench --robots 100,1000,5000 --seconds 5 [--json out.json]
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

from . import kernels
from .physics import World
from .shard import SensingShard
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


#: Real-time factor goals at these robot counts (issue 10): sensing at 20 Hz, 8 rays, 8 neighbours.
TARGETS = {1000: 5.0, 5000: 1.0}
CONFIGS = ("one_process", "sensing_shard")  #: how the sensing is done; see world_server.shard


def bench_one(robots: int, sim_seconds: float = 5.0, seed: int = 0, max_neighbours: int | None = None,
              shard: bool = False) -> dict:
    """Measure one robot count in one configuration; see :func:`run_world_bench` for the fields.

    With ``shard`` a :class:`~world_server.shard.SensingShard` process senses
    part of the rows each tick (stopped before this returns, even on error);
    its CPU time is counted in ``cpu_s``.
    """
    kernels.warm_up()  # compiling the ray kernel is not world work
    sensing_shard = SensingShard() if shard else None
    try:
        return _bench_one(robots, sim_seconds, seed, max_neighbours, sensing_shard)
    finally:
        if sensing_shard is not None:
            sensing_shard.close()


def _bench_one(robots: int, sim_seconds: float, seed: int, max_neighbours: int | None,
               sensing_shard: SensingShard | None) -> dict:
    spec = bench_spec(robots, seed, max_neighbours)
    world = World(spec, seed)
    ids = [f"r{i:04d}" for i in range(robots)]
    for rid in ids:
        world.add_robot(BodyRequest(robot=rid))
    if sensing_shard is None:
        sense = world.sense_encoded
    else:
        def sense():
            return sensing_shard.sense_encoded(world.sense_frame())
    rng = np.random.default_rng(seed)
    lo, hi = 1.0, spec.width - 1.0
    waypoints = rng.uniform(lo, hi, (robots, 2))
    steps = int(round(sim_seconds * spec.physics_hz))
    every = int(round(spec.physics_hz / spec.sensing_hz))
    wall = {"physics": 0.0, "sense": 0.0, "decode": 0.0, "apply": 0.0}
    cpu = dict(wall)
    ticks = sent_bytes = neighbours = 0
    tick_ms: list[float] = []  # every sensing period's world work, wall clock, slow ones included
    period_start = 0.0

    def timed(part: str, fn):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall[part] += time.perf_counter() - w0
        cpu[part] += time.process_time() - c0
        return out

    if sensing_shard is not None:
        sensing_shard.wait_ready()  # its start-up is not world work
    for step in range(steps):
        timed("physics", world.step)
        if (step + 1) % every:
            continue
        sensed = timed("sense", sense)  # what the driver publishes: rays to bytes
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
        done = sum(wall.values())
        tick_ms.append(1e3 * (done - period_start))
        period_start = done
    if sensing_shard is not None:
        cpu["sense"] += sensing_shard.cpu_s
    sim = steps * world.dt
    total, total_cpu = sum(wall.values()), sum(cpu.values())
    period_ms = 1e3 / spec.sensing_hz
    target = TARGETS.get(robots)
    out = {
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
        "tick_ms": tick_ms,
        "tick_ms_median": float(np.median(tick_ms)) if tick_ms else 0.0,
        "tick_ms_max": max(tick_ms, default=0.0),
        "ticks_over_real_time": sum(t > period_ms for t in tick_ms),
    }
    if sensing_shard is not None:
        out["main_share"] = sensing_shard.main_share
    if target is not None:
        out["target_real_time_factor"] = target
        out["ticks_over_target"] = sum(t > period_ms / target for t in tick_ms)
    return out


def run_world_bench(robot_counts: list[int], sim_seconds: float = 5.0, seed: int = 0,
                    max_neighbours: int | None = None, configs: tuple[str, ...] = CONFIGS) -> dict:
    """Real-time factor of the world server's work at each robot count, one process against a sensing shard.

    ``max_neighbours`` overrides the WorldSpec default (neighbours per sensing).
    ``real_time_factor`` is simulated seconds per wall second of the world's
    own work: physics steps, sensing (rays, neighbours, targets, messages) and
    encoding every Sensing, decoding and applying every command.
    ``real_time_factor_cpu`` divides by CPU time instead (this process's and
    the shard's: less sensitive to other load on a shared machine, and it
    shows what the second process costs); ``..._without_decode`` leaves out
    decoding the commands. Every count runs in each of ``configs``
    (``"one_process"``: the World senses every robot; ``"sensing_shard"``:
    a :class:`~world_server.shard.SensingShard` senses part of them), one
    after the other in the same run, the baseline first.

    Returns:
        ``{"config": {...}, "targets": {N: factor}, "robots": {N: {...}}}``.
        Each ``robots[N]`` holds the fields of the first of ``configs`` (by
        default ``one_process``: what the world server does without
        ``--sensing-shard``) plus ``configs``: every configuration's fields;
        ``sensing_shard_real_time_factor``, ``sensing_shard_speedup`` and
        ``sensing_shard_target_met`` when the shard ran too;
        ``target_real_time_factor`` and ``target_met`` (in every
        configuration) where :data:`TARGETS` sets a goal. ``tick_ms`` keeps every sensing period's
        wall time; ``ticks_over_real_time`` and ``ticks_over_target`` count the
        periods slower than ``1/sensing_hz`` and than ``1/(sensing_hz x target)``.
        Times are wall clock, ``wall_s`` and ``cpu_s`` the timed world work only, s.
    """
    unknown = [c for c in configs if c not in CONFIGS]
    if unknown or not configs:
        raise ValueError(f"configs must be among {CONFIGS}, got {configs}")
    out: dict = {"config": {"physics_hz": 60.0, "sensing_hz": 20.0, "rays": 8, "sim_seconds": sim_seconds,
                            "seed": seed, "area_per_robot_m2": AREA_PER_ROBOT, "configs": list(configs),
                            "max_neighbours": bench_spec(1, seed, max_neighbours).max_neighbours},
           "targets": {n: TARGETS[n] for n in robot_counts if n in TARGETS},
           "robots": {}}
    for n in robot_counts:
        runs = {c: bench_one(n, sim_seconds, seed, max_neighbours, shard=(c == "sensing_shard")) for c in configs}
        for r in runs.values():
            if "target_real_time_factor" in r:
                r["target_met"] = r["real_time_factor"] >= r["target_real_time_factor"]
        headline = configs[0]
        row = {**runs[headline], "headline_config": headline, "configs": runs}
        if "sensing_shard" in runs and headline != "sensing_shard":
            shard_rtf = runs["sensing_shard"]["real_time_factor"]
            row["sensing_shard_real_time_factor"] = shard_rtf
            row["sensing_shard_speedup"] = shard_rtf / row["real_time_factor"]
            if "target_met" in runs["sensing_shard"]:
                row["sensing_shard_target_met"] = runs["sensing_shard"]["target_met"]
        out["robots"][n] = row
    return out


def report_lines(result: dict) -> list[str]:
    """The result as text: one line per count and configuration, and each target with met / not met."""
    lines = []
    for n, row in result["robots"].items():
        for name, r in row["configs"].items():
            lines.append(
                f"{n:5d} robots, {name:13s}: {r['real_time_factor']:6.2f}x real time"
                f" ({r['real_time_factor_cpu']:.2f}x by CPU time, {r['real_time_factor_without_decode']:.2f}x without"
                f" command decoding)  physics {r['physics_ms_per_step']:.3f} ms/step"
                f"  sensing+encode {r['sense_ms_per_tick']:.2f} ms/tick"
                f"  commands {r['decode_ms_per_tick']:.2f}+{r['apply_ms_per_tick']:.2f} ms/tick"
                f"  tick median {r['tick_ms_median']:.1f} ms, max {r['tick_ms_max']:.1f} ms,"
                f" {r['ticks_over_real_time']}/{len(r['tick_ms'])} over real time"
                f"  ({r['neighbours_per_sensing']:.1f} neighbours, {r['bytes_per_tick'] / 1e3:.0f} kB per tick)")
        for name, r in row["configs"].items():
            if "target_met" in r:
                lines.append(
                    f"{n:5d} robots, {name:13s}: target >= {r['target_real_time_factor']:g}x real time:"
                    f" {r['real_time_factor']:.2f}x, {'met' if r['target_met'] else 'NOT MET'};"
                    f" {r['ticks_over_target']}/{len(r['tick_ms'])} sensing periods slower than the target's pace")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m world_server.bench", description="world server real-time factor")
    p.add_argument("--robots", default="100,1000", help="comma-separated robot counts")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per count")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-neighbours", type=int, default=None, help="override WorldSpec.max_neighbours")
    p.add_argument("--configs", default=",".join(CONFIGS), help=f"comma-separated, among {','.join(CONFIGS)}")
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    a = p.parse_args(argv)
    try:
        counts = [int(x) for x in a.robots.split(",") if x]
        result = run_world_bench(counts, a.seconds, a.seed, a.max_neighbours,
                                 tuple(c for c in a.configs.split(",") if c))
    except ValueError as exc:
        p.error(str(exc))
    print("\n".join(report_lines(result)))
    if a.json:
        a.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
