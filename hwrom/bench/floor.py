"""The raw Zenoh floor under an auction round: one publish to N processes that each decode and reply.

The auction benchmark compares one real contract-net round against this floor:
a pinger publishes one real :class:`~schemas.CallForProposals` (one ``visit``
item) and N responder processes (Zenoh clients of one router) each decode it
with the one codec, build a :class:`~schemas.Propose` with one bid and put it
back. Nothing else happens in a responder, so the difference between a round
and the floor is what the protocol itself costs.

Key expressions, under ``hwrom/<society>/`` (to be listed in ``docs/protocol.md``):

=========================  ===============================================
``floor/ping``             the call for proposals, pinger to every responder
``floor/pong/<pinger>``    each responder's proposal, back to the pinger
``floor/alive/<id>``       liveliness token of a responder; kept apart from
                           ``alive/<id>`` so it is never mistaken for a robot
=========================  ===============================================

Run a responder::

    python -m hwrom.bench.floor responder --connect tcp/127.0.0.1:7447 --society S --id ID --lease-ms 1000

Measure (an embedded router on loopback unless ``--connect`` is given)::

    python -m hwrom.bench.floor measure --n 10 --n 30 --n 60 --rounds 200 --json floor.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import os
import queue
import signal
import subprocess
import sys
import tempfile
import time
import zlib
from typing import IO, Callable, Sequence

from schemas import Bid, CallForProposals, Propose, RemoteInputError, Task, decode, encode

from hwrom_net.keys import Keys, check_ident
from hwrom_net.transport import EmbeddedRouter, Incoming, NetConfig, Transport, install_stop_handlers

log = logging.getLogger(__name__)

def ping_key(keys: Keys) -> str:
    return keys.floor_ping


def pong_key(keys: Keys, pinger: str) -> str:
    return keys.floor_pong(pinger)


def alive_key(keys: Keys, responder: str) -> str:
    return keys.floor_alive(responder)


def alive_all(keys: Keys) -> str:
    return keys.floor_alive_all


# --- responder ----------------------------------------------------------------


class Responder:
    """Bytes in, reply out: what a responder does with one ping payload (no I/O).

    Garbage and messages other than a call for proposals are counted, logged
    (the first few) and dropped.
    """

    _LOG_FIRST = 10  #: malformed payloads logged at warning level; the rest at debug

    def __init__(self, keys: Keys, responder_id: str) -> None:
        self.keys = keys
        self.id = check_ident(responder_id, "responder id")
        # A fixed price per responder: costing is not what the floor measures.
        self.price = (zlib.crc32(self.id.encode()) % 10_000) / 100.0
        self.answered = 0
        self.dropped = 0

    def handle(self, payload: bytes | None) -> tuple[str, bytes] | None:
        """The (key, payload) to put in answer to ``payload``, or None to drop it."""
        try:
            msg = decode(payload if payload is not None else b"")
        except RemoteInputError as exc:
            return self._drop(f"malformed ping: {exc}")
        if not isinstance(msg, CallForProposals):
            return self._drop(f"unexpected {msg.kind} on the ping key")
        reply = Propose(msg_id=f"{self.id}-{self.answered}", sender=self.id, term=msg.term, team=msg.team,
                        to=msg.sender, auction_id=msg.auction_id,
                        bids=(Bid(task_id=msg.items[0].id, price=self.price),))
        self.answered += 1
        return pong_key(self.keys, msg.sender), encode(reply)

    def _drop(self, why: str) -> None:
        self.dropped += 1
        log.log(logging.WARNING if self.dropped <= self._LOG_FIRST else logging.DEBUG,
                "%s: dropped #%d: %s", self.id, self.dropped, why)
        return None


_STOP = Incoming("stop", "")  #: put on the inbox by the signal handler to wake the loop
_WAKE_S = 0.5  #: s, the responder loop wakes at least this often


def run_responder(endpoint: str, society: str, responder_id: str, lease_ms: int = 1000) -> int:
    """Answer pings until SIGTERM or SIGINT; returns the exit status (0).

    The Transport is closed on every exit path.

    Raises:
        ValueError: a bad society or responder id.
        zenoh.ZError: the session could not be opened.
    """
    keys = Keys(society)
    handler = Responder(keys, responder_id)
    # SimpleQueue: its put may be called from a signal handler (queue.Queue's may
    # deadlock on its own lock if the signal lands while the loop holds it).
    inbox: "queue.SimpleQueue[Incoming]" = queue.SimpleQueue()
    install_stop_handlers(lambda: inbox.put_nowait(_STOP))
    transport = Transport(NetConfig(mode="client", connect=(endpoint,), lease_ms=lease_ms),
                          inbox=inbox)  # type: ignore[arg-type]  # same put_nowait/get
    try:
        transport.subscribe(ping_key(keys), "ping")
        # Declared after the subscriber: whoever sees the token can already reach it.
        transport.token(alive_key(keys, handler.id))
        while True:
            try:
                # The handler's sentinel wakes the loop at once; the timeout is a safety
                # net for a signal the kernel hands to one of zenoh's threads, whose
                # Python handler then runs only when this thread next wakes up.
                item = inbox.get(timeout=_WAKE_S)
            except queue.Empty:
                continue
            if item is _STOP:
                break
            out = handler.handle(item.payload)
            if out is not None:
                transport.put(*out)
    finally:
        transport.close()
        log.info("%s: answered %d, dropped %d", handler.id, handler.answered, handler.dropped)
    return 0


# --- measuring ----------------------------------------------------------------

_run_ids = itertools.count()


def cfp_payload(pinger: str, round_no: int) -> tuple[str, bytes]:
    """(auction id, encoded call for proposals with one ``visit`` item) for one round."""
    auction_id = f"{pinger}-a{round_no}"
    task = Task(id=f"{pinger}-t{round_no}", kind="visit",
                params={"x": float(round_no % 40), "y": float(round_no % 30)})
    cfp = CallForProposals(msg_id=f"{pinger}-m{round_no}", sender=pinger, auction_id=auction_id,
                           items=(task,), deadline_s=1.0)
    return auction_id, encode(cfp)


class FloorRig:
    """``n`` responder processes and a pinger, alive together, for rounds run one at a time.

    The pinger connects to ``endpoint``, the responders to ``responder_endpoint``
    (default the same). Use as a context manager; leaving it always stops every responder by pid
    (SIGTERM, then SIGKILL after ``stop_timeout_s``, default 5 s + 0.1 s per
    responder) and closes the pinger's session. Interleave :meth:`round` with
    the product's rounds so that load hits both alike.

    Raises (on entry):
        ValueError: ``n`` < 1.
        RuntimeError: a responder exited, or not all were alive within ``start_timeout_s``
            (default 15 s + 0.5 s per responder: each start imports zenoh and pydantic,
            about 0.5 s of CPU).
    """

    def __init__(self, endpoint: str, society: str, n: int, *, lease_ms: int = 1000,
                 start_timeout_s: float | None = None, stop_timeout_s: float | None = None,
                 round_timeout_s: float = 2.0, responder_endpoint: str | None = None) -> None:
        if n < 1:
            raise ValueError(f"need n >= 1, got {n}")
        self.endpoint, self.n, self.lease_ms = endpoint, n, lease_ms
        self.responder_endpoint = responder_endpoint or endpoint  #: another router: one more hop each way
        self.keys = Keys(society)
        self.pinger = f"floor-{os.getpid()}-{next(_run_ids)}"
        self.ids = {f"{self.pinger}-r{i}" for i in range(n)}
        self.start_timeout_s = 15.0 + 0.5 * n if start_timeout_s is None else start_timeout_s
        self.stop_timeout_s = 5.0 + 0.1 * n if stop_timeout_s is None else stop_timeout_s
        self.round_timeout_s = round_timeout_s
        # SimpleQueue: the cheapest hand-off from zenoh's callback threads, which the
        # floor pays once per reply.
        self.inbox: "queue.SimpleQueue[Incoming]" = queue.SimpleQueue()
        self.procs: list[subprocess.Popen[bytes]] = []
        self._logs: list[IO[bytes]] = []
        self._rounds = itertools.count()
        self.transport: Transport | None = None

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def __enter__(self) -> "FloorRig":
        try:
            self.transport = Transport(NetConfig(mode="client", connect=(self.endpoint,), lease_ms=self.lease_ms),
                                       inbox=self.inbox)  # type: ignore[arg-type]  # same put_nowait/get
            self.transport.subscribe(pong_key(self.keys, self.pinger), "pong")
            self.transport.watch_alive(alive_all(self.keys), "alive")
            self.transport.publisher(ping_key(self.keys))  # declared early so routes exist by the first round
            for rid in sorted(self.ids):
                err = tempfile.TemporaryFile()
                self._logs.append(err)
                self.procs.append(subprocess.Popen(
                    [sys.executable, "-m", "hwrom.bench.floor", "responder", "--connect", self.responder_endpoint,
                     "--society", self.keys.society, "--id", rid, "--lease-ms", str(self.lease_ms)],
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err))
            _wait_alive(self.inbox, self.keys, self.ids, self.procs, self._logs,
                        time.monotonic() + self.start_timeout_s)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        stop_processes(self.procs, self.stop_timeout_s)
        if self.transport is not None:
            self.transport.close()
        for f in self._logs:
            f.close()
        self._logs.clear()

    def round(self, strict: bool = True) -> float | None:
        """Milliseconds from publishing one call to the last of the ``n`` replies.

        Returns None if a lax (``strict=False``) round missed a reply within ``round_timeout_s``.

        Raises:
            TimeoutError: a strict round missed replies.
            RuntimeError: a responder died during the round.
        """
        assert self.transport is not None, "use FloorRig as a context manager"
        return _one_round(self.transport, self.inbox, self.keys, self.pinger, next(self._rounds), self.ids,
                          self.round_timeout_s, strict)

    def warm_up(self, rounds: int) -> None:
        """``rounds`` unrecorded rounds; one that loses a reply while routes settle is tried again.

        Raises:
            TimeoutError: more than ``max(5, rounds)`` warm-up rounds missed replies.
        """
        warmed = misses = 0
        while warmed < rounds:
            if self.round(strict=False) is None:
                misses += 1
                if misses > max(5, rounds):
                    raise TimeoutError(f"{misses} warm-up rounds missed replies")
            else:
                warmed += 1


def measure_floor(endpoint: str, society: str, n: int, rounds: int, warmup: int = 20, *,
                  lease_ms: int = 1000, start_timeout_s: float | None = None,
                  round_timeout_s: float = 2.0, stop_timeout_s: float | None = None,
                  on_ready: Callable[[Sequence[int]], None] | None = None) -> list[float]:
    """Milliseconds from publishing one call for proposals to the last of ``n`` replies, per round.

    A :class:`FloorRig` run alone: ``warmup`` unrecorded rounds then ``rounds``
    recorded ones. ``on_ready`` gets the responder pids once all are alive.

    Raises:
        ValueError: ``n`` < 1, or ``rounds`` or ``warmup`` negative.
        RuntimeError: a responder exited, or not all were alive in time (see :class:`FloorRig`).
        TimeoutError: a recorded round missed replies for ``round_timeout_s``.
    """
    if n < 1 or rounds < 0 or warmup < 0:
        raise ValueError(f"need n >= 1, rounds >= 0, warmup >= 0; got {n}, {rounds}, {warmup}")
    with FloorRig(endpoint, society, n, lease_ms=lease_ms, start_timeout_s=start_timeout_s,
                  stop_timeout_s=stop_timeout_s, round_timeout_s=round_timeout_s) as rig:
        if on_ready is not None:
            on_ready(rig.pids)
        rig.warm_up(warmup)
        return [rig.round(strict=True) for _ in range(rounds)]  # type: ignore[misc]  # strict: never None


def _wait_alive(inbox: "queue.SimpleQueue[Incoming]", keys: Keys, want: set[str],
                procs: list[subprocess.Popen[bytes]], logs: list[IO[bytes]], deadline: float) -> None:
    alive: set[str] = set()
    while alive != want:
        for p, err in zip(procs, logs):
            if p.poll() is not None:
                raise RuntimeError(f"responder pid {p.pid} exited with {p.returncode}: {_tail(err)}")
        left = deadline - time.monotonic()
        if left <= 0:
            raise RuntimeError(f"only {len(alive)} of {len(want)} responders alive in time")
        try:
            item = inbox.get(timeout=min(left, 0.1))
        except queue.Empty:
            continue
        if item.tag == "alive":
            rid = Keys.last_segment(item.key)
            if rid in want and item.alive:
                alive.add(rid)
            elif rid in want:
                alive.discard(rid)


def _one_round(transport: Transport, inbox: "queue.SimpleQueue[Incoming]", keys: Keys, pinger: str, round_no: int,
               want: set[str], timeout_s: float, strict: bool) -> float | None:
    """Publish one call and wait for every reply: milliseconds, or None if a lax round timed out."""
    auction_id, payload = cfp_payload(pinger, round_no)
    got: set[str] = set()
    t0 = time.perf_counter()
    transport.put(ping_key(keys), payload)
    deadline = t0 + timeout_s
    while got != want:
        left = deadline - time.perf_counter()
        if left <= 0:
            if strict:
                raise TimeoutError(f"round {round_no}: {len(got)} of {len(want)} replies in {timeout_s} s")
            return None
        try:
            item = inbox.get(timeout=left)
        except queue.Empty:
            continue
        if item.tag == "alive":
            rid = Keys.last_segment(item.key)
            if rid in want and not item.alive:
                raise RuntimeError(f"responder {rid} died during round {round_no}")
            continue
        try:
            msg = decode(item.payload or b"")
        except RemoteInputError as exc:
            log.warning("dropped a malformed reply: %s", exc)
            continue
        if isinstance(msg, Propose) and msg.auction_id == auction_id and msg.sender in want:
            got.add(msg.sender)
    return (time.perf_counter() - t0) * 1000.0


def stop_processes(procs: Sequence[subprocess.Popen[bytes]], timeout_s: float = 3.0) -> None:
    """SIGTERM every process still running, wait up to ``timeout_s`` in all, then SIGKILL the rest."""
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("pid %d ignored SIGTERM; killing it", p.pid)
            p.kill()
            p.wait()


def _tail(f: IO[bytes], limit: int = 2000) -> str:
    f.seek(0)
    return f.read()[-limit:].decode(errors="replace").strip()


def summarise(samples: Sequence[float]) -> dict[str, float | int]:
    """``{"median_ms", "p99_ms", "n"}`` of round times in milliseconds.

    Raises:
        ValueError: no samples, or a sample that is not finite.
    """
    import numpy as np  # here, not at the top: responders start faster without numpy

    arr = np.asarray(samples, dtype=np.float64)
    if arr.size == 0 or not np.isfinite(arr).all():
        raise ValueError("summarise needs at least one sample, all finite")
    return {"median_ms": float(np.percentile(arr, 50)), "p99_ms": float(np.percentile(arr, 99)),
            "n": int(arr.size)}


# --- command line ---------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hwrom.bench.floor", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    resp = sub.add_parser("responder", help="answer calls for proposals until SIGTERM")
    resp.add_argument("--connect", required=True, help="router endpoint, e.g. tcp/127.0.0.1:7447")
    resp.add_argument("--society", default="default")
    resp.add_argument("--id", required=True, dest="responder_id")
    resp.add_argument("--lease-ms", type=int, default=1000)
    meas = sub.add_parser("measure", help="print the floor's round time for N responders")
    meas.add_argument("--connect", default=None, help="router endpoint; default: an embedded router")
    meas.add_argument("--society", default="floor")
    meas.add_argument("--n", type=int, action="append", required=True, help="responders; repeatable")
    meas.add_argument("--rounds", type=int, default=200)
    meas.add_argument("--warmup", type=int, default=20)
    meas.add_argument("--lease-ms", type=int, default=1000)
    meas.add_argument("--json", default=None, help="write the results to this file")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if args.command == "responder":
        return run_responder(args.connect, args.society, args.responder_id, args.lease_ms)
    return _measure_cli(args)


def _measure_cli(args: argparse.Namespace) -> int:
    router = EmbeddedRouter(lease_ms=args.lease_ms) if args.connect is None else None
    endpoint = args.connect or router.endpoint  # type: ignore[union-attr]
    results = []
    try:
        for n in args.n:
            samples = measure_floor(endpoint, args.society, n, args.rounds, args.warmup, lease_ms=args.lease_ms)
            stats = summarise(samples)
            results.append({"n": n, "rounds": stats["n"], "median_ms": stats["median_ms"],
                            "p99_ms": stats["p99_ms"], "samples_ms": samples})
            print(f"n={n:4d}  rounds={stats['n']}  median={stats['median_ms']:.2f} ms  "
                  f"p99={stats['p99_ms']:.2f} ms", flush=True)
    finally:
        if router is not None:
            router.close()
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"endpoint": endpoint, "embedded_router": router is not None, "results": results}, f,
                      indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
