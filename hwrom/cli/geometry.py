"""Tasks and bodies against the world's geometry: a goal outside the walls or inside an obstacle is refused
before the task is accepted, at scenario load and by a client of a running society, not timed out later.

Each task kind says where its task sends a robot or a body (:meth:`TaskKind.places`); the world is a
``[0, width] x [0, height]`` m walled arena with rectangle (centre and size) and circle obstacles.
"""

from __future__ import annotations

import math

from robot_agent.kinds import Place, kind_of
from schemas import Task
from schemas.scenario import Circle, Rect, WorldSpec


def describe(ob: Rect | Circle, i: int) -> str:
    """``obstacle 0 (rect at (10, 7), 2 x 5 m)``: how an error names an obstacle."""
    if isinstance(ob, Rect):
        return f"obstacle {i} (rect at ({ob.x:g}, {ob.y:g}), {ob.w:g} x {ob.h:g} m)"
    return f"obstacle {i} (circle at ({ob.x:g}, {ob.y:g}), r {ob.r:g} m)"


def _overlaps(ob: Rect | Circle, x: float, y: float, hw: float, hh: float) -> bool:
    """Whether the rectangle centred at (x, y), half sizes hw, hh (0: a point), meets the obstacle's
    interior (touching its edge does not count: a goal on an obstacle's face is reachable)."""
    if isinstance(ob, Rect):
        return abs(x - ob.x) < ob.w / 2 + hw and abs(y - ob.y) < ob.h / 2 + hh
    dx = max(abs(x - ob.x) - hw, 0.0)
    dy = max(abs(y - ob.y) - hh, 0.0)
    return math.hypot(dx, dy) < ob.r


def _inside(ob: Rect | Circle, x0: float, y0: float, x1: float, y1: float) -> bool:
    """Whether the rectangle lies wholly inside the obstacle."""
    if isinstance(ob, Rect):
        return ob.x - ob.w / 2 <= x0 and x1 <= ob.x + ob.w / 2 and ob.y - ob.h / 2 <= y0 and y1 <= ob.y + ob.h / 2
    return all(math.hypot(cx - ob.x, cy - ob.y) <= ob.r for cx in (x0, x1) for cy in (y0, y1))


def check_place(place: Place, world: WorldSpec) -> None:
    """Raises: ValueError ``<field>: <why>`` if ``place`` leaves the world or (unless covered) meets an
    obstacle."""
    hw, hh = place.w / 2, place.h / 2
    x0, y0, x1, y1 = place.x - hw, place.y - hh, place.x + hw, place.y + hh
    what = (f"({place.x:g}, {place.y:g})" if not (hw or hh) else
            f"the area [{x0:g}, {y0:g}, {x1:g}, {y1:g}]" if place.covered else
            f"a {place.w:g} x {place.h:g} m box at ({place.x:g}, {place.y:g})")
    if x0 < 0 or y0 < 0 or x1 > world.width or y1 > world.height:
        raise ValueError(f"{place.field}: {what} is outside the {world.width:g} x {world.height:g} m world")
    for i, ob in enumerate(world.obstacles):
        if place.covered:
            if _inside(ob, x0, y0, x1, y1):
                raise ValueError(f"{place.field}: {what} lies inside {describe(ob, i)}")
        elif _overlaps(ob, place.x, place.y, hw, hh):
            verb = "is inside" if not (hw or hh) else "overlaps"
            raise ValueError(f"{place.field}: {what} {verb} {describe(ob, i)}")


def check_task(task: Task, world: WorldSpec) -> None:
    """Every place of ``task`` (by its kind) against ``world``.

    Raises:
        KeyError: the kind is not registered.
        ValueError: ``params...: <why>`` naming the field (bad params, or a place the world refuses).
    """
    for place in kind_of(task).places(task):
        check_place(place, world)


def check_world(world: WorldSpec) -> None:
    """The spawn area, the boxes and the evaders against the walls and the obstacles.

    Raises:
        ValueError: ``world.<field>: <why>``.
    """
    if world.spawn_area is not None:
        x0, y0, x1, y1 = world.spawn_area
        if not (x0 < x1 and y0 < y1):
            raise ValueError(f"world.spawn_area: [{x0:g}, {y0:g}, {x1:g}, {y1:g}] needs x0 < x1 and y0 < y1")
        check_place(Place("world.spawn_area", (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, covered=True), world)
    for i, b in enumerate(world.boxes):
        check_place(Place(f"world.boxes.{i}", b.x, b.y, b.w, b.h), world)
    for i, e in enumerate(world.evaders):
        check_place(Place(f"world.evaders.{i}", e.x, e.y), world)
