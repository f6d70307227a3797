"""``hwrom up --view``: the view as its own process on the run directory, started with the run.

A process of its own, so the page's work never takes the run's interpreter. It only reads
the run directory; it is stopped by its pid when ``hwrom up`` ends.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class ViewProcess:
    """A run's ``tick``: at its first call, starts ``hwrom view RUN_DIR`` and says the URL (``say``)."""

    def __init__(self, say: Callable[[str], None], host: str = "127.0.0.1", port: int = 0) -> None:
        self.say, self.host, self.port = say, host, port
        self.proc: subprocess.Popen | None = None
        self.url: str | None = None

    def __call__(self, client: Any, group: Any, run_dir: Path, ending: bool = False) -> None:
        if self.proc is not None:
            return
        port = self.port or free_port(self.host)
        self.url = f"http://{self.host}:{port}/"
        from hwrom_net.lifecycle import die_with

        parent = os.getpid()
        # the page goes with the run even when `hwrom up` itself is killed (the kernel's parent-death signal)
        orphan_guard = (lambda: die_with(parent, signal.SIGTERM)) if sys.platform.startswith("linux") else None
        with open(run_dir / "view.log", "wb") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "hwrom.cli.main", "view", str(run_dir), "--host",
                                          self.host, "--port", str(port)],
                                         stdout=subprocess.DEVNULL, stderr=log, preexec_fn=orphan_guard)
        self.say(f"view: {self.url} (the run live; hwrom view {run_dir} replays it later)")

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the view process by its pid (SIGTERM, then SIGKILL)."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout_s)

    def finish(self, interactive: bool) -> None:
        """At the run's end: in a terminal, keep the page up for the finished run until Ctrl-C; then stop."""
        try:
            if interactive and self.proc is not None and self.proc.poll() is None:
                self.say(f"view: {self.url} shows the finished run; Ctrl-C to stop")
                self.proc.wait()
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
