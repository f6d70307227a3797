"""`hwrom up` end to end: router, world and robot processes over Zenoh on loopback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ..conftest import wait_until

pytestmark = pytest.mark.processes

SIX_WAYPOINTS = """
name = "six"
society = "e2e6"
seed = 3
timeout_s = 120
robots = 6
[world]
width = 16.0
height = 12.0
obstacles = [{ shape = "rect", x = 8.0, y = 6.0, w = 1.5, h = 3.0 }]
spawn_area = [1.0, 1.0, 4.0, 11.0]
""" + "".join(
    f'[[tasks]]\nid = "w{i}"\nkind = "visit"\nparams = {{ x = {x}, y = {y} }}\n'
    for i, (x, y) in enumerate([(13, 2), (13, 10), (11, 6), (6, 2), (6, 10), (14, 6)])
)


def test_up_six_robots_visit_six_waypoints(spawner, tmp_path: Path):
    scenario = tmp_path / "six.toml"
    scenario.write_text(SIX_WAYPOINTS)
    runs = tmp_path / "runs"
    out = tmp_path / "report.stdout"
    proc = spawner.spawn("up", "hwrom.cli.main", "up", "--scenario", str(scenario), "--robots", "6", "--json",
                         "--runs-dir", str(runs), stdout=out)
    assert wait_until(lambda: proc.poll() is not None, 240, poll_s=0.5), "hwrom up did not finish"
    report = json.loads(out.read_text())  # --json: stdout holds the report and nothing else
    assert proc.returncode == 0, (report["reason"], spawner.log("up")[-2000:])
    assert report["result"] == "ok" and report["tasks_done"] == 6 == report["tasks_total"]
    assert {t["state"] for t in report["tasks"]} == {"done"}
    assert len({t["robot"] for t in report["tasks"]}) >= 3  # the work is spread, not done by one robot
    assert report["levels"] == 2 and report["organisation"]["level"] == 0
    assert all(c["level"] == 1 for c in report["organisation"]["children"])
    assert report["messages"]["sent_by_kind"]["cfp"] >= 1 and report["messages"]["malformed"] == 0
    assert report["world"]["commands_applied"] > 0 and report["world"]["commands_rejected"] == 0
    run_dir = Path(report["run_dir"])
    assert (run_dir / "report.json").is_file() and (run_dir / "events.jsonl").is_file()
    names = {json.loads(line)["name"] for line in (run_dir / "events.jsonl").read_text().splitlines()}
    assert {"elected", "cfp", "bid", "awarded", "confirmed", "done"} <= names
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]


def test_a_terminated_up_stops_the_processes_it_started(spawner, tmp_path: Path):
    """SIGTERM to `hwrom up` alone (not its process group): it stops its router, world and robots on the way
    out. Before, the default SIGTERM ended the Python process at once and its children ran on."""
    import signal

    import psutil

    runs = tmp_path / "runs"
    proc = spawner.spawn("up", "hwrom.cli.main", "up", "--scenario", "visit", "--robots", "2",
                         "--runs-dir", str(runs))
    parent = psutil.Process(proc.pid)
    def started() -> list[psutil.Process]:
        """Its live robots (a child may end, or be a zombie not yet reaped, between the listing and the read)."""
        out = []
        for p in parent.children(recursive=True):
            try:
                if p.cmdline()[1:3] == ["-m", "robot_agent"]:  # not the fork server, which preloads it
                    out.append(p)
            except psutil.Error:
                pass
        return out

    assert wait_until(lambda: len(started()) == 2, 60, poll_s=0.2), spawner.log("up")[-2000:]
    children = parent.children(recursive=True)
    proc.send_signal(signal.SIGTERM)
    assert wait_until(lambda: proc.poll() is not None, 30), "hwrom up did not stop"
    _, alive = psutil.wait_procs(children, timeout=15)
    assert not alive, [p.cmdline()[:4] for p in alive]
    assert proc.returncode == 128 + signal.SIGTERM
