"""The cost of recording one run event, with and without a user-space buffer (a benchmark).

``python -m hwrom.harness.evcost [--events N] [--repeats R] [--json FILE]`` prints, per way of
writing, the median over ``R`` repeats of the time per event (µs): encoding alone, the old
64 KiB-buffered file (lost on SIGKILL), and :class:`hwrom_net.eventlog.EventLog` (one
``write(2)`` per event, kept on SIGKILL). Every repeat is kept in the JSON. Noisy on a shared
machine: compare the ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from hwrom_net.eventlog import EventLog
from schemas import Event, encode

DATA = {"task": "area.1.2", "robot": "r03", "price": 1.5}


def _encode_only(n: int, _: Path) -> float:
    t = time.perf_counter()
    for _i in range(n):
        encode(Event(ts=time.time(), robot="r01", term=1, name="awarded", data=DATA))
    return time.perf_counter() - t


def _buffered(n: int, d: Path) -> float:
    with open(d / "buffered.events.jsonl", "ab", buffering=1 << 16) as fh:
        t = time.perf_counter()
        for _i in range(n):
            fh.write(encode(Event(ts=time.time(), robot="r01", term=1, name="awarded", data=DATA)) + b"\n")
        return time.perf_counter() - t


def _eventlog(n: int, d: Path) -> float:
    log = EventLog(d, "unbuffered")
    try:
        t = time.perf_counter()
        for _i in range(n):
            log.write("awarded", 1, **DATA)
        return time.perf_counter() - t
    finally:
        log.close()


def measure(events: int, repeats: int) -> dict:
    """Per way: every repeat's µs per event, and their median."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, fn in (("encode_only", _encode_only), ("buffered_64k", _buffered), ("eventlog", _eventlog)):
            samples = [fn(events, Path(tmp)) / events * 1e6 for _ in range(repeats)]
            out[name] = {"median_us": round(statistics.median(samples), 3),
                         "samples_us": [round(s, 3) for s in samples]}
    out["write_cost_us"] = round(out["eventlog"]["median_us"] - out["encode_only"]["median_us"], 3)
    out["ratio_vs_buffered"] = round(out["eventlog"]["median_us"] / out["buffered_64k"]["median_us"], 3)
    return {"events": events, "repeats": repeats, **out}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hwrom.harness.evcost", description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=20000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    if a.events < 1 or a.repeats < 1:
        print("--events and --repeats take a positive number", file=sys.stderr)
        return 2
    r = measure(a.events, a.repeats)
    for k in ("encode_only", "buffered_64k", "eventlog"):
        print(f"{k:14} {r[k]['median_us']:7.2f} us/event (median of {a.repeats})")
    print(f"eventlog's write costs {r['write_cost_us']:.2f} us/event over encoding; "
          f"{r['ratio_vs_buffered']:.2f}x the buffered file")
    if a.json:
        a.json.write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
