"""The paper's cooperative robot frame CR = <id_cr, Capability, Resource, Interface>.

One model describes an individual robot, a team leader and the society leader
alike (the paper's "conciseness"): the role a robot plays is a fact about the
organisation, not about its frame.
"""

from __future__ import annotations

from pydantic import Field

from ._base import PROTOCOL_VERSION, Fraction, Frozen, NonNegFloat, PosFloat, RobotId

#: kg, every robot body (and evader): contacts are symmetric, and a robot pushes with at most
#: this times its ``max_accel``
BODY_MASS_KG = 1.0
GRAVITY = 9.81  #: m/s^2, for floor friction only (the arena is seen from above)


class Motion(Frozen):
    """Moving ability of a robot body."""

    max_speed: PosFloat = 1.0  #: m/s
    max_accel: PosFloat = 2.0  #: m/s^2
    radius: PosFloat = 0.3  #: m, the body is a disc


class Capability(Frozen):
    """What the robot can do: move, sense, talk, organise, and its skills."""

    motion: Motion = Motion()
    sensing_range: PosFloat = 6.0  #: m, targets and range rays
    radio_range: PosFloat = 15.0  #: m, neighbours reported in sensing
    skills: frozenset[str] = frozenset({"visit", "sweep", "capture", "push"})
    organisation: Fraction = 0.5  #: ability to lead and decompose
    communication: Fraction = 0.5
    technical: Fraction = 0.5


class Resource(Frozen):
    """What the robot carries to do its job."""

    battery: Fraction = 1.0  #: state of charge at start
    battery_wh: PosFloat = 100.0  #: capacity
    payload_kg: NonNegFloat = 0.0


class Interface(Frozen):
    """How other cooperative robots reach this one."""

    key_prefix: str  #: e.g. ``hwrom/default/robot/r01``
    protocol_version: int = PROTOCOL_VERSION


class CooperativeRobot(Frozen):
    """CR = <id_cr, Capability, Resource, Interface>."""

    id: RobotId
    capability: Capability = Capability()
    resource: Resource = Resource()
    interface: Interface

    def leadership_score(self) -> float:
        """Competitive-bid score for leading: organisation, communication, technical."""
        c = self.capability
        return 0.5 * c.organisation + 0.3 * c.communication + 0.2 * c.technical


class Profile(Frozen):
    """A CR without its interface: what a user writes for a robot in a scenario file."""

    capability: Capability = Capability()
    resource: Resource = Resource()
    count: int = Field(default=1, ge=1, le=10_000)
