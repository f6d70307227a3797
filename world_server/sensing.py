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
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel
from scipy.spatial import cKDTree

from schemas._base import PROTOCOL_VERSION
from schemas.world import Neighbour, Sensing, Target

from . import kernels

M = TypeVar("M", bound=BaseModel)

#: Above this many (robot, circle) pairs, candidate pairs come from a k-d tree
#: instead of a dense distance matrix (below it the matrix is the cheaper of the two).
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


def _walls(ox: np.ndarray, oy: np.ndarray, dirs: np.ndarray, width: float, height: float) -> np.ndarray:
    """Distance ``(N, R)`` to the arena walls from inside the arena."""
    ox = np.clip(ox, 0.0, width)[:, None]
    oy = np.clip(oy, 0.0, height)[:, None]
    dx, dy = dirs[:, 0], dirs[:, 1]
    ix, iy = _safe_inverse(dx), _safe_inverse(dy)
    # Only the wall the ray heads towards counts on each axis.
    tx = np.where(dx > 0, (width - ox) * ix, np.where(dx < 0, -ox * ix, np.inf))
    ty = np.where(dy > 0, (height - oy) * iy, np.where(dy < 0, -oy * iy, np.inf))
    return np.minimum(tx, ty)


def _rects(ox: np.ndarray, oy: np.ndarray, reach: np.ndarray, dirs: np.ndarray,
           rects: np.ndarray, out: np.ndarray) -> None:
    """Lower ``out`` ``(N, R)`` to the distance of the first rect hit (slab test)."""
    if len(rects) == 0 or len(ox) == 0:
        return
    x0, y0, x1, y1 = (np.ascontiguousarray(rects[:, k]) for k in range(4))
    # Cull: a rect matters only if its nearest point is within the robot's range.
    if len(ox) * len(rects) <= _DENSE_PAIRS_MAX:
        gx = np.maximum(np.maximum(x0[None, :] - ox[:, None], 0.0), ox[:, None] - x1[None, :])
        gy = np.maximum(np.maximum(y0[None, :] - oy[:, None], 0.0), oy[:, None] - y1[None, :])
        ri, ki = np.nonzero(gx * gx + gy * gy <= (reach * reach)[:, None])
    else:
        # Many robots and rects: candidates from a tree over each rect's bounding
        # circle (a superset), then the same nearest-point test on those pairs only,
        # so the pairs kept are exactly the dense test's.
        centre = np.column_stack([(x0 + x1) / 2, (y0 + y1) / 2])
        ri, ki = _pairs_within(np.column_stack([ox, oy]), reach, centre, np.hypot(x1 - x0, y1 - y0) / 2)
        gx = np.maximum(np.maximum(x0[ki] - ox[ri], 0.0), ox[ri] - x1[ki])
        gy = np.maximum(np.maximum(y0[ki] - oy[ri], 0.0), oy[ri] - y1[ki])
        keep = gx * gx + gy * gy <= reach[ri] * reach[ri]
        ri, ki = ri[keep], ki[keep]
    if len(ri) == 0:
        return
    px, py = ox[ri][:, None], oy[ri][:, None]
    ix, iy = _safe_inverse(dirs[:, 0]), _safe_inverse(dirs[:, 1])
    t1, t2 = (x0[ki][:, None] - px) * ix, (x1[ki][:, None] - px) * ix
    t3, t4 = (y0[ki][:, None] - py) * iy, (y1[ki][:, None] - py) * iy
    near = np.maximum(np.minimum(t1, t2), np.minimum(t3, t4))
    far = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))
    # A ray starting inside a box is blocked at once (distance 0).
    t = np.where((near <= far) & (far >= 0.0), np.maximum(near, 0.0), np.inf)
    np.minimum.at(out, ri, t)


def _pairs_within(a: np.ndarray, a_reach: np.ndarray, b: np.ndarray, b_reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` with ``|a_i - b_j| <= a_reach_i + b_reach_j``; a and b are ``(n, 2)`` points."""
    if len(a) == 0 or len(b) == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    if len(a) * len(b) <= _DENSE_PAIRS_MAX:
        d2 = (a[:, 0, None] - b[None, :, 0]) ** 2 + (a[:, 1, None] - b[None, :, 1]) ** 2
        lim = a_reach[:, None] + b_reach[None, :]
        i, j = np.nonzero(d2 <= lim * lim)
        return i, j
    # Tree query with the largest reach, then the exact per-pair test.
    bound = float(a_reach.max() + b_reach.max())
    coo = cKDTree(a).sparse_distance_matrix(cKDTree(b), bound * (1 + 1e-9) + 1e-9, output_type="ndarray")
    i, j = coo["i"].astype(np.intp), coo["j"].astype(np.intp)
    keep = coo["v"] <= a_reach[i] + b_reach[j]
    return i[keep], j[keep]


def _circle_pairs(origins: np.ndarray, reach: np.ndarray, circles: np.ndarray,
                  self_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (robot ``i``, circle ``c != self_index[i]``) that may block a ray: all with
    ``|o_i - c| <= reach_i + r_c``, and possibly a few more."""
    # Only when the origins are most of the discs: for a share of them (a
    # sensing shard's rows) the pairs among the others would be wasted work.
    if (len(origins) * len(circles) > _DENSE_PAIRS_MAX and 2 * len(origins) > len(circles)
            and np.all(self_index >= 0)):
        # Every origin is itself one of the circles (the usual case): one tree
        # over the circles finds each unordered pair once; orient it both ways.
        owner = np.full(len(circles), -1, dtype=np.intp)
        owner[self_index] = np.arange(len(origins))
        bound = float(reach.max() + circles[:, 2].max())
        pq = cKDTree(circles[:, :2]).query_pairs(bound * (1 + 1e-9) + 1e-9, output_type="ndarray")
        p, q = pq[:, 0].astype(np.intp), pq[:, 1].astype(np.intp)
        fwd, back = owner[p] >= 0, owner[q] >= 0
        i = np.concatenate([owner[p[fwd]], owner[q[back]]])
        c = np.concatenate([q[fwd], p[back]])
        # No exact per-pair filter: a disc beyond a robot's own reach cannot
        # lower a ray below that reach, so the extra pairs cost a little, not correctness.
        return i, c
    i, c = _pairs_within(origins, reach, circles[:, :2], circles[:, 2])
    keep = c != self_index[i]
    return i[keep], c[keep]


def _circles(origins: np.ndarray, reach: np.ndarray, dirs: np.ndarray, bodies: np.ndarray,
             self_index: np.ndarray, static: np.ndarray, out: np.ndarray) -> None:
    """Lower ``out`` to the distance of the first hit among moving discs and static circles.

    Disc ``self_index[i]`` of ``bodies`` is robot i's own and is skipped. Rays
    are evenly spaced, so a circle seen under half-angle ``asin(r/d)`` can only
    be hit by the few rays inside that cone: those are found by index
    arithmetic and only they are intersected exactly.
    """
    n_rays = len(dirs)
    if len(origins) == 0 or len(bodies) + len(static) == 0:
        return
    # Pairs apart: the few, possibly large, static circles would otherwise
    # widen the tree search for every pair of small discs.
    ri, ci = _circle_pairs(origins, reach, bodies, self_index) if len(bodies) else (np.zeros(0, np.intp),) * 2
    if len(static):
        rs, cs = _pairs_within(origins, reach, static[:, :2], static[:, 2])
        ri, ci = np.concatenate([ri, rs]), np.concatenate([ci, cs + len(bodies)])
    if len(ri) == 0:
        return
    circles = np.concatenate([bodies, static])
    vx = circles[:, 0].copy()[ci] - origins[:, 0].copy()[ri]
    vy = circles[:, 1].copy()[ci] - origins[:, 1].copy()[ri]
    r = circles[:, 2].copy()[ci]
    d2 = vx * vx + vy * vy
    inside = d2 <= r * r
    if inside.any():
        # A ray starting inside another body is blocked at once (distance 0).
        out[ri[inside]] = 0.0
        ri, vx, vy, r, d2 = (a[~inside] for a in (ri, vx, vy, r, d2))
    step = 2.0 * np.pi / n_rays
    half = np.arcsin(r / np.sqrt(d2)) + 1e-9
    bearing = np.arctan2(vy, vx)
    k_lo = np.ceil((bearing - half) / step).astype(np.intp)
    count = np.clip(np.floor((bearing + half) / step).astype(np.intp) - k_lo + 1, 0, n_rays)
    total = int(count.sum())
    if total == 0:
        return
    pair = np.repeat(np.arange(len(ri)), count)
    first = np.cumsum(count) - count
    k = (k_lo[pair] + np.arange(total) - first[pair]) % n_rays
    # Exact ray/circle intersection for the candidate (pair, ray) entries only.
    b = -(vx[pair] * dirs[:, 0][k] + vy[pair] * dirs[:, 1][k])  # (origin - centre) . dir
    c = d2[pair] - r[pair] ** 2
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc >= 0.0) & (t >= 0.0)
    np.minimum.at(out.reshape(-1), ri[pair][hit] * n_rays + k[hit], t[hit])


def cast_rays(origins: np.ndarray, max_range: np.ndarray, dirs: np.ndarray, geometry: StaticGeometry,
              bodies: np.ndarray, self_index: np.ndarray) -> np.ndarray:
    """Free distance along every ray of every robot: the compiled grid kernel
    (:mod:`world_server.kernels`) when numba is installed, else :func:`cast_rays_numpy`.

    Same arguments, result and tolerance to pymunk's segment queries either way.
    """
    if kernels.AVAILABLE:
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        return kernels.cast_rays(origins, np.asarray(max_range, dtype=np.float64).reshape(-1), dirs,
                                 geometry.width, geometry.height, geometry.rects, geometry.circles,
                                 np.asarray(bodies, dtype=np.float64).reshape(-1, 3),
                                 np.asarray(self_index, dtype=np.intp).reshape(-1))
    return cast_rays_numpy(origins, max_range, dirs, geometry, bodies, self_index)


def cast_rays_numpy(origins: np.ndarray, max_range: np.ndarray, dirs: np.ndarray, geometry: StaticGeometry,
                    bodies: np.ndarray, self_index: np.ndarray) -> np.ndarray:
    """Free distance along every ray of every robot, in batched numpy (candidate pairs, then exact tests).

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
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 2)
    reach = np.asarray(max_range, dtype=np.float64).reshape(-1)
    if len(dirs) == 0:
        return np.zeros((len(origins), 0))
    ox, oy = origins[:, 0].copy(), origins[:, 1].copy()
    out = np.minimum(_walls(ox, oy, dirs, geometry.width, geometry.height), reach[:, None])
    _rects(ox, oy, reach, dirs, geometry.rects, out)
    bodies = np.asarray(bodies, dtype=np.float64).reshape(-1, 3)
    _circles(origins, reach, dirs, bodies, np.asarray(self_index, dtype=np.intp).reshape(-1), geometry.circles, out)
    return np.clip(out, 0.0, reach[:, None])


def radio_neighbours(positions: np.ndarray, radio_range: np.ndarray, observers: np.ndarray,
                     audible: np.ndarray, limit: int, deaf: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Nearest robots within radio range of each observer, as a CSR list.

    Args:
        positions: ``(N, 2)`` robot centres, m.
        radio_range: ``(N,)`` radio range of each robot, m (the observer's own counts).
        observers: indices of the robots that listen.
        audible: ``(N,)`` bool, robots that can be heard (radio working).
        limit: at most this many neighbours per observer, nearest first.
        deaf: ``(len(observers),)`` bool, observers that hear nobody (radio fault).
    Returns:
        ``(indptr, indices)``: observer ``k`` hears robots
        ``indices[indptr[k]:indptr[k+1]]``, nearest first (equal distances in
        a deterministic but unspecified order: by row in the compiled kernel
        of :mod:`world_server.kernels`, used when numba is installed; this
        k-d tree otherwise).
    """
    observers = np.asarray(observers, dtype=np.intp)
    if kernels.AVAILABLE:
        no_deaf = np.zeros(len(observers), dtype=bool)
        return kernels.radio_neighbours(positions, radio_range, observers, np.asarray(audible, dtype=bool), limit,
                                        no_deaf if deaf is None else np.asarray(deaf, dtype=bool))
    pool = np.flatnonzero(audible)
    if len(observers) == 0 or len(pool) == 0 or limit <= 0:
        return np.zeros(len(observers) + 1, dtype=np.intp), np.zeros(0, dtype=np.intp)
    obs_xy = positions[observers]
    reach = radio_range[observers]
    k = min(limit + 1, len(pool))  # +1: the observer itself is usually the nearest
    # A k-d tree even for a few robots: it beats sorting a dense distance matrix from ~50 robots up.
    bound = float(reach.max()) * (1 + 1e-9) + 1e-9
    dist, order = cKDTree(positions[pool]).query(obs_xy, k=k, distance_upper_bound=bound)
    dist = dist.reshape(len(observers), k)
    order = order.reshape(len(observers), k)
    found = order < len(pool)
    idx = np.where(found, pool[np.minimum(order, len(pool) - 1)], -1)
    dist = np.where(found, dist, np.inf)
    ok = (dist <= reach[:, None]) & (idx != observers[:, None])
    if deaf is not None:
        ok &= ~np.asarray(deaf, dtype=bool)[:, None]
    ok &= np.cumsum(ok, axis=1) <= limit
    indptr = np.zeros(len(observers) + 1, dtype=np.intp)
    np.cumsum(ok.sum(axis=1), out=indptr[1:])
    return indptr, idx[ok]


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


# --- messages from arrays ------------------------------------------------------

_setattr = object.__setattr__
# pydantic keeps these in slots; their descriptors set them without __setattr__'s checks.
_set_fields_set = BaseModel.__dict__["__pydantic_fields_set__"].__set__
_set_extra = BaseModel.__dict__["__pydantic_extra__"].__set__
_set_private = BaseModel.__dict__["__pydantic_private__"].__set__
_FIELDS = {cls: set(cls.model_fields) for cls in (Sensing, Neighbour, Target)}


def trusted(cls: type[M], values: dict[str, Any]) -> M:
    """Build a frozen model from values already known valid, skipping pydantic validation.

    Validation of a :class:`Sensing` costs about 4x this and the world server
    builds one per robot per sensing tick. Skipping it is sound only because
    every value comes from arrays that :func:`build_sensing` checks finite in
    bulk, ids were validated when the body was requested, rays and battery
    are clipped into range, and ``values`` holds every field (tests assert
    equality with the validated build, field for field and byte for byte).
    Anything else must use the normal constructor.
    """
    obj = object.__new__(cls)
    _setattr(obj, "__dict__", values)
    _set_fields_set(obj, _FIELDS[cls].copy())  # a set of its own: model_copy mutates it
    _set_extra(obj, None)
    _set_private(obj, None)
    return obj


def build_sensing(*, t: float, rows: np.ndarray, ids: list[str], seq: np.ndarray, pose: np.ndarray,
                  vel: np.ndarray, battery: np.ndarray, actuator_ok: np.ndarray, sensor_ok: np.ndarray,
                  radio_ok: np.ndarray, rays: np.ndarray, ray_max: np.ndarray,
                  neighbours: tuple[np.ndarray, np.ndarray], all_pos: np.ndarray, targets: list[list[int]],
                  target_ids: list[str], target_pos: np.ndarray, target_vel: np.ndarray,
                  target_kinds: list[str] | None = None, validate: bool = False) -> list[Sensing]:
    """One :class:`Sensing` per row of ``rows``.

    Arrays indexed by robot row (``seq``, ``vel``, ``battery``, the ``*_ok``
    flags, ``ray_max``, ``all_pos``) cover every robot; ``pose`` and ``rays``
    cover only ``rows``, in order. ``neighbours`` is a CSR list ``(indptr,
    indices)`` over ``rows`` of the robot rows each one hears; ``targets[k]``
    lists the target indices (into ``target_ids``) seen by ``rows[k]``;
    ``target_kinds`` names each target's kind (all ``"evader"`` if None). Neighbour and target entries
    report true positions (a sensor fault perturbs only the robot's own pose
    and rays).

    Raises:
        pydantic.ValidationError: ``validate`` is true and a value is invalid,
            or a value is not finite (validation then runs and names it).
    """
    arrays = (pose, vel, battery, rays, ray_max, all_pos, target_pos, target_vel)
    if not validate and not all(np.isfinite(a).all() for a in arrays):
        validate = True  # let pydantic name the bad field rather than publish it
    make = (lambda cls, d: cls(**d)) if validate else trusted
    indptr, heard = neighbours
    # One Neighbour per heard robot, shared by every listener this tick.
    heard_rows = np.unique(heard)
    nb_list: list[Any] = [None] * len(ids)
    for j, rid, x, y, vx, vy in zip(heard_rows.tolist(), [ids[j] for j in heard_rows.tolist()],
                                    all_pos[heard_rows, 0].tolist(), all_pos[heard_rows, 1].tolist(),
                                    vel[heard_rows, 0].tolist(), vel[heard_rows, 1].tolist()):
        nb_list[j] = make(Neighbour, {"id": rid, "x": x, "y": y, "vx": vx, "vy": vy})
    heard_obj = list(map(nb_list.__getitem__, heard.tolist()))
    ptr = indptr.tolist()
    nbs = [tuple(heard_obj[a:b]) for a, b in zip(ptr, ptr[1:])]
    tg_pos, tg_vel = target_pos.tolist(), target_vel.tolist()
    tg_kind = target_kinds or ["evader"] * len(target_ids)
    tg_obj = {j: make(Target, {"id": target_ids[j], "kind": tg_kind[j], "x": tg_pos[j][0], "y": tg_pos[j][1],
                               "vx": tg_vel[j][0], "vy": tg_vel[j][1]})
              for j in sorted({j for js in targets for j in js})}
    tgs = [tuple(tg_obj[j] for j in seen) if seen else () for seen in targets]
    rows_l = rows.tolist()
    # Columns aligned with rows, so the loop below only zips (it runs once per robot per tick).
    columns = zip([ids[i] for i in rows_l], seq[rows].tolist(), pose[:, 0].tolist(), pose[:, 1].tolist(),
                  vel[rows, 0].tolist(), vel[rows, 1].tolist(), np.clip(battery[rows], 0.0, 1.0).tolist(),
                  actuator_ok[rows].tolist(), sensor_ok[rows].tolist(), radio_ok[rows].tolist(),
                  map(tuple, rays.tolist()), ray_max[rows].tolist(), nbs, tgs)
    out = []
    append = out.append
    if validate:
        for rid, sq, x, y, vx, vy, bat, act, sen, rad, r, rmax, nb, tg in columns:
            append(Sensing(kind="sensing", v=PROTOCOL_VERSION, robot=rid, seq=sq, t=t, x=x, y=y, theta=0.0, vx=vx, vy=vy, battery=bat,
                           actuator_ok=act, sensor_ok=sen, radio_ok=rad, neighbours=nb, targets=tg,
                           rays=r, ray_max=rmax))
        return out
    new, fields = object.__new__, _FIELDS[Sensing]  # trusted(), inlined: this is the hot loop
    for rid, sq, x, y, vx, vy, bat, act, sen, rad, r, rmax, nb, tg in columns:
        obj = new(Sensing)
        _setattr(obj, "__dict__", {
            "kind": "sensing", "v": PROTOCOL_VERSION, "robot": rid, "seq": sq, "t": t, "x": x, "y": y,
            "theta": 0.0, "vx": vx, "vy": vy, "battery": bat, "actuator_ok": act, "sensor_ok": sen,
            "radio_ok": rad, "neighbours": nb, "targets": tg, "rays": r, "ray_max": rmax})
        _set_fields_set(obj, fields.copy())
        _set_extra(obj, None)
        _set_private(obj, None)
        append(obj)
    return out
