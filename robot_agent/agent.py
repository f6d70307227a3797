"""The robot process: drives one :class:`RobotCore` over Zenoh and one body through the world.

One loop owns all state. Zenoh callbacks only enqueue (see ``hwrom_net.transport``);
the loop decodes, feeds the core with ``time.monotonic()``, carries out the
core's effects, and steers the body with the controller on every sensing.
"""

from __future__ import annotations

import json
import logging
import math
import os
import queue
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
    WebPolicy,
    decode,
    encode,
)
from schemas.codec import PROTOCOL_KINDS

from .body import BodyExecutor, Finished
from .core import Abort, ElectionTimes, Execute, Quorum, Record, RobotCore, Send
from .core import clientops
from .kinds.base import Discovery

log = logging.getLogger("hwrom.robot")

_STOP = Incoming("stop", "")
#: s the loop's wait may overrun its timeout before the process counts as stopped (SIGSTOP, a starved CPU):
#: the core's clock then leaves the overrun out (RobotCore.resumed)
STALL_S = 0.5
#: s after a detected stop in which a member's token going is held back: a session that expired while its
#: process was stopped sees every token go and come back within milliseconds on resume (ZENOH_NOTES: 4 to
#: 8 ms); only a token still gone after this is a member down. Before, a resumed leader saw its whole society
#: go, re-awarded every goal to itself, and held it beside the real holders until it heard the new leader
RESUME_SETTLE_S = 0.5
#: s at most that the settling after a stop lasts: as long as the stop, at least RESUME_SETTLE_S (a session
#: that expired during a long stop reconnects later, and on a starved CPU later still)
RESUME_SETTLE_MAX_S = 2.0


@dataclass(frozen=True)
class AgentOptions:
    """Process options. ``fixed_pose`` runs the robot without a world (benchmarks, protocol tests):
    its body stays at that pose and every task it executes finishes at once."""

    log_dir: Path | None = None
    fixed_pose: tuple[float, float] | None = None
    body_retry_s: float = 0.5
    times: ElectionTimes = ElectionTimes()
    quorum: Quorum = Quorum()  #: the society's first roster and its bound
    discovery: Discovery = Discovery()
    #: idle robots roam to seeded random points in this box (x0, y0, x1, y1), to find things
    wander: tuple[float, float, float, float] | None = None
    web: WebPolicy = WebPolicy()  #: the horizontal web's switch and norms (robot_agent/core/web.py)


def new_incarnation() -> str:
    """This process's life, for its message ids: 6 random hex digits (a restart with the same id draws
    new ones; two lives collide with a chance of 1 in 16.7 million)."""
    return os.urandom(3).hex()


class RobotAgent:
    def __init__(self, profile: CooperativeRobot, keys: Keys, norms: Norms, opts: AgentOptions) -> None:
        self.profile = profile
        self.me = profile.id
        self.keys = keys
        self.opts = opts
        self.core = RobotCore(profile, norms, opts.times, opts.discovery, incarnation=new_incarnation(),
                              quorum=opts.quorum, web=opts.web)
        self.body = BodyExecutor(profile, wander=opts.wander)
        self.events = EventLog(opts.log_dir, self.me)
        self.counters: Counter[str] = Counter()
        self.transport: Transport | None = None
        self.sensing: Sensing | None = None
        self.radio_ok = True
        #: robot -> its radio group under a partition, from the world's fault events (absent: group 0); a
        #: message from a robot (or a client: group 0) of another group than ours is not heard
        self.radio_groups: dict[str, int] = {}
        self.cmd_seq = 0
        self._warned: Counter[str] = Counter()
        self._held_downs: dict[str, float] = {}  #: tokens gone within RESUME_SETTLE_S of a stop, and when
        self._settle_until = -math.inf

    # --- set-up -----------------------------------------------------------------------
    def open(self, net: NetConfig) -> None:
        t = self.transport = Transport(net, counters=self.counters)  # a secured robot counts refusals there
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
            if self._held_downs:
                deadline = min(deadline, self._settle_until) if deadline is not None else self._settle_until
            if self.opts.fixed_pose is None and self.sensing is None:
                deadline = min(deadline, next_body_request) if deadline is not None else next_body_request
            timeout = 0.2 if deadline is None else min(0.2, max(0.0, deadline - now))
            waited_from = time.monotonic()
            try:
                item = inbox.get(timeout=timeout)
            except queue.Empty:
                item = None
            now = time.monotonic()
            if now - waited_from - timeout > STALL_S:  # we did not run: nobody else was silent meanwhile
                self._stalled(now - waited_from - timeout, now)
                waited_from, timeout = now, 0.0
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
            if now - waited_from - timeout > STALL_S:
                # stopped while handling (SIGSTOP comes at any instruction), or the CPU starved us: before its
                # timers fire, the core leaves that time out too (else it suspected every leader it had not
                # heard while stopped: a team leader SIGSTOPped in the fault tests, now and then)
                self._stalled(now - waited_from - timeout, now)
            self._settled(now)
            t = self.core.next_timer()
            if t is not None and t <= now:
                self.core.handle_timer(now)
            self._apply(now)
        return self._finish()

    def _stalled(self, stopped_s: float, now: float) -> None:
        self.core.resumed(stopped_s, now)
        self._settle_until = now + min(max(RESUME_SETTLE_S, stopped_s), RESUME_SETTLE_MAX_S)

    def _settled(self, now: float) -> None:
        """Past the settling after a stop: a token still gone is a member down."""
        if self._held_downs and now >= self._settle_until:
            for robot in list(self._held_downs):
                del self._held_downs[robot]
                self.core.member_down(robot, now)
            self._apply(now)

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
        """One input, guarded as the world server guards its handler: an exception the core or a
        plug-in lets out is logged with the input that caused it, counted, and the robot goes on."""
        try:
            self._handle_item(item, now)
        except Exception:
            self.counters["core_error"] += 1
            self._warned["core_error"] += 1
            n = self._warned["core_error"]
            if n <= 3 or n % 100 == 0:
                log.exception("%s: error #%d handling %s on %s: %r", self.me, n, item.tag, item.key,
                              (item.payload or b"")[:500])
            self.events.write("core_error", self.core.society.term, tag=item.tag, key=item.key)

    def _handle_item(self, item: Incoming, now: float) -> None:
        if item.tag == "alive":
            robot = Keys.last_segment(item.key)
            if item.alive:
                if self._held_downs.pop(robot, None) is not None:
                    self.counters["member_down_settled"] += 1  # it came back as our session did: never gone
                    return
                self.core.member_up(robot, now)
            elif now < self._settle_until:
                self._held_downs[robot] = now
                # the tokens of an expired session go in one burst: each gets its own settling to come back
                self._settle_until = max(self._settle_until, now + RESUME_SETTLE_S)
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
            if self.radio_groups and self.radio_groups.get(msg.sender, 0) != self.radio_groups.get(self.me, 0):
                self.counters["partition_lost_in"] += 1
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
                if ev.name == "fault" and ev.detail.get("fault") == "partition":
                    self._partitioned(ev.subject, ev.detail.get("group", 0))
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
            data = encode_json({"robot": self.me, "pid": os.getpid(), "leader": self.core.society.leader,
                                "term": self.core.society.term,
                                "counters": dict(self.core.stats) | dict(self.body.stats) | dict(self.counters),
                                **self.core.income(), **self._tasks()})
        self.transport.reply(item.query, key, data)
        self.transport.finish(item.query)

    def _tasks(self) -> dict:
        """The society's tasks, in the society leader's stats only (``hwrom task list``)."""
        if not self.core.is_leader:
            return {}
        return {"tasks": clientops.task_rows(self.core.managers.get("society"))}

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
        step = self.body.step(s, self.core.sightings, now)
        if step.velocity is not None:
            self._command(*step.velocity)
        if step.finished is not None:
            self._finished(step.finished, now)

    def _finished(self, f: Finished, now: float) -> None:
        self.core.execution_finished(f.task_id, f.ok, now, reason=f.reason, result=f.result)
        self._apply(now)

    def _partitioned(self, robot: str, group: float | str) -> None:
        """The world put ``robot``'s radio in ``group`` (0: healed)."""
        g = int(group) if isinstance(group, float) and group.is_integer() and group >= 0 else 0
        if self.radio_groups.get(robot, 0) == g:
            return  # (the world says it again to each robot that starts)
        if g:
            self.radio_groups[robot] = g
        else:
            self.radio_groups.pop(robot, None)
        self.events.write("partitioned", robot=robot, group=g)

    def _on_world_event(self, name: str, subject: str, now: float) -> None:
        self.core.world_event(name, subject, now)
        f = self.body.target_gone(subject) if name == "capture" else None
        if f is not None:
            self._command(0.0, 0.0)
            self._finished(f, now)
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
        """Carry out the core's effects: messages and body orders first, then the event records, so no
        disk write stands between a close and its award leaving."""
        assert self.transport is not None
        while effects := self.core.drain():
            for eff in effects:
                if not isinstance(eff, Record):
                    self._carry_out(eff, now)
            for eff in effects:
                if isinstance(eff, Record):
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
            if self.body.abort(eff.task_id):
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
        f = self.body.execute(task)
        if f is not None:
            self.core.execution_finished(f.task_id, f.ok, now, reason=f.reason, result=f.result)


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
