"""A robot that starts after a capture: it hears the world's captures with its body, and a slot of a captured
evader is done at once, never chased. The agent and the world driver run on fake transports, no network."""

from __future__ import annotations

import queue
from pathlib import Path

import pytest

from hwrom_net.eventlog import EventLog
from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming
from robot_agent.agent import AgentOptions, RobotAgent
from robot_agent.simnet import make_profile
from schemas import Award, Norms, Task, decode, encode
from schemas.scenario import WorldSpec
from schemas.world import BodyRequest, WorldEvent
from world_server import World
from world_server.server import WorldDriver

K = Keys("t")


class FakeTransport:
    """What the agent and the world driver call; every put is recorded as (key, bytes)."""

    def __init__(self) -> None:
        self.inbox: queue.Queue[Incoming] = queue.Queue()
        self.sent: list[tuple[str, bytes]] = []

    def put(self, key: str, data: bytes) -> None:
        self.sent.append((key, data))

    def publisher(self, key: str, **kw) -> "FakeTransport._Pub":
        return FakeTransport._Pub(key, self.sent)

    def subscribe(self, *a, **kw) -> None: ...
    def watch_alive(self, *a, **kw) -> None: ...
    def token(self, *a, **kw) -> None: ...
    def queryable(self, *a, **kw) -> None: ...

    class _Pub:
        def __init__(self, key: str, sink: list) -> None:
            self.key, self.sink = key, sink

        def put(self, data: bytes) -> None:
            self.sink.append((self.key, data))


@pytest.fixture
def world(tmp_path: Path):
    """A world driver that has seen evader e1 captured by three robots at 3 s."""
    tr = FakeTransport()
    events = EventLog(tmp_path, "world")
    driver = WorldDriver(World(WorldSpec(width=20, height=20), 0), tr, K, events)  # type: ignore[arg-type]
    driver.declare()
    driver.publish_step_events([WorldEvent(t=3.0, name="capture", subject="e1", robots=("r1", "r2", "r3"))])
    yield driver, tr
    events.close()


def newcomer(driver: WorldDriver, wtr: FakeTransport, monkeypatch) -> tuple[RobotAgent, FakeTransport]:
    """A robot that starts now: it asks the world for its body and hears what the world says on its events key."""
    agent = RobotAgent(make_profile("r9", skills=frozenset({"capture"})), K, Norms(), AgentOptions())
    tr = FakeTransport()
    monkeypatch.setattr("robot_agent.agent.Transport", lambda net, **kw: tr)
    agent.open(None)  # type: ignore[arg-type]
    agent.core.start(0.0)
    agent.core.update_body((2.0, 2.0), 1.0, True, 0.0)
    agent._request_body()
    wtr.sent.clear()
    for key, data in tr.sent:
        if key == K.body("r9"):
            driver.transport.inbox.put(Incoming("body", key, data))
    driver.drain()
    for key, data in wtr.sent:
        if key == K.world_events:
            agent._handle(Incoming("world", key, data), 1.0)
    tr.sent.clear()
    return agent, tr


def slot_award(target: str) -> Award:
    slot = Task(id=f"capture-{target}.0", kind="encircle", reward=3.0, parent=f"capture-{target}", level=2,
                params={"target": target, "x": 5.0, "y": 5.0, "angle": 0.0})
    return Award(msg_id="m:1", sender="r1", term=1, team=f"capture-{target}", to="r9", auction_id="a1",
                 task=slot, price=3.0, norms=Norms())


def test_a_robot_started_after_a_capture_reports_that_evaders_slot_done_and_does_not_chase(world, monkeypatch):
    driver, wtr = world
    agent, tr = newcomer(driver, wtr, monkeypatch)
    agent._handle(Incoming("proto", K.inbox("r9"), encode(slot_award("e1"))), 1.5)
    out = [decode(d) for _, d in tr.sent]
    done = [m for m in out if m.kind == "done"]
    assert done and done[0].task_id == "capture-e1.0" and done[0].result == {"captured": "e1"}, out
    assert agent.body.task is None  # never handed to the body: nothing to chase
    assert not [k for k, _ in tr.sent if k == K.cmd("r9")]


def test_a_robot_started_after_a_capture_still_chases_an_evader_at_large(world, monkeypatch):
    driver, wtr = world
    agent, tr = newcomer(driver, wtr, monkeypatch)
    agent._handle(Incoming("proto", K.inbox("r9"), encode(slot_award("e2"))), 1.5)
    assert not [m for _, d in tr.sent if (m := decode(d)).kind == "done"]
    assert agent.body.task is not None and agent.body.task.id == "capture-e2.0"
