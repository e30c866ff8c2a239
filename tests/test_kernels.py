"""The compiled building blocks of the batched kernels, each against an independent
reference: trig.sincos/atan/wrap_angle against libm, the compiled PCG64 against numpy's,
the cone form of the sideslip test against atan2, and the block kernels on many
vehicles against the same kernels on one vehicle at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils import seeding
from numba import njit

from bicycle_env.common.episode_rng import (
    KEY_RANGE,
    draw_episode_key,
    pcg64_episode_key,
    pcg64_next,
    pcg64_words,
)
from bicycle_env.core.lane_keeping import sideslip_exceeds
from bicycle_env.core.block import BLOCK_SIZE, BUFFER_SIZE, ROW
from bicycle_env.roads.road import Road
from bicycle_env.core.road_kernels import (
    RoadStack,
    at_or_past_road_end,
    centreline_in,
    curvature_in,
    curvatures_ahead_in,
    load_centreline_window,
    lookup_centreline_block,
    preview_curvatures_block,
)
from bicycle_env.envs.spec import LaneKeepingSpec
from bicycle_env.core.layouts import T
from bicycle_env.common.trig import atan, sincos, wrap_angle
from bicycle_env.envs.vector_env import BicyclePlanarVectorEnv


@njit
def _sincos_array(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])
    return s, c


@njit
def _map_array(scalar_function, x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = scalar_function(x[i])
    return out


def _atan_array(x):
    return _map_array(atan, x)


def _wrap_array(x):
    return _map_array(wrap_angle, x)


def test_sincos_is_within_an_ulp_of_libm():
    rng = np.random.default_rng(0)
    x = np.concatenate([
        np.linspace(-2000.0, 2000.0, 400_001),
        rng.uniform(-1e5, 1e5, 100_000),
        # quadrant boundaries, where the reduction and the quadrant choice meet
        np.arange(-4000, 4001) * (0.5 * math.pi),
        np.arange(-4000, 4001) * (0.5 * math.pi) + 1e-9,
        [0.0, -0.0, 1e-300, -1e-300, 5e-324],
    ])
    s, c = _sincos_array(x)
    ulp = np.spacing(1.0)
    assert np.max(np.abs(s - np.sin(x))) <= ulp
    assert np.max(np.abs(c - np.cos(x))) <= ulp
    # near zero the error is relative: sin x = x to the last bit
    tiny = np.array([1e-300, -1e-20, 1e-8])
    assert np.array_equal(_sincos_array(tiny)[0], np.sin(tiny))


def test_sincos_of_non_finite_is_nan():
    s, c = _sincos_array(np.array([np.nan, np.inf, -np.inf]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))


def _ulps_from_libm(x):
    """|trig.atan - libm atan| in units of the last place of libm's result."""
    reference = np.arctan(x)
    return np.abs(_atan_array(x) - reference) / np.spacing(np.abs(reference))


def test_atan_is_within_an_ulp_of_libm_over_the_whole_line():
    rng = np.random.default_rng(1)
    splits = np.array([7 / 16, 11 / 16, 19 / 16, 39 / 16])
    x = np.concatenate([
        np.linspace(-8.0, 8.0, 400_001),
        rng.uniform(-3.0, 3.0, 200_000),
        # every binade from subnormal to the largest double, both signs
        np.sign(rng.uniform(-1, 1, 200_000)) * 10.0 ** rng.uniform(-310, 308, 200_000),
        # both sides of each interval boundary of the reduction
        np.concatenate([np.nextafter(splits, 0.0), splits, np.nextafter(splits, 10.0)]),
        [5e-324, 1e-300, 1e-20, 1e-8, 0.5, 1.0, 1.5, 1e20, 1e300, np.finfo(np.float64).max],
    ])
    x = np.concatenate([x, -x])
    assert np.max(_ulps_from_libm(x)) <= 1.0


def test_atan_of_zeros_infinities_and_nan():
    out = _atan_array(np.array([0.0, -0.0, np.inf, -np.inf, np.nan]))
    assert out[0] == 0.0 and not np.signbit(out[0])
    assert out[1] == 0.0 and np.signbit(out[1])
    assert out[2] == np.arctan(np.inf) and out[3] == -np.arctan(np.inf)
    assert np.isnan(out[4])


def test_wrap_angle_matches_the_modulo_form():
    x = np.concatenate([np.linspace(-50.0, 50.0, 100_001), [math.pi, -math.pi, 3 * math.pi, 0.0]])
    wrapped = _wrap_array(x)
    reference = (x + math.pi) % (2 * math.pi) - math.pi
    assert np.all((wrapped >= -math.pi) & (wrapped < math.pi))
    assert np.max(np.abs(wrapped - reference)) < 1e-14
    assert wrapped[-4] == -math.pi  # pi wraps to -pi, as the modulo form
    # next to odd multiples of pi the scaled angle rounds across an integer
    edges = np.array([np.nextafter(k * math.pi, d) for k in range(-41, 42, 2) for d in (-np.inf, np.inf)])
    edge_wrapped = _wrap_array(edges)
    assert np.all((edge_wrapped >= -math.pi) & (edge_wrapped < math.pi))
    assert np.max(np.abs(np.sin(edge_wrapped) - np.sin(edges))) < 1e-13


@njit
def _pcg64_draws(words, n):
    out = np.empty(n, dtype=np.uint64)
    for i in range(n):
        out[i] = pcg64_next(words)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2**40 + 7, None])
def test_compiled_pcg64_equals_numpy(seed):
    rng = seeding.np_random(seed)[0]
    words = pcg64_words(rng)
    mine = _pcg64_draws(words, 20_000)
    reference = np.array([rng.bit_generator.random_raw() for _ in range(20_000)], dtype=np.uint64)
    assert np.array_equal(mine, reference)
    # ... and the words advanced exactly as the generator did
    assert np.array_equal(words, pcg64_words(rng))


def test_episode_keys_are_numpys_bounded_integers():
    """draw_episode_key (one raw draw >> 1) is what rng.integers(0, 2**63) returns, so
    episodes keyed before this form keep their keys; the compiled draw agrees."""
    a, b = seeding.np_random(3)[0], seeding.np_random(3)[0]
    words = pcg64_words(seeding.np_random(3)[0])

    @njit
    def key(w):
        return pcg64_episode_key(w)

    for _ in range(2000):
        expected = int(a.integers(0, KEY_RANGE))
        assert draw_episode_key(b) == expected
        assert int(key(words)) == expected


def test_pcg64_words_refuse_other_generators():
    with pytest.raises(ValueError, match="PCG64"):
        pcg64_words(np.random.Generator(np.random.MT19937(0)))


@pytest.mark.parametrize("limit", [0.05, 0.35, 1.2, 0.5 * math.pi, 2.0, 3.0, math.pi, 4.0])
def test_sideslip_cone_test_matches_atan2(limit):
    task_slope = LaneKeepingSpec(max_sideslip=limit, preview_distances=(0.0,)).task_array(None)[T.sideslip_slope]
    rng = np.random.default_rng(1)
    angles = rng.uniform(-math.pi, math.pi, 20_000)
    # keep clear of the boundary, where rounding may decide either way
    angles = angles[np.abs(np.abs(angles) - limit) > 1e-9]
    speeds = rng.uniform(2.5, 40.0, len(angles))
    vx, vy = speeds * np.cos(angles), speeds * np.sin(angles)

    @njit
    def cone(vx, vy, limit, slope):
        out = np.empty(vx.shape[0], dtype=np.bool_)
        for i in range(vx.shape[0]):
            out[i] = sideslip_exceeds(vx[i], vy[i], limit, slope)
        return out

    assert np.array_equal(cone(vx, vy, limit, task_slope), np.abs(np.arctan2(vy, vx)) > limit)


def _preview_by_curvature_in(profiles, road, n_knots, s, cursor, distances, scale):
    # The preview a point at a time: curvature_in from the cursor the last point left.
    out = np.empty(len(distances))
    for k, distance in enumerate(distances):
        kappa, cursor = curvature_in(profiles, road, n_knots, s + distance, cursor)
        out[k] = min(max(kappa / scale, -1.0), 1.0)
    return out


def test_preview_walk_gives_curvature_in_bits_at_every_point():
    # The preview's kept-interval walk against curvature_in at every point: on a
    # generated road, on a profile with a curvature step (two knots at one s), before
    # the road's start and beyond its end (on sloped end intervals), with distances out
    # of order and repeated.
    generated = Road.random(np.random.default_rng(3), length=1500.0, design_speed=20.0).profile
    step = np.array([[0.0, 40.0, 40.0, 90.0, 140.0], [0.0, 0.0, 0.02, 0.02, -0.01], [0.0] * 5])
    # sloped first and last intervals: the curvature is held, not extrapolated, beyond the ends
    clothoids = np.array([[0.0, 50.0, 100.0], [0.01, -0.01, 0.015], [0.0] * 3])
    # a repeated first knot, whose second curvature is -0.0: the hold keeps its sign
    repeated_start = np.array([[0.0, 0.0, 50.0, 100.0], [0.01, -0.0, 0.02, 0.0], [0.0] * 4])
    distances = np.array([0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 2.0, 2.0, 300.0, 0.5])
    scale = 0.02
    rng = np.random.default_rng(0)
    checked = 0
    for profile in (generated, step, clothoids, repeated_start):
        n = profile.shape[1]
        profiles = np.ascontiguousarray(profile).reshape((1, 3, n))
        for s in np.concatenate([rng.uniform(-30.0, profile[0, -1] + 30.0, 400), profile[0], [-5.0, profile[0, -1]]]):
            cursor = curvature_in(profiles, 0, n, s, int(rng.integers(0, n)))[1]
            expected = _preview_by_curvature_in(profiles, 0, n, s, cursor, distances, scale)
            got = np.full((2, len(distances) + 3), np.nan)
            curvatures_ahead_in(profiles, 0, n, s, cursor, curvature_in(profiles, 0, n, s, cursor)[0], distances, 0,
                                len(distances), scale, got, 1, 3)
            np.testing.assert_array_equal(got[1, 3:].view(np.int64), expected.view(np.int64))  # to the bit
            assert np.isnan(got[0]).all() and np.isnan(got[1, :3]).all()
            checked += 1
    assert checked > 1200


@njit
def _block_scratch():
    # A block buffer and its rows and cursors.
    return np.zeros(BUFFER_SIZE), np.empty(BLOCK_SIZE, dtype=np.int64), np.empty(BLOCK_SIZE, dtype=np.int64)


@njit
def _gather_block(lo, m, s, cursors, s_row, buf, rows, block_cursors):
    # Vehicles lo..lo+m-1 into the slots of a block: their rows, cursors and s (into
    # row s_row of buf).
    for j in range(m):
        rows[j] = lo + j
        block_cursors[j] = cursors[lo + j]
        buf[s_row + j] = s[lo + j]


@njit
def _preview_blocks(roads, s, kappa_at_s, cursors, distances, scale, obs, within):
    # preview_curvatures_block over the vehicles in blocks of BLOCK_SIZE (the last one
    # partial); ``within`` gets each vehicle's preview_within row.
    buf, rows, block_cursors = _block_scratch()
    n = s.shape[0]
    for lo in range(0, n, BLOCK_SIZE):
        m = min(BLOCK_SIZE, n - lo)
        _gather_block(lo, m, s, cursors, ROW.s, buf, rows, block_cursors)
        for j in range(m):
            buf[ROW.curvature + j] = kappa_at_s[lo + j]
        preview_curvatures_block(buf, m, rows, roads, block_cursors, distances, 0, distances.shape[0], scale, obs, 3)
        for j in range(m):
            within[lo + j] = buf[ROW.preview_within + j]


def test_block_preview_gives_curvature_in_bits_at_every_point():
    # The block preview (selects among the intervals ahead, vectorised over the slots;
    # point by point where the points reach further) against curvature_in at every
    # point, on a stack of roads mixed in each block: generated roads, a curvature step,
    # sloped end intervals, a repeated first knot whose second curvature is -0.0, a
    # repeated last knot, and knots every metre (every preview reaches past its intervals); before the start,
    # beyond the end, and with distances out of order, repeated and past the intervals.
    rng = np.random.default_rng(5)
    shapes = [Road.random(np.random.default_rng(k), length=1500.0, design_speed=20.0).profile for k in range(4)]
    shapes.append(np.array([[0.0, 40.0, 40.0, 90.0, 140.0], [0.0, 0.0, 0.02, 0.02, -0.01], [0.0] * 5]))
    shapes.append(np.array([[0.0, 50.0, 100.0], [0.01, -0.01, 0.015], [0.0] * 3]))
    shapes.append(np.array([[0.0, 0.0, 50.0, 100.0], [0.01, -0.0, 0.02, 0.0], [0.0] * 4]))
    shapes.append(np.array([[0.0, 50.0, 100.0, 100.0], [0.0, 0.01, 0.02, -0.005], [0.0] * 4]))  # a step at the end
    dense_s = np.arange(0.0, 301.0)
    shapes.append(np.array([dense_s, 0.01 * np.sin(dense_s / 7.0), np.zeros_like(dense_s)]))
    n_knots = np.array([p.shape[1] for p in shapes], dtype=np.int64)
    profiles = np.zeros((len(shapes), 3, n_knots.max()))
    for r, p in enumerate(shapes):
        profiles[r, :, :p.shape[1]] = p
    scale = 0.02
    for distances in (np.array([0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0]),
                      np.array([80.0, 2.0, 0.0, 2.0, 0.5, 40.0, 300.0, 0.0])):
        n = 1500
        road_index = rng.integers(0, len(shapes), n)
        ends = profiles[road_index, 0, n_knots[road_index] - 1]
        s = rng.uniform(-30.0, ends + 30.0)
        s[:40] = profiles[road_index[:40], 0, rng.integers(0, 3, 40)]  # on knots, the first ones too
        cursors = np.empty(n, dtype=np.int64)
        kappa_at_s = np.empty(n)
        expected = np.empty((n, len(distances)))
        for i in range(n):
            r = road_index[i]
            kappa_at_s[i], cursors[i] = curvature_in(profiles, r, n_knots[r], s[i], int(rng.integers(0, n_knots[r])))
            expected[i] = _preview_by_curvature_in(profiles, r, n_knots[r], s[i], cursors[i], distances, scale)
        roads = RoadStack(road_index, profiles, n_knots, np.zeros((1, 4, 2)), np.zeros((1, 6)), np.zeros((1, 2, 2)))
        obs = np.full((n, len(distances) + 5), np.nan)
        within = np.empty(n)
        _preview_blocks(roads, s, kappa_at_s, cursors, distances, scale, obs, within)
        np.testing.assert_array_equal(obs[:, 3:3 + len(distances)].view(np.int64), expected.view(np.int64))
        assert np.isnan(obs[:, :3]).all() and np.isnan(obs[:, 3 + len(distances):]).all()
        # Both forms ran: a generated road's points lie within the intervals, and on the
        # dense road they reach past them (but near its end, where they are the last ones).
        generated = (road_index < 4) & (s >= 0.0) & (s + distances.max() < ends)
        dense = (road_index == len(shapes) - 1) & (s < ends - 100.0)
        assert within[generated].all() == (distances.max() < 100.0) and generated.sum() > 100
        assert not within[dense].any() and dense.sum() > 50


@njit
def _lookup_blocks(roads, s, window_cursors, kappa, heading, cursors, within):
    # lookup_centreline_block at s over the vehicles in blocks of BLOCK_SIZE (the last
    # one partial), its window loaded at window_cursors; ``within`` gets each vehicle's
    # lookup_within row.
    buf, rows, block_cursors = _block_scratch()
    n = s.shape[0]
    for lo in range(0, n, BLOCK_SIZE):
        m = min(BLOCK_SIZE, n - lo)
        _gather_block(lo, m, s, window_cursors, ROW.s_stage, buf, rows, block_cursors)
        load_centreline_window(buf, m, rows, roads, block_cursors)
        lookup_centreline_block(buf, m, rows, roads, block_cursors, ROW.s_stage)
        for j in range(m):
            kappa[lo + j] = buf[ROW.curvature + j]
            heading[lo + j] = buf[ROW.road_heading + j]
            cursors[lo + j] = block_cursors[j]
            within[lo + j] = buf[ROW.lookup_within + j]


def test_block_lookup_gives_centreline_in_bits_and_interval_at_every_point():
    # The block lookup (a select between the window's two intervals, vectorised over
    # the slots; the walk for the points outside the window) against centreline_in
    # from the same cursor (curvature, heading and knot interval, to the bit) on a stack of roads mixed in
    # each block: generated roads, a curvature step, sloped end intervals, a repeated
    # first knot whose second curvature is -0.0, a repeated last knot, a road of two
    # knots, and knots every metre; with the window a few metres behind the point (as
    # in a step), at a random interval, before the start, beyond the end, on knots,
    # and at NaN.
    rng = np.random.default_rng(11)
    shapes = [Road.random(np.random.default_rng(k), length=1500.0, design_speed=20.0).profile for k in range(4)]
    shapes.append(np.array([[0.0, 40.0, 40.0, 90.0, 140.0], [0.0, 0.0, 0.02, 0.02, -0.01], [0.0, 0.1, 0.2, 0.3, 0.4]]))
    shapes.append(np.array([[0.0, 50.0, 100.0], [0.01, -0.01, 0.015], [0.5, 0.0, 0.25]]))
    shapes.append(np.array([[0.0, 0.0, 50.0, 100.0], [0.01, -0.0, 0.02, 0.0], [0.0, 0.0, 0.3, 1.0]]))
    shapes.append(np.array([[0.0, 50.0, 100.0, 100.0], [0.0, 0.01, 0.02, -0.005], [0.0, 0.25, 1.0, 1.0]]))
    shapes.append(np.array([[0.0, 80.0], [0.01, 0.01], [0.2, 1.0]]))
    dense_s = np.arange(0.0, 301.0)
    shapes.append(np.array([dense_s, 0.01 * np.sin(dense_s / 7.0), 0.001 * dense_s]))
    n_knots = np.array([p.shape[1] for p in shapes], dtype=np.int64)
    profiles = np.zeros((len(shapes), 3, n_knots.max()))
    for r, p in enumerate(shapes):
        profiles[r, :, :p.shape[1]] = p
    n = 4000
    road_index = rng.integers(0, len(shapes), n)
    road_index[90:100] = 6  # the repeated first knot, at its s with the window past it
    ends = profiles[road_index, 0, n_knots[road_index] - 1]
    s = rng.uniform(-30.0, ends + 30.0)
    s[:60] = profiles[road_index[:60], 0, rng.integers(0, 2, 60)]  # on knots, the first ones too
    s[60:80] = ends[60:80]
    s[80:90] = np.nan
    s[90:100] = 0.0
    window_cursors = np.empty(n, dtype=np.int64)
    expected = np.empty((n, 3))
    for i in range(n):
        r = road_index[i]
        if 90 <= i < 100:
            window_cursors[i] = 1
        elif i % 5 == 4:  # a window anywhere on the road
            window_cursors[i] = int(rng.integers(0, n_knots[r] - 1))
        else:  # at a point a few metres behind, as a step's start
            window_cursors[i] = centreline_in(profiles, r, n_knots[r], s[i] - rng.uniform(0.0, 4.0),
                                              int(rng.integers(0, n_knots[r])))[2]
        expected[i] = centreline_in(profiles, r, n_knots[r], s[i], window_cursors[i])
    roads = RoadStack(road_index, profiles, n_knots, np.zeros((1, 4, 2)), np.zeros((1, 6)), np.zeros((1, 2, 2)))
    kappa, heading, within = np.empty(n), np.empty(n), np.empty(n)
    cursors = np.empty(n, dtype=np.int64)
    _lookup_blocks(roads, s, window_cursors, kappa, heading, cursors, within)
    np.testing.assert_array_equal(kappa.view(np.int64), expected[:, 0].view(np.int64))  # to the bit
    np.testing.assert_array_equal(heading.view(np.int64), expected[:, 1].view(np.int64))
    np.testing.assert_array_equal(cursors, expected[:, 2].astype(np.int64))
    # Both forms ran: most points a few metres past a generated road's window start
    # lie within it; points beyond a road's end, at NaN and on the dense road far
    # from the window do not.
    generated = (road_index < 4) & (np.arange(n) % 5 != 4) & (s > 0.0) & (s < ends)
    assert within[generated].mean() > 0.95 and generated.sum() > 1000
    assert not within[s >= ends].any() and not within[80:90].any()
    assert within[(road_index == len(shapes) - 1) & (np.arange(n) % 5 == 4)].mean() < 0.2
    assert not within[90:100].any() and (np.signbit(kappa[90:100]) == np.signbit(expected[90:100, 0])).all()


@njit
def _road_end_tests(roads, s, cursors, windowed):
    # road_kernels.at_or_past_road_end for vehicle i at s[i], its window loaded at
    # cursors[i], one vehicle per block.
    buf, rows, block_cursors = _block_scratch()
    out = np.empty(s.shape[0], dtype=np.bool_)
    for i in range(s.shape[0]):
        _gather_block(i, 1, s, cursors, ROW.s, buf, rows, block_cursors)
        load_centreline_window(buf, 1, rows, roads, block_cursors)
        r = roads.road_index[i]
        out[i] = at_or_past_road_end(buf, 0, roads.profiles, r, roads.n_knots[r], windowed)
    return out


def test_the_road_end_test_reads_the_road_only_past_the_window():
    # On or past the last knot only, with the window short of the road's end or at it,
    # and the same without the window (a lane-table road's form); NaN is not past it.
    profile = np.array([[0.0, 50.0, 100.0, 150.0, 200.0], [0.0] * 5, [0.0] * 5])
    profiles = np.ascontiguousarray(profile).reshape((1, 3, 5))
    s = np.array([199.0, 200.0, 201.0, 120.0, 160.0, 200.0, np.nan, 150.0 - 1e-9])
    cursors = np.array([3, 3, 3, 0, 0, 2, 3, 3], dtype=np.int64)
    expected = np.array([False, True, True, False, False, True, False, False])
    roads = RoadStack(np.zeros(len(s), dtype=np.int64), profiles, np.array([5]), np.zeros((1, 4, 2)),
                      np.zeros((1, 6)), np.zeros((1, 2, 2)))
    for windowed in (True, False):
        np.testing.assert_array_equal(_road_end_tests(roads, s, cursors, windowed), expected)


@pytest.mark.parametrize("tire", ["linear", "nonlinear"])
def test_lane_blocks_equal_one_vehicle_at_a_time(tire):
    """The vector env steps blocks of 64 slots (vectorised loops, whose arithmetic
    phases run on whole vectors of 8 slots, block.padded_slot_count); each vehicle
    must come out exactly as the same kernels give it alone. 203 vehicles make three
    full blocks and one of 11, padded to 16, and the resets leave blocks of fewer."""
    n = 203
    batched = BicyclePlanarVectorEnv(num_envs=n, tire=tire)
    alone = [BicyclePlanarVectorEnv(num_envs=1, tire=tire) for _ in range(n)]
    obs, _ = batched.reset(seed=11)
    for i, env in enumerate(alone):
        env.reset(seed=11 + i)
    rng = np.random.default_rng(2)
    for _ in range(60):
        actions = rng.uniform(-0.3, 0.3, (n, 2)).astype(np.float32)
        obs, reward, terminated, truncated, info = batched.step(actions)
        for i, env in enumerate(alone):
            o, r, te, tr, inf = env.step(actions[i:i + 1])
            assert np.array_equal(o[0], obs[i]) and r[0] == reward[i]
            assert te[0] == terminated[i] and tr[0] == truncated[i]
            assert inf["yaw"][0] == info["yaw"][i] and inf["s"][0] == info["s"][i]


def test_benchmark_bare_kernels_compute_the_same_vehicle():
    """benchmarks/bare_kernel.py's two forms must be the same arithmetic, or the
    benchmark's ceiling would measure something else."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks"))
    try:
        from bare_kernel import bare_rk4_batch, bare_rk4_batch_simd, default_params, make_states
    finally:
        sys.path.pop(0)
    n = 150  # two full blocks of 64 and a remainder
    rng = np.random.default_rng(4)
    steer = rng.uniform(-0.05, 0.05, n)
    torque = rng.uniform(-200.0, 200.0, n)
    a, b = make_states(n), make_states(n)
    for _ in range(40):
        bare_rk4_batch(a, steer, torque, default_params(), 0.05, 4)
        bare_rk4_batch_simd(b, steer, torque, default_params(), 0.05, 4)
    assert np.abs(a).max() > 1.0 and np.max(np.abs(a - b)) < 1e-9
