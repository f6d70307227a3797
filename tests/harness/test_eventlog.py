"""The event writer loses nothing to a SIGKILL; the one reader merges a run's files by time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hwrom_net.eventlog import EventLog, event_files, merge, read_events, read_run, write_merged
from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, Transport

from ..conftest import wait_until


def test_each_event_is_in_the_file_when_write_returns(tmp_path: Path):
    log = EventLog(tmp_path, "r01")
    log.write("elected", 3, leader="r01", score=1.0)
    # read through another descriptor while the writer is still open: no buffer holds it back
    (e,) = read_events(tmp_path / "r01.events.jsonl")
    assert (e["name"], e["term"], e["data"]["leader"]) == ("elected", 3, "r01")
    log.close()


def test_a_child_killed_right_after_writing_leaves_its_events(tmp_path: Path):
    code = ("import os, sys, signal\n"
            "from pathlib import Path\n"
            "from hwrom_net.eventlog import EventLog\n"
            "log = EventLog(Path(sys.argv[1]), 'r09')\n"
            "for i in range(50): log.write('tick', i)\n"
            "os.kill(os.getpid(), signal.SIGKILL)\n")
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path)], timeout=60)
    assert p.returncode == -signal.SIGKILL
    assert [e["term"] for e in read_events(tmp_path / "r09.events.jsonl")] == list(range(50))


def test_reader_skips_a_torn_last_line_and_garbage(tmp_path: Path):
    f = tmp_path / "r01.events.jsonl"
    f.write_text('{"ts": 1.0, "name": "a"}\nnot json\n[1, 2]\n{"name": "no ts"}\n{"ts": 2.0, "na')
    assert [e["name"] for e in read_events(f)] == ["a"]
    assert read_events(tmp_path / "missing.events.jsonl") == []


def test_run_merge_orders_by_ts_and_ignores_the_merged_file(tmp_path: Path):
    (tmp_path / "r01.events.jsonl").write_text('{"ts": 1.0, "robot": "r01", "name": "a"}\n'
                                                '{"ts": 3.0, "robot": "r01", "name": "c"}\n')
    (tmp_path / "world.events.jsonl").write_text('{"ts": 2.0, "robot": "world", "name": "b"}\n'
                                                   '{"ts": 3.0, "robot": "world", "name": "d"}\n')
    assert [e["name"] for e in read_run(tmp_path)] == ["a", "b", "c", "d"]
    write_merged(tmp_path)
    assert [p.name for p in event_files(tmp_path)] == ["r01.events.jsonl", "world.events.jsonl"]
    assert [json.loads(x)["name"] for x in (tmp_path / "events.jsonl").read_text().splitlines()] == list("abcd")
    assert [e["name"] for e in read_run(tmp_path)] == ["a", "b", "c", "d"]  # not doubled by events.jsonl


def test_merge_is_stable_on_ties():
    a = [{"ts": 1.0, "n": "a1"}, {"ts": 1.0, "n": "a2"}]
    b = [{"ts": 0.5, "n": "b1"}, {"ts": 1.0, "n": "b2"}]
    assert [e["n"] for e in merge([a, b])] == ["b1", "a1", "a2", "b2"]


@pytest.mark.processes
def test_sigkilled_robot_left_its_last_events_on_disk(spawner, router, tmp_path: Path):
    """A real robot process: once it knows a leader it has recorded ``elected``; SIGKILL it and read it back."""
    keys = Keys("evkill")
    p = spawner.spawn("r01", "robot_agent", "--id", "r01", "--society", keys.society, "--connect", router.endpoint,
                      "--fixed-pose", "0,0", "--log-dir", str(tmp_path), "--election-grace-s", "0.2")
    with Transport(NetConfig(connect=(router.endpoint,))) as t:
        def leads() -> bool:
            for _, data in t.get(keys.stats("r01"), timeout_s=0.5):
                if json.loads(data).get("leader") == "r01":
                    return True
            return False
        assert wait_until(leads, 60, poll_s=0.2), spawner.log("r01")
        os.kill(p.pid, signal.SIGKILL)
        p.wait(30)
    names = [e["name"] for e in read_events(tmp_path / "r01.events.jsonl")]
    assert names[0] == "started"
    assert "elected" in names and "stopped" not in names
