"""Messages between the world server and robot bodies: sensing, commands, faults, snapshots."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from ._base import PROTOCOL_VERSION, FiniteFloat, Fraction, Frozen, NonNegFloat, RobotId
from .robot import Motion


class Neighbour(Frozen):
    """Another robot within radio range."""

    id: RobotId
    x: FiniteFloat
    y: FiniteFloat
    vx: FiniteFloat = 0.0
    vy: FiniteFloat = 0.0


class Target(Frozen):
    """A non-robot body within sensing range (an evader, a box)."""

    id: str
    kind: str
    x: FiniteFloat
    y: FiniteFloat
    vx: FiniteFloat = 0.0
    vy: FiniteFloat = 0.0


class Sensing(Frozen):
    """What one robot senses, published by the world at a fixed rate.

    Range rays are cast in the world frame: ray ``i`` points at angle
    ``2*pi*i/len(rays)``; each value is the free distance in metres, capped at
    ``ray_max`` (m). A sensor fault makes ``sensor_ok`` false and the values noisy.
    """

    kind: Literal["sensing"] = "sensing"
    v: int = PROTOCOL_VERSION
    robot: RobotId
    seq: int = Field(ge=0)
    t: NonNegFloat  #: world time, s
    x: FiniteFloat
    y: FiniteFloat
    theta: FiniteFloat = 0.0  #: rad
    vx: FiniteFloat = 0.0
    vy: FiniteFloat = 0.0
    battery: Fraction = 1.0
    actuator_ok: bool = True
    sensor_ok: bool = True
    radio_ok: bool = True
    neighbours: tuple[Neighbour, ...] = ()
    targets: tuple[Target, ...] = ()
    rays: tuple[NonNegFloat, ...] = ()
    ray_max: NonNegFloat = 0.0


class VelocityCommand(Frozen):
    """Target velocity for a robot body in the world frame, m/s.

    Values are plain floats on the wire on purpose: the world server, not the
    codec, rejects non-finite or out-of-range commands and counts them.
    """

    kind: Literal["cmd"] = "cmd"
    v: int = PROTOCOL_VERSION
    robot: RobotId
    seq: int = Field(default=0, ge=0)
    vx: float
    vy: float


class BodyRequest(Frozen):
    """A robot asks the world for a body; repeated until sensing arrives."""

    kind: Literal["body_request"] = "body_request"
    v: int = PROTOCOL_VERSION
    robot: RobotId
    motion: Motion = Motion()
    sensing_range: FiniteFloat = 6.0
    radio_range: FiniteFloat = 15.0
    battery: Fraction = 1.0
    #: where the body should start (m); None: a seeded free place in the world's spawn area
    at: tuple[FiniteFloat, FiniteFloat] | None = None


#: the highest radio group a partition names (group 0: every robot not partitioned)
MAX_RADIO_GROUP = 1000


def radio_group(value: float | None) -> int | None:
    """The radio group a partition's ``value`` puts its robot in (None: group 1), or None if ``value`` names
    none (not a whole number 1..MAX_RADIO_GROUP)."""
    v = 1.0 if value is None else value
    return int(v) if v == int(v) and 1 <= v <= MAX_RADIO_GROUP else None


def partition_group(active: bool, value: float | None) -> int | None:
    """The radio group a partition fault puts its robot in: ``radio_group(value)`` when ``active``, group 0
    (everybody not partitioned) when not; None if ``value`` names no group."""
    return radio_group(value) if active else 0


class FaultInjection(Frozen):
    """Turn a fault on or off for one robot body."""

    kind: Literal["fault"] = "fault"
    v: int = PROTOCOL_VERSION
    robot: RobotId
    fault: Literal["actuator", "sensor", "battery", "radio", "partition"]
    active: bool = True
    #: battery: level to drain to (fraction); sensor: noise std-dev (m); partition: the radio group (1, 2, ...)
    value: FiniteFloat | None = None


class BodyState(Frozen):
    id: str
    kind: Literal["robot", "evader", "box"]
    x: FiniteFloat
    y: FiniteFloat
    vx: FiniteFloat = 0.0
    vy: FiniteFloat = 0.0
    radius: FiniteFloat = 0.3  #: m; a box gives half its diagonal
    w: FiniteFloat = 0.0  #: m, a box's size along x (0 for a disc)
    h: FiniteFloat = 0.0  #: m, a box's size along y


class WorldSnapshot(Frozen):
    """Low-rate view of every body, for viewers and tests."""

    kind: Literal["snapshot"] = "snapshot"
    v: int = PROTOCOL_VERSION
    step: int = Field(ge=0)
    t: NonNegFloat
    bodies: tuple[BodyState, ...] = ()
    commands_applied: int = 0
    commands_rejected: int = 0
    malformed: int = 0


class WorldEvent(Frozen):
    """Something the world decided: a capture, a box delivered, a fault applied."""

    kind: Literal["world_event"] = "world_event"
    v: int = PROTOCOL_VERSION
    t: NonNegFloat
    name: str
    subject: str
    robots: tuple[RobotId, ...] = ()
    detail: dict[str, float | str] = Field(default_factory=dict)
