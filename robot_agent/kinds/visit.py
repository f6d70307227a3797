"""``visit``: go to a waypoint (the spine's task kind)."""

from __future__ import annotations

from pydantic import Field

from schemas import Task

from .base import Coord, KindParams, Place, TaskKind


class VisitParams(KindParams):
    x: Coord
    y: Coord
    radius: float = Field(default=0.5, gt=0, le=1e3, allow_inf_nan=False)  #: arrival radius, m


class Visit(TaskKind):
    """Go to a waypoint: the spine's task kind."""

    name = "visit"
    skill = "visit"
    Params = VisitParams

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        p = self.params(task)
        return [(p.x, p.y)]

    def reach(self, task: Task) -> float:
        """The task's arrival radius: the body drives to the point, and when another body stands beside it
        (an idle robot parked there), getting no nearer within this counts as visited: with arrival alone
        (the controller's 0.15 m), two robots near one waypoint keep each other off it, and each holder
        gives up in turn and parks there for the next."""
        return self.params(task).radius

    def places(self, task: Task) -> tuple[Place, ...]:
        p = self.params(task)
        return (Place("params.x, params.y", p.x, p.y),)
