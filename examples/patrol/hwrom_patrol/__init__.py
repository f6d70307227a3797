"""``patrol``: drive a round of waypoints in order, back to the first (an example task kind plug-in).

A kind is a :class:`robot_agent.kinds.TaskKind` subclass with a ``name``, a ``skill`` the robots'
profile lists, and a pydantic ``Params`` model; the robot's body drives the kind's ``waypoints``
and reports the task done at the last one. ``places`` lets ``hwrom`` refuse a round that leaves the
world or enters an obstacle before the task is accepted.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from robot_agent.kinds import Coord, KindParams, Place, TaskKind
from schemas import Task

#: the scenarios this package brings: ``hwrom up -s patrol``
SCENARIOS = Path(__file__).parent / "scenarios"
#: the nemeses it brings: ``hwrom chaos -s patrol --nemesis patrol-breakdown``
NEMESES = Path(__file__).parent / "nemeses"


class PatrolParams(KindParams):
    points: list[tuple[Coord, Coord]] = Field(min_length=2, max_length=32)  #: m, the round's corners
    rounds: int = Field(default=1, ge=1, le=10)


class Patrol(TaskKind):
    """Drive ``rounds`` times round ``points``, ending where it started."""

    name = "patrol"
    skill = "visit"  # every robot of the default profile can
    Params = PatrolParams

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        p = self.params(task)
        return [tuple(pt) for _ in range(p.rounds) for pt in p.points] + [tuple(p.points[0])]

    def places(self, task: Task) -> tuple[Place, ...]:
        p = self.params(task)
        return tuple(Place(f"params.points.{i}", x, y) for i, (x, y) in enumerate(p.points))
