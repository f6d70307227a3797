"""What a robot process costs to start and to keep, beside a bare Zenoh client measured in the same run.

For each N, two sets of N processes are started at once, one set after the
other, as clients of one embedded router:

* ``bare``: ``python -m hwrom.bench.bare_client`` (the transport, a session, a token);
* ``robot``: ``python -m robot_agent`` with a fixed pose (no world), as
  ``hwrom bench auction`` starts them.

Measured per process: ``joined_ms``, from just before ``Popen`` to the
harness seeing its liveliness token (the moment the others can reach it), and,
1 s after the last joined, its ``rss_mb`` (VmRSS) and ``pss_mb`` (Pss: shared
pages split between the processes that map them). ``per_process_ms`` is the
time from the first spawn to the last join divided by N (what a large society
pays per robot on these cores). ``import_ms`` is the median over
:data:`IMPORT_SAMPLES` fresh interpreters of importing what each process needs
before it can join.

``assignment`` times the robot's assignment solver (``robot_agent.core.assign``,
plain Python) on seeded bid matrices beside ``scipy.optimize`` and, when it is
installed, ``lap`` (LAPJV, the robot's solver before), checking that all of
them find the same optimum. ``callees`` times whom one call names
(``Manager._callees``: the directory's bounds on every robot's bids, and the
assignment over the cheapest of them) among :data:`CALLEE_ROBOTS` robots.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import queue
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from hwrom.cli.procs import ProcessGroup
from hwrom.cli.run import RunOptions, robot_args, robot_ids
from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, Incoming, NetConfig, Transport
from robot_agent.core.assign import NO_BID, least_total
from schemas import Norms
from schemas.scenario import Scenario

TARGET_RSS_MB = 45.0
TARGET_JOINED_MS = 300.0
#: a forked robot's goals (issue 25): private memory and join per robot at N = 100, PSS at N = 1000
TARGET_USS_MB = 10.0
TARGET_PSS_MB = 10.0
TARGET_FORK_JOINED_MS = 150.0
IMPORT_SAMPLES = 5
SETTLE_S = 1.0  #: s after the last join before memory is read (a robot's first heartbeats and election)

#: bid matrices (robots x goals) the solvers are timed on: squares, and a 100-robot society's call for 16 goals
SOLVER_SHAPES = ((10, 10), (50, 50), (200, 200), (101, 16))
SOLVER_TARGET_MS = 20.0  #: the pure-Python solver at 200 x 200
SOLVER_NO_BID = 0.3  #: share of missing bids in the timed matrices
CALLEE_ROBOTS = 1000  #: robots a timed call chooses among (``callee_times``)
CALLEE_GOALS = (1, 4, 16)

#: what each kind of process imports before it joins
IMPORTS = {"bare": "import hwrom_net.transport",
           "robot": "import robot_agent.__main__, robot_agent.agent"}


def import_ms(kind: str, samples: int = IMPORT_SAMPLES) -> float:
    """Median milliseconds to import what a ``kind`` process needs, each in a fresh interpreter."""
    code = f"import time; t = time.perf_counter(); {IMPORTS[kind]}; print((time.perf_counter() - t) * 1e3)"
    out = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                timeout=120).stdout.strip()) for _ in range(samples)]
    return round(float(np.median(out)), 1)


def memory_mb(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of a live process in MB (10^6 bytes), from /proc.

    Raises:
        OSError: the process is gone.
    """
    m = memory_detail(pid)
    return m["rss_mb"], m["pss_mb"]


def memory_detail(pid: int) -> dict:
    """A live process's RSS, PSS and USS (private pages: what ending it frees) in MB, and its threads.

    Raises:
        OSError: the process is gone.
    """
    def kb(path: str, *fields: str) -> float:
        found = {}
        for line in Path(path).read_text().splitlines():
            name = line.split(":", 1)[0]
            if name in fields:
                found[name] = float(line.split()[1])
        if len(found) != len(fields):
            raise OSError(f"{', '.join(set(fields) - set(found))} not in {path}")
        return sum(found.values())

    def mb(k: float) -> float:
        return round(k * 1024 / 1e6, 2)

    rollup = f"/proc/{pid}/smaps_rollup"
    return {"rss_mb": mb(kb(f"/proc/{pid}/status", "VmRSS")), "pss_mb": mb(kb(rollup, "Pss")),
            "uss_mb": mb(kb(rollup, "Private_Clean", "Private_Dirty")),
            "threads": int(kb(f"/proc/{pid}/status", "Threads"))}


def solver_times(shapes: tuple[tuple[int, int], ...] = SOLVER_SHAPES, seed: int = 0) -> dict:
    """Milliseconds to solve one bid matrix of each shape, per solver, every sample kept.

    Prices are uniform in [0, 300) s with :data:`SOLVER_NO_BID` of them
    missing (seeded). The robot's solver gets the lists of prices a manager
    builds (``NO_BID`` where no bid); scipy and lap get the numpy matrix with
    the robot's former finite price for a missing bid. ``agree`` says every
    solver took as many real bids as scipy, at the same total (within 1e-6).
    """
    from scipy.optimize import linear_sum_assignment

    try:
        lap = importlib.import_module("lap")
    except ImportError:
        lap = None
    rng = np.random.default_rng(seed)
    out: dict = {"target_ms": SOLVER_TARGET_MS, "no_bid_share": SOLVER_NO_BID, "lap_installed": lap is not None,
                 "shapes": {}}
    for rows, cols in shapes:
        a = rng.uniform(0.0, 300.0, (rows, cols))
        a[rng.random((rows, cols)) < SOLVER_NO_BID] = NO_BID
        real = np.isfinite(a)
        dense = np.where(real, a, (2.0 * float(np.abs(a[real]).max()) + 1.0) * (min(rows, cols) + 1))
        prices = a.tolist()
        samples = 5 if rows * cols > 10_000 else 20

        def score(pairs) -> tuple[int, float]:
            taken = [(r, c) for r, c in pairs if 0 <= c < cols and real[r, c]]
            return len(taken), math.fsum(a[r, c] for r, c in taken)

        solvers = {"python": lambda: least_total(prices),
                   "scipy": lambda: list(zip(*linear_sum_assignment(dense)))}
        if lap is not None:
            solvers["lap"] = lambda: list(enumerate(lap.lapjv(dense, extend_cost=True)[1]))
        row: dict = {}
        scores = {}
        for name, solve in solvers.items():
            times = []
            for _ in range(samples):
                t = time.perf_counter()
                pairs = solve()
                times.append((time.perf_counter() - t) * 1e3)
            scores[name] = score(pairs)
            row[f"{name}_ms"] = round(float(np.median(times)), 3)
            row[f"{name}_samples_ms"] = [round(x, 3) for x in times]
        want = scores["scipy"]
        row["agree"] = all(k == want[0] and abs(v - want[1]) <= 1e-6 for k, v in scores.values())
        out["shapes"][f"{rows}x{cols}"] = row
    return out


def callee_times(robots: int = CALLEE_ROBOTS, goals: tuple[int, ...] = CALLEE_GOALS, samples: int = 15,
                 seed: int = 0) -> dict:
    """Milliseconds for a manager to name the robots of one call of each size among ``robots`` free robots
    it heard from (at seeded places within 100 m, standing still; the caller among them), every sample
    kept. ``named`` counts the call's bidders, the caller included."""
    import random

    from robot_agent.core.directory import Directory
    from robot_agent.core.manager import Auction, Manager
    from robot_agent.core.outbox import Outbox
    from robot_agent.core.plugins import KindGuard
    from robot_agent.kinds import DEFAULT_KINDS
    from robot_agent.simnet import make_profile
    from schemas import Task

    rng = random.Random(seed)
    names = [f"r{i:04d}" for i in range(robots)]
    d = Directory(names[0], KindGuard(DEFAULT_KINDS, names[0], Counter()), {r: make_profile(r) for r in names})
    for r in names:
        d.heard(r, (rng.uniform(-100.0, 100.0), rng.uniform(-100.0, 100.0)), 0.0, 0.0)
    d.own_pose = (0.0, 0.0)  # the caller, names[0], knows where it is
    m = Manager(Outbox(names[0]), "team", 1, Norms(), directory=d)
    out: dict = {"robots": robots, "goals": {}}
    for k in goals:
        items = [Task(id=f"v{k}.{j}", kind="visit", params={"x": rng.uniform(-100.0, 100.0),
                                                              "y": rng.uniform(-100.0, 100.0)}) for j in range(k)]
        times, named = [], 0
        for _ in range(samples):
            a = Auction(id="a", items=tuple(t.id for t in items), bidders=set(), deadline=None, opened=0.0)
            t = time.perf_counter()
            m._callees(a, set(names), items, 1.0)
            times.append((time.perf_counter() - t) * 1e3)
            named = len(a.bidders)
        out["goals"][str(k)] = {"ms": round(float(np.median(times)), 3), "samples_ms": [round(x, 3) for x in times],
                                "named": named}
    return out


def report_lines(result: dict) -> list[str]:
    """What ``hwrom bench startup`` prints below its table: import times and the solvers' times."""
    imp = result["import_ms"]
    lines = [f"import before joining: robot {imp['robot']} ms, bare zenoh client {imp['bare']} ms "
             f"(median of fresh interpreters)"]
    sol = result["assignment"]
    for shape, row in sol["shapes"].items():
        others = ", ".join(f"{k} {row[f'{k}_ms']} ms" for k in ("scipy", "lap") if f"{k}_ms" in row)
        lines.append(f"assignment {shape}: robot's solver (pure Python) {row['python_ms']} ms; {others}; "
                     f"{'same optimum' if row['agree'] else 'DIFFERENT OPTIMA'}")
    big = sol["shapes"].get("200x200")
    if big is not None:
        met = "met" if big["python_ms"] <= sol["target_ms"] else "not met"
        lines.append(f"assignment 200x200 target {sol['target_ms']:g} ms: {met}")
    for n, sec in (result.get("secure") or {}).items():
        if n == "goal_join_delta_ms":
            continue
        for kind in ("robot", "fork"):
            e = sec[kind]
            lines.append(f"secured {kind} N={n}: joined median {e['joined_ms_secured']} ms vs plain "
                         f"{e['joined_ms_plain']} ms: {e['join_delta_ms']:+} ms (x{e['join_ratio']}), PSS "
                         f"{e['pss_delta_mb']:+} MB; goal <= +{e['goal_ms']:g} ms: "
                         f"{'met' if e['within_goal'] else 'NOT met'}")
    cal = result.get("callees")
    if cal is not None:
        lines += [f"one call of {k} goal(s) among {cal['robots']} robots: {row['ms']} ms to name its {row['named']} "
                  f"bidders" for k, row in cal["goals"].items()]
    return lines


#: the sets of processes started for each N: a bare client and a robot by exec, and a robot forked
SETS = {"bare": "exec", "robot": "exec", "fork": "fork"}


def _start_set(kind: str, n: int, endpoint: str, log_dir: Path, tag: str, secured: bool = False) -> dict:
    """Start ``n`` processes of ``kind`` (:data:`SETS`) at once; times to join and memory, then stop them all.

    A ``fork`` set's first spawn includes starting the fork server (its imports), as a run's does.
    ``secured`` (robots only): the set joins a router of its own with throwaway keys, mutual TLS and the
    society's access control (``endpoint`` unused); the keys are made before the clock starts.
    """
    society = f"startup{tag}{kind}{'s' if secured else ''}"
    set_dir = log_dir / (kind + ("-secured" if secured else ""))
    keys = Keys(society)
    ids = robot_ids(n)
    sc = Scenario(society=society, robots=max(n, 1), norms=Norms())
    with contextlib.ExitStack() as stack:
        secure = None
        net = NetConfig(connect=(endpoint,))
        if secured:
            from hwrom.secure.run import SecureRun

            set_dir.mkdir(parents=True, exist_ok=True)
            secure = SecureRun.prepare(set_dir, society, ids, None)
            endpoint = stack.enter_context(EmbeddedRouter(**secure.router_kwargs())).endpoint
            net = secure.client_net(endpoint, RunOptions().lease_ms)
        return _timed_set(kind, n, endpoint, set_dir, sc, keys, ids, net, secure)


def _timed_set(kind: str, n: int, endpoint: str, set_dir: Path, sc: Scenario, keys: Keys, ids: list[str],
               net: NetConfig, secure) -> dict:
    inbox: "queue.SimpleQueue[Incoming]" = queue.SimpleQueue()
    joined: dict[str, float] = {}
    with Transport(net, inbox=inbox) as t, ProcessGroup(set_dir, spawn=SETS[kind]) as group:  # type: ignore[arg-type]
        t.watch_alive(keys.alive_all, "alive")
        spawned: dict[str, float] = {}
        pids: dict[str, int] = {}
        for i, rid in enumerate(ids):
            if kind in ("robot", "fork"):
                args = robot_args(rid, sc, endpoint, set_dir, RunOptions(), (float(i), 0.0), secure=secure)
            else:
                args = ["hwrom.bench.bare_client", "--connect", endpoint, "--society", sc.society, "--id", rid]
            spawned[rid] = time.perf_counter()
            pids[rid] = group.spawn(rid, args).popen.pid
        deadline = time.monotonic() + 30.0 + 1.0 * n
        while len(joined) < n:
            if group.exited():
                names = ", ".join(p.name for p in group.exited())
                raise RuntimeError(f"{kind} process exited before joining: {names} (logs in {set_dir})")
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"only {len(joined)} of {n} {kind} processes joined in time")
            try:
                item = inbox.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            rid = Keys.last_segment(item.key)
            if item.alive and rid in spawned and rid not in joined:
                joined[rid] = time.perf_counter()
        time.sleep(SETTLE_S)  # a benchmark may wait: memory after the first heartbeats, not during start
        mem = [memory_detail(pids[rid]) for rid in ids]
    joined_ms = [(joined[r] - spawned[r]) * 1e3 for r in ids]
    rss = [m["rss_mb"] for m in mem]
    pss = [m["pss_mb"] for m in mem]
    uss = [m["uss_mb"] for m in mem]
    return {
        "uss_mb_median": round(float(np.median(uss)), 2), "uss_mb": uss,
        "threads_median": float(np.median([m["threads"] for m in mem])),
        "joined_ms_median": round(float(np.median(joined_ms)), 1), "joined_ms_max": round(max(joined_ms), 1),
        "per_process_ms": round((max(joined.values()) - min(spawned.values())) * 1e3 / n, 1),
        "rss_mb_median": round(float(np.median(rss)), 2), "rss_mb_max": round(max(rss), 2),
        "pss_mb_median": round(float(np.median(pss)), 2),
        "joined_ms": [round(x, 1) for x in joined_ms], "rss_mb": rss, "pss_mb": pss,
    }


TARGET_SECURE_JOIN_DELTA_MS = 20.0  #: a secured robot joins at most this much later than a plain one (issue 24)


def secure_effect(plain: dict, secured: dict) -> dict:
    """A secured set of processes against a plain one of the same kind and N: the join's median delta (ms)
    and ratio, the memory's, and whether the delta is within :data:`TARGET_SECURE_JOIN_DELTA_MS`."""
    delta = round(secured["joined_ms_median"] - plain["joined_ms_median"], 1)
    return {"joined_ms_plain": plain["joined_ms_median"], "joined_ms_secured": secured["joined_ms_median"],
            "join_delta_ms": delta,
            "join_ratio": round(secured["joined_ms_median"] / plain["joined_ms_median"], 3)
            if plain["joined_ms_median"] else None,
            "per_process_delta_ms": round(secured["per_process_ms"] - plain["per_process_ms"], 1),
            "pss_delta_mb": round(secured["pss_mb_median"] - plain["pss_mb_median"], 2),
            "uss_delta_mb": round(secured["uss_mb_median"] - plain["uss_mb_median"], 2),
            "goal_ms": TARGET_SECURE_JOIN_DELTA_MS, "within_goal": delta <= TARGET_SECURE_JOIN_DELTA_MS}


def _secure_sets(n: int, endpoint: str, tmp: Path) -> dict:
    """Plain and secured sets of robots by exec and by fork, in the order plain, secured, secured, plain
    (so a drift of the machine's load falls on both arms alike); each kind's effect and both sets."""
    d = tmp / f"n{n}-secure"
    robot = _start_set("robot", n, endpoint, d, f"n{n}p")
    robot_s = _start_set("robot", n, endpoint, d, f"n{n}p", secured=True)
    fork_s = _start_set("fork", n, endpoint, d, f"n{n}p", secured=True)
    fork = _start_set("fork", n, endpoint, d, f"n{n}p")
    return {"robot": secure_effect(robot, robot_s), "fork": secure_effect(fork, fork_s),
            "sets": {"robot": robot, "robot_secured": robot_s, "fork": fork, "fork_secured": fork_s}}


def run_startup_bench(robot_counts: list[int], secure: bool = False) -> dict:
    """For each N: the bare clients' and the robots' start and memory, and the robots' import time.
    With ``secure`` also, per N, :func:`_secure_sets` under ``out["secure"][N]``.

    Raises:
        RuntimeError: a process exited or did not join within 30 s + 1 s per process.
    """
    out: dict = {"targets": {"rss_mb": TARGET_RSS_MB, "joined_ms": TARGET_JOINED_MS, "fork_uss_mb": TARGET_USS_MB,
                             "fork_pss_mb": TARGET_PSS_MB, "fork_joined_ms": TARGET_FORK_JOINED_MS},
                 "import_ms": {kind: import_ms(kind) for kind in IMPORTS}, "assignment": solver_times(),
                 "callees": callee_times(), "robots": {}}
    with EmbeddedRouter() as router, tempfile.TemporaryDirectory(prefix="hwrom-startup-") as tmp:
        for n in robot_counts:
            bare = _start_set("bare", n, router.endpoint, Path(tmp) / f"n{n}", f"n{n}")
            robot = _start_set("robot", n, router.endpoint, Path(tmp) / f"n{n}", f"n{n}")
            fork = _start_set("fork", n, router.endpoint, Path(tmp) / f"n{n}", f"n{n}")
            out["robots"][str(n)] = {
                "fork_pss_mb": fork["pss_mb_median"], "fork_uss_mb": fork["uss_mb_median"],
                "uss_mb": robot["uss_mb_median"], "fork_joined_ms": fork["joined_ms_median"],
                "fork_per_process_ms": fork["per_process_ms"], "fork_threads": fork["threads_median"],
                "fork": fork,
                "rss_mb": robot["rss_mb_median"], "bare_rss_mb": bare["rss_mb_median"],
                "pss_mb": robot["pss_mb_median"], "bare_pss_mb": bare["pss_mb_median"],
                "joined_ms": robot["joined_ms_median"], "bare_joined_ms": bare["joined_ms_median"],
                "joined_ms_max": robot["joined_ms_max"],
                "per_process_ms": robot["per_process_ms"], "bare_per_process_ms": bare["per_process_ms"],
                "fork_uss_met": fork["uss_mb_median"] <= TARGET_USS_MB,
                "fork_pss_met": fork["pss_mb_median"] <= TARGET_PSS_MB,
                "fork_joined_met": fork["joined_ms_median"] <= TARGET_FORK_JOINED_MS,
                "rss_met": robot["rss_mb_median"] <= TARGET_RSS_MB,
                "joined_met": robot["joined_ms_median"] <= TARGET_JOINED_MS,
                "robot": robot, "bare": bare,
            }
            if secure:
                out.setdefault("secure", {"goal_join_delta_ms": TARGET_SECURE_JOIN_DELTA_MS})[str(n)] = \
                    _secure_sets(n, router.endpoint, Path(tmp))
    return out
