"""A running society's supervisor state in its run directory, and how another terminal reaches it.

``hwrom up`` (in the foreground, or detached with ``-d``) and ``hwrom cluster up`` keep one format:
``cluster.json`` (the supervisor's pid, the society, its router's endpoint, one row per process:
pid, create time, state) and ``control.jsonl`` (commands appended by other terminals, one JSON
object a line). ``hwrom ps`` lists the run directories whose supervisor lives; ``hwrom down``
asks the supervisor to stop and then kills, by pid, whatever of the run is left; ``--run RUN_DIR``
reads the society and endpoint there. Nothing here scans the machine's processes: every pid comes
from a run directory.
"""

from __future__ import annotations

import json
import os
import secrets
import time
from dataclasses import dataclass
from pathlib import Path

import psutil

from .cluster import CONTROL, STATE, read_state, send, supervisor_alive
from .supervisor import Supervisor, kill_leftovers, same_process

SOCIETY_FILE = "society.json"
ACKS_KEPT = 32  #: answered control commands the state keeps (a fault's caller waits for its own)


class RunStateError(ValueError):
    """A run directory that names no running society; the message is one line."""


def write_state(run_dir: Path, state: dict) -> None:
    """Replace ``run_dir``'s state atomically (a reader sees the old one or the new one)."""
    tmp = run_dir / f".{STATE}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, run_dir / STATE)


def local_state(run_dir: Path, society: str, endpoint: str | None, scenario: str, status: str,
                sup: Supervisor | None, acks: dict, detached: bool) -> dict:
    """The state of a local run (``hwrom up``), in the format of a cluster's (:mod:`hwrom.cli.cluster`)."""
    me = psutil.Process()
    rows = [{**r.row(), "id": r.name} for r in sup.replicas.values()] if sup is not None else []
    helpers = []
    forker = getattr(sup, "_forker", None)
    if forker is not None and forker.proc.poll() is None:
        try:
            helpers.append({"name": "forkserver", "pid": forker.pid,
                            "create_time": psutil.Process(forker.pid).create_time()})
        except psutil.Error:
            pass
    return {"kind": "up", "name": run_dir.name, "host": "local", "society": society, "endpoint": endpoint,
            "scenario": scenario, "status": status, "detached": detached, "updated_at": time.time(),
            "supervisor": {"pid": me.pid, "create_time": me.create_time()},
            "replicas": rows, "helpers": helpers, "acks": acks}


# --- reading ---------------------------------------------------------------------------------

def live_runs(runs_dir: Path) -> list[tuple[Path, dict]]:
    """Run directories under ``runs_dir`` whose supervisor still runs, oldest first (a cluster's link and
    its real directory count once)."""
    seen: dict[Path, tuple[Path, dict]] = {}
    if not runs_dir.is_dir():
        return []
    for d in sorted(runs_dir.iterdir()):
        state = read_state(d) if d.is_dir() else None
        if state is None or supervisor_alive(state) is None or state.get("status") in ("down", "stopping"):
            continue
        real = d.resolve()
        if real not in seen or d.is_symlink():  # the link's name is the one a user types
            seen[real] = (d, state)
    return sorted(seen.values(), key=lambda ds: ds[1]["supervisor"].get("create_time", 0))


def find_run(target: str, runs_dir: Path) -> tuple[Path, dict]:
    """The running society ``target`` names: a run directory, or a society's name under ``runs_dir``.

    Raises: RunStateError (one line) when none or several match, or the directory's supervisor is gone.
    """
    path = Path(target)
    if path.is_dir():
        state = read_state(path)
        if state is None:
            raise RunStateError(f"{target}: no {STATE} (not the run directory of a society)")
        return path, state
    matches = [(d, s) for d, s in live_runs(runs_dir) if s.get("society") == target]
    if not matches:
        raise RunStateError(f"{target}: neither a run directory nor a society running under {runs_dir} "
                            f"(`hwrom ps` lists them)")
    if len(matches) > 1:
        raise RunStateError(f"society {target} runs in {len(matches)} run directories "
                            f"({', '.join(str(d) for d, _ in matches)}): name one")
    return matches[0]


@dataclass(frozen=True)
class Attached:
    """What a tool needs to join a running society found by its run directory."""

    run_dir: Path
    society: str
    endpoint: str
    secure: bool
    state: dict | None  #: the supervisor's state, when a supervisor keeps one there


def attach(run_dir: Path) -> Attached:
    """Read the society and its router's endpoint from ``run_dir`` (``society.json``, else the state).

    Raises: RunStateError when ``run_dir`` holds no running society.
    """
    if not run_dir.is_dir():
        raise RunStateError(f"--run: {run_dir} is not a directory")
    state = read_state(run_dir)
    alive = supervisor_alive(state) is not None
    try:
        info = json.loads((run_dir / SOCIETY_FILE).read_text())
        if not isinstance(info, dict) or not isinstance(info.get("endpoint"), str):
            raise ValueError("no endpoint")
        return Attached(run_dir, str(info.get("society", "default")), info["endpoint"], bool(info.get("secure")),
                        state if alive else None)
    except FileNotFoundError:
        pass
    except ValueError as exc:
        raise RunStateError(f"--run: {run_dir / SOCIETY_FILE}: {exc}") from None
    if alive and state.get("endpoint"):
        return Attached(run_dir, state.get("society", "default"), state["endpoint"], False, state)
    raise RunStateError(f"--run: {run_dir} has no running society (no {SOCIETY_FILE}; `hwrom ps` lists the "
                        f"running ones)")


def pid_in_state(state: dict | None, robot: str) -> int | None:
    """The live pid of robot ``robot`` as the supervisor's state names it (checked against its create time)."""
    for r in (state or {}).get("replicas", []):
        if r.get("id") == robot and r.get("state") == "running":
            proc = same_process(r.get("pid"), r.get("create_time"))
            if proc is not None:
                return proc.pid
    return None


# --- commands to a supervisor ----------------------------------------------------------------

def ask(run_dir: Path, op: str, timeout_s: float, **args: object) -> dict | None:
    """Append a command for ``run_dir``'s supervisor and wait (bounded) for its answer in the state.

    Returns the answer (``ok``, and ``error`` or what was done), or None on timeout.
    """
    cid = secrets.token_hex(6)
    send(run_dir, op, id=cid, **args)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = read_state(run_dir)
        if state is not None and cid in state.get("acks", {}):
            return state["acks"][cid]
        if supervisor_alive(state) is None:
            return None
        time.sleep(0.1)
    return None


class ControlReader:
    """Reads ``control.jsonl`` from where it last stopped (a line still being written waits)."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / CONTROL
        self.offset = self.path.stat().st_size if self.path.exists() else 0

    def commands(self) -> list[dict]:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                data = fh.read()
        except FileNotFoundError:
            return []
        end = data.rfind(b"\n") + 1
        self.offset += end
        out = []
        for line in data[:end].splitlines():
            try:
                cmd = json.loads(line)
            except ValueError:
                continue
            if isinstance(cmd, dict):
                out.append(cmd)
        return out


def stop_run(run_dir: Path, state: dict, timeout_s: float) -> tuple[int, list[int]]:
    """Ask ``run_dir``'s supervisor to stop (``down``), SIGTERM then SIGKILL it if it does not within
    ``timeout_s``, then kill by pid every process of the run still alive. Returns (processes the run
    had, pids of leftovers killed)."""
    sup = supervisor_alive(state)
    if sup is not None:
        send(run_dir, "down")
        try:
            sup.wait(timeout_s)
        except psutil.TimeoutExpired:
            sup.terminate()
            try:
                sup.wait(5.0)
            except psutil.TimeoutExpired:
                sup.kill()
    last = read_state(run_dir) or state
    rows = state.get("replicas", []) + last.get("replicas", []) + state.get("helpers", []) + last.get("helpers", [])
    killed = kill_leftovers(rows)
    return len(state.get("replicas", [])), killed
