"""Per injected fault: how long the society took to notice it and to recover from it (pure, no I/O).

A fault is a harness event (``robot == "harness"``, ``name == "fault"``, ``data.action``,
``data.target``). What the target was at the fault's time (society leader, leader of
some teams, holder of some tasks) decides what recovery means:

* detected: the first sign anyone noticed: a peer's ``member_down`` about it, ``leader_lost`` or
  ``team_leader_lost`` of it, an ``orphaned`` or ``manager_lost`` naming it holder or manager, a successor naming it ``previous``, or
  (a world fault it senses itself) its own ``withdrew``/``released``;
* recovered: every one of these done: a new society leader elected in a higher term (if it
  led the society); each team it led led again by another robot or its task ended; each task
  it held awarded to, handed over to or confirmed by another robot, or ended. A target that led
and held nothing has recovered when it is noticed (0 if it never is: nothing was lost);
* kept: a role nobody else took that the target still had when its fault ended (a partition
  whose side held the target's whole team, a short radio cut nobody needed to act on). It
  needed no recovery and is listed under ``kept``, not counted as a step never done.

Times are seconds from the fault's event. ``None``: not seen before the run ended (its first
graceful ``stopped``: what peers see while a run shuts down is not detection).
"""

from __future__ import annotations

import statistics

from .history import (
    FINAL,
    Lives,
    data,
    holdings,
    is_fault,
    lives,
    society_leaderships,
    team_leaderships,
)

#: faults that take a robot out of the society (its roles pass to others)
DISRUPTIVE = {"kill", "restart", "pause", "radio", "partition"}
#: faults that start something (the others end one: resume, a world fault turned off)
WORLD_FAULTS = {"actuator", "sensor", "battery", "radio", "partition"}


def starts_fault(e: dict) -> bool:
    d = data(e)
    a = d.get("action")
    return is_fault(e) and (a in ("kill", "restart", "pause") or (a in WORLD_FAULTS and d.get("active", True)))


def _noticed(e: dict, target: str) -> bool:
    d, name, r = data(e), e.get("name"), e.get("robot")
    if r == "harness":
        return False
    if name in ("member_down", "suspected") and d.get("robot") == target and r != target:
        return True
    if name in ("leader_lost", "team_leader_lost") and d.get("leader") == target:
        return True
    if name in ("orphaned", "manager_lost") and target in (d.get("holder"), d.get("manager")):
        return True
    if name in ("team_elected", "handed_over") and d.get("previous") == target:
        return True
    return r == target and name in ("withdrew", "released")


def _first(events: list[dict], i0: int, pred) -> dict | None:
    return next((e for e in events[i0:] if pred(e)), None)


def fault_metrics(events: list[dict], lv: Lives | None = None) -> list[dict]:
    """One entry per fault the harness started, in time order (see the module doc)."""
    lv = lv or lives(events)
    t_start = float(events[0]["ts"]) if events else 0.0
    soc = society_leaderships(events, lv)
    teams = team_leaderships(events, lv)
    held = holdings(events, lv)
    out = []
    for i, f in enumerate(events):
        if not starts_fault(f):
            continue
        d = data(f)
        target, action, t0 = d.get("target"), d.get("action"), float(f["ts"])

        def during(s) -> bool:
            return s.who == target and s.start <= t0 <= s.end

        led_terms = sorted(term for term, spans in soc.items() if any(during(s) for s in spans))
        led_teams = sorted({team for (team, _), spans in teams.items() if any(during(s) for s in spans)})
        held_tasks = sorted({task for task, spans in held.items() if any(during(s) for s in spans)})
        # the window ends when the run does (its first graceful ``stopped``): peers seeing everyone go then
        # is shutdown, not detection
        end = next((j for j in range(i + 1, len(events)) if events[j].get("name") == "stopped"), len(events))
        window = events[:end]
        noticed = _first(window, i, lambda e: _noticed(e, target))
        detect = float(noticed["ts"]) - t0 if noticed is not None else None

        needs: dict[str, dict | None] = {}
        if action in DISRUPTIVE and led_terms:
            old = led_terms[-1]
            needs["society leader"] = _first(window, i, lambda e: e.get("name") == "elected" and
                                             int(e.get("term") or 0) > old and data(e).get("leader") != target)
        for team in (led_teams if action in DISRUPTIVE else []):
            needs[f"team {team}"] = _first(window, i, lambda e, team=team: _team_taken(e, team, target))
        for task in held_tasks:
            if task in needs or f"team {task}" in needs:
                continue
            needs[f"task {task}"] = _first(window, i, lambda e, task=task: _task_taken(e, task, target, action))
        times = {k: (round(float(e["ts"]) - t0, 4) if e is not None else None) for k, e in needs.items()}
        t_end = _fault_end(window, i, target, action)
        spans = {"society leader": [s for term in led_terms for s in soc[term]]}
        spans |= {f"team {team}": [s for (tm, _), ss in teams.items() if tm == team for s in ss] for team in led_teams}
        spans |= {f"task {task}": held[task] for task in held_tasks}
        kept = sorted(k for k, v in times.items()
                      if v is None and t_end is not None and any(during(s) and s.end > t_end for s in spans[k]))
        times = {k: v for k, v in times.items() if k not in kept}
        if not times:  # it led and held nothing: recovered once noticed, or at once if nobody needed to
            recover = detect if detect is not None else 0.0
        elif all(v is not None for v in times.values()):
            recover = max(times.values())
        else:
            recover = None
        out.append({
            "at_s": round(t0 - t_start, 4), "action": action, "target": target,
            "value": d.get("value"), "duration_s": d.get("duration_s"),
            "roles": {"society_leader_terms": led_terms, "teams": led_teams, "held": held_tasks},
            "detect_s": round(detect, 4) if detect is not None else None,
            "recover_s": round(recover, 4) if recover is not None else None,
            "recovered": times,
            "kept": kept,
            "detected_by": noticed,
        })
    return out


def _fault_end(events: list[dict], i: int, target: str, action: str) -> float | None:
    """When the fault started at ``events[i]`` ended for ``target`` (its resume, or the same world fault
    turned off), or None if it did not end in ``events`` (a kill never does: a new process is new)."""
    for e in events[i + 1:]:
        d = data(e)
        if not is_fault(e) or d.get("target") != target:
            continue
        a = d.get("action")
        if (action == "pause" and a == "resume") or (action in WORLD_FAULTS and a == action
                                                      and not d.get("active", True)):
            return float(e["ts"])
    return None


def _team_taken(e: dict, team: str, target: str) -> bool:
    d, name = data(e), e.get("name")
    if name == "team_elected" and d.get("team") == team and d.get("leader", e.get("robot")) != target:
        return True
    if name == "team_formed" and d.get("team") == team and e.get("robot") != target:
        return True
    if name in ("team_done", "team_failed") and d.get("team") == team:
        return True
    return _task_taken(e, team, target)


def _task_taken(e: dict, task: str, target: str, action: str = "kill") -> bool:
    d, name = data(e), e.get("name")
    if d.get("task") != task:
        return False
    if action in DISRUPTIVE and e.get("robot") == target:
        return False  # what a robot cut off or frozen records of its own task reaches nobody
    if name == "awarded":
        return d.get("robot") != target
    if name == "handed_over":
        return d.get("holder") != target
    if name in ("confirmed", "organising"):
        return e.get("robot") != target
    return name in FINAL and name != "failed" or (name == "failed" and e.get("robot") != target)


def summary(metrics: list[dict]) -> dict:
    """Per action: faults, median and max detect and recover times (s), and how many never recovered."""
    out: dict[str, dict] = {}
    for action in sorted({m["action"] for m in metrics}):
        ms = [m for m in metrics if m["action"] == action]
        row: dict = {"faults": len(ms)}
        for key in ("detect_s", "recover_s"):
            vals = [m[key] for m in ms if m[key] is not None]
            row[key.replace("_s", "_median_s")] = round(statistics.median(vals), 4) if vals else None
            row[key.replace("_s", "_max_s")] = round(max(vals), 4) if vals else None
        row["not_detected"] = sum(m["detect_s"] is None for m in ms)
        row["not_recovered"] = sum(m["recover_s"] is None for m in ms)
        out[action] = row
    return out
