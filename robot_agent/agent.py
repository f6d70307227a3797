"""The robot process: drives one :class:`RobotCore` over Zenoh and one body through the world.

One loop owns all state. Zenoh callbacks only enqueue (see ``hwrom_net.transport``);
the loop decodes, feeds the core with ``time.monotonic()``, carries out the
core's effects, and steers the body with the controller on every sensing.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import random
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from hwrom_net.eventlog import EventLog
from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming, NetConfig, Transport
from schemas import (
    BodyRequest,
    CooperativeRobot,
    Message,
    Norms,
    RemoteInputError,
    Sensing,
    Task,
    VelocityCommand,
    decode,
    encode,
)
from schemas.codec import PROTOCOL_KINDS

from .control import Controller, Reason
from .core import Abort, ElectionTimes, Execute, Record, RobotCore, Send
from .core.node import Discovery
from .kinds import Seen, kind_of

log = logging.getLogger("hwrom.robot")

_STOP = Incoming("stop", "")
SIGHTING_FRESH_S = 1.5  #: a team-mate's sighting older than this sends us searching instead


@dataclass(frozen=True)
class AgentOptions:
    """Process options. ``fixed_pose`` runs the robot without a world (benchmarks, protocol tests):
    its body stays at that pose and every task it executes finishes at once."""

    log_dir: Path | None = None
    fixed_pose: tuple[float, float] | None = None
    body_retry_s: float = 0.5
    times: ElectionTimes = ElectionTimes()
    discovery: Discovery = Discovery()
    #: idle robots roam to seeded random points in this box (x0, y0, x1, y1), to find things
    wander: tuple[float, float, float, float] | None = None


class RobotAgent:
    def __init__(self, profile: CooperativeRobot, keys: Keys, norms: Norms, opts: AgentOptions) -> None:
        self.profile = profile
        self.me = profile.id
        self.keys = keys
        self.opts = opts
        self.core = RobotCore(profile, norms, opts.times, opts.discovery)
        self.controller = Controller(profile.capability.motion)
        self.events = EventLog(opts.log_dir, self.me)
        self.counters: Counter[str] = Counter()
        self.transport: Transport | None = None
        self.task: Task | None = None
        self.route: list[tuple[float, float]] = []  #: waypoints of the task being done, next first
        self.sensing: Sensing | None = None
        self.radio_ok = True
        self.cmd_seq = 0
        self._warned: Counter[str] = Counter()
        self._rng = random.Random(profile.id)
        self._roam_to: tuple[float, float] | None = None

    # --- set-up -----------------------------------------------------------------------
    def open(self, net: NetConfig) -> None:
        t = self.transport = Transport(net)
        k = self.keys
        # keys of what this robot publishes, built once (check_ident on every put showed in a profile)
        self._out_keys = {"bcast": k.bcast, "status": k.status}
        self._inbox_keys: dict[str, str] = {}
        t.subscribe(k.bcast, "proto", remote_only=True)  # our own broadcasts are handled in-process
        t.subscribe(k.inbox(self.me), "proto")
        t.subscribe(k.submit, "proto")
        t.subscribe(k.sense(self.me), "sense")
        t.subscribe(k.world_events, "world")
        t.queryable(k.org(self.me), "org")
        t.queryable(k.stats(self.me), "stats")
        t.watch_alive(k.alive_all, "alive")
        t.token(k.alive(self.me))

    def stop_soon(self) -> None:
        """Thread- and signal-safe: make the loop exit."""
        if self.transport is not None:
            self.transport.inbox.put_nowait(_STOP)

    # --- loop -------------------------------------------------------------------------
    def run(self, stop: threading.Event | None = None) -> int:
        assert self.transport is not None, "open() first"
        inbox = self.transport.inbox
        now = time.monotonic()
        self.events.write("started", profile=json.loads(self.profile.model_dump_json()))
        if self.opts.fixed_pose is not None:
            self.core.update_body(self.opts.fixed_pose, 1.0, True, now)
        self.core.start(now)
        self._apply(now)
        next_body_request = now
        while stop is None or not stop.is_set():
            now = time.monotonic()
            if self.opts.fixed_pose is None and self.sensing is None and now >= next_body_request:
                self._request_body()
                next_body_request = now + self.opts.body_retry_s
            deadline = self.core.next_timer()
            if self.opts.fixed_pose is None and self.sensing is None:
                deadline = min(deadline, next_body_request) if deadline is not None else next_body_request
            timeout = 0.2 if deadline is None else min(0.2, max(0.0, deadline - now))
            try:
                item = inbox.get(timeout=timeout)
            except queue.Empty:
                item = None
            now = time.monotonic()
            if item is _STOP:
                break
            if item is not None:
                self._handle(item, now)
                # drain what else is already queued before looking at timers
                while True:
                    try:
                        item = inbox.get_nowait()
                    except queue.Empty:
                        break
                    if item is _STOP:
                        return self._finish()
                    self._handle(item, time.monotonic())
            now = time.monotonic()
            t = self.core.next_timer()
            if t is not None and t <= now:
                self.core.handle_timer(now)
            self._apply(now)
        return self._finish()

    def _finish(self) -> int:
        self._command(0.0, 0.0)
        self.events.write("stopped", self.core.society.term, counters=dict(self.core.stats) | dict(self.counters))
        self.events.close()
        return 0

    # --- inputs -----------------------------------------------------------------------
    def _malformed(self, key: str, why: str) -> None:
        self.counters["malformed"] += 1
        self._warned[key] += 1
        if self._warned[key] <= 3 or self._warned[key] % 100 == 0:
            log.warning("%s: dropped malformed message on %s (%d so far): %s", self.me, key, self._warned[key], why)

    def _decode(self, item: Incoming, wrong: Callable[[Message], str | None]):
        """The item's message, or None after counting it malformed (bad bytes, or ``wrong`` says why)."""
        try:
            msg = decode(item.payload or b"")
        except RemoteInputError as exc:
            self._malformed(item.key, str(exc))
            return None
        why = wrong(msg)
        if why is not None:
            self._malformed(item.key, why)
            return None
        return msg

    def _handle(self, item: Incoming, now: float) -> None:
        if item.tag == "alive":
            robot = Keys.last_segment(item.key)
            if item.alive:
                self.core.member_up(robot, now)
            else:
                self.core.member_down(robot, now)
        elif item.tag == "proto":
            msg = self._decode(item, lambda m: None if m.kind in PROTOCOL_KINDS else
                               f"a {m.kind} message is not a protocol message")
            if msg is None:
                return
            if not self.radio_ok:
                self.counters["radio_lost_in"] += 1
                return
            self.core.receive(msg, now)
        elif item.tag == "sense":
            msg = self._decode(item, lambda m: None if isinstance(m, Sensing) and m.robot == self.me else
                               "not sensing for this robot")
            if msg is not None:
                self._on_sensing(msg, now)
        elif item.tag == "world":
            ev = self._decode(item, lambda m: None if m.kind == "world_event" else
                              f"a {m.kind} message is not a world event")
            if ev is not None:
                self._on_world_event(ev.name, ev.subject, now)
        elif item.tag in ("org", "stats"):
            self._answer(item)
        self._apply(now)

    def _answer(self, item: Incoming) -> None:
        assert self.transport is not None
        if item.tag == "org":
            key = self.keys.org(self.me)
            for node in self.core.org_nodes():
                self.transport.reply(item.query, key, encode_json(node.model_dump(mode="json")))
            self.transport.finish(item.query)
            return
        else:
            key = self.keys.stats(self.me)
            data = encode_json({"robot": self.me, "leader": self.core.society.leader, "term": self.core.society.term,
                                "counters": dict(self.core.stats) | dict(self.counters), **self.core.income()})
        self.transport.reply(item.query, key, data)
        self.transport.finish(item.query)

    def _on_sensing(self, s: Sensing, now: float) -> None:
        first = self.sensing is None
        self.sensing = s
        self.radio_ok = s.radio_ok
        if first:
            self.events.write("body", x=s.x, y=s.y)
        self.core.update_body((s.x, s.y), s.battery, s.actuator_ok, now)
        for tg in s.targets:
            self.core.target_seen(tg.id, tg.kind, tg.x, tg.y, tg.vx, tg.vy, now)
        self._apply(now)
        if self.task is not None and kind_of(self.task).tracks_target:
            self._track(s, now)
            self._apply(now)
            return
        if self.task is None or not self.route:
            self._roam(s)
            return
        cmd = self.controller.command(s, self.route[0])
        if cmd.arrived:
            self.route.pop(0)
            if not self.route:
                task, self.task = self.task, None
                self._command(0.0, 0.0)
                self.core.execution_finished(task.id, True, now, result={"x": s.x, "y": s.y})
                self._apply(now)
                return
            cmd = self.controller.command(s, self.route[0])
        self._command(cmd.vx, cmd.vy)

    def _roam(self, s: Sensing) -> None:
        """Idle: wander between seeded random points of the roaming box, or stand still."""
        box = self.opts.wander
        if box is None:
            return
        if self._roam_to is None:
            self._roam_to = (self._rng.uniform(box[0], box[2]), self._rng.uniform(box[1], box[3]))
        cmd = self.controller.command(s, self._roam_to)
        if cmd.arrived or cmd.reason is Reason.BLOCKED:
            self._roam_to = None
        self._command(cmd.vx, cmd.vy)

    def _track(self, s: Sensing, now: float) -> None:
        """Steer by the task's kind around its target: seen ourselves, else as others saw it lately;
        a moving target not seen for a while is searched for around where it was last seen."""
        assert self.task is not None
        kind = kind_of(self.task)
        target = kind.target(self.task)
        seen = next((tg for tg in s.targets if tg.id == target), None)
        heard = self.core.sightings.get(target) if target is not None else None
        if seen is not None:
            where = Seen(seen.x, seen.y, seen.vx, seen.vy)
        elif heard is not None and (not kind.target_moves or now - heard[4] <= SIGHTING_FRESH_S):
            where = Seen(*heard[:4])
        elif not kind.target_moves:  # never seen yet: it is where the task says
            where = Seen(float(self.task.params["x"]), float(self.task.params["y"]))
        else:
            last = (heard[0], heard[1]) if heard is not None else (float(self.task.params["x"]),
                                                                      float(self.task.params["y"]))
            self._search(s, last)
            return
        self._roam_to = None
        steer = kind.steer(self.task, s, where, self.profile)
        if steer.done:
            task, self.task = self.task, None
            self._command(0.0, 0.0)
            self.core.execution_finished(task.id, True, now, result={"target": target or "", "x": where.x,
                                                                     "y": where.y})
            return
        if steer.velocity is not None and not steer.avoid:
            vx, vy = steer.velocity
            k = min(1.0, self.profile.capability.motion.max_speed / max(math.hypot(vx, vy), 1e-12))
            self._command(vx * k, vy * k)
            return
        if steer.velocity is not None:
            cmd = self.controller.follow(s, steer.velocity)
        else:
            assert steer.goal is not None, f"kind {kind.name} steered with neither a goal nor a velocity"
            cmd = self.controller.command(s, steer.goal)
        self._command(cmd.vx, cmd.vy)

    def _search(self, s: Sensing, around: tuple[float, float]) -> None:
        """Nobody sees the target: visit seeded random points near where it was last seen."""
        r = self.profile.capability.sensing_range
        if self._roam_to is None or math.dist(self._roam_to, around) > 1.5 * r:
            ang = self._rng.uniform(0, 2 * math.pi)
            self._roam_to = (around[0] + 0.7 * r * math.cos(ang), around[1] + 0.7 * r * math.sin(ang))
        cmd = self.controller.command(s, self._roam_to)
        if cmd.arrived or cmd.reason is Reason.BLOCKED:
            self._roam_to = None
        self._command(cmd.vx, cmd.vy)

    def _on_world_event(self, name: str, subject: str, now: float) -> None:
        self.core.world_event(name, subject, now)
        if name == "capture" and self.task is not None and self.task.params.get("target") == subject:
            task, self.task = self.task, None
            self._command(0.0, 0.0)
            self.core.execution_finished(task.id, True, now, result={"captured": subject})
        self._apply(now)

    def _request_body(self) -> None:
        assert self.transport is not None
        c = self.profile.capability
        req = BodyRequest(robot=self.me, motion=c.motion, sensing_range=c.sensing_range,
                          radio_range=c.radio_range, battery=self.profile.resource.battery)
        self.transport.put(self.keys.body(self.me), encode(req))

    def _command(self, vx: float, vy: float) -> None:
        if self.transport is None or self.opts.fixed_pose is not None:
            return
        self.cmd_seq += 1
        msg = VelocityCommand(robot=self.me, seq=self.cmd_seq, vx=vx, vy=vy)
        self.transport.publisher(self.keys.cmd(self.me), drop_when_congested=True).put(encode(msg))

    # --- effects ----------------------------------------------------------------------
    def _apply(self, now: float) -> None:
        assert self.transport is not None
        while effects := self.core.drain():
            for eff in effects:
                self._carry_out(eff, now)

    def _carry_out(self, eff: Send | Execute | Abort | Record, now: float) -> None:
        if isinstance(eff, Send):
            if not self.radio_ok:
                self.counters["radio_lost_out"] += 1
                return
            key = self._out_keys.get(eff.channel)
            if key is None:
                to = eff.to or ""
                key = self._inbox_keys.get(to)
                if key is None:
                    if len(self._inbox_keys) >= 1024:  # clients come and go: keep the cache bounded
                        self._inbox_keys.clear()
                    key = self._inbox_keys[to] = self.keys.inbox(to)
            msg = eff.msg
            if msg.kind != "cfp" and msg.kind != "award":
                self.transport.put(key, encode(msg))
                return
            # A call and an award are stamped on the wall clock around their put, so a round
            # can be timed from the call leaving to the award published (``hwrom bench auction``);
            # the core's own ``auction_closed`` is recorded before the award goes out.
            sent_at = time.perf_counter()
            self.transport.put(key, encode(msg))
            out_at = time.perf_counter()
            items = [t.id for t in msg.items] if msg.kind == "cfp" else [msg.task.id]
            self.events.write("published", msg.term, msg=msg.kind, auction=msg.auction_id, items=items,
                              to=eff.to, sent_at=sent_at, out_at=out_at)
        elif isinstance(eff, Execute):
            self._execute(eff.task, now)
        elif isinstance(eff, Abort):
            if self.task is not None and self.task.id == eff.task_id:
                self.task, self.route = None, []
                self._command(0.0, 0.0)
        elif isinstance(eff, Record):
            if eff.name == "auction_closed":  # the end of a round whose award stays in this process
                self.events.write(eff.name, eff.term, **eff.data, closed_at=time.perf_counter())
            else:
                self.events.write(eff.name, eff.term, **eff.data)

    def _execute(self, task: Task, now: float) -> None:
        if self.opts.fixed_pose is not None:  # no body: the work is done as soon as it starts
            self.core.execution_finished(task.id, True, now, result={})
            return
        self.task = task
        self.route = list(kind_of(task).waypoints(task))
        self.controller.reset()
        if not self.route:
            self.task = None
            self.core.execution_finished(task.id, False, now, reason=f"kind {task.kind} has no route to drive")


def encode_json(obj: object) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def run_robot(profile: CooperativeRobot, net: NetConfig, keys: Keys, norms: Norms = Norms(),
              opts: AgentOptions = AgentOptions(), stop: threading.Event | None = None,
              install_signals: bool = False) -> int:
    """Run one robot until stopped (SIGTERM/SIGINT when ``install_signals``, or ``stop``).

    The Zenoh session is closed on every exit path.
    """
    agent = RobotAgent(profile, keys, norms, opts)
    if install_signals:
        from hwrom_net.transport import install_stop_handlers

        # a signal handler only sets an Event: putting into a queue.Queue from one can deadlock
        stop = stop or threading.Event()
        install_stop_handlers(stop.set)
    try:
        agent.open(net)
        return agent.run(stop)
    finally:
        if agent.transport is not None:
            agent.transport.close()
        agent.events.close()
