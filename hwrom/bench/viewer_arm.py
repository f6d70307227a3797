"""The auction benchmark's viewer arm: a live ``hwrom view`` attached to the society, and its effect.

With ``hwrom bench auction --viewer`` every repeat runs twice, one run without a viewer and
one with (their order alternates from repeat to repeat, so a drift of the machine's load
falls on both arms). In the second, a ``hwrom view --connect <router> --society <society>``
process is started beside the robots, waited for until its page answers and its timeline
shows the society's leader (it has queried the organisation at least once), and one SSE
client reads its ``/api/stream`` for the whole run: the view polls the society only when a
page asks, so without a reader it would do nothing. :func:`viewer_effect` compares the arms.
"""

from __future__ import annotations

import json
import threading
import time
import urllib.request
from typing import Any

import numpy as np

from hwrom.view.live import free_port

GOAL = 1.10  #: the round's median with a viewer at most this times the median without
READY_S = 60.0  #: s for the view process to answer and see the leader


class AttachedViewer:
    """A ``hwrom view`` process of ``group`` on ``endpoint``/``society`` and one SSE reader of its stream.

    Entering waits (bounded by ``ready_s``) until ``/api/timeline`` lists an ``elected`` event;
    leaving stops the reader (the process itself is stopped with the group, by pid).

    Raises (on entering): RuntimeError if the view did not answer, or saw no leader, in time.
    """

    def __init__(self, group: Any, endpoint: str, society: str, ready_s: float = READY_S) -> None:
        self.group, self.endpoint, self.society, self.ready_s = group, endpoint, society, ready_s
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.messages = 0  #: SSE messages the reader took
        self.org_queried_after_s: float | None = None
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None
        self._error: str | None = None

    def __enter__(self) -> "AttachedViewer":
        t0 = time.monotonic()
        self.proc = self.group.spawn("viewer", ["hwrom.cli.main", "view", "--connect", self.endpoint, "--society",
                                                self.society, "--port", str(self.port)])
        last = "no answer"
        while time.monotonic() - t0 < self.ready_s:
            try:
                with urllib.request.urlopen(self.url + "api/timeline", timeout=2) as r:
                    if any(e.get("name") == "elected" for e in json.load(r)):
                        self.org_queried_after_s = round(time.monotonic() - t0, 3)
                        break
                    last = "answered, no leader yet"
            except (OSError, ValueError) as exc:
                last = str(exc)
            time.sleep(0.2)
        else:
            raise RuntimeError(f"the viewer at {self.url} was not ready in {self.ready_s:.0f} s ({last})")
        self._reader = threading.Thread(target=self._read, name="sse-reader", daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        try:
            with urllib.request.urlopen(self.url + "api/stream", timeout=10) as r:
                for raw in r:
                    if raw.startswith(b"data: "):
                        self.messages += 1
                    if self._stop.is_set():
                        return
        except OSError as exc:
            if not self._stop.is_set():
                self._error = str(exc)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._reader is not None:
            self._reader.join(5.0)  # the stream pushes at 5 Hz: the reader sees the stop within a message

    def report(self) -> dict:
        """What the viewer did in the run: SSE messages read, s until it had seen the leader, a reader error."""
        return {"sse_messages": self.messages, "ready_after_s": self.org_queried_after_s,
                "reader_error": self._error}


def _median(xs: list[float]) -> float | None:
    return float(np.median(np.asarray(xs, dtype=np.float64))) if xs else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 4) if a and b else None


def viewer_effect(pairs: list[tuple[dict, dict]], goal: float = GOAL) -> dict:
    """The round's median with a viewer over without, from (without, with) runs of the same repeat.

    Each run is a dict with ``samples_ms`` and ``floor_samples_ms`` (ms), or ``error``; a pair with
    an error on either side is skipped and counted in ``pairs_failed``. Returns ``ratio`` (pooled
    median of every with-viewer sample over the pooled median without), ``pair_ratios`` (per repeat)
    with their ``ratio_min``/``ratio_max``, ``floor_ratio`` (the same for the raw Zenoh floor run
    beside the rounds), ``vs_floor`` (``ratio`` / ``floor_ratio``: what is left once the machine's
    own slowing, which the floor feels too, is taken out), ``goal`` and ``within_goal`` (``ratio``
    <= ``goal``; None without a pair).
    """
    ok = [(a, b) for a, b in pairs if "error" not in a and "error" not in b]
    pair_ratios = [_ratio(_median(b["samples_ms"]), _median(a["samples_ms"])) for a, b in ok]
    pair_ratios = [r for r in pair_ratios if r is not None]
    without = [x for a, _ in ok for x in a["samples_ms"]]
    with_ = [x for _, b in ok for x in b["samples_ms"]]
    ratio = _ratio(_median(with_), _median(without))
    floor = _ratio(_median([x for _, b in ok for x in b["floor_samples_ms"]]),
                   _median([x for a, _ in ok for x in a["floor_samples_ms"]]))
    return {"ratio": ratio, "pair_ratios": pair_ratios,
            "ratio_min": min(pair_ratios) if pair_ratios else None,
            "ratio_max": max(pair_ratios) if pair_ratios else None,
            "median_without_ms": _median(without), "median_with_ms": _median(with_),
            "rounds_without": len(without), "rounds_with": len(with_), "floor_ratio": floor,
            "vs_floor": _ratio(ratio, floor),
            "pairs": len(ok), "pairs_failed": len(pairs) - len(ok), "goal": goal,
            "within_goal": None if ratio is None else ratio <= goal}
