"""Sensing shard: a second process that senses and encodes a share of the robots each tick.

At 1000 robots and more, sensing and encoding are most of the world's work
(rays, radio neighbours, one JSON message per robot), and they are a pure
function of the tick's :class:`~world_server.frame.SenseFrame`. So the main
process hands the frame to the shard, senses the first part of the rows
itself while the shard senses the rest, and joins the two lists of
payloads: where a core is free, a tick's sensing can take about half the
wall time (on a machine without one it costs more than it saves: see
docs/world.md). The bytes are exactly those of one process sensing every row (the
split is by rows of one frame, and the frame already holds ``seq`` and the
noise), whatever the split.

The shard is a ``spawn`` process (never fork after Zenoh is open: a forked
Zenoh runtime hangs), started by :class:`SensingShard` and stopped by its
:meth:`SensingShard.close` (send a stop, join, then terminate, then kill,
by pid). It never imports zenoh; it uses only the sensing geometry and the
wire encoder (pymunk is loaded with the package, never used there).

The split adapts: after every tick the main process's share moves towards
the one at which both sides would have finished together, measured by each
side's own sensing time per row.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from . import kernels
from .frame import SenseFrame, sense_rows
from .wire import EncodedSensing, encode_sensing, quote

#: How far the main process's share moves towards the balanced one each tick (0..1).
_ADAPT = 0.3
_SHARE_MIN, _SHARE_MAX = 0.05, 0.95


def _serve(conn: Connection) -> None:
    """The shard's loop: ``(frame, lo, hi)`` in, ``(payloads, neighbours, busy_s, cpu_s)`` out; None stops it."""
    ids: list[str] = []
    quoted: list[bytes] = []
    try:
        kernels.warm_up()
        conn.send("ready")  # imports done: the first tick is not charged for them
        while True:
            msg = conn.recv()
            if msg is None:
                return
            frame, lo, hi, start, new_ids, new_quoted = msg
            # Robot ids only change at the end (bodies are added, never removed): sent once each.
            del ids[start:], quoted[start:]
            ids.extend(new_ids)
            quoted.extend(new_quoted)
            w0, c0 = time.perf_counter(), time.process_time()
            fields = sense_rows(replace(frame, ids=ids), lo, hi)
            out = encode_sensing(**fields, quoted_ids=quoted)
            conn.send((out.payloads, out.neighbours, time.perf_counter() - w0, time.process_time() - c0))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        return  # the main process went away: nothing to sense for


class ShardError(RuntimeError):
    """The shard process died or stopped answering."""


class SensingShard:
    """One sensing shard process and the split of each tick's rows with it.

    Args:
        main_share: first guess of the fraction of rows the main process senses itself
            (it also steps the physics and decodes commands, so less than half).
        reply_timeout_s: how long :meth:`sense_encoded` waits for the shard before
            raising :class:`ShardError`.
    """

    def __init__(self, main_share: float = 0.4, reply_timeout_s: float = 30.0) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_serve, args=(child,), name="hwrom-world-sensing-shard", daemon=True)
        self._proc.start()
        child.close()
        self.main_share = float(main_share)
        self.reply_timeout_s = reply_timeout_s
        self._sent_ids = 0
        self._ready = False
        self._closed = False
        self.cpu_s = 0.0  #: CPU time the shard spent sensing, s (for honest CPU-time figures)
        self.ticks = 0

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Block until the shard process has started and imported what it needs.

        Raises:
            ShardError: it did not start within ``timeout_s``, or died.
        """
        if self._ready:
            return
        try:
            if not self._conn.poll(timeout_s):
                raise ShardError(f"sensing shard (pid {self.pid}) did not start in {timeout_s:g} s")
            got = self._conn.recv()
        except (EOFError, OSError) as exc:
            raise ShardError(f"sensing shard (pid {self.pid}) died while starting: {exc}") from exc
        if got != "ready":
            raise ShardError(f"sensing shard (pid {self.pid}) sent {got!r} instead of ready")
        self._ready = True

    def sense_encoded(self, frame: SenseFrame) -> EncodedSensing:
        """Every row of ``frame`` as wire bytes, the shard sensing the last part.

        Raises:
            ShardError: the shard died, did not start, or did not answer within ``reply_timeout_s``.
        """
        self.wait_ready()
        n = len(frame.rows)
        split = min(n, max(0, int(round(n * self.main_share))))
        ids = frame.ids
        quoted = frame.quoted_ids if frame.quoted_ids is not None else [quote(r) for r in ids]
        start = min(self._sent_ids, len(ids))
        # The shard keeps its own copy of the ids: send only the new ones, not 5000 strings a tick.
        shard_frame = replace(frame, ids=[], quoted_ids=None)
        try:
            self._conn.send((shard_frame, split, n, start, ids[start:], quoted[start:]))
        except (BrokenPipeError, OSError) as exc:
            raise ShardError(f"sensing shard (pid {self.pid}) is gone: {exc}") from exc
        self._sent_ids = len(ids)
        w0 = time.perf_counter()
        mine = encode_sensing(**sense_rows(frame, 0, split), quoted_ids=frame.quoted_ids)
        main_s = time.perf_counter() - w0
        try:
            if not self._conn.poll(self.reply_timeout_s):
                raise ShardError(f"sensing shard (pid {self.pid}) did not answer in {self.reply_timeout_s:g} s")
            payloads, neighbours, shard_s, cpu_s = self._conn.recv()
        except (EOFError, OSError) as exc:
            raise ShardError(f"sensing shard (pid {self.pid}) is gone: {exc}") from exc
        self.cpu_s += cpu_s
        self.ticks += 1
        self._rebalance(split, main_s, n - split, shard_s)
        robots = [frame.ids[i] for i in frame.rows.tolist()]
        return EncodedSensing(robots, mine.payloads + payloads, mine.neighbours + neighbours)

    def _rebalance(self, mine: int, main_s: float, theirs: int, shard_s: float) -> None:
        """Move the main share towards the split at which both sides take equal time."""
        if mine == 0 or theirs == 0 or main_s <= 0 or shard_s <= 0:
            return
        main_rate, shard_rate = mine / main_s, theirs / shard_s  # rows per second
        balanced = main_rate / (main_rate + shard_rate)
        share = self.main_share + _ADAPT * (balanced - self.main_share)
        self.main_share = float(np.clip(share, _SHARE_MIN, _SHARE_MAX))

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the shard: a stop message, then terminate, then kill; always reaps it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout_s)
        self._conn.close()

    def __enter__(self) -> "SensingShard":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
