"""Auction latency between real robot processes, beside the raw Zenoh floor of the same run.

One auction round is timed inside the manager (the society leader) from the
call for proposals it sends to the moment every bid or refusal is in and the
award goes out. The floor is one publish to N responder processes that each
decode the same call for proposals and reply (``bench.floor``).
"""

from __future__ import annotations

import json
import random
import tempfile
from pathlib import Path

import numpy as np

from .floor import measure_floor, summarise
from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, NetConfig, Transport
from schemas import Norms, Task
from schemas.scenario import Scenario

from hwrom_cli.client import SocietyClient
from hwrom_cli.procs import ProcessGroup
from hwrom_cli.run import RunOptions, robot_args, robot_ids


def _auction_samples(endpoint: str, n: int, rounds: int, warmup: int, log_dir: Path, seed: int) -> list[float]:
    """Run ``n`` contractors plus a leader with fixed poses; submit tasks one after another."""
    society = f"bench{n}"
    sc = Scenario(society=society, robots=n + 1, norms=Norms(cfp_timeout_s=5.0, award_timeout_s=5.0))
    keys = Keys(society)
    rng = random.Random(seed)
    ids = robot_ids(n + 1)
    opts = RunOptions(lease_ms=2000)
    with ProcessGroup(log_dir) as group, Transport(NetConfig(connect=(endpoint,))) as t:
        client = SocietyClient(t, keys, "bench")
        for rid in ids:
            group.spawn(rid, robot_args(rid, sc, endpoint, log_dir, opts, (rng.uniform(0, 50), rng.uniform(0, 50))))
        start_s = 30.0 + 1.0 * len(ids)  # spawning is CPU-bound: about 0.1 s of CPU per process, more under load
        if not client.wait_for(lambda: len(client.alive_robots()) == len(ids), start_s, poll_s=0.5):
            raise RuntimeError(f"only {len(client.alive_robots())} of {len(ids)} robots came up")
        for i in range(warmup + rounds):
            track = client.submit(Task(id=f"b{i}", kind="visit", params={"x": rng.uniform(0, 50), "y": rng.uniform(0, 50)}))
            if not client.wait_for(lambda: track.final, 30):
                raise RuntimeError(f"task b{i} still {track.state} after 30 s")
        leader = client.leader
        group.stop_all()
    samples = []
    for line in (log_dir / f"{leader}.events.jsonl").read_text().splitlines():
        ev = json.loads(line)
        d = ev["data"]
        if ev["name"] == "auction_closed" and d["missing"] == 0 and d["bids"] + d["refusals"] == n + 1:
            samples.append(d["ms"])
    return samples[warmup:]


def run_auction_bench(robot_counts: list[int], rounds: int = 200, warmup: int = 20, seed: int = 0) -> dict:
    """For each N: ``median_ms``, ``p99_ms`` of an auction round, ``floor_median_ms``, and ``ratio``."""
    out: dict = {"rounds": rounds, "robots": {}}
    with EmbeddedRouter(lease_ms=2000) as router, tempfile.TemporaryDirectory(prefix="hwrom-bench-") as tmp:
        for n in robot_counts:
            floor = summarise(measure_floor(router.endpoint, f"floor{n}", n, rounds, warmup))
            samples = _auction_samples(router.endpoint, n, rounds, warmup, Path(tmp) / f"n{n}", seed)
            arr = np.asarray(samples)
            median, p99 = float(np.median(arr)), float(np.percentile(arr, 99))
            out["robots"][str(n)] = {
                "median_ms": round(median, 3), "p99_ms": round(p99, 3), "samples": len(samples),
                "floor_median_ms": round(floor["median_ms"], 3), "floor_p99_ms": round(floor["p99_ms"], 3),
                "ratio": round(median / floor["median_ms"], 3),
            }
    return out
