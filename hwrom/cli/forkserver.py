"""A fork server: robot processes forked from one parent that has imported everything already.

Every robot is still its own OS process with its own pid and its own Zenoh session, but it
no longer pays for its own interpreter start and imports: the server imports the modules a
robot needs (zenoh, pydantic, the schemas, the agent), moves every object it made into the
garbage collector's permanent generation (``gc.freeze()``, so that a child's collections do
not write to, and so unshare, the pages it inherited), and then forks one child per request.
The child opens its Zenoh session only after the fork: the server never opens one
(``ZENOH_NOTES.md``: a fork after ``zenoh.open`` hangs the child's ``zenoh.open``).

The server is started with ``subprocess`` (fork + exec, so nothing of its client's state,
Zenoh sessions included, crosses over) and talks to its client over a Unix socket pair, one
JSON object a line:

* client to server: ``{"op": "spawn", "id": K, "module": M, "argv": [...], "env": {...},
  "cwd": D, "log": PATH, "new_session": B}``;
* server to client: ``{"op": "ready", "pid": P}`` once, ``{"op": "spawned", "id": K,
  "pid": P}`` or ``{"op": "error", "id": K, "error": TEXT}`` per request, and
  ``{"op": "exited", "pid": P, "code": C}`` when a child ends (``C`` as
  :attr:`subprocess.Popen.returncode`: negative for a signal).

A child runs ``python -m M argv...`` as :mod:`runpy` runs it, with its output appended to
``log``, its environment replaced by ``env``, and its command line shown as that command
(``setproctitle``), so ``ps`` and the fault harness see it as they see a robot started by
exec. It gets SIGKILL when the server dies, and the server dies with its client (Linux's
parent-death signal), so no robot outlives the run that started it.

Where ``os.fork`` does not exist, :func:`fork_supported` is False and callers start robots
with ``subprocess`` as before.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import json
import os
import random
import select
import shlex
import signal
import socket
import subprocess
import sys
import threading
import traceback
from pathlib import Path

from hwrom_net.lifecycle import die_with

try:
    import setproctitle
except ImportError:  # then ``ps`` shows the fork server's command line for its children
    setproctitle = None  # type: ignore[assignment]

#: what a robot imports before it opens its session: imported once, in the server
PRELOAD = ("zenoh", "pydantic", "schemas", "schemas.scenario", "hwrom_net.transport", "robot_agent.agent")
READY_TIMEOUT_S = 60.0  #: the server's imports on a loaded machine
SPAWN_TIMEOUT_S = 30.0


def fork_supported() -> bool:
    """Whether robots can be forked here (a POSIX ``fork`` and Linux's parent-death signal)."""
    return hasattr(os, "fork") and sys.platform.startswith("linux")


# --- the server --------------------------------------------------------------------------------

def _send(sock: socket.socket, obj: dict) -> None:
    sock.sendall(json.dumps(obj).encode() + b"\n")


def _exit_code(status: int) -> int:
    return os.waitstatus_to_exitcode(status)


def _run_child(req: dict) -> int:
    """In the forked child: become ``python -m module argv...`` and run it; returns its exit code."""
    fd = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    module, argv = req["module"], list(req["argv"])
    if setproctitle is not None:  # before the environment changes: it finds its memory from the environment's
        setproctitle.setproctitle(shlex.join([sys.executable, "-m", module, *argv]))
    if req.get("cwd"):
        os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    random.seed()  # the server's random state is every child's otherwise
    sys.argv = [module, *argv]
    import runpy
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
        return 0
    except SystemExit as exc:
        code = exc.code
        if code is None:
            return 0
        if isinstance(code, int):
            return code
        print(code, file=sys.stderr)
        return 1
    except BaseException:  # noqa: BLE001: the child's last word goes to its log
        traceback.print_exc()
        return 1


def _fork(req: dict, sock: socket.socket, wake: tuple[int, int], server_pid: int) -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(s, signal.SIG_DFL)
        sock.close()
        os.close(wake[0])
        os.close(wake[1])
        if req.get("new_session"):
            os.setsid()
        die_with(server_pid)
        code = _run_child(req)
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def serve(sock: socket.socket, preload: tuple[str, ...] = PRELOAD) -> int:
    """Import ``preload``, freeze the heap, then fork a child per request until the client closes the
    socket; then SIGTERM the children still running and return."""
    for name in preload:
        importlib.import_module(name)
    gc.collect()
    gc.freeze()
    wake = os.pipe()
    os.set_blocking(wake[0], False)
    os.set_blocking(wake[1], False)
    signal.set_wakeup_fd(wake[1])
    signal.signal(signal.SIGCHLD, lambda *_: None)
    for s in (signal.SIGTERM, signal.SIGHUP):  # end as the client's EOF would
        signal.signal(s, lambda *_: None)
    me = os.getpid()
    children: set[int] = set()
    _send(sock, {"op": "ready", "pid": me})
    buf = b""
    stopping = False
    while not stopping:
        ready, _, _ = select.select([sock, wake[0]], [], [])
        if wake[0] in ready:
            try:
                woke = os.read(wake[0], 4096)
            except BlockingIOError:
                woke = b""
            if any(b in (signal.SIGTERM, signal.SIGHUP) for b in woke):
                stopping = True
        _reap(sock, children)
        if sock in ready:
            data = sock.recv(65536)
            if not data:
                break
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                try:
                    req = json.loads(line)
                    pid = _fork(req, sock, wake, me)
                except Exception as exc:  # noqa: BLE001: a bad request is answered, never fatal
                    _send(sock, {"op": "error", "id": req.get("id") if isinstance(req, dict) else None,
                                 "error": str(exc)})
                    continue
                children.add(pid)
                _send(sock, {"op": "spawned", "id": req["id"], "pid": pid})
    for pid in children:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    return 0


def _reap(sock: socket.socket, children: set[int]) -> None:
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        children.discard(pid)
        try:
            _send(sock, {"op": "exited", "pid": pid, "code": _exit_code(status)})
        except OSError:
            return


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hwrom.cli.forkserver", description=__doc__.splitlines()[0])
    p.add_argument("--fd", type=int, required=True, help="the inherited Unix socket's file descriptor")
    p.add_argument("--parent", type=int, required=True, help="pid of the client: we die with it")
    p.add_argument("--preload", action="append", default=None, help="module to import before forking")
    a = p.parse_args(argv)
    die_with(a.parent, signal.SIGTERM)
    sock = socket.socket(fileno=a.fd)
    try:
        return serve(sock, tuple(a.preload) if a.preload else PRELOAD)
    finally:
        sock.close()


# --- the client --------------------------------------------------------------------------------

class ForkedProcess:
    """A child of the fork server, with the part of :class:`subprocess.Popen`'s API the supervisor uses.

    Its exit code comes from the server, which reaps it; signals go to its pid directly.
    """

    def __init__(self, pid: int, args: list[str]) -> None:
        self.pid = pid
        self.args = args
        self.returncode: int | None = None
        self._done = threading.Event()

    def _exited(self, code: int) -> None:
        if self.returncode is None:
            self.returncode = code
        self._done.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Raises: subprocess.TimeoutExpired after ``timeout`` seconds."""
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkServer:
    """The client of one fork server process (started here, with ``subprocess``).

    Raises (at start): RuntimeError when the server does not come up within ``READY_TIMEOUT_S``.
    """

    def __init__(self, log_path: Path, preload: tuple[str, ...] = PRELOAD) -> None:
        mine, theirs = socket.socketpair()
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "ab") as log:
            args = [sys.executable, "-m", "hwrom.cli.forkserver", "--fd", str(theirs.fileno()),
                    "--parent", str(os.getpid())]
            for m in preload:
                args += ["--preload", m]
            self.proc = subprocess.Popen(args, pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL,
                                         stdout=log, stderr=subprocess.STDOUT)
        theirs.close()
        self._sock = mine
        self._lock = threading.Lock()
        self._next_id = 0
        self._replies: dict[int, dict] = {}
        self._replied = threading.Condition(self._lock)
        self._procs: dict[int, ForkedProcess] = {}
        self._early_exits: dict[int, int] = {}
        self._closed = False
        self._reader_file = mine.makefile("rb")
        mine.settimeout(READY_TIMEOUT_S)
        try:
            first = self._reader_file.readline()
        except (TimeoutError, OSError):
            first = b""
        if not first or json.loads(first).get("op") != "ready":
            self.close()
            raise RuntimeError(f"the fork server did not start (see {log_path})")
        mine.settimeout(None)
        self.pid = self.proc.pid
        self._reader = threading.Thread(target=self._read, name="forkserver-reader", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self._reader_file:
            msg = json.loads(line)
            with self._lock:
                if msg["op"] == "exited":
                    proc = self._procs.pop(msg["pid"], None)
                    if proc is None:
                        self._early_exits[msg["pid"]] = msg["code"]
                    else:
                        proc._exited(msg["code"])
                elif msg.get("id") is not None:
                    self._replies[msg["id"]] = msg
                    self._replied.notify_all()
        with self._lock:  # the server is gone, and its children got SIGKILL with it
            self._closed = True
            for proc in self._procs.values():
                proc._exited(-signal.SIGKILL)
            self._procs.clear()
            self._replied.notify_all()

    def spawn(self, module: str, argv: list[str], env: dict[str, str], log_path: Path,
              cwd: str | None = None, new_session: bool = False) -> ForkedProcess:
        """Fork ``python -m module argv...`` (in a session of its own when ``new_session``: no terminal's Ctrl-C).

        Raises: RuntimeError when the server is gone, refuses, or does not answer in time.
        """
        with self._lock:
            if self._closed:
                raise RuntimeError("the fork server is gone")
            self._next_id += 1
            rid = self._next_id
            req = {"op": "spawn", "id": rid, "module": module, "argv": argv, "env": env,
                   "cwd": cwd or os.getcwd(), "log": str(log_path), "new_session": new_session}
            self._sock.sendall(json.dumps(req).encode() + b"\n")
            if not self._replied.wait_for(lambda: rid in self._replies or self._closed, SPAWN_TIMEOUT_S):
                raise RuntimeError(f"the fork server did not answer a spawn of {module} in {SPAWN_TIMEOUT_S:.0f} s")
            reply = self._replies.pop(rid, None)
            if reply is None or reply["op"] != "spawned":
                raise RuntimeError(f"the fork server could not start {module}: "
                                   f"{reply['error'] if reply else 'it is gone'}")
            proc = ForkedProcess(reply["pid"], [sys.executable, "-m", module, *argv])
            if proc.pid in self._early_exits:
                proc._exited(self._early_exits.pop(proc.pid))
            else:
                self._procs[proc.pid] = proc
            return proc

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the server (it SIGTERMs the children still running) and wait for it."""
        try:
            self._sock.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._sock.close()


if __name__ == "__main__":
    sys.exit(main())
