"""The one codec: every message round-trips; anything else raises the one remote-input error."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import schemas as s
from schemas.codec import PROTOCOL_KINDS, MAX_PAYLOAD

TASK = s.Task(id="t1", kind="visit", params={"x": 1.0, "y": 2.0}, reward=3.0, deadline_s=10.0)
HEAD = dict(msg_id="r1:1", sender="r1", term=3, team="society")
PROFILE = s.CooperativeRobot(id="r1", interface=s.Interface(key_prefix="hwrom/x/inbox/r1"))

SAMPLES = [
    s.CallForProposals(**HEAD, auction_id="a", items=(TASK,), deadline_s=0.5, bidders=("r2",)),
    s.Propose(**HEAD, to="r0", auction_id="a", bids=(s.Bid(task_id="t1", price=2.5),)),
    s.Refuse(**HEAD, to="r0", auction_id="a", reason="busy"),
    s.Award(**HEAD, to="r2", auction_id="a", task=TASK, price=2.5),
    s.Reject(**HEAD, auction_id="a", awarded=("r2",)),
    s.Confirm(**HEAD, to="r0", auction_id="a", task_id="t1"),
    s.Decline(**HEAD, to="r0", auction_id="a", task_id="t1", reason="committed elsewhere"),
    s.Done(**HEAD, to="r0", task_id="t1", result={"x": 1.0}),
    s.Failure(**HEAD, to="r0", task_id="t1", reason="stuck"),
    s.Withdraw(**HEAD, to="r0", task_id="t1", reason="battery low"),
    s.Cancel(**HEAD, to="r2", task_id="t1", reason="deadline passed"),
    s.Hello(**HEAD, profile=PROFILE),
    s.Candidacy(**HEAD, score=0.5),
    s.Vote(**HEAD, to="r2"),
    s.Elected(**HEAD, score=0.5),
    s.Ack(**HEAD, to="r2", beat="r1:7"),
    s.Claim(**HEAD, task=TASK),
    s.Sighting(**HEAD, target="e1", x=1.0, y=2.0),
    s.TeamState(**HEAD | {"team": "t0"}, to="r2", version=4, task=TASK, parent="r0", parent_team="society",
                parent_term=3, auction_id="a", price=2.5, members=("r1", "r2"),
                goals=(s.GoalRecord(task=TASK, state="confirmed", holder="r2", price=2.5, auction_id="a"),)),
    s.SocietyBook(**HEAD, version=7, goals=(s.GoalRecord(task=TASK, state="pending"),)),
    s.Handover(**HEAD, to="r0", task_id="t0", previous="r9", team_term=2),
    s.Free(**HEAD, at=(1.0, 2.0), drift=0.0),
    s.WebLoad(**HEAD | {"team": "t0"}, group="society", waiting=2, remaining_s=30.0, idle=("r2", "r3")),
    s.WebBorrow(**HEAD | {"team": "t1"}, to="r2", lender="t0", robots=("r2",)),
    s.WebLend(**HEAD | {"team": "t1"}, to="r4", lender="t0", robots=("r2",)),
    s.TaskSubmit(**HEAD, task=TASK),
    s.TaskCancel(**HEAD, task_id="t1", reason="not needed"),
    s.TaskAccepted(**HEAD, to="cli", task_id="t1"),
    s.TaskRejected(**HEAD, to="cli", task_id="t1", reason="unknown kind"),
    s.TaskStatus(**HEAD, task_id="t1", state="done", robot="r2", price=2.5),
    s.Sensing(robot="r1", seq=1, t=0.5, x=1.0, y=2.0, rays=(1.0, 2.0), ray_max=6.0),
    s.VelocityCommand(robot="r1", vx=0.1, vy=0.2),
    s.BodyRequest(robot="r1"),
    s.FaultInjection(robot="r1", fault="battery", value=0.1),
    s.WorldSnapshot(step=1, t=0.1),
    s.WorldEvent(t=1.0, name="capture", subject="e1", robots=("r1",)),
    s.Event(ts=1.0, robot="r1", name="bid"),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.kind)
def test_round_trip(msg):
    assert s.decode(s.encode(msg)) == msg


def test_every_protocol_kind_has_a_sample():
    assert PROTOCOL_KINDS <= {m.kind for m in SAMPLES}


@pytest.mark.parametrize("payload", [
    b"", b"garbage", b"{}", b"[1,2]", b'{"kind":"nope"}',
    b'{"kind":"cfp","msg_id":"x","sender":"r1","auction_id":"a","items":[],"deadline_s":1}',
    b'{"kind":"propose","msg_id":"x","sender":"bad/id","to":"r0","auction_id":"a","bids":[{"task_id":"t","price":1}]}',
    b'{"kind":"propose","msg_id":"x","sender":"r1","to":"r0","auction_id":"a","bids":[{"task_id":"t","price":-1}]}',
    b'{"kind":"sensing","robot":"r1","seq":0,"t":0,"x":NaN,"y":0}',
    b'{"kind":"hello","msg_id":"x","sender":"r1","profile":{"id":"r1","interface":{"key_prefix":"k"}},"extra":1}',
    b"\xff\xfe\x00",
])
def test_bad_input_raises_remote_input_error(payload):
    with pytest.raises(s.RemoteInputError):
        s.decode(payload)


def test_oversized_payload_is_refused_before_parsing():
    with pytest.raises(s.RemoteInputError, match="exceeds"):
        s.decode(b" " * (MAX_PAYLOAD + 1))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_parse_or_raise_the_remote_error(data):
    try:
        s.decode(data)
    except s.RemoteInputError:
        pass


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(SAMPLES), st.data())
def test_mutated_messages_parse_or_raise_the_remote_error(msg, data):
    d = json.loads(s.encode(msg))
    key = data.draw(st.sampled_from(sorted(d)))
    d[key] = data.draw(st.one_of(st.none(), st.integers(), st.text(max_size=5), st.floats(), st.lists(st.integers())))
    try:
        s.decode(json.dumps(d).encode())
    except s.RemoteInputError:
        pass


def test_messages_are_frozen():
    with pytest.raises(Exception):
        SAMPLES[0].term = 9  # type: ignore[misc]


def test_norms_combine_takes_the_stricter_rule():
    loose = s.Norms(parallel_distinct_robots=False, bid_while_busy=True, max_rounds=9, cfp_timeout_s=2.0)
    strict = s.Norms(parallel_distinct_robots=True, bid_while_busy=False, max_rounds=2, cfp_timeout_s=0.5)
    both = loose.combine(strict)
    assert both.parallel_distinct_robots and not both.bid_while_busy
    assert both.max_rounds == 2 and both.cfp_timeout_s == 0.5
    assert loose.combine(loose) == loose


def test_org_node_children_must_be_one_level_down():
    leaf = s.OrgNode(id_ros="robot-r1", leader="r1", level=2)
    with pytest.raises(ValueError):
        s.OrgNode(id_ros="society", leader="r0", level=0, children=(leaf,))
    ok = s.OrgNode(id_ros="society", leader="r0", level=0, children=(leaf.model_copy(update={"level": 1}),))
    assert ok.depth() == 2
