"""Transport: the push kinds' steering, closed-loop with the real world physics (pymunk) in-process.

Sensing runs at a third of the physics rate and commands act from the next
step, as in the world server. Everything is bounded in simulated time.
"""

from __future__ import annotations

import math

import pytest

from robot_agent.body import BodyExecutor
from robot_agent.kinds import PUSH_STAGE_M, Seen, kind_of, push_steer
from schemas import CooperativeRobot, Interface, Task
from schemas.scenario import BoxSpec, Scenario, WorldSpec
from schemas.world import BodyRequest
from world_server import World

from .helpers import sensing

BOX = BoxSpec(id="crate", x=8.0, y=6.0)  # needs three robots (4.9 N against 2 N each)


def robot(rid: str) -> CooperativeRobot:
    return CooperativeRobot(id=rid, interface=Interface(key_prefix=f"hwrom/test/inbox/{rid}"))


def transport(**params: object) -> Task:
    base = {"box": "crate", "x": BOX.x, "y": BOX.y, "gx": 18.0, "gy": 12.0}
    return Task(id="t", kind="transport", reward=30.0, params=base | params)


def run(task: Task, starts: list[tuple[float, float]], seconds: float = 90.0, box: BoxSpec = BOX,
        dead: tuple[tuple[float, float], ...] = (), idle: tuple[tuple[float, float], ...] = (),
        ) -> tuple[World, list[Task], float | None]:
    """Robots at ``starts`` each do one push slot of ``task`` (by the plan's order) with the agent's own
    body executor; bodies of robots whose process is gone stand at ``dead`` and idle robots (their own
    body executors, holding nothing) at ``idle``. Returns the world, the slots still not done, and the
    simulated time when all were done (None if not)."""
    world = World(WorldSpec(width=30, height=20, rays=16, boxes=(box,)), 0)
    plan = kind_of(task).plan(task, robot("lead"))
    slots = list(plan.subtasks) if plan is not None else [task]
    bodies: dict[str, tuple[Task | None, BodyExecutor]] = {}
    for i, (x, y) in enumerate(starts):
        rid = f"r{i}"
        world.add_robot(BodyRequest(robot=rid, at=(x, y)))
        body = BodyExecutor(robot(rid))
        assert body.execute(slots[i]) is None
        bodies[rid] = (slots[i], body)
    for i, at in enumerate(dead):
        world.add_robot(BodyRequest(robot=f"dead{i}", at=at))
        assert world.set_present(f"dead{i}", False)
    for i, at in enumerate(idle):
        world.add_robot(BodyRequest(robot=f"idle{i}", at=at))
        bodies[f"idle{i}"] = (None, BodyExecutor(robot(f"idle{i}")))
    done: set[str] = set()
    for step in range(int(seconds / world.dt)):
        if step % 3 == 0:
            for s in world.sense(list(bodies)):
                sub, body = bodies[s.robot]
                out = body.step(s, {}, world.t)
                if out.velocity is not None:
                    world.set_command(s.robot, *out.velocity)
                if out.finished is not None:
                    assert out.finished.ok and sub is not None, out.finished
                    done.add(sub.id)
            if len(done) == len(slots):
                return world, [], world.t
        world.step()
    return world, [t for t in slots if t.id not in done], None


STARTS = [(3.0, 3.0), (3.0, 9.0), (5.0, 14.0)]  # scattered, two of them beside or beyond the box's rear


def test_three_pushers_deliver_the_box_along_two_legs() -> None:
    world, left, t = run(transport(), STARTS)
    assert left == [] and t is not None
    bx, by = world.box_position("crate")
    assert math.hypot(bx - 18.0, by - 12.0) <= 0.5 + 0.15  # the tolerance, plus the slide after the last push


def test_two_pushers_cannot_move_a_box_that_needs_three() -> None:
    world, left, t = run(transport(pushers=2), STARTS[:2], seconds=25.0)
    assert t is None and len(left) == 2
    bx, by = world.box_position("crate")
    assert math.hypot(bx - BOX.x, by - BOX.y) < 0.3  # pressed on, never carried off


def test_a_lone_pusher_moves_a_light_box_by_itself() -> None:
    light = BOX.model_copy(update={"friction": 0.02})  # 0.98 N: one robot's 2 N is enough
    task = transport(pushers=1, gx=14.0, gy=6.0)
    assert kind_of(task).plan(task, robot("lead")) is None  # step 3: it does it alone
    world, left, t = run(task, STARTS[:1], seconds=60.0, box=light)
    assert t is not None and abs(world.box_position("crate")[0] - 14.0) <= 0.65


def test_a_pusher_waits_behind_its_slot_until_the_whole_team_is_there() -> None:
    p = kind_of(transport()).params(transport())
    box = Seen(BOX.x, BOX.y)
    stage = [push_steer(p, k, sensing(0.0, 0.0), box, 0.3).goal for k in range(3)]
    x_stage = BOX.x - BOX.w / 2 - 0.3 - PUSH_STAGE_M
    assert stage == [pytest.approx((x_stage, BOX.y + off)) for off in (-2 / 3, 0.0, 2 / 3)]
    alone = push_steer(p, 1, sensing(*stage[1], stage[0]), box, 0.3)
    assert alone.goal == pytest.approx(stage[1]) and alone.velocity is None  # two of three: wait
    go = push_steer(p, 1, sensing(*stage[1], stage[0], stage[2]), box, 0.3)
    assert go.goal is None and go.velocity[0] > 0 and abs(go.velocity[1]) < 1e-9  # all three: push along +x
    assert not go.avoid  # into contact, shoulder to shoulder


def test_the_second_leg_pushes_along_y_and_arrival_is_done() -> None:
    p = kind_of(transport()).params(transport())
    on_x = Seen(18.1, 6.0)  # within half the tolerance along x: the y leg
    goal = push_steer(p, 0, sensing(0.0, 0.0), on_x, 0.3).goal
    assert goal[1] == pytest.approx(6.0 - BOX.h / 2 - 0.3 - PUSH_STAGE_M)  # below the box, to push it up
    assert push_steer(p, 0, sensing(0.0, 0.0), Seen(18.2, 11.7), 0.3).done


@pytest.mark.parametrize(("params", "field"), [
    ({"pushers": 0}, "pushers"), ({"gx": math.inf}, "gx"), ({"box": ""}, "box"), ({"tolerance_m": 0.0}, "tolerance_m"),
])
def test_bad_transport_params_name_the_field(params: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"params.{field}"):
        kind_of(transport()).params(transport(**params))


def test_a_scenario_task_gets_the_box_place_and_size_from_the_world() -> None:
    task = Task(id="t", kind="transport", reward=1.0, params={"box": "crate", "gx": 1.0, "gy": 2.0})
    sc = Scenario(world=WorldSpec(boxes=(BOX.model_copy(update={"w": 3.0}),)), tasks=(task,))
    done = kind_of(task).complete(task, sc)
    assert {k: done.params[k] for k in ("x", "y", "w", "h")} == {"x": 8.0, "y": 6.0, "w": 3.0, "h": 2.0}
    with pytest.raises(ValueError, match="params.box: no box 'crate'"):
        kind_of(task).complete(task, Scenario(tasks=(task,)))
    for pushers, why in [(2, "2 robots push 4 N at most, box crate needs more than 4.9"),
                         (6, "6 robots of radius 0.3 m do not fit along the 2 m face"),
                         (4, "4 robots of radius 0.3 m do not fit")]:
        bad = task.model_copy(update={"params": task.params | {"pushers": pushers}})
        with pytest.raises(ValueError, match=f"params.pushers: {why}"):
            kind_of(bad).complete(bad, sc)
    wide = Scenario(robots=2, world=WorldSpec(boxes=(BOX.model_copy(update={"w": 3.0, "h": 3.0}),)), tasks=(task,))
    with pytest.raises(ValueError, match="params.pushers: 3 pushers, but the scenario has 2 robots"):
        kind_of(task).complete(task, wide)


CHEST = BoxSpec(id="chest", x=10.0, y=14.0, w=1.5, h=1.5, mass=3.0, friction=0.1)  # the transport scenario's


def test_after_the_first_leg_the_pushers_round_the_corner_in_file_and_push_the_second() -> None:
    """The y leg's slots run the other way from the x leg's face: the pusher nearest the new face leads to
    its far end. Before, the one behind had to get past it and both waited for good (the scenario's chest
    stopped after its x leg in every real run)."""
    chest = Task(id="t", kind="transport", reward=40.0, params={
        "box": "chest", "x": CHEST.x, "y": CHEST.y, "w": CHEST.w, "h": CHEST.h, "gx": 22.0, "gy": 16.0,
        "pushers": 2})
    world, left, t = run(chest, [(3.0, 3.0), (3.0, 9.0)], seconds=120.0, box=CHEST)
    assert left == [] and t is not None
    bx, by = world.box_position("chest")
    assert math.hypot(bx - 22.0, by - 16.0) <= 0.5 + 0.15


def stage_of(task: Task, slot: int) -> tuple[float, float]:
    p = kind_of(task).params(task)
    return push_steer(p, slot, sensing(0.0, 0.0), Seen(p.x, p.y), 0.3).goal


@pytest.mark.parametrize("where", ["stage", "face"])
def test_a_broken_robot_on_a_slot_is_pushed_through_by_its_next_holder(where: str) -> None:
    """A killed pusher's body stays where it stood (waiting on its stage, or pressing on the face): the
    slot's next holder waits behind it and the team pushes the box through it. Before, the world braked
    an undriven body as hard as a robot drives, so the box never moved and the scenario timed out."""
    task = transport()
    x, y = stage_of(task, 1)
    at = (x, y) if where == "stage" else (x + PUSH_STAGE_M - 0.06, y)  # touching the face, less the spawn margin
    world, left, t = run(task, STARTS, dead=(at,))
    assert left == [] and t is not None
    bx, by = world.box_position("crate")
    assert math.hypot(bx - 18.0, by - 12.0) <= 0.5 + 0.15


def test_an_idle_robot_on_a_slot_clears_it() -> None:
    """A robot released from a slot (or resumed there) that holds nothing moves away from the box
    instead of standing where the slot's next holder must."""
    task = transport()
    world, left, t = run(task, STARTS, idle=(stage_of(task, 1),))
    assert left == [] and t is not None
    ix, iy = next((b.x, b.y) for b in world.snapshot().bodies if b.id == "idle0")
    assert math.hypot(ix - BOX.x, iy - BOX.y) > 3.0
