"""Recovery from faults on real processes: ``hwrom bench recovery``.

Each trial is one small ``hwrom chaos`` run (router, world, 7 robot processes sweeping a
12 m x 12 m area split in four: the society, the sweep's team at level 1, four leaves)
with one fault injected 1.5 s after the task was submitted (every leaf held, its holder on
its way), aimed by role at a robot that has something to lose:

=========================  =====================================================  =========
measure                    fault                                                  target
=========================  =====================================================  =========
``kill_team_leader``       SIGKILL of the sweep team's leader                     < 50 ms
``kill_society_leader``    SIGKILL of the society leader                          < 50 ms
``kill_member``            SIGKILL of a leaf holder that leads no team            < 50 ms
``pause_team_leader``      SIGSTOP (2 s) of the team's leader, heartbeat 0.1 s,   < 600 ms
                           suspicion timeout 0.5 s
``pause_society_leader``   the same, of the society leader                        < 600 ms
=========================  =====================================================  =========

What is timed is the harness's own figure (:func:`hwrom.harness.recovery.fault_metrics` on the
run's merged history, wall-clock ``ts`` of every process's events file): from the fault's
record (taken just before the signal) to the last recovery step, a successor leading each
team the target led (or the society, in a higher term) and each task it held awarded to,
handed over to or confirmed by another robot. ``detect`` is the first robot that noticed.
Every trial's history is also checked (:func:`hwrom.harness.check.check`) and its violations are
counted; a trial that never recovered, or recovered after the target, misses its deadline.

The floor, measured in the same run between trials: a bare Zenoh client process
(:mod:`hwrom.bench.bare_client`: a session and a liveliness token, nothing else) SIGKILLed, timed
until a subscriber of another process sees its token go, on a router of the same lease.
No detection by the product can beat it; a kill's ``detect`` is this plus a robot's loop.

``--scenarios`` runs the built-in pursuit and sweep instead, each seed once fault-free and
once under one fault every 10 s (kill, pause, actuator, radio in turn; every other one aimed
at a leader, a level-1 team leader or the society leader), and compares the makespans (tasks
submitted to every task final).
"""

from __future__ import annotations

import itertools
import os
import queue
import signal
import statistics
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from hwrom.harness.chaos import run_chaos
from hwrom.harness.check import INVARIANTS
from hwrom.harness.nemesis import FaultSpec, Nemesis
from hwrom.harness.report import history_report
from hwrom.cli.procs import ProcessGroup
from hwrom.cli.run import RunOptions, run_scenario
from hwrom.cli.scenario import from_data, load
from hwrom_net.eventlog import read_run
from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, NetConfig, Transport
from schemas.scenario import FailureDetection, Scenario

LEASE_MS = 1000  #: Zenoh lease of every process, and of the floor's: a freeze is seen by heartbeats first
FAULT_AT_S = 1.5  #: s after the task's submission: every leaf is held, its holder on its way
PAUSE_S = 2.0  #: how long a SIGSTOP lasts: past the suspicion timeout, short of the run's end
#: the failure-detection norms of the freeze measures
FAST_DETECTION = FailureDetection(heartbeat_s=0.1, suspect_s=0.5)

#: the trials' society: 7 robots that start in a strip left of a 12 m x 12 m area they sweep (four 6 m x
#: 6 m leaves of two lanes), so a fault at 1.5 s hits holders on their way there
TRIAL_SCENARIO = {
    "name": "recovery-trial", "society": "recovery", "seed": 1, "timeout_s": 60.0, "robots": 7,
    "profile": {"capability": {"motion": {"max_speed": 2.0, "max_accel": 3.0, "radius": 0.3}}},
    "world": {"width": 26.0, "height": 14.0, "spawn_area": [1.0, 1.0, 5.0, 13.0]},
    "norms": {"cfp_timeout_s": 0.3, "award_timeout_s": 0.5},
    "tasks": [{"id": "area", "kind": "sweep", "params": {"x0": 12.0, "y0": 1.0, "x1": 24.0, "y1": 13.0,
                                                         "lane_m": 3.0, "max_area_alone": 36.0, "split": 4}}],
}


@dataclass(frozen=True)
class Measure:
    """One kind of trial: a fault aimed at a role, and the median it should recover within."""

    name: str
    action: str  #: kill | pause
    target: str  #: a nemesis role: team_leader | society_leader | holder (a member holding a task)
    target_ms: float
    what: str
    level: int | None = None
    detection: FailureDetection = field(default_factory=FailureDetection)

    def fault(self) -> FaultSpec:
        return FaultSpec(action=self.action, target=self.target, level=self.level, at_s=FAULT_AT_S,
                         duration_s=PAUSE_S if self.action == "pause" else None)


MEASURES = (
    Measure("kill_team_leader", "kill", "team_leader", 50.0, "SIGKILL of the level-1 team leader -> successor "
            "leading, its own leaf re-awarded", level=1),
    Measure("kill_society_leader", "kill", "society_leader", 50.0, "SIGKILL of the society leader -> a leader "
            "in a higher term, what it held re-awarded"),
    Measure("kill_member", "kill", "holder", 50.0, "SIGKILL of a leaf holder that leads nothing -> its leaf "
            "re-awarded"),
    Measure("pause_team_leader", "pause", "team_leader", 600.0, "SIGSTOP (2 s) of the level-1 team leader, "
            "heartbeat 0.1 s, suspicion 0.5 s -> successor leading, its leaf re-awarded", level=1,
            detection=FAST_DETECTION),
    Measure("pause_society_leader", "pause", "society_leader", 600.0, "SIGSTOP (2 s) of the society leader, "
            "heartbeat 0.1 s, suspicion 0.5 s -> a leader in a higher term", detection=FAST_DETECTION),
)
MEASURE_NAMES = tuple(m.name for m in MEASURES)


def trial_scenario(seed: int, detection: FailureDetection = FailureDetection()) -> Scenario:
    """The trials' scenario with spawn positions seeded by ``seed`` and the given detection norms."""
    return from_data(TRIAL_SCENARIO | {"seed": seed, "failure_detection": detection.model_dump()}, "<recovery-trial>")


# --- one trial --------------------------------------------------------------------------------

def _ms(s: float | None) -> float | None:
    return None if s is None else round(s * 1e3, 2)


def run_trial(m: Measure, seed: int, runs_dir: Path, secure: bool = False) -> dict:
    """One chaos run of the trial scenario under ``m``'s single fault; the fault's figures (ms) and the
    run's check. ``skipped`` when the role was vacant at the fault's time (nothing was injected).
    ``secure``: the run is secured (throwaway keys, mutual TLS, access control, signed messages), and
    ``refused`` counts what its robots refused, by reason."""
    sc = trial_scenario(seed, m.detection)
    nem = Nemesis(name=m.name, seed=seed, fault=(m.fault(),))
    report = run_chaos(sc, nem, seed, RunOptions(runs_dir=runs_dir, lease_ms=LEASE_MS, secure=secure))
    check = report["check"]
    fired = [f for f in report["nemesis"]["fired"] if "end_of" not in f]
    out = {"seed": seed, "run_dir": report["run_dir"], "result": report["result"], "reason": report["reason"],
           "secure": secure, "refused": report["messages"]["refused"],
           "tasks_done": report["tasks_done"], "tasks_total": report["tasks_total"],
           "violations": check["violations"], "violations_total": check["violations_total"],
           "violation_details": check["violation_details"][:3], "ok": report["ok"]}
    started = [f for f in check["faults"] if f["action"] == m.action]
    if not started:
        return out | {"skipped": (fired[0].get("skipped") or "; ".join(fired[0].get("errors", [])))
                      if fired else "not fired"}
    f = started[0]
    by = f["detected_by"]
    return out | {"target": f["target"], "roles": f["roles"], "detect_ms": _ms(f["detect_s"]),
                  "recover_ms": _ms(f["recover_s"]),
                  "steps_ms": {k: _ms(v) for k, v in f["recovered"].items()},
                  "detected_by": {"robot": by["robot"], "name": by["name"]} if by else None}


# --- the liveliness floor ---------------------------------------------------------------------

class LivelinessFloor:
    """Bare Zenoh client processes on a router of their own (:func:`liveliness_floor` builds one); a
    sample SIGKILLs one and times, on this process's clock, until its liveliness token's deletion
    reaches a subscriber here.

    Raises (from :meth:`sample`):
        RuntimeError: the clients did not come up within ``start_timeout_s``.
    """

    def __init__(self, router: EmbeddedRouter, transport: Transport, group: ProcessGroup, keys: Keys,
                 lease_ms: int = LEASE_MS, start_timeout_s: float = 30.0, gone_timeout_s: float = 5.0) -> None:
        self.router, self.transport, self.group, self.keys = router, transport, group, keys
        self.lease_ms = lease_ms
        self.start_timeout_s = start_timeout_s
        self.gone_timeout_s = gone_timeout_s
        self._ids = itertools.count()
        self.alive: set[str] = set()
        self.gone_at: dict[str, float] = {}

    def _pump(self, until: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                item = self.transport.inbox.get(timeout=left)
            except queue.Empty:
                continue
            seen = time.perf_counter()
            if item.tag == "alive":
                cid = Keys.last_segment(item.key)
                (self.alive.add if item.alive else self.alive.discard)(cid)
                if not item.alive:
                    self.gone_at[cid] = seen
        return True

    def sample(self, n: int) -> list[float | None]:
        """Start ``n`` bare clients, then SIGKILL them one at a time: ms from each kill to its token's
        deletion seen here (None: not seen within ``gone_timeout_s``)."""
        ids = [f"c{next(self._ids)}" for _ in range(n)]
        procs = {cid: self.group.spawn(cid, ["hwrom.bench.bare_client", "--connect", self.router.endpoint, "--society",
                                             self.keys.society, "--id", cid, "--lease-ms", str(self.lease_ms)])
                 for cid in ids}
        if not self._pump(lambda: set(ids) <= self.alive, self.start_timeout_s):
            raise RuntimeError(f"liveliness floor: {len(set(ids) & self.alive)} of {n} bare clients up in "
                               f"{self.start_timeout_s:.0f} s")
        out: list[float | None] = []
        for cid in ids:
            t0 = time.perf_counter()
            os.kill(procs[cid].popen.pid, signal.SIGKILL)
            seen = self._pump(lambda: cid in self.gone_at, self.gone_timeout_s)
            out.append(round((self.gone_at[cid] - t0) * 1e3, 3) if seen else None)
            procs[cid].popen.wait(timeout=10)
        return out


@contextmanager
def liveliness_floor(lease_ms: int = LEASE_MS) -> Iterator[LivelinessFloor]:
    """A :class:`LivelinessFloor` whose clients are all stopped by pid, and its sessions closed, on leaving."""
    with tempfile.TemporaryDirectory(prefix="hwrom-livefloor-") as tmp, EmbeddedRouter(lease_ms=lease_ms) as router, \
            Transport(NetConfig(connect=(router.endpoint,), lease_ms=lease_ms)) as transport, \
            ProcessGroup(Path(tmp)) as group:
        keys = Keys(f"livefloor{os.getpid()}")
        transport.watch_alive(keys.alive_all, "alive")
        yield LivelinessFloor(router, transport, group, keys, lease_ms)


# --- figures ------------------------------------------------------------------------------------

def stats_ms(samples: list[float | None]) -> dict:
    """``n``, ``median_ms``, ``p99_ms``, ``max_ms`` of the numbers among ``samples`` (None are missing)."""
    vals = [s for s in samples if s is not None]
    if not vals:
        return {"n": 0, "median_ms": None, "p99_ms": None, "max_ms": None}
    arr = np.asarray(vals, dtype=float)
    return {"n": len(vals), "median_ms": round(float(np.median(arr)), 2),
            "p99_ms": round(float(np.percentile(arr, 99)), 2), "max_ms": round(float(arr.max()), 2)}


def measure_row(m: Measure, trials: list[dict]) -> dict:
    """A measure's figures over its trials: every sample kept, median and p99, deadlines missed."""
    done = [t for t in trials if "skipped" not in t]
    recover = [t["recover_ms"] for t in done]
    detect = [t["detect_ms"] for t in done]
    rec, det = stats_ms(recover), stats_ms(detect)
    return {
        "what": m.what, "action": m.action, "role": m.target, "level": m.level,
        "failure_detection": m.detection.model_dump(), "target_ms": m.target_ms,
        "trials": len(trials), "faults": len(done), "skipped": len(trials) - len(done),
        "median_ms": rec["median_ms"], "p99_ms": rec["p99_ms"], "max_ms": rec["max_ms"],
        "detect_median_ms": det["median_ms"], "detect_p99_ms": det["p99_ms"],
        "not_recovered": sum(r is None for r in recover),
        "missed_deadline": sum(r is None or r > m.target_ms for r in recover),
        "target_met": rec["median_ms"] is not None and rec["median_ms"] < m.target_ms,
        "runs_not_ok": sum(not t["ok"] for t in trials),
        "violations": {k: sum(t["violations"].get(k, 0) for t in trials) for k in INVARIANTS},
        "recover_samples_ms": recover, "detect_samples_ms": detect,
        "runs": trials,
    }


def secure_effect(plain: dict, secured: dict) -> dict:
    """A measure's row secured against plain (:func:`measure_row`s of the same seeds): the recovery's and
    detection's median deltas (ms) and ratios, and what the secured runs refused, by reason."""
    def delta(k: str) -> float | None:
        a, b = plain[k], secured[k]
        return None if a is None or b is None else round(b - a, 2)

    def ratio(k: str) -> float | None:
        a, b = plain[k], secured[k]
        return round(b / a, 3) if a and b else None

    refused: dict[str, int] = {}
    for t in secured["runs"]:
        for k, v in (t.get("refused") or {}).items():
            refused[k] = refused.get(k, 0) + v
    return {"recover_median_ms_plain": plain["median_ms"], "recover_median_ms_secured": secured["median_ms"],
            "recover_delta_ms": delta("median_ms"), "recover_ratio": ratio("median_ms"),
            "detect_delta_ms": delta("detect_median_ms"), "detect_ratio": ratio("detect_median_ms"),
            "violations_secured": sum(secured["violations"].values()),
            "runs_not_ok_secured": secured["runs_not_ok"], "refused_secured": dict(sorted(refused.items()))}


def run_recovery_bench(trials: int = 10, measures: tuple[str, ...] = MEASURE_NAMES, floor_per_trial: int = 3,
                       seed: int = 1, runs_dir: Path = Path("runs") / "bench-recovery",
                       say: Callable[[str], None] = lambda line: None, secure: bool = False) -> dict:
    """``trials`` trials of each measure, interleaved (each round runs every measure once, each
    seed once per measure), with ``floor_per_trial`` liveliness-floor samples before every trial.
    With ``secure`` every trial also runs secured, same seed, the order of the two alternating by
    trial: ``measures_secured`` holds those rows and ``secure`` each measure's :func:`secure_effect`."""
    chosen = [m for m in MEASURES if m.name in measures]
    unknown = set(measures) - set(MEASURE_NAMES)
    if unknown or not chosen:
        raise ValueError(f"unknown measures {sorted(unknown)}; known: {', '.join(MEASURE_NAMES)}")
    runs_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, list[dict]] = {m.name: [] for m in chosen}
    secured: dict[str, list[dict]] = {m.name: [] for m in chosen}
    floor: list[float | None] = []
    t_start = time.monotonic()
    with liveliness_floor() as lf:
        for i in range(trials):
            for m in chosen:
                floor += lf.sample(floor_per_trial) if floor_per_trial else []
                for arm in ((False, True) if i % 2 == 0 else (True, False)) if secure else (False,):
                    t = run_trial(m, seed + i, runs_dir, secure=arm)
                    (secured if arm else results)[m.name].append(t)
                    say(f"{m.name} seed {seed + i}{' secured' if arm else ''}: " +
                        (f"skipped ({t['skipped']})" if "skipped" in t else
                         f"{t['target']} detect {t['detect_ms']} ms, recover {t['recover_ms']} ms, "
                         f"{t['violations_total']} violations, {t['result']}"))
    rows = {m.name: measure_row(m, results[m.name]) for m in chosen}
    extra: dict = {}
    if secure:
        extra["measures_secured"] = {m.name: measure_row(m, secured[m.name]) for m in chosen}
        extra["secure"] = {name: secure_effect(rows[name], extra["measures_secured"][name]) for name in rows}
    return {
        "trials": trials, "seed": seed, "lease_ms": LEASE_MS, "fault_at_s": FAULT_AT_S, "pause_s": PAUSE_S,
        "scenario": TRIAL_SCENARIO,
        "measured": "hwrom.harness.recovery.fault_metrics on each run's merged history (wall-clock ts of every "
                    "process's events file): the fault's record, taken just before the signal -> the last "
                    "recovery step (successor leading each team it led or the society in a higher term, each "
                    "task it held awarded/handed over/confirmed elsewhere); detect: the first robot's notice",
        "floor": {"what": "SIGKILL of a bare Zenoh client process -> its liveliness token's deletion seen by a "
                          "subscriber in another process, same router and lease (hwrom.bench.bare_client)",
                  **stats_ms(floor), "missed": sum(s is None for s in floor), "samples_ms": floor},
        "measures": rows, **extra,
        "wall_s": round(time.monotonic() - t_start, 1),
        "cpus": os.cpu_count(), "load_avg_after": [round(x, 2) for x in os.getloadavg()],
    }


# --- scenarios under one fault every 10 s ---------------------------------------------------------

#: how long each fault lasts (a killed robot is started again after it)
SCENARIO_DURATION_S = {"kill": 5.0, "pause": 3.0, "actuator": 5.0, "radio": 3.0}
#: the cycle of (fault, role): every other fault is aimed at a leader, and in each 16 every action hits a
#: level-1 team leader once, the society leader once and a member twice
SCENARIO_CYCLE = (
    ("kill", "team_leader"), ("pause", "member"), ("actuator", "society_leader"), ("radio", "member"),
    ("kill", "member"), ("pause", "team_leader"), ("actuator", "member"), ("radio", "society_leader"),
    ("kill", "society_leader"), ("pause", "member"), ("actuator", "team_leader"), ("radio", "member"),
    ("kill", "member"), ("pause", "society_leader"), ("actuator", "member"), ("radio", "team_leader"),
)


def scenario_nemesis(horizon_s: float, every_s: float = 10.0, seed: int = 1) -> Nemesis:
    """One fault every ``every_s`` from ``every_s`` on, in the order of :data:`SCENARIO_CYCLE`."""
    faults = []
    for k in itertools.count():
        at = every_s * (k + 1)
        if at >= horizon_s:
            break
        action, role = SCENARIO_CYCLE[k % len(SCENARIO_CYCLE)]
        faults.append(FaultSpec(action=action, target=role, level=1 if role == "team_leader" else None, at_s=at,
                                duration_s=SCENARIO_DURATION_S[action]))
    return Nemesis(name=f"one-every-{every_s:g}s", seed=seed, fault=tuple(faults))


class _Makespan:
    """A run's progress hook that notes when the tasks were submitted and when the run finished (s)."""

    def __init__(self) -> None:
        self.submitted: float | None = None
        self.finished: float | None = None

    def __call__(self, client, phase: str) -> None:
        if phase == "submitting tasks" and self.submitted is None:
            self.submitted = time.monotonic()
        elif phase == "finished" and self.finished is None:
            self.finished = time.monotonic()

    @property
    def s(self) -> float | None:
        return None if self.submitted is None or self.finished is None else round(self.finished - self.submitted, 3)


def _scenario_run(report: dict, check: dict, span: _Makespan) -> dict:
    return {"run_dir": report["run_dir"], "result": report["result"], "reason": report["reason"],
            "tasks_done": report["tasks_done"], "tasks_total": report["tasks_total"],
            "captured": report.get("captured", []), "makespan_s": span.s,
            "violations": check["violations"], "violations_total": check["violations_total"],
            "violation_details": check["violation_details"][:3]}


def run_scenarios(names: tuple[str, ...] = ("pursuit", "sweep"), runs: int = 2, seed: int = 1,
                  robots: int | None = None, every_s: float = 10.0, runs_dir: Path = Path("runs") / "bench-recovery",
                  say: Callable[[str], None] = lambda line: None) -> dict:
    """Per scenario, ``runs`` seeds (``seed``, ``seed + 1``, ...: the world's seed and the nemesis's):
    each run fault-free, then under :func:`scenario_nemesis`; makespans, their ratio, violations."""
    runs_dir.mkdir(parents=True, exist_ok=True)
    out: dict[str, dict] = {}
    for name in names:
        rows = []
        for s in range(seed, seed + runs):
            sc = load(name, seed=s, robots=robots)
            opts = RunOptions(runs_dir=runs_dir, lease_ms=LEASE_MS)
            span = _Makespan()
            base = run_scenario(sc, opts, span)
            base_check = history_report(read_run(Path(base["run_dir"])))
            clean = _scenario_run(base, base_check, span)
            nem = scenario_nemesis(sc.timeout_s, every_s, s)
            span = _Makespan()
            rep = run_chaos(sc, nem, s, opts, progress=span)
            faulted = _scenario_run(rep, rep["check"], span)
            faulted["fired"] = [f for f in rep["nemesis"]["fired"] if "end_of" not in f]
            faulted["fault_summary"] = rep["check"]["fault_summary"]
            both = clean["result"] == "ok" and faulted["result"] == "ok"
            ratio = round(faulted["makespan_s"] / clean["makespan_s"], 3) if both else None
            rows.append({"seed": s, "fault_free": clean, "faulted": faulted, "makespan_ratio": ratio})
            say(f"{name} seed {s}: fault-free {clean['makespan_s']} s ({clean['result']}, "
                f"{clean['violations_total']} violations), faulted {faulted['makespan_s']} s ({faulted['result']}, "
                f"{faulted['violations_total']} violations, {len(faulted['fired'])} faults), ratio {ratio}")
        ratios = [r["makespan_ratio"] for r in rows if r["makespan_ratio"] is not None]
        out[name] = {
            "robots": sc.robots, "runs": runs, "seeds": [r["seed"] for r in rows],
            "target_ratio": 2.0,
            "fault_free_ok": sum(r["fault_free"]["result"] == "ok" for r in rows),
            "faulted_ok": sum(r["faulted"]["result"] == "ok" for r in rows),
            "makespan_ratio_median": round(statistics.median(ratios), 3) if ratios else None,
            "makespan_ratio_max": max(ratios) if ratios else None,
            "over_target": sum(x > 2.0 for x in ratios),
            "violations_faulted": {k: sum(r["faulted"]["violations"].get(k, 0) for r in rows) for k in INVARIANTS},
            "violations_fault_free": {k: sum(r["fault_free"]["violations"].get(k, 0) for r in rows)
                                      for k in INVARIANTS},
            "rows": rows,
        }
    return {"every_s": every_s, "cycle": [list(x) for x in SCENARIO_CYCLE], "durations_s": SCENARIO_DURATION_S,
            "lease_ms": LEASE_MS,
            "makespan": "the run's tasks submitted -> every task final (and every evader captured), wall clock",
            "scenarios": out, "cpus": os.cpu_count(), "load_avg_after": [round(x, 2) for x in os.getloadavg()]}
