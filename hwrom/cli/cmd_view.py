"""``hwrom view`` (the browser dashboard) and ``hwrom replay`` (pictures of a run)."""

from __future__ import annotations

import webbrowser
from pathlib import Path
from typing import Annotated

import typer

from .common import Society, err, fail, keys_for, net_for

RunDirArg = Annotated[Path, typer.Argument(help="A run directory (runs/<time>), finished or still running")]


def view(
    run_dir: Annotated[Path | None, typer.Argument(help="A run directory (runs/<time>), finished or still running; "
                                                   "or give --connect")] = None,
    connect: Annotated[list[str], typer.Option("--connect", help="Zenoh endpoint of a live society's router "
                                               "(instead of a run directory; repeatable)")] = [],
    society: Society = "default",
    host: Annotated[str, typer.Option("--host", help="Address to listen on (localhost only by default)")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", min=0, max=65535, help="Port (0: any free one)")] = 8765,
    allow_faults: Annotated[bool, typer.Option("--allow-faults", help="Let the page inject faults (kill, pause, "
                                               "partition ...) through `hwrom fault`, with a session token")] = False,
    push_hz: Annotated[float, typer.Option("--push-hz", min=0.5, max=30.0, help="Live states pushed this often, Hz")]
    = 5.0,
    open_browser: Annotated[bool, typer.Option("--open", help="Open the page in the default browser")] = False,
) -> None:
    """Serve a live or finished run to a browser: the arena, the organisation tree, the timeline, playback."""
    if (run_dir is None) == (not connect):
        raise typer.BadParameter("give a run directory or --connect ENDPOINT, not both", param_hint="RUN_DIR")
    try:
        from hwrom.view.history import HistoryError
        from hwrom.view.server import ViewOptions, make_app, serve
        from hwrom.view.source import RunDirSource
    except ImportError as exc:
        fail(f"hwrom view needs the view extra (pip install 'hwrom[view]'): {exc}")
    transport = None
    if run_dir is not None:
        try:
            source = RunDirSource(run_dir)
        except HistoryError as exc:
            fail(str(exc))
        what = f"{'live' if not source.finished() else 'finished'} run {run_dir}"
    else:
        from hwrom.view.connect import ZenohSource, assemble_replies
        from hwrom_net.transport import Transport

        net = net_for(connect, 1000, None)
        try:
            transport = Transport(net)
        except Exception as exc:  # noqa: BLE001 - the transport's own error type stays inside hwrom_net
            fail(f"cannot reach a router at {', '.join(net.connect)}: {str(exc).splitlines()[0]}")
        source = ZenohSource(transport, keys_for(society), assemble_replies)
        source.connect = list(connect)
        what = f"society {society} at {', '.join(connect)}"
    app = make_app(source, ViewOptions(push_hz=push_hz, allow_faults=allow_faults))

    def ready(url: str) -> None:
        err.print(f"hwrom view: {url} ({what}{'; faults allowed' if allow_faults else ''})", highlight=False)
        if open_browser:
            webbrowser.open(url)
    try:
        serve(app, host, port, ready)
    except OSError as exc:
        fail(f"--port {port}: cannot listen on {host}:{port}: {exc.strerror or exc}")
    finally:
        if transport is not None:
            transport.close()


def replay(
    run_dir: RunDirArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output file: .png (trajectories and the tree), "
                                      ".gif or .mp4 (an animation; .mp4 needs ffmpeg)")],
    at: Annotated[list[float], typer.Option("--at", help="PNG: show the organisation at this time, s since the "
                                            "run's start (repeatable; default: around the first fault, and the end)")]
    = [],
    fps: Annotated[float, typer.Option("--fps", min=1.0, max=60.0, help="Animation frames per second")] = 10.0,
    speed: Annotated[float, typer.Option("--speed", min=0.1, max=100.0, help="Animation: run seconds per "
                                         "second of film")] = 4.0,
) -> None:
    """Draw a finished (or killed) run: a PNG, a GIF or an MP4."""
    try:
        from hwrom.view.history import HistoryError, load
        from hwrom.view.replay import ReplayError, render
    except ImportError as exc:
        fail(f"hwrom replay needs the view extra (pip install 'hwrom[view]'): {exc}")
    try:
        frames = render(load(run_dir), out, at or None, fps=fps, speed=speed)
    except (HistoryError, ReplayError) as exc:
        fail(str(exc))
    err.print(f"wrote {out} ({frames} frame{'s' if frames != 1 else ''})", highlight=False)


def export(
    run_dir: RunDirArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output file, .mcap (Foxglove's SceneUpdate for the map, "
                                      "a JSON channel for the organisation)")],
) -> None:
    """Write a run as MCAP for Foxglove or any MCAP reader."""
    try:
        from hwrom.view.export import export_mcap
        from hwrom.view.history import HistoryError, load
    except ImportError as exc:
        fail(f"hwrom export needs the export extra (pip install 'hwrom[export]'): {exc}")
    if out.suffix != ".mcap":
        raise typer.BadParameter(f"{out}: the name must end in .mcap", param_hint="--out")
    try:
        counts = export_mcap(load(run_dir), out)
    except HistoryError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"--out {out}: {exc.strerror or exc}")
    err.print(f"wrote {out} ({', '.join(f'{n} on {topic}' for topic, n in counts.items())})", highlight=False)
