"""``hwrom up --secure`` end to end: router, world and robots over mutual TLS with the society's ACL."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import psutil
import pytest

from hwrom.secure.keystore import Keystore

from ..conftest import wait_until

pytestmark = pytest.mark.processes


def test_secure_visit_completes_over_mtls_with_throwaway_keys(spawner, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    out = tmp_path / "report.stdout"
    proc = spawner.spawn("up", "hwrom.cli.main", "up", "-s", "visit", "--secure", "--json",
                         "--runs-dir", str(runs), stdout=out)
    seen_tls: list[str] = []

    def robots_connect_over_tls() -> bool:  # while the run lasts: every robot was told a tls/ endpoint
        for p in psutil.process_iter(["cmdline"]):
            cmd = p.info["cmdline"] or []
            if "robot_agent" in cmd and str(runs) in " ".join(cmd):
                seen_tls.append(cmd[cmd.index("--connect") + 1])
        return bool(seen_tls) or proc.poll() is not None

    assert wait_until(robots_connect_over_tls, 60, poll_s=0.2)
    assert wait_until(lambda: proc.poll() is not None, 240, poll_s=0.5), "hwrom up --secure did not finish"
    report = json.loads(out.read_text())
    assert proc.returncode == 0, (report["reason"], spawner.log("up")[-2000:])
    assert report["tasks_done"] == report["tasks_total"] == 8
    assert seen_tls and all(e.startswith("tls/127.0.0.1:") for e in seen_tls)
    run_dir = Path(report["run_dir"])
    store = Keystore.open(run_dir / "keys")
    assert not (store.root / "ca.key").exists() and not (store.root / "society.key").exists()
    for m in store.members():
        assert stat.S_IMODE(store.key(m.id).stat().st_mode) == 0o600
    for f in run_dir.iterdir():  # no private key in any log, event file or config of the run
        if f.is_file():
            assert "PRIVATE KEY" not in f.read_text(errors="replace"), f


def test_a_keystore_of_another_society_is_refused_in_one_line(spawner, tmp_path: Path) -> None:
    Keystore.init(tmp_path / "k", "elsewhere", ["r01"])
    out = tmp_path / "stdout"
    proc = spawner.spawn("up", "hwrom.cli.main", "up", "-s", "visit", "--keys", str(tmp_path / "k"),
                         "--runs-dir", str(tmp_path / "runs"), stdout=out)
    assert wait_until(lambda: proc.poll() is not None, 60, poll_s=0.2)
    log = spawner.log("up")
    assert proc.returncode == 2 and "society elsewhere's, not demo's" in log and "Traceback" not in log
