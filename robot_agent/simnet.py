"""An in-process simulated network with a manual clock, running the same sans-IO core.

Seeded faults: each delivery may be dropped, duplicated or delayed (delays are
drawn per delivery, so messages also arrive reordered); robots may crash and
the network may be partitioned. Bodies are simulated kinematically: a robot
doing a task with a goal arrives after its travel time. Fast enough for
hundreds of robots and thousands of seeded schedules in tests.
"""

from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import dataclass, field
from typing import Callable

from schemas import CooperativeRobot, Interface, Norms, Task, TaskSubmit, WebPolicy, decode, encode

from .core import Abort, Effect, ElectionTimes, Execute, Quorum, Record, RobotCore, Send
from .core.plugins import KindRefused
from .cost import route_time
from .kinds import DEFAULT_KINDS, KindRegistry

#: timers in a row a robot may leave already due (an unarmed deadline asks for one at once) before the
#: simulation calls it a storm: a deadline that handle_timer does not clear spins a real process
MAX_TIMER_STORM = 1000


@dataclass
class Faults:
    """Per-delivery probabilities and the delay range (s)."""

    drop: float = 0.0
    duplicate: float = 0.0
    delay: tuple[float, float] = (0.0003, 0.0015)
    detect_s: float = 0.005  #: liveliness DELETE seen this long after a crash


@dataclass
class SimRobot:
    core: RobotCore
    pose: tuple[float, float]
    alive: bool = True
    armed: float | None = None
    executing: dict[str, int] = field(default_factory=dict)  #: task id -> execution token
    battery: float = 1.0
    actuator_ok: bool = True
    storm: int = 0  #: timers in a row after which the next was already due


@dataclass
class LogEntry:
    t: float
    robot: str
    name: str
    term: int
    data: dict


def make_profile(robot_id: str, society: str = "sim", **capability) -> CooperativeRobot:
    from schemas import Capability

    return CooperativeRobot(
        id=robot_id,
        capability=Capability(**capability) if capability else Capability(),
        interface=Interface(key_prefix=f"hwrom/{society}/inbox/{robot_id}"),
    )


class SimNet:
    """Drive many :class:`RobotCore` instances over a fake, seeded, hostile network."""

    def __init__(self, seed: int = 0, faults: Faults | None = None, codec: bool = True,
                 norms: Norms = Norms(), times: ElectionTimes = ElectionTimes(),
                 voters: int | tuple[str, ...] = 5, web: WebPolicy = WebPolicy()) -> None:
        """``web``: every robot's horizontal-web policy. ``voters``: the society's first roster is the first ``voters`` robots added before the network
        first runs (as a launcher passes the scenario's first ids), or these ids; 0: no roster, the first
        leader makes one."""
        self.rng = random.Random(seed)
        self.voters = voters if isinstance(voters, int) else max(5, len(voters))
        self.roster: tuple[str, ...] | None = (None if voters else ()) if isinstance(voters, int) else voters
        self.faults = faults or Faults()
        self.codec = codec
        self.norms = norms
        self.times = times
        self.web = web
        self.now = 0.0
        self.robots: dict[str, SimRobot] = {}
        self._lives: dict[str, int] = {}  #: how many times each robot id was added (its lives)
        #: robot -> when its peers see the token of its last crashed life go (s, simulated clock)
        self._gone_at: dict[str, float] = {}
        self.clients: dict[str, list] = {}
        self.status: list = []  #: every TaskStatus published, in delivery order
        self._followed: dict[str, tuple[str, int]] = {}  #: task -> its state and term as a client follows it
        self.log: list[LogEntry] = []
        self.sent = 0
        self.delivered = 0
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._exec_tokens = itertools.count(1)
        self._partition: dict[str, int] | None = None
        #: how long (s of the robot's own time) one call into a robot's core took, given the effects it
        #: produced: its messages leave, and its next input is handled, that much later (a blocking
        #: import, a slow disk). None: calls take no time.
        self.call_time: Callable[[str, list[Effect]], float] | None = None
        self._busy_until: dict[str, float] = {}
        self._paused: dict[str, list[Callable[[], None]]] = {}  #: frozen robots and what waits for them
        self._paused_at: dict[str, float] = {}

    # --- scheduling ---------------------------------------------------------------
    def at(self, t: float, fn: Callable[[], None]) -> None:
        heapq.heappush(self._queue, (t, next(self._seq), fn))

    def _fix_roster(self) -> None:
        """The first run: the robots added so far are the deployment; its first ``voters`` are the roster."""
        if self.roster is not None:
            return
        self.roster = tuple(list(self.robots)[:self.voters])
        for r in self.robots.values():
            r.core.society.set_roster(self.roster, max(self.voters, len(self.roster)), self.now)

    def run_until(self, done: Callable[[], bool], max_time: float) -> bool:
        """Process events in time order until ``done()`` or the clock passes ``max_time`` (s)."""
        self._fix_roster()
        while self._queue:
            if done():
                return True
            t, _, fn = self._queue[0]
            if t > max_time:
                break
            heapq.heappop(self._queue)
            self.now = max(self.now, t)
            fn()
        if done():
            return True
        self.now = max(self.now, max_time)
        return False

    def run_for(self, seconds: float) -> None:
        end = self.now + seconds
        self.run_until(lambda: False, end)
        self.now = end

    # --- robots -----------------------------------------------------------------------
    def add_robot(self, robot_id: str, pose: tuple[float, float] = (0.0, 0.0), *,
                  profile: CooperativeRobot | None = None, norms: Norms | None = None,
                  kinds: KindRegistry = DEFAULT_KINDS) -> SimRobot:
        profile = profile or make_profile(robot_id)
        # a robot added again (a restart) is a new life, as a new process is: its message ids say so
        self._lives[robot_id] = life = self._lives.get(robot_id, 0) + 1
        quorum = Quorum(voters=self.roster, max_voters=self.voters) if self.roster else Quorum()
        core = RobotCore(profile, norms or self.norms, self.times, kinds=kinds,
                         incarnation="" if life == 1 else f"life{life}", quorum=quorum, web=self.web)
        r = SimRobot(core, pose)
        self.robots[robot_id] = r
        r.core.update_body(pose, 1.0, True, self.now)
        # a new life's token is seen after the old life's went, never before: a process restarted within the
        # detection time (its old token not yet seen gone) was otherwise seen up, then gone for ever
        after = max(0.0, self._gone_at.get(robot_id, self.now) - self.now)
        for other_id, other in self.robots.items():
            if other_id != robot_id and other.alive:
                self._membership(other_id, robot_id, True, after)
                self._membership(robot_id, other_id, True)
        r.core.start(self.now)
        self._after(robot_id)
        return r

    def body(self, robot_id: str, battery: float, actuator_ok: bool) -> None:
        """The robot's body reports a changed battery level or actuator (it keeps it until told again)."""
        r = self.robots[robot_id]
        r.battery, r.actuator_ok = battery, actuator_ok
        if r.alive:
            r.core.update_body(r.pose, battery, actuator_ok, self.now)
            self._after(robot_id)

    def crash(self, robot_id: str) -> None:
        r = self.robots[robot_id]
        r.alive = False
        r.executing.clear()
        self.log.append(LogEntry(self.now, robot_id, "crashed", r.core.society.term, {}))
        self._gone_at[robot_id] = self.now + self.faults.detect_s
        for other_id, other in self.robots.items():
            if other.alive:
                self._membership(other_id, robot_id, False, self.faults.detect_s)

    def _reachable(self, a: str, b: str) -> bool:
        p = self._partition
        return p is None or p.get(a, -1) == p.get(b, -2) or a not in self.robots or b not in self.robots

    def partition(self, *groups: set[str]) -> None:
        """Cut the network into ``groups``; liveliness follows (each side sees the other leave)."""
        self._partition = {r: i for i, g in enumerate(groups) for r in g}
        for a in self.robots:
            for b in self.robots:
                if a != b and self.robots[a].alive and self.robots[b].alive and not self._reachable(a, b):
                    self._membership(a, b, False, self.faults.detect_s)

    def heal(self) -> None:
        cut = [(a, b) for a in self.robots for b in self.robots if a != b and not self._reachable(a, b)]
        self._partition = None
        for a, b in cut:
            if self.robots[a].alive and self.robots[b].alive:
                self._membership(a, b, True, self.faults.detect_s)

    def pause(self, robot_id: str) -> None:
        """Freeze a robot (SIGSTOP): it handles and sends nothing, but its liveliness stays up (the lease
        has not run out); what arrives waits for :meth:`resume`."""
        self._paused.setdefault(robot_id, [])
        self._paused_at.setdefault(robot_id, self.now)
        self.log.append(LogEntry(self.now, robot_id, "paused", self.robots[robot_id].core.society.term, {}))

    def resume(self, robot_id: str) -> None:
        """Thaw a paused robot: it handles everything that waited, in order, at the current time."""
        waiting = self._paused.pop(robot_id, [])
        self.log.append(LogEntry(self.now, robot_id, "resumed", self.robots[robot_id].core.society.term, {}))
        r = self.robots[robot_id]
        r.core.resumed(self.now - self._paused_at.pop(robot_id, self.now), self.now)  # as the agent's loop sees it
        for fn in waiting:
            self.at(self.now, fn)
        r.armed = None
        self._after(robot_id)

    def _later_if_busy(self, robot_id: str, fn: Callable[[], None]) -> bool:
        """A robot still inside a slow call handles this input when the call ends, a paused one when it is
        resumed; True if deferred."""
        if robot_id in self._paused:
            self._paused[robot_id].append(fn)
            return True
        until = self._busy_until.get(robot_id, 0.0)
        if until > self.now:
            self.at(until, fn)
            return True
        return False

    def _membership(self, at: str, about: str, up: bool, delay: float = 0.0) -> None:
        def fire() -> None:
            r = self.robots[at]
            if not r.alive or self._later_if_busy(at, fire):
                return
            (r.core.member_up if up else r.core.member_down)(about, self.now)
            self._after(at)
        self.at(self.now + delay, fire)

    # --- clients ----------------------------------------------------------------------
    def submit(self, task: Task, client: str = "client", retry_s: float = 0.5, refresh_s: float = 2.0,
               tries: int = 1000) -> None:
        """Submit ``task`` as ``hwrom``'s client does: every ``retry_s`` until accepted, then every
        ``refresh_s`` until it is done or failed (idempotent; a new leader learns it this way)."""
        inbox = self.clients.setdefault(client, [])
        n = itertools.count()

        def attempt() -> None:
            if self.task_state(task.id) in ("done", "failed") or any(
                    m.kind == "rejected" and m.task_id == task.id for m in inbox):
                return
            i = next(n)
            msg = TaskSubmit(msg_id=f"{client}:{next(self._seq)}", sender=client, task=task)
            for rid, r in self.robots.items():
                if r.alive:
                    self._deliver(client, rid, msg)
            accepted = any(m.kind == "accepted" and m.task_id == task.id for m in inbox)
            if i < tries:
                self.at(self.now + (refresh_s if accepted else retry_s), attempt)
        self.at(self.now, attempt)

    def inject(self, msg, to: str | None = None, sender: str = "mallory") -> None:
        """Deliver ``msg`` as a hostile client would put it: to one robot's inbox, or to every robot."""
        for rid, r in self.robots.items():
            if r.alive and (to is None or rid == to):
                self._deliver(sender, rid, msg)

    def sight(self, robot_id: str, target: str, x: float, y: float, delay: float = 0.0) -> None:
        """``robot_id``'s sensing sees evader ``target`` at (x, y) after ``delay`` seconds."""
        def fire() -> None:
            r = self.robots[robot_id]
            if r.alive:
                r.core.target_seen(target, "evader", x, y, 0.0, 0.0, self.now)
                self._after(robot_id)
        self.at(self.now + delay, fire)

    def task_state(self, task_id: str) -> str | None:
        """The state published for ``task_id`` as a client follows it: a final state sticks, and a manager of
        an older term of the goal's team (a deposed leader, resumed) is not believed."""
        return self._followed.get(task_id, (None, 0))[0]

    def _follow(self, s) -> None:
        task_id = getattr(s, "task_id", None)
        state, term = self._followed.get(task_id, (None, 0))
        if task_id is not None and state not in ("done", "failed") and s.term >= term:
            self._followed[task_id] = (s.state, s.term)

    def leader_overlaps(self) -> list[tuple[int, str, str]]:
        """(term, a, b) for every two robots that led the same term while both were alive.

        A robot leads from its ``elected`` event until it crashes or steps down. (Robots
        that never heard of a term, because everyone who knew it died, may reuse its
        number once its leader is gone; that is not an overlap.)
        """
        spans: dict[int, list[tuple[float, float, str]]] = {}
        for i, e in enumerate(self.log):
            if e.name == "elected" and e.data.get("leader") == e.robot:
                end = next((x.t for x in self.log[i + 1:] if x.robot == e.robot and
                            x.name in ("crashed", "stepped_down")), float("inf"))
                spans.setdefault(e.term, []).append((e.t, end, e.robot))
        out = []
        for term, ss in spans.items():
            for (a0, a1, ra), (b0, b1, rb) in itertools.combinations(ss, 2):
                if ra != rb and a0 < b1 and b0 < a1:
                    out.append((term, ra, rb))
        return out

    def leaders(self) -> list[str]:
        return sorted(rid for rid, r in self.robots.items() if r.alive and r.core.is_leader)

    # --- effects ------------------------------------------------------------------------
    def _after(self, robot_id: str) -> None:
        """Carry out what the robot's core asked for, then re-arm its timer."""
        r = self.robots[robot_id]
        effects = r.core.drain()
        took = self.call_time(robot_id, effects) if self.call_time is not None else 0.0
        if took > 0:
            self._busy_until[robot_id] = max(self._busy_until.get(robot_id, 0.0), self.now + took)
        for eff in effects:
            if isinstance(eff, Send):
                if took > 0:  # the message leaves when the slow call returns
                    self.at(self.now + took, lambda eff=eff: self._send(robot_id, eff))
                else:
                    self._send(robot_id, eff)
            elif isinstance(eff, Execute):
                self._execute(robot_id, eff.task)
            elif isinstance(eff, Abort):
                r.executing.pop(eff.task_id, None)
            elif isinstance(eff, Record):
                self.log.append(LogEntry(self.now, robot_id, eff.name, eff.term, eff.data))
        t = r.core.next_timer()
        if t is not None:
            t = max(t, self.now, self._busy_until.get(robot_id, 0.0))  # -inf: at once, with a fresh now
        if t is not None and (r.armed is None or t < r.armed):
            r.armed = t
            self.at(t, lambda: self._fire_timer(robot_id, t))

    def _fire_timer(self, robot_id: str, t: float) -> None:
        r = self.robots[robot_id]
        if not r.alive or r.armed != t or robot_id in self._paused:
            return
        r.armed = None
        r.core.handle_timer(self.now)
        due = r.core.next_timer()
        # a deadline the timer did not move is due again at once: a real process would spin on it
        r.storm = r.storm + 1 if due is not None and due <= self.now else 0
        if r.storm > MAX_TIMER_STORM:
            raise RuntimeError(f"{robot_id}: handle_timer left its next timer due at {self.now} "
                               f"{MAX_TIMER_STORM} times in a row (a deadline nobody clears)")
        self._after(robot_id)

    def _send(self, sender: str, eff: Send) -> None:
        self.sent += 1
        if eff.channel == "status":
            self.status.append(eff.msg)
            self._follow(eff.msg)
            return
        if eff.channel == "inbox":
            assert eff.to is not None
            self._deliver(sender, eff.to, eff.msg)
            return
        for rid, r in self.robots.items():
            if rid != sender and r.alive:
                self._deliver(sender, rid, eff.msg)

    def _deliver(self, sender: str, to: str, msg) -> None:
        f = self.faults
        if not self._reachable(sender, to) or self.rng.random() < f.drop:
            return
        copies = 2 if self.rng.random() < f.duplicate else 1
        payload = encode(msg) if self.codec else None
        for _ in range(copies):
            delay = self.rng.uniform(*f.delay)

            def arrive(payload=payload, msg=msg) -> None:
                m = decode(payload) if payload is not None else msg
                if to in self.clients:
                    self.clients[to].append(m)
                    return
                r = self.robots.get(to)
                if r is None or not r.alive or not self._reachable(sender, to):
                    return
                if self._later_if_busy(to, lambda: arrive(payload, msg)):
                    return
                self.delivered += 1
                r.core.receive(m, self.now)
                self._after(to)
            self.at(self.now + delay, arrive)

    def _execute(self, robot_id: str, task: Task) -> None:
        r = self.robots[robot_id]
        token = next(self._exec_tokens)
        r.executing[task.id] = token
        try:
            route = r.core.kinds.route(task) or [r.pose]
        except KindRefused as exc:
            why = str(exc)
            self.at(self.now, lambda: self._finish_failed(robot_id, task.id, why))
            return
        duration = route_time(r.pose, route, r.core.profile.capability.motion) + 0.01

        def finish() -> None:
            if not r.alive or r.executing.get(task.id) != token:
                return
            del r.executing[task.id]
            r.pose = route[-1]
            r.core.update_body(r.pose, r.battery, r.actuator_ok, self.now)
            r.core.execution_finished(task.id, True, self.now, result={"x": r.pose[0], "y": r.pose[1]})
            self._after(robot_id)
        self.at(self.now + duration, finish)

    def _finish_failed(self, robot_id: str, task_id: str, reason: str) -> None:
        r = self.robots[robot_id]
        if r.alive:
            r.core.execution_finished(task_id, False, self.now, reason=reason)
            self._after(robot_id)
