"""Where a view's history comes from: a run directory read as it grows (live or finished).

Reading only: the files are opened for reading, nothing is put on the society's keys. Each
process's events file is read from where the last poll stopped; a half-written last line
waits for its end.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

from hwrom_net.eventlog import MERGED, SUFFIX, parse_events

from .history import History, HistoryError, load_arena


class RunDirSource:
    """A run directory, polled for what its processes recorded since the last poll.

    Raises (from the constructor):
        HistoryError: ``run_dir`` is not a directory.
    """

    def __init__(self, run_dir: Path) -> None:
        if not run_dir.is_dir():
            raise HistoryError(f"{run_dir} is not a run directory")
        self.run_dir = run_dir
        self._offsets: dict[Path, int] = {}
        self._rest: dict[Path, bytes] = {}
        self.lock = threading.Lock()
        self.history = History([], load_arena(run_dir))
        self.poll()
        if not self.history.events and (run_dir / MERGED).is_file():  # an old run kept only the merged file
            self.history.extend(parse_events((run_dir / MERGED).read_bytes().splitlines()))

    def poll(self) -> int:
        """Read what was appended since the last poll into the history; returns how many events."""
        new: list[dict] = []
        for path in sorted(self.run_dir.glob(f"*{SUFFIX}")):
            if path.name == MERGED:
                continue
            try:
                with open(path, "rb") as fh:
                    fh.seek(self._offsets.get(path, 0))
                    chunk = fh.read()
            except OSError:
                continue
            if not chunk:
                continue
            self._offsets[path] = self._offsets.get(path, 0) + len(chunk)
            data = self._rest.pop(path, b"") + chunk
            lines = data.split(b"\n")
            if lines[-1]:
                self._rest[path] = lines[-1]  # not ended yet: the rest of it comes with a later poll
            new += parse_events(lines[:-1])
        if new:
            with self.lock:
                self.history.extend(new)
        if not self.history.arena.get("name"):
            arena = load_arena(self.run_dir)
            if arena.get("name"):
                self.history.arena = arena
        return len(new)

    def finished(self) -> bool:
        """Whether the run has ended: its report is written, or its world recorded its stop."""
        if (self.run_dir / "report.json").is_file():
            return True
        with self.lock:
            return any(e.get("robot") == "world" and e.get("name") == "stopped" for e in self.history.events[-50:])

    def society(self) -> str | None:
        try:
            return json.loads((self.run_dir / "scenario.json").read_text()).get("society")
        except (OSError, ValueError, AttributeError):
            return None
