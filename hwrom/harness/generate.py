"""Generated nemeses: per seed, a nemesis drawn from every fault kind, role and level the harness has.

:func:`draw` is pure and deterministic in (seed, :class:`Space`): the same seed gives the same
:class:`Nemesis`, which :func:`to_toml` writes as a file that ``--nemesis FILE`` replays (its
``seed`` is the run's, so the simulated run is the same one). What a seed draws (docs/harness.md,
"Generated nemeses"):

* 5 to 10 fault starts (so that 3 fire when some find their role vacant), times in ms that are not
  round numbers, within the scenario's busy span;
* always one fault that takes the society leader out, early, and one at a team leader of a level
  the scenario has (:func:`probe` looks which levels exist in a fault-free simulated run), in half
  the seeds at the same ms as the society leader's;
* every kind: kill (most come back after their duration), restart, pause, radio, partition
  (a minority or a majority cut off), actuator, battery, sensor; at members, holders, random
  robots, leaders; durations from 0.2 s to 10 s (log-uniform);
* in 55% of the seeds a partition (a majority two times in three, 1 to 10 s), with one or two other
  faults started inside it (half of them at a leader); in 75% a burst: two or three faults within
  0.4 s; in a quarter a periodic line (2 or 3 starts).

:func:`fired` reads what actually fired, on whom, and whether that robot held the role then (from
the run's history, not from the lines drawn); :func:`distribution` sums it over seeds.
"""

from __future__ import annotations

import json
import math
import random
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from .nemesis import FaultSpec, Nemesis, ms, plan

#: every action a nemesis line can have, and how often one is drawn (a partition is drawn apart)
KINDS = {"kill": 4, "pause": 4, "radio": 3, "restart": 1, "actuator": 1, "battery": 1, "sensor": 1}
#: the roles a robot fault is aimed at, and how often
ROLES = {"holder": 4, "member": 1, "random": 1, "team_leader": 4, "society_leader": 2}
MIN_FAULTS, MAX_FAULTS = 3, 10
MIN_DURATION_S, MAX_DURATION_S = 0.2, 10.0
#: the kinds that take a robot out of the society (its roles must pass to another)
TAKES_OUT = ("kill", "restart", "pause", "radio")
PERMANENT_KILLS = 2  #: at most this many kills that never come back (the society keeps a majority)
LEADERS = ("society_leader", "team_leader")


@dataclass(frozen=True)
class Space:
    """What a scenario offers a nemesis: when its work goes on and which team levels it has."""

    span_s: float = 30.0  #: faults start within (start_s, span_s) s of the tasks' submission
    levels: tuple[int, ...] = (1, 2)  #: team levels that have leaders in a fault-free run
    start_s: float = 0.3  #: when the first task had a holder in a fault-free run (roles exist from then)


def _seconds(rng: random.Random, lo: float, hi: float) -> float:
    """A time in whole ms in [lo, hi]; a round one (whole or half second) is nudged off it."""
    t = rng.randint(ms(lo), ms(hi))
    if t % 500 == 0:
        nudge = rng.randint(1, 99)
        t = t + nudge if t + nudge <= ms(hi) else t - nudge
    return t / 1000


def _duration(rng: random.Random) -> float:
    d = math.exp(rng.uniform(math.log(MIN_DURATION_S), math.log(MAX_DURATION_S)))
    return min(MAX_DURATION_S, max(MIN_DURATION_S, round(d, 3)))


def _pick(rng: random.Random, weights: dict[str, int]) -> str:
    return rng.choices(list(weights), weights=list(weights.values()))[0]


def _role(rng: random.Random, space: Space, role: str | None = None) -> dict:
    role = role or _pick(rng, ROLES)
    if role == "team_leader" and not space.levels:
        role = "society_leader"  # a scenario without teams: the chain is the society's leader alone
    if role == "team_leader":
        return {"target": role, "level": rng.choice(space.levels)}
    return {"target": role}


def _fault(rng: random.Random, at_s: float, space: Space, kills: list[int], role: str | None = None) -> dict:
    """One robot fault (not a partition) at ``at_s``; ``kills`` counts the permanent kills drawn. A fault
    aimed at a leader by name (``role``) is one that takes it out of the society."""
    action = _pick(rng, {k: w for k, w in KINDS.items() if role is None or k in TAKES_OUT})
    line = {"action": action, **_role(rng, space, role), "at_s": at_s}
    if action == "restart":
        return line
    if action == "kill":
        if kills[0] < PERMANENT_KILLS and rng.random() < 0.3:
            kills[0] += 1
            return line  # it never comes back
    elif action in ("actuator", "battery") and rng.random() < 0.3:
        line["duration_s"] = None  # broken for good
    if action == "battery":
        line["value"] = round(rng.uniform(0.0, 0.3), 3)
    if action == "sensor":
        line["value"] = round(rng.uniform(0.2, 2.0), 3)
    if "duration_s" not in line:
        line["duration_s"] = _duration(rng)
    return {k: v for k, v in line.items() if v is not None}


def draw(seed: int, space: Space = Space()) -> Nemesis:
    """The nemesis of ``seed`` (pure: the same seed and space give the same nemesis)."""
    rng = random.Random(f"hwrom-nemesis-{seed}")
    n = rng.randint(MIN_FAULTS + 2, MAX_FAULTS)  # more than the least: a start may find its role vacant
    t0 = space.start_s
    span = max(t0 + 2.0, space.span_s)
    kills = [0]
    lines: list[dict] = []
    first = _fault(rng, _seconds(rng, t0, (t0 + span) / 2), space, kills, "society_leader")
    lines.append(first)
    if space.levels and rng.random() < 0.5:  # a team leader hit at the same ms: the chain loses two links
        lines.append(_fault(rng, first["at_s"], space, kills, "team_leader"))
    elif space.levels:
        lines.append(_fault(rng, _seconds(rng, t0, span), space, kills, "team_leader"))
    if rng.random() < 0.55:  # a partition, with faults inside it (a leader's often)
        at, dur = _seconds(rng, t0, max(t0, span * 0.8)), _seconds(rng, 1.0, MAX_DURATION_S)  # a long cut: sides act
        lines.append({"action": "partition", "target": rng.choice(["minority", "majority", "majority"]), "at_s": at,
                      "duration_s": dur, "value": float(rng.randint(1, 3))})
        for _ in range(rng.randint(1, 2)):
            role = rng.choice(LEADERS) if rng.random() < 0.5 else None
            lines.append(_fault(rng, _seconds(rng, at, at + dur), space, kills, role))
    if rng.random() < 0.75:  # a burst: faults within a few hundred ms of each other
        t = _seconds(rng, t0, span)
        for _ in range(rng.randint(2, 3)):
            lines.append(_fault(rng, _seconds(rng, t, t + 0.4), space, kills))
    used = len(lines)  # at most 8 so far: the periodic line and the rest keep the starts within n <= 10
    if used < n and rng.random() < 0.25:  # a periodic line: 2 or 3 starts
        k = min(rng.randint(2, 3), n - used)
        every = _seconds(rng, 1.0, max(1.5, span / 3))
        line = _fault(rng, 0.0, space, kills)
        line.pop("at_s")
        start = _seconds(rng, t0, (t0 + span) / 2)
        line |= {"every_s": every, "from_s": start, "until_s": round(start + every * (k - 0.5), 3)}
        if line["action"] == "kill" and "duration_s" not in line:
            line["duration_s"] = _duration(rng)  # a repeated kill that never came back would empty the society
        lines.append(line)
        used += k
    while used < n:
        lines.append(_fault(rng, _seconds(rng, t0, span), space, kills))
        used += 1
    lines.sort(key=lambda x: x.get("at_s", x.get("from_s", 0.0)))
    return Nemesis(name=f"random-{seed}", description=f"drawn by hwrom.harness.generate for seed {seed}", seed=seed,
                   fault=tuple(FaultSpec(**x) for x in lines))


# --- writing a nemesis -------------------------------------------------------------------------------

def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    return json.dumps(str(v))  # a TOML basic string


def to_toml(nem: Nemesis, comment: str = "") -> str:
    """``nem`` as a nemesis file (``load`` of it gives ``nem`` back, floats exact)."""
    out = [f"# {c}" for c in comment.splitlines()]
    out += [f"name = {_value(nem.name)}", f"description = {_value(nem.description)}", f"seed = {nem.seed}"]
    for f in nem.fault:
        out += ["", "[[fault]]"]
        out += [f"{k} = {_value(v)}" for k, v in f.model_dump(exclude_none=True, exclude_defaults=True).items()]
    return "\n".join(out) + "\n"


def write(nem: Nemesis, path: Path, comment: str = "") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_toml(nem, comment))
    return path


# --- what fired -------------------------------------------------------------------------------------

def _holds(role: str, roles: dict) -> bool:
    """Did a robot with ``roles`` (from the history, at the fault's time) hold ``role``?"""
    if role == "society_leader":
        return bool(roles.get("society_leader_terms"))
    if role == "team_leader":
        return bool(roles.get("teams"))
    if role == "holder":
        return bool(roles.get("held"))
    if role == "member":
        return not roles.get("teams")
    return True  # random, robot, minority, majority: any robot is one


def fired(run: dict) -> list[dict]:
    """Each fault start that fired in a run of :func:`hwrom.harness.sim.run_sim` (one per schedule
    entry: a partition of several robots is one), with its interval (``end_s`` None: it never ended)
    and ``held``: whether every target held the role at the fault's time, by the run's history."""
    metrics = iter(run["faults"])  # one per target of each start, in the order the driver injected them
    ends = {}
    for e in run["fired"]:
        if "end_of" in e:
            ends.setdefault((e["fault"], tuple(e["targets"])), []).append(e["t_s"])
    out = []
    for e in run["fired"]:
        if "end_of" in e or e.get("skipped") or not e["targets"]:
            continue
        ms_ = [next(metrics, None) for _ in e["targets"]]
        end = ends.get((e["fault"], tuple(e["targets"])), [])
        end_s = next((t for t in end if t >= e["t_s"]), None)
        out.append({"fault": e["fault"], "t_s": e["t_s"], "end_s": end_s if e["action"] != "restart" else e["t_s"],
                    "action": e["action"], "role": e["role"], "level": e.get("level"), "targets": e["targets"],
                    "held": all(m is not None and m["target"] == t and _holds(e["role"], m["roles"])
                                for m, t in zip(ms_, e["targets"]))})
    return out


def overlapping(faults: list[dict], end_of_run_s: float) -> bool:
    """Do two of ``faults`` (from :func:`fired`) run at once (a fault that never ended lasts to the end)?"""
    spans = sorted((f["t_s"], f["end_s"] if f["end_s"] is not None else end_of_run_s) for f in faults)
    latest_end = -math.inf
    for start, end in spans:
        if start <= latest_end:
            return True
        latest_end = max(latest_end, end)
    return False


def _key(x: dict) -> str:
    return f"{x['action']}/{x['target'] if 'target' in x else x['role']}" + (f"{x['level']}" if x.get("level") else "")


def seed_figures(nem: Nemesis, run: dict) -> dict:
    """One seed: drawn and fired by kind and role, and the minimums it meets."""
    drawn = Counter(_key(p.spec.model_dump()) for p in plan(nem, 1e6))
    f = fired(run)
    held = [x for x in f if x["held"] and x["action"] != "sensor"]  # the sim does not act on a sensor fault
    run_end = run.get("sim_s", 0.0)
    return {"seed": run["seed"], "drawn": dict(drawn), "fired": dict(Counter(_key(x) for x in held)),
            "n_drawn": sum(drawn.values()), "n_fired": len(held), "n_skipped": len(f) - len(held) +
            sum(1 for e in run["fired"] if e.get("skipped")),
            "leader": any(x["role"] in LEADERS and x["action"] in TAKES_OUT for x in held),
            "overlap": overlapping(held, run_end),
            "partition": any(x["action"] == "partition" for x in held),
            "durations": [s.duration_s for s in nem.fault if s.duration_s is not None]}


def distribution(figures: list[dict]) -> dict:
    """Over seeds: faults per seed (drawn and fired), by kind and role, and how many seeds meet each minimum."""
    n = len(figures) or 1
    drawn, fired_ = Counter(), Counter()
    for f in figures:
        drawn.update(f["drawn"])
        fired_.update(f["fired"])
    per_seed = Counter(f["n_fired"] for f in figures)
    durs = [d for f in figures for d in f["durations"]]
    return {
        "seeds": len(figures),
        "faults_drawn": sum(f["n_drawn"] for f in figures), "faults_fired": sum(f["n_fired"] for f in figures),
        "fired_per_seed": {str(k): per_seed[k] for k in sorted(per_seed)},
        "by_kind_and_role": {k: {"drawn": drawn[k], "fired": fired_[k]} for k in sorted(drawn)},
        "seeds_with_3_to_10_fired": sum(MIN_FAULTS <= f["n_fired"] <= MAX_FAULTS for f in figures),
        "seeds_with_a_leader_hit": sum(f["leader"] for f in figures),
        "seeds_with_overlap": sum(f["overlap"] for f in figures),
        "seeds_with_a_partition": sum(f["partition"] for f in figures),
        "duration_s": {"min": min(durs), "max": max(durs)} if durs else {},
        "fraction": {"3_to_10": round(sum(MIN_FAULTS <= f["n_fired"] <= MAX_FAULTS for f in figures) / n, 3),
                     "leader": round(sum(f["leader"] for f in figures) / n, 3),
                     "overlap": round(sum(f["overlap"] for f in figures) / n, 3),
                     "partition": round(sum(f["partition"] for f in figures) / n, 3)},
    }


# --- the scenario's space -----------------------------------------------------------------------------

def probe(sc, seed: int = 0, levels: int = 6) -> Space:
    """A :class:`Space` for scenario ``sc`` from one fault-free simulated run: the span of its work
    (from the first holder to 0.6 of the run, at least 3 s: a fault drawn later may find the work done) and the team levels that had leaders. The run aims sensor faults
    (which the simulation does not act on) at each level's leaders every 0.25 s and reads which fired."""
    from .sim import run_sim

    lines = tuple(FaultSpec(action="sensor", target="team_leader", level=k, every_s=0.25, from_s=0.25,
                            duration_s=0.1) for k in range(1, levels + 1))
    lines += (FaultSpec(action="sensor", target="holder", every_s=0.25, from_s=0.25, duration_s=0.1),)
    run = run_sim(sc, Nemesis(name="probe", fault=lines), seed)
    hits = [e for e in run["fired"] if "end_of" not in e and e["targets"]]
    seen = sorted({e["level"] for e in hits if e["role"] == "team_leader"})
    start = min((e["t_s"] for e in hits if e["role"] == "holder"), default=0.3)
    return Space(span_s=round(max(start + 3.0, 0.6 * run["sim_s"]), 1), levels=tuple(seen), start_s=start)
