"""Structured run events as JSON lines, one file per process."""

from __future__ import annotations

import time
from pathlib import Path
from typing import IO, Any

from schemas import Event, encode


class EventLog:
    """Append :class:`schemas.Event` lines to ``<dir>/<source>.events.jsonl`` (or nowhere)."""

    def __init__(self, log_dir: Path | None, source: str) -> None:
        self.source = source
        self._fh: IO[bytes] | None = None
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
            self._fh = open(log_dir / f"{source}.events.jsonl", "ab", buffering=1 << 16)

    def write(self, name: str, term: int = 0, **data: Any) -> None:
        if self._fh is None:
            return
        ev = Event(ts=time.time(), robot=self.source, term=term, name=name, data=data)
        self._fh.write(encode(ev) + b"\n")

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
