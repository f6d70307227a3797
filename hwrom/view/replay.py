"""``hwrom replay``: a finished (or killed) run drawn with matplotlib: PNG, GIF (pillow), MP4 (ffmpeg).

The PNG has the robots' trajectories in their team's colour, each fault injected as a red
cross where its target was, captures as black stars, and the organisation tree at chosen
moments beside the map. The GIF and MP4 animate the map with the tree of each moment.
Every picture is drawn from :class:`~hwrom.view.history.History`, as the browser view is.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display: files only

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from .history import History  # noqa: E402
from .palette import FAULT, IDLE, PALETTE, team_colour  # noqa: E402,F401

FORMATS = (".png", ".gif", ".mp4")


class ReplayError(ValueError):
    """A replay that cannot be made (bad output name, no ffmpeg for .mp4); one line."""


def draw_arena(ax: Axes, arena: dict) -> None:
    w, h = float(arena.get("width", 40.0)), float(arena.get("height", 30.0))
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=2, ec="#333333"))
    for o in arena.get("obstacles") or ():
        if o.get("shape") == "circle":
            ax.add_patch(Circle((o["x"], o["y"]), o["r"], color="#666666"))
        elif o.get("shape") == "rect":
            ax.add_patch(Rectangle((o["x"] - o["w"] / 2, o["y"] - o["h"] / 2), o["w"], o["h"], color="#666666"))
    for g in arena.get("goals") or ():
        ax.plot(g["x"], g["y"], marker="P", ms=10, color="#444444", ls="none")
    ax.set_xlim(-0.5, w + 0.5)
    ax.set_ylim(-0.5, h + 0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def tree_lines(tree: dict, depth: int = 0) -> list[tuple[str, int]]:
    """The organisation tree as indented lines with each node's level (the colour follows the team)."""
    node = "society" if tree["level"] == 0 else tree["id"]
    income = f" income {tree['income']:.2f}" if tree.get("income") else ""
    out = [("  " * depth + f"{node} L{tree['level']} leader {tree['leader'] or '-'} term {tree['term']}"
            f" {tree['state']}{income}", depth)]
    for t in tree["tasks"]:
        if not any(c["id"] == t["id"] for c in tree["children"]):
            price = f" {t['price']:.2f}" if t.get("price") is not None else ""
            out.append(("  " * (depth + 1) + f"{t['id']}: {t['holder'] or '-'} {t['state']}{price}", depth + 1))
    for c in tree["children"]:
        out += tree_lines(c, depth + 1)
    return out


def draw_tree(ax: Axes, state: dict, title: str) -> None:
    ax.axis("off")
    ax.set_title(title, loc="left", fontsize=9)
    order = state["team_order"]
    lines = tree_lines(state["tree"])
    size = 7 if len(lines) < 30 else 5
    for i, (text, _) in enumerate(lines):
        team = next((t for t in order if text.strip().startswith(t)), None)
        ax.text(0.0, 1.0 - i * 0.034 * size / 7, text, transform=ax.transAxes, fontsize=size, family="monospace",
                va="top", color=team_colour(team, order) if team else "#222222")


def trajectories(hist: History) -> dict[str, list[tuple[float, float, str | None]]]:
    """Per body, its place at each trace and the team it worked for then."""
    out: dict[str, list[tuple[float, float, str | None]]] = {}
    for t in hist.frame_times():
        org = hist.org_at(t)
        for b in hist.bodies_at(t):
            out.setdefault(b.id, []).append((b.x, b.y, org.team_of(b.id) if b.kind == "robot" else "evader"))
    return out


def render_png(hist: History, out: Path, at: list[float] | None = None) -> None:
    """Trajectories, faults and captures on the map, and the tree at each of ``at`` (s; default: just before
    and a second after the first fault, and the end)."""
    end = hist.duration
    faults = hist.faults()
    moments = at if at else ([faults[0]["t"] - 0.5, faults[0]["t"] + 1.0] if faults else []) + [end]
    moments = [min(max(0.0, m), end) for m in moments]
    fig = plt.figure(figsize=(6 + 4 * len(moments), 6), dpi=100)
    grid = fig.add_gridspec(1, 1 + len(moments), width_ratios=[1.6] + [1.0] * len(moments))
    ax = fig.add_subplot(grid[0, 0])
    draw_arena(ax, hist.arena)
    order = hist.team_order()
    segs: dict[str, list] = {"team": [], "idle": [], "evader": []}
    colours: dict[str, list] = {"team": [], "idle": [], "evader": []}
    for bid, path in trajectories(hist).items():
        for (x0, y0, team), (x1, y1, _) in zip(path, path[1:]):
            kind = "evader" if team == "evader" else "idle" if team is None else "team"
            segs[kind].append([(x0, y0), (x1, y1)])
            colours[kind].append("#555555" if kind == "evader" else team_colour(team, order))
    for kind, width, style, z in (("idle", 0.8, "-", 1), ("evader", 0.8, ":", 2), ("team", 1.6, "-", 3)):
        ax.add_collection(LineCollection(segs[kind], colors=colours[kind] or None, linewidths=width,
                                         linestyles=style, zorder=z))
    final = hist.state_at(end)
    for b in final["bodies"]:
        if b["captured"]:
            ax.plot(b["x"], b["y"], marker="*", ms=14, color="black", ls="none")
            ax.annotate(b["id"], (b["x"], b["y"]), fontsize=7, xytext=(4, 4), textcoords="offset points")
    for f in hist.faults():
        if f["x"] is not None:
            ax.plot(f["x"], f["y"], marker="X", ms=16, color=FAULT, mec="white", ls="none")
            ax.annotate(f"{f['action']} {f['target']} +{f['t']:.0f}s", (f["x"], f["y"]), color=FAULT, fontsize=8,
                        xytext=(6, -12), textcoords="offset points")
    handles = [plt.Line2D([], [], color=team_colour(t, order), lw=3, label=t) for t in order]
    handles.append(plt.Line2D([], [], color=IDLE, lw=3, label="no team"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=min(4, len(handles)),
              fontsize=8, frameon=False)
    ax.set_title(f"{hist.arena.get('name') or 'run'}: {end:.0f} s", fontsize=10)
    for i, m in enumerate(moments):
        draw_tree(fig.add_subplot(grid[0, 1 + i]), hist.state_at(m), f"organisation at +{m:.1f} s")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def draw_frame(ax: Axes, state: dict, arena: dict) -> None:
    """The map at one moment: bodies with heading, team colours, leaders ringed, capture rings."""
    ax.clear()
    draw_arena(ax, arena)
    order = state["team_order"]
    where = {b["id"]: b for b in state["bodies"]}
    for ring in state["rings"]:
        e = where.get(ring["target"])
        if e is not None:
            ax.add_patch(Circle((e["x"], e["y"]), float(arena.get("capture_radius", 1.5)), fill=False, ls="--",
                                ec=team_colour(ring["team"], order)))
    for b in state["bodies"]:
        if b["kind"] == "robot":
            colour = "#dddddd" if b["dead"] else team_colour(b["team"], order)
            ax.add_patch(Circle((b["x"], b["y"]), 0.45, color=colour, ec="black" if b["leader"] else colour,
                                lw=2.5 if b["leader"] == "society" else 1.2))
            ax.plot([b["x"], b["x"] + 0.8 * math.cos(b["heading"])], [b["y"], b["y"] + 0.8 * math.sin(b["heading"])],
                    color="black", lw=1)
            if b["dead"]:
                ax.plot(b["x"], b["y"], marker="X", ms=10, color=FAULT, ls="none")
        elif b["kind"] == "evader":
            ax.plot(b["x"], b["y"], marker="*" if b["captured"] else "o", ms=12 if b["captured"] else 8,
                    color="black", ls="none")
        else:
            ax.add_patch(Rectangle((b["x"] - 0.5, b["y"] - 0.5), 1.0, 1.0, color="#a0522d"))
    soc = state["society"]
    ax.set_title(f"+{state['t']:.1f} s  society leader {soc['leader'] or '-'} term {soc['term']}", fontsize=9)


def frame_times(hist: History, fps: float, speed: float) -> list[float]:
    """The run times (s) of an animation's frames: ``speed`` s of run per s of film, ``fps`` frames a second."""
    step = speed / fps
    n = int(hist.duration / step) + 1
    return [i * step for i in range(n)]


def render_animation(hist: History, out: Path, fps: float = 10.0, speed: float = 4.0) -> int:
    """A GIF (pillow) or MP4 (ffmpeg) of the run; returns the number of frames.

    Raises:
        ReplayError: .mp4 asked for and no ``ffmpeg`` on PATH.
    """
    if out.suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ReplayError("an .mp4 needs ffmpeg on PATH (apt-get install ffmpeg); .gif needs nothing more")
    times = frame_times(hist, fps, speed)
    fig, (ax, tx) = plt.subplots(1, 2, figsize=(10, 5), dpi=72, gridspec_kw={"width_ratios": [1.5, 1.0]})
    arena = hist.arena

    def update(i: int) -> list:
        state = hist.state_at(times[i])
        draw_frame(ax, state, arena)
        tx.clear()
        draw_tree(tx, state, "organisation")
        return []

    anim = animation.FuncAnimation(fig, update, frames=len(times), blit=False)
    writer = animation.PillowWriter(fps=fps) if out.suffix == ".gif" else animation.FFMpegWriter(fps=fps)
    anim.save(str(out), writer=writer)
    plt.close(fig)
    return len(times)


def render(hist: History, out: Path, at: list[float] | None = None, fps: float = 10.0, speed: float = 4.0) -> int:
    """Write ``out`` by its suffix; returns the frames written (1 for a PNG).

    Raises:
        ReplayError: an unknown suffix, or .mp4 without ffmpeg.
    """
    if out.suffix not in FORMATS:
        raise ReplayError(f"--out {out}: the name must end in {', '.join(FORMATS)}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".png":
        render_png(hist, out, at)
        return 1
    return render_animation(hist, out, fps, speed)
