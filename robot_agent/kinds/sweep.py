"""``sweep``: cover a rectangle; a large one is split recursively, so big areas form deep organisations."""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from schemas import CooperativeRobot, Task

from .base import Coord, KindParams, Place, Plan, TaskKind, all_parallel, subtask_prefix

#: lanes one robot sweeps at most: a thinner or longer area is refused, never driven without end
MAX_LANES = 512
#: leaves (areas done alone) one sweep may decompose into
MAX_LEAVES = 4096


class SweepParams(KindParams):
    """Cover the rectangle [x0, x1] x [y0, y1] (m) with lanes ``lane_m`` apart."""

    x0: Coord
    y0: Coord
    x1: Coord
    y1: Coord
    lane_m: float = Field(default=2.0, gt=0.1, le=1e3, allow_inf_nan=False)
    #: an area up to this (m^2) is swept by one robot; a larger one is split
    max_area_alone: float = Field(default=64.0, gt=0, allow_inf_nan=False)
    #: parts per split: 2 (halves along the longer side) or 4 (quadrants)
    split: int = Field(default=4, ge=2, le=4)

    @model_validator(mode="after")
    def _ordered(self) -> "SweepParams":
        if self.x1 <= self.x0 or self.y1 <= self.y0:
            raise ValueError("needs x0 < x1 and y0 < y1")
        if self.split == 3:
            raise ValueError("split must be 2 or 4")
        w, h = self.x1 - self.x0, self.y1 - self.y0
        if w * h > self.max_area_alone * MAX_LEAVES:
            raise ValueError(f"an area of {w * h:.6g} m^2 splits into more than {MAX_LEAVES} parts of "
                             f"max_area_alone {self.max_area_alone:g} m^2")
        for split in (2, 4):  # a first decomposition and its re-decomposition (step 9) split differently
            lanes = leaf_lanes(w, h, self.max_area_alone, self.lane_m, split)
            if lanes > MAX_LANES:
                raise ValueError(f"its parts would need {lanes} lanes {self.lane_m:g} m apart; at most "
                                 f"{MAX_LANES} (wider lanes or a squarer area)")
        return self


def _fits(w: float, h: float, max_area: float) -> bool:
    return w * h <= max_area * (1 + 1e-9)  # halved floats round


def leaf_lanes(w: float, h: float, max_area: float, lane_m: float, split: int) -> int:
    """Lanes of the part one robot sweeps alone when a ``w`` x ``h`` m area is split ``split`` ways
    until a part is at most ``max_area`` m^2 (what :meth:`Sweep.plan` does; bounded by ``MAX_LEAVES``)."""
    while not _fits(w, h, max_area):
        if split == 4:
            w, h = w / 2, h / 2
        elif w >= h:
            w /= 2
        else:
            h /= 2
    return max(1, math.ceil(h / lane_m))


class Sweep(TaskKind):
    """Cover an area; a large one is split recursively, so big areas form deep organisations."""

    name = "sweep"
    skill = "sweep"
    Params = SweepParams

    def plan(self, task: Task, profile: CooperativeRobot, attempt: int = 0) -> Plan | None:
        p = self.params(task)
        if _fits(p.x1 - p.x0, p.y1 - p.y0, p.max_area_alone):
            return None
        xm, ym = (p.x0 + p.x1) / 2, (p.y0 + p.y1) / 2
        split = p.split if attempt % 2 == 0 else 6 - p.split  # a re-decomposition merges (4 -> 2) or splits
        prefix = subtask_prefix(task, attempt)
        if split == 4:
            rects = [(p.x0, p.y0, xm, ym), (xm, p.y0, p.x1, ym), (p.x0, ym, xm, p.y1), (xm, ym, p.x1, p.y1)]
        elif p.x1 - p.x0 >= p.y1 - p.y0:
            rects = [(p.x0, p.y0, xm, p.y1), (xm, p.y0, p.x1, p.y1)]
        else:
            rects = [(p.x0, p.y0, p.x1, ym), (p.x0, ym, p.x1, p.y1)]
        share = task.reward / len(rects)  # income by complexity: equal areas, equal shares
        subtasks = tuple(
            Task(id=f"{prefix}{i}", kind=self.name, reward=round(share, 6), parent=task.id, level=task.level + 1,
                 deadline_s=task.deadline_s,
                 params={**task.params, "x0": r[0], "y0": r[1], "x1": r[2], "y1": r[3]})
            for i, r in enumerate(rects, 1)
        )
        return Plan(subtasks, all_parallel(subtasks))

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        """A lawnmower path: lanes along x, ``lane_m`` apart, half a lane in from the edges."""
        p = self.params(task)
        lanes = max(1, math.ceil((p.y1 - p.y0) / p.lane_m))
        step = (p.y1 - p.y0) / lanes
        inset = min(step / 2, (p.x1 - p.x0) / 2)
        pts = []
        for i in range(lanes):
            y = p.y0 + step * (i + 0.5)
            ends = [(p.x0 + inset, y), (p.x1 - inset, y)]
            pts += ends if i % 2 == 0 else ends[::-1]
        return pts

    def places(self, task: Task) -> tuple[Place, ...]:
        p = self.params(task)
        return (Place("params.x0, params.y0, params.x1, params.y1", (p.x0 + p.x1) / 2, (p.y0 + p.y1) / 2,
                      p.x1 - p.x0, p.y1 - p.y0, covered=True),)

    def reach(self, task: Task) -> float:
        """One lane's spacing: a body standing on a lane's end keeps a robot about that far off (the
        controller's clearances), and the end is well within sensing range from there."""
        p = self.params(task)
        return (p.y1 - p.y0) / max(1, math.ceil((p.y1 - p.y0) / p.lane_m))

    def anchor(self, task: Task) -> tuple[float, float]:
        p = self.params(task)
        return ((p.x0 + p.x1) / 2, (p.y0 + p.y1) / 2)

