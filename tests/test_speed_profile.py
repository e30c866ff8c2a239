"""The road's speed profile against closed forms and a brute-force reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bicycle_env import Road
from bicycle_env.roads.speed_profile import SpeedLimits, SpeedProfile, speed_profile

LIMITS = SpeedLimits(max_speed=25.0, max_lateral_acceleration=3.0, max_acceleration=1.5,
                     max_deceleration=2.5)


def bends_and_straight(r1=40.0, r2=60.0, arc=50.0, straight=400.0, closed=False):
    """Arc of radius r1 (left), straight, arc of radius r2 (right), curvature steps between."""
    s1, s2 = arc, arc + straight
    knot_s = np.array([0.0, s1, s1, s2, s2, s2 + arc])
    knot_k = np.array([1 / r1, 1 / r1, 0.0, 0.0, -1 / r2, -1 / r2])
    return Road(knot_s, knot_k, closed=closed), s1, s2


def brute_force_v_sq(s, envelope, limits, closed):
    """The largest v^2 under every chain of constraints: min over j of the envelope at j
    plus 2 a_accel (distance forward from j) or 2 a_brake (distance backward from j)."""
    lap = s[-1]
    ahead = s[None, :] - s[:, None]           # [j, i]: from j forward to i
    if closed:
        forward, backward = np.mod(ahead, lap), np.mod(-ahead, lap)
    else:
        forward = np.where(ahead >= 0, ahead, np.inf)
        backward = np.where(ahead <= 0, -ahead, np.inf)
    bound = np.minimum(envelope[:, None] + 2 * limits.max_acceleration * forward,
                       envelope[:, None] + 2 * limits.max_deceleration * backward)
    return bound.min(axis=0)


def test_constant_radius_arc_is_the_lateral_limit():
    for radius in (30.0, 80.0, 150.0):
        profile = speed_profile(Road.circle(radius, 500.0), LIMITS)
        expected = min(math.sqrt(LIMITS.max_lateral_acceleration * radius), LIMITS.max_speed)
        np.testing.assert_allclose(profile.speed, expected, rtol=1e-12)
        np.testing.assert_allclose(profile.speed_at([0.0, 123.4, 500.0, 900.0]), expected, rtol=1e-12)
        np.testing.assert_allclose(profile.acceleration_at([10.0, 250.0]), 0.0, atol=1e-12)


def test_right_hand_arc_and_a_straight_at_the_cap():
    np.testing.assert_allclose(speed_profile(Road.circle(50.0, 200.0, left=False), LIMITS).speed,
                               math.sqrt(150.0))
    np.testing.assert_allclose(speed_profile(Road.straight(300.0), LIMITS).speed, LIMITS.max_speed)


def test_straight_between_two_bends_ramps_at_the_limits():
    road, s1, s2 = bends_and_straight()
    profile = speed_profile(road, LIMITS)
    v1_sq, v2_sq = LIMITS.max_lateral_acceleration * 40.0, LIMITS.max_lateral_acceleration * 60.0
    # At the grid points (between them v^2 is interpolated, which cuts the corner
    # where a ramp meets the cap).
    s = profile.s[(profile.s >= s1) & (profile.s <= s2)]
    assert len(s) > 300
    expected_sq = np.minimum.reduce([np.full_like(s, LIMITS.max_speed**2),
                                     v1_sq + 2 * LIMITS.max_acceleration * (s - s1),
                                     v2_sq + 2 * LIMITS.max_deceleration * (s2 - s)])
    np.testing.assert_allclose(profile.speed_at(s) ** 2, expected_sq, rtol=1e-12)
    # Each arc is at its own lateral limit, the ramps at the accelerations asked.
    np.testing.assert_allclose(profile.speed_at([10.0, s1]), math.sqrt(v1_sq))
    np.testing.assert_allclose(profile.speed_at([s2, s2 + 30.0]), math.sqrt(v2_sq))
    np.testing.assert_allclose(profile.acceleration_at(s1 + 10.0), LIMITS.max_acceleration)
    np.testing.assert_allclose(profile.acceleration_at(s2 - 10.0), -LIMITS.max_deceleration)


def test_a_short_straight_never_reaches_the_cap():
    road, s1, s2 = bends_and_straight(straight=60.0)
    profile = speed_profile(road, LIMITS)
    a, b = LIMITS.max_acceleration, LIMITS.max_deceleration
    v1_sq, v2_sq = 3.0 * 40.0, 3.0 * 60.0
    # The ramps meet where v1^2 + 2 a x = v2^2 + 2 b (L - x).
    x = (v2_sq + 2 * b * (s2 - s1) - v1_sq) / (2 * (a + b))
    top = math.sqrt(v1_sq + 2 * a * x)
    assert top < LIMITS.max_speed
    np.testing.assert_allclose(profile.speed.max(), top, rtol=1e-9)


def test_start_and_end_speed_of_an_open_road():
    profile = speed_profile(Road.straight(400.0), LIMITS, start_speed=5.0, end_speed=0.0)
    s = np.array([0.0, 20.0, 390.0, 400.0])
    expected = np.sqrt(np.minimum.reduce([np.full(4, 25.0**2), 25.0 + 2 * 1.5 * s,
                                          2 * 2.5 * (400.0 - s)]))
    np.testing.assert_allclose(profile.speed_at(s), expected, rtol=1e-12)


def test_the_passes_match_a_brute_force_reference_open_and_closed():
    rng = np.random.default_rng(3)
    for closed in (False, True):
        for _ in range(3):
            lengths = rng.uniform(20.0, 120.0, 8)
            knot_s = np.concatenate(([0.0], np.cumsum(lengths)))
            knot_k = rng.uniform(-0.05, 0.05, 9) * (rng.uniform(size=9) < 0.7)
            if closed:
                knot_k[-1] = knot_k[0]
            road = Road(knot_s, knot_k, closed=closed)
            profile = speed_profile(road, LIMITS, spacing=5.0)
            peak = np.abs(road.curvature_at(profile.s))
            envelope = np.minimum(LIMITS.max_speed**2, 3.0 / np.maximum(peak, 1e-300))
            if closed:
                envelope[0] = envelope[-1] = min(envelope[0], envelope[-1])
            np.testing.assert_allclose(profile.speed**2,
                                       brute_force_v_sq(profile.s, envelope, LIMITS, closed), rtol=1e-12)


ARC = math.pi * 50.0


def stadium(start: float):
    """A closed stadium (200 m straight, 50 m radius half circle, twice) whose lap
    starts ``start`` [m] (not at a knot) after the start of its first straight."""
    knot_s = np.cumsum([0.0, 200.0, 0.0, ARC, 0.0, 200.0, 0.0, ARC])
    knot_k = np.array([0.0, 0.0, 0.02, 0.02, 0.0, 0.0, 0.02, 0.02])
    lap = float(knot_s[-1])
    two_s, two_k = np.concatenate((knot_s, knot_s + lap)), np.concatenate((knot_k, knot_k))
    inside = (two_s > start) & (two_s < start + lap)
    k_start = float(np.interp(start, two_s, two_k))
    return Road(np.concatenate(([0.0], two_s[inside] - start, [lap])),
                np.concatenate(([k_start], two_k[inside], [k_start])), closed=True), lap


def straight_between_arcs_sq(u):
    """v^2 on a 200 m straight between two 50 m radius arcs, u [m] along it."""
    v_arc_sq = LIMITS.max_lateral_acceleration * 50.0
    return np.minimum.reduce([np.full_like(u, LIMITS.max_speed**2),
                              v_arc_sq + 2 * LIMITS.max_acceleration * u,
                              v_arc_sq + 2 * LIMITS.max_deceleration * (200.0 - u)])


def test_a_closed_road_is_periodic_and_brakes_across_the_start_line():
    # The start line 150 m along a straight, 50 m before a bend: the braking for the
    # first bend starts on the last part of the lap.
    road, lap = stadium(150.0)
    profile = speed_profile(road, LIMITS)
    assert profile.length == pytest.approx(lap) and profile.closed
    u = np.array([50.0, 140.0, 150.0, 170.0, 199.0])
    s = np.mod(u - 150.0, lap)
    np.testing.assert_allclose(profile.speed_at(s) ** 2, straight_between_arcs_sq(u), rtol=1e-12)
    assert profile.speed_at(0.0) == pytest.approx(profile.speed_at(lap), rel=1e-12)
    np.testing.assert_allclose(profile.speed_at(np.array([10.0, 300.0]) + lap),
                               profile.speed_at([10.0, 300.0]), rtol=1e-12)
    np.testing.assert_allclose(profile.speed_at(50.0 + np.array([1.0, 100.0])), math.sqrt(150.0))


def test_moving_the_start_line_shifts_the_profile():
    reference = speed_profile(stadium(1e-3)[0], LIMITS)
    for start in (37.0, 260.0, 500.0):
        moved = speed_profile(stadium(start)[0], LIMITS)
        # At the moved profile's grid points, against the reference's interpolation,
        # which is exact except across a kink (the accelerating ramp meeting the
        # braking one): there it cuts v^2 by up to (a_accel + a_brake) h / 2 (h the
        # 1 m grid), 2 m^2/s^2, or 0.044 m/s at 23 m/s.
        np.testing.assert_allclose(moved.speed, reference.speed_at(moved.s + start - 1e-3),
                                   atol=0.05)
        assert np.mean(np.abs(moved.speed - reference.speed_at(moved.s + start - 1e-3)) < 1e-9) > 0.98


def test_the_profile_array_is_s_and_speed_squared():
    profile = speed_profile(bends_and_straight()[0], LIMITS)
    packed = profile.as_array()
    assert isinstance(profile, SpeedProfile) and packed.shape == (2, len(profile.s))
    np.testing.assert_allclose(packed[1], profile.speed**2)


@pytest.mark.parametrize("field, value", [
    ("max_speed", 0.0), ("max_speed", math.inf), ("max_speed", -3.0), ("max_speed", True),
    ("max_lateral_acceleration", math.nan), ("max_lateral_acceleration", math.inf),
    ("max_acceleration", -1.0), ("max_deceleration", 0.0), ("max_deceleration", "2"),
])
def test_bad_limits_name_the_field(field, value):
    kwargs = dict(max_speed=20.0, max_lateral_acceleration=3.0, max_acceleration=1.0,
                  max_deceleration=2.0)
    kwargs[field] = value
    with pytest.raises(ValueError, match=f"SpeedLimits.{field}"):
        SpeedLimits(**kwargs)


def test_infinite_longitudinal_limits_give_the_envelope():
    road, s1, s2 = bends_and_straight()
    profile = speed_profile(road, SpeedLimits(25.0, 3.0, math.inf, math.inf))
    np.testing.assert_allclose(profile.speed_at([10.0, s1 + 1.0, s2 - 1.0, s2 + 1.0]),
                               [math.sqrt(120.0), 25.0, 25.0, math.sqrt(180.0)])


def test_bad_arguments():
    road = Road.straight(100.0)
    with pytest.raises(ValueError, match="road must be a Road"):
        speed_profile("straight", LIMITS)
    with pytest.raises(ValueError, match="limits must be a SpeedLimits"):
        speed_profile(road, {"max_speed": 20.0})
    with pytest.raises(ValueError, match="spacing"):
        speed_profile(road, LIMITS, spacing=0.0)
    with pytest.raises(ValueError, match="start_speed"):
        speed_profile(road, LIMITS, start_speed=-1.0)
    with pytest.raises(ValueError, match="end_speed is for open roads"):
        speed_profile(stadium(0.0)[0], LIMITS, end_speed=5.0)
