"""``hwrom export``: a run directory to MCAP, for Foxglove (and any MCAP reader).

Two channels, both JSON with a JSON schema (no protobuf needed to write or read them):

* ``/scene``, schema ``foxglove.SceneUpdate``: one message per world trace, an entity per body
  (a robot a cylinder in its team's colour with an arrow for its heading, an evader a sphere)
  and, in the first message, the arena (walls and obstacles as cubes and cylinders). Entity
  metadata carries the team and the leader mark.
* ``/organisation``, schema ``hwrom.OrganisationEvent``: each timeline entry (elections, teams,
  awards, hand-overs, captures, faults) with the organisation tree just after it.

Log times are the events' wall-clock times (ns). The schemas are the parts of Foxglove's that
are written here (``foxglove.SceneUpdate`` as Foxglove names it, so it recognises the channel).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from .history import History
from .palette import team_colour

SCENE_SCHEMA = {
    "title": "foxglove.SceneUpdate", "type": "object",
    "properties": {"deletions": {"type": "array"}, "entities": {"type": "array", "items": {
        "type": "object", "properties": {
            "timestamp": {"type": "object"}, "frame_id": {"type": "string"}, "id": {"type": "string"},
            "lifetime": {"type": "object"}, "frame_locked": {"type": "boolean"}, "metadata": {"type": "array"},
            "arrows": {"type": "array"}, "cubes": {"type": "array"}, "spheres": {"type": "array"},
            "cylinders": {"type": "array"}, "lines": {"type": "array"}, "triangles": {"type": "array"},
            "texts": {"type": "array"}, "models": {"type": "array"}}}}},
}
ORG_SCHEMA = {
    "title": "hwrom.OrganisationEvent", "type": "object",
    "properties": {"t": {"type": "number"}, "name": {"type": "string"}, "robot": {"type": ["string", "null"]},
                   "text": {"type": "string"}, "society": {"type": "object"}, "tree": {"type": "object"}},
}
FRAME = "arena"


def _time(ts: float) -> dict:
    sec = int(ts)
    return {"sec": sec, "nsec": int(round((ts - sec) * 1e9)) % 1_000_000_000}


def _rgba(hex_colour: str, a: float = 1.0) -> dict:
    return {"r": int(hex_colour[1:3], 16) / 255, "g": int(hex_colour[3:5], 16) / 255,
            "b": int(hex_colour[5:7], 16) / 255, "a": a}


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> dict:
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def _entity(ts: float, eid: str, **shapes: Any) -> dict:
    base = {"timestamp": _time(ts), "frame_id": FRAME, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
            "lines": [], "triangles": [], "texts": [], "models": []}
    base.update(shapes)
    return base


def arena_entities(ts: float, arena: dict) -> list[dict]:
    w, h = float(arena.get("width", 40.0)), float(arena.get("height", 30.0))
    grey = _rgba("#666666")
    walls = [_pose(w / 2, 0, 0.25), _pose(w / 2, h, 0.25), _pose(0, h / 2, 0.25), _pose(w, h / 2, 0.25)]
    sizes = [(w, 0.1), (w, 0.1), (0.1, h), (0.1, h)]
    cubes = [{"pose": p, "size": {"x": sx, "y": sy, "z": 0.5}, "color": grey} for p, (sx, sy) in zip(walls, sizes)]
    cylinders = []
    for o in arena.get("obstacles") or ():
        if o.get("shape") == "rect":
            cubes.append({"pose": _pose(o["x"], o["y"], 0.25), "size": {"x": o["w"], "y": o["h"], "z": 0.5},
                          "color": grey})
        elif o.get("shape") == "circle":
            cylinders.append({"pose": _pose(o["x"], o["y"], 0.25), "size": {"x": 2 * o["r"], "y": 2 * o["r"], "z": 0.5},
                              "bottom_scale": 1.0, "top_scale": 1.0, "color": grey})
    return [_entity(ts, "arena", cubes=cubes, cylinders=cylinders)]


def scene(ts: float, state: dict) -> list[dict]:
    """One entity per body of ``state`` (a :meth:`History.state_at` answer)."""
    out = []
    for b in state["bodies"]:
        meta = [{"key": "kind", "value": b["kind"]}, {"key": "team", "value": b.get("team") or ""},
                {"key": "leader", "value": b.get("leader") or ""}]
        if b["kind"] == "robot":
            colour = _rgba("#dddddd" if b["dead"] else team_colour(b["team"], state["team_order"]))
            r = 0.5 if b["leader"] else 0.4
            out.append(_entity(ts, b["id"], metadata=meta,
                               cylinders=[{"pose": _pose(b["x"], b["y"], 0.2), "size": {"x": 2 * r, "y": 2 * r, "z": 0.4},
                                           "bottom_scale": 1.0, "top_scale": 1.0, "color": colour}],
                               arrows=[{"pose": _pose(b["x"], b["y"], 0.45, b["heading"]), "shaft_length": 0.5,
                                        "shaft_diameter": 0.08, "head_length": 0.25, "head_diameter": 0.2,
                                        "color": _rgba("#000000")}]))
        else:
            out.append(_entity(ts, b["id"], metadata=meta,
                               spheres=[{"pose": _pose(b["x"], b["y"], 0.3), "size": {"x": 0.6, "y": 0.6, "z": 0.6},
                                         "color": _rgba("#ffffff" if b.get("captured") else "#111111")}]))
    return out


def export_mcap(hist: History, out: Path) -> dict:
    """Write ``hist`` to ``out``; returns how many messages each channel got.

    Raises:
        OSError: ``out`` cannot be written.
    """
    from mcap.writer import Writer

    t0 = hist.t0 or 0.0
    counts = {"/scene": 0, "/organisation": 0}
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="hwrom")
        scene_schema = w.register_schema("foxglove.SceneUpdate", "jsonschema", json.dumps(SCENE_SCHEMA).encode())
        org_schema = w.register_schema("hwrom.OrganisationEvent", "jsonschema", json.dumps(ORG_SCHEMA).encode())
        scene_ch = w.register_channel("/scene", "json", scene_schema)
        org_ch = w.register_channel("/organisation", "json", org_schema)
        messages: list[tuple[int, int, bytes]] = []
        for i, t in enumerate(hist.frame_times()):
            ts = t0 + t
            entities = scene(ts, hist.state_at(t)) + (arena_entities(ts, hist.arena) if i == 0 else [])
            messages.append((int(ts * 1e9), scene_ch, json.dumps({"deletions": [], "entities": entities}).encode()))
        for e in hist.timeline():
            state = hist.state_at(e["t"])
            body = {**e, "society": state["society"], "tree": state["tree"]}
            messages.append((int((t0 + e["t"]) * 1e9), org_ch, json.dumps(body).encode()))
        for seq, (ns, ch, data) in enumerate(sorted(messages, key=lambda m: m[0])):
            w.add_message(ch, log_time=ns, data=data, publish_time=ns, sequence=seq)
            counts["/scene" if ch == scene_ch else "/organisation"] += 1
        w.finish()
    return counts
