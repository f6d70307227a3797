"""A goal, an area, a spawn area or a box outside the world or inside an obstacle is one line naming the
field, at scenario load; not a task that times out 25 s later."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.cli.client import SocietyClient, TaskRefused
from hwrom.cli.main import app
from hwrom.cli.scenario import load
from hwrom_net.keys import Keys
from schemas import Task

runner = CliRunner()

WORLD = """
robots = 3
[world]
width = 20.0
height = 14.0
obstacles = [{ shape = "rect", x = 10.0, y = 7.0, w = 2.0, h = 5.0 }, { shape = "circle", x = 15.0, y = 3.0, r = 1.0 }]
"""
VISIT = '[[tasks]]\nid = "t1"\nkind = "visit"\nparams = {{ x = {x}, y = {y} }}\n'

BAD = [
    (VISIT.format(x=170, y=5), "field tasks.0.params.x, params.y: (170, 5) is outside the 20 x 14 m world"),
    (VISIT.format(x=10, y=5), "field tasks.0.params.x, params.y: (10, 5) is inside obstacle 0 (rect at (10, 7), "
                              "2 x 5 m)"),
    (VISIT.format(x=15.5, y=3), "field tasks.0.params.x, params.y: (15.5, 3) is inside obstacle 1 (circle at "
                                "(15, 3), r 1 m)"),
    ('[[tasks]]\nid = "s"\nkind = "sweep"\nparams = { x0 = 0, y0 = 0, x1 = 30, y1 = 10 }\n',
     "field tasks.0.params.x0, params.y0, params.x1, params.y1: the area [0, 0, 30, 10] is outside the 20 x 14 m "
     "world"),
    ('spawn_area = [1.0, 1.0, 25.0, 13.0]\n' + VISIT.format(x=3, y=3),
     "field world.spawn_area: the area [1, 1, 25, 13] is outside the 20 x 14 m world"),
    ('spawn_area = [9.5, 5.0, 10.5, 9.0]\n' + VISIT.format(x=3, y=3),
     "field world.spawn_area: the area [9.5, 5, 10.5, 9] lies inside obstacle 0 (rect at (10, 7), 2 x 5 m)"),
    ('boxes = [{ id = "crate", x = 11.0, y = 4.0 }]\n' + VISIT.format(x=3, y=3),
     "field world.boxes.0: a 2 x 2 m box at (11, 4) overlaps obstacle 0 (rect at (10, 7), 2 x 5 m)"),
    ('boxes = [{ id = "crate", x = 4.0, y = 3.0 }]\n[[tasks]]\nid = "m"\nkind = "transport"\n'
     'params = { box = "crate", gx = 19.5, gy = 3.0, pushers = 3 }\n',
     "field tasks.0.params.gx, params.gy: a 2 x 2 m box at (19.5, 3) is outside the 20 x 14 m world"),
]


@pytest.mark.parametrize("extra,message", BAD, ids=[m.split(":")[0] + str(i) for i, (_, m) in enumerate(BAD)])
def test_a_place_the_world_refuses_is_one_line_naming_the_field(tmp_path: Path, extra: str, message: str):
    world, _, tasks = (WORLD + extra).partition("[[tasks]]")
    if extra.startswith(("spawn_area", "boxes")):  # a [world] key: it goes under the [world] table
        head, _, rest = extra.partition("\n")
        world, tasks = WORLD + head + "\n", rest.split("[[tasks]]", 1)[1]
    f = tmp_path / "bad.toml"
    f.write_text(world + "[[tasks]]" + tasks)
    r = runner.invoke(app, ["up", "--scenario", str(f), "--runs-dir", str(tmp_path / "runs")])
    assert r.exit_code == 2
    assert r.output.strip() == f"error: {f}: {message}"
    assert not (tmp_path / "runs").exists()


def test_a_goal_on_an_obstacles_face_and_the_shipped_scenarios_are_accepted(tmp_path: Path):
    f = tmp_path / "ok.toml"
    f.write_text(WORLD + VISIT.format(x=11, y=7))  # the rect's right face: reachable
    assert load(f).tasks[0].params == {"x": 11, "y": 7}
    for name in ("visit", "sweep", "transport", "pursuit"):
        load(name)


class WorldTransport:
    """What SocietyClient uses of a Transport, with a world that answers its spec."""

    def __init__(self, spec_json: bytes) -> None:
        import queue

        self.inbox: queue.Queue = queue.Queue()
        self.puts: list[tuple[str, bytes]] = []
        self.spec_json = spec_json

    def subscribe(self, key: str, tag: str, **kw) -> None:
        pass

    def put(self, key: str, payload: bytes) -> None:
        self.puts.append((key, payload))

    def get(self, selector: str, timeout_s: float = 2.0) -> list:
        return [(selector, self.spec_json)] if selector.endswith("/world/spec") else []


def test_the_api_refuses_a_goal_in_the_running_worlds_obstacle_and_sends_nothing():
    world = load("visit").world
    t = WorldTransport(world.model_dump_json().encode())
    client = SocietyClient(t, Keys("demo"), "api")
    with pytest.raises(TaskRefused, match=r"^params.x, params.y: \(10, 5\) is inside obstacle 0 \(rect at \(10, 7\), "
                                          r"2 x 5 m\)$"):
        client.submit(Task(id="t1", kind="visit", params={"x": 10, "y": 5}))
    assert t.puts == [] and "t1" not in client.tracks
    client.submit(Task(id="t2", kind="visit", params={"x": 16, "y": 10}))
    assert len(t.puts) == 1
