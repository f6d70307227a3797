"""The evaders' flee policy: pure numpy over the world's arrays, no pymunk.

Each step an evader with a pursuer closer than its ``flee_range`` picks the
best of :data:`FLEE_DIRECTIONS` headings (see :func:`flee_velocity`); the
world (:mod:`world_server.physics`) then limits the change to
:data:`EVADER_ACCEL`, as it does for robots.

Units: metres, seconds, m/s, m/s^2.
"""

from __future__ import annotations

import numpy as np

from . import sensing

EVADER_ACCEL = 4.0  #: m/s^2, acceleration limit of evaders
FLEE_DIRECTIONS = 32  #: candidate headings an evader scores each step
FLEE_LOOKAHEAD = 3.0  #: m of free space along a heading that counts as fully open
FLEE_W_AWAY, FLEE_W_OPEN, FLEE_W_DANGER, FLEE_W_KEEP = 1.0, 1.2, 1.5, 0.3  #: flee score weights

_FLEE_DIRS = np.stack([np.cos(np.arange(FLEE_DIRECTIONS) * 2 * np.pi / FLEE_DIRECTIONS),
                       np.sin(np.arange(FLEE_DIRECTIONS) * 2 * np.pi / FLEE_DIRECTIONS)], axis=1)


def flee_velocity(pos: np.ndarray, radius: np.ndarray, max_speed: np.ndarray, flee_range: np.ndarray,
                  heading: np.ndarray, pursuers: np.ndarray, discs: np.ndarray, self_rows: np.ndarray,
                  geometry: sensing.StaticGeometry) -> np.ndarray:
    """Target velocities ``(E, 2)`` of evaders, m/s.

    With no pursuer closer than ``flee_range`` an evader stops. Otherwise it
    runs at full speed along the best of ``FLEE_DIRECTIONS`` evenly spaced
    headings, scored by

    * ``(FLEE_W_AWAY x alignment with the escape direction + FLEE_W_OPEN)``
      times the free fraction along the heading: the escape direction points
      away from the pursuers in range (each weighted by ``1/d - 1/flee_range``);
      the free distance (walls, obstacles and other bodies, cast like range
      rays, as a fraction of ``FLEE_LOOKAHEAD``) is what makes an evader slide
      along a wall and leave a corner before it is trapped, instead of
      pressing into it;
    * minus ``FLEE_W_DANGER`` x how directly the heading runs at a pursuer in
      range, more for near ones;
    * ``FLEE_W_KEEP`` x alignment with the current velocity, so it does not dither.

    Args:
        heading: ``(E, 2)`` current velocities, m/s.
        pursuers: ``(P, 2)`` robot centres, m.
        discs: ``(M, 3)`` every moving disc, for the free distances; ``self_rows``
            are the evaders' own rows in it.
    """
    out = np.zeros((len(pos), 2))
    if len(pos) == 0 or len(pursuers) == 0:
        return out
    d = pos[:, None, :] - pursuers[None, :, :]  # (E, P, 2): pursuer -> evader
    dist = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)
    near = dist < flee_range[:, None]
    fleeing = near.any(axis=1)
    if not fleeing.any():
        return out
    weight = np.where(near, 1.0 / dist - 1.0 / flee_range[:, None], 0.0)
    unit = d / dist[..., None]
    away = (unit * weight[..., None]).sum(axis=1)
    away /= np.maximum(np.hypot(away[:, 0], away[:, 1]), 1e-12)[:, None]
    dirs = _FLEE_DIRS
    free = sensing.cast_rays(pos, np.full(len(pos), FLEE_LOOKAHEAD), dirs, geometry, discs, self_rows)
    free = np.clip(free - radius[:, None], 0.0, None) / FLEE_LOOKAHEAD  # (E, D) in [0, 1]
    toward = -(unit @ dirs.T)  # (E, P, D): cosine between heading and the way to each pursuer
    closeness = np.where(near, 1.0 - dist / flee_range[:, None], 0.0)
    danger = (np.clip(toward, 0.0, None) * closeness[..., None]).max(axis=1)
    speed = np.hypot(heading[:, 0], heading[:, 1])
    keep = (heading @ dirs.T) / np.maximum(speed, 1e-9)[:, None]
    # Fleeing towards a wall gains nothing: the away term counts only as far as there is room.
    score = (FLEE_W_AWAY * (away @ dirs.T) + FLEE_W_OPEN) * free - FLEE_W_DANGER * danger + FLEE_W_KEEP * keep
    best = dirs[np.argmax(score, axis=1)]
    out[fleeing] = best[fleeing] * max_speed[fleeing, None]
    return out
