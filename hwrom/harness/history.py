"""One run's history as intervals: when each robot process lived, held a task, led a team or the society.

Pure functions over a list of run events (dicts with ``ts``, ``robot``, ``term``,
``name``, ``data``; see /work/notes/events.md and docs/harness.md), ordered by
``ts``. No I/O, no clock: the checker (:mod:`hwrom.harness.check`) and the fault
metrics (:mod:`hwrom.harness.recovery`) are built on these.

Times are the events' wall-clock ``ts`` (s). A span ends at ``inf`` when the
history shows no end.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Iterable

from schemas.world import partition_group

INF = float("inf")
HARNESS = "harness"  #: source of the events the fault harness records
WORLD = "world"

#: a robot starts holding a task (as contractor, or as its own finder)
HOLD_START = {"confirmed", "organising"}
#: a contractor's holding ends (``failed``/``orphaned`` are also manager events: the robot then holds none)
HOLD_END = {"done", "failed", "withdrew", "orphaned", "released"}
#: a team leader stops leading that team (data ``team``)
TEAM_END = {"team_dissolved", "team_done", "team_failed", "manager_stopped", "stepped_down"}
#: a task is over for good (its manager reports it, or its holder finished it)
FINAL = {"goal_done", "done", "failed"}

#: harness fault actions that stop a process for good, freeze it, or let it go on
KILLS = {"kill", "restart"}
PAUSES = {"pause"}
RESUMES = {"resume"}


def data(e: dict) -> dict:
    d = e.get("data")
    return d if isinstance(d, dict) else {}


def is_fault(e: dict) -> bool:
    """An event the harness recorded for a fault it injected (or ended)."""
    return e.get("robot") == HARNESS and e.get("name") == "fault"


@dataclass
class Span:
    """``who`` was in some state from ``start`` to ``end`` (s); ``opened``/``closed`` witness it."""

    who: str
    start: float
    end: float = INF
    opened: dict | None = None
    closed: dict | None = None

    def witnesses(self) -> list[dict]:
        return [e for e in (self.opened, self.closed) if e is not None]


@dataclass
class Lives:
    """When each robot's processes ended and when they were frozen."""

    deaths: dict[str, list[tuple[float, dict]]] = field(default_factory=lambda: defaultdict(list))
    pauses: dict[str, list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))
    #: radio faults: from a harness ``radio`` on to its off (the robot hears nobody, nobody hears it)
    deaf: dict[str, list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))
    #: partitions: each change of a robot's radio group, in time order (group 0 before the first)
    groups: dict[str, list[tuple[float, int]]] = field(default_factory=lambda: defaultdict(list))

    def apart(self, a: str, b: str) -> list[tuple[float, float]]:
        """When ``a`` and ``b`` could not hear each other: a radio fault on either, or a partition between
        them (their radio groups differ)."""
        out = list(self.deaf.get(a, [])) + list(self.deaf.get(b, []))
        ga, gb = self.groups.get(a, []), self.groups.get(b, [])
        if not ga and not gb:
            return out
        times = sorted({t for t, _ in ga} | {t for t, _ in gb})

        def at(changes: list[tuple[float, int]], t: float) -> int:
            g = 0
            for tc, gc in changes:
                if tc > t:
                    break
                g = gc
            return g
        for i, t in enumerate(times):
            if at(ga, t) != at(gb, t):
                out.append((t, times[i + 1] if i + 1 < len(times) else INF))
        return out

    def end_after(self, robot: str, t: float) -> tuple[float, dict | None]:
        """When the process of ``robot`` alive at ``t`` ended (``inf`` if it did not), and the witness."""
        for td, ev in sorted(self.deaths.get(robot, []), key=lambda x: x[0]):
            if td >= t:
                return td, ev
        return INF, None

    def frozen(self, robot: str) -> list[tuple[float, float]]:
        return self.pauses.get(robot, [])


def lives(events: list[dict]) -> Lives:
    """Process ends and freezes, from what each robot, the world and the harness recorded.

    A process ends at its own ``stopped``, at a harness ``kill``/``restart`` of it, at a
    simulated ``crashed``, or when a new process of the same id records ``started``. On a
    history without harness records (an old run, a kill by hand), a robot that records
    nothing more after some peer's ``member_down`` about it is taken to have died at the
    first such ``member_down``. A freeze runs from a harness ``pause`` to its ``resume``
    (or the robot's next own event, whichever is first).
    """
    out = Lives()
    last_own: dict[str, float] = {}
    downs: dict[str, list[tuple[float, dict]]] = defaultdict(list)
    open_pause: dict[str, float] = {}
    open_radio: dict[str, float] = {}
    for e in events:
        r, name, t, d = e.get("robot"), e.get("name"), float(e["ts"]), data(e)
        if is_fault(e):
            target, action = d.get("target"), d.get("action")
            if action == "radio" and d.get("active", True):
                open_radio.setdefault(target, t)
            elif action == "radio" and target in open_radio:
                out.deaf[target].append((open_radio.pop(target), t))
            elif action == "partition":
                v = d.get("value")
                group = partition_group(d.get("active", True), v if isinstance(v, (int, float)) else None)
                out.groups[target].append((t, 1 if group is None else group))
            if action in KILLS:
                out.deaths[target].append((t, e))
            elif action in PAUSES:
                open_pause.setdefault(target, t)
            elif action in RESUMES and target in open_pause:
                out.pauses[target].append((open_pause.pop(target), t))
            continue
        if r in (HARNESS, WORLD) or not isinstance(r, str):
            continue
        if r in open_pause and name not in ("started", "frozen") and t > open_pause[r]:  # it records again: it runs
            out.pauses[r].append((open_pause.pop(r), t))
        if name == "started":
            if r in last_own:
                out.deaths[r].append((t, e))  # the previous process of this id is gone
        elif name in ("stopped", "crashed"):
            out.deaths[r].append((t, e))
        elif name == "member_down" and isinstance(d.get("robot"), str):
            downs[d["robot"]].append((t, e))
        last_own[r] = t
    for r, t in open_pause.items():
        out.pauses[r].append((t, INF))
    for r, t in open_radio.items():
        out.deaf[r].append((t, INF))
    for r, ds in downs.items():
        # an old run's silent death: nothing of its own after a peer saw it go
        if not out.deaths.get(r) and r in last_own:
            after = [x for x in ds if x[0] >= last_own[r]]
            if after:
                out.deaths[r].append(after[0])
    for r in out.deaths:
        out.deaths[r].sort(key=lambda x: x[0])
    return out


def holdings(events: list[dict], lv: Lives) -> dict[str, list[Span]]:
    """Per task id, every span in which one robot held it (from ``confirmed``/``organising``/``handed_over``
    to its end, its process's end, or the history's end)."""
    out: dict[str, list[Span]] = defaultdict(list)
    open_: dict[tuple[str, str], Span] = {}
    team_of = parents(events)
    dissolved: dict[tuple[str, str], dict] = {}  #: (manager, team) -> its team_dissolved, until formed again

    def close(key: tuple[str, str], t: float, e: dict | None) -> None:
        s = open_.pop(key, None)
        if s is not None and t < s.end:  # else its process had already ended
            s.end, s.closed = t, e

    def start(robot: str, task: str, t: float, e: dict) -> None:
        if (robot, task) in open_ and open_[(robot, task)].end > t:
            return  # already holds it (a repeated confirmation)
        open_.pop((robot, task), None)
        s = Span(robot, t, opened=e)
        end, why = lv.end_after(robot, t)
        s.end, s.closed = end, why  # provisional: the process's end, unless the holding ends first
        open_[(robot, task)] = s
        out[task].append(s)

    for e in events:
        r, name, t, d = e.get("robot"), e.get("name"), float(e["ts"]), data(e)
        task = d.get("task")
        if name in HOLD_START and isinstance(task, str) and isinstance(r, str):
            start(r, task, t, e)
            gone = dissolved.get((d.get("manager"), team_of.get(task)))
            if gone is not None:  # confirmed an award of a team already dissolved: the cancel is on its way
                close((r, task), t, gone)
        elif name == "handed_over" and isinstance(task, str) and isinstance(d.get("holder"), str):
            if isinstance(d.get("previous"), str):
                close((d["previous"], task), t, e)
            start(d["holder"], task, t, e)
        elif name in HOLD_END and isinstance(task, str):
            close((r, task), t, e)
        elif name == "team_formed" and isinstance(d.get("team"), str):
            dissolved.pop((r, d["team"]), None)
        elif name == "team_dissolved" and isinstance(d.get("team"), str):
            dissolved[(r, d["team"])] = e
            # its manager cancels every member's contract (histories from before ``released`` show no end)
            for key in [k for k, s in open_.items() if team_of.get(k[1]) == d["team"]
                        and data(s.opened or {}).get("manager") == r]:
                close(key, t, e)
        elif name == "started":  # a new process holds nothing
            for key in [k for k in open_ if k[0] == r]:
                close(key, t, e)
    return out  # spans still open keep their provisional end: the process's end, or inf


def own_events(events: list[dict]) -> dict[str, list[dict]]:
    """Each source's own events, in history order."""
    out: dict[str, list[dict]] = defaultdict(list)
    for e in events:
        if isinstance(e.get("robot"), str):
            out[e["robot"]].append(e)
    return out


def _end(span: Span, own: list[dict], lv: Lives, ends) -> None:
    """Close ``span`` at the first of its leader's own events after it opened that ``ends(e)``
    accepts, or at its process's end, whichever is first."""
    end, why = lv.end_after(span.who, span.start)
    for e in own:
        t = float(e["ts"])
        if t >= end:
            break
        if t > span.start or (t == span.start and e is not span.opened):
            if e.get("name") == "started" or ends(e):
                end, why = t, e
                break
    span.end, span.closed = end, why


def team_leaderships(events: list[dict], lv: Lives) -> dict[tuple[str, int], list[Span]]:
    """Per (team, team term), every robot that led it: ``team_formed`` (term 1) or ``team_elected``
    (``data.leader``, the new term), until it stops leading the team (dissolved, done, failed,
    stopped managing, no longer holds the team's task, leads it in another term) or its process ends."""
    out: dict[tuple[str, int], list[Span]] = defaultdict(list)
    own = own_events(events)
    for e in events:
        r, name, d = e.get("robot"), e.get("name"), data(e)
        team = d.get("team")
        if name not in ("team_formed", "team_elected") or not isinstance(team, str):
            continue
        leader = d.get("leader", r) if name == "team_elected" else r
        if not isinstance(leader, str):
            continue
        term = int(e.get("term") or 1)
        s = Span(leader, float(e["ts"]), opened=e)

        def ends(x: dict, team=team, term=term) -> bool:
            n, xd = x.get("name"), data(x)
            return ((n in TEAM_END and xd.get("team") == team) or (n in HOLD_END and xd.get("task") == team)
                    or (n in ("team_formed", "team_elected") and xd.get("team") == team
                        and int(x.get("term") or 1) != term))
        _end(s, own.get(leader, []), lv, ends)
        out[(team, term)].append(s)
    return out


def society_leaderships(events: list[dict], lv: Lives) -> dict[int, list[Span]]:
    """Per society term, every robot that led it: from the first ``elected`` naming it leader of that
    term (its own record, or a peer's when its own is missing) until it records that it learned
    another leader or term, steps down, or its process ends."""
    out: dict[int, list[Span]] = defaultdict(list)
    own = own_events(events)
    seen: set[tuple[int, str]] = set()
    for e in events:
        d = data(e)
        if e.get("name") != "elected" or not isinstance(d.get("leader"), str):
            continue
        leader, term = d["leader"], int(e.get("term") or 0)
        if (term, leader) in seen:
            continue
        seen.add((term, leader))
        s = Span(leader, float(e["ts"]), opened=e)

        def ends(x: dict, leader=leader, term=term) -> bool:
            n = x.get("name")
            return n == "stepped_down" or (n == "elected" and (data(x).get("leader") != leader
                                                                or int(x.get("term") or 0) != term))
        _end(s, own.get(leader, []), lv, ends)
        out[term].append(s)
    return out


def parents(events: Iterable[dict]) -> dict[str, str]:
    """Subtask id -> the id of the team task it was decomposed from (``team_formed``'s goals)."""
    out: dict[str, str] = {}
    for e in events:
        if e.get("name") == "team_formed":
            d = data(e)
            for g in d.get("goals") or ():
                if isinstance(g, str) and isinstance(d.get("team"), str):
                    out[g] = d["team"]
    return out


def ancestors(task: str, parent: dict[str, str]) -> list[str]:
    out, seen = [], {task}
    while task in parent and parent[task] not in seen:
        task = parent[task]
        seen.add(task)
        out.append(task)
    return out


def subtract(start: float, end: float, cuts: Iterable[tuple[float, float]]) -> list[tuple[float, float]]:
    """The pieces of ``[start, end)`` outside every interval of ``cuts``."""
    pieces = [(start, end)]
    for c0, c1 in sorted(cuts):
        nxt = []
        for p0, p1 in pieces:
            if c1 <= p0 or c0 >= p1:
                nxt.append((p0, p1))
                continue
            if c0 > p0:
                nxt.append((p0, c0))
            if c1 < p1:
                nxt.append((c1, p1))
        pieces = nxt
    return [p for p in pieces if p[1] > p[0]]
