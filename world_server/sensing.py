"""Batched sensing geometry in numpy: range rays, radio neighbours, targets in range.

Pure functions over arrays, no pymunk and no per-ray Python loop: every robot's
rays are cast at once against the arena walls (analytically), axis-aligned rect
obstacles (slab test) and circles (static obstacles, robot and evader discs).
Candidate pairs are culled first (a k-d tree for many bodies) so the cost grows
with the bodies near each robot, not with all bodies in the world.

Distances are metres from the robot's centre; angles are world-frame radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

#: Above this many (robot, circle) pairs, candidate pairs come from a k-d tree
#: instead of a dense distance matrix (measured crossover on 2 cores).
_DENSE_PAIRS_MAX = 40_000

#: Stand-in for 1/0 in the slab test: large enough to push the slab to
#: infinity, small enough that 0 * it stays 0 instead of NaN.
_BIG = 1e300


@dataclass(frozen=True)
class StaticGeometry:
    """The fixed part of the world as arrays.

    Attributes:
        width, height: arena size, m; walls bound ``[0, width] x [0, height]``.
        rects: ``(K, 4)`` obstacle boxes as ``x0, y0, x1, y1``, m.
        circles: ``(C, 3)`` obstacle circles as ``x, y, r``, m.
    """

    width: float
    height: float
    rects: np.ndarray
    circles: np.ndarray

    @classmethod
    def build(cls, width: float, height: float,
              rects: list[tuple[float, float, float, float]],
              circles: list[tuple[float, float, float]]) -> "StaticGeometry":
        return cls(float(width), float(height),
                   np.asarray(rects, dtype=np.float64).reshape(-1, 4),
                   np.asarray(circles, dtype=np.float64).reshape(-1, 3))


def ray_directions(n: int) -> np.ndarray:
    """Unit vectors ``(n, 2)`` of ray ``i`` at world angle ``2*pi*i/n``."""
    ang = 2.0 * np.pi * np.arange(n) / max(n, 1)
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _safe_inverse(d: np.ndarray) -> np.ndarray:
    return np.where(d == 0.0, _BIG, 1.0 / np.where(d == 0.0, 1.0, d))


def _walls(origins: np.ndarray, dirs: np.ndarray, width: float, height: float) -> np.ndarray:
    """Distance ``(N, R)`` to the arena walls from inside the arena."""
    ox = np.clip(origins[:, 0:1], 0.0, width)
    oy = np.clip(origins[:, 1:2], 0.0, height)
    dx, dy = dirs[:, 0], dirs[:, 1]
    ix, iy = _safe_inverse(dx), _safe_inverse(dy)
    # Only the wall the ray heads towards counts on each axis.
    tx = np.where(dx > 0, (width - ox) * ix, np.where(dx < 0, -ox * ix, np.inf))
    ty = np.where(dy > 0, (height - oy) * iy, np.where(dy < 0, -oy * iy, np.inf))
    return np.minimum(tx, ty)


def _rects(origins: np.ndarray, reach: np.ndarray, dirs: np.ndarray,
           rects: np.ndarray, out: np.ndarray) -> None:
    """Lower ``out`` ``(N, R)`` to the distance of the first rect hit (slab test)."""
    if len(rects) == 0 or len(origins) == 0:
        return
    # Cull: a rect matters only if its nearest point is within the robot's range.
    gx = np.maximum(np.maximum(rects[None, :, 0] - origins[:, None, 0], 0.0),
                    origins[:, None, 0] - rects[None, :, 2])
    gy = np.maximum(np.maximum(rects[None, :, 1] - origins[:, None, 1], 0.0),
                    origins[:, None, 1] - rects[None, :, 3])
    ri, ki = np.nonzero(gx * gx + gy * gy <= (reach * reach)[:, None])
    if len(ri) == 0:
        return
    ox, oy = origins[ri, 0:1], origins[ri, 1:2]
    box = rects[ki]
    ix, iy = _safe_inverse(dirs[:, 0]), _safe_inverse(dirs[:, 1])
    t1, t2 = (box[:, 0:1] - ox) * ix, (box[:, 2:3] - ox) * ix
    t3, t4 = (box[:, 1:2] - oy) * iy, (box[:, 3:4] - oy) * iy
    near = np.maximum(np.minimum(t1, t2), np.minimum(t3, t4))
    far = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))
    # A ray starting inside a box is blocked at once (distance 0).
    t = np.where((near <= far) & (far >= 0.0), np.maximum(near, 0.0), np.inf)
    np.minimum.at(out, ri, t)


def _pairs_within(a: np.ndarray, a_reach: np.ndarray, b: np.ndarray, b_reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` with ``|a_i - b_j| <= a_reach_i + b_reach_j``."""
    if len(a) == 0 or len(b) == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    if len(a) * len(b) <= _DENSE_PAIRS_MAX:
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
        lim = a_reach[:, None] + b_reach[None, :]
        i, j = np.nonzero(d2 <= lim * lim)
        return i, j
    # Tree query with the largest reach, then the exact per-pair test.
    bound = float(a_reach.max() + b_reach.max())
    coo = cKDTree(a).sparse_distance_matrix(cKDTree(b), bound * (1 + 1e-9) + 1e-9, output_type="ndarray")
    i = coo["i"].astype(np.intp)
    j = coo["j"].astype(np.intp)
    keep = coo["v"] <= a_reach[i] + b_reach[j]
    return i[keep], j[keep]


def _circles(origins: np.ndarray, reach: np.ndarray, dirs: np.ndarray,
             circles: np.ndarray, self_index: np.ndarray, out: np.ndarray) -> None:
    """Lower ``out`` to the distance of the first circle hit; circle ``self_index[i]`` is skipped for robot i."""
    if len(circles) == 0 or len(origins) == 0:
        return
    ri, ci = _pairs_within(origins, reach, circles[:, :2], circles[:, 2])
    keep = ci != self_index[ri]
    ri, ci = ri[keep], ci[keep]
    if len(ri) == 0:
        return
    fx = origins[ri, 0:1] - circles[ci, 0:1]
    fy = origins[ri, 1:2] - circles[ci, 1:2]
    r = circles[ci, 2:3]
    b = fx * dirs[:, 0] + fy * dirs[:, 1]  # (P, R)
    c = fx * fx + fy * fy - r * r  # (P, 1): negative when starting inside
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc >= 0.0) & (t >= 0.0)
    # A ray starting inside another body is blocked at once (distance 0).
    t = np.where(c < 0.0, 0.0, np.where(hit, t, np.inf))
    np.minimum.at(out, ri, t)


def cast_rays(origins: np.ndarray, max_range: np.ndarray, dirs: np.ndarray, geometry: StaticGeometry,
              bodies: np.ndarray, self_index: np.ndarray) -> np.ndarray:
    """Free distance along every ray of every robot.

    Args:
        origins: ``(N, 2)`` ray origins (robot centres), m.
        max_range: ``(N,)`` sensing range of each robot, m; results are capped at it.
        dirs: ``(R, 2)`` unit ray directions, shared by all robots.
        geometry: walls, rects and static circles.
        bodies: ``(M, 3)`` moving discs ``x, y, r`` that block rays (robots, evaders).
        self_index: ``(N,)`` row of each robot's own disc in ``bodies`` (skipped), or -1.
    Returns:
        ``(N, R)`` distances in ``[0, max_range]``, m.
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
    reach = np.asarray(max_range, dtype=np.float64).reshape(-1)
    if len(dirs) == 0:
        return np.zeros((len(origins), 0))
    out = np.minimum(_walls(origins, dirs, geometry.width, geometry.height), reach[:, None])
    _rects(origins, reach, dirs, geometry.rects, out)
    # Static circles are appended after the bodies, so self indices stay valid.
    circles = np.concatenate([np.asarray(bodies, dtype=np.float64).reshape(-1, 3), geometry.circles])
    _circles(origins, reach, dirs, circles, np.asarray(self_index, dtype=np.intp), out)
    return np.clip(out, 0.0, reach[:, None])


def radio_neighbours(positions: np.ndarray, radio_range: np.ndarray, observers: np.ndarray,
                     audible: np.ndarray, limit: int) -> list[list[int]]:
    """Nearest robots within radio range of each observer.

    Args:
        positions: ``(N, 2)`` robot centres, m.
        radio_range: ``(N,)`` radio range of each robot, m (the observer's own counts).
        observers: indices of the robots that listen.
        audible: ``(N,)`` bool, robots that can be heard (radio working).
        limit: at most this many neighbours per observer, nearest first.
    Returns:
        One list of robot indices per observer, nearest first; ties keep index order.
    """
    pool = np.flatnonzero(audible)
    if len(observers) == 0 or len(pool) == 0 or limit <= 0:
        return [[] for _ in observers]
    obs_xy = positions[observers]
    reach = radio_range[observers]
    k = min(limit + 1, len(pool))  # +1: the observer itself is usually the nearest
    if len(observers) * len(pool) <= _DENSE_PAIRS_MAX:
        d2 = ((obs_xy[:, None, :] - positions[pool][None, :, :]) ** 2).sum(axis=2)
        order = np.argsort(d2, axis=1, kind="stable")[:, :k]
        dist = np.sqrt(np.take_along_axis(d2, order, axis=1))
        idx = pool[order]
    else:
        bound = float(reach.max()) * (1 + 1e-9) + 1e-9
        dist, order = cKDTree(positions[pool]).query(obs_xy, k=k, distance_upper_bound=bound)
        dist = dist.reshape(len(observers), k)
        order = order.reshape(len(observers), k)
        found = order < len(pool)
        idx = np.where(found, pool[np.minimum(order, len(pool) - 1)], -1)
        dist = np.where(found, dist, np.inf)
    ok = (dist <= reach[:, None]) & (idx != np.asarray(observers)[:, None])
    out: list[list[int]] = []
    for row, mask in zip(idx.tolist(), ok.tolist()):
        out.append([j for j, m in zip(row, mask) if m][:limit])
    return out


def in_range(observers_xy: np.ndarray, reach: np.ndarray, targets_xy: np.ndarray) -> list[list[int]]:
    """For each observer, the target indices with centre distance ``<= reach`` (m), in index order."""
    if len(observers_xy) == 0:
        return []
    if len(targets_xy) == 0:
        return [[] for _ in range(len(observers_xy))]
    i, j = _pairs_within(observers_xy, reach, targets_xy, np.zeros(len(targets_xy)))
    out: list[list[int]] = [[] for _ in range(len(observers_xy))]
    for a, b in zip(i.tolist(), j.tolist()):
        out[a].append(b)
    for row in out:
        row.sort()
    return out
