"""Structured run events (:class:`schemas.Event`) as JSON lines, one file per process; and the one reader.

Shared by the robot processes, the world server and the fault harness; optionally
also published (the world sends its events on ``events/world`` for observers).

Crash evidence: each event is handed to the kernel with one ``write(2)`` on an
``O_APPEND`` descriptor as it is recorded, with no user-space buffer. A process
killed by SIGKILL therefore loses nothing it recorded (the page cache belongs to
the kernel, not to the process); only a machine crash can lose the tail, since
nothing is fsynced. One append of one line is also atomic with respect to other
appenders, so a file is never interleaved mid-line. Cost: one syscall per event
(see docs/harness.md for the measured figure).
"""

from __future__ import annotations

import heapq
import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from schemas import Event, encode

#: file name suffix of every process's events
SUFFIX = ".events.jsonl"
#: the merged history a run directory keeps (not itself an input of a merge)
MERGED = "events.jsonl"


class EventLog:
    """Append events to ``<log_dir>/<source>.events.jsonl`` (or nowhere), and to ``publish`` if given.

    Every :meth:`write` reaches the file before it returns (one unbuffered append),
    so a SIGKILL loses no recorded event. ``flush_each`` is accepted for callers
    written before that was always so; it changes nothing.

    Raises:
        OSError: ``log_dir`` cannot be created or the file cannot be opened.
    """

    def __init__(self, log_dir: Path | None, source: str, publish: Callable[[bytes], None] | None = None,
                 flush_each: bool = False) -> None:
        self.source = source
        self._publish = publish
        self._fd: int | None = None
        self.path: Path | None = None
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            self.path = log_dir / f"{source}{SUFFIX}"
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)

    def write(self, name: str, term: int = 0, **data: Any) -> None:
        """Record one event now (wall-clock ``ts``); it is in the file when this returns."""
        self.write_at(time.time(), name, term, **data)

    def write_at(self, ts: float, name: str, term: int = 0, **data: Any) -> None:
        """Record one event that happened at wall-clock ``ts`` (s), e.g. just before a signal was sent."""
        if self._fd is None and self._publish is None:
            return
        raw = encode(Event(ts=ts, robot=self.source, term=term, name=name, data=data))
        if self._fd is not None:
            line = raw + b"\n"
            # a regular file takes the whole line in one write; loop only for the pathological case
            while line:
                line = line[os.write(self._fd, line):]
        if self._publish is not None:
            self._publish(raw)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


# --- reading ------------------------------------------------------------------------------------

def read_events(path: Path) -> list[dict]:
    """The events of one ``*.events.jsonl`` file, in file order, as dicts.

    A line that is not a JSON object with a numeric ``ts`` (a half-written last line
    of a process killed mid-write on an older build, or garbage) is skipped, never
    raised. A missing file reads as no events.
    """
    try:
        text = path.read_text(errors="replace")
    except FileNotFoundError:
        return []
    return parse_events(text.splitlines())


def parse_events(lines: list[str] | list[bytes]) -> list[dict]:
    """The events among ``lines`` (text or bytes, one JSON object each), skipping any line that is not a
    JSON object with a numeric ``ts``."""
    out = []
    for line in lines:
        try:
            e = json.loads(line)
        except ValueError:
            continue
        if isinstance(e, dict) and isinstance(e.get("ts"), (int, float)):
            out.append(e)
    return out


def event_files(run_dir: Path) -> list[Path]:
    """Every process's events file in ``run_dir`` (sorted by name; the merged history excluded)."""
    return sorted(p for p in run_dir.glob(f"*{SUFFIX}") if p.name != MERGED)


def merge(streams: Iterable[list[dict]]) -> list[dict]:
    """Several event lists merged into one ordered by ``ts`` (stable: ties keep stream, then file order)."""
    keyed: list[Iterator[tuple[float, int, int, dict]]] = []
    for s_i, events in enumerate(streams):
        keyed.append(iter(sorted(((float(e["ts"]), s_i, i, e) for i, e in enumerate(events)),
                                 key=lambda k: (k[0], k[1], k[2]))))
    return [k[3] for k in heapq.merge(*keyed, key=lambda k: (k[0], k[1], k[2]))]


def read_run(run_dir: Path) -> list[dict]:
    """The whole history of a run directory: every process's file merged by ``ts``.

    Falls back to the merged ``events.jsonl`` when no per-process file is there.
    """
    files = event_files(run_dir)
    if not files:
        return read_events(run_dir / MERGED)
    return merge(read_events(f) for f in files)


def write_merged(run_dir: Path, events: list[dict] | None = None) -> list[dict]:
    """Write ``events`` (default: :func:`read_run`) to ``<run_dir>/events.jsonl``; returns them."""
    events = read_run(run_dir) if events is None else events
    tmp = run_dir / (MERGED + ".tmp")
    with open(tmp, "w") as fh:
        for e in events:
            fh.write(json.dumps(e, separators=(",", ":")) + "\n")
    tmp.replace(run_dir / MERGED)
    return events
