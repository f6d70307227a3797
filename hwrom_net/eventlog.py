"""Structured run events (:class:`schemas.Event`) as JSON lines, one file per process.

Shared by the robot processes and the world server; optionally also published
(the world sends its events on ``events/world`` for observers).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import IO, Any, Callable

from schemas import Event, encode


class EventLog:
    """Append events to ``<log_dir>/<source>.events.jsonl`` (or nowhere), and to ``publish`` if given.

    ``flush_each`` flushes every line, for low-rate logs a harness reads while the
    process runs; robots leave it off, since they record on the protocol's hot path.
    """

    def __init__(self, log_dir: Path | None, source: str, publish: Callable[[bytes], None] | None = None,
                 flush_each: bool = False) -> None:
        self.source = source
        self._publish = publish
        self._flush_each = flush_each
        self._fh: IO[bytes] | None = None
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            self._fh = open(log_dir / f"{source}.events.jsonl", "ab", buffering=1 << 16)

    def write(self, name: str, term: int = 0, **data: Any) -> None:
        if self._fh is None and self._publish is None:
            return
        raw = encode(Event(ts=time.time(), robot=self.source, term=term, name=name, data=data))
        if self._fh is not None:
            self._fh.write(raw + b"\n")
            if self._flush_each:
                self._fh.flush()
        if self._publish is not None:
            self._publish(raw)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
