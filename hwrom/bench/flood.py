"""The TLS handshake flood: how long a valid robot takes to join a secured router while junk arrives.

``python -m hwrom.bench.flood [--rates 0,5,10,20,40] [--trials 5] [--junk garbage|silent]`` starts a
secured embedded router (throwaway keys, the society's access control) in this process, sends
``rate`` junk connections a second to its TLS port from a thread (``garbage``: 512 random bytes, then
close; ``silent``: connect and say nothing until the router drops it), and times a valid client's
``zenoh.open`` with its certificate, ``trials`` times per rate. Prints and writes
``bench-results/flood.json``: per rate, the opens' times (s) and how many failed.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

from hwrom.secure.keystore import Keystore
from hwrom_net.secure import Identity, router_pairs, tls_pairs
from hwrom_net.transport import EmbeddedRouter, NetConfig, Transport

SOCIETY = "flood"


def _flood(host: str, port: int, rate: float, junk: str, stop: threading.Event, sent: list[int]) -> None:
    """Open ``rate`` junk connections a second until ``stop``; silent ones are held open (at most 256)."""
    held: list[socket.socket] = []
    period = 1.0 / rate
    next_at = time.monotonic()
    while not stop.is_set():
        now = time.monotonic()
        if now < next_at:
            stop.wait(next_at - now)
            continue
        next_at += period
        try:
            s = socket.create_connection((host, port), timeout=1.0)
        except OSError:
            continue
        sent[0] += 1
        if junk == "garbage":
            try:
                s.sendall(os.urandom(512))
            except OSError:
                pass
            s.close()
        else:
            held.append(s)
            if len(held) > 256:
                held.pop(0).close()
    for s in held:
        s.close()


def measure(rates: list[float], trials: int, junk: str, open_timeout_s: float = 10.0,
            router_extra: tuple[tuple[str, str], ...] = ()) -> list[dict]:
    """Per rate: the valid client's open times (s), failures, and the junk connections sent."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        store = Keystore.init(Path(d) / "k", SOCIETY, ["r01"])
        pairs = router_pairs(Identity(store.root, "router"), store.roster()) + tuple(router_extra)
        with EmbeddedRouter(protocol="tls", extra=pairs) as router:
            host, port = "127.0.0.1", router.port
            client = NetConfig(connect=(router.endpoint,),
                               extra=tls_pairs(Identity(store.root, "r01"), listen=False) + (
                                   ("connect/timeout_ms", str(int(open_timeout_s * 1000))),
                                   ("connect/exit_on_failure", "true")))
            for rate in rates:
                stop, sent = threading.Event(), [0]
                flood = threading.Thread(target=_flood, args=(host, port, rate, junk, stop, sent), daemon=True) \
                    if rate > 0 else None
                if flood:
                    flood.start()
                    time.sleep(1.0)  # the flood under way before the first open
                times, failed = [], 0
                t_start = time.monotonic()
                for _ in range(trials):
                    t0 = time.monotonic()
                    try:
                        Transport(client).close()
                        times.append(round(time.monotonic() - t0, 4))
                    except Exception:  # noqa: BLE001 - zenoh's "Unable to connect" after the timeout
                        failed += 1
                stop.set()
                if flood:
                    flood.join()
                span = time.monotonic() - t_start + (1.0 if flood else 0.0)
                row = {"rate_per_s": rate, "junk_sent": sent[0], "junk_per_s": round(sent[0] / span, 1),
                       "opens_s": times, "median_open_s": statistics.median(times) if times else None,
                       "failed": failed, "trials": trials}
                print(json.dumps(row))
                out.append(row)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hwrom.bench.flood")
    p.add_argument("--rates", default="0,5,10,20,40")
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--junk", choices=("garbage", "silent"), default="garbage")
    p.add_argument("--accept-timeout-ms", type=int, default=None,
                   help="the router's transport/unicast/accept_timeout (Zenoh's default 10000)")
    p.add_argument("--out", default="bench-results/flood.json")
    a = p.parse_args(argv)
    extra = (("transport/unicast/accept_timeout", str(a.accept_timeout_ms)),) if a.accept_timeout_ms else ()
    rows = measure([float(r) for r in a.rates.split(",")], a.trials, a.junk, router_extra=extra)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps({"junk": a.junk, "accept_timeout_ms": a.accept_timeout_ms, "rows": rows},
                                      indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
