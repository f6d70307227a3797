"""Batched sensing against straightforward references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from schemas.codec import encode
from schemas.scenario import Circle, EvaderSpec, Rect, WorldSpec
from schemas.world import BodyRequest, Neighbour, Sensing
from world_server import World, kernels, sensing

from .world_helpers import free_discs, pymunk_rays, random_geometry


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("n_rays", [8, 13])
def test_rays_match_pymunk_on_random_worlds(seed: int, n_rays: int) -> None:
    rng = np.random.default_rng(seed)
    g = random_geometry(rng)
    discs = free_discs(rng, g, 25)
    rows = np.arange(len(discs))
    ranges = rng.uniform(2.0, 12.0, len(discs))
    got = sensing.cast_rays(discs[:, :2], ranges, sensing.ray_directions(n_rays), g, discs, rows)
    want = pymunk_rays(g, discs, rows, ranges, n_rays)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)
    assert (got < ranges[:, None] - 1e-3).mean() > 0.2  # the worlds are not trivially empty


def test_rays_match_pymunk_in_a_crowd_via_the_tree_path() -> None:
    # Enough robots that candidate pairs come from the k-d tree, not the dense matrix.
    rng = np.random.default_rng(7)
    g = random_geometry(rng, width=40, height=40, n_rects=10, n_circles=10)
    discs = free_discs(rng, g, 260)
    assert len(discs) * (len(discs) + len(g.circles)) > sensing._DENSE_PAIRS_MAX
    rows = np.arange(len(discs))
    ranges = np.full(len(discs), 6.0)
    got = sensing.cast_rays(discs[:, :2], ranges, sensing.ray_directions(8), g, discs, rows)
    want = pymunk_rays(g, discs, rows, ranges, 8)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)


def test_rays_match_pymunk_with_many_rects_via_the_tree_cull() -> None:
    # Enough (robot, rect) pairs that rect candidates come from the tree over bounding circles.
    rng = np.random.default_rng(11)
    g = random_geometry(rng, width=60, height=60, n_rects=120, n_circles=4)
    discs = free_discs(rng, g, 400)
    assert len(discs) * len(g.rects) > sensing._DENSE_PAIRS_MAX
    rows = np.arange(len(discs))
    ranges = rng.uniform(1.0, 9.0, len(discs))
    got = sensing.cast_rays(discs[:, :2], ranges, sensing.ray_directions(8), g, discs, rows)
    np.testing.assert_allclose(got, pymunk_rays(g, discs, rows, ranges, 8), atol=1e-6, rtol=0)
    assert (got < ranges[:, None] - 1e-3).mean() > 0.2


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n_rays=st.sampled_from([1, 4, 8, 13]), tree=st.booleans(),
       n_rects=st.integers(0, 12), n_circles=st.integers(0, 8), n_discs=st.integers(1, 30))
def test_fast_rays_agree_with_pymunk_queries_on_random_worlds(monkeypatch: pytest.MonkeyPatch, seed: int,
                                                              n_rays: int, tree: bool, n_rects: int,
                                                              n_circles: int, n_discs: int) -> None:
    """Property: the compiled rays and the numpy rays (dense and tree culls) equal one pymunk query per ray."""
    monkeypatch.setattr(sensing, "_DENSE_PAIRS_MAX", 0 if tree else 10**9)
    rng = np.random.default_rng(seed)
    g = random_geometry(rng, width=float(rng.uniform(15, 40)), height=float(rng.uniform(15, 40)),
                        n_rects=n_rects, n_circles=n_circles)
    discs = free_discs(rng, g, n_discs, radius=float(rng.uniform(0.1, 0.5)))
    rows = rng.permutation(len(discs))[: max(1, len(discs) // 2)]
    ranges = rng.uniform(0.5, 15.0, len(rows))
    dirs = sensing.ray_directions(n_rays)
    want = pymunk_rays(g, discs, rows, ranges, n_rays)
    fast = sensing.cast_rays(discs[rows, :2], ranges, dirs, g, discs, rows)  # the compiled kernel, when numba is there
    np.testing.assert_allclose(fast, want, atol=1e-6, rtol=0)
    np.testing.assert_allclose(sensing.cast_rays_numpy(discs[rows, :2], ranges, dirs, g, discs, rows), want, atol=1e-6, rtol=0)


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba not installed: only the numpy path exists")
def test_compiled_rays_equal_numpy_rays_on_a_benchmark_world() -> None:
    from world_server.bench import bench_spec

    spec = bench_spec(600, seed=2)
    w = World(spec, 2)
    for i in range(600):
        w.add_robot(BodyRequest(robot=f"r{i}"))
    f = w.sense_frame()
    args = (f.pos[f.rows], f.sense_range[f.rows], f.dirs, f.geometry, f.discs, f.rows)
    np.testing.assert_allclose(sensing.cast_rays(*args), sensing.cast_rays_numpy(*args), atol=1e-9, rtol=0)


def test_rays_of_a_subset_of_robots_still_see_every_body() -> None:
    rng = np.random.default_rng(3)
    g = random_geometry(rng)
    discs = free_discs(rng, g, 30)
    rows = np.array([3, 17, 29])
    ranges = np.full(3, 8.0)
    got = sensing.cast_rays(discs[rows, :2], ranges, sensing.ray_directions(8), g, discs, rows)
    np.testing.assert_allclose(got, pymunk_rays(g, discs, rows, ranges, 8), atol=1e-6, rtol=0)


def test_ray_starting_inside_another_body_is_blocked_at_zero() -> None:
    g = sensing.StaticGeometry.build(10, 10, [], [])
    discs = np.array([[5.0, 5.0, 0.3], [5.2, 5.0, 0.3]])  # overlapping discs
    got = sensing.cast_rays(discs[:1, :2], np.array([4.0]), sensing.ray_directions(8), g, discs, np.array([0]))
    assert np.all(got == 0.0)


def test_rays_are_capped_at_range_and_hit_walls_exactly() -> None:
    g = sensing.StaticGeometry.build(10, 8, [], [])
    got = sensing.cast_rays(np.array([[2.0, 3.0]]), np.array([100.0]), sensing.ray_directions(4), g, np.zeros((0, 3)),
                      np.array([-1]))
    np.testing.assert_allclose(got[0], [8.0, 5.0, 2.0, 3.0], atol=1e-9)
    capped = sensing.cast_rays(np.array([[2.0, 3.0]]), np.array([2.5]), sensing.ray_directions(4), g, np.zeros((0, 3)),
                         np.array([-1]))
    np.testing.assert_allclose(capped[0], [2.5, 2.5, 2.0, 2.5], atol=1e-9)


@pytest.fixture(params=["compiled", "kd-tree"])
def neighbour_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Both neighbour searches against the brute force: the numba grid kernel and the k-d tree."""
    if request.param == "compiled" and not kernels.AVAILABLE:
        pytest.skip("numba not installed")
    if request.param == "kd-tree":
        monkeypatch.setattr(kernels, "AVAILABLE", False)
    return request.param


def _brute_neighbours(pos: np.ndarray, radio: np.ndarray, audible: np.ndarray, i: int) -> list[tuple[float, int]]:
    out = []
    for j in range(len(pos)):
        d = math.dist(pos[i], pos[j])
        if j != i and audible[j] and d <= radio[i]:
            out.append((d, j))
    return sorted(out)


@pytest.mark.parametrize("n", [40, 400])  # dense path and tree path
def test_neighbours_are_exactly_the_robots_in_radio_range(n: int, neighbour_path: str) -> None:
    rng = np.random.default_rng(n)
    pos = rng.uniform(0, 60, (n, 2))
    radio = rng.uniform(3, 15, n)
    audible = rng.random(n) > 0.1
    rows = np.arange(n)
    indptr, idx = sensing.radio_neighbours(pos, radio, rows, audible, limit=n)
    for i in range(n):
        got = idx[indptr[i]:indptr[i + 1]].tolist()
        want = [j for _, j in _brute_neighbours(pos, radio, audible, i)]
        assert got == want  # same robots, nearest first


@pytest.mark.parametrize("n", [40, 400])
def test_neighbour_limit_keeps_the_nearest(n: int, neighbour_path: str) -> None:
    rng = np.random.default_rng(n + 1)
    pos = rng.uniform(0, 30, (n, 2))
    radio = np.full(n, 12.0)
    audible = np.ones(n, dtype=bool)
    deaf = np.zeros(n, dtype=bool)
    deaf[5] = True
    indptr, idx = sensing.radio_neighbours(pos, radio, np.arange(n), audible, limit=6, deaf=deaf)
    for i in range(n):
        want = [j for _, j in _brute_neighbours(pos, radio, audible, i)][:0 if i == 5 else 6]
        assert idx[indptr[i]:indptr[i + 1]].tolist() == want


def test_in_range_matches_brute_force() -> None:
    rng = np.random.default_rng(9)
    obs = rng.uniform(0, 20, (50, 2))
    reach = rng.uniform(1, 8, 50)
    tg = rng.uniform(0, 20, (7, 2))
    got = sensing.in_range(obs, reach, tg)
    for i in range(50):
        assert got[i] == [j for j in range(7) if math.dist(obs[i], tg[j]) <= reach[i]]


def _busy_world(seed: int = 5) -> World:
    spec = WorldSpec(width=20, height=15, rays=8, max_neighbours=4,
                     obstacles=(Rect(x=6, y=6, w=2, h=1), Circle(x=14, y=9, r=1.0)),
                     evaders=(EvaderSpec(id="e1", x=10, y=7.5, flee_range=3.0),))
    w = World(spec, seed)
    for i in range(12):
        w.add_robot(BodyRequest(robot=f"r{i}", sensing_range=5.0 + i % 3, radio_range=6.0))
    rng = np.random.default_rng(seed)
    for _ in range(30):
        for rid in w.robot_ids:
            w.set_command(rid, *rng.uniform(-1, 1, 2))
        w.step()
    return w


def test_trusted_sensing_equals_validated_sensing() -> None:
    # The fast path skips pydantic validation; it must build exactly what validation builds.
    a, b = _busy_world(), _busy_world()
    fast, slow = a.sense(), b.sense(validate=True)
    assert fast == slow
    assert [encode(s) for s in fast] == [encode(s) for s in slow]
    assert all(type(s) is Sensing for s in fast)
    assert any(s.neighbours for s in fast) and any(s.targets for s in fast)
    assert all(type(n) is Neighbour for s in fast for n in s.neighbours)
    assert all(s.model_fields_set == slow[0].model_fields_set for s in fast)
    # They behave as ordinary models: copies with updates, equality.
    moved = fast[0].model_copy(update={"x": 1.5})
    assert moved.x == 1.5 and fast[0].x == slow[0].x and fast[1].model_fields_set == slow[1].model_fields_set


def test_world_sense_rays_match_pymunk_including_robots_and_evaders() -> None:
    w = _busy_world()
    snap = w.snapshot()
    discs = np.array([(b.x, b.y, b.radius) for b in snap.bodies])
    rows = np.arange(len(w.robot_ids))
    sensed = w.sense()
    ranges = np.array([s.ray_max for s in sensed])
    want = pymunk_rays(w.geometry, discs, rows, ranges, 8)
    np.testing.assert_allclose(np.array([s.rays for s in sensed]), want, atol=1e-6, rtol=0)


def test_world_sense_reports_neighbours_targets_and_pose() -> None:
    w = _busy_world()
    snap = {b.id: b for b in w.snapshot().bodies}
    for s in w.sense():
        me = snap[s.robot]
        assert (s.x, s.y, s.vx, s.vy) == (me.x, me.y, me.vx, me.vy)
        dists = [math.dist((me.x, me.y), (n.x, n.y)) for n in s.neighbours]
        assert dists == sorted(dists) and all(d <= 6.0 for d in dists) and len(dists) <= 4
        in_radio = [b for b in snap.values() if b.kind == "robot" and b.id != s.robot
                    and math.dist((me.x, me.y), (b.x, b.y)) <= 6.0]
        assert len(s.neighbours) == min(4, len(in_radio))
        want = [b.id for b in snap.values() if b.kind == "evader" and math.dist((me.x, me.y), (b.x, b.y)) <= s.ray_max]
        assert [t.id for t in s.targets] == want
        assert all(t.kind == "evader" for t in s.targets)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 120), limit=st.integers(0, 12),
       spread=st.sampled_from([0.5, 10.0, 200.0]), listeners=st.integers(1, 120))
def test_compiled_neighbours_agree_with_brute_force(seed: int, n: int, limit: int, spread: float,
                                                    listeners: int) -> None:
    """Property: the grid ring search finds exactly the brute force's nearest hearable robots, in order."""
    if not kernels.AVAILABLE:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, spread, (n, 2))
    pos[rng.random(n) < 0.2] += 3 * spread  # some far from the rest: listeners outside the hearable box
    radio = rng.uniform(0.0, 2 * spread, n)
    audible = rng.random(n) > 0.3
    rows = rng.choice(n, size=min(listeners, n), replace=False)
    deaf = rng.random(len(rows)) < 0.1
    indptr, idx = sensing.radio_neighbours(pos, radio, rows, audible, limit, deaf=deaf)
    for k, i in enumerate(rows):
        want = [] if deaf[k] else [j for _, j in _brute_neighbours(pos, radio, audible, i)][:limit]
        assert idx[indptr[k]:indptr[k + 1]].tolist() == want
