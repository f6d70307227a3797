"""The simulated world: a fixed-step pymunk space of robot discs, evaders and obstacles.

The only module of the product that imports pymunk. :class:`World` is sans-IO
in the aioquic sense: it reads no clock and does no networking. The driver
(:mod:`world_server.server`) feeds it commands, requests and faults between
steps and calls :meth:`World.step` at ``physics_hz``.

Units: metres, seconds, m/s, m/s^2; battery is a fraction of full charge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch

from schemas.robot import BODY_MASS_KG
from schemas.scenario import BoxSpec, Circle, Rect, WorldSpec
from schemas.world import BodyRequest, BodyState, FaultInjection, Sensing, WorldEvent, WorldSnapshot, partition_group

from . import sensing, wire
from .capture import capture_check
from .evaders import EVADER_ACCEL, flee_velocity
from .frame import SenseFrame, sense_rows

MAX_COMMAND = 1e3  #: m/s; commands faster than this are rejected whatever the robot
COMMAND_SPEED_FACTOR = 2.0  #: commands faster than this x max_speed are rejected
BATTERY_DRAIN_PER_M = 5e-4  #: charge fraction used per metre travelled (2 km on a full battery)
SENSOR_NOISE_STD = 0.5  #: m, noise std-dev of a sensor fault without a value
MAX_ROBOTS = 5000  #: body requests beyond this are rejected (a flood must not grow the world forever)
SPAWN_MARGIN = 0.05  #: m of clearance between a new robot and anything else
_SPAWN_BATCH = 8  #: candidates tried per round; small, as the first one is nearly always free
_SPAWN_ROUNDS = 512
_COLLISION_SLOP = 0.005  #: m; pymunk's default 0.1 lets discs overlap visibly
#: m/s; a box slower than this after a step is held by static friction, and any
#: creep from the contact solver's overlap correction is undone
BOX_AT_REST = 1e-6
#: m/s^2: a body whose wheels are not driven (process gone, actuator fault, flat battery) rolls to a
#: stop at this deceleration: a working robot (2 N at the default 1 kg and 2 m/s^2) can shove it
#: aside or push it ahead, as a broken robot on a lane or against a box must be
UNDRIVEN_DECEL = 0.4




class BodyRejected(ValueError):
    """A body request the world cannot honour (bad ranges, no free space, world full)."""


@dataclass
class Counters:
    """What the world accepted and refused; published in every snapshot."""

    commands_applied: int = 0
    commands_rejected: int = 0
    malformed: int = 0  #: incremented by the driver for undecodable input


class _Robots:
    """Struct of arrays, one row per robot body, in order of arrival."""

    def __init__(self) -> None:
        self.ids: list[str] = []
        self.index: dict[str, int] = {}
        self.bodies: list[pymunk.Body] = []
        f = lambda: np.zeros(0)  # noqa: E731
        self.radius, self.max_speed, self.max_accel = f(), f(), f()
        self.sense_range, self.radio_range, self.battery = f(), f(), f()
        self.sensor_std = f()
        self.pos, self.vel, self.cmd = np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2))
        b = lambda: np.zeros(0, dtype=bool)  # noqa: E731
        self.actuator_fault, self.sensor_fault, self.radio_fault, self.absent = b(), b(), b(), b()
        self.seq = np.zeros(0, dtype=np.int64)
        self.max_speed_l: list[float] = []  #: mirror of max_speed: command checks run per message
        self.body_ids: list[int] = []  #: pymunk's Body.id of each row (the property is slow)
        self.quoted: list[bytes] = []  #: each id as its JSON string literal, for the wire encoder

    _ROW_ARRAYS = ("radius", "max_speed", "max_accel", "sense_range", "radio_range", "battery",
                   "sensor_std", "pos", "vel", "cmd", "actuator_fault", "sensor_fault",
                   "radio_fault", "absent", "seq")

    def __len__(self) -> int:
        return len(self.ids)

    def append(self, rid: str, body: pymunk.Body, req: BodyRequest, xy: tuple[float, float]) -> None:
        m = req.motion
        row = dict(radius=m.radius, max_speed=m.max_speed, max_accel=m.max_accel,
                   sense_range=req.sensing_range, radio_range=req.radio_range, battery=req.battery,
                   sensor_std=0.0, pos=xy, vel=(0.0, 0.0), cmd=(0.0, 0.0), actuator_fault=False,
                   sensor_fault=False, radio_fault=False, absent=False, seq=0)
        for name in self._ROW_ARRAYS:
            arr = getattr(self, name)
            setattr(self, name, np.concatenate([arr, np.asarray([row[name]], dtype=arr.dtype)]))
        self.index[rid] = len(self.ids)
        self.ids.append(rid)
        self.bodies.append(body)
        self.body_ids.append(body.id)
        self.quoted.append(wire.quote(rid))
        self.max_speed_l.append(float(m.max_speed))


class _Evaders:
    def __init__(self) -> None:
        self.ids: list[str] = []
        self.bodies: list[pymunk.Body] = []
        self.body_ids: list[int] = []
        self.radius, self.max_speed, self.flee_range = np.zeros(0), np.zeros(0), np.zeros(0)
        self.pos, self.vel = np.zeros((0, 2)), np.zeros((0, 2))

    def __len__(self) -> int:
        return len(self.ids)


class _Boxes:
    """Heavy boxes: axis-aligned bodies that slide (never turn) against floor friction."""

    def __init__(self) -> None:
        self.ids: list[str] = []
        self.bodies: list[pymunk.Body] = []
        self.body_ids: list[int] = []
        self.half = np.zeros((0, 2))  #: half sizes along x and y, m
        self.pos, self.vel = np.zeros((0, 2)), np.zeros((0, 2))

    def __len__(self) -> int:
        return len(self.ids)

    def rects(self) -> np.ndarray:
        """``(K, 4)`` current extents ``x0, y0, x1, y1``, m."""
        return np.concatenate([self.pos - self.half, self.pos + self.half], axis=1)


class World:
    """A walled arena with static obstacles, robot discs and evaders, stepped at a fixed ``dt``.

    Robots are holonomic discs: each step their velocity moves towards the
    commanded one by at most ``max_accel * dt`` and never exceeds ``max_speed``.

    Args:
        spec: arena, rates, obstacles, evaders.
        seed: seeds spawn positions and sensor noise; same seed and same calls
            give byte-identical snapshots.
    """

    def __init__(self, spec: WorldSpec, seed: int = 0) -> None:
        self.spec = spec
        self.seed = seed
        self.dt = 1.0 / spec.physics_hz  #: s per step
        self.steps = 0
        self.counters = Counters()
        spawn_seq, noise_seq = np.random.SeedSequence(seed).spawn(2)
        self._spawn_rng = np.random.default_rng(spawn_seq)
        self._noise_rng = np.random.default_rng(noise_seq)
        self._space = pymunk.Space()
        self._space.gravity = (0.0, 0.0)
        self._space.collision_slop = _COLLISION_SLOP
        self._robots = _Robots()
        self._evaders = _Evaders()
        self._boxes = _Boxes()
        self._dirs = sensing.ray_directions(spec.rays)
        rects, circles = self._add_static(spec)
        self.geometry = sensing.StaticGeometry.build(spec.width, spec.height, rects, circles)
        for e in spec.evaders:
            self._add_evader(e.id, e.x, e.y, e.radius, e.max_speed, e.flee_range)
        for b in spec.boxes:
            self._add_box(b)
        self._order_stale = True
        self._pending_cmd: dict[int, tuple[float, float]] = {}  #: robot row -> accepted command, until the next step
        #: robot -> its radio group under a partition (absent: group 0, everybody not partitioned); robots hear
        #: only their own group: each robot filters what it hears by the groups the world's fault events give
        self.radio_groups: dict[str, int] = {}

    # --- building -------------------------------------------------------------
    def _add_static(self, spec: WorldSpec) -> tuple[list, list]:
        sb = self._space.static_body
        w, h = spec.width, spec.height
        corners = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
        shapes: list[pymunk.Shape] = [pymunk.Segment(sb, corners[i], corners[(i + 1) % 4], 0.0) for i in range(4)]
        rects: list[tuple[float, float, float, float]] = []
        circles: list[tuple[float, float, float]] = []
        for ob in spec.obstacles:
            if isinstance(ob, Rect):
                x0, y0, x1, y1 = ob.x - ob.w / 2, ob.y - ob.h / 2, ob.x + ob.w / 2, ob.y + ob.h / 2
                rects.append((x0, y0, x1, y1))
                shapes.append(pymunk.Poly(sb, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)], radius=0.0))
            elif isinstance(ob, Circle):
                circles.append((ob.x, ob.y, ob.r))
                shapes.append(pymunk.Circle(sb, ob.r, (ob.x, ob.y)))
        for s in shapes:
            s.elasticity, s.friction = 0.0, 0.0
        self._space.add(*shapes)
        return rects, circles

    def _new_body(self, x: float, y: float, radius: float) -> pymunk.Body:
        # Infinite moment: discs never spin, so world-frame rays stay world-frame.
        body = pymunk.Body(BODY_MASS_KG, math.inf)
        body.position = (x, y)
        shape = pymunk.Circle(body, radius)
        shape.elasticity, shape.friction = 0.0, 0.0
        self._space.add(body, shape)
        return body

    def _add_evader(self, eid: str, x: float, y: float, radius: float, max_speed: float, flee: float) -> None:
        ev = self._evaders
        ev.ids.append(eid)
        ev.bodies.append(self._new_body(x, y, radius))
        ev.body_ids.append(ev.bodies[-1].id)
        ev.radius = np.append(ev.radius, radius)
        ev.max_speed = np.append(ev.max_speed, max_speed)
        ev.flee_range = np.append(ev.flee_range, flee)
        ev.pos = np.vstack([ev.pos, [[x, y]]])
        ev.vel = np.vstack([ev.vel, [[0.0, 0.0]]])

    def _add_box(self, b: BoxSpec) -> None:
        """A box body, and its floor friction as a pivot joint to the static body.

        The joint holds the box in place with at most ``friction * mass * g``
        (and never corrects drift): Coulomb friction, static and sliding, the
        way Chipmunk's top-down demos do it. The box's moment is infinite, so
        pushes off its centre line do not turn it.
        """
        body = pymunk.Body(b.mass, math.inf)
        body.position = (b.x, b.y)
        shape = pymunk.Poly.create_box(body, (b.w, b.h), radius=0.0)
        shape.elasticity, shape.friction = 0.0, 0.0
        floor = pymunk.PivotJoint(self._space.static_body, body, (0.0, 0.0), (0.0, 0.0))
        floor.max_bias = 0.0
        floor.max_force = b.resisting_n()
        self._space.add(body, shape, floor)
        bx = self._boxes
        bx.ids.append(b.id)
        bx.bodies.append(body)
        bx.body_ids.append(body.id)
        bx.half = np.vstack([bx.half, [[b.w / 2, b.h / 2]]])
        bx.pos = np.vstack([bx.pos, [[b.x, b.y]]])
        bx.vel = np.vstack([bx.vel, [[0.0, 0.0]]])

    def geometry_now(self) -> sensing.StaticGeometry:
        """What blocks rays and spawns now: walls and obstacles, plus every box where it is."""
        if not len(self._boxes):
            return self.geometry
        g = self.geometry
        return sensing.StaticGeometry(g.width, g.height, np.concatenate([g.rects, self._boxes.rects()]), g.circles)

    def _reindex(self) -> None:
        """Map pymunk's native body order to our rows: robots first, then evaders, then boxes.

        pymunk's batch API reads and writes bodies in its own order, which
        changes whenever a body is added or removed, and includes the static
        body (row -1 here: written as zero velocity, never read).
        """
        row = {bid: i for i, bid in enumerate(self._robots.body_ids + self._evaders.body_ids + self._boxes.body_ids)}
        buf = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self._space, pymunk.batch.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp).tolist()
        native = np.asarray([row.get(i, -1) for i in ids], dtype=np.intp)
        self._native_rows = np.flatnonzero(native >= 0)  # positions in native order holding our bodies
        self._native = native[self._native_rows]  # our row at each of those positions
        self._native_len = len(native)

    # --- robots -----------------------------------------------------------------
    @property
    def t(self) -> float:
        """World time, s: steps taken times ``dt`` (no accumulated rounding)."""
        return self.steps * self.dt

    @property
    def robot_ids(self) -> list[str]:
        return list(self._robots.ids)

    @property
    def evader_ids(self) -> list[str]:
        return list(self._evaders.ids)

    @property
    def box_ids(self) -> list[str]:
        return list(self._boxes.ids)

    def box_position(self, box_id: str) -> tuple[float, float]:
        """Centre of a box, m.

        Raises:
            KeyError: no such box.
        """
        p = self._boxes.pos[self._boxes.ids.index(box_id)]
        return float(p[0]), float(p[1])

    def present_robot_ids(self) -> list[str]:
        """Robots with a body whose process has not been seen gone."""
        rb = self._robots
        return [rb.ids[i] for i in np.flatnonzero(~rb.absent).tolist()]

    def has_robot(self, robot_id: str) -> bool:
        return robot_id in self._robots.index

    def add_robot(self, req: BodyRequest) -> tuple[float, float]:
        """Give ``req.robot`` a body at ``req.at``, or at a seeded free position; idempotent.

        A repeated request for an existing robot returns its current position,
        marks it present again and changes nothing else (the first request
        defines the body).

        Returns:
            The body's position, m.
        Raises:
            BodyRejected: negative ranges, no free position (or ``req.at`` is taken), or the world is full.
        """
        rb = self._robots
        i = rb.index.get(req.robot)
        if i is not None:
            rb.absent[i] = False
            return float(rb.pos[i, 0]), float(rb.pos[i, 1])
        if req.sensing_range < 0 or req.radio_range < 0:
            raise BodyRejected(f"negative sensing or radio range for {req.robot}")
        if len(rb) >= MAX_ROBOTS:
            raise BodyRejected(f"world full ({MAX_ROBOTS} robots)")
        if req.at is None:
            x, y = self._free_position(req.motion.radius)
        elif self._free(np.array([req.at]), req.motion.radius + SPAWN_MARGIN)[0]:
            x, y = req.at
        else:
            raise BodyRejected(f"{req.robot}: the requested place ({req.at[0]:g}, {req.at[1]:g}) is not free")
        body = self._new_body(x, y, req.motion.radius)
        rb.append(req.robot, body, req, (x, y))
        self._order_stale = True  # re-read pymunk's body order once, before the next step
        return x, y

    def _free_position(self, radius: float) -> tuple[float, float]:
        spec = self.spec
        x0, y0, x1, y1 = spec.spawn_area or (0.0, 0.0, spec.width, spec.height)
        pad = radius + SPAWN_MARGIN
        lo = np.array([max(x0, 0.0) + pad, max(y0, 0.0) + pad])
        hi = np.array([min(x1, spec.width) - pad, min(y1, spec.height) - pad])
        if np.any(lo > hi):
            raise BodyRejected(f"spawn area too small for a disc of radius {radius} m")
        for _ in range(_SPAWN_ROUNDS):
            cand = lo + (hi - lo) * self._spawn_rng.random((_SPAWN_BATCH, 2))
            free = np.flatnonzero(self._free(cand, pad))
            if len(free):
                return float(cand[free[0], 0]), float(cand[free[0], 1])
        raise BodyRejected("no free position in the spawn area")

    def _free(self, cand: np.ndarray, pad: float) -> np.ndarray:
        """Mask of the points ``(K, 2)`` at least ``pad`` (m) from every body, obstacle and wall."""
        spec, g, others = self.spec, self.geometry_now(), self._all_discs()
        ok = np.all((cand >= pad) & (cand <= np.array([spec.width, spec.height]) - pad), axis=1)
        if len(others):
            d = np.hypot(cand[:, None, 0] - others[None, :, 0], cand[:, None, 1] - others[None, :, 1])
            ok &= np.all(d >= others[None, :, 2] + pad, axis=1)
        if len(g.circles):
            d = np.hypot(cand[:, None, 0] - g.circles[None, :, 0], cand[:, None, 1] - g.circles[None, :, 1])
            ok &= np.all(d >= g.circles[None, :, 2] + pad, axis=1)
        if len(g.rects):
            r = g.rects[None]
            gx = np.maximum(np.maximum(r[..., 0] - cand[:, None, 0], 0.0), cand[:, None, 0] - r[..., 2])
            gy = np.maximum(np.maximum(r[..., 1] - cand[:, None, 1], 0.0), cand[:, None, 1] - r[..., 3])
            ok &= np.all(np.hypot(gx, gy) >= pad, axis=1)
        return ok

    def _all_discs(self) -> np.ndarray:
        """``(M, 3)`` rows ``x, y, r`` of every moving disc: robots, then evaders."""
        rb, ev = self._robots, self._evaders
        return np.concatenate([np.column_stack([rb.pos, rb.radius]), np.column_stack([ev.pos, ev.radius])])

    def set_present(self, robot_id: str, present: bool) -> bool:
        """Mark a robot's process as alive or gone; False if it has no body.

        A gone robot's command is zeroed: its body rolls to a stop (at
        ``UNDRIVEN_DECEL``, so others can push it) and stays as an obstacle, silent on the radio and not counted for captures, until its
        process is seen again or it asks for its body again.
        """
        i = self._robots.index.get(robot_id)
        if i is None:
            return False
        self._robots.absent[i] = not present
        if not present:
            self._pending_cmd.pop(i, None)
            self._robots.cmd[i] = 0.0
        return True

    def set_command(self, robot_id: str, vx: float, vy: float) -> str | None:
        """Set the robot's target velocity (m/s, world frame) from the next step on.

        Returns:
            None when accepted, else why it was rejected; a rejected command is
            never applied and the previous one stays in force.
        """
        rb = self._robots
        i = rb.index.get(robot_id)
        reason = None
        if i is None:
            reason = "unknown robot"
        elif not (math.isfinite(vx) and math.isfinite(vy)):
            reason = "non-finite velocity"
        else:
            speed = math.hypot(vx, vy)
            limit = min(MAX_COMMAND, COMMAND_SPEED_FACTOR * rb.max_speed_l[i])
            if speed > limit:
                reason = (f"speed {speed:.3g} m/s above {limit:.3g} "
                          f"({COMMAND_SPEED_FACTOR:g} x max_speed, at most {MAX_COMMAND:g})")
        if reason is not None:
            self.counters.commands_rejected += 1
            return reason
        # Written into the array at the next step, all at once: a numpy row write per
        # command cost more than the rest of this check (the driver calls it once per message).
        self._pending_cmd[i] = (vx, vy)
        self.counters.commands_applied += 1
        return None

    def apply_fault(self, fault: FaultInjection) -> str | None:
        """Turn a fault on or off; returns None when applied, else why not.

        * actuator: commands are ignored and the body rolls to a stop (``UNDRIVEN_DECEL``);
        * sensor: ``sensor_ok`` false, gaussian noise (std ``value`` m, default
          0.5) on the reported pose and rays;
        * battery: active sets the level to ``value`` (default 0), inactive to
          ``value`` (default 1: recharged); at 0 the actuator stops;
        * radio: ``radio_ok`` false, no neighbours, and others do not hear it;
        * partition: active puts the robot's radio in group ``value`` (a whole number, default 1),
          inactive back in group 0; a robot hears only robots (and clients, group 0) of its group.
        """
        rb = self._robots
        i = rb.index.get(fault.robot)
        if i is None:
            return "unknown robot"
        on = fault.active
        if fault.fault == "actuator":
            rb.actuator_fault[i] = on
        elif fault.fault == "sensor":
            std = SENSOR_NOISE_STD if fault.value is None else fault.value
            if std < 0:
                return "negative noise std-dev"
            rb.sensor_fault[i] = on
            rb.sensor_std[i] = std if on else 0.0
        elif fault.fault == "battery":
            level = fault.value if fault.value is not None else (0.0 if on else 1.0)
            rb.battery[i] = min(max(level, 0.0), 1.0)
        elif fault.fault == "radio":
            rb.radio_fault[i] = on
        elif fault.fault == "partition":
            group = partition_group(fault.active, fault.value)
            if group is None:
                return "a partition's value is its radio group, a whole number 1..1000"
            if group:
                self.radio_groups[fault.robot] = group
            else:
                self.radio_groups.pop(fault.robot, None)
        return None

    # --- stepping ---------------------------------------------------------------
    def step(self) -> list[WorldEvent]:
        """Advance the world by ``dt``; returns what happened (captures)."""
        rb, ev, dt = self._robots, self._evaders, self.dt
        if self._order_stale:
            self._reindex()
            self._order_stale = False
        bx = self._boxes
        vel = np.concatenate([self._robot_velocities(), self._evader_velocities(), bx.vel])
        if len(vel):
            native = np.zeros((self._native_len, 2))
            native[self._native_rows] = vel[self._native]
            buf = pymunk.batch.Buffer()
            buf.set_float_buf(native.reshape(-1))
            pymunk.batch.set_space_bodies(self._space, pymunk.batch.BodyFields.VELOCITY, buf)
        self._space.step(dt)
        self.steps += 1
        if len(vel):
            before = bx.pos
            self._read_state()
            if len(bx):
                self._hold_resting_boxes(before)
        speed = np.hypot(rb.vel[:, 0], rb.vel[:, 1])
        rb.battery = np.maximum(rb.battery - BATTERY_DRAIN_PER_M * speed * dt, 0.0)
        return self._captures() if len(ev) else []

    def _hold_resting_boxes(self, before: np.ndarray) -> None:
        """Put a box that static friction held back where it was.

        The contact solver pushes overlapping bodies apart with a position
        correction that no joint resists, so a single robot pressing on a box
        would creep it along by millimetres a second. A box at rest after the
        step did not move for real: its position is restored.
        """
        bx = self._boxes
        rest = np.flatnonzero(np.hypot(bx.vel[:, 0], bx.vel[:, 1]) < BOX_AT_REST)
        for k in rest.tolist():
            x, y = float(before[k, 0]), float(before[k, 1])
            bx.bodies[k].position = (x, y)
            bx.bodies[k].velocity = (0.0, 0.0)
        if len(rest):
            bx.pos = bx.pos.copy()
            bx.pos[rest] = before[rest]
            bx.vel[rest] = 0.0

    def _robot_velocities(self) -> np.ndarray:
        """The control law: move towards the target velocity within the accel and speed limits."""
        rb, dt = self._robots, self.dt
        if len(rb) == 0:
            return np.zeros((0, 2))
        if self._pending_cmd:
            pending = self._pending_cmd
            rb.cmd[np.fromiter(pending, dtype=np.intp, count=len(pending))] = list(pending.values())
            pending.clear()
        works = ~rb.actuator_fault & (rb.battery > 0.0) & ~rb.absent
        target = np.where(works[:, None], rb.cmd, 0.0)
        return _limit(rb.vel, target, rb.max_speed, np.where(works, rb.max_accel, UNDRIVEN_DECEL) * dt)

    def _evader_velocities(self) -> np.ndarray:
        ev, rb = self._evaders, self._robots
        if len(ev) == 0:
            return np.zeros((0, 2))
        pursuers = rb.pos[~rb.absent]
        rows = np.arange(len(rb), len(rb) + len(ev))
        target = flee_velocity(ev.pos, ev.radius, ev.max_speed, ev.flee_range, ev.vel, pursuers,
                               self._all_discs(), rows, self.geometry_now())
        return _limit(ev.vel, target, ev.max_speed, np.full(len(ev), EVADER_ACCEL * self.dt))

    def _read_state(self) -> None:
        buf = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self._space, pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY, buf)
        native = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 4)
        state = np.empty((len(self._native), 4))
        state[self._native] = native[self._native_rows]
        n, e = len(self._robots), len(self._robots) + len(self._evaders)
        self._robots.pos, self._robots.vel = state[:n, 0:2].copy(), state[:n, 2:4].copy()
        self._evaders.pos, self._evaders.vel = state[n:e, 0:2].copy(), state[n:e, 2:4].copy()
        self._boxes.pos, self._boxes.vel = state[e:, 0:2].copy(), state[e:, 2:4].copy()

    def _captures(self) -> list[WorldEvent]:
        rb, ev = self._robots, self._evaders
        present = np.flatnonzero(~rb.absent)
        events = []
        for k in reversed(range(len(ev))):
            caught = capture_check(ev.pos[k], float(ev.radius[k]), rb.pos[present], self.spec.capture_radius,
                                   self.spec.capture_count, self.geometry)
            if caught is None:
                continue
            robots = tuple(sorted(rb.ids[present[j]] for j in caught))
            events.append(WorldEvent(t=self.t, name="capture", subject=ev.ids[k], robots=robots,
                                     detail={"x": float(ev.pos[k, 0]), "y": float(ev.pos[k, 1])}))
            self._remove_evader(k)
        return events[::-1]

    def _remove_evader(self, k: int) -> None:
        """A captured evader leaves the arena: no longer a target, a body or a snapshot entry."""
        ev = self._evaders
        body = ev.bodies[k]
        self._space.remove(body, *body.shapes)
        del ev.ids[k]
        del ev.bodies[k]
        del ev.body_ids[k]
        for name in ("radius", "max_speed", "flee_range", "pos", "vel"):
            setattr(ev, name, np.delete(getattr(ev, name), k, axis=0))
        self._order_stale = True

    # --- observing ---------------------------------------------------------------
    def sense(self, robot_ids: list[str] | None = None, *, validate: bool = False) -> list[Sensing]:
        """Sensing for the given robots (all robots with a body if None), in the order given.

        Advances each robot's sensing ``seq`` and draws sensor-fault noise.
        ``validate`` builds every message through pydantic validation; by
        default messages are built from arrays checked finite in bulk (same
        values, see :func:`world_server.sensing.trusted`).

        Raises:
            KeyError: a robot id without a body.
        """
        return sensing.build_sensing(**self._sense_fields(robot_ids), validate=validate)

    def sense_encoded(self, robot_ids: list[str] | None = None) -> wire.EncodedSensing:
        """What :meth:`sense` computes, as wire bytes (``codec.decode`` of each equals its model).

        The driver's path: no model is built (see :mod:`world_server.wire`).
        Advances ``seq`` and draws noise exactly as :meth:`sense` does.

        Raises:
            KeyError: a robot id without a body.
            pydantic.ValidationError: a value is not finite (nothing is encoded).
        """
        return wire.encode_sensing(**self._sense_fields(robot_ids), quoted_ids=self._robots.quoted)

    def _sense_fields(self, robot_ids: list[str] | None) -> dict:
        return sense_rows(self.sense_frame(robot_ids))

    def sense_frame(self, robot_ids: list[str] | None = None) -> SenseFrame:
        """This tick's sensing inputs for the given robots (all with a body if None), as arrays.

        Advances each robot's sensing ``seq`` and draws the sensor-fault
        noise, exactly as :meth:`sense` does; :func:`world_server.frame.sense_rows`
        then senses any slice of the frame's rows (here or in a sensing shard).

        Raises:
            KeyError: a robot id without a body.
        """
        rb, ev, bx = self._robots, self._evaders, self._boxes
        rows = np.arange(len(rb)) if robot_ids is None else np.asarray([rb.index[r] for r in robot_ids], dtype=np.intp)
        rb.seq[rows] += 1
        noisy = np.flatnonzero(rb.sensor_fault[rows])
        noise = np.zeros((0, 2 + len(self._dirs)))
        if len(noisy):
            std = rb.sensor_std[rows[noisy]][:, None]
            noise = self._noise_rng.normal(0.0, 1.0, size=(len(noisy), 2 + len(self._dirs))) * std
        # Targets: evaders, then boxes (seen when their centre is in range).
        target_pos = np.concatenate([ev.pos, bx.pos]) if len(bx) else ev.pos
        target_vel = np.concatenate([ev.vel, bx.vel]) if len(bx) else ev.vel
        return SenseFrame(
            t=self.t, rows=rows, ids=rb.ids, quoted_ids=rb.quoted, pos=rb.pos, vel=rb.vel, seq=rb.seq.copy(),
            battery=rb.battery, sense_range=rb.sense_range, radio_range=rb.radio_range,
            actuator_ok=~rb.actuator_fault & (rb.battery > 0.0), sensor_ok=~rb.sensor_fault,
            radio_ok=~rb.radio_fault, audible=~rb.radio_fault & ~rb.absent, discs=self._all_discs(),
            geometry=self.geometry_now(), dirs=self._dirs, max_neighbours=self.spec.max_neighbours,
            noisy=noisy, noise=noise, target_ids=ev.ids + bx.ids, target_kinds=["evader"] * len(ev) + ["box"] * len(bx),
            target_pos=target_pos, target_vel=target_vel)

    def positions(self) -> np.ndarray:
        """``(N, 2)`` true centres of the robots, m, in the order of :attr:`robot_ids` (a copy)."""
        return self._robots.pos.copy()

    def snapshot(self) -> WorldSnapshot:
        """Every body and the counters, at the current step."""
        rb, ev = self._robots, self._evaders
        bodies = [BodyState(id=rid, kind="robot", x=p[0], y=p[1], vx=v[0], vy=v[1], radius=r)
                  for rid, p, v, r in zip(rb.ids, rb.pos.tolist(), rb.vel.tolist(), rb.radius.tolist())]
        bodies += [BodyState(id=eid, kind="evader", x=p[0], y=p[1], vx=v[0], vy=v[1], radius=r)
                   for eid, p, v, r in zip(ev.ids, ev.pos.tolist(), ev.vel.tolist(), ev.radius.tolist())]
        bx = self._boxes
        bodies += [BodyState(id=bid, kind="box", x=p[0], y=p[1], vx=v[0], vy=v[1], radius=math.hypot(*h),
                             w=2 * h[0], h=2 * h[1])
                   for bid, p, v, h in zip(bx.ids, bx.pos.tolist(), bx.vel.tolist(), bx.half.tolist())]
        c = self.counters
        return WorldSnapshot(step=self.steps, t=self.t, bodies=tuple(bodies), commands_applied=c.commands_applied,
                             commands_rejected=c.commands_rejected, malformed=c.malformed)

    def battery(self, robot_id: str) -> float:
        """Charge of a robot's battery, fraction."""
        return float(self._robots.battery[self._robots.index[robot_id]])


def _limit(vel: np.ndarray, target: np.ndarray, max_speed: np.ndarray, max_dv: np.ndarray) -> np.ndarray:
    """Velocities ``(N, 2)`` moved towards ``target`` by at most ``max_dv`` and capped at ``max_speed``."""
    tn = np.hypot(target[:, 0], target[:, 1])
    target = target * np.minimum(1.0, max_speed / np.maximum(tn, 1e-300))[:, None]
    dv = target - vel
    dn = np.hypot(dv[:, 0], dv[:, 1])
    out = vel + dv * np.minimum(1.0, max_dv / np.maximum(dn, 1e-300))[:, None]
    # Contacts can push a body faster than it may drive; never command more.
    on = np.hypot(out[:, 0], out[:, 1])
    return out * np.minimum(1.0, max_speed / np.maximum(on, 1e-300))[:, None]
