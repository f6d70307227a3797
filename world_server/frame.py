"""One sensing tick's inputs as plain arrays, and the sensing of any slice of its robots.

:meth:`World.sense_frame <world_server.physics.World.sense_frame>` takes
everything stateful out of the world in one go (it advances each robot's
``seq`` and draws the sensor-fault noise); :func:`sense_rows` is then a pure
function of the frame and a slice of its rows. So the rows can be sensed in
any split, by this process or by a sensing shard
(:mod:`world_server.shard`), and the bytes come out the same as when one
process senses them all: the split never changes what is published.

A frame holds only numpy arrays, lists and numbers: it pickles cheaply.
Units: metres, seconds, m/s; angles world-frame radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import sensing
from .sensing import StaticGeometry


@dataclass(frozen=True)
class SenseFrame:
    """Inputs of one sensing tick for the robots ``rows`` (indices of robot rows).

    Robot-row arrays (``pos``, ``vel``, ``seq``...) cover every robot with a
    body; ``rows`` picks the ones sensed, in order. ``noisy`` are positions
    in ``rows`` with a sensor fault and ``noise`` their draws, one row each:
    ``x, y`` then one value per ray, m (already scaled by the std-dev).
    """

    t: float
    rows: np.ndarray
    ids: list[str]
    quoted_ids: list[bytes] | None
    pos: np.ndarray
    vel: np.ndarray
    seq: np.ndarray
    battery: np.ndarray
    sense_range: np.ndarray
    radio_range: np.ndarray
    actuator_ok: np.ndarray
    sensor_ok: np.ndarray
    radio_ok: np.ndarray
    audible: np.ndarray
    discs: np.ndarray
    geometry: StaticGeometry
    dirs: np.ndarray
    max_neighbours: int
    noisy: np.ndarray
    noise: np.ndarray
    target_ids: list[str]
    target_kinds: list[str]
    target_pos: np.ndarray
    target_vel: np.ndarray


def sense_rows(frame: SenseFrame, lo: int = 0, hi: int | None = None) -> dict:
    """Sensing of ``frame.rows[lo:hi]``: the keyword arguments of
    :func:`world_server.sensing.build_sensing` and
    :func:`world_server.wire.encode_sensing` (plus ``quoted_ids`` for the latter).

    Rays, radio neighbours and targets in range, then the frame's noise on
    the faulty rows' pose and rays (rays clipped to ``[0, sensing_range]``).
    """
    f = frame
    rows = f.rows[lo:hi]
    rays = sensing.cast_rays(f.pos[rows], f.sense_range[rows], f.dirs, f.geometry, f.discs, rows)
    # A robot with a radio fault hears nobody (the deaf mask); nobody hears it (audible).
    heard = sensing.radio_neighbours(f.pos, f.radio_range, rows, f.audible, f.max_neighbours,
                                     deaf=~f.radio_ok[rows])
    seen = sensing.in_range(f.pos[rows], f.sense_range[rows], f.target_pos)
    pose = f.pos[rows].copy()
    hi_ = len(f.rows) if hi is None else hi
    pick = (f.noisy >= lo) & (f.noisy < hi_)
    if pick.any():
        at, noise = f.noisy[pick] - lo, f.noise[pick]
        pose[at] += noise[:, :2]
        rays[at] = np.clip(rays[at] + noise[:, 2:], 0.0, f.sense_range[rows[at]][:, None])
    return dict(
        t=f.t, rows=rows, ids=f.ids, seq=f.seq, pose=pose, vel=f.vel, battery=f.battery,
        actuator_ok=f.actuator_ok, sensor_ok=f.sensor_ok, radio_ok=f.radio_ok, rays=rays,
        ray_max=f.sense_range, neighbours=heard, all_pos=f.pos, targets=seen, target_ids=f.target_ids,
        target_kinds=f.target_kinds, target_pos=f.target_pos, target_vel=f.target_vel)
