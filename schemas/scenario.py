"""Scenario files (TOML): the world, the robots and the tasks of one run."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ._base import IDENT_PATTERN, FiniteFloat, Frozen, PosFloat
from .robot import GRAVITY, Profile
from .task import Norms, Task
from .web import WebPolicy


class Rect(Frozen):
    """Axis-aligned static obstacle: centre and size, m."""

    shape: Literal["rect"] = "rect"
    x: FiniteFloat
    y: FiniteFloat
    w: PosFloat
    h: PosFloat


class Circle(Frozen):
    shape: Literal["circle"] = "circle"
    x: FiniteFloat
    y: FiniteFloat
    r: PosFloat


class EvaderSpec(Frozen):
    """An evader body with a fleeing policy (pursuit-evasion)."""

    id: str = Field(pattern=IDENT_PATTERN)
    x: FiniteFloat
    y: FiniteFloat
    max_speed: PosFloat = 1.5  #: m/s
    radius: PosFloat = 0.3
    flee_range: PosFloat = 6.0  #: m, pursuers closer than this are fled from


class BoxSpec(Frozen):
    """A heavy box on the floor (transport): axis-aligned, it slides but never turns.

    Floor friction resists it with ``friction * mass * 9.81`` N, static and
    sliding alike. A robot pushes with at most its mass (1 kg) times its
    ``max_accel``: 2 N by default, so the default box (4.9 N) moves only when
    three robots push together.
    """

    id: str = Field(pattern=IDENT_PATTERN)
    x: FiniteFloat  #: centre, m
    y: FiniteFloat
    w: PosFloat = 2.0  #: size along x, m (three robots of 0.3 m radius fit along a 2 m face)
    h: PosFloat = 2.0  #: size along y, m
    mass: PosFloat = 5.0  #: kg
    friction: PosFloat = Field(default=0.1, le=10.0)  #: floor friction coefficient

    def resisting_n(self) -> float:
        """Floor friction, N: the summed push it takes to move the box."""
        return self.friction * self.mass * GRAVITY


class WorldSpec(Frozen):
    """The arena is ``[0, width] x [0, height]`` metres, walled."""

    width: PosFloat = 40.0
    height: PosFloat = 30.0
    physics_hz: PosFloat = Field(default=60.0, le=1000.0)
    sensing_hz: PosFloat = Field(default=20.0, le=200.0)
    snapshot_hz: PosFloat = Field(default=2.0, le=60.0)
    #: the world writes every body's place to its events file this often (0: never): the run history's
    #: picture of the world, for replay and for a checker to see where the bodies were
    trace_hz: float = Field(default=5.0, ge=0.0, le=60.0, allow_inf_nan=False)
    rays: int = Field(default=8, ge=0, le=64)
    obstacles: tuple[Rect | Circle, ...] = ()
    evaders: tuple[EvaderSpec, ...] = ()
    boxes: tuple[BoxSpec, ...] = Field(default=(), max_length=64)
    #: robots appear at seeded free positions inside this box (x0, y0, x1, y1); None: whole arena
    spawn_area: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat] | None = None
    capture_radius: PosFloat = 1.5  #: m, pursuers this close surround an evader
    capture_count: int = Field(default=3, ge=1, le=16)
    #: each sensing lists at most this many neighbours, nearest first: bounds message size and the
    #: world's cost (serialising one neighbour costs about a fifth of a whole neighbour-less Sensing)
    max_neighbours: int = Field(default=8, ge=0, le=1000)

    @model_validator(mode="after")
    def _bodies_fit(self) -> "WorldSpec":
        seen: set[str] = set()
        for body in (*self.evaders, *self.boxes):
            if body.id in seen:
                raise ValueError(f"duplicate evader or box id {body.id!r}")
            seen.add(body.id)
        for b in self.boxes:
            if not (b.w / 2 <= b.x <= self.width - b.w / 2 and b.h / 2 <= b.y <= self.height - b.h / 2):
                raise ValueError(f"box {b.id!r} does not fit inside the {self.width:g} x {self.height:g} m arena")
        return self


class FailureDetection(Frozen):
    """How soon a silent leader is suspected: norms every robot of a society runs with, seconds.

    The society leader re-announces itself, and every team leader sends its team's state to its
    members, every ``heartbeat_s``; a follower or member that hears nothing from its leader for
    ``suspect_s`` suspects it (frozen, cut off, radio gone: its liveliness token lingers until the
    Zenoh lease ends) and elects a successor. A crash is seen sooner, when the token goes. The
    defaults are the core's (``robot_agent.core.ElectionTimes``).
    """

    heartbeat_s: float = Field(default=1.0, ge=0.01, le=60.0, allow_inf_nan=False)
    suspect_s: float = Field(default=3.0, gt=0.0, le=600.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _suspect_after_heartbeat(self) -> "FailureDetection":
        if not self.suspect_s > self.heartbeat_s:
            # a follower would suspect a live leader between two of its heartbeats
            raise ValueError(f"suspect_s: must exceed heartbeat_s ({self.heartbeat_s:g} s), "
                             f"got {self.suspect_s:g} s")
        return self


class Scenario(Frozen):
    """One run: ``hwrom up --scenario FILE`` validates this before starting any process."""

    name: str = "scenario"
    society: str = Field(default="default", pattern=IDENT_PATTERN)
    seed: int = 0
    timeout_s: PosFloat = 120.0
    robots: int = Field(default=6, ge=1, le=1000)
    #: the society's voters at most (its roster, docs/protocol.md): the first this many robot ids are the
    #: first roster; the other robots are members without a vote
    voters: int = Field(default=5, ge=1, le=15)
    profile: Profile = Profile()
    world: WorldSpec = WorldSpec()
    norms: Norms = Norms()
    #: ``[failure_detection]``: the heartbeat and suspicion timeout of team and society leaders
    failure_detection: FailureDetection = FailureDetection()
    tasks: tuple[Task, ...] = ()
    #: ``[web]``: the horizontal web between sibling team leaders (off unless ``enabled``)
    web: WebPolicy = WebPolicy()
    #: what a robot with nothing to do does: stand still, or roam the arena (to find evaders)
    idle: Literal["hold", "wander"] = "hold"

    @model_validator(mode="after")
    def _unique_task_ids(self) -> "Scenario":
        seen: set[str] = set()
        for t in self.tasks:
            if t.id in seen:
                raise ValueError(f"duplicate task id {t.id!r}")
            seen.add(t.id)
        return self
