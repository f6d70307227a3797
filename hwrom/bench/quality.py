"""Allocation quality: the core's awards against the optimal assignment, and against a baseline.

Classes of instances (seeded, deterministic):

* ``single_level``: K ``visit`` waypoints offered in one call to N robots at
  random poses. The real :class:`~robot_agent.core.manager.Manager` announces
  them, real :class:`~robot_agent.core.contractor.Contractor` objects price
  them from their poses, and the manager awards. Ratio = total price of the
  awards / the optimal assignment cost (``linear_sum_assignment`` on the
  travel-time matrix computed here, independently of the bids); instances with
  K <= 4 and N <= 6 are also checked against exhaustive search.
* ``hierarchy``: a ``sweep`` decomposed over 2 or 3 levels of teams among N
  robots on the simulated network (:class:`~robot_agent.simnet.SimNet`, the
  whole core: election, society call, team calls, declines). Ratio = sum of the
  leaf winners' prices (their route time from their poses through the leaf's
  lanes) / a flat centralised optimum: ``linear_sum_assignment`` of every leaf
  to every robot directly, same cost model.
* ``baseline`` (per class, same instances): sequential single-item auctions,
  each task auctioned alone in order (task id order), the cheapest free robot
  wins.

``messages_per_subtask``: every message sent (a broadcast counted once, as one
publish; status updates included) from a sweep's submission to its last leaf
confirmed, divided by the subtasks allocated (every task of the tree), against
the goal of at most ``MESSAGES_GOAL`` at every N (calls that stay local), and
beside N + 4, the cost of one single-item contract-net round per subtask (one
call, N answers, award, confirm, reject, status).

``breakdown``: the hierarchy class again under each rule of the core, switched
one at a time (:func:`rules`): calls to every free robot or only to those that
can bid (``manager.LOCAL_CALLS``), team leaders that may or may not work in the
teams their own teams formed (``contractor.LEADERS_WORK_BELOW``), and how sibling
teams that call at once share a robot: the first award it gets, the award with
the greater regret (``contractor.HOLD_FRACTION``), or the parent's deferral of
each sibling's first call (``manager.SIBLING_DEFER_S``).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import random
from collections import Counter
from typing import Iterator

import numpy as np
from scipy.optimize import linear_sum_assignment

from robot_agent.core import contractor as contractor_mod
from robot_agent.core import manager as manager_mod
from robot_agent.core.contractor import Contractor
from robot_agent.core.effects import Send
from robot_agent.core.manager import Manager
from robot_agent.core.outbox import Outbox
from robot_agent.cost import route_time
from robot_agent.kinds import kind_of
from robot_agent.simnet import SimNet, make_profile
from schemas import Award, CallForProposals, Motion, Norms, Propose, Refuse, Task

MOTION = Motion()  #: every robot's body in these instances (the default profile's)
ARENA = 50.0  #: m, poses and waypoints uniform in [0, ARENA]^2
TOL = 1e-6  #: relative; bids are rounded to 6 decimals on the wire
MESSAGES_GOAL = 12.0  #: messages per allocated subtask, at every N (issue 10: calls that stay local)
HIERARCHY_GOAL = {"mean": 1.03, "worst": 1.10}  #: whole hierarchy / flat optimum (and below the baseline)
#: s per earlier sibling in the deferral variant (the parent's call orders its goals): more than one call's round
#: trip on the simulated network, so a sibling hears the earlier one's awards before it calls
SIBLING_DEFER_S = 0.005


# --- optimum and baseline (pure) ---------------------------------------------------------------

def optimal_cost(cost: np.ndarray) -> float:
    """Least total cost of giving every column (task) to a different row (robot); rows >= columns."""
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].sum())


def exhaustive_cost(cost: np.ndarray) -> float:
    """The same optimum by trying every injective assignment (small instances only)."""
    n, k = cost.shape
    if math.perm(n, k) > 200_000:
        raise ValueError(f"{n} robots x {k} tasks is too many to enumerate")
    return float(min(sum(cost[r, j] for j, r in enumerate(p)) for p in itertools.permutations(range(n), k)))


def sequential_cost(cost: np.ndarray) -> float:
    """Sequential single-item auctions: task j (in column order) to the cheapest robot still free."""
    free = set(range(cost.shape[0]))
    total = 0.0
    for j in range(cost.shape[1]):
        r = min(free, key=lambda i: (cost[i, j], i))
        free.discard(r)
        total += float(cost[r, j])
    return total


def travel_matrix(poses: list[tuple[float, float]], tasks: list[Task]) -> np.ndarray:
    """Seconds for robot i, from its pose, to do task j alone (the kinds' cost model, no commitments)."""
    return np.asarray([[route_time(p, kind_of(t).waypoints(t), MOTION) for t in tasks] for p in poses])


def _stats(xs: list[float]) -> dict:
    return {"ratio_mean": round(float(np.mean(xs)), 6), "ratio_worst": round(float(np.max(xs)), 6),
            "ratio_best": round(float(np.min(xs)), 6)}


# --- (i) single level: one call, the real manager and contractors ------------------------------

def core_single_call(poses: list[tuple[float, float]], tasks: list[Task]) -> dict[str, tuple[str, float]]:
    """Offer ``tasks`` in one call to robots at ``poses``; the awards the manager makes: task -> (robot, price)."""
    ids = [f"q{i:03d}" for i in range(len(poses))]
    mport = Outbox("mgr")
    m = Manager(mport, "quality", 1, Norms(cfp_timeout_s=1.0))
    m.members = set(ids)
    for t in tasks:
        m.add_goal(t, 0.0, announce=False)
    m.handle_timer(0.0)
    cfps = [e.msg for e in mport.drain() if isinstance(e, Send) and isinstance(e.msg, CallForProposals)]
    if len(cfps) != 1 or len(cfps[0].items) != len(tasks):
        raise AssertionError(f"expected one call with {len(tasks)} items, got {[len(c.items) for c in cfps]}")
    for rid, pose in zip(ids, poses):
        c = Contractor(Outbox(rid), make_profile(rid))
        c.update_body(pose, 1.0, True, 0.0)
        c.on_cfp(cfps[0], 0.0)
        for e in c.port.drain():
            if isinstance(e, Send) and isinstance(e.msg, (Propose, Refuse)):
                m.on_message(e.msg, 0.0)
    awards = [e.msg for e in mport.drain() if isinstance(e, Send) and isinstance(e.msg, Award)]
    return {a.task.id: (a.to, a.price) for a in awards}


def single_level_instance(seed: int, n: int, k: int, exhaustive: bool | None = None) -> dict:
    rng = random.Random(seed)
    poses = [(rng.uniform(0, ARENA), rng.uniform(0, ARENA)) for _ in range(n)]
    tasks = [Task(id=f"v{j:03d}", kind="visit", params={"x": rng.uniform(0, ARENA), "y": rng.uniform(0, ARENA)})
             for j in range(k)]
    awards = core_single_call(poses, tasks)
    if len(awards) != k or len({r for r, _ in awards.values()}) != k:
        raise AssertionError(f"seed {seed}: {len(awards)} awards to {len({r for r, _ in awards.values()})} robots")
    cost = travel_matrix(poses, tasks)
    core = sum(p for _, p in awards.values())
    opt = optimal_cost(cost)
    out = {"seed": seed, "robots": n, "tasks": k, "core": core, "optimal": opt, "ratio": core / opt,
           "baseline": sequential_cost(cost) / opt}
    if exhaustive if exhaustive is not None else (k <= 4 and n <= 6):
        ex = exhaustive_cost(cost)
        out["exhaustive"] = ex
        out["exhaustive_agrees"] = abs(ex - opt) <= TOL * max(1.0, opt)
    return out


def single_level(instances: int, seed: int) -> dict:
    rng = random.Random(seed)
    rows = []
    for i in range(instances):
        small = i % 5 == 0  # every fifth instance small enough to enumerate
        n = rng.randint(3, 6) if small else rng.randint(8, 40)
        k = rng.randint(2, min(4, n)) if small else rng.randint(2, n)
        rows.append(single_level_instance(seed * 100_003 + i, n, k))
    ratios = [r["ratio"] for r in rows]
    checked = [r for r in rows if "exhaustive" in r]
    return {"instances": len(rows), **_stats(ratios), "target": 1.0,
            "exactly_optimal": all(abs(x - 1.0) <= TOL for x in ratios),
            "exhaustive_checked": len(checked), "exhaustive_agrees": all(r["exhaustive_agrees"] for r in checked),
            "baseline": _stats([r["baseline"] for r in rows]),
            "robots_range": [min(r["robots"] for r in rows), max(r["robots"] for r in rows)],
            "tasks_range": [min(r["tasks"] for r in rows), max(r["tasks"] for r in rows)]}


# --- (ii) the whole hierarchy, on the simulated network ----------------------------------------

class CountingSimNet(SimNet):
    """A SimNet that also counts what is sent by kind, and deliveries (a broadcast once per recipient)."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.sent_kinds: Counter[str] = Counter()
        self.deliveries = 0

    def _send(self, sender, eff) -> None:
        self.sent_kinds[eff.msg.kind] += 1
        if eff.channel == "bcast":
            self.deliveries += sum(1 for rid, r in self.robots.items() if rid != sender and r.alive)
        elif eff.channel == "inbox":
            self.deliveries += 1
        super()._send(sender, eff)


def sweep_for(task_id: str, split: int, depth: int, origin: tuple[float, float], max_area: float = 64.0) -> Task:
    """A sweep whose decomposition is ``depth`` levels of teams: ``split**depth`` leaves of ``max_area``."""
    s = math.sqrt(max_area)
    if split == 4:
        w = h = s * 2 ** depth
    else:  # halves along the longer side: alternate, so every leaf is an s x s square
        w, h = s * 2 ** ((depth + 1) // 2), s * 2 ** (depth // 2)
    x0, y0 = origin
    return Task(id=task_id, kind="sweep", reward=float(split ** depth),
                params={"x0": x0, "y0": y0, "x1": x0 + w, "y1": y0 + h, "max_area_alone": max_area, "split": split})


def leaves_of(task: Task) -> list[Task]:
    """The leaf subtasks the sweep's tactic produces (the same plan every organiser computes)."""
    kind = kind_of(task)
    plan = kind.plan(task, make_profile("planner"))
    if plan is None:
        return [task]
    return [leaf for sub in plan.subtasks for leaf in leaves_of(sub)]


def hierarchy_instance(seed: int, n: int, split: int, depth: int) -> dict:
    """One sweep formed by the whole core among ``n`` robots; leaf cost against the flat optimum."""
    rng = random.Random(seed)
    net = CountingSimNet(seed=seed, codec=False)
    poses = {}
    for i in range(n):
        rid = f"r{i:03d}"
        poses[rid] = (rng.uniform(0, ARENA), rng.uniform(0, ARENA))
        net.add_robot(rid, poses[rid])
    net.run_until(lambda: False, 1.0)
    if len(net.leaders()) != 1:
        raise RuntimeError(f"seed {seed}: leaders {net.leaders()}")
    # whole-metre origin: the halving of the rectangle stays exact (see the report on Sweep.plan)
    task = sweep_for("area", split, depth, (float(rng.randint(0, int(ARENA / 2))), float(rng.randint(0, int(ARENA / 2)))))
    leaves = leaves_of(task)
    if len(leaves) != split ** depth:
        raise AssertionError(f"seed {seed}: the plan gave {len(leaves)} leaves, not {split ** depth}")
    leaf_ids = {t.id for t in leaves}
    start, sent0, deliv0, kinds0 = len(net.log), net.sent, net.deliveries, Counter(net.sent_kinds)
    got: dict[str, tuple[str, float]] = {}
    seen = {"i": start}

    def formed() -> bool:
        for e in net.log[seen["i"]:]:
            if e.name == "confirmed" and e.data["task"] in leaf_ids:
                got[e.data["task"]] = (e.robot, float(e.data["price"]))
        seen["i"] = len(net.log)
        return len(got) == len(leaf_ids)

    net.submit(task)
    if not net.run_until(formed, net.now + 60.0):
        raise RuntimeError(f"seed {seed}: {len(got)} of {len(leaf_ids)} leaves confirmed")
    evs = net.log[start:]
    allocated = sum(1 for e in evs if e.name == "confirmed")
    doers = [r for r, _ in got.values()]
    if len(set(doers)) != len(doers):
        raise AssertionError(f"seed {seed}: a robot holds two leaves: {sorted(doers)}")
    robots = sorted(poses)
    cost = travel_matrix([poses[r] for r in robots], leaves)
    # the leaf winners' prices are their travel-time costs from their poses: check it
    idx = {t.id: j for j, t in enumerate(leaves)}
    for tid, (r, price) in got.items():
        c = cost[robots.index(r), idx[tid]]
        if abs(price - c) > 1e-4 * max(1.0, c):
            raise AssertionError(f"seed {seed}: {tid} price {price} != cost {c} from {r}'s pose")
    hier = sum(p for _, p in got.values())
    opt = optimal_cost(cost)
    return {"seed": seed, "robots": n, "split": split, "depth": depth, "leaves": len(leaves),
            "levels": depth + 2, "hierarchy": hier, "optimal": opt, "ratio": hier / opt,
            "baseline": sequential_cost(cost) / opt,
            "declines": sum(1 for e in evs if e.name == "declined" and "robot" in e.data),
            "formation_sim_ms": (max(e.t for e in evs if e.name == "confirmed") - evs[0].t) * 1e3,
            "subtasks": allocated, "messages": net.sent - sent0, "deliveries": net.deliveries - deliv0,
            "by_kind": dict(sorted((Counter(net.sent_kinds) - kinds0).items()))}


@contextlib.contextmanager
def rules(local: bool = True, leaders_work_below: bool = True, regret: bool = True,
          defer_s: float = 0.0) -> Iterator[None]:
    """Run the core under other rules than it ships with (restored on exit): ``local`` calls only the robots
    that can bid; ``leaders_work_below`` lets a robot that only leads teams take a goal of the teams its own
    teams formed; ``regret``: a robot awarded in two calls at once keeps the award whose team loses most
    without it (else the first); ``defer_s``: each sibling team's first call waits that long per sibling
    before it."""
    saved = (manager_mod.LOCAL_CALLS, contractor_mod.LEADERS_WORK_BELOW, contractor_mod.HOLD_FRACTION,
             manager_mod.SIBLING_DEFER_S)
    manager_mod.LOCAL_CALLS, contractor_mod.LEADERS_WORK_BELOW = local, leaders_work_below
    contractor_mod.HOLD_FRACTION = saved[2] if regret else 0.0
    manager_mod.SIBLING_DEFER_S = defer_s
    try:
        yield
    finally:
        (manager_mod.LOCAL_CALLS, contractor_mod.LEADERS_WORK_BELOW, contractor_mod.HOLD_FRACTION,
         manager_mod.SIBLING_DEFER_S) = saved


#: the rules compared in ``breakdown``: name -> keyword arguments of :func:`rules`; the last is what ships
VARIANTS: dict[str, dict] = {
    "every free robot called, first award kept, leaders work in their own team only (the old rules)":
        dict(local=False, leaders_work_below=False, regret=False),
    "local calls": dict(local=True, leaders_work_below=False, regret=False),
    "local calls, regret": dict(local=True, leaders_work_below=False, regret=True),
    "local calls, sibling calls deferred": dict(local=True, leaders_work_below=False, regret=False,
                                                defer_s=SIBLING_DEFER_S),
    "local calls, leaders work below": dict(local=True, leaders_work_below=True, regret=False),
    "local calls, leaders work below, sibling calls deferred":
        dict(local=True, leaders_work_below=True, regret=False, defer_s=SIBLING_DEFER_S),
    "local calls, leaders work below, deferral and regret":
        dict(local=True, leaders_work_below=True, regret=True, defer_s=SIBLING_DEFER_S),
    "local calls, leaders work below, regret (what ships)": dict(local=True, leaders_work_below=True, regret=True),
}


def breakdown(instances: int, seed: int) -> list[dict]:
    """The hierarchy class under each of ``VARIANTS``, on the same instances."""
    out = []
    for name, kw in VARIANTS.items():
        with rules(**kw):
            h = hierarchy(instances, seed)
        out.append({"rules": name, **{k: h[k] for k in ("ratio_mean", "ratio_worst", "instances_over_target",
                                                        "declines_mean", "formation_sim_ms_median",
                                                        "proposals_per_leaf")},
                    "meets_goal": h["meets_goal"]})
    return out


def hierarchy(instances: int, seed: int) -> dict:
    rng = random.Random(seed + 1)
    rows = []
    for i in range(instances):
        split, depth = (4, 2) if i % 2 == 0 else (2, 3)  # 16 leaves over 2 team levels, or 8 over 3
        leaves = split ** depth
        n = rng.randint(leaves + 4, 2 * leaves + 8)
        rows.append(hierarchy_instance(seed * 100_003 + i, n, split, depth))
    ratios = [r["ratio"] for r in rows]
    worst = max(rows, key=lambda r: r["ratio"])
    base = _stats([r["baseline"] for r in rows])
    mean, top = float(np.mean(ratios)), float(np.max(ratios))
    return {"instances": len(rows), **_stats(ratios), "target": HIERARCHY_GOAL["worst"],
            "goal": HIERARCHY_GOAL,
            "meets_goal": mean <= HIERARCHY_GOAL["mean"] and top <= HIERARCHY_GOAL["worst"]
            and mean < base["ratio_mean"] and top < base["ratio_worst"],
            "meets_target": mean <= 1.10,
            "instances_over_target": sum(1 for x in ratios if x > 1.10),
            "formation_sim_ms_median": round(float(np.median([r["formation_sim_ms"] for r in rows])), 3),
            "proposals_per_leaf": round(float(np.mean([r["by_kind"].get("propose", 0) / r["leaves"]
                                                       for r in rows])), 2),
            "exactly_optimal": sum(1 for x in ratios if abs(x - 1.0) <= TOL),
            "declines_mean": round(float(np.mean([r["declines"] for r in rows])), 2),
            "worst_instance": {k: worst[k] for k in ("seed", "robots", "split", "depth", "leaves", "ratio",
                                                     "declines")},
            "baseline": base,
            "shapes": ["split 4, 2 team levels, 16 leaves (4 levels)", "split 2, 3 team levels, 8 leaves (5 levels)"]}


# --- messages per subtask against N -------------------------------------------------------------

MESSAGE_COUNTS = (10, 20, 50, 100, 1000)  #: N of ``messages_against_n`` (1000: about 4 min, the hellos of N^2)


def messages_against_n(counts: tuple[int, ...] = MESSAGE_COUNTS, seed: int = 0) -> list[dict]:
    rows = []
    for n in counts:
        depth = 1 if n < 30 else 2  # every task of the tree on its own robot
        r = hierarchy_instance(seed * 7919 + n, n, 4, depth)
        per = r["messages"] / r["subtasks"]
        rows.append({"robots": n, "levels": r["levels"], "subtasks": r["subtasks"],
                     "messages": r["messages"], "messages_per_subtask": round(per, 2),
                     "deliveries_per_subtask": round(r["deliveries"] / r["subtasks"], 2),
                     "goal": MESSAGES_GOAL, "meets_goal": per <= MESSAGES_GOAL,
                     "one_round_per_subtask": n + 4, "by_kind": r["by_kind"]})
    return rows


def notes(single: dict, hier: dict) -> str:
    """What the numbers say, against the factor-2 bound of sequential single-item auctions."""
    sb, hb = single["baseline"], hier["baseline"]
    verdict = ("better than" if hier["ratio_mean"] < hb["ratio_mean"] - TOL else
               "no better than" if hier["ratio_mean"] <= hb["ratio_mean"] + TOL else "worse than")
    return (
        f"Single level: one call offers every pending goal and the manager solves the joint assignment "
        f"(robot_agent.core.assign over the bids), so the awards cost exactly the optimum (mean "
        f"{single['ratio_mean']}, worst {single['ratio_worst']}; up to the 6-decimal rounding of bids), "
        f"checked by exhaustive search on {single['exhaustive_checked']} small instances. "
        f"Whole hierarchy: mean {hier['ratio_mean']}, worst {hier['ratio_worst']} against the flat optimum "
        f"(goal mean <= {HIERARCHY_GOAL['mean']}, worst <= {HIERARCHY_GOAL['worst']} and below the baseline: "
        f"{'met' if hier['meets_goal'] else 'missed'}; {hier['instances_over_target']} of {hier['instances']} "
        f"instances above 1.10). Each team optimises only its own goals among the robots still free when its "
        f"call closes; organisers are chosen for their distance to their part's centre, and a robot that only "
        f"leads teams may still take a goal of the teams its own teams formed; sibling teams call at once, and "
        f"a robot awarded in two calls keeps the award whose team loses most without it and declines the other "
        f"({hier['declines_mean']} declines per instance), whose goal is called for again. "
        f"Baseline (sequential single-item auctions, task by task in id order, cheapest free robot): mean "
        f"{sb['ratio_mean']} / worst {sb['ratio_worst']} single level, {hb['ratio_mean']} / {hb['ratio_worst']} "
        f"on the hierarchy's leaves, so the hierarchy is {verdict} the baseline on these instances. "
        f"The factor-2 bound usually quoted for sequential single-item auctions (Lagoudakis et al., RSS 2005) "
        f"is for MiniSum multi-robot routing in a metric space, where a robot may take several targets; these "
        f"instances are one-task-per-robot assignments, for which greedy task-by-task allocation has no "
        f"constant worst-case bound (adversarial orders make it grow with the number of tasks), so neither the "
        f"baseline nor the hierarchy carries a proven bound here; on these random instances both stay well "
        f"under 2, and only the single-level joint call is provably optimal."
    )


def run_quality_bench(instances: int = 50, seed: int = 0, message_counts: tuple[int, ...] = MESSAGE_COUNTS,
                      realised_instances: int = 0, with_breakdown: bool = True) -> dict:
    """Every class; ``realised_instances`` > 0 adds the realised-cost class (:mod:`hwrom.bench.realised`,
    about 10 s of CPU per instance: every robot drives to every visit in the physics);
    ``with_breakdown`` adds the hierarchy under each of ``VARIANTS``."""
    single = single_level(instances, seed)
    single["baseline_vs_core"] = "baseline >= core on every instance" if single["baseline"]["ratio_best"] >= 1.0 - TOL \
        else "baseline below optimum somewhere (a bug)"
    hier = hierarchy(instances, seed)
    parts = breakdown(instances, seed) if with_breakdown else []
    msgs = messages_against_n(message_counts, seed)
    classes = {"single_level": single, "hierarchy": hier}
    if realised_instances > 0:
        from .realised import realised_class

        classes["realised"] = realised_class(realised_instances, seed)
    return {
        "instances": instances, "seed": seed, "cost_model": "route_time (trapezoidal profile, default Motion: "
        "1 m/s, 2 m/s^2) from the robot's pose through the task's waypoints (a visit: one point; a sweep leaf: "
        "its lawnmower lanes)",
        "classes": classes,
        "baseline": {"single_level": single["baseline"], "hierarchy": hier["baseline"],
                     "rule": "sequential single-item auctions: each task alone, in id order, cheapest free robot"},
        "messages_per_subtask": msgs,
        "breakdown": parts,
        "notes": notes(single, hier),
    }
