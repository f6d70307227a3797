"""The body executor on a route, closed-loop with the real world physics (pymunk) in-process: progress
when a broken robot's body stands on a waypoint. Bounded in simulated time."""

from __future__ import annotations

from collections import Counter

import pytest

from robot_agent.body import BodyExecutor, Finished, ProgressNorms
from robot_agent.core.plugins import KindGuard
from robot_agent.kinds import DEFAULT_KINDS, kind_of
from schemas import CooperativeRobot, Interface, Task
from schemas.scenario import WorldSpec
from schemas.world import BodyRequest
from world_server import World

ME = CooperativeRobot(id="me", interface=Interface(key_prefix="hwrom/test/inbox/me"))
# One robot's leaf of a sweep: two lanes 2 m apart, from (1, 1) to (7, 1), then (7, 3) back to (1, 3).
SWEEP = Task(id="s", kind="sweep", reward=1.0, params={"x0": 0.0, "y0": 0.0, "x1": 8.0, "y1": 4.0, "lane_m": 2.0,
                                                       "max_area_alone": 64.0})


def drive(task: Task, dead_at: tuple[float, float], seconds: float = 60.0) -> tuple[Finished | None, BodyExecutor]:
    """``me`` starts at (1, 1) and does ``task`` alone; a body whose process is gone stands at ``dead_at``."""
    world = World(WorldSpec(width=12, height=8, rays=16), 0)
    world.add_robot(BodyRequest(robot="me", at=(1.0, 1.0)))
    world.add_robot(BodyRequest(robot="dead", at=dead_at))
    assert world.set_present("dead", False)
    body = BodyExecutor(ME, progress=ProgressNorms(stuck_s=4.0))
    assert body.execute(task) is None
    for step in range(int(seconds / world.dt)):
        if step % 3 == 0:
            (s,) = world.sense(["me"])
            out = body.step(s, {}, world.t)
            if out.velocity is not None:
                world.set_command("me", *out.velocity)
            if out.finished is not None:
                return out.finished, body
        world.step()
    return None, body


def test_a_sweep_passes_a_lane_end_a_broken_robot_stands_on() -> None:
    """A lane's spacing from a lane's end will do for a sweep: it goes on. Before, the holder got no nearer, gave up
    (``no progress``), and every next holder of the leaf did the same."""
    assert kind_of(SWEEP).waypoints(SWEEP)[1] == (7.0, 1.0)
    finished, body = drive(SWEEP, dead_at=(7.0, 1.0))
    assert finished is not None and finished.ok, finished
    assert body.stats["waypoint_near"] == 1 and body.stats["stuck"] == 0


def test_a_visit_does_not_pass_a_place_it_must_be_at() -> None:
    """A place to be at has no reach: blocked, the robot side-steps, then gives the task up with the reason."""
    visit = Task(id="v", kind="visit", reward=1.0, params={"x": 7.0, "y": 1.0})
    finished, body = drive(visit, dead_at=(7.0, 1.0))
    assert finished is not None and not finished.ok and "no progress" in finished.reason
    assert body.stats["waypoint_near"] == 0 and body.stats["stuck"] == 2


def test_a_visit_counts_within_its_radius_when_a_body_beside_the_point_keeps_it_off() -> None:
    """A body 0.56 m from the point (an idle robot parked there) keeps the holder 0.2 m off: within the visit's
    0.5 m radius, that counts as visited. Before, each holder gave up in turn and parked there for the next
    (a three-host test's waypoint was never visited)."""
    visit = Task(id="v", kind="visit", reward=1.0, params={"x": 7.0, "y": 1.0})
    finished, body = drive(visit, dead_at=(7.5, 0.75))
    assert finished is not None and finished.ok, finished
    assert body.stats["waypoint_near"] == 1 and body.stats["stuck"] == 0


class Reach(type(kind_of(SWEEP))):
    def __init__(self, value: object) -> None:
        self.value = value

    def reach(self, task: Task) -> float:
        if isinstance(self.value, Exception):
            raise self.value
        return self.value  # type: ignore[return-value]


@pytest.mark.parametrize(("value", "want", "errors"), [
    (1.0, 1.0, 0), (1e9, 4.0, 0), (float("inf"), 0.0, 0), (float("nan"), 0.0, 0), (-3.0, 0.0, 0),
    ("far", 0.0, 1), (RuntimeError("no"), 0.0, 1)])
def test_a_plug_ins_reach_is_bounded(value: object, want: float, errors: int) -> None:
    """A kind's reach cannot make a robot skip its route: at most the sensing range, 0 if not a finite
    non-negative number, and an error is counted."""
    stats: Counter[str] = Counter()
    guard = KindGuard(type(DEFAULT_KINDS)([Reach(value)]), "me", stats)
    assert guard.reach(SWEEP, 4.0) == want
    assert stats["kind_error.reach"] == errors
