"""``hwrom view``'s web server: starlette on localhost, the page's data as JSON and server-sent events.

Routes: ``/`` the page; ``/static/*`` its plain JS modules; ``/api/meta`` the arena and
settings; ``/api/state?t=S`` everything drawn at ``t`` (s since the run's first event;
none: the latest); ``/api/timeline`` the notable events; ``/api/stream`` an SSE stream of
the latest state and new timeline entries while the run is live; ``POST /api/fault`` a fault,
only when the server was started with ``allow_faults``, with the run's session token, and
from the page's own origin. The server only reads the run's files and (for faults) calls
the code of ``hwrom fault``: it never puts on the society's keys by itself.
"""

from __future__ import annotations

import asyncio
import json
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any, AsyncIterator, Callable

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from .palette import FAULT, IDLE, PALETTE
from .source import RunDirSource

STATIC = Path(__file__).parent / "static"
#: faults the page may inject (the ``hwrom fault`` actions); partition takes the radio group as value
#: how far back (s) each push looks for timeline entries another process recorded late
LATE_S = 2.0
PAGE_FAULTS = ("kill", "pause", "resume", "restart", "partition", "actuator", "radio")


@dataclass(frozen=True)
class ViewOptions:
    push_hz: float = 5.0  #: live states pushed this often, Hz
    allow_faults: bool = False
    token: str = ""  #: the session token a fault request must carry (made per server when empty)


#: inject(action, robot, active, value) -> (ok, one-line message); the default calls `hwrom fault`'s code
Injector = Callable[[str, str, bool, float | None], tuple[bool, str]]


def fault_injector(source: Any) -> Injector:
    """Faults through ``hwrom fault``'s own function, recorded in the run directory (when there is one)."""
    import typer

    from hwrom.cli import cmd_fault
    from hwrom.cli.common import err

    def inject(action: str, robot: str, active: bool, value: float | None) -> tuple[bool, str]:
        ok = False
        with err.capture() as cap:  # what `hwrom fault` prints becomes the page's answer
            try:
                run_dir = source.run_dir if source.run_dir.is_dir() else None
                cmd_fault._inject(action, robot, source.society() or "default", list(getattr(source, "connect", [])),
                                  1000, None, run_dir, active=active, value=value)
                ok = True
            except typer.Exit:
                pass  # its one-line error is printed
            except typer.BadParameter as exc:
                err.print(f"error: {exc}")
        return ok, " ".join(cap.get().split())
    return inject


def make_app(source: Any, opts: ViewOptions, inject: Injector | None = None) -> Starlette:
    token = opts.token or secrets.token_urlsafe(24)
    inject = inject or fault_injector(source)

    def state(t: float | None) -> dict:
        with source.lock:
            h = source.history
            return h.state_at(h.duration if t is None else max(0.0, min(t, h.duration)))

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html")

    async def meta(request: Request) -> Response:
        await asyncio.to_thread(source.poll)
        body: dict[str, Any] = {"arena": source.history.arena, "palette": list(PALETTE), "idle": IDLE,
                                "fault_colour": FAULT, "live": not source.finished(),
                                "duration": source.history.duration, "allow_faults": opts.allow_faults,
                                "faults": list(PAGE_FAULTS) if opts.allow_faults else [],
                                "push_hz": opts.push_hz, "run_dir": str(source.run_dir)}
        if opts.allow_faults:
            body["token"] = token  # same-origin only: a foreign page cannot read this response
        return JSONResponse(body)

    async def api_state(request: Request) -> Response:
        raw = request.query_params.get("t")
        try:
            t = None if raw in (None, "") else float(raw)
        except ValueError:
            return JSONResponse({"error": f"t: not a number: {raw!r}"}, status_code=400)
        if t is not None and t != t:
            return JSONResponse({"error": "t: not a number"}, status_code=400)
        await asyncio.to_thread(source.poll)
        return JSONResponse(await asyncio.to_thread(state, t))

    async def api_timeline(request: Request) -> Response:
        await asyncio.to_thread(source.poll)
        with source.lock:
            return JSONResponse(source.history.timeline())

    async def stream(request: Request) -> Response:
        async def events() -> AsyncIterator[bytes]:
            last_t, sent, seen = -1.0, set(), 0
            while True:
                if await request.is_disconnected():
                    return
                await asyncio.to_thread(source.poll)
                with source.lock:
                    # a file read later may hold older events (a process that wrote late, or a whole file
                    # that came at once): look back to the earliest event read since the last push, at least
                    # LATE_S, and send each entry once
                    h = source.history
                    earliest = h.earliest_since(seen)
                    seen = len(h.batches)
                    since = last_t - LATE_S if earliest is None else min(last_t - LATE_S, earliest - 1e-6)
                    new = [x for x in h.timeline(since=since) if _key(x) not in sent]
                sent.update(_key(x) for x in new)
                if new:
                    last_t = max(last_t, new[-1]["t"])
                s = await asyncio.to_thread(state, None)
                payload = {"state": s, "timeline": new, "live": not source.finished()}
                yield f"data: {json.dumps(payload, separators=(',', ':'))}\n\n".encode()
                if source.finished():
                    return
                await asyncio.sleep(1.0 / opts.push_hz)
        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    async def fault(request: Request) -> Response:
        if not opts.allow_faults:
            return JSONResponse({"error": "faults are off: start hwrom view with --allow-faults"}, status_code=403)
        origin = request.headers.get("origin")
        own = f"{request.url.scheme}://{request.headers.get('host', '')}"
        if origin != own:
            return JSONResponse({"error": f"origin {origin!r} refused"}, status_code=403)
        if not secrets.compare_digest(request.headers.get("x-hwrom-token", ""), token):
            return JSONResponse({"error": "bad session token"}, status_code=403)
        try:
            body = await request.json()
            action, robot = body["action"], body["robot"]
            active = bool(body.get("active", True))
            value = None if body.get("value") is None else float(body["value"])
        except (ValueError, KeyError, TypeError) as exc:
            return JSONResponse({"error": f"a fault is {{action, robot[, active, value]}}: {exc}"}, status_code=400)
        if action not in PAGE_FAULTS or not isinstance(robot, str):
            return JSONResponse({"error": f"action: one of {', '.join(PAGE_FAULTS)}"}, status_code=400)
        ok, message = await asyncio.to_thread(inject, action, robot, active, value)
        return JSONResponse({"ok": ok, "message": message}, status_code=200 if ok else 409)

    routes = [Route("/", index), Route("/api/meta", meta), Route("/api/state", api_state),
              Route("/api/timeline", api_timeline), Route("/api/stream", stream),
              Route("/api/fault", fault, methods=["POST"]), Mount("/static", StaticFiles(directory=STATIC))]
    app = Starlette(routes=routes)
    app.state.token = token
    return app


def _key(entry: dict) -> tuple:
    return entry["t"], entry["name"], entry["robot"], entry["text"]


def _listen(host: str, port: int):
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    return sock, f"http://{host}:{sock.getsockname()[1]}/"


def serve(app: Starlette, host: str, port: int, ready: Callable[[str], None] | None = None) -> None:
    """Run ``app`` with uvicorn until interrupted; ``ready(url)`` once it listens (port 0: any free port).

    Raises:
        OSError: the address cannot be bound.
    """
    import uvicorn

    sock, url = _listen(host, port)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off"))
    if ready is not None:
        ready(url)
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()


class Background:
    """``app`` served by uvicorn on a thread of this process (tests, embedding); :meth:`stop` ends it."""

    def __init__(self, app: Starlette, host: str = "127.0.0.1", port: int = 0) -> None:
        import threading

        import uvicorn

        self._sock, self.url = _listen(host, port)
        self._server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off"))
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self._sock]}, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        self._server.should_exit = True
        self._thread.join(timeout_s)
        self._sock.close()
