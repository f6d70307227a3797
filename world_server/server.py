"""The world process driver: Zenoh in, fixed-step physics, Zenoh out.

One loop owns the :class:`~world_server.physics.World`. Zenoh callbacks only
enqueue (see :mod:`hwrom_net.transport`); each step the loop drains the inbox,
steps the physics once, then publishes what is due. It never waits on I/O in
the middle of a step. Every payload from the network is decoded inside a
``try``: bad input is counted in the snapshot, logged (rate limited) and
dropped; the process keeps running.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from pathlib import Path
from typing import Any, Callable

from hwrom_net.eventlog import EventLog
from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming, NetConfig, Publisher, Transport
from schemas.codec import RemoteInputError, decode, encode
from schemas.scenario import WorldSpec
from schemas.world import BodyRequest, FaultInjection, VelocityCommand, WorldEvent, WorldSnapshot

from . import kernels
from .frame import sense_rows
from .physics import BodyRejected, World
from .shard import SensingShard, ShardError
from .wire import encode_sensing, parse_command

log = logging.getLogger(__name__)

#: When the loop is this many steps late it stops catching up and drops the backlog.
MAX_CATCHUP_STEPS = 4
#: Inbox items handled before one step; the rest wait, so a flood cannot stall physics.
MAX_INBOX_PER_STEP = 5000
#: Seconds between two warnings of the same kind (the rest are counted and summarised).
WARN_INTERVAL_S = 1.0
SOURCE = "world"  #: the ``robot`` field of the world's run events
#: up to this many bodies every due trace is written; beyond, only every k-th (k = ceil(bodies / this)),
#: so the file grows by at most this many rows per trace period (a ``trace_thinned`` event says so)
TRACE_FULL_BODIES = 1000


class RateLimitedLog:
    """Warnings at most once per ``interval_s`` per kind; suppressed ones are counted."""

    def __init__(self, logger: logging.Logger, interval_s: float = WARN_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._log, self._interval, self._clock = logger, interval_s, clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, kind: str, msg: str, *args: Any) -> None:
        now = self._clock()
        last = self._last.get(kind)
        if last is not None and now - last < self._interval:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return
        self._last[kind] = now
        extra = self._suppressed.pop(kind, 0)
        self._log.warning(msg + (f" (+{extra} more suppressed)" if extra else ""), *args)


class WorldDriver:
    """Moves messages between one Transport and one World; all state lives on the loop's thread."""

    def __init__(self, world: World, transport: Transport, keys: Keys, events: EventLog,
                 shard: SensingShard | None = None) -> None:
        self.world = world
        self.shard = shard  #: senses part of the robots each tick, if given (same bytes)
        self.transport = transport
        self.keys = keys
        self.events = events
        self.warn = RateLimitedLog(log)
        self.late_steps_dropped = 0
        self._sense_pubs: dict[str, Publisher] = {}
        #: every capture so far, in order: a robot that starts later hears them again with its body (at most
        #: one per evader of the spec, so this stays as small as the scenario)
        self.captures: list[WorldEvent] = []
        self._handlers = {"cmd": self._on_cmd, "body": self._on_body, "fault": self._on_fault}
        self._trace_due = 0  #: due traces so far (thinning keeps every ``_trace_every``-th)
        self._trace_every = 1

    def declare(self) -> None:
        t, k = self.transport, self.keys
        t.subscribe(k.cmd_all, "cmd")
        t.subscribe(k.body_all, "body")
        t.subscribe(k.fault_all, "fault")
        t.watch_alive(k.alive_all, "alive")
        self._snapshot_pub = t.publisher(k.snapshot, drop_when_congested=True)
        self._events_pub = t.publisher(k.world_events)
        t.queryable(k.world_spec, "spec")
        t.token(k.world_alive)

    # --- input -------------------------------------------------------------------
    def drain(self) -> int:
        """Handle what is waiting in the inbox (at most ``MAX_INBOX_PER_STEP``); returns how many."""
        n = 0
        inbox = self.transport.inbox
        while n < MAX_INBOX_PER_STEP:
            try:
                item = inbox.get_nowait()
            except queue.Empty:
                break
            n += 1
            self.handle(item)
        return n

    def handle(self, item: Incoming) -> None:
        """Apply one inbox item; never raises on bad input."""
        try:
            if item.tag == "alive":
                self._on_alive(item)
                return
            if item.tag == "spec":  # a client checks a task's goal against the walls and obstacles
                self.transport.reply(item.query, item.key, self.world.spec.model_dump_json().encode())
                self.transport.finish(item.query)
                return
            handler = self._handlers.get(item.tag)
            if handler is None:
                return
            if item.payload is None:
                raise RemoteInputError("sample without payload")
            if item.tag == "cmd":
                fast = parse_command(item.payload)  # canonical commands skip pydantic, same outcome
                if fast is not None:
                    self._on_parsed_cmd(item.key, *fast)
                    return
            handler(item.key, decode(item.payload))
        except RemoteInputError as exc:
            self._malformed(item, str(exc))
        except Exception as exc:  # a bug triggered by input must not kill the world
            log.exception("error handling %s on %s", item.tag, item.key)
            self._malformed(item, f"internal error: {exc!r}")

    def _malformed(self, item: Incoming, why: str) -> None:
        self.world.counters.malformed += 1
        self.warn.warning("malformed-" + item.tag, "dropped malformed %s on %s: %s", item.tag, item.key, why)

    def _expect(self, key: str, msg: Any, cls: type) -> Any:
        """The message if it is a ``cls`` for the robot its key names, else RemoteInputError."""
        if not isinstance(msg, cls):
            raise RemoteInputError(f"expected {cls.__name__}, got kind {getattr(msg, 'kind', '?')!r}")
        if msg.robot != Keys.last_segment(key):
            raise RemoteInputError(f"robot {msg.robot!r} does not match key {key!r}")
        return msg

    def _on_cmd(self, key: str, msg: Any) -> None:
        cmd: VelocityCommand = self._expect(key, msg, VelocityCommand)
        self._on_parsed_cmd(key, cmd.robot, cmd.vx, cmd.vy)

    def _on_parsed_cmd(self, key: str, robot: str, vx: float, vy: float) -> None:
        """A well-formed VelocityCommand (either decode path): check its key, then let the world judge it."""
        if robot != Keys.last_segment(key):
            raise RemoteInputError(f"robot {robot!r} does not match key {key!r}")
        reason = self.world.set_command(robot, vx, vy)
        if reason is not None:
            self.warn.warning("cmd-rejected", "rejected command for %s: %s", robot, reason)

    def _on_body(self, key: str, msg: Any) -> None:
        req: BodyRequest = self._expect(key, msg, BodyRequest)
        known = self.world.has_robot(req.robot)
        try:
            x, y = self.world.add_robot(req)
        except BodyRejected as exc:
            self.warn.warning("body-rejected", "no body for %s: %s", req.robot, exc)
            self.events.write("body_rejected", subject=req.robot, reason=str(exc))
            return
        if not known:
            log.info("robot %s joined at (%.2f, %.2f)", req.robot, x, y)
            self.events.write("robot_joined", subject=req.robot, x=x, y=y)
        for rid, group in self.world.radio_groups.items():  # a robot (re)started in a partition learns it
            self._publish_event(WorldEvent(t=self.world.t, name="fault", subject=rid,
                                           detail={"fault": "partition", "active": 1.0, "group": float(group)}))
        # a robot (re)started after a capture learns the evader is gone: it heard none of the events as they
        # happened, and given that evader's slot it would chase nothing until the run timed out
        for ev in self.captures:
            self._publish_event(ev.model_copy(update={"detail": {**ev.detail, "again": 1.0}}))

    def _on_fault(self, key: str, msg: Any) -> None:
        f: FaultInjection = self._expect(key, msg, FaultInjection)
        reason = self.world.apply_fault(f)
        if reason is not None:
            self.warn.warning("fault-rejected", "fault %s on %s not applied: %s", f.fault, f.robot, reason)
            return
        detail: dict[str, float | str] = {"fault": f.fault, "active": float(f.active)}
        if f.value is not None:
            detail["value"] = f.value
        if f.fault == "partition":
            detail["group"] = float(self.world.radio_groups.get(f.robot, 0))
        log.info("fault %s turned %s for %s", f.fault, "on" if f.active else "off", f.robot)
        self.events.write("fault", subject=f.robot, fault=f.fault, active=f.active, value=f.value)
        self._publish_event(WorldEvent(t=self.world.t, name="fault", subject=f.robot, detail=detail))

    def _on_alive(self, item: Incoming) -> None:
        robot = Keys.last_segment(item.key)
        if self.world.set_present(robot, bool(item.alive)) and not item.alive:
            log.info("robot %s gone: command zeroed, body stays", robot)
            self.events.write("robot_gone", subject=robot)

    # --- output ------------------------------------------------------------------
    def after_step(self) -> None:
        """Publish what is due after the step just taken: events, sensing, snapshot, trace."""
        w = self.world
        if _due(w.steps, w.spec.sensing_hz, w.spec.physics_hz):
            self.publish_sensing()
        snap = None  # built once when the snapshot and the trace fall on one step (at the default rates, every trace)
        if _due(w.steps, w.spec.snapshot_hz, w.spec.physics_hz):
            snap = w.snapshot()
            self._snapshot_pub.put(encode(snap))
        if w.spec.trace_hz > 0 and _due(w.steps, w.spec.trace_hz, w.spec.physics_hz) and self._trace_kept():
            self.write_trace(snap if snap is not None else w.snapshot())

    def _trace_kept(self) -> bool:
        """Whether this due trace is written: all of them up to ``TRACE_FULL_BODIES`` bodies, every k-th beyond."""
        w = self.world
        n = len(w.robot_ids) + len(w.spec.evaders) + len(w.spec.boxes)
        every = max(1, -(-n // TRACE_FULL_BODIES))
        if every != self._trace_every:
            self._trace_every = every
            self.events.write("trace_thinned", bodies=n, every=every, hz=round(w.spec.trace_hz / every, 3))
        self._trace_due += 1
        return (self._trace_due - 1) % every == 0

    def write_trace(self, snap: WorldSnapshot) -> None:
        """Every body's place and velocity into the world's events file: ``trace`` ``{step, t, bodies: [[id, kind,
        x, y, vx, vy], ...]}`` (m to the cm, m/s to the cm/s; heading is the velocity's direction). It reaches
        the file as it is taken, so the history has the world up to a crash."""
        self.events.write("trace", step=snap.step, t=round(snap.t, 3),
                          bodies=[[b.id, b.kind, round(b.x, 2), round(b.y, 2), round(b.vx, 2), round(b.vy, 2)]
                                  for b in snap.bodies])

    def publish_sensing(self) -> None:
        ids = self.world.present_robot_ids()
        sensed = None
        if self.shard is not None:
            frame = self.world.sense_frame(ids)
            try:
                sensed = self.shard.sense_encoded(frame)
            except ShardError:
                # The world goes on in one process: same frame, same bytes.
                log.exception("sensing shard failed; sensing in the world process from now on")
                self.shard.close()
                self.shard = None
                sensed = encode_sensing(**sense_rows(frame), quoted_ids=frame.quoted_ids)
        if sensed is None:
            sensed = self.world.sense_encoded(ids)  # straight to bytes, see world_server.wire
        for rid, payload in zip(sensed.robots, sensed.payloads):
            pub = self._sense_pubs.get(rid)
            if pub is None:
                pub = self._sense_pubs[rid] = self.transport.publisher(self.keys.sense(rid), drop_when_congested=True)
            pub.put(payload)

    def publish_step_events(self, events: list[WorldEvent]) -> None:
        for ev in events:
            if ev.name == "capture":
                self.captures.append(ev)
                log.info("evader %s captured by %s", ev.subject, ", ".join(ev.robots))
                self.events.write("capture", subject=ev.subject, robots=list(ev.robots), **ev.detail)
            self._publish_event(ev)

    def _publish_event(self, ev: WorldEvent) -> None:
        self._events_pub.put(encode(ev))

    # --- loop --------------------------------------------------------------------
    def run(self, stop: threading.Event, clock: Callable[[], float] = time.monotonic) -> None:
        """Step in real time until ``stop`` is set.

        Late by up to ``MAX_CATCHUP_STEPS`` steps, the loop steps back to back
        to catch up; later than that it drops the backlog (counted in
        ``late_steps_dropped``) rather than run ever faster.
        """
        dt = self.world.dt
        next_t = clock()
        while not stop.is_set():
            now = clock()
            if now < next_t:
                stop.wait(next_t - now)
                continue
            behind = int((now - next_t) / dt)
            if behind > MAX_CATCHUP_STEPS:
                self.late_steps_dropped += behind
                self.warn.warning("late", "world loop %d steps late; dropping the backlog", behind)
                next_t = now
            self.drain()
            self.publish_step_events(self.world.step())
            self.after_step()
            next_t += dt


def _due(step: int, rate_hz: float, physics_hz: float) -> bool:
    """Whether something at ``rate_hz`` is due after physics step ``step`` (at most once a step)."""
    # Multiply before dividing: 3 * 20 / 60 is exactly 1, 3 * (20 / 60) need not be.
    return int(step * rate_hz / physics_hz) != int((step - 1) * rate_hz / physics_hz)


def run_world(spec: WorldSpec, seed: int, net: NetConfig, keys: Keys, *,
              stop: threading.Event | None = None, log_dir: Path | None = None,
              sensing_shard: bool = False) -> int:
    """Run the world server until ``stop`` is set (SIGTERM/SIGINT set it when run as a program).

    With ``sensing_shard`` a second process (:class:`~world_server.shard.SensingShard`)
    senses part of the robots each tick: worth it from about 500 robots on a
    machine with a core to spare; the published bytes are the same.

    Returns:
        0 after a clean stop, 1 if the loop died of an internal error (logged).
        The Transport is closed on every path.
    Raises:
        RouterUnreachable, zenoh.ZError (via Transport): the session could not be opened.
    """
    stop = stop if stop is not None else threading.Event()
    world = World(spec, seed)
    kernels.warm_up()  # compile the ray kernel before the real-time loop, not in its first tick
    shard = SensingShard() if sensing_shard else None  # spawned before the Zenoh session opens
    try:
        transport = Transport(net)
    except BaseException:  # no router (RouterUnreachable): the shard, already started, ends too
        if shard is not None:
            shard.close()
        raise
    events: EventLog | None = None
    driver: WorldDriver | None = None
    code = 0
    try:
        events = EventLog(log_dir, SOURCE, publish=transport.publisher(keys.events(SOURCE)).put, flush_each=True)
        driver = WorldDriver(world, transport, keys, events, shard)
        driver.declare()
        events.write("started", seed=seed, spec=json.loads(spec.model_dump_json()))
        log.info("world up for society %s: %.0f Hz physics, %.0f Hz sensing", keys.society,
                 spec.physics_hz, spec.sensing_hz)
        driver.run(stop)
    except Exception:
        log.exception("world loop failed")
        code = 1
    finally:
        try:
            if events is not None:
                c = world.counters
                try:
                    events.write("stopped", steps=world.steps, robots=len(world.robot_ids), code=code,
                                commands_applied=c.commands_applied, commands_rejected=c.commands_rejected,
                                malformed=c.malformed,
                                late_steps_dropped=driver.late_steps_dropped if driver else 0)
                finally:
                    events.close()
        finally:
            try:
                transport.close()  # always: a zenoh session left open hangs the process at exit
            finally:
                if shard is not None:
                    shard.close()  # by pid: stop, terminate, kill; a no-op if already closed
    return code
