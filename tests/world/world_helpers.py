"""Shared helpers for the world server tests: random worlds and a pymunk ray reference.

Imported by the test modules with ``from .world_helpers import ...``.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk  # the tests' independent reference; the product imports pymunk only in physics.py

from world_server.sensing import StaticGeometry


def random_geometry(rng: np.random.Generator, width: float = 30.0, height: float = 20.0,
                    n_rects: int = 6, n_circles: int = 5) -> StaticGeometry:
    rects = []
    for _ in range(n_rects):
        x, y = rng.uniform(2, width - 2), rng.uniform(2, height - 2)
        w, h = rng.uniform(0.5, 3.0, 2)
        rects.append((x - w / 2, y - h / 2, x + w / 2, y + h / 2))
    circles = [(rng.uniform(2, width - 2), rng.uniform(2, height - 2), rng.uniform(0.3, 1.5)) for _ in range(n_circles)]
    return StaticGeometry.build(width, height, rects, circles)


def free_discs(rng: np.random.Generator, g: StaticGeometry, n: int, radius: float = 0.3,
               clearance: float = 0.05) -> np.ndarray:
    """``(n, 3)`` discs inside the arena that overlap no obstacle and no other disc."""
    out: list[tuple[float, float, float]] = []
    while len(out) < n:
        x, y = rng.uniform(radius, g.width - radius), rng.uniform(radius, g.height - radius)
        ok = all(math.hypot(x - cx, y - cy) > cr + radius + clearance for cx, cy, cr in g.circles)
        ok &= all(math.hypot(max(x0 - x, 0, x - x1), max(y0 - y, 0, y - y1)) > radius + clearance
                  for x0, y0, x1, y1 in g.rects)
        ok &= all(math.hypot(x - ox, y - oy) > 2 * radius + clearance for ox, oy, _ in out)
        if ok:
            out.append((x, y, radius))
    return np.asarray(out)


def pymunk_rays(g: StaticGeometry, discs: np.ndarray, rows: np.ndarray, ranges: np.ndarray,
                n_rays: int) -> np.ndarray:
    """Reference: one ``segment_query_first`` per ray in a fresh pymunk space (slow, obvious)."""
    space = pymunk.Space()
    sb = space.static_body
    w, h = g.width, g.height
    corners = [(0, 0), (w, 0), (w, h), (0, h)]
    shapes: list[pymunk.Shape] = [pymunk.Segment(sb, corners[i], corners[(i + 1) % 4], 0) for i in range(4)]
    shapes += [pymunk.Poly(sb, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]) for x0, y0, x1, y1 in g.rects]
    shapes += [pymunk.Circle(sb, r, (x, y)) for x, y, r in g.circles]
    own = []
    for k, (x, y, r) in enumerate(discs):
        c = pymunk.Circle(sb, r, (x, y))
        c.filter = pymunk.ShapeFilter(group=k + 1)  # a query with the same group skips it
        own.append(c)
    space.add(*shapes, *own)
    out = np.zeros((len(rows), n_rays))
    for a, i in enumerate(rows):
        o = discs[i, :2]
        for k in range(n_rays):
            ang = 2 * math.pi * k / n_rays
            end = (o[0] + ranges[a] * math.cos(ang), o[1] + ranges[a] * math.sin(ang))
            hit = space.segment_query_first(tuple(o), end, 0.0, pymunk.ShapeFilter(group=int(i) + 1))
            out[a, k] = ranges[a] if hit is None else hit.alpha * ranges[a]
    return out
