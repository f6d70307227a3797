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

from schemas import CooperativeRobot, Task

from ..kinds.base import BidContext, TaskKind
from .plugins import KindGuard, KindRefused

#: s a belief that a robot holds work, heard from others (a reject, a team's call), is kept before the
#: robot counts as free again (wherever it may have driven meanwhile): it answers the next call itself
HEARSAY_BUSY_S = 30.0
#: goals whose calling team is remembered, and goal shapes kept (the oldest are forgotten)
MAX_PARENTS = 4096
MAX_KNOWN = 4096  #: robots whose place is kept; beyond, only the members' (robots come and go)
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
        #: robot -> (the CR frame its motion and group come from, its group id, its motion's numbers); re-read
        #: when the frame changes
        self._frame: dict[str, tuple] = {}
        self._groups: dict[tuple, int] = {}  #: what prices depend on -> group id
        self._group_frame: list[CooperativeRobot] = []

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

    def gone(self, robot: str, now: float) -> None:
        """``robot``'s token went. Where it was stays known, as a place it may drive from at its top speed:
        a token that comes back without a hello (a session that missed its lease under load) must not leave
        the robot unbounded, so called on every call; a restarted robot says hello with its place."""
        k = self.known.get(robot)
        if k is not None and k.moving_since is None:
            k.moving_since = now
        if len(self.known) > MAX_KNOWN and self.members is not None:
            for r in [r for r in self.known if r not in self.members]:
                del self.known[r]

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

    def _frame_of(self, robot: str, prof: CooperativeRobot) -> tuple:
        """``(prof, group, max speed, max accel, v * v / a, v / a)`` of ``robot`` by its CR frame ``prof``."""
        motion = prof.capability.motion
        key = (motion.max_speed, motion.max_accel, prof.capability.organisation, prof.capability.skills)
        g = self._groups.get(key)
        if g is None:
            g = self._groups[key] = len(self._group_frame)
            self._group_frame.append(prof)
        v, a = motion.max_speed, motion.max_accel
        frame = self._frame[robot] = (prof, g, v, a, v * v / a, v / a)
        return frame

    def lower_bounds(self, robots: list[str], items: list[Task], now: float
                     ) -> tuple[list[list[float]], list[list[float]], list[bool]]:
        """``(bound, guess, known)``. ``bound[i][j]`` (s) is at most what ``robots[i]`` would bid for
        ``items[j]`` (``inf``: its CR frame says it cannot take it); ``guess[i][j]`` is its bid if it has
        not moved since it last spoke; ``known[i]`` is False where we do not know where the robot is (its
        bound and guess are then what the goal costs from its entry point).
        """
        n, k = len(robots), len(items)
        bound = [[0.0] * k for _ in range(n)]
        guess = [[0.0] * k for _ in range(n)]
        known = [False] * n
        if n == 0 or k == 0:
            return bound, guess, known
        # per group, its rows we know where they are: (its bounds, its guesses, x, y, how far it may be from
        # there, top speed, top accel, the distance it spends speeding up and slowing down, what that costs
        # beyond d / v)
        seen: dict[int, list[tuple[list[float], list[float], float, float, float, float, float, float, float]]] = {}
        blind: dict[int, list[int]] = {}  #: per group, its rows we do not know where they are
        profiles, frames, heard = self.profiles, self._frame, self.known.get
        for i, r in enumerate(robots):
            prof = profiles.get(r)
            if prof is None:
                continue  # no frame: bound and guess 0 (it is called)
            frame = frames.get(r)
            if frame is None or frame[0] is not prof:
                frame = self._frame_of(r, prof)
            _, g, v, a, ramp, over = frame
            at, radius = None, 0.0
            if r == self.me:
                at = self.own_pose
            else:
                kn = heard(r)
                if kn is not None and kn.at is not None:
                    at = kn.at
                    drift = kn.drift
                    if drift is None or drift > v:
                        drift = v
                    # within ``drift`` of where it said until it was given work, at its top speed since
                    since = kn.moving_since
                    still_until = now if since is None or since > now else since
                    still, moving = still_until - kn.heard, now - still_until
                    radius = drift * (still if still > 0.0 else 0.0) + v * (moving if moving > 0.0 else 0.0)
            if at is None:
                blind.setdefault(g, []).append(i)
            else:
                known[i] = True
                seen.setdefault(g, []).append((bound[i], guess[i], at[0], at[1], radius, v, a, ramp, over))
        keep, cut, hypot, sqrt = 1.0 - _SLACK_REL, _SLACK_ABS, math.hypot, math.sqrt
        order = sorted(seen.keys() | blind.keys())
        for j, task in enumerate(items):
            for g in order:
                shape = self._shapes.get((task.id, g), _MISSING)
                if shape is _MISSING:
                    shape = self._shapes[(task.id, g)] = self._shape(task, self._group_frame[g])
                    while len(self._shapes) > MAX_SHAPES:
                        self._shapes.pop(next(iter(self._shapes)))
                if shape is None:
                    continue
                entry, tail = shape
                if math.isinf(tail) or entry is None:
                    low = tail if math.isinf(tail) else max(0.0, tail * keep - cut)
                    for i in blind.get(g, ()):
                        bound[i][j], guess[i][j] = low, tail
                    for row in seen.get(g, ()):
                        row[0][j], row[1][j] = low, tail
                    continue
                low = max(0.0, (0.0 + tail) * keep - cut)
                for i in blind.get(g, ()):  # nobody knows where: what the goal costs from its entry point
                    bound[i][j], guess[i][j] = low, 0.0 + tail
                ex, ey = entry
                for brow, grow, x, y, radius, v, a, ramp, over in seen.get(g, ()):
                    d = hypot(x - ex, y - ey)
                    near = d - radius
                    if near < 0.0:
                        near = 0.0
                    # ``robot_agent.cost.profile_time`` of the nearest point of its disc, and of where it said
                    b = (near / v + over if near >= ramp else 2.0 * sqrt(near / a)) + tail
                    b = b * keep - cut
                    brow[j] = b if b > 0.0 else 0.0
                    grow[j] = (d / v + over if d >= ramp else 2.0 * sqrt(d / a)) + tail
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
            if entry is not None and not (math.isfinite(entry[0]) and math.isfinite(entry[1])):
                return None, math.inf  # nowhere to go: as if it could not take it (no bound below a bid)
            ctx = BidContext(profile=profile, pose=entry if entry is not None else (0.0, 0.0))
            if type(kind).can_do is TaskKind.can_do and self.kinds.can_do(ctx, task) is not None:
                return None, math.inf
            return entry, self.kinds.price(ctx, task)
        except KindRefused:
            return None
