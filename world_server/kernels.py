"""Compiled sensing on uniform grids (numba): the fast paths of
:func:`world_server.sensing.cast_rays` and :func:`world_server.sensing.radio_neighbours`.

The only module that imports numba. Rays: one loop per robot, over the grid cells
its range covers, tests each body there against each ray: no candidate-pair
arrays, no per-pair numpy passes. The geometry is the numpy path's, formula
for formula (walls, slab test for rects, ray/circle for static circles and
moving discs, a ray starting inside a body reads 0), and tests hold both to
pymunk's ``segment_query_first`` and to each other.

:data:`AVAILABLE` is False when numba is not installed; callers then use the
numpy path. Kernels compile on first use (cached on disk next to this file
when it is writable); :func:`warm_up` compiles them ahead of a real-time loop.

Units: metres; directions are unit vectors.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is the optional accelerator: without it the numpy path runs
    from numba import njit
except ImportError:  # pragma: no cover - exercised only where numba is missing
    AVAILABLE = False
else:
    AVAILABLE = True

#: Stand-in for 1/0 in the slab test, as in the numpy path (0 * it stays 0).
_BIG = 1e300
#: The grid never has more cells than this (a tiny range in a huge arena would).
_MAX_CELLS = 1 << 20


def _cast(ox, oy, reach, dx, dy, width, height, rects, circles, discs, self_index, cell, out):  # pragma: no cover
    n, n_rays = out.shape
    n_discs, n_rects, n_circles = discs.shape[0], rects.shape[0], circles.shape[0]
    n_items = n_discs + n_rects + n_circles
    nx = max(1, int(math.ceil(width / cell)))
    ny = max(1, int(math.ceil(height / cell)))
    # Item bounding boxes in cells (clamped into the grid: clamping keeps overlaps).
    lo_x = np.empty(n_items, np.int64)
    hi_x = np.empty(n_items, np.int64)
    lo_y = np.empty(n_items, np.int64)
    hi_y = np.empty(n_items, np.int64)
    for q in range(n_items):
        if q < n_discs:
            x0, x1 = discs[q, 0] - discs[q, 2], discs[q, 0] + discs[q, 2]
            y0, y1 = discs[q, 1] - discs[q, 2], discs[q, 1] + discs[q, 2]
        elif q < n_discs + n_rects:
            j = q - n_discs
            x0, y0, x1, y1 = rects[j, 0], rects[j, 1], rects[j, 2], rects[j, 3]
        else:
            j = q - n_discs - n_rects
            x0, x1 = circles[j, 0] - circles[j, 2], circles[j, 0] + circles[j, 2]
            y0, y1 = circles[j, 1] - circles[j, 2], circles[j, 1] + circles[j, 2]
        lo_x[q] = min(max(int(math.floor(x0 / cell)), 0), nx - 1)
        hi_x[q] = min(max(int(math.floor(x1 / cell)), 0), nx - 1)
        lo_y[q] = min(max(int(math.floor(y0 / cell)), 0), ny - 1)
        hi_y[q] = min(max(int(math.floor(y1 / cell)), 0), ny - 1)
    # Counting sort of (cell, item) entries: start[c]..start[c+1] are cell c's items.
    count = np.zeros(nx * ny + 1, np.int64)
    for q in range(n_items):
        for cy in range(lo_y[q], hi_y[q] + 1):
            for cx in range(lo_x[q], hi_x[q] + 1):
                count[cy * nx + cx + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    items = np.empty(start[-1], np.int64)
    for q in range(n_items):
        for cy in range(lo_y[q], hi_y[q] + 1):
            for cx in range(lo_x[q], hi_x[q] + 1):
                c = cy * nx + cx
                items[fill[c]] = q
                fill[c] += 1
    ix = np.empty(n_rays)
    iy = np.empty(n_rays)
    for k in range(n_rays):
        ix[k] = _BIG if dx[k] == 0.0 else 1.0 / dx[k]
        iy[k] = _BIG if dy[k] == 0.0 else 1.0 / dy[k]
    for i in range(n):
        x, y, rr = ox[i], oy[i], reach[i]
        # Walls, from the origin clipped into the arena.
        wx, wy = min(max(x, 0.0), width), min(max(y, 0.0), height)
        for k in range(n_rays):
            tx = (width - wx) * ix[k] if dx[k] > 0 else (-wx * ix[k] if dx[k] < 0 else math.inf)
            ty = (height - wy) * iy[k] if dy[k] > 0 else (-wy * iy[k] if dy[k] < 0 else math.inf)
            out[i, k] = min(tx, ty, rr)
        own = self_index[i]
        cx0 = min(max(int(math.floor((x - rr) / cell)), 0), nx - 1)
        cx1 = min(max(int(math.floor((x + rr) / cell)), 0), nx - 1)
        cy0 = min(max(int(math.floor((y - rr) / cell)), 0), ny - 1)
        cy1 = min(max(int(math.floor((y + rr) / cell)), 0), ny - 1)
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                c = cy * nx + cx
                for e in range(start[c], start[c + 1]):
                    q = items[e]
                    if n_discs <= q < n_discs + n_rects:
                        j = q - n_discs
                        x0, y0, x1, y1 = rects[j, 0], rects[j, 1], rects[j, 2], rects[j, 3]
                        gx = max(max(x0 - x, 0.0), x - x1)
                        gy = max(max(y0 - y, 0.0), y - y1)
                        if gx * gx + gy * gy > rr * rr:
                            continue
                        for k in range(n_rays):
                            t1, t2 = (x0 - x) * ix[k], (x1 - x) * ix[k]
                            t3, t4 = (y0 - y) * iy[k], (y1 - y) * iy[k]
                            near = max(min(t1, t2), min(t3, t4))
                            far = min(max(t1, t2), max(t3, t4))
                            if near <= far and far >= 0.0:
                                t = max(near, 0.0)  # starting inside a box: blocked at once
                                if t < out[i, k]:
                                    out[i, k] = t
                        continue
                    if q < n_discs:
                        if q == own:
                            continue
                        vx, vy, r = discs[q, 0] - x, discs[q, 1] - y, discs[q, 2]
                    else:
                        j = q - n_discs - n_rects
                        vx, vy, r = circles[j, 0] - x, circles[j, 1] - y, circles[j, 2]
                    d2 = vx * vx + vy * vy
                    if d2 > (rr + r) * (rr + r):
                        continue
                    if d2 <= r * r:  # starting inside another body: blocked at once
                        for k in range(n_rays):
                            out[i, k] = 0.0
                        continue
                    cc = d2 - r * r
                    for k in range(n_rays):
                        b = -(vx * dx[k] + vy * dy[k])  # (origin - centre) . dir
                        disc = b * b - cc
                        if disc < 0.0:
                            continue
                        t = -b - math.sqrt(disc)
                        if t >= 0.0 and t < out[i, k]:
                            out[i, k] = t
        for k in range(n_rays):
            out[i, k] = min(max(out[i, k], 0.0), rr)


if AVAILABLE:
    _cast = njit(cache=True, nogil=True)(_cast)


def cast_rays(origins: np.ndarray, reach: np.ndarray, dirs: np.ndarray, width: float, height: float,
              rects: np.ndarray, circles: np.ndarray, bodies: np.ndarray, self_index: np.ndarray) -> np.ndarray:
    """Free distance ``(N, R)`` along every ray, m; same contract as :func:`world_server.sensing.cast_rays`.

    Raises:
        RuntimeError: numba is not installed (check :data:`AVAILABLE` first).
    """
    if not AVAILABLE:
        raise RuntimeError("numba is not installed: use the numpy path")
    n = len(origins)
    out = np.empty((n, len(dirs)))
    if n == 0 or len(dirs) == 0:
        return out
    # Cells of about two-thirds of a range (measured best at 5000 robots: 3x3 cells to visit).
    cell = max(float(reach.max()) / 1.5, math.sqrt(width * height / _MAX_CELLS), 1e-3)
    _cast(np.ascontiguousarray(origins[:, 0], dtype=np.float64), np.ascontiguousarray(origins[:, 1], dtype=np.float64),
          np.ascontiguousarray(reach, dtype=np.float64), np.ascontiguousarray(dirs[:, 0], dtype=np.float64),
          np.ascontiguousarray(dirs[:, 1], dtype=np.float64), float(width), float(height),
          np.ascontiguousarray(rects, dtype=np.float64).reshape(-1, 4),
          np.ascontiguousarray(circles, dtype=np.float64).reshape(-1, 3),
          np.ascontiguousarray(bodies, dtype=np.float64).reshape(-1, 3),
          np.ascontiguousarray(self_index, dtype=np.int64).reshape(-1), cell, out)
    return out


def warm_up() -> None:
    """Compile the kernels now (seconds the first time, then from the disk cache)."""
    if AVAILABLE:
        assemble_sensing(floats=b"1.0,2.0,3.0,4.0,5.0,6.0,7.0,1.0,2.0,3.0,4.0", n=1, n_rays=1, n_floats=11,
                         quoted=[b'"a"'], rows=np.array([0]), seq=np.array([1]), t=b"0.0",
                         flags=np.ones((1, 3), dtype=np.int64), indptr=np.array([0, 1]), heard=np.array([0]),
                         heard_at=np.array([0]), targets=[b""], sensing_pieces=[b"{"] * 17,
                         neighbour_pieces=[b"["] * 6, bools=(b"false", b"true"))
        radio_neighbours(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([2.0, 2.0]), np.array([0, 1]),
                         np.array([True, True]), 1, np.array([False, False]))
        cast_rays(np.array([[1.0, 1.0]]), np.array([1.0]), np.array([[1.0, 0.0]]), 2.0, 2.0,
                  np.array([[0.2, 0.2, 0.4, 0.4]]), np.array([[1.5, 1.5, 0.1]]), np.array([[1.0, 1.0, 0.1]]),
                  np.array([0]))


def _neighbours(px, py, radio, observers, audible, deaf, limit, cell, out_idx, out_count):  # pragma: no cover
    n_obs = observers.shape[0]
    pool = np.flatnonzero(audible)
    xmin, xmax = px[pool].min(), px[pool].max()
    ymin, ymax = py[pool].min(), py[pool].max()
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    count = np.zeros(nx * ny + 1, np.int64)
    cell_of = np.empty(pool.shape[0], np.int64)
    for a in range(pool.shape[0]):
        j = pool[a]
        c = min(int((py[j] - ymin) / cell), ny - 1) * nx + min(int((px[j] - xmin) / cell), nx - 1)
        cell_of[a] = c
        count[c + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    items = np.empty(pool.shape[0], np.int64)
    for a in range(pool.shape[0]):
        items[fill[cell_of[a]]] = pool[a]
        fill[cell_of[a]] += 1
    best_d = np.empty(limit)
    best_j = np.empty(limit, np.int64)
    for a in range(n_obs):
        out_count[a] = 0
        if deaf[a]:
            continue
        i = observers[a]
        x, y, rr = px[i], py[i], radio[i]
        # The observer's cell, unclamped: it may lie outside the hearable robots' box.
        cx = int(math.floor((x - xmin) / cell))
        cy = int(math.floor((y - ymin) / cell))
        m = 0
        ring = 0
        while True:
            for gy in range(max(cy - ring, 0), min(cy + ring, ny - 1) + 1):
                edge = gy == cy - ring or gy == cy + ring
                step = 1 if edge else 2 * ring
                gx = cx - ring
                while gx <= cx + ring:
                    if 0 <= gx < nx:
                        c = gy * nx + gx
                        for e in range(start[c], start[c + 1]):
                            j = items[e]
                            if j == i:
                                continue
                            d = math.sqrt((px[j] - x) ** 2 + (py[j] - y) ** 2)
                            if d > rr:
                                continue
                            if m == limit and (d > best_d[m - 1] or (d == best_d[m - 1] and j > best_j[m - 1])):
                                continue
                            # Insert in (distance, row) order: nearest first, ties by row.
                            p = m if m < limit else m - 1
                            while p > 0 and (best_d[p - 1] > d or (best_d[p - 1] == d and best_j[p - 1] > j)):
                                if p < limit:
                                    best_d[p] = best_d[p - 1]
                                    best_j[p] = best_j[p - 1]
                                p -= 1
                            best_d[p] = d
                            best_j[p] = j
                            if m < limit:
                                m += 1
                    gx += step
            # Everything not visited yet is farther than ring * cell from the observer.
            done = ring * cell
            covered = cx - ring <= 0 and cx + ring >= nx - 1 and cy - ring <= 0 and cy + ring >= ny - 1
            if covered or done > rr or (m == limit and best_d[m - 1] <= done):
                break
            ring += 1
        for p in range(m):
            out_idx[a * limit + p] = best_j[p]
        out_count[a] = m


if AVAILABLE:
    _neighbours = njit(cache=True, nogil=True)(_neighbours)


def radio_neighbours(positions: np.ndarray, radio_range: np.ndarray, observers: np.ndarray,
                     audible: np.ndarray, limit: int, deaf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hearable robots within radio range, as a CSR list; the contract of
    :func:`world_server.sensing.radio_neighbours`, ties broken by row (nearest first).

    Raises:
        RuntimeError: numba is not installed (check :data:`AVAILABLE` first).
    """
    if not AVAILABLE:
        raise RuntimeError("numba is not installed: use the k-d tree path")
    n_obs = len(observers)
    out_count = np.zeros(n_obs, dtype=np.int64)
    if n_obs == 0 or limit <= 0 or not audible.any():
        return np.zeros(n_obs + 1, dtype=np.intp), np.zeros(0, dtype=np.intp)
    pos = np.asarray(positions, dtype=np.float64)
    px, py = np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1])
    hearable = np.flatnonzero(audible)
    span = max(float(np.ptp(px[hearable])) * float(np.ptp(py[hearable])), 1e-6)
    # About two hearable robots per cell, and never more than _MAX_CELLS cells.
    cell = max(math.sqrt(2.0 * span / len(hearable)), math.sqrt(span / _MAX_CELLS), 1e-3)
    out_idx = np.empty(n_obs * limit, dtype=np.int64)
    _neighbours(px, py, np.ascontiguousarray(radio_range, dtype=np.float64), np.asarray(observers, dtype=np.int64),
                np.ascontiguousarray(audible, dtype=np.bool_), np.ascontiguousarray(deaf, dtype=np.bool_),
                int(limit), cell, out_idx, out_count)
    keep = (np.arange(limit)[None, :] < out_count[:, None]).reshape(-1)
    indptr = np.zeros(n_obs + 1, dtype=np.intp)
    np.cumsum(out_count, out=indptr[1:])
    return indptr, out_idx[keep].astype(np.intp)


# --- Sensing payloads: bytes copied into place, every float already spelled -------------

if AVAILABLE:
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    @intrinsic
    def _memcpy(typingctx, dst, src, count):  # pragma: no cover - compiled
        """memcpy between two addresses: a few ns a call, where a numpy slice copy makes two views."""
        def codegen(context, builder, signature, args):
            d, s, c = args
            cgutils.raw_memcpy(builder, builder.inttoptr(d, cgutils.voidptr_t),
                               builder.inttoptr(s, cgutils.voidptr_t), c, 1)
        return types.void(types.intp, types.intp, types.intp), codegen


def _copy(out_ptr, pos, src_ptr, a, b, write):  # pragma: no cover
    if write and b > a:
        _memcpy(out_ptr + pos, src_ptr + a, b - a)
    return pos + b - a


def _digits(out, pos, value, write):  # pragma: no cover
    """A non-negative int in decimal."""
    if value == 0:
        if write:
            out[pos] = 48
        return pos + 1
    n, v = 0, value
    while v > 0:
        v //= 10
        n += 1
    if write:
        v = value
        for k in range(n - 1, -1, -1):
            out[pos + k] = 48 + v % 10
            v //= 10
    return pos + n


def _assemble(n, n_rays, fbuf, fstart, fend, qbuf, qoff, rows, seq, tbuf, flags, indptr, heard, heard_at,
              tgbuf, tgoff, pbuf, poff, nbuf, noff, bbuf, boff, out, msg_off, write):  # pragma: no cover
    o, fb, qb, tb, tg = out.ctypes.data, fbuf.ctypes.data, qbuf.ctypes.data, tbuf.ctypes.data, tgbuf.ctypes.data
    pb, nb, bb = pbuf.ctypes.data, nbuf.ctypes.data, bbuf.ctypes.data
    pos = 0
    width = 6 + n_rays
    nb_base = n * width
    for k in range(n):
        msg_off[k] = pos
        f = k * width
        rid = rows[k]
        pos = _copy(o, pos, pb, poff[0], poff[1], write)
        pos = _copy(o, pos, qb, qoff[rid], qoff[rid + 1], write)
        pos = _copy(o, pos, pb, poff[1], poff[2], write)
        pos = _digits(out, pos, seq[k], write)
        pos = _copy(o, pos, pb, poff[2], poff[3], write)
        pos = _copy(o, pos, tb, 0, tbuf.shape[0], write)
        for c in range(5):  # x, y, vx, vy, battery
            pos = _copy(o, pos, pb, poff[3 + c], poff[4 + c], write)
            pos = _copy(o, pos, fb, fstart[f + c], fend[f + c], write)
        for c in range(3):  # actuator_ok, sensor_ok, radio_ok
            pos = _copy(o, pos, pb, poff[8 + c], poff[9 + c], write)
            b = flags[k, c]
            pos = _copy(o, pos, bb, boff[b], boff[b + 1], write)
        pos = _copy(o, pos, pb, poff[11], poff[12], write)
        for e in range(indptr[k], indptr[k + 1]):
            if e > indptr[k]:
                pos = _copy(o, pos, pb, poff[16], poff[17], write)  # the comma between entries
            j = heard[e]
            g = nb_base + 4 * heard_at[j]
            pos = _copy(o, pos, nb, noff[0], noff[1], write)
            pos = _copy(o, pos, qb, qoff[j], qoff[j + 1], write)
            for c in range(4):
                pos = _copy(o, pos, nb, noff[1 + c], noff[2 + c], write)
                pos = _copy(o, pos, fb, fstart[g + c], fend[g + c], write)
            pos = _copy(o, pos, nb, noff[5], noff[6], write)
        pos = _copy(o, pos, pb, poff[12], poff[13], write)
        pos = _copy(o, pos, tg, tgoff[k], tgoff[k + 1], write)
        pos = _copy(o, pos, pb, poff[13], poff[14], write)
        if n_rays > 0:  # the rays' spelled floats with the commas between them, as one run
            pos = _copy(o, pos, fb, fstart[f + 6], fend[f + 6 + n_rays - 1], write)
        pos = _copy(o, pos, pb, poff[14], poff[15], write)
        pos = _copy(o, pos, fb, fstart[f + 5], fend[f + 5], write)
        pos = _copy(o, pos, pb, poff[15], poff[16], write)
    msg_off[n] = pos
    return pos


def _float_bounds(fbuf, fstart, fend):  # pragma: no cover
    """Start and end of each comma-separated token of ``fbuf``; returns how many."""
    k = 0
    fstart[0] = 0
    for i in range(fbuf.shape[0]):
        if fbuf[i] == 44:  # ','
            fend[k] = i
            k += 1
            fstart[k] = i + 1
    fend[k] = fbuf.shape[0]
    return k + 1


if AVAILABLE:
    _copy = njit(cache=True, inline="always")(_copy)
    _digits = njit(cache=True, inline="always")(_digits)
    _assemble = njit(cache=True, nogil=True)(_assemble)
    _float_bounds = njit(cache=True, nogil=True)(_float_bounds)


def _joined(parts: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """``parts`` as one uint8 buffer (never empty) and their ``len(parts) + 1`` offsets into it."""
    buf = np.frombuffer(b"".join(parts) + b"\0", dtype=np.uint8)  # + 1 byte: a valid pointer even if all empty
    off = np.zeros(len(parts) + 1, dtype=np.int64)
    if parts:
        np.cumsum(np.fromiter(map(len, parts), dtype=np.int64, count=len(parts)), out=off[1:])
    return buf, off


def assemble_sensing(*, floats: bytes, n: int, n_rays: int, n_floats: int, quoted: list[bytes], rows: np.ndarray,
                     seq: np.ndarray, t: bytes, flags: np.ndarray, indptr: np.ndarray, heard: np.ndarray,
                     heard_at: np.ndarray, targets: list[bytes], sensing_pieces: list[bytes],
                     neighbour_pieces: list[bytes], bools: tuple[bytes, bytes]) -> list[bytes]:
    """``n`` Sensing payloads written from spelled pieces, in the layout of :mod:`world_server.wire`.

    ``floats`` holds ``n_floats`` comma-separated spelled floats: per row
    ``x, y, vx, vy, battery, ray_max`` then its rays, then ``x, y, vx, vy``
    of each heard robot in ``heard_at`` order. ``sensing_pieces`` are the 16
    constant parts of the Sensing template around its 15 fields, then the
    separator; ``neighbour_pieces`` the 6 of a neighbour entry. Only bytes
    are copied: every float was spelled by pydantic-core before it got here.

    Raises:
        RuntimeError: numba is not installed (check :data:`AVAILABLE` first), or
            ``floats`` does not hold ``n_floats`` values.
    """
    if not AVAILABLE:
        raise RuntimeError("numba is not installed: use the Python encoder")
    if n == 0:
        return []
    if not floats:
        raise RuntimeError(f"expected {n_floats} spelled floats, got none")
    fbuf = np.frombuffer(floats, dtype=np.uint8)
    fstart, fend = _bounds_scratch(n_floats + 1)
    if _float_bounds(fbuf, fstart, fend) != n_floats:
        raise RuntimeError(f"expected {n_floats} spelled floats")
    qbuf, qoff = _joined(quoted)
    tgbuf, tgoff = _joined(targets)
    pbuf, poff = _joined(sensing_pieces)
    nbuf, noff = _joined(neighbour_pieces)
    bbuf, boff = _joined(list(bools))
    tbuf = np.frombuffer(t, dtype=np.uint8)
    msg_off = np.empty(n + 1, dtype=np.int64)
    args = (n, n_rays, fbuf, fstart, fend, qbuf, qoff, np.ascontiguousarray(rows, dtype=np.int64),
            np.ascontiguousarray(seq, dtype=np.int64), tbuf, np.ascontiguousarray(flags, dtype=np.int64),
            np.ascontiguousarray(indptr, dtype=np.int64), np.ascontiguousarray(heard, dtype=np.int64),
            np.ascontiguousarray(heard_at, dtype=np.int64), tgbuf, tgoff, pbuf, poff, nbuf, noff, bbuf, boff)
    total = _assemble(*args, np.empty(1, dtype=np.uint8), msg_off, False)
    out = _scratch(total)
    _assemble(*args, out, msg_off, True)
    view = memoryview(out)
    off = msg_off.tolist()
    return list(map(bytes, map(view.__getitem__, map(slice, off, off[1:]))))  # one copy per payload


_SCRATCH = [np.empty(1, dtype=np.uint8)]
_BOUNDS = [np.empty(1, dtype=np.int64), np.empty(1, dtype=np.int64)]


def _bounds_scratch(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Reused start and end arrays of at least ``size`` (fresh ones fault their pages in every tick)."""
    if len(_BOUNDS[0]) < size:
        _BOUNDS[:] = [np.empty(int(size * 1.25) + 1, dtype=np.int64) for _ in range(2)]
    return _BOUNDS[0], _BOUNDS[1]


def _scratch(size: int) -> np.ndarray:
    """A reused output buffer of at least ``size`` bytes: a fresh 6 MB one each tick costs
    more in page faults (about 8 ms at 5000 robots) than assembling into it."""
    if len(_SCRATCH[0]) < size:
        _SCRATCH[0] = np.empty(int(size * 1.25) + 1, dtype=np.uint8)
    return _SCRATCH[0]
