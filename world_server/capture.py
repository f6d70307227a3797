"""The capture rule: when robots have taken an evader (pure numpy and math, no pymunk).

See :func:`capture_check`; the world (:mod:`world_server.physics`) applies it
to every evader after each step and takes a captured one out of the arena.

Units: metres; angles radians.
"""

from __future__ import annotations

import math

import numpy as np

from .sensing import StaticGeometry

CAPTURE_GAP = math.pi  #: rad; a capture needs the evader enclosed with no wider gap


def _surfaces(p: np.ndarray, radius: float, g: StaticGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Clearance (m, disc edge to surface) and unit normals pointing away from every wall and obstacle."""
    x, y = float(p[0]), float(p[1])
    gaps = [x - radius, g.width - x - radius, y - radius, g.height - y - radius]
    normals = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
    if len(g.rects):
        q = np.column_stack([np.clip(x, g.rects[:, 0], g.rects[:, 2]), np.clip(y, g.rects[:, 1], g.rects[:, 3])])
        d = np.array([x, y]) - q
        n = np.hypot(d[:, 0], d[:, 1])
        gaps += (n - radius).tolist()
        normals += (d / np.maximum(n, 1e-12)[:, None]).tolist()
    if len(g.circles):
        d = np.array([x, y]) - g.circles[:, :2]
        n = np.hypot(d[:, 0], d[:, 1])
        gaps += (n - g.circles[:, 2] - radius).tolist()
        normals += (d / np.maximum(n, 1e-12)[:, None]).tolist()
    return np.asarray(gaps), np.asarray(normals).reshape(-1, 2)


def _largest_gap(start: list[float], width: list[float]) -> float:
    """Largest angle (rad) of the circle not covered by the arcs ``[start, start + width]``."""
    arcs = sorted((s % (2 * math.pi), w) for s, w in zip(start, width))
    first = arcs[0][0]
    covered_to = first + arcs[0][1]
    gap = 0.0
    for s, w in arcs[1:]:
        gap = max(gap, s - covered_to)
        covered_to = max(covered_to, s + w)
    return max(gap, first + 2 * math.pi - covered_to, 0.0)


def capture_check(evader: np.ndarray, radius: float, robots: np.ndarray, capture_radius: float,
                  capture_count: int, geometry: StaticGeometry) -> list[int] | None:
    """Indices of the robots capturing the evader, or None if it is free.

    Captured when at least ``capture_count`` robots are within ``capture_radius``
    (centre to centre, m) and, for a count of 3 or more, they enclose it: seen
    from the evader, the robots' bearings plus the arcs of the capture circle
    cut off by walls and obstacles leave no gap of 180 degrees or more (a wall
    blocks escape as well as a robot does, so a cornered evader can be taken).
    """
    d = robots - evader
    dist = np.hypot(d[:, 0], d[:, 1]) if len(robots) else np.zeros(0)
    close = np.flatnonzero(dist <= capture_radius)
    if len(close) < capture_count:
        return None
    if capture_count >= 3:
        start = np.arctan2(d[close, 1], d[close, 0]).tolist()
        width = [0.0] * len(close)
        gaps, normals = _surfaces(evader, radius, geometry)
        for g, n in zip(gaps + radius, normals):  # centre-to-surface distance
            if g < capture_radius:
                half = math.acos(max(g, 0.0) / capture_radius)
                start.append(math.atan2(-n[1], -n[0]) - half)
                width.append(2 * half)
        if _largest_gap(start, width) >= CAPTURE_GAP:
            return None
    return close.tolist()
