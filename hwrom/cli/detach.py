"""``hwrom up -d``: a local society served by a detached supervisor until ``hwrom down``.

``up -d`` checks the scenario, makes the run directory, writes the scenario there and starts
``python -m hwrom.cli.detach RUN_DIR ...`` in a session of its own (no terminal's Ctrl-C or
hang-up reaches it). That process is the run's supervisor, as a cluster's loop is a cluster's:
it runs a :class:`~hwrom.cli.run.LocalSociety` (router, world, robots), submits the scenario's
tasks, and then serves the society until ``down`` comes through ``control.jsonl`` (or a SIGTERM),
keeping ``cluster.json`` and ``society.json`` true for ``hwrom ps``, ``org``, ``task`` and ``fault``.
Leaving, it stops every process by pid and writes ``report.json``, as ``hwrom up`` does.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from .cluster import SUPERVISOR_LOG, read_state

STATE_EVERY_S = 1.0


def start(run_dir: Path, lease_ms: int, zenoh_config: str | None, start_timeout_s: float) -> subprocess.Popen:
    """Start the detached supervisor of ``run_dir`` (its ``scenario.json`` written already)."""
    args = [sys.executable, "-m", "hwrom.cli.detach", str(run_dir), "--lease-ms", str(lease_ms),
            "--start-timeout-s", repr(start_timeout_s)]
    if zenoh_config:
        args += ["--zenoh-config", zenoh_config]
    with open(run_dir / SUPERVISOR_LOG, "ab") as log:
        return subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)


def wait_up(run_dir: Path, proc: subprocess.Popen, timeout_s: float) -> dict | None:
    """Wait (bounded) until the supervisor's state says ``running``; the state then, or None if it
    exited or did not get there in time."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        state = read_state(run_dir)
        if state is not None and state.get("status") == "running" and (run_dir / "society.json").exists():
            return state
        time.sleep(0.2)
    return None


def serve(run_dir: Path, lease_ms: int, zenoh_config: str | None, start_timeout_s: float) -> int:
    """Serve the society of ``run_dir`` until ``down`` or SIGTERM; 0 once it stopped cleanly."""
    from schemas.scenario import Scenario

    from .run import LocalSociety, RunFailed, RunOptions

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    sc = Scenario.model_validate_json((run_dir / "scenario.json").read_text())
    opts = RunOptions(runs_dir=run_dir.parent, lease_ms=lease_ms, zenoh_config=zenoh_config,
                      start_timeout_s=start_timeout_s, run_dir=run_dir, detached=True)
    soc = LocalSociety(sc, opts)
    try:
        soc.start()
    except RunFailed as exc:
        print(f"failed to start: {exc}", flush=True)
        return 1
    print(f"up: society {sc.society}, router {soc.endpoint}, run dir {run_dir}", flush=True)
    client = soc.client
    assert client is not None
    for task in sc.tasks:
        client.submit(task)
    said: dict[str, str] = {}
    last_state = 0.0
    try:
        while not stop.is_set() and not soc.stop_requested:
            client.pump(0.2)
            soc.poll_control()
            for t in client.tracks.values():
                if said.get(t.task.id) != t.state:
                    said[t.task.id] = t.state
                    print(f"task {t.task.id} {t.rejected and 'rejected' or t.state}", flush=True)
            if time.monotonic() - last_state >= STATE_EVERY_S:
                last_state = time.monotonic()
                soc.write_state("running")
    finally:
        tracks = list(client.tracks.values())
        done = bool(tracks) and all(t.state == "done" for t in tracks)
        report = soc.close("ok" if done else "stopped", "" if done else "stopped by `hwrom down`")
        print(f"down: {report['tasks_done']}/{report['tasks_total']} tasks done", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hwrom.cli.detach", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--lease-ms", type=int, default=1000)
    p.add_argument("--zenoh-config", default=None)
    p.add_argument("--start-timeout-s", type=float, default=60.0)
    a = p.parse_args(argv)
    return serve(a.run_dir, a.lease_ms, a.zenoh_config, a.start_timeout_s)


if __name__ == "__main__":
    sys.exit(main())
