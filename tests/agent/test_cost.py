"""The bid cost model: exact values, properties, and bad inputs."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_agent.cost import profile_time, route_time, travel_time
from schemas import Motion

MOTION = Motion(max_speed=1.0, max_accel=2.0, radius=0.3)

coord = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)
motions = st.builds(Motion,
                    max_speed=st.floats(min_value=0.05, max_value=20.0),
                    max_accel=st.floats(min_value=0.05, max_value=20.0),
                    radius=st.just(0.3))
inflations = st.floats(min_value=1.0, max_value=3.0)


def close_le(a: float, b: float) -> bool:
    return a <= b + 1e-9 * max(1.0, abs(a), abs(b))


# --- exact values -------------------------------------------------------------


def test_long_trip_is_cruise_plus_one_ramp() -> None:
    # 10 m at 1 m/s with 2 m/s^2: 0.5 s lost to speeding up and slowing down.
    assert travel_time((0, 0), (6, 8), MOTION) == pytest.approx(10.5)


def test_short_trip_is_a_triangle_profile() -> None:
    # 0.25 m never reaches 1 m/s: accelerate half the way, brake the other half.
    assert travel_time((0, 0), (0.25, 0), MOTION) == pytest.approx(2 * math.sqrt(0.25 / 2))


def test_profile_is_continuous_where_cruise_starts() -> None:
    ramp = MOTION.max_speed ** 2 / MOTION.max_accel
    assert profile_time(ramp * (1 - 1e-9), MOTION) == pytest.approx(profile_time(ramp, MOTION), rel=1e-6)


def test_inflation_stretches_the_distance() -> None:
    assert travel_time((0, 0), (10, 0), MOTION, inflation=1.5) == pytest.approx(15.5)


def test_route_time_of_no_waypoints_is_zero_and_of_several_is_the_sum() -> None:
    assert route_time((1, 1), [], MOTION) == 0.0
    legs = travel_time((0, 0), (10, 0), MOTION) + travel_time((10, 0), (10, 5), MOTION)
    assert route_time((0, 0), [(10, 0), (10, 5)], MOTION) == pytest.approx(legs)
    assert route_time((0, 0), [(10, 0), (10, 5)], MOTION, dwell_s=2.0) == pytest.approx(legs + 4.0)


# --- properties ---------------------------------------------------------------


@given(point, motions)
def test_zero_for_zero_distance(p, motion) -> None:
    assert travel_time(p, p, motion) == 0.0
    assert route_time(p, [p], motion) == 0.0


@given(point, point, motions, inflations)
def test_non_negative_symmetric_and_bounded(a, b, motion, k) -> None:
    t = travel_time(a, b, motion, k)
    assert t >= 0.0 and math.isfinite(t)
    assert t == pytest.approx(travel_time(b, a, motion, k))
    d = math.dist(a, b) * k
    assert close_le(d / motion.max_speed, t)  # never faster than cruising all the way
    assert close_le(t, d / motion.max_speed + motion.max_speed / motion.max_accel)


@given(point, point, point, motions)
@settings(max_examples=300)
def test_triangle_inequality(a, b, c, motion) -> None:
    assert close_le(travel_time(a, c, motion), travel_time(a, b, motion) + travel_time(b, c, motion))
    # So a detour through b never makes a route cheaper.
    assert close_le(route_time(a, [c], motion), route_time(a, [b, c], motion))


@given(point, st.floats(0, 2 * math.pi), st.floats(0, 500), st.floats(0, 500), motions)
def test_monotone_in_distance(a, angle, d1, d2, motion) -> None:
    near, far = sorted((d1, d2))
    p_near = (a[0] + near * math.cos(angle), a[1] + near * math.sin(angle))
    p_far = (a[0] + far * math.cos(angle), a[1] + far * math.sin(angle))
    assert close_le(travel_time(a, p_near, motion), travel_time(a, p_far, motion))


@given(point, point, motions, inflations, inflations)
def test_monotone_in_inflation(a, b, motion, k1, k2) -> None:
    lo, hi = sorted((k1, k2))
    assert close_le(travel_time(a, b, motion, lo), travel_time(a, b, motion, hi))


# --- bad inputs ---------------------------------------------------------------


@pytest.mark.parametrize("call", [
    lambda: travel_time((0, math.nan), (1, 1), MOTION),
    lambda: travel_time((0, 0), (math.inf, 1), MOTION),
    lambda: travel_time((0, 0), (1,), MOTION),
    lambda: travel_time((0, 0), (1, 1), MOTION, inflation=0.5),
    lambda: travel_time((0, 0), (1, 1), MOTION, inflation=math.nan),
    lambda: profile_time(-1.0, MOTION),
    lambda: route_time((0, 0), [(1, 1), (None, 2)], MOTION),
    lambda: route_time((0, 0), [(1, 1)], MOTION, dwell_s=-1.0),
])
def test_bad_inputs_raise_value_error(call) -> None:
    with pytest.raises(ValueError):
        call()
