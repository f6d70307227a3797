"""What one robot knows of the others: where they were, how fast they may have moved, who holds work.

A manager uses it to call only the robots that can bid (``Manager._callees``):
it bounds from below what each robot would bid for each goal, and calls the
robots a least-total assignment could use. Nothing here is trusted for safety:
a wrong belief costs a widened call or a worse award, never a second holder.

Where the knowledge comes from (no message exists for it alone):

* ``hello`` (on joining, and each robot's answer to a newcomer's) and every
  ``propose`` / ``refuse`` carry the sender's pose ``at`` and its ``drift``
  (m/s it may move at until it speaks again: 0 for a robot that stays put until
  it is given work; unknown means its top speed);
* a broadcast ``reject`` names every robot a call awarded, and every team's
  ``cfp`` names its team leader: both hold work from then on (and move at their
  top speed while they do it), until they answer a call as free again;
* the managers of this robot know their own holders exactly (``Manager.busy_members``).

The bound (``lower_bounds``) mirrors :meth:`TaskKind.price`: a robot at ``p``
pays the trip from ``p`` to the goal's entry point (its anchor if it
decomposes, else its first waypoint) plus what the goal costs from there. A
robot last heard at ``q`` with drift ``v`` for ``s`` seconds is somewhere in the
disc of radius ``v * s`` around ``q``; the bound uses the nearest point of that
disc. Commitments only add to a price (route times obey the triangle
inequality), so the bound holds for busy robots too. A kind that overrides
``price`` gets no bound (0): its robots are always called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from schemas import CooperativeRobot, Task

from ..kinds.base import BidContext, TaskKind
from .plugins import KindGuard, KindRefused

#: s a belief that a robot holds work, heard from others (a reject, a team's call), is kept before the
#: robot counts as free again (wherever it may have driven meanwhile): it answers the next call itself
HEARSAY_BUSY_S = 30.0
#: goals whose calling team is remembered, and goal shapes kept (the oldest are forgotten)
MAX_PARENTS = 4096
MAX_SHAPES = 4096
_MISSING = object()
#: relative and absolute slack (s) below a bound: bids are rounded to 6 decimals on the wire
_SLACK_REL, _SLACK_ABS = 1e-9, 1e-5


@dataclass
class Known:
    """One robot as this robot knows it."""

    at: tuple[float, float] | None = None  #: m, where it said it was
    heard: float = 0.0  #: when it said so (this robot's clock, s)
    drift: float | None = None  #: m/s it said it may move at meanwhile; None: its top speed
    moving_since: float | None = None  #: since then it may have moved at its top speed (it was given work)
    busy_since: float | None = None  #: we heard it holds work since then
    leads: str | None = None  #: the team it leads (busy for every other team's call)


class Directory:
    """The robot's knowledge of the others, shared by its contractor and all its managers.

    Args:
        me: this robot's id.
        kinds: the guarded task kinds (the bound asks a goal's kind where its route starts).
        profiles: CR frames by robot id (the society's, from ``hello``): motion, skills, organisation.
    """

    def __init__(self, me: str, kinds: KindGuard, profiles: dict[str, CooperativeRobot] | None = None) -> None:
        self.me = me
        self.kinds = kinds
        self.profiles: dict[str, CooperativeRobot] = profiles if profiles is not None else {}
        self.known: dict[str, Known] = {}
        #: the live members (the node's): what others say of robots that are not is not kept (a flood of
        #: forged ids never grows the directory); None: keep everything
        self.members: set[str] | None = None
        #: robots suspected by heartbeat silence while their token lingers (frozen, cut off): no call waits
        #: for them until they are heard again (the node keeps this set)
        self.suspected: set[str] = set()
        self.own_pose: tuple[float, float] | None = None  #: set by the contractor from sensing
        self.parent: dict[str, str] = {}  #: goal (a team it may form) -> the team that called for it
        #: (task id, what its price depends on) -> where its price route starts and what it costs from there
        self._shapes: dict[tuple, tuple[tuple[float, float] | None, float] | None] = {}
        # the same knowledge by row, for bounds over many robots at once (kept in step with ``known``)
        self._row: dict[str, int] = {}
        self._frame: list[CooperativeRobot | None] = []  #: the CR frame each row's motion and group come from
        self._groups: dict[tuple, int] = {}  #: what prices depend on -> group id
        self._group_frame: list[CooperativeRobot] = []
        self._grow(64)

    def _grow(self, size: int) -> None:
        old = len(self._frame)
        pad = size - old

        def more(a: np.ndarray | None, fill, shape=()) -> np.ndarray:
            extra = np.full((pad, *shape), fill)
            return extra if a is None else np.concatenate([a, extra])
        first = old == 0
        self._at = more(None if first else self._at, 0.0, (2,))
        self._seen = more(None if first else self._seen, False)
        self._heard = more(None if first else self._heard, 0.0)
        self._drift = more(None if first else self._drift, np.nan)
        self._moving = more(None if first else self._moving, np.nan)
        self._speed = more(None if first else self._speed, 1.0)
        self._accel = more(None if first else self._accel, 1.0)
        self._group = more(None if first else self._group, -1)
        self._frame += [None] * pad

    def _index(self, robot: str) -> int:
        i = self._row.get(robot)
        if i is None:
            i = self._row[robot] = len(self._row)
            if i >= len(self._frame):
                self._grow(2 * len(self._frame))
        return i

    def _sync(self, robot: str, k: Known | None) -> None:
        i = self._index(robot)
        if k is None or k.at is None:
            self._seen[i] = False
            return
        self._at[i] = k.at
        self._seen[i] = True
        self._heard[i] = k.heard
        self._drift[i] = np.nan if k.drift is None else k.drift
        self._moving[i] = np.nan if k.moving_since is None else k.moving_since

    # --- what we hear ---------------------------------------------------------------
    def heard(self, robot: str, at: tuple[float, float] | None, drift: float | None, now: float,
              free: bool | None = None) -> None:
        """``robot`` said where it is (``at``, may be None) and, if ``free`` is not None, whether it is free."""
        if robot == self.me or (self.members is not None and robot not in self.members):
            return
        k = self.known.setdefault(robot, Known())
        if at is not None:
            k.at, k.heard, k.drift, k.moving_since = (float(at[0]), float(at[1])), now, drift, None
        if free is True:
            k.busy_since, k.leads = None, None  # where it drove meanwhile stays in ``moving_since``
        elif free is False:
            k.leads = None  # busy for this call too: more than leading
            if k.busy_since is None:
                k.busy_since = now
            if k.moving_since is None and at is None:
                k.moving_since = now
        self._sync(robot, k)

    def busy(self, robot: str, now: float, leads: str | None = None) -> None:
        """``robot`` holds work from ``now`` on (an award named it; it leads ``leads``): it may drive."""
        if robot == self.me or (self.members is not None and robot not in self.members):
            return
        k = self.known.setdefault(robot, Known())
        if k.busy_since is None or now - k.busy_since > HEARSAY_BUSY_S:
            k.busy_since = now
        if k.moving_since is None:
            k.moving_since = now
        if leads is not None:
            k.leads = leads
        self._sync(robot, k)

    def forget(self, robot: str) -> None:
        self.known.pop(robot, None)
        if robot in self._row:
            self._sync(robot, None)

    # --- what we believe --------------------------------------------------------------
    def believed_busy(self, robot: str, team: str, now: float) -> bool:
        """Does ``robot`` hold work that keeps it from bidding in ``team``'s calls (as far as we heard)? A
        robot that only leads a team may bid in that team's calls and in those of the teams it formed."""
        k = self.known.get(robot)
        if k is None or k.busy_since is None or now - k.busy_since > HEARSAY_BUSY_S:
            return False
        return k.leads is None or (k.leads != team and self.parent.get(team) != k.leads)

    def sibling_rank(self, team: str) -> int:
        """How many goals of the call that offered ``team``'s task come before it (by id): 0 if none, or if
        we never heard that call."""
        parent = self.parent.get(team)
        if parent is None:
            return 0
        return sum(1 for g, p in self.parent.items() if p == parent and g < team)

    def heard_call(self, leader: str, team: str, items: tuple[Task, ...], now: float) -> None:
        """A team's call: its sender leads ``team``, whose goals are ``items`` (teams they form are below it)."""
        self.busy(leader, now, leads=team)
        for t in items:
            self.parent[t.id] = team
        while len(self.parent) > MAX_PARENTS:
            self.parent.pop(next(iter(self.parent)))

    def _rows(self, robots: list[str]) -> np.ndarray:
        """Row of each robot, its frame's motion and group brought up to date."""
        idx = np.empty(len(robots), dtype=np.intp)
        for n, r in enumerate(robots):
            i = self._row.get(r)
            if i is None:
                i = self._index(r)
            idx[n] = i
            prof = self.profiles.get(r)
            if prof is not self._frame[i]:
                self._frame[i] = prof
                if prof is None:
                    self._group[i] = -1
                    continue
                cap = prof.capability
                self._speed[i], self._accel[i] = cap.motion.max_speed, cap.motion.max_accel
                key = (cap.motion.max_speed, cap.motion.max_accel, cap.organisation, cap.skills)
                g = self._groups.get(key)
                if g is None:
                    g = self._groups[key] = len(self._group_frame)
                    self._group_frame.append(prof)
                self._group[i] = g
        return idx

    def lower_bounds(self, robots: list[str], items: list[Task], now: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(bound, guess, known)``. ``bound[i, j]`` (s) is at most what ``robots[i]`` would bid for
        ``items[j]`` (``inf``: its CR frame says it cannot take it); ``guess[i, j]`` is its bid if it has
        not moved since it last spoke; ``known[i]`` is False where we do not know where the robot is (its
        bound and guess are then what the goal costs from its entry point).
        """
        n, k = len(robots), len(items)
        bound, guess = np.zeros((n, k)), np.zeros((n, k))
        if n == 0 or k == 0:
            return bound, guess, np.zeros(n, dtype=bool)
        idx = self._rows(robots)
        group, speed, accel = self._group[idx], self._speed[idx], self._accel[idx]
        known = self._seen[idx] & (group >= 0)
        xy = self._at[idx]
        drift = np.where(np.isnan(self._drift[idx]), speed, np.minimum(self._drift[idx], speed))
        heard, moving = self._heard[idx], self._moving[idx]
        # within ``drift`` of where it said until it was given work, at its top speed since
        still_until = np.where(np.isnan(moving), now, np.minimum(moving, now))
        radius = drift * np.maximum(0.0, still_until - heard) + speed * np.maximum(0.0, now - still_until)
        if self.me in self._row:
            mine = np.flatnonzero(idx == self._row[self.me])
            if mine.size:
                if self.own_pose is not None:
                    xy[mine], radius[mine], known[mine] = self.own_pose, 0.0, group[mine] >= 0
                else:
                    known[mine] = False
        groups = {g: np.flatnonzero(group == g) for g in np.unique(group[group >= 0])}
        for j, task in enumerate(items):
            for g, rows in groups.items():
                shape = self._shapes.get((task.id, g), _MISSING)
                if shape is _MISSING:
                    shape = self._shapes[(task.id, g)] = self._shape(task, self._group_frame[g])
                    while len(self._shapes) > MAX_SHAPES:
                        self._shapes.pop(next(iter(self._shapes)))
                if shape is None:
                    continue
                entry, tail = shape
                if math.isinf(tail) or entry is None:
                    bound[rows, j] = guess[rows, j] = tail
                    continue
                d = np.hypot(xy[rows, 0] - entry[0], xy[rows, 1] - entry[1])
                v, a, seen = speed[rows], accel[rows], known[rows]
                near = np.maximum(0.0, d - radius[rows])
                bound[rows, j] = np.where(seen, _profile_time(near, v, a), 0.0) + tail
                guess[rows, j] = np.where(seen, _profile_time(d, v, a), 0.0) + tail
        finite = np.isfinite(bound)
        bound[finite] = np.maximum(0.0, bound[finite] * (1.0 - _SLACK_REL) - _SLACK_ABS)
        return bound, guess, known

    def _shape(self, task: Task, profile: CooperativeRobot) -> tuple[tuple[float, float] | None, float] | None:
        """``(entry, tail)`` of ``task``'s price for a robot with ``profile``: it pays the trip to ``entry``
        plus ``tail`` (``inf``: it cannot take the task); None: no bound for this kind (a price of its own)."""
        try:
            kind = self.kinds.kind(task)
            if type(kind).price is not TaskKind.price:
                return None
            plan = self.kinds.plan(task, profile)
            if plan is not None:
                entry = kind.anchor(task)
            else:
                route = self.kinds.route(task)
                entry = route[0] if route else kind.anchor(task)
            ctx = BidContext(profile=profile, pose=entry if entry is not None else (0.0, 0.0))
            if type(kind).can_do is TaskKind.can_do and self.kinds.can_do(ctx, task) is not None:
                return None, math.inf
            return entry, self.kinds.price(ctx, task)
        except KindRefused:
            return None


def _profile_time(d: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``robot_agent.cost.profile_time`` over arrays (one entry per robot)."""
    return np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))
