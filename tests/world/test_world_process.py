"""One real world process over Zenoh: a body, sensing, hostile input, a clean stop."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hwrom_net.keys import Keys
from hwrom_net.transport import EmbeddedRouter, Incoming, NetConfig, Transport
from schemas.codec import RemoteInputError, decode, encode
from schemas.scenario import WorldSpec
from schemas.world import BodyRequest, Sensing, VelocityCommand, WorldSnapshot

REPO = Path(__file__).resolve().parents[2]
SPEC = WorldSpec(width=20, height=20, snapshot_hz=10.0, sensing_hz=20.0)


def wait_for(inbox: "queue.Queue[Incoming]", accept, timeout_s: float, poke=None, poke_every_s: float = 0.25):
    """First inbox item ``accept`` returns a value for (that value); ``poke()`` is called meanwhile."""
    deadline = time.monotonic() + timeout_s
    next_poke = 0.0
    while True:
        now = time.monotonic()
        if now > deadline:
            raise AssertionError("timed out waiting")
        if poke is not None and now >= next_poke:
            poke()
            next_poke = now + poke_every_s
        try:
            item = inbox.get(timeout=min(0.05, max(deadline - now, 0.001)))
        except queue.Empty:
            continue
        got = accept(item)
        if got is not None:
            return got


def decoded(item: Incoming, tag: str, cls: type):
    if item.tag != tag or item.payload is None:
        return None
    try:
        msg = decode(item.payload)
    except RemoteInputError:
        return None
    return msg if isinstance(msg, cls) else None


@pytest.fixture
def router():
    r = EmbeddedRouter()
    try:
        yield r
    finally:
        r.close()


@pytest.fixture
def world_args() -> list[str]:
    return []


@pytest.fixture
def world_proc(router: EmbeddedRouter, tmp_path: Path, world_args: list[str]):
    keys = Keys(f"w{os.getpid()}")
    cmd = [sys.executable, "-m", "world_server", "--connect", router.endpoint, "--society", keys.society,
           "--seed", "3", "--spec-json", SPEC.model_dump_json(), "--log-dir", str(tmp_path), "--lease-ms", "1000",
           "--log-level", "WARNING", *world_args]
    # stderr to a file, not a pipe: a pipe nobody reads could fill and stall the world.
    with open(tmp_path / "world.stderr", "wb") as err:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=err)
    try:
        yield proc, keys, tmp_path
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


@pytest.mark.processes
@pytest.mark.timeout(60)
def test_world_process_serves_a_body_and_survives_garbage(world_proc, router: EmbeddedRouter) -> None:
    proc, keys, log_dir = world_proc
    with Transport(NetConfig(mode="client", connect=(router.endpoint,))) as tr:
        tr.subscribe(keys.sense("r1"), "sense")
        tr.subscribe(keys.snapshot, "snap")
        tr.watch_alive(keys.world_alive, "world")
        wait_for(tr.inbox, lambda it: it.tag == "world" and it.alive or None, timeout_s=20)

        body = encode(BodyRequest(robot="r1"))
        s = wait_for(tr.inbox, lambda it: decoded(it, "sense", Sensing), timeout_s=10,
                     poke=lambda: tr.put(keys.body("r1"), body))
        assert s.robot == "r1" and len(s.rays) == SPEC.rays

        before = wait_for(tr.inbox, lambda it: decoded(it, "snap", WorldSnapshot), timeout_s=5)
        garbage = [b"\x00\xffgarbage", b'{"kind": "cmd"}', b"null", b'{"kind":"fault","robot":"r1"}']
        subscribed = [keys.cmd("r1"), keys.body("r1"), keys.fault("r1")]
        for key in subscribed:
            for g in garbage:
                tr.put(key, g)
        tr.put(keys.cmd("r1"), encode(VelocityCommand(robot="r2", vx=0.1, vy=0.0)))  # id mismatch
        tr.put(keys.cmd("r1"), b'{"kind":"cmd","robot":"r1","vx":NaN,"vy":0.0}')
        want_malformed = before.malformed + len(subscribed) * len(garbage) + 1

        snap = wait_for(tr.inbox, lambda it: (m := decoded(it, "snap", WorldSnapshot)) and
                        m.malformed >= want_malformed and m.commands_rejected >= 1 and m or None, timeout_s=10)
        assert snap.malformed == want_malformed and snap.commands_rejected == 1
        assert proc.poll() is None
        wait_for(tr.inbox, lambda it: decoded(it, "sense", Sensing), timeout_s=5)  # still sensing

    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    names = [json.loads(line)["name"] for line in (log_dir / "world.events.jsonl").read_text().splitlines()]
    assert names[0] == "started" and "robot_joined" in names and names[-1] == "stopped"
    stopped = json.loads((log_dir / "world.events.jsonl").read_text().splitlines()[-1])["data"]
    assert stopped["malformed"] == want_malformed and stopped["commands_rejected"] == 1


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (Linux /proc)."""
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1].startswith("Z")  # exited, not yet reaped


@pytest.mark.processes
@pytest.mark.timeout(90)
@pytest.mark.parametrize("world_args", [["--sensing-shard"]])
def test_world_process_with_a_sensing_shard_senses_and_stops_its_shard(world_proc, router: EmbeddedRouter) -> None:
    proc, keys, _ = world_proc
    shards: list[int] = []
    try:
        with Transport(NetConfig(mode="client", connect=(router.endpoint,))) as tr:
            for r in ("r1", "r2", "r3"):
                tr.subscribe(keys.sense(r), f"sense-{r}")
            tr.watch_alive(keys.world_alive, "world")
            wait_for(tr.inbox, lambda it: it.tag == "world" and it.alive or None, timeout_s=30)
            shards = _children(proc.pid)
            assert shards, "the world started no sensing shard"
            for r in ("r1", "r2", "r3"):
                body = encode(BodyRequest(robot=r))
                s = wait_for(tr.inbox, lambda it, r=r: decoded(it, f"sense-{r}", Sensing), timeout_s=10,
                             poke=lambda r=r, body=body: tr.put(keys.body(r), body))
                assert s.robot == r and len(s.rays) == SPEC.rays
            seen = wait_for(tr.inbox, lambda it: (m := decoded(it, "sense-r1", Sensing)) and m.neighbours and m or None,
                            timeout_s=10)
            assert {n.id for n in seen.neighbours} <= {"r2", "r3"}
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        deadline = time.monotonic() + 10
        while not all(_gone(pid) for pid in shards) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(_gone(pid) for pid in shards), "the sensing shard outlived the world"
    finally:
        for pid in shards:  # by pid, even when the test failed
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
