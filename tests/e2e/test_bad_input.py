"""Garbage on every key a process subscribes to: every process keeps running and counts it."""

from __future__ import annotations

import json

import pytest

from hwrom.cli.client import SocietyClient
from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, Transport
from schemas import Sensing, Task, VelocityCommand, encode

from ..conftest import wait_until

pytestmark = pytest.mark.processes

GARBAGE = [
    b"",
    b"\x00\xff garbage",
    b"{not json",
    b'{"kind":"cfp"}',  # schema-invalid
    b'{"kind":"propose","msg_id":"x","sender":"../../etc","to":"r01","auction_id":"a","bids":[]}',
    b'{"kind":"cmd","robot":"r01","vx":1,"vy":2}',  # valid message, wrong key for it
    b"[" * 5000,
]


def robot(spawner, router, rid: str, society: str, tmp_path, pose: str):
    return spawner.spawn(rid, "robot_agent", "--id", rid, "--society", society, "--connect", router.endpoint,
                         "--fixed-pose", pose, "--log-dir", str(tmp_path))


def test_robots_survive_and_count_garbage_on_every_key(spawner, router, tmp_path):
    keys = Keys("bad")
    procs = [robot(spawner, router, rid, "bad", tmp_path, f"{i},0") for i, rid in enumerate(["r01", "r02"])]
    with Transport(NetConfig(connect=(router.endpoint,))) as t:
        client = SocietyClient(t, keys, "tester")
        assert client.wait_for(lambda: len(client.alive_robots()) == 2, 30)
        targets = [keys.bcast, keys.submit, keys.inbox("r01"), keys.inbox("r02"), keys.sense("r01"), keys.sense("r02")]
        for key in targets:
            for payload in GARBAGE:
                t.put(key, payload)
        # a well-formed message with the wrong robot id on a sensing key is refused too
        t.put(keys.sense("r01"), encode(Sensing(robot="r02", seq=0, t=0.0, x=0.0, y=0.0)))
        t.put(keys.bcast, encode(VelocityCommand(robot="r01", vx=0.0, vy=0.0)))

        def counted() -> bool:
            stats = client.stats(timeout_s=1.0)
            return len(stats) == 2 and all(s["counters"].get("malformed", 0) >= 4 * len(GARBAGE) for s in stats.values())

        assert client.wait_for(counted, 20), client.stats()
        assert all(p.poll() is None for p in procs), "a robot died of bad input"
        # and the society still works
        track = client.submit(Task(id="after", kind="visit", params={"x": 1.0, "y": 1.0}))
        assert client.wait_for(lambda: track.state == "done", 30), track
    spawner.stop_all()
    assert [p.returncode for p in procs] == [0, 0]  # a clean exit on SIGTERM, session closed
    events = [json.loads(x) for x in (tmp_path / "r01.events.jsonl").read_text().splitlines()]
    assert events[0]["name"] == "started" and events[-1]["name"] == "stopped"
    assert events[-1]["data"]["counters"]["malformed"] >= 4 * len(GARBAGE)
