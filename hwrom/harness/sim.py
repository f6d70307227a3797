"""The same nemesis on the simulated network (:class:`robot_agent.simnet.SimNet`): many seeds, same checker.

A scenario's robots run the real sans-IO core in one process on a manual clock; bodies are
kinematic (a task with a route takes its travel time). Faults map onto what the simulated
network offers:

* ``kill`` -> ``SimNet.crash``; a kill with a duration, and ``restart``, add the robot again
  with the same id and profile (a fresh core, as a new process has);
* ``pause`` -> the robot frozen (:class:`HarnessSimNet`): it receives nothing, its timers and
  its body stop; its peers see its liveliness go after ``lease_s``; on resume it sees its own
  session's peers go and come back (as a real SIGSTOP past the lease does) and its body goes on;
* ``radio`` -> nothing reaches the robot and nothing it sends gets out, clients included; its
  liveliness stays (as the world's radio model does: only heartbeats can tell);
* ``actuator`` / ``battery`` -> the core's ``update_body`` with the actuator broken or the
  battery at ``value``; ``sensor`` is not simulated (there is no sensing) and is logged so;
* ``forge`` -> the society is secured (:mod:`hwrom.harness.simsign`: every delivery sealed and
  opened by the product's own Signer and Verifier) and hostile traffic
  (:mod:`hwrom.harness.hostile`) is sent at ``rate_hz`` while the fault lasts; the result's
  ``security`` counts each refusal by reason.

Evaders are sighted once by a seeded robot at the start (the simulation has no sensing).
The simulated log and the faults become one history with wall-clock-like ``ts`` (``SIM_EPOCH``
plus simulated seconds), checked by :func:`hwrom.harness.report.history_report`.
"""

from __future__ import annotations

import random
import statistics
from collections import Counter
import time
from typing import Callable, Iterable

from hwrom.cli.org import assemble
from hwrom.cli.run import robot_ids
from robot_agent.core import ElectionTimes
from robot_agent.simnet import LogEntry, SimNet
from schemas import CooperativeRobot, Interface
from schemas.scenario import Scenario
from schemas.world import partition_group

from .check import INVARIANTS, Limits
from .driver import Driver
from .faults import SOURCE
from .nemesis import Nemesis, OrgView, ms, org_view
from .report import history_report
from .simsign import SimSigning

SIM_EPOCH = 1_700_000_000.0  #: ts of simulated time 0
WARM_UP_S = 2.0  #: simulated seconds for the society to elect its leader before the tasks
SIM_TIME_FACTOR = 10.0  #: a simulated run may last this many times the scenario's timeout (sim bodies are slow)
WALL_S = 600.0  #: wall-clock seconds one simulated run may take before the guard ends it (reported)
SLICE_MS = 5000  #: the sim advances at most this far (simulated ms) between two looks at the wall clock


class HarnessSimNet(SimNet):
    """:class:`SimNet` with a frozen robot and a silent radio, which the fault harness needs.

    Both are built on SimNet's internals (``alive``, ``armed``, ``_reachable``, ``_membership``);
    they belong in SimNet itself, where they would need none of that.
    """

    def __init__(self, *args, lease_s: float = 1.0, **kw) -> None:
        super().__init__(*args, **kw)
        self.lease_s = lease_s
        self.silent: set[str] = set()  #: robots whose radio is cut
        #: robot -> radio group under a partition (absent: group 0): robots hear only their own group, and
        #: tokens stay (the world's radio model, as on real processes: the Zenoh routers still see everyone)
        self.groups: dict[str, int] = {}
        self.frozen: dict[str, float] = {}  #: robot -> when it was frozen
        self.signing: SimSigning | None = None  #: set before the first robot: deliveries sealed and verified

    def _deliver(self, sender: str, to: str, msg) -> None:
        if self.signing is None or to in self.clients:
            super()._deliver(sender, to, msg)
            return
        f = self.faults
        if not self._reachable(sender, to) or self.rng.random() < f.drop:
            return
        data = self.signing.seal(sender, msg)
        for _ in range(2 if self.rng.random() < f.duplicate else 1):
            self.deliver_bytes(sender, to, data, self.rng.uniform(*f.delay))

    def deliver_bytes(self, sender: str, to: str, data: bytes, delay: float = 0.0, hostile: str | None = None) -> None:
        """Bytes put on ``to``'s keys by ``sender`` (a robot, or an attacker's name): verified on arrival."""
        def arrive() -> None:
            r = self.robots.get(to)
            if self.signing is None or r is None or not r.alive or not self._reachable(sender, to):
                return
            if self._later_if_busy(to, arrive):
                return
            m = self.signing.open(to, data, self.now, hostile)
            if m is None:
                return
            self.delivered += 1
            r.core.receive(m, self.now)
            self._after(to)
        self.at(self.now + delay, arrive)

    def _reachable(self, a: str, b: str) -> bool:
        if a != b and (a in self.silent or b in self.silent):
            return False
        if self.groups and a != b and a in self.robots and b in self.robots \
                and self.groups.get(a, 0) != self.groups.get(b, 0):
            return False
        return super()._reachable(a, b)

    def add_robot(self, robot_id: str, *args, **kw):
        if self.signing is not None:  # its new life signs before its first message
            self.signing.new_life(robot_id, self._lives.get(robot_id, 0) + 1)
        r = super().add_robot(robot_id, *args, **kw)
        for other_id, since in self.frozen.items():
            if other_id != robot_id and self.now - since < self.lease_s:
                # a frozen robot's token stays until its lease runs out: a newcomer sees it too (before, it
                # did not, and newcomers beside a frozen leader elected one of their own in a majority of
                # the robots they saw)
                self._membership(robot_id, other_id, True)
        return r

    def pause(self, robot_id: str) -> None:
        r = self.robots[robot_id]
        if not r.alive or robot_id in self.frozen:
            return
        r.alive = False  # deliveries, timers and its body's progress all skip a robot that is not alive
        since = self.frozen[robot_id] = self.now
        self.log.append(LogEntry(self.now, robot_id, "frozen", r.core.society.term, {}))

        def expire() -> None:  # its lease runs out only if it is still frozen (a short stop goes unseen)
            if self.frozen.get(robot_id) != since:
                return
            for other_id, other in self.robots.items():
                if other.alive:
                    self._membership(other_id, robot_id, False)
        self.at(self.now + self.lease_s, expire)

    def resume(self, robot_id: str) -> None:
        since = self.frozen.pop(robot_id, None)
        if since is None:
            return
        r = self.robots[robot_id]
        r.alive, r.armed = True, None
        r.core.resumed(self.now - since, self.now)  # as the agent's loop sees it: the core's clock leaves it out
        expired = self.now - since >= self.lease_s
        for other_id, other in self.robots.items():
            if other_id == robot_id:
                continue
            # a robot frozen for less than its lease still has its token
            present = other.alive or self.now - self.frozen.get(other_id, -1e18) < self.lease_s
            if expired and other.alive:  # its session expired: the others see it come back (it sees the
                # present ones go and come back within ms, which the agent's loop settles: RESUME_SETTLE_S)
                self._membership(other_id, robot_id, True)
            if not present:
                self._membership(robot_id, other_id, False)  # gone meanwhile: Zenoh tells it once it runs
            if present:
                # what changed while it was frozen reaches it now (its deliveries were skipped meanwhile);
                # a robot it already knows is ignored by the core
                self._membership(robot_id, other_id, True)
        r.executing.clear()
        h = next((h for h in r.core.contractor.held if not h.leading), None)
        if h is not None:  # its body goes on with what it was doing
            self._execute(robot_id, h.task)
        self._after(robot_id)


class SimNemesis:
    """Drives one :class:`SimNet` under a nemesis and records the faults as harness events."""

    def __init__(self, net: HarnessSimNet, profiles: dict[str, CooperativeRobot], poses: dict[str, tuple[float, float]],
                 nemesis: Nemesis, seed: int, horizon_s: float) -> None:
        self.net = net
        self.profiles = profiles
        self.poses = poses
        self.driver = Driver(nemesis, seed, horizon_s)
        self.seed = seed
        self.faults: list[dict] = []
        self.forging: dict[str, object] = {}  #: "mode/robot" -> the running forge's token

    def forge(self, mode: str, robot: str, active: bool, rate_hz: float | None) -> None:
        """Start (or end) hostile traffic as ``mode`` aimed at ``robot``, at ``rate_hz`` messages a second."""
        net, signing, key = self.net, self.net.signing, f"{mode}/{robot}"
        self._record(action="forge", target=robot, active=active, mode=mode, rate_hz=rate_hz)
        if not active or signing is None:
            self.forging.pop(key, None)
            return
        forger, token, step = signing.forger(mode, robot, self.seed), object(), 1.0 / (rate_hz or 1.0)
        self.forging[key] = token

        def send() -> None:
            if self.forging.get(key) is not token:
                return
            term = max((r.core.society.term for r in net.robots.values() if r.alive), default=0)
            m = forger.next(term, net.now)
            signing.forged[m.kind] += 1
            for to in [m.to] if m.to is not None else [rid for rid, r in net.robots.items() if r.alive]:
                signing.expected[m.expect] += 1
                net.deliver_bytes(robot if mode == "insider" else "mallory", to, m.data, 0.0005, hostile=m.kind)
            net.at(net.now + step, send)
        net.at(net.now, send)

    def view(self) -> OrgView:
        live = [rid for rid, r in self.net.robots.items() if r.alive]
        tree = assemble([n for rid in live for n in self.net.robots[rid].core.org_nodes()])
        return org_view(tree, live)

    def _record(self, **data: object) -> None:
        self.faults.append({"kind": "event", "ts": SIM_EPOCH + self.net.now, "robot": SOURCE, "term": 0,
                            "name": "fault", "data": data})

    def do(self, action: str, robot: str, active: bool, value: float | None) -> None:
        net = self.net
        if robot not in net.robots:
            raise ValueError(f"unknown robot {robot}")
        r = net.robots[robot]
        if action.startswith("forge:"):
            self.forge(action.split(":", 1)[1], robot, active, value)
            return
        self._record(action=action, target=robot, active=active, value=value)
        if action in ("kill", "restart"):
            net.resume(robot)  # a frozen robot can be killed too
            if r.alive:
                net.crash(robot)
            if action == "restart":
                self._start(robot)
        elif action == "start":
            self._start(robot)
        elif action == "pause":
            net.pause(robot)
        elif action == "resume":
            net.resume(robot)
        elif action == "radio":
            (net.silent.add if active else net.silent.discard)(robot)
        elif action == "partition":
            group = partition_group(active, value)
            group = 1 if group is None else group  # (a nemesis file's value is checked when it is loaded)
            if group:
                net.groups[robot] = group
            else:
                net.groups.pop(robot, None)
        elif action == "actuator":
            net.body(robot, 1.0, not active)
        elif action == "battery":
            net.body(robot, (0.0 if value is None else value) if active else 1.0, True)
        elif action == "sensor":
            self.faults[-1]["data"]["note"] = "not simulated"

    def _start(self, robot: str) -> None:
        self.net.add_robot(robot, self.net.robots[robot].pose, profile=self.profiles[robot])


def build(sc: Scenario, seed: int, secure: bool = False
          ) -> tuple[HarnessSimNet, dict[str, CooperativeRobot], dict[str, tuple[float, float]]]:
    """The scenario's society on a simulated network seeded by ``seed`` (robots at seeded spawn poses);
    ``secure``: every delivery signed and verified (:class:`SimSigning`)."""
    rng = random.Random(seed)
    fd = sc.failure_detection
    net = HarnessSimNet(seed=seed, norms=sc.norms, voters=sc.voters, web=sc.web,
                        times=ElectionTimes(heartbeat_s=fd.heartbeat_s, suspect_s=fd.suspect_s))
    if secure:
        net.signing = SimSigning(sc.society, robot_ids(sc.robots), seed)
    x0, y0, x1, y1 = sc.world.spawn_area or (0.0, 0.0, sc.world.width, sc.world.height)
    profiles, poses = {}, {}
    for rid in robot_ids(sc.robots):
        profiles[rid] = CooperativeRobot(id=rid, capability=sc.profile.capability, resource=sc.profile.resource,
                                         interface=Interface(key_prefix=f"hwrom/{sc.society}/inbox/{rid}"))
        poses[rid] = (rng.uniform(x0, x1), rng.uniform(y0, y1))
        net.add_robot(rid, poses[rid], profile=profiles[rid])
    return net, profiles, poses


def history(net: SimNet, faults: Iterable[dict] = ()) -> list[dict]:
    """The simulated network's log as one history, with the harness's ``faults`` (their ``ts`` on
    ``SIM_EPOCH``): a fault first, then what it caused at the same simulated instant (the sort is stable)."""
    events = list(faults) + [{"kind": "event", "ts": SIM_EPOCH + e.t, "robot": e.robot, "term": e.term,
                              "name": e.name, "data": dict(e.data)} for e in net.log]
    events.sort(key=lambda e: e["ts"])
    return events


def run_sim(sc: Scenario, nemesis: Nemesis, seed: int, limits: Limits = Limits(), wall_s: float = WALL_S,
            keep_history: bool = False) -> dict:
    """One seeded simulated run under ``nemesis``: ``finished``, simulated seconds, the check.

    The run ends by its horizon (the scenario's timeout times ``SIM_TIME_FACTOR``, s simulated) whatever
    the nemesis, or when ``wall_s`` seconds of wall time have passed (``guard`` says which ended an
    unfinished run). The schedule's clock is whole ms: the sim is brought to each due time and the
    driver fires what is due at that very time (no due time is compared in floats).
    ``keep_history``: the run's whole history (events) under ``history`` too.
    """
    net, profiles, poses = build(sc, seed, secure=any(f.action == "forge" for f in nemesis.fault))
    try:
        return _run(net, profiles, poses, sc, nemesis, seed, limits, wall_s, keep_history)
    finally:
        if net.signing is not None:
            net.signing.close()


def _run(net: HarnessSimNet, profiles: dict[str, CooperativeRobot], poses: dict[str, tuple[float, float]],
         sc: Scenario, nemesis: Nemesis, seed: int, limits: Limits, wall_s: float, keep_history: bool) -> dict:
    net.run_for(WARM_UP_S)
    rng = random.Random(seed + 1)
    ids = sorted(net.robots)
    for task in sc.tasks:
        net.submit(task)
    for ev in sc.world.evaders:
        net.sight(rng.choice(ids), ev.id, ev.x, ev.y)
    wanted = [t.id for t in sc.tasks] + [f"capture-{ev.id}" for ev in sc.world.evaders]

    def finished() -> bool:
        return all(net.task_state(t) in ("done", "failed") for t in wanted)

    horizon = sc.timeout_s * SIM_TIME_FACTOR
    horizon_ms = ms(horizon)
    nem = SimNemesis(net, profiles, poses, nemesis, seed, horizon)
    t_start = net.now
    wall_end = time.monotonic() + wall_s
    now_ms, guard = 0, None
    while now_ms < horizon_ms and not finished() and guard is None:
        due = nem.driver.next_due_ms()
        target = horizon_ms if due is None else min(due, horizon_ms)
        while now_ms < target and not finished():
            now_ms = min(target, now_ms + SLICE_MS)
            net.run_until(finished, t_start + now_ms / 1000)
            if time.monotonic() > wall_end:
                guard = f"wall clock: {wall_s:g} s of wall time used at {net.now - t_start:.1f} s simulated"
                break
        if due is not None and due <= now_ms and not finished() and guard is None:
            nem.driver.step(due, nem.view, nem.do)
    if guard is None and not finished():
        guard = f"horizon: {horizon:g} s simulated"
    nem.driver.end_all(nem.do)
    net.run_for(0.5)  # let the ends of the faults settle into the log
    events = history(net, nem.faults)
    check = history_report(events, limits, max_witnesses=20)
    return ({"history": events} if keep_history else {}) | {"seed": seed, "finished": finished(), "sim_s": round(net.now - t_start, 3), "guard": guard,
            "states": {t: net.task_state(t) for t in wanted}, "fired": nem.driver.log,
            "violations": check["violations"], "violation_details": check["violation_details"],
            "faults": check["faults"], "ok": finished() and check["ok"] and _secure_ok(net)} \
        | ({"security": net.signing.summary({rid: r.core.stats for rid, r in net.robots.items()})}
           if net.signing is not None else {})


def _secure_ok(net: HarnessSimNet) -> bool:
    """A secured run fails when a forgery got past a verifier, or a robot's own message was refused (a replay
    that reached a robot started since the original is its core's to judge, and only reported)."""
    s = net.signing
    return s is None or (not s.legit_refused and not any(k != "replay" for k in s.passed))


def run_seeds(sc: Scenario, nemesis: Nemesis | Callable[[int], Nemesis], seeds: Iterable[int],
              limits: Limits = Limits(), wall_s: float = WALL_S, keep_runs: bool = False) -> dict:
    """Many seeded simulated runs: per-invariant totals, failing seeds, and per-action fault times.

    ``nemesis``: one for every seed, or a function of the seed (a generated nemesis per seed).
    ``keep_runs``: also return each run's own result under ``runs_detail`` (for the drawn distribution).
    """
    runs = []
    for s in seeds:
        nem = nemesis(s) if callable(nemesis) else nemesis
        try:
            runs.append(run_sim(sc, nem, s, limits, wall_s))
        except Exception as exc:  # noqa: BLE001 - a core that raises is a finding, reported with its seed
            runs.append({"seed": s, "finished": False, "ok": False, "states": {}, "faults": [], "fired": [], "guard": None,
                         "violations": {k: 0 for k in INVARIANTS}, "violation_details": [],
                         "error": f"{type(exc).__name__}: {exc}"})
    totals = {k: sum(r["violations"][k] for r in runs) for k in INVARIANTS}
    by_action: dict[str, dict[str, list[float]]] = {}
    for r in runs:
        for f in r["faults"]:
            row = by_action.setdefault(f["action"], {"detect_s": [], "recover_s": [], "none": [], "n": []})
            row["n"].append(r["seed"])
            for k in ("detect_s", "recover_s"):
                if f[k] is not None:
                    row[k].append(f[k])
            if f["recover_s"] is None:
                row["none"].append(r["seed"])
    faults = {a: {"faults": len(v["n"]),
                  "detect_median_s": round(statistics.median(v["detect_s"]), 4) if v["detect_s"] else None,
                  "recover_median_s": round(statistics.median(v["recover_s"]), 4) if v["recover_s"] else None,
                  "recover_max_s": round(max(v["recover_s"]), 4) if v["recover_s"] else None,
                  "not_recovered": len(v["none"])} for a, v in sorted(by_action.items())}
    failing = [r["seed"] for r in runs if not r["ok"]]
    errors = {r["seed"]: r["error"] for r in runs if "error" in r}
    guards = {r["seed"]: r["guard"] for r in runs if r.get("guard")}
    name = "random" if callable(nemesis) else nemesis.name
    out = {"scenario": sc.name, "nemesis": name, "runs": len(runs),
           "finished": sum(r["finished"] for r in runs), "violations": totals, "failing_seeds": failing,
           "errors": errors, "guards": guards,
           "faults": faults, "ok": not failing,
           "examples": [{"seed": r["seed"], "finished": r["finished"], "states": r["states"], "error": r.get("error"),
                         "violation_details": r["violation_details"][:3]} for r in runs if not r["ok"]][:5]}
    secured = [r["security"] for r in runs if "security" in r]
    if secured:  # a forge: every run's refusals (and what got through) summed by reason
        out["security"] = {k: dict(sum((Counter(r[k]) for r in secured), Counter()))
                           for k in ("refused", "forged", "passed", "to_core", "legit_refused", "core_refused")}
    if keep_runs:
        out["runs_detail"] = runs
    return out
