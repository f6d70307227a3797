"""The world driver without a network: a fake transport, hostile input, rates, the loop's clock."""

from __future__ import annotations

import json
import os
import queue
import signal
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming
from schemas.codec import RemoteInputError, decode, encode
from schemas.scenario import WorldSpec
from schemas.world import BodyRequest, FaultInjection, Sensing, VelocityCommand, WorldEvent, WorldSnapshot
from world_server import World
from hwrom_net.eventlog import EventLog
from world_server.server import WorldDriver
from world_server.shard import SensingShard

K = Keys("t")


class FakePublisher:
    def __init__(self, key: str, sink: list) -> None:
        self.key, self.sink = key, sink

    def put(self, data: bytes) -> None:
        self.sink.append((self.key, data))


class FakeTransport:
    """Records declarations and puts; the driver only ever uses these methods."""

    def __init__(self) -> None:
        self.inbox: queue.Queue[Incoming] = queue.Queue()
        self.sent: list[tuple[str, bytes]] = []
        self.declared: list[tuple[str, str]] = []

    def subscribe(self, key: str, tag: str) -> None:
        self.declared.append(("sub", key))

    def watch_alive(self, key: str, tag: str) -> None:
        self.declared.append(("alive", key))

    def token(self, key: str) -> None:
        self.declared.append(("token", key))

    def queryable(self, key: str, tag: str) -> None:
        self.declared.append(("query", key))

    def reply(self, query: object, key: str, data: bytes) -> None:
        self.sent.append((key, data))

    def finish(self, query: object) -> None:
        self.sent.append(("finished", b""))

    def publisher(self, key: str, **kw) -> FakePublisher:
        return FakePublisher(key, self.sent)


@pytest.fixture
def rig(tmp_path: Path):
    world = World(WorldSpec(width=20, height=20, snapshot_hz=2.0, sensing_hz=20.0), 0)
    tr = FakeTransport()
    events = EventLog(tmp_path, "world", flush_each=True)
    driver = WorldDriver(world, tr, K, events)  # type: ignore[arg-type]
    driver.declare()
    yield driver, tr, tmp_path
    events.close()


def feed(driver: WorldDriver, tag: str, key: str, payload: bytes | None = None, alive: bool | None = None) -> None:
    driver.transport.inbox.put(Incoming(tag, key, payload, alive))
    driver.drain()


def test_declares_every_world_key(rig) -> None:
    _, tr, _ = rig
    assert set(tr.declared) == {("sub", K.cmd_all), ("sub", K.body_all), ("sub", K.fault_all),
                                ("alive", K.alive_all), ("token", K.world_alive), ("query", K.world_spec)}


def test_a_spec_query_is_answered_with_the_worlds_walls_and_obstacles(rig) -> None:
    driver, tr, _ = rig
    feed(driver, "spec", K.world_spec, None)
    assert tr.sent == [(K.world_spec, driver.world.spec.model_dump_json().encode()), ("finished", b"")]


def test_hostile_input_is_counted_and_dropped(rig) -> None:
    driver, tr, _ = rig
    feed(driver, "body", K.body("r1"), encode(BodyRequest(robot="r1")))
    bad = [
        ("cmd", K.cmd("r1"), b"\xff\xfe not json"),
        ("cmd", K.cmd("r1"), b'{"kind": "cmd", "robot": "r1"}'),  # schema-invalid
        ("cmd", K.cmd("r1"), encode(BodyRequest(robot="r1"))),  # wrong kind for the key
        ("cmd", K.cmd("r1"), encode(VelocityCommand(robot="r2", vx=0.1, vy=0.0))),  # id mismatch
        ("cmd", K.cmd("r1"), None),
        ("body", K.body("r9"), b"[]"),
        ("body", K.body("r9"), encode(BodyRequest(robot="r8"))),
        ("fault", K.fault("r1"), b"{}"),
        ("fault", K.fault("r1"), encode(VelocityCommand(robot="r1", vx=0, vy=0))),
        ("fault", K.fault("r1"), b'{"kind":"fault","robot":"r1","fault":"gravity"}'),
    ]
    for tag, key, payload in bad:
        feed(driver, tag, key, payload)
    feed(driver, "cmd", K.cmd("r1"), b'{"kind":"cmd","robot":"r1","vx":NaN,"vy":0}')
    feed(driver, "cmd", K.cmd("r1"), b'{"kind":"cmd","robot":"r1","vx":1e999,"vy":0}')
    c = driver.world.counters
    assert (c.malformed, c.commands_rejected, c.commands_applied) == (len(bad), 2, 0)
    assert driver.world.robot_ids == ["r1"]
    for _ in range(30):
        driver.world.step()
        driver.after_step()
    [snap] = [decode(d) for k, d in tr.sent if k == K.snapshot]
    assert isinstance(snap, WorldSnapshot)
    assert (snap.malformed, snap.commands_rejected) == (len(bad), 2)
    assert [(b.vx, b.vy) for b in snap.bodies] == [(0.0, 0.0)]  # nothing bad was applied


def test_commands_faults_and_liveliness_reach_the_world(rig) -> None:
    driver, tr, tmp = rig
    w = driver.world
    feed(driver, "body", K.body("r1"), encode(BodyRequest(robot="r1")))
    feed(driver, "body", K.body("r1"), encode(BodyRequest(robot="r1")))  # repeated: same body
    feed(driver, "cmd", K.cmd("r1"), encode(VelocityCommand(robot="r1", vx=0.5, vy=0.0)))
    assert w.counters.commands_applied == 1
    feed(driver, "fault", K.fault("r1"), encode(FaultInjection(robot="r1", fault="radio")))
    [ev] = [decode(d) for k, d in tr.sent if k == K.world_events]
    assert isinstance(ev, WorldEvent) and (ev.name, ev.subject, ev.detail["fault"]) == ("fault", "r1", "radio")
    feed(driver, "fault", K.fault("ghost"), encode(FaultInjection(robot="ghost", fault="radio")))
    feed(driver, "alive", K.alive("r1"), alive=False)
    assert w.present_robot_ids() == []
    feed(driver, "alive", K.alive("r1"), alive=True)
    assert w.present_robot_ids() == ["r1"]
    feed(driver, "alive", K.alive("nobody"), alive=False)  # no body: ignored
    names = [json.loads(line)["name"] for line in (tmp / "world.events.jsonl").read_text().splitlines()]
    assert names == ["robot_joined", "fault", "robot_gone"]


def test_sensing_and_snapshots_go_out_at_their_rates(rig) -> None:
    driver, tr, _ = rig
    for r in ("a", "b"):
        feed(driver, "body", K.body(r), encode(BodyRequest(robot=r)))
    feed(driver, "alive", K.alive("b"), alive=False)  # gone robots get no sensing
    for _ in range(60):  # one second
        driver.world.step()
        driver.after_step()
    sense = [decode(d) for k, d in tr.sent if k == K.sense("a")]
    assert len(sense) == 20 and all(isinstance(s, Sensing) and s.robot == "a" for s in sense)
    assert [s.seq for s in sense] == list(range(1, 21))
    assert not [k for k, _ in tr.sent if k == K.sense("b")]
    assert len([k for k, _ in tr.sent if k == K.snapshot]) == 2


class StepClock:
    """A manual clock: each reading advances by ``dt``; one jump of ``jump_s`` after ``jump_at`` readings."""

    def __init__(self, dt: float, stop: threading.Event, readings: int, jump_at: int = -1, jump_s: float = 0.0):
        self.t, self.dt, self.n, self.stop = 0.0, dt, 0, stop
        self.readings, self.jump_at, self.jump_s = readings, jump_at, jump_s

    def __call__(self) -> float:
        self.n += 1
        self.t += self.dt + (self.jump_s if self.n == self.jump_at else 0.0)
        if self.n >= self.readings:
            self.stop.set()
        return self.t


def test_loop_steps_in_time_and_drops_a_large_backlog(rig) -> None:
    driver, _, _ = rig
    stop = threading.Event()
    driver.run(stop, clock=StepClock(driver.world.dt, stop, readings=61))
    assert driver.world.steps == 60 and driver.late_steps_dropped == 0
    stop.clear()
    driver.run(stop, clock=StepClock(driver.world.dt, stop, readings=31, jump_at=10, jump_s=1.0))
    assert driver.late_steps_dropped >= 55  # a one-second stall is not replayed at full speed
    assert driver.world.steps < 60 + 30 + 4



@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tag=st.sampled_from(["cmd", "body", "fault"]),
       payload=st.one_of(st.binary(max_size=300),
                         st.dictionaries(st.sampled_from(["kind", "robot", "vx", "vy", "fault", "value", "motion"]),
                                         st.one_of(st.none(), st.floats(), st.text(max_size=8),
                                                   st.sampled_from(["cmd", "fault", "body_request", "r1",
                                                                    "radio"])),
                                         max_size=6).map(lambda d: json.dumps(d).encode())))
def test_any_payload_is_applied_or_counted_never_raised(rig, tag: str, payload: bytes) -> None:
    driver, _, _ = rig
    want_cls = {"cmd": VelocityCommand, "body": BodyRequest, "fault": FaultInjection}[tag]
    try:
        msg = decode(payload)
        well_formed = isinstance(msg, want_cls) and msg.robot == "r1"
    except RemoteInputError:
        well_formed = False
    before = driver.world.counters.malformed
    feed(driver, tag, {"cmd": K.cmd, "body": K.body, "fault": K.fault}[tag]("r1"), payload)  # never raises
    assert driver.world.counters.malformed - before == (0 if well_formed else 1)


def _drive_a_crowd(driver: WorldDriver, tr: FakeTransport, kill_shard_at: int | None = None) -> list[tuple[str, bytes]]:
    for i in range(12):
        feed(driver, "body", K.body(f"r{i}"), encode(BodyRequest(robot=f"r{i}")))
        feed(driver, "cmd", K.cmd(f"r{i}"), encode(VelocityCommand(robot=f"r{i}", vx=0.3 * (i % 3 - 1), vy=0.2)))
    feed(driver, "fault", K.fault("r3"), encode(FaultInjection(robot="r3", fault="sensor")))
    feed(driver, "alive", K.alive("r5"), alive=False)
    for step in range(30):
        if step == kill_shard_at:
            os.kill(driver.shard.pid, signal.SIGKILL)
            driver.shard._proc.join(10)
        driver.world.step()
        driver.after_step()
    prefix = K.sense("r0")[:-2]
    return [(k, d) for k, d in tr.sent if k.startswith(prefix)]


@pytest.mark.parametrize("kill_shard_at", [None, 13])
def test_a_driver_with_a_sensing_shard_publishes_the_same_bytes(tmp_path: Path, kill_shard_at: int | None) -> None:
    spec = WorldSpec(width=20, height=20, snapshot_hz=2.0, sensing_hz=20.0)
    sent = []
    for shard in (None, SensingShard(main_share=0.5)):
        tr = FakeTransport()
        events = EventLog(tmp_path / str(shard is None), "world", flush_each=True)
        driver = WorldDriver(World(spec, 0), tr, K, events, shard)  # type: ignore[arg-type]
        try:
            driver.declare()
            sent.append(_drive_a_crowd(driver, tr, kill_shard_at if shard else None))
        finally:
            events.close()
            if shard is not None:
                shard.close()
        if shard is not None:
            # A dead shard is dropped and the world senses in its own process.
            assert (driver.shard is None) == (kill_shard_at is not None)
    assert len(sent[0]) == 10 * 11 and sent[0] == sent[1]


def test_every_bodys_place_is_traced_into_the_events_file_at_its_rate(tmp_path: Path) -> None:
    for hz, traces in ((1.0, 2), (0.0, 0)):
        world = World(WorldSpec(width=20, height=20, trace_hz=hz, evaders=[{"id": "e1", "x": 5.0, "y": 5.0}]), 0)
        events = EventLog(tmp_path / str(hz), "world", flush_each=True)
        driver = WorldDriver(world, FakeTransport(), K, events)  # type: ignore[arg-type]
        driver.declare()
        feed(driver, "body", K.body("r1"), encode(BodyRequest(robot="r1", at=(2.0, 3.0))))
        for _ in range(120):  # two seconds
            world.step()
            driver.after_step()
        lines = [json.loads(x) for x in (tmp_path / str(hz) / "world.events.jsonl").read_text().splitlines()]
        trace = [e["data"] for e in lines if e["name"] == "trace"]
        assert len(trace) == traces, (hz, trace)
        if trace:  # read before the file is closed: each trace is on disk as it is taken
            assert trace[0]["step"] == 60 and trace[1]["t"] == pytest.approx(2.0)
            assert {b[0]: b[1] for b in trace[0]["bodies"]} == {"r1": "robot", "e1": "evader"}
            assert [b[2:] for b in trace[0]["bodies"] if b[0] == "r1"] == [[2.0, 3.0, 0.0, 0.0]]  # it did not move
        events.close()


def test_an_applied_fault_is_logged_in_words(rig, caplog) -> None:
    driver, _, _ = rig
    feed(driver, "body", K.body("movers-1"), encode(BodyRequest(robot="movers-1")))
    with caplog.at_level("INFO", logger="world_server.server"):
        feed(driver, "fault", K.fault("movers-1"), encode(FaultInjection(robot="movers-1", fault="partition",
                                                                         value=1.0)))
    assert "fault partition turned on for movers-1" in caplog.messages


def test_a_robot_that_starts_after_a_capture_hears_it_with_its_body(rig) -> None:
    # a robot started after a capture heard no event of it: given that evader's slot, it chased nothing
    driver, tr, _ = rig
    feed(driver, "body", K.body("r1"), encode(BodyRequest(robot="r1")))
    driver.publish_step_events([WorldEvent(t=3.0, name="capture", subject="e1", robots=("r1", "r2", "r3"),
                                           detail={"x": 4.0, "y": 5.0})])
    assert [decode(d).subject for k, d in tr.sent if k == K.world_events] == ["e1"]  # as it happens
    tr.sent.clear()
    feed(driver, "body", K.body("r9"), encode(BodyRequest(robot="r9")))
    [again] = [decode(d) for k, d in tr.sent if k == K.world_events]
    assert (again.name, again.subject, again.t, again.robots) == ("capture", "e1", 3.0, ("r1", "r2", "r3"))
    assert again.detail == {"x": 4.0, "y": 5.0, "again": 1.0}  # a listener can tell it from the first
