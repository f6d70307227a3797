"""``hwrom fault`` against real robot processes on loopback (few robots, short), and the society surviving
each kind of fault on real processes (below)."""

from __future__ import annotations

import json
import os
import signal
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hwrom.harness.chaos import run_chaos
from hwrom.harness.check import Limits
from hwrom.harness.faults import _state, read_process
from hwrom.harness.history import lives, team_leaderships
from hwrom.harness.nemesis import FaultSpec, Nemesis
from hwrom.cli.main import app
from hwrom.cli.run import RunOptions, robot_args, world_args
from hwrom.cli.scenario import from_data, load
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
    # the only member is frozen: nobody answers for it, and without its run directory its pid is unknown
    r = fault(router, "resume", "r01")
    assert r.exit_code == 2 and "unknown robot r01" in r.output and "nor does its run directory" in r.output
    # its run directory recorded the pause, and that pid is still robot r01 of the society
    r = fault(router, "resume", "r01", "--run-dir", str(tmp_path))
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
        assert wait_until(lambda: (p := read_process(new)) is not None and p.is_robot("r01", SOCIETY), 20)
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
    assert "no member of that id answered" in fault(router, "kill", "r99").output
    r = runner.invoke(app, ["fault", "actuator", "r01", "--society", SOCIETY, "--connect", "tcp/127.0.0.1:1"])
    assert r.exit_code == 2 and "cannot reach a router" in r.output


def test_a_world_fault_reaches_the_world(spawner, router, tmp_path: Path):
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
    r = fault(router, "partition", "r01", "--value", "1.5")
    assert r.exit_code == 2 and "radio group" in r.output
    names = [e["name"] for e in read_run(tmp_path) if e["robot"] == "harness"]
    assert names == ["fault"]


# --- the society survives faults: real processes, every task done, no violation ---------------------
#
# Each test is one small `hwrom chaos` run (``hwrom.harness.chaos.run_chaos``, the command's own function) of a
# sweep split in four leaves, under one fault aimed by role; it ends with every task done and the
# checker (harness/check.py) finding no violation in the merged history. The robots start in a strip
# 8 m left of the area, so each fault hits holders on their way; the last one cuts a minority off and
# heals it.

SWEEP = """
name = "faults-sweep"
society = "faultsweep"
seed = 2
timeout_s = 60
robots = 6
[profile.capability.motion]
max_speed = 3.0
max_accel = 4.0
[world]
width = 22.0
height = 10.0
spawn_area = [1.0, 1.0, 4.0, 9.0]
[norms]
cfp_timeout_s = 0.3
award_timeout_s = 0.5
[failure_detection]
heartbeat_s = 0.2
suspect_s = 0.8
[[tasks]]
id = "area"
kind = "sweep"
params = { x0 = 12.0, y0 = 1.0, x1 = 20.0, y1 = 9.0, lane_m = 2.0, max_area_alone = 16.0, split = 4 }
"""
FAULT_AT_S = 1.5  #: after the submission: every leaf is held and its holder on its way (8 m from the area)
def chaos_run(tmp_path: Path, *faults: FaultSpec) -> tuple[dict, list[dict]]:
    """The sweep under ``faults``; its report and merged history, after asserting that every task was done
    and the checker found nothing."""
    sc = from_data(tomllib.loads(SWEEP), "<faults-sweep>")
    report = run_chaos(sc, Nemesis(name="test", seed=1, fault=faults), 1, RunOptions(runs_dir=tmp_path))
    fired = [f for f in report["nemesis"]["fired"] if "end_of" not in f]
    assert len(fired) == len(faults) and all(f["targets"] and "errors" not in f for f in fired), fired
    check = report["check"]
    where = f"run dir {report['run_dir']}"
    assert report["result"] == "ok", f"{report['reason']} ({where})"
    assert check["violations_total"] == 0, (check["violations"], check["violation_details"][:3], where)
    return report, read_events(Path(report["run_dir"]) / "events.jsonl")


def faults_of(events: list[dict]) -> list[dict]:
    return [e for e in events if e["robot"] == "harness"]


def leaves_held_at(events: list[dict], t: float) -> dict[str, str]:
    """Each leaf (``area.N``) and the robot whose ``confirmed`` of it came last before ``t``."""
    out = {}
    for e in events:
        if e["ts"] < t and e["name"] == "confirmed" and e["data"]["task"].startswith("area."):
            out[e["data"]["task"]] = e["robot"]
    return out


def did(events: list[dict], robot: str, name: str, task: str, after: float = 0.0) -> bool:
    return any(e["robot"] == robot and e["name"] == name and e["data"].get("task") == task and e["ts"] > after
               for e in events)


def successor(events: list[dict], previous: str) -> dict:
    elected = [e for e in events if e["name"] == "team_elected" and e["data"]["previous"] == previous]
    assert elected, f"no successor of {previous}"
    assert elected[0]["data"]["leader"] != previous and elected[0]["data"]["team"] == "area"
    return elected[0]


def test_a_member_killed_mid_task_has_its_task_reawarded_and_done(tmp_path: Path):
    report, events = chaos_run(tmp_path, FaultSpec(action="kill", target="holder", at_s=FAULT_AT_S))
    (f,) = report["check"]["faults"]
    (task,) = f["roles"]["held"]
    assert f["roles"]["teams"] == [] and f["recover_s"] is not None
    done = [e for e in events if e["name"] == "done" and e["data"]["task"] == task]
    assert done and all(e["robot"] != f["target"] for e in done)
    assert report["exit_codes"][f["target"]] == -9


def test_a_team_leader_killed_its_members_keep_working_and_the_successor_hands_over(tmp_path: Path):
    report, events = chaos_run(tmp_path, FaultSpec(action="kill", target="team_leader", level=1, at_s=FAULT_AT_S))
    (fault,) = faults_of(events)
    dead, t0 = fault["data"]["target"], fault["ts"]
    new = successor(events, dead)
    # the parent accepted the successor's hand-over instead of auctioning the whole sweep again
    assert any(e["name"] == "handed_over" and e["data"]["task"] == "area" and e["data"]["previous"] == dead
               and e["data"]["holder"] == new["data"]["leader"] for e in events)
    assert not [e for e in events if e["name"] == "awarded" and e["data"]["task"] == "area" and e["ts"] > t0]
    members = {task: robot for task, robot in leaves_held_at(events, t0).items() if robot != dead}
    assert members
    for task, robot in members.items():  # nobody's leaf was aborted: each finished what it held
        assert did(events, robot, "done", task, t0), (task, robot)
        assert not any(did(events, robot, n, task, t0) for n in ("released", "withdrew", "failed")), (task, robot)


def test_the_society_leader_killed_after_its_client_left_the_task_completes(spawner, router, tmp_path: Path):
    sc = load("visit", robots=4, society=SOCIETY)
    opts = RunOptions(runs_dir=tmp_path)
    spawner.spawn("world", *world_args(sc, router.endpoint, tmp_path, opts))
    for rid in ("r01", "r02", "r03", "r04"):
        spawner.spawn(rid, *robot_args(rid, sc, router.endpoint, tmp_path, opts))
    with Transport(NetConfig(connect=(router.endpoint,))) as t:
        keys = Keys(SOCIETY)
        assert wait_until(lambda: len(t.alive_now(keys.alive_all, timeout_s=0.5)) == 4 and
                          bool(t.alive_now(keys.world_alive, timeout_s=0.5)), 60, 0.2)
    r = runner.invoke(app, ["task", "submit", "--id", "far", "-p", "x=17", "-p", "y=7", "--timeout-s", "30",
                            "--society", SOCIETY, "--connect", router.endpoint])
    assert r.exit_code == 0, r.output  # accepted, and the client is gone
    merged = lambda: read_run(tmp_path)  # noqa: E731
    accepted = lambda: [e for e in merged() if e["name"] == "goal_accepted" and  # noqa: E731
                        e["data"] == {"task": "far", "team": "society"}]
    assert wait_until(accepted, 10)  # recorded just after the acceptance was sent
    leader = accepted()[0]["robot"]
    assert fault(router, "kill", leader).exit_code == 0
    # a new society leader continues the task from its replicated book; nobody submits it again
    assert wait_until(lambda: any(e["name"] == "goal_done" and e["data"].get("task") == "far" and
                                  e["robot"] != leader for e in merged()), 60, 0.2)
    spawner.stop_all()
    events = merged()
    assert [e for e in events if e["name"] == "goal_accepted" and e["data"].get("task") == "far"
            and e["robot"] != leader and e["data"].get("taken_over_from") == leader]
    r = runner.invoke(app, ["check", str(tmp_path), "--json"])
    report = json.loads(r.stdout)
    assert r.exit_code == 0 and report["violations_total"] == 0, report["violation_details"][:3]
    (f,) = report["faults"]
    assert f["roles"]["society_leader_terms"] and f["recover_s"] is not None


def test_a_team_leader_paused_past_its_timeout_is_replaced_and_steps_down_on_resume(tmp_path: Path):
    report, events = chaos_run(tmp_path, FaultSpec(action="pause", target="team_leader", level=1,
                                                   at_s=FAULT_AT_S, duration_s=2.0))
    pause, resume = faults_of(events)
    frozen = pause["data"]["target"]
    assert resume["data"] == {"action": "resume", "target": frozen, "pid": pause["data"]["pid"]}
    new = successor(events, frozen)
    assert pause["ts"] < new["ts"] < resume["ts"]  # replaced on silence (suspect_s 0.8 s), before the lease
    # once it runs again it stops leading its old term within the settling time, and it runs again
    spans = team_leaderships(events, lives(events))
    (old,) = [s for (team, term), ss in spans.items() for s in ss if team == "area" and s.who == frozen]
    assert old.end <= resume["ts"] + Limits().settle_s, old
    assert any(e["robot"] == frozen and e["ts"] > resume["ts"] for e in events)
    # its loop saw that it had not run (the agent's STALL_S), so its clock left the pause out
    (stopped,) = [e for e in events if e["robot"] == frozen and e["name"] == "was_stopped"]
    assert 1.0 < stopped["data"]["stopped_s"] < 2.5 and stopped["ts"] > resume["ts"]
    # had its session expired meanwhile, every token would go and come back as it reconnected, which its
    # loop settles (RESUME_SETTLE_S): nobody went down for it (until the run's end stops the others)
    assert not [e for e in events if e["robot"] == frozen and e["name"] == "member_down"
                and resume["ts"] < e["ts"] < resume["ts"] + 2.0]


def test_an_actuator_fault_and_a_low_battery_make_their_holders_withdraw_and_the_work_is_done(tmp_path: Path):
    report, events = chaos_run(
        tmp_path, FaultSpec(action="actuator", target="holder", at_s=FAULT_AT_S, duration_s=4.0),
        FaultSpec(action="battery", target="holder", value=0.05, at_s=FAULT_AT_S + 0.5, duration_s=4.0))
    faults = [f for f in report["check"]["faults"] if f["action"] in ("actuator", "battery")]
    assert [f["action"] for f in faults] == ["actuator", "battery"]
    assert faults[0]["target"] != faults[1]["target"]
    for f, why in zip(faults, ("actuator fault", "battery low")):
        (task,) = f["roles"]["held"]
        (w,) = [e for e in events if e["robot"] == f["target"] and e["name"] == "withdrew"]
        assert w["data"] == {"task": task, "reason": why}
        assert any(e["name"] == "done" and e["data"]["task"] == task and e["robot"] != f["target"] for e in events)


def test_a_team_leader_whose_radio_goes_silent_is_replaced_and_steps_down_when_it_returns(tmp_path: Path):
    # 1.5 s: past the suspicion timeout (0.8 s), and short enough that the silent robot, still driving, has
    # not reached the area when it hears it lost its leaf (it then holds still off the lanes)
    report, events = chaos_run(tmp_path, FaultSpec(action="radio", target="team_leader", level=1,
                                                   at_s=FAULT_AT_S, duration_s=1.5))
    cut, back = faults_of(events)
    silent = cut["data"]["target"]
    assert (cut["data"]["active"], back["data"]["active"]) == (True, False)
    new = successor(events, silent)
    assert cut["ts"] < new["ts"] < back["ts"]  # its liveliness stays: only the heartbeats tell
    spans = team_leaderships(events, lives(events))
    (old,) = [s for (team, term), ss in spans.items() for s in ss if team == "area" and s.who == silent]
    assert old.end <= back["ts"] + Limits().settle_s, old


def test_a_minority_cut_off_by_a_partition_rejoins_when_it_heals(tmp_path: Path):
    """Two of the six robots' radios reach only each other for 2 s (the world's radio groups; their tokens
    stay, as the Zenoh routers still see everyone): nobody elects a second leader, and once healed every
    task is done with no violation."""
    report, events = chaos_run(tmp_path, FaultSpec(action="partition", target="minority", at_s=FAULT_AT_S,
                                                   duration_s=2.0))
    cuts = [e for e in faults_of(events) if e["data"]["active"]]
    heals = [e for e in faults_of(events) if not e["data"]["active"]]
    side = {e["data"]["target"] for e in cuts}
    assert len(side) == 2 and {e["data"]["target"] for e in heals} == side
    # every robot heard the world put the minority in group 1, and back in group 0
    heard = {(e["robot"], e["data"]["robot"], e["data"]["group"]) for e in events if e["name"] == "partitioned"}
    robots = {e["robot"] for e in events if e["name"] == "started"} - {"world", "harness"}
    assert {(r, s, 1) for r in robots for s in side} <= heard and {(r, s, 0) for r in robots for s in side} <= heard
