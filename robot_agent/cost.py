"""Cost model behind a contractor's bid: how long a robot needs, in seconds.

Pure functions of positions (m) and the body's :class:`~schemas.Motion`. A
trip is costed from rest to rest with a trapezoidal speed profile: accelerate
at ``max_accel``, cruise at ``max_speed``, brake at ``max_accel``; a trip too
short to reach cruise speed is a triangle. This time is zero for zero
distance, grows with distance, and is subadditive (a detour through a third
point never costs less), so route times obey the triangle inequality.

Obstacles are unknown to a bidder beyond its rays, so they enter only as an
``inflation`` factor (>= 1) on the distance.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

from schemas import Motion

Point = tuple[float, float]


def finite_point(p: Sequence[float], what: str) -> Point:
    """``p`` as two finite floats.

    Raises:
        ValueError: naming ``what``.
    """
    try:
        x, y = float(p[0]), float(p[1])
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"{what} must be two numbers, got {p!r}") from None
    if len(p) != 2 or not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{what} must be two finite numbers, got {p!r}")
    return x, y


def _factor(inflation: float) -> float:
    if not (math.isfinite(inflation) and inflation >= 1.0):
        raise ValueError(f"inflation must be finite and >= 1, got {inflation!r}")
    return float(inflation)


def profile_time(distance: float, motion: Motion) -> float:
    """Seconds to cover ``distance`` (m) from rest to rest under the motion limits.

    Raises:
        ValueError: ``distance`` is negative or not finite.
    """
    if not (math.isfinite(distance) and distance >= 0.0):
        raise ValueError(f"distance must be finite and >= 0, got {distance!r}")
    v, a = motion.max_speed, motion.max_accel
    ramp = v * v / a  # distance spent speeding up plus slowing down
    if distance >= ramp:
        return distance / v + v / a
    return 2.0 * math.sqrt(distance / a)


def travel_time(from_xy: Sequence[float], to_xy: Sequence[float], motion: Motion,
                inflation: float = 1.0) -> float:
    """Seconds to go from ``from_xy`` to ``to_xy`` (m), rest to rest.

    ``inflation`` (>= 1) stretches the straight-line distance for expected detours.

    Raises:
        ValueError: a point is not two finite numbers, or ``inflation`` < 1.
    """
    a, b = finite_point(from_xy, "from_xy"), finite_point(to_xy, "to_xy")
    return profile_time(math.dist(a, b) * _factor(inflation), motion)


def route_time(start_xy: Sequence[float], waypoints: Iterable[Sequence[float]], motion: Motion,
               inflation: float = 1.0, dwell_s: float = 0.0) -> float:
    """Seconds to visit ``waypoints`` in order from ``start_xy``, stopping ``dwell_s`` at each.

    This is the time a robot still needs for its current commitments.

    Raises:
        ValueError: a point is bad, ``inflation`` < 1, or ``dwell_s`` is negative or not finite.
    """
    if not (math.isfinite(dwell_s) and dwell_s >= 0.0):
        raise ValueError(f"dwell_s must be finite and >= 0, got {dwell_s!r}")
    here = finite_point(start_xy, "start_xy")
    total = 0.0
    for i, wp in enumerate(waypoints):
        nxt = finite_point(wp, f"waypoints[{i}]")
        total += travel_time(here, nxt, motion, inflation) + dwell_s
        here = nxt
    return total
