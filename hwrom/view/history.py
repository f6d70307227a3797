"""A run's history as the state at any time t: bodies, the organisation, income and the timeline.

Shared by ``hwrom view`` (live and playback) and ``hwrom replay``: both draw what
:meth:`History.state_at` returns, so a picture and the page agree at every t. Pure: it
takes event dicts (``ts``, ``robot``, ``term``, ``name``, ``data``, as
:mod:`hwrom_net.eventlog` reads them) and the scenario's arena; :func:`load` is the one
place that reads a run directory.

Times are seconds since the history's first event (``t``), from the events' wall-clock
``ts``. The world's ``trace`` gives the bodies; the organisation comes from the robots'
own events (``elected``, ``team_formed``, ``team_elected``, ``awarded``, ``confirmed``,
``handed_over``, ``done`` ...), joined here: the world knows nothing of teams.
"""

from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hwrom_net.eventlog import read_run

WORLD, HARNESS = "world", "harness"
#: events shown in the timeline, and the word each is shown with
TIMELINE = {"elected": "elected", "team_formed": "team formed", "team_elected": "team leader elected",
            "awarded": "awarded", "withdrew": "withdrew", "handed_over": "handed over", "orphaned": "orphaned",
            "team_done": "team done", "team_failed": "team failed", "team_dissolved": "team dissolved",
            "capture": "capture", "fault": "fault", "failed": "failed", "stepped_down": "stepped down",
            "delivered": "delivered"}
#: a task's holder stops holding it at these of its own events
HOLD_END = {"done": "done", "failed": "failed", "withdrew": "withdrawn", "orphaned": "orphaned",
            "released": "released"}
TEAM_END = {"team_done": "done", "team_failed": "failed", "team_dissolved": "dissolved"}
#: two traces further apart than this (s) are not interpolated between: the body holds its last place
MAX_GAP_S = 1.0


class HistoryError(ValueError):
    """A run directory that holds no history (one line, naming the directory)."""


@dataclass
class TaskState:
    id: str
    team: str | None = None  #: the team (its task id) this is a goal of; "society" at the top
    holder: str | None = None
    state: str = "pending"  #: pending, awarded, held, done, failed, withdrawn, orphaned, released
    price: float | None = None
    income: float = 0.0  #: paid to its holder when done


@dataclass
class Team:
    id: str  #: the team task's id
    level: int
    leader: str
    term: int
    parent: str | None  #: the robot that awarded the team's task (its manager)
    goals: list[str] = field(default_factory=list)
    state: str = "active"
    paid: float = 0.0  #: what the team paid its members (at team_done)
    target: str | None = None  #: a capture team's evader


@dataclass
class Org:
    """The organisation folded from the robots' events up to some time."""

    leader: str | None = None
    term: int = 0
    teams: dict[str, Team] = field(default_factory=dict)
    tasks: dict[str, TaskState] = field(default_factory=dict)
    income: dict[str, float] = field(default_factory=dict)
    dead: set[str] = field(default_factory=set)
    captured: dict[str, tuple[float, float]] = field(default_factory=dict)  #: evader -> where it was caught
    targets: dict[str, str] = field(default_factory=dict)  #: task -> evader it captures

    def task(self, tid: str) -> TaskState:
        if tid not in self.tasks:
            self.tasks[tid] = TaskState(tid)
        return self.tasks[tid]

    def apply(self, e: dict) -> None:
        """Fold one event in (unknown names and malformed data are ignored)."""
        r, name, term = e.get("robot"), e.get("name"), int(e.get("term") or 0)
        d = e.get("data") if isinstance(e.get("data"), dict) else {}
        task = d.get("task") if isinstance(d.get("task"), str) else None
        if r == HARNESS:
            if name == "fault" and d.get("action") in ("kill", "restart") and isinstance(d.get("target"), str):
                self.dead.add(d["target"])
            return
        if r == WORLD:
            if name == "capture" and isinstance(d.get("subject"), str):
                x, y = d.get("x"), d.get("y")
                ok = isinstance(x, (int, float)) and isinstance(y, (int, float))
                self.captured[d["subject"]] = (float(x), float(y)) if ok else (math.nan, math.nan)
            elif name == "robot_gone" and isinstance(d.get("subject"), str):
                self.dead.add(d["subject"])
            return
        if not isinstance(r, str):
            return
        if name == "started":
            self.dead.discard(r)
            for t in self.tasks.values():
                if t.holder == r and t.state in ("held", "awarded"):
                    t.holder, t.state = None, "orphaned"
        elif name in ("stopped", "crashed"):
            self.dead.add(r)
        elif name == "elected" and isinstance(d.get("leader"), str) and "team" not in d:
            if term >= self.term:
                self.leader, self.term = d["leader"], term
        elif name == "stepped_down" and self.leader == r:
            self.leader = None
        elif name == "team_formed" and isinstance(d.get("team"), str):
            goals = [g for g in d.get("goals") or () if isinstance(g, str)]
            tm = Team(d["team"], int(d.get("level") or 1), r, term or 1, d.get("parent"), goals,
                      target=self.targets.get(d["team"]))
            self.teams[tm.id] = tm
            for g in goals:
                self.task(g).team = tm.id
            own = self.task(tm.id)
            own.holder, own.state = r, "held"
        elif name == "team_elected" and isinstance(d.get("team"), str) and isinstance(d.get("leader"), str):
            tm = self.teams.get(d["team"])
            if tm is not None and term >= tm.term:
                tm.leader, tm.term, tm.state = d["leader"], term, "active"
        elif name in TEAM_END and isinstance(d.get("team"), str) and d["team"] in self.teams:
            tm = self.teams[d["team"]]
            if tm.leader == r:
                tm.state = TEAM_END[name]
                if name == "team_done" and isinstance(d.get("income"), (int, float)):
                    tm.paid = float(d["income"])
        elif task is None:
            return
        elif name in ("claim", "organising"):
            if isinstance(d.get("target"), str):
                self.targets[task] = d["target"]
            if name == "organising":
                t = self.task(task)
                t.holder, t.state = r, "held"
        elif name == "goal_accepted" and isinstance(d.get("team"), str):
            t = self.task(task)
            t.team = t.team or d["team"]
        elif name == "adopted" and isinstance(d.get("holder"), str):
            t = self.task(task)
            t.team, t.holder, t.state = t.team or "society", d["holder"], "held"
        elif name == "awarded" and isinstance(d.get("robot"), str):
            t = self.task(task)
            if t.state not in ("done", "held") or t.holder != d["robot"]:
                t.holder, t.state = d["robot"], "awarded"
            if isinstance(d.get("price"), (int, float)):
                t.price = float(d["price"])
        elif name == "confirmed":
            t = self.task(task)
            t.holder, t.state = r, "held"
            if isinstance(d.get("price"), (int, float)):
                t.price = float(d["price"])
        elif name == "handed_over" and isinstance(d.get("holder"), str):
            t = self.task(task)
            t.holder, t.state = d["holder"], "held"
        elif name in HOLD_END:
            t = self.task(task)
            if name == "done":
                t.state, t.holder = "done", t.holder or r
                if isinstance(d.get("income"), (int, float)):
                    t.income = float(d["income"])
                    self.income[r] = self.income.get(r, 0.0) + t.income
            elif t.holder in (r, None) or name == "orphaned":
                t.state = HOLD_END[name]
                if name != "orphaned" or t.holder == d.get("holder"):
                    t.holder = None
        elif name == "goal_done":
            t = self.task(task)
            t.state = "done"

    def copy(self) -> "Org":
        return Org(self.leader, self.term,
                   {k: Team(**vars(v) | {"goals": list(v.goals)}) for k, v in self.teams.items()},
                   {k: TaskState(**vars(v)) for k, v in self.tasks.items()},
                   dict(self.income), set(self.dead), dict(self.captured), dict(self.targets))

    def team_of(self, robot: str) -> str | None:
        """The top-level team a robot works for now (it leads it, or holds one of its goals at any depth)."""
        for tm in self.teams.values():
            if tm.state == "active" and tm.leader == robot and tm.level == 1:
                return tm.id
        for t in self.tasks.values():
            if t.holder == robot and t.state in ("held", "awarded"):
                top = self.top_team(t.id)
                if top is not None:
                    return top
        return None

    def top_team(self, tid: str) -> str | None:
        """The level-1 team a task belongs to (itself, when it is one)."""
        seen: set[str] = set()
        while tid not in seen:
            seen.add(tid)
            tm = self.teams.get(tid)
            if tm is not None and tm.level <= 1:
                return tid
            parent = self.tasks[tid].team if tid in self.tasks else None
            if parent is None or parent == "society":
                return tid if tm is not None else None
            tid = parent
        return None

    def tree(self) -> dict:
        """The organisation as nested nodes: the society (level 0), its goals, each team and its goals."""
        def node(tm: Team) -> dict:
            return {"id": tm.id, "level": tm.level, "leader": tm.leader, "term": tm.term, "state": tm.state,
                    "income": self.tasks[tm.id].price if tm.id in self.tasks else None, "paid": tm.paid,
                    "members": sorted({g.holder for g in goals(tm.id) if g.holder}),
                    "tasks": [task_json(g) for g in goals(tm.id)],
                    "children": [node(self.teams[g.id]) for g in goals(tm.id) if g.id in self.teams]}

        def goals(team: str) -> list[TaskState]:
            tm = self.teams.get(team)
            ids = list(tm.goals) if tm else [t.id for t in self.tasks.values() if t.team == team]
            return [self.tasks[i] for i in ids if i in self.tasks]

        top = goals("society")
        return {"id": "society", "level": 0, "leader": self.leader, "term": self.term,
                "state": "active", "income": sum(t.price or 0.0 for t in top) or None,
                "paid": sum(t.income for t in top), "members": sorted({t.holder for t in top if t.holder}),
                "tasks": [task_json(t) for t in top],
                "children": [node(self.teams[t.id]) for t in top if t.id in self.teams]}


def task_json(t: TaskState) -> dict:
    return {"id": t.id, "holder": t.holder, "state": t.state, "price": t.price, "income": t.income}


@dataclass(frozen=True)
class Body:
    id: str
    kind: str
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0

    @property
    def heading(self) -> float:
        """Direction of motion, rad (0 when still)."""
        return math.atan2(self.vy, self.vx) if math.hypot(self.vx, self.vy) > 1e-3 else 0.0


def bodies_of(trace: dict) -> list[Body]:
    """A trace's rows as bodies (old traces have no velocity: it reads as 0)."""
    out = []
    for row in trace.get("bodies") or ():
        try:
            vx, vy = (row[4], row[5]) if len(row) >= 6 else (0.0, 0.0)
            out.append(Body(str(row[0]), str(row[1]), float(row[2]), float(row[3]), float(vx), float(vy)))
        except (TypeError, ValueError, IndexError):
            continue
    return out


class History:
    """The events of one run, and the state at any time ``t`` (s since the first event).

    :meth:`extend` appends events as a live run records them (kept in ``ts`` order).
    """

    #: an organisation checkpoint is kept every this many events (state_at folds from the nearest)
    CHECK_EVERY = 200

    def __init__(self, events: list[dict], arena: dict | None = None) -> None:
        self.arena = arena or {}
        self.events: list[dict] = []
        self.t0: float | None = None
        self._ts: list[float] = []
        self._frames: list[tuple[float, list[Body]]] = []
        self._checks: list[tuple[int, Org]] = [(0, Org())]  # (events folded, org after them)
        #: the earliest ``ts`` of each :meth:`extend` so far, in arrival order: a live reader asks what
        #: came since its last look (:meth:`earliest_since`), however old its events are
        self.batches: list[float] = []
        self.extend(events)

    # --- building ---------------------------------------------------------------------------------
    def extend(self, events: list[dict]) -> None:
        """Add events (any order; an event older than the last one is placed by its ``ts``)."""
        if events:
            self.batches.append(min(float(e["ts"]) for e in events))
        for e in sorted(events, key=lambda x: float(x["ts"])):
            ts = float(e["ts"])
            if self.t0 is None:
                self.t0 = ts
            i = bisect.bisect_right(self._ts, ts)
            self._ts.insert(i, ts)
            self.events.insert(i, e)
            if i < len(self.events) - 1:  # late arrival: checkpoints after it are wrong now
                self._checks = [c for c in self._checks if c[0] <= i]
            if e.get("robot") == WORLD and e.get("name") == "trace":
                t = ts - self.t0
                j = bisect.bisect_right([f[0] for f in self._frames], t) if self._frames and t < self._frames[-1][0] \
                    else len(self._frames)
                self._frames.insert(j, (t, bodies_of(e.get("data") or {})))

    @property
    def duration(self) -> float:
        return (self._ts[-1] - self.t0) if self._ts and self.t0 is not None else 0.0

    def org_at(self, t: float) -> Org:
        """The organisation after every event at or before ``t``."""
        n = bisect.bisect_right(self._ts, (self.t0 or 0.0) + t)
        k = max(i for i, c in enumerate(self._checks) if c[0] <= n)
        done, org = self._checks[k]
        org = org.copy()
        for i in range(done, n):
            org.apply(self.events[i])
            if (i + 1) % self.CHECK_EVERY == 0 and (i + 1) > self._checks[-1][0]:
                self._checks.append((i + 1, org.copy()))
        return org

    def bodies_at(self, t: float) -> list[Body]:
        """Every body at ``t``: linear between the two traces around it (when close enough), else the last."""
        times = [f[0] for f in self._frames]
        i = bisect.bisect_right(times, t)
        if i == 0:
            return []
        t_a, a = self._frames[i - 1]
        if i == len(self._frames) or self._frames[i][0] - t_a > MAX_GAP_S:
            return a
        t_b, b = self._frames[i]
        f = (t - t_a) / (t_b - t_a) if t_b > t_a else 0.0
        later = {x.id: x for x in b}
        out = []
        for x in a:
            y = later.get(x.id)
            if y is None:
                out.append(x)
            else:
                out.append(Body(x.id, x.kind, x.x + f * (y.x - x.x), x.y + f * (y.y - x.y),
                                x.vx + f * (y.vx - x.vx), x.vy + f * (y.vy - x.vy)))
        return out

    def frame_times(self) -> list[float]:
        return [f[0] for f in self._frames]

    def earliest_since(self, batch: int) -> float | None:
        """The time (s, run-relative) of the earliest event added after the first ``batch`` extends, or None."""
        new = self.batches[batch:]
        return min(new) - (self.t0 or 0.0) if new else None

    def timeline(self, since: float = -1.0) -> list[dict]:
        """Notable events after ``since`` (s): ``{t, name, robot, text}``, the ones :data:`TIMELINE` names."""
        out = []
        start = bisect.bisect_right(self._ts, (self.t0 or 0.0) + since)
        shown: set[tuple[Any, ...]] = set()
        for e in self.events[start:]:
            name = e.get("name")
            if name not in TIMELINE:
                continue
            r = e.get("robot")
            d = e.get("data") if isinstance(e.get("data"), dict) else {}
            if name == "fault" and r == WORLD:
                continue  # the harness records each fault it injects; the world's is the same one applied
            if name == "elected":
                key = (d.get("leader"), e.get("term"))
                if key in shown or d.get("leader") != r:
                    continue  # each robot records the election it learned; the leader's own says it once
                shown.add(key)
            # rounded up to the ms: the state at an entry's t has the entry's event in it
            out.append({"t": math.ceil((float(e["ts"]) - (self.t0 or 0.0)) * 1000) / 1000, "name": name, "robot": r,
                        "term": int(e.get("term") or 0), "text": describe(name, r, d)})
        return out

    def state_at(self, t: float) -> dict:
        """Everything a view draws at ``t`` (s), as JSON-ready data."""
        org = self.org_at(t)
        bodies = self.bodies_at(t)
        seen = {b.id for b in bodies}
        bodies += [Body(i, "evader", x, y) for i, (x, y) in org.captured.items() if i not in seen and x == x]
        teams = {}
        for b in bodies:
            if b.kind == "robot":
                teams[b.id] = org.team_of(b.id)
        leaders = {tm.leader: tm.id for tm in org.teams.values() if tm.state == "active"}
        rings = [{"team": tm.id, "target": tm.target} for tm in org.teams.values()
                 if tm.state == "active" and tm.target and tm.target not in org.captured]
        return {"t": round(t, 3), "duration": round(self.duration, 3),
                "bodies": [{"id": b.id, "kind": b.kind, "x": round(b.x, 3), "y": round(b.y, 3),
                            "heading": round(b.heading, 3), "team": teams.get(b.id),
                            "leader": b.id == org.leader and "society" or (b.id in leaders and "team") or None,
                            "dead": b.id in org.dead, "captured": b.id in org.captured}
                           for b in bodies],
                "society": {"leader": org.leader, "term": org.term},
                "tree": org.tree(), "income": {k: round(v, 3) for k, v in sorted(org.income.items())},
                "rings": rings, "team_order": self.team_order()}

    def team_order(self) -> list[str]:
        """Level-1 teams in the order they formed: a team's colour is its place here."""
        seen: list[str] = []
        for e in self.events:
            if e.get("name") == "team_formed":
                d = e.get("data") or {}
                if isinstance(d.get("team"), str) and int(d.get("level") or 1) == 1 and d["team"] not in seen:
                    seen.append(d["team"])
        return seen

    def faults(self) -> list[dict]:
        """Each fault the harness injected: ``{t, action, target, x, y}`` (the target's place then, if traced)."""
        out = []
        for e in self.events:
            d = e.get("data") if isinstance(e.get("data"), dict) else {}
            if e.get("robot") == HARNESS and e.get("name") == "fault" and isinstance(d.get("target"), str):
                t = float(e["ts"]) - (self.t0 or 0.0)
                at = next((b for b in self.bodies_at(t) if b.id == d["target"]), None)
                out.append({"t": t, "action": d.get("action"), "target": d["target"],
                            "x": at.x if at else None, "y": at.y if at else None})
        return out


def describe(name: str, robot: Any, d: dict) -> str:
    """One line for the timeline."""
    if name == "elected":
        return f"{d.get('leader')} elected society leader"
    if name == "team_elected":
        return f"{d.get('leader')} leads {d.get('team')} after {d.get('previous')}"
    if name == "team_formed":
        return f"{robot} forms {d.get('team')} (level {d.get('level')})"
    if name == "awarded":
        return f"{robot} awards {d.get('task')} to {d.get('robot')}"
    if name == "handed_over":
        return f"{d.get('task')} handed over to {d.get('holder')}"
    if name == "capture":
        return f"{d.get('subject')} captured by {', '.join(map(str, d.get('robots') or ()))}"
    if name == "fault":
        return f"fault: {d.get('action')} {d.get('target')}"
    if name in ("team_done", "team_failed", "team_dissolved"):
        return f"{robot}: {d.get('team')} {name.split('_')[1]}"
    return f"{robot} {TIMELINE.get(name, name)} {d.get('task') or d.get('team') or ''}".strip()


def arena_of(scenario: dict) -> dict:
    """What a view draws of the scenario's world: size, obstacles, evaders, boxes, goals, capture radius."""
    w = scenario.get("world") if isinstance(scenario.get("world"), dict) else {}
    goals = []
    for task in scenario.get("tasks") or ():
        p = task.get("params") if isinstance(task, dict) and isinstance(task.get("params"), dict) else {}
        for kx, ky in (("x", "y"), ("gx", "gy")):
            if isinstance(p.get(kx), (int, float)) and isinstance(p.get(ky), (int, float)):
                goals.append({"task": task.get("id"), "x": p[kx], "y": p[ky]})
    return {"width": w.get("width", 40.0), "height": w.get("height", 30.0), "obstacles": list(w.get("obstacles") or ()),
            "capture_radius": w.get("capture_radius", 1.5), "goals": goals, "name": scenario.get("name")}


def load(run_dir: Path) -> History:
    """The history of a run directory (finished, killed or still running).

    Raises:
        HistoryError: ``run_dir`` is not a directory, or holds no events.
    """
    if not run_dir.is_dir():
        raise HistoryError(f"{run_dir} is not a run directory")
    events = read_run(run_dir)
    if not events:
        raise HistoryError(f"{run_dir} holds no events (*.events.jsonl)")
    return History(events, load_arena(run_dir))


def load_arena(run_dir: Path) -> dict:
    """The arena from ``scenario.json``, else from the world's ``started`` spec, else a default."""
    try:
        return arena_of(json.loads((run_dir / "scenario.json").read_text()))
    except (OSError, ValueError, AttributeError):
        pass
    for e in read_run(run_dir)[:200]:
        if e.get("robot") == WORLD and e.get("name") == "started":
            return arena_of({"world": (e.get("data") or {}).get("spec") or {}})
    return arena_of({})
