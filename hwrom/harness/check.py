"""The invariants a run's history must hold, as pure functions over its events (no I/O, no clock).

Each check takes the events ordered by ``ts`` (see :func:`hwrom_net.eventlog.read_run`) and
returns :class:`Violation` s, each with the events that witness it:

* ``one_leader_per_term``: at most one leader per team and team term, and per society term
  (two leaders of one term whose leaderships overlap in time, a frozen leader's freeze left out
  and, once it runs again, ``settle_s`` for it to learn of its successor; a term number reused
  after every robot that knew it has gone is not a second leader);
* ``terms_monotonic``: the society term a robot accepts, and the term of each team it leads,
  never go backwards at that robot;
* ``single_holder``: no task actively held by two live robots for longer than ``settle_s``
  (a frozen robot holds nothing actively while frozen);
* ``no_task_lost``: every task the society accepted ends ``done`` or ``failed`` with a reason;
* ``orphans_reawarded``: every orphaned task is re-awarded, handed over, taken up again or made
  moot (it, or a task it is part of, ended or was decomposed afresh) within ``reaward_s``; an orphan
  of a team that runs its parts in sequence (``serialised``) waits for its turn, and is judged at the
  history's end.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from dataclasses import dataclass, field

from .history import (
    FINAL,
    INF,
    Lives,
    ancestors,
    data,
    holdings,
    lives,
    own_events,
    parents,
    society_leaderships,
    subtract,
    team_leaderships,
)

INVARIANTS = ("one_leader_per_term", "terms_monotonic", "single_holder", "no_task_lost", "orphans_reawarded")


@dataclass(frozen=True)
class Limits:
    """Bounds of the time-bounded invariants, seconds."""

    settle_s: float = 2.0  #: two live holders of one task are tolerated this long (a withdrawn award settling)
    reaward_s: float = 15.0  #: an orphaned task must be taken up again within this (s; it may wait for a free robot)

    def __post_init__(self) -> None:
        if not (self.settle_s >= 0 and self.reaward_s > 0):
            raise ValueError("settle_s must be >= 0 and reaward_s > 0")


@dataclass
class Violation:
    invariant: str
    at: float  #: ts of the first witness, s
    message: str
    witnesses: list[dict] = field(default_factory=list)

    def to_json(self, t0: float = 0.0) -> dict:
        return {"invariant": self.invariant, "at_s": round(self.at - t0, 4), "message": self.message,
                "witnesses": self.witnesses}


def _rel(t: float, t0: float) -> str:
    return "end" if t == INF else f"+{t - t0:.3f} s"


# --- at most one leader per term ---------------------------------------------------------------

def one_leader_per_term(events: list[dict], lv: Lives | None = None, limits: Limits = Limits(),
                        settled: list[Violation] | None = None) -> list[Violation]:
    """Violations; a leader that was frozen is stale once it runs again and has ``settle_s`` to learn
    of its successor (those overlaps go to ``settled``, if given); two leaders neither of which was
    frozen are a violation however short their overlap."""
    lv = lv or lives(events)
    t0 = float(events[0]["ts"]) if events else 0.0
    out = []
    scopes = [(("society", term), spans) for term, spans in society_leaderships(events, lv).items()]
    scopes += [((f"team {team}", term), spans) for (team, term), spans in team_leaderships(events, lv).items()]
    for (scope, term), spans in scopes:
        for a, b in itertools.combinations(spans, 2):
            if a.who == b.who:
                continue
            lo, hi = max(a.start, b.start), min(a.end, b.end)
            # a frozen leader leads nobody while frozen; what it does once it runs again counts
            freezes = lv.frozen(a.who) + lv.frozen(b.who)
            pieces = subtract(lo, hi, freezes) if lo < hi else []
            if not pieces and a.start != b.start:
                continue
            lo, hi = max(pieces, key=lambda p: p[1] - p[0]) if pieces else (lo, hi)
            stale = any(f0 < hi and f1 > max(a.start, b.start) - limits.settle_s for f0, f1 in freezes)
            v = Violation("one_leader_per_term", lo,
                          f"{scope} term {term}: {a.who} and {b.who} both led from {_rel(lo, t0)} to {_rel(hi, t0)}",
                          a.witnesses() + b.witnesses())
            if stale and hi - lo <= limits.settle_s:
                if settled is not None:
                    v.message += " (a leader that had been frozen, settled)"
                    settled.append(v)
                continue
            out.append(v)
    return out


# --- terms never go backwards ----------------------------------------------------------------------

def terms_monotonic(events: list[dict]) -> list[Violation]:
    out = []
    for robot, own in own_events(events).items():
        highest: dict[str, dict] = {}  #: scope -> the event of the highest term seen so far
        for e in own:
            name, d = e.get("name"), data(e)
            if name == "elected":
                scope = "society"
            elif isinstance(name, str) and name.startswith("team_") and isinstance(d.get("team"), str):
                scope = f"team {d['team']}"
            else:
                continue
            term = int(e.get("term") or 0)
            top = highest.get(scope)
            if top is not None and term < int(top.get("term") or 0):
                out.append(Violation("terms_monotonic", float(e["ts"]),
                                     f"{robot}: {scope} term went back from {top.get('term')} to {term}", [top, e]))
            elif top is None or term > int(top.get("term") or 0):
                highest[scope] = e
    return out


# --- one live holder per task ------------------------------------------------------------------------

def single_holder(events: list[dict], limits: Limits = Limits(), lv: Lives | None = None,
                  settled: list[Violation] | None = None) -> list[Violation]:
    """Violations; ``settled``, if given, also gets every shorter double holding (within the settling
    time: not a violation, but a double award all the same, which a report should show)."""
    lv = lv or lives(events)
    t0 = float(events[0]["ts"]) if events else 0.0
    out = []
    for task, spans in holdings(events, lv).items():
        for a, b in itertools.combinations(spans, 2):
            if a.who == b.who:
                continue
            lo, hi = max(a.start, b.start), min(a.end, b.end)
            if lo >= hi:
                continue
            # judged while both run and can hear each other: a holder frozen, or cut off (its radio, or a
            # partition between the two) cannot learn of the other; the settling time runs from its return
            pieces = subtract(lo, hi, lv.frozen(a.who) + lv.frozen(b.who) + lv.apart(a.who, b.who))
            if not pieces:
                continue
            p0, p1 = max(pieces, key=lambda p: p[1] - p[0])
            if p1 - p0 <= limits.settle_s and settled is not None:
                settled.append(Violation("single_holder", p0, f"task {task}: held by {a.who} and {b.who} at once "
                                         f"for {p1 - p0:.3f} s, then settled", a.witnesses() + b.witnesses()))
            if p1 - p0 > limits.settle_s:
                held = "to the end" if p1 == INF else f"for {p1 - p0:.3f} s"
                out.append(Violation(
                    "single_holder", p0,
                    f"task {task}: held by {a.who} and {b.who} at once from {_rel(p0, t0)} {held} "
                    f"(settling allows {limits.settle_s:g} s)", a.witnesses() + b.witnesses()))
    return out


# --- no accepted task lost ---------------------------------------------------------------------------

def accepted_tasks(events: list[dict]) -> dict[str, dict]:
    """Task id -> the first ``goal_accepted`` of it by the society (``team == "society"``)."""
    out: dict[str, dict] = {}
    for e in events:
        d = data(e)
        if e.get("name") == "goal_accepted" and d.get("team") == "society" and isinstance(d.get("task"), str):
            out.setdefault(d["task"], e)
    return out


def no_task_lost(events: list[dict], lv: Lives | None = None) -> list[Violation]:
    """A lost task's witnesses: its acceptance, and the pieces of it still held when the run ended
    (the holdings that never finished are where to look)."""
    accepted = accepted_tasks(events)
    lv = lv or lives(events)
    parent = parents(events)
    run_end = next((float(e["ts"]) for e in events if e.get("name") == "stopped"), INF)
    stuck: dict[str, list] = defaultdict(list)  #: accepted task -> spans of it or its pieces open at the end
    for task, spans in holdings(events, lv).items():
        for root in [task] + ancestors(task, parent):
            if root in accepted:
                stuck[root] += [s for s in spans if s.end >= run_end > s.start]
    managers: dict[str, set[str]] = defaultdict(set)  #: task -> robots that accepted it as its manager
    ends: dict[str, list[dict]] = defaultdict(list)
    for e in events:
        d, name = data(e), e.get("name")
        task = d.get("task")
        if name == "goal_accepted" and isinstance(task, str):
            managers[task].add(e.get("robot"))
        elif name in ("goal_done", "failed") and task in accepted and e.get("robot") in managers[task]:
            ends[task].append(e)
    out = []
    for task, acc in accepted.items():
        done = [e for e in ends[task] if e["name"] == "goal_done"]
        failed = [e for e in ends[task] if e["name"] == "failed"]
        if done:
            continue
        if failed and any(str(data(e).get("reason") or "").strip() for e in failed):
            continue
        if failed:
            out.append(Violation("no_task_lost", float(failed[0]["ts"]),
                                 f"task {task}: failed without a reason", [acc, failed[0]]))
        else:
            open_ = sorted(stuck[task], key=lambda sp: sp.start)
            t0 = float(events[0]["ts"])
            where = "; still held at the end: " + ", ".join(
                f"{data(sp.opened).get('task')} by {sp.who} since +{sp.start - t0:.1f} s" for sp in open_[-6:]
            ) if open_ else ""
            out.append(Violation("no_task_lost", float(acc["ts"]),
                                 f"task {task}: accepted by {acc.get('robot')} but never done or failed{where}",
                                 [acc] + [sp.opened for sp in open_[-6:]]))
    return out


# --- orphans taken up again ---------------------------------------------------------------------------

#: events (about the task itself, ``data.task``) that take an orphaned task up again or end it
TAKEN_UP = {"awarded", "handed_over", "confirmed", "organising", "adopted"} | FINAL
#: events about a team (``data.team``) that make its goals' orphans the level above's business
TEAM_GONE = {"team_done", "team_failed", "team_dissolved", "manager_stopped"}


def orphans_reawarded(events: list[dict], limits: Limits = Limits(), lv: Lives | None = None
                      ) -> tuple[list[Violation], int]:
    """Violations, and how many orphans were too close to the history's end to be judged.

    An orphan is also no orphan when, as it is recorded, another robot already holds the task
    (a robot that was frozen or cut off learns late that its work went to someone else).
    """
    lv = lv or lives(events)
    held = holdings(events, lv)
    parent = parents(events)
    end_ts = float(events[-1]["ts"]) if events else 0.0
    by_task: dict[str, list[dict]] = defaultdict(list)  #: task -> events that may resolve it, in order
    for e in events:
        d, name = data(e), e.get("name")
        if name in TAKEN_UP and isinstance(d.get("task"), str):
            by_task[d["task"]].append(e)
        if name in TEAM_GONE | {"team_formed", "serialised"} and isinstance(d.get("team"), str):
            by_task[d["team"]].append(e)
    out, pending = [], 0
    for e in events:
        d = data(e)
        task = d.get("task")
        if e.get("name") != "orphaned" or not isinstance(task, str):
            continue
        t, deadline = float(e["ts"]), float(e["ts"]) + limits.reaward_s
        if any(s.who != e.get("robot") and s.start <= t < s.end for s in held.get(task, [])):
            continue
        team = parent.get(task)
        if team is not None and any(x.get("name") == "serialised" and float(x["ts"]) <= deadline
                                    for x in by_task.get(team, [])):
            # its team runs its parts one after another: it waits for its turn, not for a robot, and is
            # judged at the history's end (no_task_lost judges the task it is part of)
            deadline = max(deadline, end_ts)
        if _resolved(task, t, deadline, by_task, parent):
            continue
        if deadline >= end_ts:
            pending += 1
            continue
        who = f"holder {d['holder']}" if "holder" in d else f"manager {d.get('manager')}"
        out.append(Violation("orphans_reawarded", t,
                             f"task {task} orphaned at {e.get('robot')} ({who} lost) was not taken up again "
                             f"within {limits.reaward_s:g} s", [e]))
    return out, pending


def _resolved(task: str, t: float, deadline: float, by_task: dict[str, list[dict]], parent: dict[str, str]) -> bool:
    def within(x: dict) -> bool:
        return t < float(x["ts"]) <= deadline or (float(x["ts"]) == t and x.get("name") != "orphaned")

    if any(within(x) and x.get("name") in TAKEN_UP for x in by_task.get(task, [])):
        return True
    if any(float(x["ts"]) <= t and x.get("name") in FINAL for x in by_task.get(task, [])):
        return True  # it ended before: the orphan is a stale view (a deposed manager's, resumed)
    team = parent.get(task)
    if team is not None and any(within(x) and x.get("name") in TEAM_GONE for x in by_task.get(team, [])):
        return True  # its team was given up: taking the team's task up again is the level above's business
    for anc in ancestors(task, parent):
        for x in by_task.get(anc, []):
            if not within(x):
                continue
            n = x.get("name")
            if n in FINAL | {"team_done", "team_failed"}:
                return True  # the work it was part of is over
            if n == "team_formed" and task not in (data(x).get("goals") or ()):
                return True  # decomposed afresh: this piece no longer exists
    return False


# --- everything --------------------------------------------------------------------------------------

@dataclass
class CheckResult:
    violations: list[Violation]
    pending_orphans: int
    t0: float
    #: double holdings, and a frozen leader's overlap with its successor, within the settling time
    settled: list[Violation] = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        c = {name: 0 for name in INVARIANTS}
        for v in self.violations:
            c[v.invariant] += 1
        return c

    @property
    def ok(self) -> bool:
        return not self.violations


def check(events: list[dict], limits: Limits = Limits()) -> CheckResult:
    """Every invariant over ``events`` (ordered by ``ts``); violations ordered by time."""
    lv = lives(events)
    orphans, pending = orphans_reawarded(events, limits, lv)
    settled: list[Violation] = []
    found = (one_leader_per_term(events, lv, limits, settled) + terms_monotonic(events) + single_holder(events, limits, lv, settled)
             + no_task_lost(events, lv) + orphans)
    found.sort(key=lambda v: v.at)
    return CheckResult(found, pending, float(events[0]["ts"]) if events else 0.0, sorted(settled, key=lambda v: v.at))
