"""Formation latency: from a task submitted to every leaf subtask of its organisation confirmed.

A ``sweep`` of area ``4**depth * max_area_alone`` split in quadrants forms an
organisation of ``depth + 2`` levels: the society (level 0), the sweep's team
(level 1), ..., and the robots that sweep the leaves (level ``depth + 1``).
One round is timed from the society leader's ``goal_accepted`` event for the
task to the last ``confirmed`` event of a leaf subtask (ids
``<task>.<i>[.<j>...]`` with ``depth`` dots). Per level: level 1 from
``goal_accepted`` to the top task's ``confirmed``; level k > 1 from the last
``confirmed`` of level k - 1 to the last of level k.

Two drivers run the same core:

* real processes: N robot processes with fixed poses (``--fixed-pose``, no
  world: a leaf is done the moment it starts) against an embedded Zenoh
  router; wall-clock ``ts`` of their event files, read after they stop, beside
  the raw Zenoh floor for N measured in the same run (``hwrom.bench.floor``);
* :class:`~robot_agent.simnet.SimNet`: the simulated network with a manual
  clock, up to 1000 robots; latency in simulated milliseconds: the sim's
  delivery delays plus, in the charged rows (:func:`charged_simnet`), the CPU
  time each robot's handling of each delivery took on this machine.
"""

from __future__ import annotations

import math
import os
import random
import tempfile
import time
from collections import deque
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from hwrom_net.eventlog import read_run
from schemas import Norms, Task

#: m^2; the default of ``sweep``: an area up to this is swept by one robot
MAX_AREA = 64.0
#: ``--sim-robots`` above this use codec=False (encode/decode per delivery dominates otherwise)
SIM_CODEC_UP_TO = 200
#: norms of the real-process runs: generous deadlines so a loaded machine never closes a call
#: early (what is timed is every bidder answering, as in ``hwrom bench auction``)
BENCH_NORMS = Norms(cfp_timeout_s=5.0, award_timeout_s=5.0)


# --- the task and the reading of events (pure) ------------------------------------------------

def sweep_task(task_id: str, depth: int, max_area: float = MAX_AREA, origin: tuple[float, float] = (0.0, 0.0),
               reward: float = 16.0) -> Task:
    """A sweep that splits in quadrants ``depth`` times: ``4**depth`` leaves, ``depth + 2`` levels."""
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    side = math.sqrt(max_area) * 2 ** depth
    x0, y0 = origin
    return Task(id=task_id, kind="sweep", reward=reward,
                params={"x0": x0, "y0": y0, "x1": x0 + side, "y1": y0 + side, "max_area_alone": max_area,
                        "split": 4})


def depth_for(n: int, deepest: int = 6) -> int:
    """The deepest quadrant split whose tasks (every node of the tree) number at most a quarter
    of ``n``: 1 for N < 80, 2 below 336, 3 below 1360. A tree that needs most of the robots
    makes concurrent team calls fight over the same few free ones (declines, next-best awards),
    which is a different measurement."""
    d = 1
    while d < deepest and 4 * sum(4 ** k for k in range(1, d + 2)) <= n:
        d += 1
    return d


def _dots(task_id: str) -> int:
    return task_id.count(".")


def round_figures(events: Iterable[dict], task_id: str, depth: int, ts_key: str = "ts") -> dict | None:
    """Latency of one round from its events (any order, any robots): ``total_ms`` and
    ``levels_ms`` (one figure per level 1..depth+1), or None if the round is incomplete.

    ``events`` are dicts with ``name``, ``data`` and a time under ``ts_key`` (s).
    """
    accepted = None
    last: dict[int, float] = {}
    count: dict[int, int] = {}
    prefix = task_id + "."
    for e in events:
        d = e.get("data", {})
        t = e[ts_key]
        if e["name"] == "goal_accepted" and d.get("task") == task_id and d.get("team") == "society":
            accepted = t if accepted is None else min(accepted, t)
        elif e["name"] == "confirmed":
            tid = d.get("task", "")
            if tid == task_id or tid.startswith(prefix):
                k = _dots(tid) if tid != task_id else 0
                last[k] = max(last.get(k, t), t)
                count[k] = count.get(k, 0) + 1
    if accepted is None or any(count.get(k, 0) < (4 ** k if k else 1) for k in range(depth + 1)):
        return None
    marks = [accepted] + [last[k] for k in range(depth + 1)]
    return {"total_ms": (last[depth] - accepted) * 1e3,
            "levels_ms": [(b - a) * 1e3 for a, b in zip(marks, marks[1:])]}


def summarise_rounds(figs: list[dict], depth: int) -> dict:
    """``levels``, ``median_ms``, ``p99_ms``, ``rounds`` and per-level medians of complete rounds."""
    total = np.asarray([f["total_ms"] for f in figs], dtype=float)
    if total.size == 0:
        raise ValueError("no complete round to summarise")
    per_level = {}
    for k in range(depth + 1):
        arr = np.asarray([f["levels_ms"][k] for f in figs], dtype=float)
        per_level[str(k + 1)] = {"median_ms": round(float(np.median(arr)), 3),
                                 "p99_ms": round(float(np.percentile(arr, 99)), 3)}
    return {"levels": depth + 2, "median_ms": round(float(np.median(total)), 3),
            "p99_ms": round(float(np.percentile(total, 99)), 3), "rounds": int(total.size),
            "per_level": per_level}


# --- real processes ---------------------------------------------------------------------------

def real_rounds(endpoint: str, n: int, rounds: int, warmup: int, log_dir: Path, seed: int = 0,
                depth: int = 1, task_timeout_s: float = 60.0, start_timeout_s: float | None = None,
                on_ready: Callable[[list[int]], None] | None = None) -> dict:
    """Spawn ``n`` robots with fixed poses, submit one sweep after another; figures of each round.

    Returns ``{"figures": [...], "leader": id, "failed": [...]}``; processes are stopped by pid
    (ProcessGroup) before the event files are read. ``on_ready`` gets the robots' pids once all are up.

    Raises:
        RuntimeError: not every robot came up, no leader was elected, or a task did not finish.
    """
    from hwrom_net.keys import Keys
    from hwrom_net.transport import NetConfig, Transport
    from schemas.scenario import Scenario

    from hwrom.cli.client import SocietyClient
    from hwrom.cli.procs import ProcessGroup
    from hwrom.cli.run import RunOptions, robot_args, robot_ids

    society = f"form{n}-{os.getpid()}"
    sc = Scenario(society=society, robots=n, norms=BENCH_NORMS)
    rng = random.Random(seed)
    ids = robot_ids(n)
    opts = RunOptions(lease_ms=2000)
    start_timeout_s = 30.0 + 1.0 * n if start_timeout_s is None else start_timeout_s
    names = [f"f{i}" for i in range(warmup + rounds)]
    leader = None
    with ProcessGroup(log_dir) as group, Transport(NetConfig(connect=(endpoint,))) as t:
        client = SocietyClient(t, Keys(society), "bench-formation")
        for rid in ids:
            group.spawn(rid, robot_args(rid, sc, endpoint, log_dir, opts, (rng.uniform(0, 50), rng.uniform(0, 50))))
        up = client.wait_for(lambda: (len(client.alive_robots()) == n and client.leader is not None)
                             or bool(group.exited()), start_timeout_s, poll_s=0.2)
        if group.exited() or not up:
            raise RuntimeError(f"{len(client.alive_robots())} of {n} robots up, leader {client.leader}, "
                               f"exited {[p.name for p in group.exited()]} (logs in {log_dir})")
        if on_ready is not None:
            on_ready([p.popen.pid for p in group.procs])
        # every robot knows the others and the leader: let the election's traffic settle
        client.wait_for(lambda: False, 1.0)
        for name in names:
            track = client.submit(sweep_task(name, depth))
            if not client.wait_for(lambda: track.final, task_timeout_s, poll_s=0.01):
                raise RuntimeError(f"task {name} still {track.state} after {task_timeout_s} s")
            if track.state != "done":
                raise RuntimeError(f"task {name} {track.state}: {track.reason}")
        leader = client.leader
        group.stop_all()
    events = read_run(log_dir)
    figs, failed = [], []
    for name in names[warmup:]:
        f = round_figures(events, name, depth)
        (failed.append(name) if f is None else figs.append(f))
    return {"figures": figs, "leader": leader, "failed": failed}


def run_real(robot_counts: list[int], rounds: int = 20, warmup: int = 2, seed: int = 0, depth: int = 1,
             floor_rounds: int | None = None) -> dict:
    """Per N: levels, median_ms, p99_ms, rounds, per_level, floor_median_ms, ratio_per_level."""
    from .floor import measure_floor, summarise
    from hwrom_net.transport import EmbeddedRouter

    out: dict = {}
    floor_rounds = max(50, rounds) if floor_rounds is None else floor_rounds
    with EmbeddedRouter(lease_ms=2000) as router, tempfile.TemporaryDirectory(prefix="hwrom-formation-") as tmp:
        for n in robot_counts:
            t0 = time.monotonic()
            floor = summarise(measure_floor(router.endpoint, f"ffloor{n}-{os.getpid()}", n, floor_rounds,
                                            min(20, floor_rounds)))
            res = real_rounds(router.endpoint, n, rounds, warmup, Path(tmp) / f"n{n}", seed, depth)
            row = summarise_rounds(res["figures"], depth)
            row["floor_median_ms"] = round(floor["median_ms"], 3)
            row["floor_p99_ms"] = round(floor["p99_ms"], 3)
            row["ratio_per_level"] = round(row["median_ms"] / (row["levels"] - 1) / floor["median_ms"], 3)
            row["incomplete_rounds"] = res["failed"]
            row["wall_s"] = round(time.monotonic() - t0, 1)
            out[str(n)] = row
    return out


# --- simulated network ------------------------------------------------------------------------

def charged_simnet(seed: int, codec: bool):
    """A :class:`~robot_agent.simnet.SimNet` whose robots pay for their own computing.

    Each robot is one process with one loop: a delivery waits until its robot
    is free, and what the robot then does with it (decode, the core, and
    carrying out its effects, encodes included) takes the simulated time it
    took on this machine's wall clock, measured around the call. Sends leave
    when that work is done. A message broadcast to N robots is encoded once, as
    a real put is. Not charged: timers firing (heartbeats, deadlines) and the
    network itself (still ``Faults.delay`` per delivery). Sensitive to the
    machine's load, so not deterministic: the delay-only rows are.
    """
    from robot_agent.simnet import SimNet
    from schemas import decode, encode

    class ChargedSimNet(SimNet):
        def __init__(self) -> None:
            super().__init__(seed=seed, codec=codec)
            self.busy_until: dict[str, float] = {}
            self.queued: dict[str, deque] = {}  #: per robot: arrived, not yet handled (its process's queue)
            self.draining: set[str] = set()  #: robots with a drain scheduled
            self.charged_s = 0.0  #: total CPU charged, s
            self._last: tuple[object, bytes | None] = (None, None)

        def _deliver(self, sender: str, to: str, msg) -> None:  # SimNet's, with the robot's CPU charged
            f = self.faults
            if not self._reachable(sender, to) or self.rng.random() < f.drop:
                return
            copies = 2 if self.rng.random() < f.duplicate else 1
            if self._last[0] is msg:
                payload = self._last[1]
            else:
                payload = encode(msg) if self.codec else None
                self._last = (msg, payload)
            for _ in range(copies):
                delay = self.rng.uniform(*f.delay)
                self.at(self.now + delay, lambda payload=payload, msg=msg: self._arrive(sender, to, payload, msg))

        def _arrive(self, sender: str, to: str, payload: bytes | None, msg) -> None:
            self.queued.setdefault(to, deque()).append((sender, payload, msg))
            if to not in self.draining:
                self.draining.add(to)
                self.at(max(self.now, self.busy_until.get(to, 0.0)), lambda: self._drain(to))

        def _drain(self, to: str) -> None:
            """Handle the robot's oldest queued message, charging its CPU; then the next when it is free."""
            sender, payload, msg = self.queued[to].popleft()
            t0 = time.perf_counter()
            m = decode(payload) if payload is not None else msg
            r = self.robots.get(to)
            if to in self.clients:
                self.clients[to].append(m)
            elif r is not None and r.alive and self._reachable(sender, to):
                self.delivered += 1
                r.core.receive(m, self.now)
                start = self.now
                self.now = start + (time.perf_counter() - t0)  # its sends leave after the work
                self._after(to)
                used = time.perf_counter() - t0
                self.busy_until[to] = start + used
                self.charged_s += used
                self.now = start
            if self.queued[to]:
                self.at(max(self.now, self.busy_until.get(to, 0.0)), lambda: self._drain(to))
            else:
                self.draining.discard(to)

    return ChargedSimNet()


def sim_rounds(n: int, rounds: int, depth: int, seed: int = 0, codec: bool | None = None,
               area: float = 100.0, charge_cpu: bool = False) -> dict:
    """``n`` robots on a SimNet (default faults: no loss, per-delivery delay uniform in
    ``Faults.delay``); one sweep after another, each run until done. Figures in simulated ms.

    ``charge_cpu``: robots pay for their computing (:func:`charged_simnet`); otherwise
    only the network's delays take simulated time (deterministic for a seed).
    """
    from robot_agent.simnet import SimNet

    codec = n <= SIM_CODEC_UP_TO if codec is None else codec
    rng = random.Random(seed)
    net = charged_simnet(seed, codec) if charge_cpu else SimNet(seed=seed, codec=codec)
    wall0 = time.perf_counter()
    width = max(3, len(str(n)))
    for i in range(n):
        net.add_robot(f"r{i:0{width}d}", (rng.uniform(0, area), rng.uniform(0, area)))
    net.run_until(lambda: False, 1.0)  # hellos answered, one leader elected (grace 0.4 s + window)
    if len(net.leaders()) != 1:
        raise RuntimeError(f"{n} simulated robots: leaders {net.leaders()} after 1 s")
    boot_wall = time.perf_counter() - wall0
    figs, msgs, subtasks, declines = [], [], [], []
    nleaf = 4 ** depth
    for r in range(rounds):
        tid = f"s{r}"
        start, sent0 = len(net.log), net.sent
        seen = {"i": start, "leaves": 0}

        def leaves_in() -> bool:
            log = net.log
            for e in log[seen["i"]:]:
                if e.name == "confirmed" and _dots(e.data.get("task", "")) == depth \
                        and e.data["task"].startswith(tid + "."):
                    seen["leaves"] += 1
            seen["i"] = len(log)
            return seen["leaves"] >= nleaf

        net.submit(sweep_task(tid, depth))
        if not net.run_until(leaves_in, net.now + 60.0):
            raise RuntimeError(f"sim {n}: round {tid} formed {seen['leaves']} of {nleaf} leaves in 60 s")
        evs = [{"name": e.name, "data": e.data, "t": e.t} for e in net.log[start:]]
        f = round_figures(evs, tid, depth, ts_key="t")
        assert f is not None
        figs.append(f)
        msgs.append(net.sent - sent0)
        subtasks.append(sum(1 for e in evs if e["name"] == "confirmed"))
        declines.append(sum(1 for e in evs if e["name"] == "declined" and "manager" not in e["data"]
                            and "robot" in e["data"]))
        if not net.run_until(lambda: net.task_state(tid) in ("done", "failed"), net.now + 10_000.0):
            raise RuntimeError(f"sim {n}: {tid} not final")
        if net.task_state(tid) != "done":
            raise RuntimeError(f"sim {n}: {tid} failed")
        net.run_for(0.5)  # the last reports and rejects drain before the next round
    row = summarise_rounds(figs, depth)
    row["codec"] = codec
    row["messages_per_subtask"] = round(float(np.mean([m / s for m, s in zip(msgs, subtasks)])), 2)
    row["declines_per_round"] = round(float(np.mean(declines)), 2)
    row["boot_wall_s"] = round(boot_wall, 1)
    row["wall_s"] = round(time.perf_counter() - wall0, 1)
    row["cpu_charged"] = charge_cpu
    if charge_cpu:
        row["charged_cpu_s"] = round(net.charged_s, 3)
    return row


def run_sim(robot_counts: list[int], rounds: int = 5, seed: int = 0, big_rounds: int = 2,
            big_from: int = 500) -> dict:
    """Per simulated N: a sweep as deep as N allows (``depth_for``); ``big_rounds`` for N >= ``big_from``
    (each robot's start-up costs O(N) hellos, so 1000 robots take minutes of wall time).

    Each row is the run with every robot's CPU charged (:func:`charged_simnet`);
    below ``big_from`` the same seed also runs with delays only, in
    ``delay_only_median_ms`` / ``delay_only_p99_ms``.
    """
    from robot_agent.simnet import Faults

    out = {}
    for n in robot_counts:
        k = big_rounds if n >= big_from else rounds
        row = sim_rounds(n, k, depth_for(n), seed, charge_cpu=True)
        if n < big_from:
            plain = sim_rounds(n, k, depth_for(n), seed)
            row["delay_only_median_ms"], row["delay_only_p99_ms"] = plain["median_ms"], plain["p99_ms"]
        out[str(n)] = row
    f = Faults()
    return {"delay_model": f"every delivery delayed uniform({f.delay[0] * 1e3:g}, {f.delay[1] * 1e3:g}) ms, "
                           f"drawn per delivery (so reordered); no loss, no duplicates; each robot a single "
                           f"loop that charges the wall time its decode, core and encodes took here (queued "
                           f"while busy); timers fire uncharged. delay_only_*: the same without the CPU charge",
            "robots": out}


#: median ms from a task submitted to every leaf confirmed, 3 levels, by robot processes (issue 10)
GOAL_MS = {50: 50.0, 100: 100.0}


def run_formation_bench(real_counts: list[int], sim_counts: list[int], rounds: int = 20, seed: int = 0,
                        sim_rounds_n: int = 5) -> dict:
    """Both parts. Each real row of a count with a goal (``GOAL_MS``) says it (``goal_ms``) and whether its
    median met it (``meets_goal``)."""
    real = run_real(real_counts, rounds=rounds, seed=seed) if real_counts else {}
    for n, row in real.items():
        goal = GOAL_MS.get(int(n))
        row["goal_ms"] = goal
        row["meets_goal"] = None if goal is None else row["median_ms"] < goal
    sim = run_sim(sim_counts, rounds=sim_rounds_n, seed=seed) if sim_counts else {"robots": {}}
    load = os.getloadavg()
    return {
        "rounds": rounds, "seed": seed,
        "task": "sweep split=4, area 4**depth x max_area_alone (64 m^2): depth 1 -> 4 leaves, 3 levels",
        "measured": "society leader's goal_accepted -> last confirmed of a leaf subtask (wall ts across the "
                    "robots' event files; simulated clock in the sim)",
        "target_ratio_per_level": 3.0,
        "robots": real,
        "sim": sim,
        "cpus": os.cpu_count(), "load_avg_after": [round(x, 2) for x in load],
    }
