"""Heavy boxes: floor friction that only enough robots pushing together overcome."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from schemas import decode
from schemas.scenario import BoxSpec, WorldSpec
from schemas.world import BodyRequest
from world_server import World
from world_server.physics import BodyRejected

BOX = BoxSpec(id="crate", x=10.0, y=5.0)  # 2 m square, 5 kg, friction 0.1: 4.9 N to move


def pushing(n: int, box: BoxSpec = BOX, seconds: float = 8.0, gap: float = 0.05) -> tuple[World, float]:
    """``n`` robots stand ``gap`` (m) behind the box's left face, spread along it, and drive at +x;
    returns the world and the box's travel (m)."""
    w = World(WorldSpec(width=40, height=10, boxes=(box,)), 0)
    for i in range(n):
        y = box.y - box.h / 2 + box.h * (i + 0.5) / n
        w.add_robot(BodyRequest(robot=f"r{i}", at=(box.x - box.w / 2 - 0.3 - gap, y)))
    x0 = w.box_position(box.id)[0]
    for _ in range(int(seconds / w.dt)):
        for rid in w.robot_ids:
            w.set_command(rid, 1.0, 0.0)
        w.step()
    return w, w.box_position(box.id)[0] - x0


@pytest.mark.parametrize("n", [1, 2])
def test_fewer_robots_than_the_friction_needs_do_not_move_the_box(n: int) -> None:
    w, moved = pushing(n)
    assert abs(moved) < 0.1  # the impact of arriving nudges it (it slides until friction wins), no more
    x = w.box_position("crate")[0]
    for _ in range(int(4.0 / w.dt)):  # pressing on, they never creep it along
        for rid in w.robot_ids:
            w.set_command(rid, 1.0, 0.0)
        w.step()
    assert w.box_position("crate")[0] == x


def test_three_robots_pushing_together_move_the_default_box() -> None:
    w, moved = pushing(3)
    assert moved > 2.0
    assert w.box_position("crate")[1] == pytest.approx(5.0, abs=1e-6)  # pushed along x, it slides along x


@pytest.mark.parametrize(("friction", "n", "moves"), [(0.05, 1, False), (0.05, 2, True), (0.25, 5, False)])
def test_how_many_robots_it_takes_follows_friction_times_weight(friction: float, n: int, moves: bool) -> None:
    # each robot pushes with at most 1 kg x 2 m/s^2 = 2 N; the box resists with friction x 5 kg x 9.81
    _, moved = pushing(n, BOX.model_copy(update={"friction": friction, "h": 0.7 * n}))
    assert (moved > 0.5) is moves


def test_a_box_stops_when_the_pushing_stops() -> None:
    w, moved = pushing(3, seconds=4.0)
    assert moved > 0.5
    for _ in range(int(2.0 / w.dt)):
        for rid in w.robot_ids:
            w.set_command(rid, 0.0, 0.0)
        w.step()
    x = w.box_position("crate")[0]
    for _ in range(60):
        w.step()
    assert w.box_position("crate")[0] == x
    snap = {b.id: b for b in w.snapshot().bodies}["crate"]
    assert (snap.vx, snap.vy) == (0.0, 0.0)


def test_a_box_is_sensed_as_a_target_and_blocks_range_rays() -> None:
    w = World(WorldSpec(width=40, height=10, rays=8, spawn_area=(5.5, 4.5, 6.5, 5.5), boxes=(BOX,)), 0)
    w.add_robot(BodyRequest(robot="r"))
    (s,) = w.sense(["r"])
    assert [(t.id, t.kind) for t in s.targets] == [("crate", "box")]
    assert (s.targets[0].x, s.targets[0].y) == (10.0, 5.0)
    assert s.rays[0] == pytest.approx(BOX.x - BOX.w / 2 - s.x, abs=1e-9)  # ray 0 points at +x, into the face
    assert decode(w.sense_encoded(["r"]).payloads[0]) == s.model_copy(update={"seq": s.seq + 1})


def test_a_body_can_be_asked_for_at_a_free_place_only() -> None:
    w = World(WorldSpec(width=20, height=10, boxes=(BOX,)), 0)
    assert w.add_robot(BodyRequest(robot="a", at=(2.0, 2.0))) == (2.0, 2.0)
    for taken in [(2.4, 2.0), (10.0, 5.0), (0.2, 5.0)]:  # on robot a, in the box, in the wall
        with pytest.raises(BodyRejected, match="not free"):
            w.add_robot(BodyRequest(robot="b", at=taken))


def test_robots_never_spawn_inside_a_box() -> None:
    w = World(WorldSpec(width=6, height=6, spawn_area=(0, 0, 6, 6), boxes=(BoxSpec(id="b", x=3, y=3, w=4, h=4),)), 1)
    for i in range(6):
        x, y = w.add_robot(BodyRequest(robot=f"r{i}"))
        assert max(abs(x - 3), abs(y - 3)) >= 2 + 0.3


def test_snapshot_lists_boxes_with_their_size() -> None:
    w = World(WorldSpec(boxes=(BoxSpec(id="b", x=5, y=6, w=2, h=1),)), 0)
    b = {b.id: b for b in w.snapshot().bodies}["b"]
    assert (b.kind, b.x, b.y, b.w, b.h) == ("box", 5.0, 6.0, 2.0, 1.0)
    assert b.radius == pytest.approx(math.hypot(1.0, 0.5))


@pytest.mark.parametrize(("spec", "needle"), [
    (dict(boxes=[dict(id="b", x=0.5, y=5)]), "does not fit"),
    (dict(boxes=[dict(id="b", x=5, y=5), dict(id="b", x=9, y=9)]), "duplicate"),
    (dict(evaders=[dict(id="b", x=2, y=2)], boxes=[dict(id="b", x=9, y=9)]), "duplicate"),
    (dict(boxes=[dict(id="b", x=5, y=5, mass=0)]), "mass"),
])
def test_bad_boxes_are_rejected_naming_the_problem(spec: dict, needle: str) -> None:
    with pytest.raises(ValidationError, match=needle):
        WorldSpec.model_validate(spec)
