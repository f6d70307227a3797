"""The world's fast wire paths decode to exactly what the pydantic paths build and reject."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from pydantic import ValidationError

import world_server.server as server_mod
from hwrom_net.keys import Keys
from hwrom_net.transport import Incoming
from schemas.codec import RemoteInputError, decode, encode
from schemas.scenario import EvaderSpec, WorldSpec
from schemas.world import BodyRequest, FaultInjection, VelocityCommand
from world_server import World, kernels, sensing, wire
from world_server.bench import bench_spec
from hwrom_net.eventlog import EventLog
from world_server.server import WorldDriver

from .test_world_driver import FakeTransport

K = Keys("t")

# --- Sensing ------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
#: Magnitudes that exercise every float spelling: tiny, subnormal, huge, negative zero.
spiky = st.one_of(finite, st.sampled_from([0.0, -0.0, 1e-5, 1.5e-7, 5e-324, 1e16, 1.7976931348623157e308, 0.1]))
nonneg = st.one_of(st.floats(min_value=0.0, allow_nan=False, allow_infinity=False),
                   st.sampled_from([0.0, 1e-5, 5e-324, 1e16]))


@st.composite
def sensing_inputs(draw):
    n_all = draw(st.integers(1, 7))
    n_rays = draw(st.integers(0, 9))
    n_ev = draw(st.integers(0, 3))
    rows = np.asarray(draw(st.lists(st.integers(0, n_all - 1), min_size=0, max_size=n_all, unique=True)),
                      dtype=np.intp)
    n = len(rows)
    arr = lambda shape, el=spiky: np.asarray(draw(st.lists(el, min_size=int(np.prod(shape)),  # noqa: E731
                                                            max_size=int(np.prod(shape)))),
                                             dtype=np.float64).reshape(shape)
    heard_lists = [draw(st.lists(st.integers(0, n_all - 1), max_size=4)) for _ in range(n)]
    indptr = np.zeros(n + 1, dtype=np.intp)
    np.cumsum([len(h) for h in heard_lists], out=indptr[1:])
    heard = np.asarray([j for h in heard_lists for j in h], dtype=np.intp)
    ids = [f"r{i}" if i % 2 else f"Bot_{i}.x-{i}" for i in range(n_all)]
    return dict(
        t=draw(nonneg), rows=rows, ids=ids,
        seq=np.asarray(draw(st.lists(st.integers(0, 2**62), min_size=n_all, max_size=n_all)), dtype=np.int64),
        pose=arr((n, 2)), vel=arr((n_all, 2)), battery=arr((n_all,)),
        actuator_ok=np.asarray(draw(st.lists(st.booleans(), min_size=n_all, max_size=n_all)), dtype=bool),
        sensor_ok=np.asarray(draw(st.lists(st.booleans(), min_size=n_all, max_size=n_all)), dtype=bool),
        radio_ok=np.asarray(draw(st.lists(st.booleans(), min_size=n_all, max_size=n_all)), dtype=bool),
        rays=arr((n, n_rays), nonneg), ray_max=arr((n_all,), nonneg), neighbours=(indptr, heard),
        all_pos=arr((n_all, 2)),
        targets=[sorted(draw(st.sets(st.integers(0, n_ev - 1), max_size=n_ev))) if n_ev else [] for _ in range(n)],
        target_ids=[f"e{k}" for k in range(n_ev)], target_pos=arr((n_ev, 2)), target_vel=arr((n_ev, 2)))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(kw=sensing_inputs())
def test_fast_sensing_decodes_to_the_validated_model(kw) -> None:
    slow = sensing.build_sensing(**kw, validate=True)
    # Both encoders: the compiled assembler (when numba is there) and the Python one.
    for compiled in sorted({False, kernels.AVAILABLE}):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(kernels, "AVAILABLE", compiled)
            fast = wire.encode_sensing(**kw)
        assert fast.robots == [s.robot for s in slow]
        assert [decode(p) for p in fast.payloads] == slow
        # Same serializer for the floats, same field order: today the bytes are identical too.
        assert fast.payloads == [encode(s) for s in slow]
        assert fast.neighbours == sum(len(s.neighbours) for s in slow)


@pytest.mark.parametrize("field,where", [("pose", (0, 0)), ("vel", (1, 1)), ("all_pos", (2, 0)), ("rays", (0, 3)),
                                         ("target_pos", (0, 1)), ("battery", (1,)), ("ray_max", (0,))])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_sensing_is_never_emitted(field: str, where: tuple, bad: float) -> None:
    kw = dict(t=1.0, rows=np.array([0, 1, 2]), ids=["a", "b", "c"], seq=np.zeros(3, dtype=np.int64),
              pose=np.ones((3, 2)), vel=np.ones((3, 2)), battery=np.ones(3), actuator_ok=np.ones(3, bool),
              sensor_ok=np.ones(3, bool), radio_ok=np.ones(3, bool), rays=np.ones((3, 8)), ray_max=np.full(3, 6.0),
              neighbours=(np.array([0, 2, 3, 4]), np.array([1, 2, 0, 1])), all_pos=np.ones((3, 2)),
              targets=[[0], [], [0]], target_ids=["e1"], target_pos=np.ones((1, 2)), target_vel=np.zeros((1, 2)))
    kw[field] = kw[field].copy()
    kw[field][where] = bad
    try:
        slow = sensing.build_sensing(**kw, validate=True)
    except ValidationError:
        with pytest.raises(ValidationError):
            wire.encode_sensing(**kw)
        return
    # Only the battery gets here: it is clipped into [0, 1] first (+-inf read as full or empty) on both paths.
    assert field == "battery" and not math.isnan(bad)
    fast = wire.encode_sensing(**kw)
    assert [decode(p) for p in fast.payloads] == slow
    assert not any(w in p for p in fast.payloads for w in (b"NaN", b"Infinity", b"null"))


def _faulty_world(seed: int, n: int = 100) -> World:
    spec = bench_spec(n, seed).model_copy(update={"evaders": (EvaderSpec(id="e1", x=5.0, y=5.0),
                                                              EvaderSpec(id="e2", x=12.0, y=9.0))})
    w = World(spec, seed)
    for i in range(n):
        w.add_robot(BodyRequest(robot=f"r{i:04d}"))
    w.apply_fault(FaultInjection(robot="r0003", fault="sensor", value=0.3))
    w.apply_fault(FaultInjection(robot="r0004", fault="radio"))
    w.apply_fault(FaultInjection(robot="r0005", fault="battery", value=0.0))
    w.set_present("r0006", False)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        for rid in w.robot_ids:
            w.set_command(rid, *rng.uniform(-1, 1, 2))
        w.step()
    return w


@pytest.mark.parametrize("seed", [0, 1])
def test_bench_world_fast_sensing_equals_the_validated_models(seed: int) -> None:
    a, b = _faulty_world(seed), _faulty_world(seed)
    for _ in range(3):  # seq advances and noise is drawn the same way on both paths
        ids = a.present_robot_ids()
        fast, slow = a.sense_encoded(ids), b.sense(ids, validate=True)
        assert [decode(p) for p in fast.payloads] == slow
        assert fast.payloads == [encode(s) for s in slow]
        assert any(s.targets for s in slow) and any(not s.sensor_ok for s in slow)
        a.step(), b.step()


# --- VelocityCommand -----------------------------------------------------------------

def _decoded_or_none(payload: bytes):
    """What the pydantic path makes of a cmd payload: (robot, vx, vy) of a command, else None."""
    try:
        msg = decode(payload)
    except RemoteInputError:
        return None
    return (msg.robot, msg.vx, msg.vy) if isinstance(msg, VelocityCommand) else None


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return a[0] == b[0] and all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a[1:], b[1:])) \
        and all(math.copysign(1, x) == math.copysign(1, y) for x, y in zip(a[1:], b[1:]))


@settings(max_examples=400, deadline=None, derandomize=True)
@given(vx=st.floats(width=64), vy=st.floats(width=64), seq=st.integers(0, 2**64),
       robot=st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", fullmatch=True))
def test_canonical_commands_take_the_fast_path_with_pydantics_values(vx, vy, seq, robot) -> None:
    raw = encode(VelocityCommand(robot=robot, seq=seq, vx=vx, vy=vy))
    got = wire.parse_command(raw)
    want = _decoded_or_none(raw)
    if got is not None:
        assert _same(got, want)
    if math.isfinite(vx) and math.isfinite(vy) and seq < 10**18:
        assert got is not None  # what robots send is the fast path


number_text = st.one_of(
    st.from_regex(r"-?(0|[1-9][0-9]{0,25})(\.[0-9]{0,25})?([eE][+-]?[0-9]{0,4})?", fullmatch=True),
    st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999", "-0", "0", "-0.0", "01", "1.", ".5", "+1", "1e",
                     "true", "null", '"1.5"', "[]", "1_0", "0x10", "1 ", " 1"]),
    st.floats().map(repr))


@settings(max_examples=400, deadline=None, derandomize=True)
@given(vx=number_text, vy=number_text, seq=st.sampled_from(["0", "5", "-1", "1.0", "01", "true", '"3"', "1e2",
                                                             "9" * 19, "9" * 30]),
       robot=st.sampled_from(["r1", "R-2.x_", "1", "", "-r", "r/1", "r*", "r\\u0031", "é", "a" * 64, "a" * 65]),
       v=st.sampled_from(["1", "2", "1.0"]), tail=st.sampled_from(["", " ", ',"x":1', "\n"]))
def test_fast_command_parse_never_differs_from_pydantic(vx, vy, seq, robot, v, tail) -> None:
    raw = ('{"kind":"cmd","v":%s,"robot":"%s","seq":%s,"vx":%s,"vy":%s%s}' % (v, robot, seq, vx, vy, tail)).encode()
    got = wire.parse_command(raw)
    if got is not None:
        assert _same(got, _decoded_or_none(raw)), raw
    assert _same(wire.decode_command(raw) if _decoded_or_none(raw) else None, _decoded_or_none(raw))


@settings(max_examples=400, deadline=None, derandomize=True)
@given(base=st.floats(-5, 5), pos=st.integers(0, 200), byte=st.integers(0, 255),
       op=st.sampled_from(["replace", "insert", "delete"]))
def test_mutated_commands_are_parsed_like_pydantic(base: float, pos: int, byte: int, op: str) -> None:
    raw = bytearray(encode(VelocityCommand(robot="r1", seq=7, vx=base, vy=-base)))
    pos %= len(raw)
    if op == "replace":
        raw[pos] = byte
    elif op == "insert":
        raw.insert(pos, byte)
    else:
        del raw[pos]
    raw = bytes(raw)
    got = wire.parse_command(raw)
    if got is not None:
        assert _same(got, _decoded_or_none(raw)), raw


def _hostile_payloads() -> list[tuple[str, str, bytes | None]]:
    """Every payload of test_world_driver's bad-input tests, plus commands the world must judge."""
    return [
        ("cmd", K.cmd("r1"), b"\xff\xfe not json"),
        ("cmd", K.cmd("r1"), b'{"kind": "cmd", "robot": "r1"}'),
        ("cmd", K.cmd("r1"), encode(BodyRequest(robot="r1"))),
        ("cmd", K.cmd("r1"), encode(VelocityCommand(robot="r2", vx=0.1, vy=0.0))),
        ("cmd", K.cmd("r1"), None),
        ("body", K.body("r9"), b"[]"),
        ("body", K.body("r9"), encode(BodyRequest(robot="r8"))),
        ("fault", K.fault("r1"), b"{}"),
        ("fault", K.fault("r1"), encode(VelocityCommand(robot="r1", vx=0, vy=0))),
        ("fault", K.fault("r1"), b'{"kind":"fault","robot":"r1","fault":"gravity"}'),
        ("cmd", K.cmd("r1"), b'{"kind":"cmd","robot":"r1","vx":NaN,"vy":0}'),
        ("cmd", K.cmd("r1"), b'{"kind":"cmd","robot":"r1","vx":1e999,"vy":0}'),
        ("cmd", K.cmd("r1"), b'{"kind":"cmd","v":1,"robot":"r1","seq":0,"vx":1e999,"vy":0.0}'),  # fast path, inf
        ("cmd", K.cmd("r1"), encode(VelocityCommand(robot="r1", vx=2.5, vy=0.0))),  # > 2 x max_speed
        ("cmd", K.cmd("r1"), encode(VelocityCommand(robot="r1", vx=1.5, vy=0.0))),  # capped, applied
        ("cmd", K.cmd("ghost"), encode(VelocityCommand(robot="ghost", vx=0.1, vy=0.0))),  # no body
        ("cmd", K.cmd("r1"), encode(VelocityCommand(robot="r1", vx=0.5, vy=-0.5))),
    ]


def _run_driver(tmp: Path, fast: bool, monkeypatch: pytest.MonkeyPatch) -> tuple:
    monkeypatch.setattr(server_mod, "parse_command", wire.parse_command if fast else (lambda payload: None))
    world = World(WorldSpec(width=20, height=20), 0)
    events = EventLog(tmp, "world", flush_each=True)
    driver = WorldDriver(world, FakeTransport(), K, events)  # type: ignore[arg-type]
    driver.declare()
    driver.handle(Incoming("body", K.body("r1"), encode(BodyRequest(robot="r1"))))
    trail = []
    for tag, key, payload in _hostile_payloads():
        driver.handle(Incoming(tag, key, payload))
        c = world.counters
        trail.append((c.malformed, c.commands_rejected, c.commands_applied, tuple(world._robots.cmd[0])))
    events.close()
    return trail


def test_bad_input_is_rejected_and_counted_the_same_with_the_fast_path(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    slow = _run_driver(tmp_path / "slow", False, monkeypatch)
    fast = _run_driver(tmp_path / "fast", True, monkeypatch)
    assert fast == slow
    assert slow[-1][:3] == (10, 5, 2)  # NaN, inf twice, too fast and a robot without a body are rejected
    # The fast parser accepts none of the malformed payloads, except a well-formed command for
    # another robot, which the driver then refuses for its key (counted as malformed, as before).
    before = [0] + [m for m, *_ in fast]
    for (tag, _, payload), m0, (m1, *_) in zip(_hostile_payloads(), before, fast):
        if tag == "cmd" and payload is not None and m1 > m0:
            assert wire.parse_command(payload) is None or wire.parse_command(payload)[0] == "r2"


def test_decode_command_raises_for_other_kinds() -> None:
    with pytest.raises(RemoteInputError):
        wire.decode_command(encode(BodyRequest(robot="r1")))
    with pytest.raises(RemoteInputError):
        wire.decode_command(b"nope")
    assert wire.decode_command(b'{"kind":"cmd","robot":"r1","vx":1,"vy":-0}') == ("r1", 1.0, 0.0)
