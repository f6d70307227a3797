"""``hwrom fault`` against real robot processes on loopback (few robots, short)."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness.faults import _state, find_robot_processes
from hwrom_cli.main import app
from hwrom_net.eventlog import read_events, read_run
from hwrom_net.keys import Keys
from hwrom_net.transport import NetConfig, Transport

from ..conftest import wait_until

pytestmark = pytest.mark.processes
runner = CliRunner()
SOCIETY = "faultcli"


def start_robots(spawner, router, log_dir: Path, ids: list[str]) -> dict[str, int]:
    pids = {}
    for i, rid in enumerate(ids):
        p = spawner.spawn(rid, "robot_agent", "--id", rid, "--society", SOCIETY, "--connect", router.endpoint,
                          "--fixed-pose", f"{i},0", "--log-dir", str(log_dir), "--election-grace-s", "0.2")
        pids[rid] = p.pid
    with Transport(NetConfig(connect=(router.endpoint,))) as t:
        keys = Keys(SOCIETY)
        assert wait_until(lambda: len(t.alive_now(keys.alive_all, timeout_s=0.5)) == len(ids), 60, 0.2)
    return pids


def fault(router, *args: str):
    return runner.invoke(app, ["fault", *args, "--society", SOCIETY, "--connect", router.endpoint])


def test_kill_is_recorded_in_the_robots_run_dir_and_checked(spawner, router, tmp_path: Path):
    pids = start_robots(spawner, router, tmp_path, ["r01", "r02"])
    r = fault(router, "kill", "r02")
    assert r.exit_code == 0, r.output
    proc = dict(spawner.procs)["r02"]
    assert proc.wait(30) == -signal.SIGKILL
    (f,) = read_events(tmp_path / "harness.events.jsonl")
    assert f["data"] == {"action": "kill", "target": "r02", "pid": pids["r02"]}
    # the survivor sees it go; the checker ties that to the fault
    assert wait_until(lambda: any(e["name"] == "member_down" and e["data"].get("robot") == "r02"
                                  for e in read_events(tmp_path / "r01.events.jsonl")), 30)
    r = runner.invoke(app, ["check", str(tmp_path), "--json"])
    report = json.loads(r.stdout)
    (m,) = report["faults"]
    assert m["target"] == "r02" and m["detect_s"] is not None and m["detected_by"]["name"] == "member_down"


def test_pause_and_resume_stop_and_continue_the_process(spawner, router, tmp_path: Path):
    pids = start_robots(spawner, router, tmp_path, ["r01"])
    assert fault(router, "pause", "r01").exit_code == 0
    assert wait_until(lambda: _state(Path("/proc"), pids["r01"]) == "T", 10)
    # no --connect: the robot's own router, from its command line
    r = runner.invoke(app, ["fault", "resume", "r01", "--society", SOCIETY], env={"HWROM_CONNECT": ""})
    assert r.exit_code == 0, r.output
    assert wait_until(lambda: _state(Path("/proc"), pids["r01"]) not in ("T", None), 10)
    assert [e["data"]["action"] for e in read_events(tmp_path / "harness.events.jsonl")] == ["pause", "resume"]


def test_restart_starts_the_same_robot_again(spawner, router, tmp_path: Path):
    pids = start_robots(spawner, router, tmp_path, ["r01"])
    r = fault(router, "restart", "r01")
    assert r.exit_code == 0, r.output
    (f,) = read_events(tmp_path / "harness.events.jsonl")
    new = f["data"]["new_pid"]
    try:
        assert new != pids["r01"]
        # the child's command line is the robot's once it has exec'd
        assert wait_until(lambda: [p.pid for p in find_robot_processes("r01", SOCIETY)] == [new], 20)
        assert wait_until(lambda: [e["name"] for e in read_events(tmp_path / "r01.events.jsonl")].count("started")
                          == 2, 60)
    finally:
        os.kill(new, signal.SIGKILL)  # detached from the spawner: stopped here, by pid


def test_an_unknown_robot_is_a_one_line_error(spawner, router, tmp_path: Path):
    start_robots(spawner, router, tmp_path, ["r01"])
    for action in ("kill", "actuator"):
        r = fault(router, action, "r99")
        assert r.exit_code == 2, r.output
        assert "unknown robot r99" in r.output and "alive: r01" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["fault", "kill", "r99", "--society", SOCIETY], env={"HWROM_CONNECT": ""})
    assert r.exit_code == 2 and "unknown robot r99" in r.output and "on this machine" in r.output
    r = runner.invoke(app, ["fault", "actuator", "r01", "--society", SOCIETY, "--connect", "tcp/127.0.0.1:1"])
    assert r.exit_code == 2 and "cannot reach a router" in r.output


def test_a_world_fault_reaches_the_world(spawner, router, tmp_path: Path):
    from hwrom_cli.run import RunOptions, robot_args, world_args
    from hwrom_cli.scenario import load

    sc = load("visit", robots=1, society=SOCIETY)
    opts = RunOptions(runs_dir=tmp_path)
    spawner.spawn("world", *world_args(sc, router.endpoint, tmp_path, opts))
    spawner.spawn("r01", *robot_args("r01", sc, router.endpoint, tmp_path, opts))
    world_saw = lambda name: [e for e in read_events(tmp_path / "world.events.jsonl") if e["name"] == name]  # noqa: E731
    assert wait_until(lambda: world_saw("robot_joined"), 60, 0.2)
    r = fault(router, "battery", "r01", "--value", "0.05")
    assert r.exit_code == 0, r.output
    assert wait_until(lambda: world_saw("fault"), 20)
    (w,) = world_saw("fault")
    assert (w["data"]["subject"], w["data"]["fault"], w["data"]["value"]) == ("r01", "battery", 0.05)
    assert fault(router, "battery", "r01", "--value", "7").exit_code == 2  # not a fraction: the schema says so
    names = [e["name"] for e in read_run(tmp_path) if e["robot"] == "harness"]
    assert names == ["fault"]
