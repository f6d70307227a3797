"""A task kind from the user's own package, through entry points: installed into a fresh virtual
environment (on top of this project's, by a .pth file, to spare a download), listed by `hwrom kinds`, its
nemesis run by name in the simulated network, and a scenario of that package run on real processes."""

from __future__ import annotations

import json
import site
import subprocess
import sys
from pathlib import Path

import pytest

from ..conftest import wait_until

pytestmark = pytest.mark.processes
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "patrol"


@pytest.fixture
def venv(tmp_path: Path) -> Path:
    """A new venv that sees this project's packages and has the example installed (not editable)."""
    env = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True, timeout=120)
    py = env / "bin" / "python"
    target = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 capture_output=True, text=True, check=True).stdout.strip())
    # addsitedir, not a bare path: the project's own .pth files (its editable install) are read too
    (target / "_hwrom_project.pth").write_text(
        "import site; " + "; ".join(f"site.addsitedir({p!r})" for p in site.getsitepackages()) + "\n")
    subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", str(EXAMPLE)], check=True, timeout=300,
                   capture_output=True)
    return env


def test_a_kind_from_an_installed_package_runs_a_scenario_on_real_processes(venv: Path, spawner, tmp_path: Path):
    py = str(venv / "bin" / "python")
    listed = subprocess.run([py, "-m", "hwrom.cli.main", "kinds", "--json"], capture_output=True, text=True,
                            timeout=60)
    assert listed.returncode == 0, listed.stderr
    data = json.loads(listed.stdout)
    patrol = next(k for k in data["kinds"] if k["kind"] == "patrol")
    assert patrol["source"] == "plug-in patrol = hwrom_patrol:Patrol (from hwrom-patrol 0.1.0)"
    assert [s["scenario"] for s in data["scenarios"]] == ["patrol"] and data["broken"] == []
    assert [(n["nemesis"], n["source"]) for n in data["nemeses"]] == [
        ("patrol-breakdown", "plug-in patrol = hwrom_patrol:NEMESES (from hwrom-patrol 0.1.0)")]
    # the package's nemesis by its name, on its scenario, in the simulated network
    sim = subprocess.run([py, "-m", "hwrom.cli.main", "chaos", "-s", "patrol", "--nemesis", "patrol-breakdown",
                          "--sim", "--seeds", "2", "--json"], capture_output=True, text=True, timeout=240)
    assert sim.returncode == 0, sim.stderr[-3000:]
    runs = json.loads(sim.stdout)
    assert runs["nemesis"] == "patrol-breakdown" and runs["finished"] == 2 and runs["ok"], sim.stdout[-2000:]

    out = tmp_path / "report.json"
    proc = subprocess.Popen([py, "-m", "hwrom.cli.main", "up", "-s", "patrol", "--json", "--runs-dir",
                             str(tmp_path / "runs")], stdout=open(out, "wb"), stderr=open(tmp_path / "up.log", "wb"),
                            start_new_session=True)
    try:
        assert wait_until(lambda: proc.poll() is not None, 240, poll_s=0.5), "hwrom up did not finish"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    log = (tmp_path / "up.log").read_text(errors="replace")
    assert proc.returncode == 0, log[-3000:]
    report = json.loads(out.read_text())
    assert {(t["id"], t["kind"], t["state"]) for t in report["tasks"]} == {("north", "patrol", "done"),
                                                                           ("south", "patrol", "done")}
    assert report["messages"]["kind_errors"] == {}
