"""``hwrom bench web``: makespan and messages on the unbalanced sweeps, horizontal web off and on.

Every scenario of :data:`~hwrom.bench.web_scenarios.SCENARIOS` and every seed of
:data:`~hwrom.bench.web_scenarios.SEEDS` is run twice in one invocation, the web off and on
(``Scenario.web.enabled``), everything else equal:

* on the simulated network (default): :func:`hwrom.harness.sim.build` (the fault harness's
  own society, kinematic bodies, no faults), the tasks submitted after the warm-up;
  ``makespan_s`` is simulated seconds from the submit to the last task final. "Off" runs the
  same code as main: with the switch off the web sends nothing and changes nothing;
* on real processes (``real=True``): :func:`hwrom.cli.run.run_scenario` as ``hwrom up`` runs it
  (router, world, one process per robot); ``makespan_s`` from the first ``goal_accepted`` to
  the last task's ``done`` (wall seconds).

Per run: ``messages_per_subtask`` (every message the robots sent, heartbeats and team states
included, per allocated subtask: ``confirmed`` events), the web's own messages and moves
(``web_lent`` / ``web_borrowed`` events). Per scenario: the median of the per-seed ratios
on/off of makespan, and its spread. The sim's deliveries draw seeded delays, so any extra
message (a ``web_load``) reshuffles what comes after it: per-seed ratios scatter even where the
web moved nobody; read the medians over seeds.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from hwrom.cli import scenario as scenarios
from schemas import WebPolicy
from schemas.scenario import Scenario

from .web_scenarios import SCENARIOS, SEEDS

MAKESPAN_GOAL = 0.75  #: on/off makespan ratio the issue asks for (25 % shorter)
MESSAGES_GOAL = 12.0  #: messages per allocated subtask (issue 25)
WEB_EVENTS = ("web_asked", "web_lent", "web_borrowed", "web_refused")
SIM_LIMIT_S = 4000.0  #: simulated seconds a run may take before it is reported unfinished


def with_web(sc: Scenario, on: bool, policy: WebPolicy | None = None) -> Scenario:
    """``sc`` with the web switched ``on`` (its other norms from ``policy``, default the scenario's own)."""
    base = policy or sc.web
    return sc.model_copy(update={"web": base.model_copy(update={"enabled": on})})


def _figures(events: list[tuple[str, dict]], sent: int, web_sent: int, makespan: float | None,
             finished: bool) -> dict:
    confirmed = sum(1 for name, _ in events if name == "confirmed")
    moves = {k: sum(1 for name, _ in events if name == k) for k in WEB_EVENTS}
    lent = sum(len(d.get("robots", ())) for name, d in events if name == "web_lent")
    return {"finished": finished, "makespan_s": None if makespan is None else round(makespan, 2),
            "subtasks": confirmed, "messages": sent,
            "messages_per_subtask": round(sent / confirmed, 2) if confirmed else None,
            "web_messages": web_sent, "robots_lent": lent, **moves}


def run_sim_once(sc: Scenario, seed: int) -> dict:
    """One fault-free simulated run of ``sc`` with ``seed`` (see the module's doc)."""
    from hwrom.harness.sim import WARM_UP_S, build

    net, _, _ = build(sc, seed)
    net.run_for(WARM_UP_S)
    ids = [t.id for t in sc.tasks]
    for task in sc.tasks:
        net.submit(task)
    t0, sent0, log0 = net.now, net.sent, len(net.log)
    web_sent = [0]
    send = net._send

    def counting(sender, eff) -> None:  # the web's own share of what was sent
        if eff.msg.kind.startswith("web_"):
            web_sent[0] += 1
        send(sender, eff)
    net._send = counting
    finished = net.run_until(lambda: all(net.task_state(t) in ("done", "failed") for t in ids), t0 + SIM_LIMIT_S)
    events = [(e.name, e.data) for e in net.log[log0:]]
    out = _figures(events, net.sent - sent0, web_sent[0], net.now - t0 if finished else None, finished)
    out["states"] = {t: net.task_state(t) for t in ids}
    return out


def run_real_once(sc: Scenario, seed: int, runs_dir: Path) -> dict:
    """One run of ``sc`` on real processes, as ``hwrom up`` runs it (see the module's doc)."""
    from hwrom.cli.run import RunOptions, run_scenario
    from hwrom_net.eventlog import read_run

    sc = sc.model_copy(update={"seed": seed})
    report = run_scenario(sc, RunOptions(runs_dir=runs_dir))
    evs = read_run(Path(report["run_dir"]))
    ids = {t.id for t in sc.tasks}
    accepted = [e["ts"] for e in evs if e["name"] == "goal_accepted" and e["data"].get("task") in ids]
    done = {e["data"].get("task"): e["ts"] for e in evs if e["name"] == "done" and e["data"].get("task") in ids}
    finished = report["result"] == "ok" and set(done) == ids
    makespan = max(done.values()) - min(accepted) if finished and accepted else None
    kinds = report["messages"].get("sent_by_kind", {})
    web_sent = sum(v for k, v in kinds.items() if k.startswith("web_"))
    out = _figures([(e["name"], e["data"]) for e in evs], report["messages"]["sent_total"], web_sent, makespan,
                   finished)
    out.update({"result": report["result"], "reason": report["reason"], "run_dir": report["run_dir"]})
    return out


def run_web_bench(names: tuple[str, ...] = SCENARIOS, seeds: tuple[int, ...] = SEEDS, real: bool = False,
                  runs_dir: Path = Path("runs"), policy: WebPolicy | None = None) -> dict:
    """Every scenario and seed, web off then on; per-scenario medians and the goals (module doc)."""
    rows: dict[str, dict] = {}
    for name in names:
        sc = scenarios.load(name)
        runs = []
        for seed in seeds:
            pair = {}
            for on in (False, True):
                w0 = time.monotonic()
                s = with_web(sc, on, policy)
                r = run_real_once(s, seed, runs_dir) if real else run_sim_once(s, seed)
                r["wall_s"] = round(time.monotonic() - w0, 2)
                pair["on" if on else "off"] = r
            off, on_ = pair["off"]["makespan_s"], pair["on"]["makespan_s"]
            pair["seed"] = seed
            pair["makespan_ratio"] = round(on_ / off, 3) if off and on_ else None
            runs.append(pair)
        ratios = [p["makespan_ratio"] for p in runs if p["makespan_ratio"] is not None]
        med = lambda side, k: _median([p[side][k] for p in runs if p[side][k] is not None])  # noqa: E731
        rows[name] = {
            "seeds": list(seeds), "runs": runs,
            "makespan_off_s": med("off", "makespan_s"), "makespan_on_s": med("on", "makespan_s"),
            "makespan_ratio": _median(ratios), "ratio_min": min(ratios, default=None),
            "ratio_max": max(ratios, default=None),
            "messages_per_subtask_off": med("off", "messages_per_subtask"),
            "messages_per_subtask_on": med("on", "messages_per_subtask"),
            "robots_lent": sum(p["on"]["robots_lent"] for p in runs),
            "all_finished": all(p[s]["finished"] for p in runs for s in ("off", "on")),
            # runs that never finished are in ``runs`` (makespan None) and out of the medians: counted here
            "unfinished": {s: sum(not p[s]["finished"] for p in runs) for s in ("off", "on")},
        }
        r = rows[name]
        r["makespan_met"] = r["makespan_ratio"] is not None and r["makespan_ratio"] <= MAKESPAN_GOAL
        r["messages_met"] = r["messages_per_subtask_on"] is not None and r["messages_per_subtask_on"] <= MESSAGES_GOAL
    return {"driver": "processes" if real else "sim", "policy": (policy or WebPolicy()).model_dump(),
            "goals": {"makespan_ratio": MAKESPAN_GOAL, "messages_per_subtask": MESSAGES_GOAL},
            "scenarios": rows}


def _median(xs: list[float]) -> float | None:
    return round(statistics.median(xs), 3) if xs else None
