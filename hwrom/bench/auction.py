"""Auction latency between real robot processes, beside the raw Zenoh floor, interleaved in one run.

What is timed, on the wall clock of the manager's process (``time.perf_counter``):
a round starts when the society leader's call for proposals is handed to
Zenoh and ends when the put of its award returns (the agent stamps both: its
``published`` events). That is what the core's own ``auction_closed`` event
cannot show: it is recorded before the award goes out. The harness cannot see
either moment without adding a subscriber to every inbox, which would put one
more hop into every round, so the leader stamps them and the harness reads its
event file after the run.

Every round is kept: one that closed at its deadline (the leader's
``auction_closed`` has ``missing`` > 0) is counted in ``at_deadline`` and keeps
its slow time. The floor (``hwrom.bench.floor``: one publish to N responder
processes that decode the same call and reply) runs in the same run, one floor
round before each product round, so that whatever loads the machine loads
both; floor rounds that lost a reply are counted in ``floor_missed``.
``repeats`` fresh sets of processes give the spread of the ratio.
"""

from __future__ import annotations

import contextlib
import json
import random
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from hwrom.cli.client import SocietyClient
from hwrom.cli.procs import ProcessGroup
from hwrom.cli.run import RunOptions, robot_args, robot_ids
from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, NetConfig, Transport
from schemas import Norms, Task
from schemas.scenario import Scenario

from .floor import FloorRig

if TYPE_CHECKING:
    from hwrom.secure.run import SecureRun
from .viewer_arm import GOAL as VIEWER_GOAL, AttachedViewer, viewer_effect

SECURE_GOAL = 1.2  #: a secured round's median at most this times the plain one's (issue 24)

#: generous deadlines: a round that still closes at one is counted, never dropped
BENCH_NORMS = Norms(cfp_timeout_s=5.0, award_timeout_s=5.0)
TARGET_RATIO = 2.0
SETTLE_S = 0.01  #: s pumped after every round, so one round's trailing messages do not land in the next


# --- reading the rounds from the events (pure) -------------------------------------------------

def read_rounds(event_lines: Iterable[str], task_ids: Iterable[str]) -> dict[str, dict]:
    """Per task id: ``ms`` from its first call leaving to its award published, and how it closed.

    ``event_lines`` are JSON event lines of any robots (order irrelevant);
    ``published`` events carry ``sent_at`` / ``out_at`` (perf_counter seconds of
    the process that put the message). A task gets ``ms`` None if no award for
    it was published by the process that called for it. A manager that awards a
    task to itself publishes nothing (the award is handled in-process): its round
    ends when the close is carried out (``auction_closed``'s ``closed_at``) and
    ``self_awarded`` is true. ``auctions`` counts the
    calls it took; ``at_deadline`` is true if any of them closed with a bidder
    missing; ``core_ms`` is what the manager's ``auction_closed`` said of the
    last of its calls.
    """
    wanted = set(task_ids)
    first_call: dict[str, tuple[str, float]] = {}  # task -> (robot, sent_at)
    award: dict[str, tuple[str, float]] = {}
    auctions_of: dict[str, list[tuple[float, str]]] = {t: [] for t in wanted}  # (sent_at, auction)
    closed: dict[str, dict] = {}
    self_award: dict[str, bool] = {}  # task -> the manager awarded it to itself (no put: handled locally)
    for line in event_lines:
        ev = json.loads(line)
        d, robot = ev["data"], ev["robot"]
        if ev["name"] == "published":
            for task in d["items"]:
                if task not in wanted:
                    continue
                if d["msg"] == "cfp":
                    auctions_of[task].append((d["sent_at"], d["auction"]))
                    if task not in first_call or d["sent_at"] < first_call[task][1]:
                        first_call[task] = (robot, d["sent_at"])
                elif d["msg"] == "award":
                    award[task] = (robot, d["out_at"])
        elif ev["name"] == "auction_closed":
            closed[d["auction"]] = {**d, "robot": robot}
        elif ev["name"] == "awarded" and d["task"] in wanted:
            self_award[d["task"]] = d["robot"] == robot
    out: dict[str, dict] = {}
    for task in wanted:
        calls = [a for _, a in sorted(auctions_of[task])]
        ms = None
        closes = [closed[a] for a in calls if a in closed]
        caller = first_call[task][0] if task in first_call else None
        if caller is not None and task in award and award[task][0] == caller:
            ms = (award[task][1] - first_call[task][1]) * 1e3
        elif caller is not None and self_award.get(task) and closes and closes[-1]["robot"] == caller:
            ms = (closes[-1]["closed_at"] - first_call[task][1]) * 1e3
        out[task] = {"ms": ms, "auctions": len(calls), "self_awarded": bool(self_award.get(task)),
                     "at_deadline": any(c["missing"] > 0 for c in closes),
                     "core_ms": closes[-1]["ms"] if closes else None}
    return out


def stats(samples: list[float]) -> dict[str, float | None]:
    """Median, p99 and max of ``samples`` (ms), rounded; None for an empty list."""
    if not samples:
        return {"median_ms": None, "p99_ms": None, "max_ms": None}
    arr = np.asarray(samples, dtype=np.float64)
    return {"median_ms": round(float(np.median(arr)), 3), "p99_ms": round(float(np.percentile(arr, 99)), 3),
            "max_ms": round(float(arr.max()), 3)}


# --- one run: product and floor, interleaved ----------------------------------------------------

def _one_run(endpoints: tuple[str, str], n: int, rounds: int, warmup: int, log_dir: Path, seed: int,
             tag: str, viewer: bool = False, own_router: bool | None = None) -> dict:
    """``n`` contractors plus a leader with fixed poses and ``n`` floor responders, rounds interleaved.

    ``endpoints``: (the leader's router, the bidders' router); the harness and
    the floor's pinger sit beside the leader, the floor's responders beside the
    bidders. The leader is the first robot: its profile has the highest
    leadership score, so the election always picks it. With ``viewer`` a live ``hwrom view`` is
    attached (:class:`~hwrom.bench.viewer_arm.AttachedViewer`) before the first warm-up round.

    ``own_router`` (the ``--secure`` arms): the robots and the client get a router of their own for
    the run, secured (True: throwaway keys in ``log_dir``, mutual TLS, the society's access control,
    every protocol message signed) or plain (False); the floor stays on ``endpoints``' router, which
    the society's access control would refuse.
    """
    society = f"bench{n}{tag}"
    with contextlib.ExitStack() as stack:
        secure = None
        if own_router is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            if own_router:
                from hwrom.secure.run import SecureRun

                secure = SecureRun.prepare(log_dir, society, robot_ids(n + 1), None)
            router = stack.enter_context(EmbeddedRouter(lease_ms=2000, **(secure.router_kwargs() if secure else {})))
            return _run_on(endpoints, (router.endpoint, router.endpoint), n, rounds, warmup, log_dir, seed,
                           society, viewer, secure)
    return _run_on(endpoints, endpoints, n, rounds, warmup, log_dir, seed, society, viewer, None)


def _run_on(floor_eps: tuple[str, str], endpoints: tuple[str, str], n: int, rounds: int, warmup: int,
            log_dir: Path, seed: int, society: str, viewer: bool, secure: "SecureRun | None") -> dict:
    lead_ep, bid_ep = endpoints
    sc = Scenario(society=society, robots=n + 1, norms=BENCH_NORMS)
    keys = Keys(society)
    rng = random.Random(seed)
    ids = robot_ids(n + 1)
    opts = RunOptions(lease_ms=2000)
    leader_profile = sc.profile.model_copy(update={"capability": sc.profile.capability.model_copy(
        update={"organisation": 1.0, "communication": 1.0, "technical": 1.0})})
    floor_ms: list[float | None] = []
    task_ids: list[str] = []
    net = secure.client_net(lead_ep, 2000) if secure is not None else NetConfig(connect=(lead_ep,))
    with ProcessGroup(log_dir) as group, Transport(net) as t:
        client = SocietyClient(t, keys, "bench")
        for i, rid in enumerate(ids):
            pose = (rng.uniform(0, 50), rng.uniform(0, 50))
            group.spawn(rid, robot_args(rid, sc, lead_ep if i == 0 else bid_ep, log_dir, opts, pose,
                                        leader_profile if i == 0 else None, secure=secure))
        start_s = 60.0 + 1.0 * len(ids)  # spawning is CPU-bound: robots and responders start together
        with FloorRig(floor_eps[0], f"floor{society}", n, lease_ms=2000, responder_endpoint=floor_eps[1],
                      start_timeout_s=start_s) as floor:
            if not client.wait_for(lambda: len(client.alive_robots()) == len(ids), start_s, poll_s=0.5):
                raise RuntimeError(f"only {len(client.alive_robots())} of {len(ids)} robots came up")
            with AttachedViewer(group, lead_ep, society) if viewer else contextlib.nullcontext() as view:
                for i in range(warmup + rounds):
                    client.pump(SETTLE_S)
                    floor_ms.append(floor.round(strict=False))
                    client.pump(SETTLE_S)
                    task = Task(id=f"b{i}", kind="visit", params={"x": rng.uniform(0, 50), "y": rng.uniform(0, 50)})
                    track = client.submit(task)
                    task_ids.append(task.id)
                    if not client.wait_for(lambda: track.final, 30):
                        raise RuntimeError(f"task {task.id} still {track.state} after 30 s")
            leader = client.leader
        group.stop_all()
    lines: list[str] = []
    for f in log_dir.glob("*.events.jsonl"):
        lines.extend(f.read_text().splitlines())
    per_task = read_rounds(lines, task_ids)
    rounds_in_order = [per_task[t] for t in task_ids]
    recorded = rounds_in_order[warmup:]
    product = [r["ms"] for r in recorded if r["ms"] is not None]
    floor = [f for f in floor_ms[warmup:] if f is not None]
    p, fl = stats(product), stats(floor)
    return {
        **p, "leader": leader, "rounds": len(recorded), "unawarded": sum(r["ms"] is None for r in recorded),
        "at_deadline": sum(r["at_deadline"] for r in recorded),
        "retried": sum(r["auctions"] > 1 for r in recorded),
        "self_awarded": sum(r["self_awarded"] for r in recorded),
        "core_median_ms": stats([r["core_ms"] for r in recorded if r["core_ms"] is not None])["median_ms"],
        "first_round_ms": rounds_in_order[0]["ms"] if rounds_in_order else None,
        "warmup_max_ms": stats([r["ms"] for r in rounds_in_order[:warmup] if r["ms"] is not None])["max_ms"],
        "floor_median_ms": fl["median_ms"], "floor_p99_ms": fl["p99_ms"],
        "floor_missed": sum(f is None for f in floor_ms[warmup:]),
        "ratio": round(p["median_ms"] / fl["median_ms"], 3) if p["median_ms"] and fl["median_ms"] else None,
        "samples_ms": [round(x, 3) for x in product], "floor_samples_ms": [round(x, 3) for x in floor],
        "viewer": view.report() if view is not None else None,
        "refused": _refusals(lines) if secure is not None else None, "endpoint": lead_ep,
    }


def _refusals(event_lines: list[str]) -> dict[str, int]:
    """``refused.<reason>`` summed over every robot's final counters (its ``stopped`` event): what the
    verifiers and the core refused. A fault-free secured run's verifiers refuse nothing; the core's own
    refusals (``not_member``: a message from a robot whose hello has not arrived yet) come in plain runs too."""
    out: dict[str, int] = {}
    for line in event_lines:
        ev = json.loads(line)
        if ev["name"] != "stopped":
            continue
        for k, v in (ev["data"].get("counters") or {}).items():
            if isinstance(k, str) and k.startswith("refused.") and isinstance(v, int):
                out[k] = out.get(k, 0) + v
    return out


def _attempt(*args) -> dict:
    """One :func:`_one_run`; a run that could not start or whose task stalled is reported as ``error``."""
    try:
        return _one_run(*args)
    except (RuntimeError, TimeoutError) as exc:
        return {"error": str(exc)}


def _row(all_runs: list[dict]) -> dict:
    """One row of the table from the runs of one configuration (failed runs counted in ``failed_runs``)."""
    runs = [r for r in all_runs if "error" not in r]
    if not runs:
        return {"failed_runs": len(all_runs), "errors": [r["error"] for r in all_runs], "target": TARGET_RATIO}
    product = [x for r in runs for x in r["samples_ms"]]
    floor = [x for r in runs for x in r["floor_samples_ms"]]
    p, fl = stats(product), stats(floor)
    ratios = [r["ratio"] for r in runs if r["ratio"] is not None]
    return {
        "median_ms": p["median_ms"], "p99_ms": p["p99_ms"], "max_ms": p["max_ms"],
        "rounds": sum(r["rounds"] for r in runs), "at_deadline": sum(r["at_deadline"] for r in runs),
        "unawarded": sum(r["unawarded"] for r in runs), "self_awarded": sum(r["self_awarded"] for r in runs),
        "floor_median_ms": fl["median_ms"], "floor_p99_ms": fl["p99_ms"],
        "floor_missed": sum(r["floor_missed"] for r in runs),
        "ratio": round(float(np.median(ratios)), 3) if ratios else None,
        "pooled_ratio": round(p["median_ms"] / fl["median_ms"], 3) if p["median_ms"] and fl["median_ms"] else None,
        "ratio_min": min(ratios) if ratios else None, "ratio_max": max(ratios) if ratios else None,
        "target": TARGET_RATIO, "first_round_ms": [r["first_round_ms"] for r in runs],
        "core_median_ms": [r["core_median_ms"] for r in runs],
        "failed_runs": len(all_runs) - len(runs), "errors": [r["error"] for r in all_runs if "error" in r],
        "runs": runs,
    }


def _viewer_pair(endpoint: str, n: int, rounds: int, warmup: int, tmp: Path, seed: int, k: int) -> tuple[dict, dict]:
    """Repeat ``k`` run without and with a viewer (same seed), the order alternating with ``k``."""
    def arm(with_view: bool) -> dict:
        tag = f"v{k}" if with_view else f"x{k}"
        return _attempt((endpoint, endpoint), n, rounds, warmup, tmp / f"n{n}-{tag}", seed + k, tag, with_view)
    if k % 2:
        with_view = arm(True)
        return arm(False), with_view
    without = arm(False)
    return without, arm(True)


def _secure_pair(endpoint: str, n: int, rounds: int, warmup: int, tmp: Path, seed: int, k: int) -> tuple[dict, dict]:
    """Repeat ``k`` run plain and secured (same seed, each on a router of its own), the order alternating."""
    def arm(secured: bool) -> dict:
        tag = f"s{k}" if secured else f"p{k}"
        return _attempt((endpoint, endpoint), n, rounds, warmup, tmp / f"n{n}-{tag}", seed + k, tag, False, secured)
    if k % 2:
        secured = arm(True)
        return arm(False), secured
    plain = arm(False)
    return plain, arm(True)


def run_auction_bench(robot_counts: list[int], rounds: int = 200, warmup: int = 20, seed: int = 0,
                      repeats: int = 3, routers: int = 1, viewer: bool = False, secure: bool = False) -> dict:
    """For each N, ``repeats`` fresh runs: per run the product's and the floor's round times and their ratio.

    A row gives the median of the per-run ratios (``ratio``) and their spread
    (``ratio_min``, ``ratio_max``), and pools every run's samples
    (``median_ms``, ``p99_ms``, ``floor_median_ms``, ``pooled_ratio``). With
    ``routers`` = 2 the bidders (and the floor's responders) are clients of a
    second router linked to the leader's, and each N gets a second row,
    ``"<N> via 2 routers"``, run right after the same N through one router,
    with ``vs_one_router`` (its median over the one-router median).

    A run whose processes did not come up, or whose task did not finish within
    30 s, is kept as ``{"error": ...}`` and counted in the row's ``failed_runs``.

    With ``viewer`` (one router only) each repeat also runs with a live ``hwrom view`` attached,
    the two arms interleaved (their order alternating by repeat): each N gets a second row,
    ``"<N> with viewer"``, with ``vs_without``, and ``out["viewer"]`` holds
    :func:`~hwrom.bench.viewer_arm.viewer_effect` per N and over all N against its goal.

    With ``secure`` (one router, no viewer) each repeat runs plain and secured, interleaved the same
    way, each on a router of its own (the floor on a shared plain one): each N gets a row
    ``"<N> secured"`` with ``vs_plain``, and ``out["secure"]`` holds the effect per N and over all N
    against :data:`SECURE_GOAL` (the same figures as the viewer's: ``viewer_effect``).

    Raises:
        ValueError: ``routers`` is not 1 or 2, or ``viewer`` or ``secure`` with two routers, or both.
    """
    if routers not in (1, 2):
        raise ValueError(f"routers must be 1 or 2, got {routers}")
    if (viewer or secure) and routers != 1:
        raise ValueError("viewer and secure runs go through one router: routers must be 1 with them")
    if viewer and secure:
        raise ValueError("compare one thing at a time: viewer or secure, not both")
    out: dict = {"rounds": rounds, "warmup": warmup, "repeats": repeats, "routers": routers,
                 "target_ratio": TARGET_RATIO,
                 "timed": "call put -> award put returned, leader's perf_counter; floor interleaved",
                 "robots": {}}
    with contextlib.ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="hwrom-bench-")))
        a = stack.enter_context(EmbeddedRouter(lease_ms=2000))
        b = stack.enter_context(EmbeddedRouter(lease_ms=2000, connect=(a.endpoint,))) if routers == 2 else None
        pairs_all: list[tuple[dict, dict]] = []
        for n in robot_counts:
            if secure:
                pairs = [_secure_pair(a.endpoint, n, rounds, warmup, tmp, seed, k) for k in range(repeats)]
                out["robots"][str(n)] = _row([p[0] for p in pairs])
                row = _row([p[1] for p in pairs])
                effect = viewer_effect(pairs, SECURE_GOAL)
                row["vs_plain"] = effect["ratio"]
                row["refused"] = {k: sum((r.get("refused") or {}).get(k, 0) for r in row.get("runs", []))
                                  for k in {k for r in row.get("runs", []) for k in (r.get("refused") or {})}}
                out["robots"][f"{n} secured"] = row
                out.setdefault("secure", {"goal": SECURE_GOAL, "per_n": {}})["per_n"][str(n)] = effect
                pairs_all += pairs
                out["secure"]["overall"] = viewer_effect(pairs_all, SECURE_GOAL)
                continue
            if viewer:
                pairs = [_viewer_pair(a.endpoint, n, rounds, warmup, tmp, seed, k) for k in range(repeats)]
                one = [p[0] for p in pairs]
                out["robots"][str(n)] = _row(one)
                row = _row([p[1] for p in pairs])
                effect = viewer_effect(pairs)
                row["vs_without"] = effect["ratio"]
                out["robots"][f"{n} with viewer"] = row
                out.setdefault("viewer", {"goal": VIEWER_GOAL, "per_n": {}})["per_n"][str(n)] = effect
                pairs_all += pairs
                out["viewer"]["overall"] = viewer_effect(pairs_all)
                continue
            one = [_attempt((a.endpoint, a.endpoint), n, rounds, warmup, tmp / f"n{n}-{k}", seed + k, f"x{k}")
                   for k in range(repeats)]
            out["robots"][str(n)] = _row(one)
            if b is not None:
                two = [_attempt((a.endpoint, b.endpoint), n, rounds, warmup, tmp / f"n{n}-r2-{k}", seed + k,
                                f"y{k}") for k in range(repeats)]
                row = _row(two)
                one_median = out["robots"][str(n)].get("median_ms")
                two_median = row.get("median_ms")
                row["vs_one_router"] = round(two_median / one_median, 3) if one_median and two_median else None
                out["robots"][f"{n} via 2 routers"] = row
    return out
