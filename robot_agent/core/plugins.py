"""The one place the core calls task kinds (plug-ins), and checks what they return.

A kind's params, plan, price, route or discovered task may be wrong in two
ways: it raises, or it builds something the core must not act on (an invalid
subtask, a plan whose relations name strangers, a negative or infinite price,
an endless route). Either way it is the remote party's or the plug-in's fault,
never the robot's: :class:`KindGuard` turns it into :class:`KindRefused` with a
reason the core sends back (a refusal, a decline, a rejected submit, a failed
task), and counts it in ``kind_error.<call>``.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import Callable, TypeVar

from pydantic import ValidationError

from schemas import CooperativeRobot, Norms, Relation, Task

from ..kinds.base import BidContext, Discovery, KindRegistry, Plan, TaskKind

log = logging.getLogger("hwrom.core.plugins")

MAX_SUBTASKS = 256  #: a plan may split a task into at most this many subtasks (a call's item limit)
MAX_ROUTE = 4096  #: waypoints of one task done alone
MAX_PRICE_S = 1e9  #: a price above this (s) is no estimate

T = TypeVar("T")


class KindRefused(Exception):
    """A task kind refused or failed; ``str()`` is the reason for the remote party."""


def _first_line(exc: BaseException) -> str:
    if isinstance(exc, ValidationError):
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        return f"{exc.title}: {where}: {err['msg']}" if where else f"{exc.title}: {err['msg']}"
    text = str(exc).strip().splitlines()
    return text[0][:300] if text else type(exc).__name__


class KindGuard:
    """Calls the kinds of ``registry`` for the core; every method returns a checked value or raises
    :class:`KindRefused`."""

    def __init__(self, registry: KindRegistry, me: str, stats: Counter[str]) -> None:
        self.registry = registry
        self.me = me
        self.stats = stats  #: ``kind_error.<call>`` counts land here (the robot's counters)

    def _call(self, what: str, task_id: str, fn: Callable[[], T]) -> T:
        try:
            return fn()
        except KindRefused:
            raise
        except Exception as exc:  # the plug-in's error: the caller owns it (STYLE.md rule 9)
            self.stats[f"kind_error.{what}"] += 1
            log.warning("%s: kind %s of task %s raised: %s", self.me, what, task_id, _first_line(exc))
            raise KindRefused(f"{what} of {task_id} failed: {_first_line(exc)}") from None

    # --- the task itself ---------------------------------------------------------------
    def kind(self, task: Task) -> TaskKind:
        """The kind of ``task`` with its params validated."""
        try:
            kind = self.registry.get(task)
        except KeyError as exc:
            raise KindRefused(str(exc.args[0])) from None
        self._call("params", task.id, lambda: kind.params(task))
        return kind

    def check(self, task: Task, profile: CooperativeRobot) -> Plan | None:
        """Params valid and, if the task decomposes, a plan the core can build: its plan, or None."""
        self.kind(task)
        return self.plan(task, profile)

    def plan(self, task: Task, profile: CooperativeRobot, attempt: int = 0) -> Plan | None:
        """Step 3, checked: None (done alone) or a plan whose every subtask is a valid task of a known kind
        one level down, with fresh unique ids, and whose relations name only its subtasks."""
        kind = self.kind(task)
        plan = self._call("plan", task.id, lambda: kind.plan(task, profile, attempt))
        if plan is None:
            return None
        why = self._bad_plan(task, plan)
        if why is not None:
            self.stats["kind_error.plan"] += 1
            raise KindRefused(f"plan of {task.id} refused: {why}")
        for sub in plan.subtasks:
            self.kind(sub)
        return plan

    def _bad_plan(self, task: Task, plan: object) -> str | None:
        if not isinstance(plan, Plan):
            return f"not a Plan but {type(plan).__name__}"
        subs = plan.subtasks
        if not isinstance(subs, tuple) or not 1 <= len(subs) <= MAX_SUBTASKS:
            return f"needs 1..{MAX_SUBTASKS} subtasks"
        if not all(isinstance(s, Task) for s in subs):
            return "a subtask is not a Task"
        ids = [s.id for s in subs]
        if len(set(ids)) != len(ids) or task.id in ids:
            return "subtask ids repeat"
        for s in subs:
            if s.parent != task.id or s.level != task.level + 1:
                return f"subtask {s.id} is not one level below {task.id}"
        known = set(ids)
        if not isinstance(plan.relations, tuple) or not all(
                isinstance(r, Relation) and r.a in known and r.b in known for r in plan.relations):
            return "a relation names a task outside the plan"
        if plan.norms is not None and not isinstance(plan.norms, Norms):
            return "norms are not Norms"
        return None

    # --- bidding -----------------------------------------------------------------------
    def can_do(self, ctx: BidContext, task: Task) -> str | None:
        """None if this robot can take ``task``, else why not (a kind's error is a reason too)."""
        kind = self.kind(task)
        self.plan(task, ctx.profile)
        why = self._call("can_do", task.id, lambda: kind.can_do(ctx, task))
        return None if why is None else str(why)[:300]

    def price(self, ctx: BidContext, task: Task) -> float:
        """The kind's price (s), finite and in ``[0, MAX_PRICE_S]``."""
        kind = self.kind(task)
        price = self._call("price", task.id, lambda: float(kind.price(ctx, task)))
        if not (math.isfinite(price) and 0.0 <= price <= MAX_PRICE_S):
            self.stats["kind_error.price"] += 1
            raise KindRefused(f"price of {task.id} refused: {price!r} is not in [0, {MAX_PRICE_S:g}] s")
        return price

    def route(self, task: Task) -> list[tuple[float, float]]:
        """The task's waypoints: at most ``MAX_ROUTE`` finite points."""
        kind = self.kind(task)
        pts = self._call("waypoints", task.id, lambda: [(float(x), float(y)) for x, y in kind.waypoints(task)])
        if len(pts) > MAX_ROUTE or not all(math.isfinite(x) and math.isfinite(y) for x, y in pts):
            self.stats["kind_error.waypoints"] += 1
            raise KindRefused(f"route of {task.id} refused: more than {MAX_ROUTE} points or not finite")
        return pts

    def reach(self, task: Task, most: float) -> float:
        """How near a waypoint counts as reached when nothing nearer can be reached: finite, in
        ``[0, most]`` (a plug-in cannot make a robot skip its route); 0 if the kind cannot say."""
        try:
            kind = self.kind(task)
            r = self._call("reach", task.id, lambda: float(kind.reach(task)))
        except KindRefused:
            return 0.0
        return min(max(r, 0.0), most) if math.isfinite(r) else 0.0

    def committed_route(self, tasks: tuple[Task, ...]) -> tuple[tuple[float, float], ...]:
        """The places ``tasks`` (held, in order) still take the robot through; a task without a valid
        route adds none."""
        out: list[tuple[float, float]] = []
        for t in tasks:
            try:
                out += self.route(t)
            except KindRefused:
                continue
        return tuple(out)

    def target(self, task: Task) -> str | None:
        """The world body ``task`` is about, if any (None for a task whose kind cannot say)."""
        try:
            kind = self.kind(task)
            target = self._call("target", task.id, lambda: kind.target(task))
        except KindRefused:
            return None
        return str(target) if target else None

    # --- discovery ----------------------------------------------------------------------
    def discovered(self, target: str, target_kind: str, x: float, y: float, discovery: Discovery,
                   profile: CooperativeRobot) -> Task | None:
        """The first valid task any kind raises for a found target, or None."""
        for kind in self.registry:
            try:
                task = self._call("discovered", target, lambda: kind.discovered(target, target_kind, x, y, discovery))
                if task is None:
                    continue
                if not isinstance(task, Task):
                    raise KindRefused(f"kind {kind.name} discovered a {type(task).__name__}, not a Task")
                self.check(task, profile)
            except KindRefused as exc:
                self.stats["kind_error.discovered"] += 1
                log.warning("%s: %s", self.me, exc)
                continue
            return task
        return None
