"""A society at scale: N robot processes and one world join one society and sweep an area sized to N.

Each N is one real run (:func:`hwrom.cli.run.run_scenario`, as ``hwrom up`` runs it: an
embedded router, the world server, N robots forked from the fork server unless ``spawn`` says
``exec``). The sweep splits in quadrants :func:`~hwrom.bench.formation.depth_for` times, so
its organisation names at most a quarter of the robots; the world is large enough that robots
do not start on top of each other (``SPACE_PER_ROBOT_M2`` each).

Per N, from the run's own evidence:

* ``join_ms``: every robot's ``started`` event (its session and liveliness token are up)
  from one common start, the moment before the run began to spawn: p50, p99, max;
* ``formation_ms``: from the society leader's ``goal_accepted`` to the last leaf's
  ``confirmed`` (:func:`~hwrom.bench.formation.round_figures`), and the makespan to ``done``;
* ``messages_per_subtask``: every message the robots sent in the whole run (their own
  counters) per allocated subtask (``confirmed`` events), and the same for deliveries is
  not measured here (``hwrom bench quality`` counts them on the simulated network);
* ``pss_mb`` / ``uss_mb`` per robot, sampled while the sweep's last part is done (the
  run's ``tick``, before any process stops);
* ``harness_cpu_s``: CPU seconds of this process (the embedded router and the run's
  client: an upper bound on the router's), and per second of the run;
* ``world_rtf``: the world's simulated seconds per wall second from its first snapshot to
  its last (the world paces itself at real time: 1.0 means it kept up).
"""

from __future__ import annotations

import math
import resource
import time
from pathlib import Path

import numpy as np

from hwrom.cli.run import RunOptions, run_scenario
from hwrom_net.eventlog import read_run
from schemas import Norms
from schemas.scenario import Scenario, WorldSpec

from .formation import depth_for, round_figures, sweep_task
from .startup import memory_detail

SPACE_PER_ROBOT_M2 = 9.0  #: world area per robot, m^2, so that bodies start apart
TASK_ID = "area"
MESSAGE_TARGET = 12.0  #: messages per allocated subtask (issue 25)


def scale_scenario(n: int, seed: int = 0) -> Scenario:
    """A sweep sized to ``n`` robots in a world large enough for them (see the module's doc)."""
    depth = depth_for(n)
    task = sweep_task(TASK_ID, depth)
    sweep_side = task.params["x1"] - task.params["x0"]
    side = float(math.ceil(max(sweep_side + 2.0, math.sqrt(n * SPACE_PER_ROBOT_M2))))
    offset = (side - sweep_side) / 2.0
    task = sweep_task(TASK_ID, depth, origin=(offset, offset))
    world = WorldSpec(width=side, height=side, spawn_area=(0.5, 0.5, side - 0.5, side - 0.5))
    return Scenario(name=f"scale-{n}", society=f"scale{n}", seed=seed, timeout_s=120.0 + 0.5 * n, robots=n,
                    world=world, norms=Norms(cfp_timeout_s=2.0, award_timeout_s=5.0), tasks=(task,))


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _pct(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 1) if values else float("nan")


def figures(events: list[dict], start_ts: float, robots: list[str], depth: int, report: dict) -> dict:
    """The run's figures from its merged events and report (pure: see the module's doc)."""
    started = {e["robot"]: e["ts"] for e in events if e["name"] == "started" and e["robot"] in set(robots)}
    join = sorted((ts - start_ts) * 1e3 for ts in started.values())
    form = round_figures(events, TASK_ID, depth)
    confirmed = {e["data"].get("task") for e in events if e["name"] == "confirmed"}
    accepted = [e["ts"] for e in events if e["name"] == "goal_accepted" and e["data"].get("task") == TASK_ID]
    done = [e["ts"] for e in events if e["name"] == "done" and e["data"].get("task") == TASK_ID]
    sent = report["messages"]["sent_total"]
    world = [e for e in events if e["robot"] == "world" and e["name"] == "trace"]
    rtf = None
    if len(world) >= 2 and "t" in world[0].get("data", {}):
        sim = world[-1]["data"]["t"] - world[0]["data"]["t"]
        wall = world[-1]["ts"] - world[0]["ts"]
        rtf = round(sim / wall, 3) if wall > 0 else None
    return {
        "joined": len(started), "join_p50_ms": _pct(join, 50), "join_p99_ms": _pct(join, 99),
        "join_max_ms": round(join[-1], 1) if join else None, "join_ms": [round(x, 1) for x in join],
        "formation_ms": round(form["total_ms"], 1) if form else None,
        "formation_levels_ms": [round(x, 1) for x in form["levels_ms"]] if form else None,
        "makespan_s": round(min(done) - min(accepted), 2) if done and accepted else None,
        "subtasks": len(confirmed), "messages_sent": sent,
        "messages_per_subtask": round(sent / len(confirmed), 2) if confirmed else None,
        "world_rtf": rtf,
    }


def run_one(n: int, runs_dir: Path, seed: int = 0, spawn: str | None = None) -> dict:
    """One run of ``n`` robots; its figures, memory and CPU (see the module's doc)."""
    sc = scale_scenario(n, seed)
    depth = depth_for(n)
    memory: list[dict] = []

    def tick(client, group, run_dir, ending: bool = False) -> None:
        track = client.tracks.get(TASK_ID)
        if memory or not (ending or (track is not None and track.final)):
            return
        for p in group.procs:
            if p.name.startswith("r") and p.alive():
                try:
                    memory.append(memory_detail(p.popen.pid))
                except OSError:
                    pass

    opts = RunOptions(runs_dir=runs_dir, start_timeout_s=60.0 + 0.2 * n, spawn=spawn)
    cpu0, start = _cpu_s(), time.time()
    report = run_scenario(sc, opts, tick=tick)
    cpu = _cpu_s() - cpu0
    events = read_run(Path(report["run_dir"]))
    robots = [f"r{i:0{max(2, len(str(n)))}d}" for i in range(1, n + 1)]
    out = figures(events, start, robots, depth, report)
    out.update({
        "robots": n, "depth": depth, "result": report["result"], "reason": report["reason"],
        "duration_s": report["duration_s"], "run_dir": report["run_dir"],
        "spawn": spawn or "default",
        "pss_mb_median": round(float(np.median([m["pss_mb"] for m in memory])), 2) if memory else None,
        "uss_mb_median": round(float(np.median([m["uss_mb"] for m in memory])), 2) if memory else None,
        "pss_mb_max": max((m["pss_mb"] for m in memory), default=None), "memory_samples": len(memory),
        "harness_cpu_s": round(cpu, 2), "harness_cpu_per_s": round(cpu / report["duration_s"], 3),
        "messages_met": (out["messages_per_subtask"] or math.inf) <= MESSAGE_TARGET,
    })
    return out


def run_scale_bench(counts: list[int], runs_dir: Path, seed: int = 0, spawn: str | None = None) -> dict:
    """Every N in ``counts``, one after the other; a failed run is kept with its reason."""
    return {"targets": {"pss_mb": 10.0, "join_p99_ms": 2000.0, "messages_per_subtask": MESSAGE_TARGET},
            "robots": {str(n): run_one(n, runs_dir, seed, spawn) for n in counts}}
