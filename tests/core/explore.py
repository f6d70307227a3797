"""An exhaustive explorer of the society election, driving the product's own :class:`Society` objects.

A world is n societies (one per robot) and the messages in flight between them. From each world every
next step is tried, depth first, up to a bounded depth:

- deliver any message in flight (in any order: reordering), or deliver it and keep a copy in flight (a
  duplicate, within a budget);
- fire a robot's next timer (its clock jumps to it: every robot's clock runs at any pace, so every timeout
  races every delivery);
- crash a robot (crash-stop, within a budget): it does nothing more, and each other robot hears its token
  go when that notice is delivered (a notice in flight like a message);
- partition (within a budget): the robots of one side hear every robot of the other side go, at once,
  while all live on (a partition as liveliness shows it; messages already in flight may still cross, as
  they do while a Zenoh lease runs out).

A message never delivered within the depth is a message dropped: every prefix of the exploration leaves
any subset of what is in flight undelivered, so drops need no step of their own.

After every step: at most one robot ever led each term (the path's history of leaders is part of the
world), and no robot's term went down. Worlds already explored at the same or a greater remaining depth
are not explored again (state hashing: a world is keyed by each robot's election state, deadlines relative
to its own clock, the messages in flight without their ids, and the history).
"""

from __future__ import annotations

import copy
import math
import itertools
from collections import Counter, OrderedDict
from dataclasses import dataclass, field

from robot_agent.core.effects import Send
from robot_agent.core.outbox import Outbox
from robot_agent.core.roster import Quorum
from robot_agent.core.society import ElectionTimes, Role, Society
from robot_agent.simnet import make_profile

_CONTAINERS = (dict, set, list, OrderedDict, Counter)
_HANDLERS = {"candidacy": "on_candidacy", "vote": "on_vote", "elected": "on_elected", "ack": "on_ack"}


@dataclass
class World:
    socs: dict[str, Society]
    now: dict[str, float]
    alive: set[str]
    flight: list[tuple[str, object, tuple]]  #: (receiver, message or ("down", robot), its key)
    leaders: dict[int, frozenset[str]] = field(default_factory=dict)  #: term -> who led it, on this path
    dups: int = 0
    crashes: int = 0
    cuts: int = 0  #: partitions made


@dataclass(frozen=True)
class Budget:
    depth: int
    dups: int = 1
    crashes: int = 1
    cuts: int = 0  #: partitions


class Violation(AssertionError):
    pass


def new_world(n: int, times: ElectionTimes = ElectionTimes()) -> World:
    ids = [f"r{i}" for i in range(1, n + 1)]
    profiles = {r: make_profile(r) for r in ids}
    socs = {}
    for r in ids:
        soc = Society(Outbox(r), profiles[r], times, Quorum(voters=tuple(ids), max_voters=n))
        for other in ids:
            if other != r:
                soc.member_up(other, 0.0)
                soc.profiles[other] = profiles[other]  # (as their hellos teach: hellos are not explored)
        socs[r] = soc
    w = World(socs, {r: 0.0 for r in ids}, set(ids), [])
    for r in ids:
        socs[r].start(0.0)
        # crashes here stop for good: no robot restarts having forgotten its votes, so none waits out the
        # elections it might have voted in (``Society.votes_from``)
        socs[r].votes_from = -math.inf
        _collect(w, r, hellos=False)
    return w


def settle(w: World, max_steps: int = 500) -> World:
    """Run ``w`` one plain way (what is in flight delivered first come first served, else the earliest
    timer) until one leader holds its lease and every robot follows it: a start for exploring what
    happens to a working society."""
    for _ in range(max_steps):
        leaders = [s for s in w.socs.values() if s.role is Role.LEADER]
        if len(leaders) == 1 and leaders[0].lease_held and not w.flight and all(
                s.leader == leaders[0].me for s in w.socs.values()):
            return w
        if w.flight:
            dst, _, k = w.flight[0]
            w = apply(w, ("deliver", dst, k))
        else:
            r = min(w.alive, key=lambda r: (w.socs[r].next_timer(), r))
            w = apply(w, ("timer", r))
    raise AssertionError("no leader settled")


def _collect(w: World, robot: str, hellos: bool = True) -> None:
    """Move what ``robot`` sent into flight (its broadcasts to every other robot)."""
    port = w.socs[robot].port
    for e in port.drain():
        if not isinstance(e, Send) or e.channel == "status" or (e.msg.kind == "hello" and not hellos):
            continue
        k = _msg_key(e.msg)
        if e.channel == "bcast":
            w.flight += [(r, e.msg, k) for r in w.socs if r != robot]
        elif e.to in w.socs and e.to != robot:
            w.flight.append((e.to, e.msg, k))
    port.local.clear()


def _observe(w: World, robot: str, before: int) -> None:
    soc = w.socs[robot]
    if soc.term < before:
        raise Violation(f"{robot}: term went from {before} to {soc.term}")
    if soc.role is Role.LEADER:
        t = soc.leader_term
        led = w.leaders.get(t, frozenset()) | {robot}
        w.leaders[t] = led
        if len(led) > 1:
            raise Violation(f"term {t} has two leaders: {sorted(led)}")


def steps(w: World, b: Budget) -> list[tuple]:
    out: list[tuple] = []
    seen: set = set()
    for dst, msg, mk in w.flight:
        if dst not in w.alive:
            continue
        k = (dst, mk)
        if k in seen:  # the same message twice in flight: one of them stands for both
            continue
        seen.add(k)
        out.append(("deliver", dst, k[1]))
        if w.dups < b.dups and not isinstance(msg, tuple):
            out.append(("dup", dst, k[1]))
    for r in sorted(w.alive):
        if w.socs[r].next_timer() is not None:
            out.append(("timer", r))
    if w.crashes < b.crashes and len(w.alive) > 1:
        out += [("crash", r) for r in sorted(w.alive)]
    if w.cuts < b.cuts:
        ids = sorted(w.socs)
        for size in range(1, len(ids) // 2 + 1):
            out += [("partition", side) for side in itertools.combinations(ids, size)]
    return out


def apply(w: World, step: tuple) -> World:
    kind = step[0]
    w = _copy(w, step[1] if kind in ("deliver", "dup", "timer") else None)
    if kind in ("deliver", "dup"):
        i = next(i for i, (d, _, k) in enumerate(w.flight) if d == step[1] and k == step[2])
        dst, msg, _ = w.flight[i]
        if kind == "deliver":
            del w.flight[i]
        else:
            w.dups += 1
        soc, before = w.socs[dst], w.socs[dst].term
        if isinstance(msg, tuple):
            soc.member_down(msg[1], w.now[dst])
        else:
            getattr(soc, _HANDLERS[msg.kind])(msg, w.now[dst]) if msg.kind in _HANDLERS else None
        _collect(w, dst)
        _observe(w, dst, before)
    elif kind == "timer":
        r = step[1]
        soc, before = w.socs[r], w.socs[r].term
        w.now[r] = max(w.now[r], soc.next_timer())
        soc.handle_timer(w.now[r])
        _collect(w, r)
        _observe(w, r, before)
    elif kind == "crash":
        r = step[1]
        w.crashes += 1
        w.alive.discard(r)
        w.flight = [f for f in w.flight if f[0] != r] + [(o, ("down", r), ("down", r)) for o in sorted(w.alive)]
    elif kind == "partition":
        side = set(step[1])
        w.cuts += 1
        for a in sorted(w.alive):
            soc, before = w.socs[a], w.socs[a].term
            for c in sorted(w.socs):
                if (a in side) != (c in side):
                    soc.member_down(c, w.now[a])
            _collect(w, a)
            _observe(w, a, before)
    return w


def _copy_soc(soc: Society) -> Society:
    """A copy of a society's state: its containers are copied, what they hold (ids, numbers, frozen messages,
    profiles and rosters) is shared; the port is a fresh one with the same counters."""
    new = copy.copy(soc)
    d = vars(new)
    for name, v in d.items():
        if type(v) in _CONTAINERS:
            d[name] = v.copy()
    port = copy.copy(soc.port)
    port.effects, port.local, port.stats = [], [], copy.copy(soc.port.stats)
    new.port = port
    return new


def _copy(w: World, only: str | None) -> World:
    """A copy of the world in which the societies a step may change (``only``, or all) are copies."""
    socs = {r: _copy_soc(s) if only is None or r == only else s for r, s in w.socs.items()}
    return World(socs, dict(w.now), set(w.alive), list(w.flight), dict(w.leaders), w.dups, w.crashes, w.cuts)


def _msg_key(msg: object) -> tuple:
    if isinstance(msg, tuple):
        return msg
    return (msg.kind, msg.sender, msg.term, getattr(msg, "to", None), getattr(msg, "roster", None),
            getattr(msg, "state", None))


def _rel(t: float | None, now: float) -> float | None:
    return None if t is None else round(t - now, 6)


def key(w: World) -> tuple:
    robots = []
    for r in sorted(w.socs):
        s, now = w.socs[r], w.now[r]
        robots.append((r in w.alive, s.role.value, s.term, s.leader, s.leader_term, tuple(sorted(s.voted.items())),
                       frozenset(s.votes), tuple(sorted(s.candidates)), frozenset(s.members), s._waited,
                       _rel(s.timer, now), _rel(s.vote_at, now), _rel(s.leader_heard, now),
                       _rel(s.votes_from, now) if s.votes_from > now else None, frozenset(s.acked),
                       s.roster.key if s.roster else None, tuple(sorted(s._deferred))))
    flight = tuple(sorted(((d, k) for d, _, k in w.flight), key=repr))
    return (tuple(robots), flight, tuple(sorted(w.leaders.items())), w.dups, w.crashes, w.cuts)


@dataclass
class Result:
    worlds: int = 0  #: worlds explored (after state hashing)
    steps: int = 0  #: steps applied
    violation: str | None = None
    trace: list[tuple] = field(default_factory=list)
    max_term: int = 0
    terms_led: set[int] = field(default_factory=set)


def _actor(step: tuple) -> str | None:
    """The one robot a step changes (None: a step that changes several, or a shared budget)."""
    return step[1] if step[0] in ("deliver", "timer") else None


def independent(a: tuple, b: tuple) -> bool:
    """Steps on two different robots commute: each changes only its robot and adds to what is in flight."""
    return _actor(a) is not None and _actor(b) is not None and _actor(a) != _actor(b)


def explore(n: int, budget: Budget, times: ElectionTimes = ElectionTimes(), max_worlds: int = 10**6,
            start: World | None = None) -> Result:
    """Every schedule of ``n`` robots' election (from ``start``, else from scratch) up to ``budget.depth``
    steps; stops at the first violation.

    Partial-order reduction by sleep sets: of two orders of steps on different robots, which lead to the same
    world, one is explored. A world is skipped if it was explored with at least as much depth left and a
    sleep set no larger (so what a sleep set skipped there is explored here)."""
    res = Result()
    done: dict[tuple, tuple[int, frozenset]] = {}
    first = start if start is not None else new_world(n, times)
    stack: list[tuple[World, int, list[tuple], frozenset]] = [(first, budget.depth, [], frozenset())]
    while stack and res.worlds < max_worlds:
        w, left, path, sleep = stack.pop()
        k = key(w)
        seen = done.get(k)
        if seen is not None and seen[0] >= left and seen[1] <= sleep:
            continue
        done[k] = (left, sleep)
        res.worlds += 1
        res.terms_led |= set(w.leaders)
        res.max_term = max(res.max_term, *(s.term for s in w.socs.values()))
        if left == 0:
            continue
        explored: list[tuple] = []
        for step in steps(w, budget):
            if step in sleep:
                continue
            res.steps += 1
            try:
                nxt = apply(w, step)
            except Violation as exc:
                res.violation, res.trace = str(exc), path + [step]
                return res
            child_sleep = frozenset(s for s in (*sleep, *explored) if independent(s, step))
            stack.append((nxt, left - 1, path + [step], child_sleep))
            explored.append(step)
    return res
