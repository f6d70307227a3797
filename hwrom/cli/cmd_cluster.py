"""``hwrom cluster up/ps/logs/scale/stop/start/restart/down``: a cluster file, driven from any terminal.

``up`` starts a detached supervisor (``python -m hwrom.cli.cluster serve``); every other verb
reads its run directory (``cluster.json``) or appends a command to it (``control.jsonl``),
so they work from another terminal and after the launching one is gone.
"""

from __future__ import annotations

import errno
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from .cluster import SUPERVISOR_LOG, new_run_dir, no_replica, read_state, run_dir_for, send, supervisor_alive
from .cluster_file import ClusterFile, ClusterFileError, load_cluster
from .common import err, fail
from .supervisor import kill_leftovers

app = typer.Typer(help="Local clusters: a society described once in a TOML file (see docs/cluster.md).",
                  no_args_is_help=True)

File = Annotated[Path, typer.Option("--file", "-f", envvar="HWROM_CLUSTER_FILE", help="Cluster file (TOML)")]
Host = Annotated[str | None, typer.Option("--host", help="Which host of the file's [hosts] this machine is")]
RunsDir = Annotated[Path, typer.Option("--runs-dir", help="Where run directories go")]
DEFAULT_FILE = Path("hwrom-cluster.toml")
#: the ps table is wide: never wrap it to 80 columns when stderr is not a terminal
table_out = Console(stderr=True, width=None if err.is_terminal else 150)


def _open(file: Path, host: str | None, runs_dir: Path) -> tuple[ClusterFile, str, Path]:
    try:
        cf = load_cluster(file)
    except ClusterFileError as exc:
        fail(str(exc))
    h = host or cf.host_names()[0]
    if h not in cf.host_names():
        raise typer.BadParameter(f"{h!r} is not a host of {file} ({', '.join(cf.host_names())})", param_hint="--host")
    return cf, h, run_dir_for(runs_dir, cf, h)


def _running(cf: ClusterFile, run_dir: Path) -> dict:
    state = read_state(run_dir)
    if supervisor_alive(state) is None:
        fail(f"cluster {cf.name} is not running (no live supervisor in {run_dir})", 1)
    return state


def _uptime(started_at: float) -> str:
    s = int(max(0.0, time.time() - started_at))
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def ps_table(state: dict) -> Table:
    t = Table(title=f"cluster {state['name']} (host {state['host']}): router {state['endpoint']}, "
                    f"society {state['society']}, supervisor pid {state['supervisor']['pid']}",
              title_justify="left")
    for col in ("service", "replica", "pid", "state", "health", "role", "uptime", "restarts"):
        t.add_column(col)
    for r in state["replicas"]:
        colour = {"healthy": "green", "unhealthy": "red", "starting": "yellow"}.get(r["health"], "")
        running = r["state"] == "running"
        t.add_row(r["service"], r["name"], str(r["pid"] or "-"),
                  r["state"] + ("" if running or r["exit_code"] is None else f" ({r['exit_code']})"),
                  f"[{colour}]{r['health']}[/]" if colour else r["health"], r.get("role", "-"),
                  _uptime(r["started_at"]) if running else "-", str(r["restarts"]))
    return t


def _wait_state(run_dir: Path, predicate, timeout_s: float) -> dict | None:
    """Poll ``cluster.json`` until ``predicate(state)``; the state then, or None on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = read_state(run_dir)
        if state and predicate(state):
            return state
        time.sleep(0.2)
    return None


def _settled(state: dict) -> bool:
    reps = [r for r in state["replicas"] if r["want_running"]]
    return state["status"] == "running" and all(r["state"] == "running" and r["health"] in ("healthy", "-") for r in reps)


@app.command()
def up(
    file: File = DEFAULT_FILE,
    detach: Annotated[bool, typer.Option("--detach", "-d", help="Return once every replica is healthy")] = False,
    host: Host = None,
    runs_dir: RunsDir = Path("runs"),
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=1, help="How long -d waits for health")] = 90.0,
) -> None:
    """Bring the cluster up (a second `up` of a running cluster says so and starts nothing)."""
    cf, h, run_dir = _open(file, host, runs_dir)
    state = read_state(run_dir)
    if (sup := supervisor_alive(state)) is not None:
        fail(f"cluster {cf.name} is already running (supervisor pid {sup.pid}, run dir {run_dir}); "
             f"see `hwrom cluster ps -f {file}`", 1)
    addr = cf.hosts[h].address if h in cf.hosts else "127.0.0.1"
    port = (cf.hosts[h].port if h in cf.hosts else None) or cf.router.port
    port_field = f"hosts.{h}.port" if h in cf.hosts and cf.hosts[h].port else "router.port"
    problem = port_problem(addr, port) if port else None
    if problem == "in use":
        fail(f"{file}: field {port_field}: {addr}:{port} is in use (another router?); set port = 0 for a free one")
    if problem is not None:
        fail(f"{file}: field hosts.{h}.address: {addr} is not an address of this machine (is --host {h} this one?)")
    if cf.keys is not None:  # the supervisor would fail detached: say why here, before anything starts
        from hwrom.secure.keystore import KeystoreError

        from .cluster import host_keys

        try:
            host_keys(cf, h, runs_dir)
        except KeystoreError as exc:
            fail(f"{file}: field keys: {exc}")
    link, run_dir = run_dir, new_run_dir(runs_dir, cf, h)
    with open(run_dir / SUPERVISOR_LOG, "ab") as log:
        proc = subprocess.Popen([sys.executable, "-m", "hwrom.cli.cluster", "serve", str(file), "--host", h,
                                 "--run-dir", str(run_dir)], stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    err.print(f"cluster {cf.name}: supervisor pid {proc.pid}, run dir {run_dir} (the latest: {link})")
    if detach:
        state = _wait_state(run_dir, lambda s: _settled(s) or proc.poll() is not None, timeout_s)
        if proc.poll() is not None:
            fail(f"the supervisor exited ({proc.returncode}); see {run_dir / SUPERVISOR_LOG}", 1)
        state = state or read_state(run_dir)
        if state:
            table_out.print(ps_table(state))
        if state is None or not _settled(state):
            fail(f"not every replica was healthy within {timeout_s:.0f} s (the cluster stays up: "
                 f"`hwrom cluster ps`, `hwrom cluster logs`)", 1)
        return
    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    # Ctrl-C (or a SIGTERM) takes the cluster down, even where the shell started us with SIGINT ignored
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    _follow(run_dir, None, proc, stop_on_interrupt=True)


def port_problem(address: str, port: int) -> str | None:
    """Why a router could not listen on ``address:port``: "in use", "not an address of this machine",
    or None. Bound as the router binds (SO_REUSEADDR), so the last run's TIME-WAIT sockets do not count."""
    with socket.socket(socket.AF_INET6 if ":" in address else socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((address, port))
            return None
        except OSError as exc:
            if exc.errno == errno.EADDRNOTAVAIL:
                return "not an address of this machine"
            return "in use"


def _log_files(run_dir: Path, state: dict | None, service: str | None) -> list[tuple[str, Path]]:
    rows = state["replicas"] if state else []
    out = [(r["name"], Path(r["log"])) for r in rows
           if service is None or r["name"] == service or r["service"] == service]
    if service is None or service == "supervisor":
        out.insert(0, ("supervisor", run_dir / SUPERVISOR_LOG))
    return out


def _follow(run_dir: Path, service: str | None, proc: subprocess.Popen | None, stop_on_interrupt: bool) -> None:
    """Print every log's lines as they come, until the supervisor ends (or Ctrl-C)."""
    offsets: dict[Path, int] = {}
    width = 10
    try:
        while True:
            state = read_state(run_dir)
            for name, path in _log_files(run_dir, state, service):
                width = max(width, len(name))
                try:
                    with open(path, "rb") as fh:
                        fh.seek(offsets.get(path, 0))
                        data = fh.read()
                except FileNotFoundError:
                    continue
                end = data.rfind(b"\n") + 1  # a line still being written waits for the next pass
                offsets[path] = offsets.get(path, 0) + end
                for line in data[:end].decode(errors="replace").splitlines():
                    print(f"{name:<{width}} | {line}", flush=True)
            done = proc.poll() is not None if proc is not None else supervisor_alive(state) is None
            if done:
                return
            time.sleep(0.3)
    except KeyboardInterrupt:
        if stop_on_interrupt:
            err.print("stopping the cluster (Ctrl-C again to leave it running)")
            send(run_dir, "down")
            if proc is not None:
                try:
                    proc.wait()
                except KeyboardInterrupt:
                    err.print(f"left running: `hwrom cluster down` stops it (run dir {run_dir})")


@app.command()
def ps(
    file: File = DEFAULT_FILE, host: Host = None, runs_dir: RunsDir = Path("runs"),
    as_json: Annotated[bool, typer.Option("--json", help="The state as JSON on stdout")] = False,
) -> None:
    """The replicas: service, replica, pid, state, health, role in the organisation, uptime, restarts."""
    cf, _, run_dir = _open(file, host, runs_dir)
    state = _running(cf, run_dir)
    if as_json:
        print(json.dumps(state, indent=2))
    else:
        table_out.print(ps_table(state))


@app.command()
def logs(
    service: Annotated[str | None, typer.Argument(help="A service (scouts), or a replica by its robot id "
                                                  "(scouts-3); default: all")] = None,
    follow: Annotated[bool, typer.Option("--follow", help="Keep printing new lines")] = False,
    file: File = DEFAULT_FILE,
    host: Host = None, runs_dir: RunsDir = Path("runs"),
) -> None:
    """Print the processes' output, each line prefixed with its replica."""
    cf, _, run_dir = _open(file, host, runs_dir)
    state = read_state(run_dir)
    if state is None:
        fail(f"cluster {cf.name} has no run directory at {run_dir}", 1)
    files = _log_files(run_dir, state, service)
    if service is not None and not files:
        if "." in service:
            fail(no_replica(service))
        raise typer.BadParameter(f"no service or replica {service!r}", param_hint="SERVICE")
    if follow:
        _follow(run_dir, service, None, stop_on_interrupt=False)
        return
    for name, path in files:
        if path.is_file():
            for line in path.read_text(errors="replace").splitlines():
                print(f"{name} | {line}")


def _target(state: dict, what: str) -> str:
    """The service (``scouts``) or the replica (its robot id, ``scouts-3``, as ``ps``, the logs and the society
    name it) that ``what`` names. Exits with a one-line error naming the robot id form for ``scouts.3``.

    Raises: typer.BadParameter for a name the cluster does not have."""
    names = {r["name"] for r in state["replicas"]} | {r["service"] for r in state["replicas"]}
    if what not in names:
        if "." in what:
            fail(no_replica(what))
        raise typer.BadParameter(f"no service or replica {what!r} (have: {', '.join(sorted(names))})",
                                 param_hint="SERVICE|REPLICA")
    return what


def _control(op: str, what: str, file: Path, host: str | None, runs_dir: Path, timeout_s: float) -> None:
    cf, _, run_dir = _open(file, host, runs_dir)
    state = _running(cf, run_dir)
    what = _target(state, what)
    t0 = time.time()
    send(run_dir, op, target=what)

    def hit(r: dict) -> bool:
        return r["name"] == what or r["service"] == what

    def done(s: dict) -> bool:
        rows = [r for r in s["replicas"] if hit(r)]
        if s["updated_at"] < t0 or not rows:
            return False
        if op == "stop":
            return all(r["state"] == "stopped" for r in rows)
        return all(r["state"] == "running" and (op == "start" or r["started_at"] >= t0) for r in rows)

    if _wait_state(run_dir, done, timeout_s) is None:
        fail(f"{op} {what}: not done within {timeout_s:.0f} s (see `hwrom cluster logs supervisor`)", 1)
    err.print(f"{op} {what}: done")


Timeout = Annotated[float, typer.Option("--timeout-s", min=1)]


@app.command()
def stop(what: Annotated[str, typer.Argument(metavar="SERVICE|REPLICA")], file: File = DEFAULT_FILE, host: Host = None,
         runs_dir: RunsDir = Path("runs"), timeout_s: Timeout = 15.0) -> None:
    """Stop a service or one replica (SIGTERM); its restart policy does not bring it back."""
    _control("stop", what, file, host, runs_dir, timeout_s)


@app.command()
def start(what: Annotated[str, typer.Argument(metavar="SERVICE|REPLICA")], file: File = DEFAULT_FILE, host: Host = None,
          runs_dir: RunsDir = Path("runs"), timeout_s: Timeout = 15.0) -> None:
    """Start a stopped service or replica again (a robot keeps its id)."""
    _control("start", what, file, host, runs_dir, timeout_s)


@app.command()
def restart(what: Annotated[str, typer.Argument(metavar="SERVICE|REPLICA")], file: File = DEFAULT_FILE,
            host: Host = None, runs_dir: RunsDir = Path("runs"), timeout_s: Timeout = 20.0) -> None:
    """Stop and start a service or replica (a robot keeps its id)."""
    _control("restart", what, file, host, runs_dir, timeout_s)


@app.command()
def scale(
    spec: Annotated[list[str], typer.Argument(metavar="GROUP=N", help="Robot group and its new replica count")],
    file: File = DEFAULT_FILE, host: Host = None, runs_dir: RunsDir = Path("runs"), timeout_s: Timeout = 30.0,
) -> None:
    """Set a robot group's replica count and wait until each new robot has joined the society."""
    cf, _, run_dir = _open(file, host, runs_dir)
    wanted: dict[str, int] = {}
    for s in spec:
        g, sep, n = s.partition("=")
        if not sep or not n.isdigit():
            raise typer.BadParameter(f"{s!r}: expected GROUP=N", param_hint="GROUP=N")
        if g not in cf.robots:
            raise typer.BadParameter(f"{g!r} is not a robot group of {file} ({', '.join(cf.robots)})",
                                     param_hint="GROUP=N")
        if int(n) > 500:
            raise typer.BadParameter(f"{s!r}: at most 500 replicas", param_hint="GROUP=N")
        wanted[g] = int(n)
    _running(cf, run_dir)
    t0 = time.time()
    for g, n in wanted.items():
        send(run_dir, "scale", group=g, n=n)

    def done(s: dict) -> bool:
        if s["updated_at"] < t0:
            return False
        for g, n in wanted.items():
            rows = [r for r in s["replicas"] if r["service"] == g]
            wanted_up = [r for r in rows if r["want_running"]]  # a replica the user stopped stays stopped
            ready = [r for r in wanted_up if r["state"] == "running" and r["health"] in ("healthy", "-")]
            if s["scale"].get(g) != n or len(rows) != n or len(ready) != len(wanted_up):
                return False
        return True

    state = _wait_state(run_dir, done, timeout_s)
    if state is None:
        fail(f"scale: not done within {timeout_s:.0f} s", 1)
    err.print("scaled " + ", ".join(f"{g} to {n}" for g, n in wanted.items()))
    table_out.print(ps_table(state))


@app.command()
def down(file: File = DEFAULT_FILE, host: Host = None, runs_dir: RunsDir = Path("runs"),
         timeout_s: Timeout = 30.0) -> None:
    """Stop every replica and the supervisor; leaves no process behind (leftovers are killed by pid)."""
    cf, _, run_dir = _open(file, host, runs_dir)
    state = read_state(run_dir)
    sup = supervisor_alive(state)
    if state is None:
        fail(f"cluster {cf.name} has no run directory at {run_dir}", 1)
    if sup is not None:
        send(run_dir, "down")
        try:
            sup.wait(timeout_s)
        except Exception:  # psutil.TimeoutExpired: the supervisor is stuck; leftovers go below
            sup.kill()
    rows = (read_state(run_dir) or state)["replicas"] + state["replicas"]
    killed = kill_leftovers(rows)
    n = len(state["replicas"])
    err.print(f"cluster {cf.name} down: {n} replicas stopped" + (f", {len(killed)} leftovers killed" if killed else ""))
