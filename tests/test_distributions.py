"""VehicleDistribution: every draw validates and stays finite, the same seed gives the
same vehicles, log-uniform draws stay in bounds with the right median, a payload moves
mass, CG and yaw inertia as the closed forms say, and invalid distributions are
refused naming the fault."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bicycle_env.vehicle.distributions import (
    FIELD_NAMES,
    ParameterRange,
    PointLoad,
    VehicleDistribution,
)
from bicycle_env.vehicle.params import FIELD_MAXIMA, GRAVITY, VehicleParams
from bicycle_env.vehicle.presets import PRESETS

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None)
#: The fields drawn from any positive range (those with a maximum are drawn below).
RANGED_FIELDS = [f for f in FIELD_NAMES if f != "mu" and f not in FIELD_MAXIMA]


@st.composite
def ranges(draw, low=1e-3, high=1e6, log=True):
    a = draw(st.floats(low, high))
    b = draw(st.floats(low, high))
    scale = draw(st.sampled_from(["uniform", "log"])) if log else "uniform"
    return ParameterRange(min(a, b), max(a, b), scale)


@st.composite
def distributions(draw):
    vehicles = tuple(draw(st.lists(st.sampled_from(sorted(PRESETS)), min_size=1, max_size=4)))
    weights = draw(st.one_of(st.none(), st.lists(st.floats(0.0, 10.0), min_size=len(vehicles),
                                                 max_size=len(vehicles)).filter(lambda w: sum(w) > 0)))
    absolute = {name: draw(ranges()) for name in draw(st.sets(st.sampled_from(RANGED_FIELDS), max_size=4))}
    scaled_names = draw(st.sets(st.sampled_from([f for f in RANGED_FIELDS if f not in absolute]), max_size=3))
    scales = {name: draw(ranges(0.2, 5.0)) for name in scaled_names}
    if draw(st.booleans()):
        absolute["shape_factor"] = draw(ranges(0.1, 2.0))
    if draw(st.booleans()):
        absolute["mf_c_front"] = draw(ranges(0.1, 2.0))
    if draw(st.booleans()):
        absolute["mf_e_rear"] = draw(ranges(-3.0, 1.0, log=False))
    base = VehicleDistribution(vehicles, None if weights is None else tuple(weights), absolute, scales)
    load = None
    if draw(st.booleans()):
        a_min, b_min = base.field_bounds("a")[0], base.field_bounds("b")[0]
        x1 = draw(st.floats(-0.99, 0.99)) * min(a_min, b_min)
        x2 = draw(st.floats(-0.99, 0.99)) * min(a_min, b_min)
        load = PointLoad(draw(ranges(0.0, 5e4, log=False)) if draw(st.booleans()) else (0.0, 800.0),
                         (min(x1, x2), max(x1, x2)), draw(st.booleans()))
    mu = draw(st.one_of(st.none(), ranges(0.05, 1.5)))
    return dataclasses.replace(base, load=load, mu=mu)


@SETTINGS
@given(distributions(), st.integers(0, 2**32 - 1))
def test_every_draw_is_a_valid_finite_vehicle_and_the_seed_repeats_it(dist, seed):
    rng, again = np.random.default_rng(seed), np.random.default_rng(seed)
    drawn = [dist.sample(rng) for _ in range(5)]
    assert drawn == [dist.sample(again) for _ in range(5)]
    for p in drawn:
        assert isinstance(p, VehicleParams) and p.replace() == p
        assert np.all(np.isfinite(p.to_array()))
        moved_by_load = set() if dist.load is None else {"mass", "a", "b", "yaw_inertia"} | (
            {"cornering_stiffness_front", "cornering_stiffness_rear"} if dist.load.stiffness_follows_load
            else set())
        for name, r in dist.ranges.items():
            if name not in moved_by_load:
                assert r.low <= getattr(p, name) <= r.high
        if dist.mu is not None:
            assert dist.mu.low <= p.mu <= dist.mu.high
        for name in FIELD_NAMES:
            low, high = dist.bounds(name)
            slack = 1e-12 * max(abs(low), abs(high))
            assert low - slack <= getattr(p, name) <= high + slack, name
    assert pickle.loads(pickle.dumps(dist)) == dist and hash(dist) == hash(pickle.loads(pickle.dumps(dist)))


@SETTINGS
@given(st.floats(1e-6, 1e3), st.floats(1.0, 1e6))
def test_log_uniform_draws_stay_in_bounds_with_the_geometric_median(low, ratio):
    r = ParameterRange(low, low * ratio, "log")
    u = np.random.default_rng(0).random(4000)
    x = np.array([r.at(v) for v in u])
    assert np.all((x >= r.low) & (x <= r.high))
    # uniform in log x: P(x < sqrt(low high)) = 1/2; 4000 draws: 4 sigma = 0.032
    assert abs(np.mean(x < math.sqrt(r.low * r.high)) - 0.5) < 0.032 or ratio < 1.0 + 1e-9
    assert r.at(0.0) == r.low


def test_bounds_are_reached_at_the_corners_of_a_payload():
    dist = VehicleDistribution(("report",), load=PointLoad((0.0, 500.0), (-0.5, 1.0)))
    p = PRESETS["report"]
    front_heavy = PointLoad((0.0, 1.0), (0.0, 1.0)).apply(p, 500.0, 1.0)
    rear_heavy = PointLoad((0.0, 1.0), (-1.0, 0.0)).apply(p, 500.0, -0.5)
    assert dist.bounds("mass") == (p.mass, p.mass + 500.0)
    assert dist.bounds("a") == pytest.approx((front_heavy.a, rear_heavy.a), rel=1e-15)
    assert dist.bounds("yaw_inertia") == pytest.approx((p.yaw_inertia, front_heavy.yaw_inertia), rel=1e-15)
    assert dist.bounds("cornering_stiffness_front") == (p.cornering_stiffness_front,) * 2
    with pytest.raises(ValueError, match="'masss'"):
        dist.bounds("masss")


def test_uniform_quantiles_and_the_choice_among_vehicles():
    assert ParameterRange(2.0, 4.0).at(0.25) == 2.5
    dist = VehicleDistribution(("report", "bmw_320i", "bus_front_unit"), weights=(1.0, 0.0, 3.0))
    chosen = [dist.from_uniforms([u]).mass for u in (0.0, 0.2499, 0.25, 0.9999)]
    assert chosen == [3090.0, 3090.0, 15873.0, 15873.0]
    even = VehicleDistribution(("report", "bmw_320i"))
    assert [even.from_uniforms([u]) for u in (0.49, 0.5)] == [PRESETS["report"], PRESETS["bmw_320i"]]


@SETTINGS
@given(st.sampled_from(sorted(PRESETS)), st.floats(0.0, 3e4), st.floats(-0.999, 0.999), st.booleans())
def test_a_payload_conserves_mass_moments_and_axle_loads(name, payload, fraction, follow):
    p = PRESETS[name]
    x = fraction * (p.a if fraction > 0 else p.b)
    loaded = PointLoad((0.0, 1.0), (-0.5, 0.5), follow).apply(p, payload, x)
    total = p.mass + payload
    assert loaded.mass == pytest.approx(total, rel=1e-15)
    assert loaded.wheelbase == pytest.approx(p.wheelbase, rel=1e-14)
    # the new CG: first moment of body (at 0) and payload (at x) about it is zero
    x_cg = p.a - loaded.a
    assert p.mass * (0.0 - x_cg) + payload * (x - x_cg) == pytest.approx(0.0, abs=1e-9 * total * p.wheelbase)
    # yaw inertia about the new CG, parallel-axis theorem term by term
    assert loaded.yaw_inertia == pytest.approx(p.yaw_inertia + p.mass * x_cg**2 + payload * (x - x_cg)**2,
                                               rel=1e-12)
    # static loads: the old ones plus the payload's lever-rule share
    assert loaded.static_load_front == pytest.approx(
        p.static_load_front + payload * GRAVITY * (p.b + x) / p.wheelbase, rel=1e-12)
    assert loaded.static_load_front + loaded.static_load_rear == pytest.approx(total * GRAVITY, rel=1e-12)
    if follow:
        assert loaded.cornering_stiffness_front / loaded.static_load_front == pytest.approx(
            p.cornering_stiffness_front / p.static_load_front, rel=1e-12)
    else:
        assert loaded.cornering_stiffness_front == p.cornering_stiffness_front


@pytest.mark.parametrize("kwargs, match", [
    ({"ranges": {"masss": (1000.0, 2000.0)}}, r"unknown VehicleParams fields \['masss'\]"),
    ({"scales": {"yaw": (0.9, 1.1)}}, r"unknown VehicleParams fields \['yaw'\]"),
    ({"ranges": {"mass": (2000.0, 1000.0)}}, r"ranges\['mass'\].*low > high"),
    ({"ranges": {"a": (math.nan, 1.0)}}, r"ranges\['a'\].*finite"),
    ({"ranges": {"b": (-1.0, 1.0)}}, r"ranges\['b'\] allows b = -1.0"),
    ({"scales": {"mass": (0.0, 1.0)}}, r"scales\['mass'\] allows mass = 0.0"),
    ({"ranges": {"shape_factor": (1.0, 2.5)}}, r"shape_factor = 2.5.*<= 2"),
    ({"ranges": {"mu": (0.2, 1.0)}}, "mu=..."),
    ({"mu": (-0.1, 1.0)}, "mu allows mu = -0.1"),
    ({"mu": (math.inf, math.inf)}, "finite"),
    ({"ranges": {"mass": (1.0, 2.0)}, "scales": {"mass": (1.0, 2.0)}}, r"\['mass'\] are in both"),
    ({"vehicles": ()}, "empty"),
    ({"vehicles": ("lorry",)}, "'lorry'"),
    ({"vehicles": ("report",), "weights": (1.0, 2.0)}, "2 entries for 1 vehicles"),
    ({"vehicles": ("report",), "weights": (0.0,)}, "not all zero"),
    ({"load": PointLoad((0.0, 500.0), (-2.0, 0.5))}, r"load.position \[-2.0, 0.5\]"),
    ({"ranges": {"a": (0.5, 2.0)}, "load": PointLoad((0.0, 500.0), (-0.4, 0.6))}, "load.position"),
])
def test_invalid_distributions_are_refused_naming_the_fault(kwargs, match):
    with pytest.raises(ValueError, match=match):
        VehicleDistribution(**kwargs)


def test_a_log_uniform_range_needs_a_positive_low():
    with pytest.raises(ValueError, match="log-uniform ParameterRange needs low > 0"):
        ParameterRange(0.0, 2.0, "log")
    with pytest.raises(ValueError, match="scale must be one of"):
        ParameterRange(1.0, 2.0, "normal")


def test_point_load_ranges_are_checked():
    with pytest.raises(ValueError, match="PointLoad.mass must be >= 0"):
        PointLoad((-10.0, 100.0), (0.0, 0.1))
    with pytest.raises(ValueError, match="signed coordinate"):
        PointLoad((0.0, 100.0), ParameterRange(0.1, 0.2, "log"))


def test_friction_variation_is_flagged_and_draw_count_is_exact():
    assert not VehicleDistribution(("report", "ford_escort")).varies_friction
    dist = VehicleDistribution(ranges={"mass": (2000.0, 4000.0)}, load=PointLoad((0.0, 300.0), (-0.5, 0.5)),
                               mu=(0.3, 1.0))
    assert dist.varies_friction and dist.n_draws == 1 + 1 + 2 + 1
    with pytest.raises(ValueError, match="need 5 uniform numbers"):
        dist.from_uniforms([0.5] * 4)
    with pytest.raises(ValueError, match="numpy.random.Generator"):
        dist.sample(0)


# --- the compiled draw ------------------------------------------------------------

@SETTINGS
@given(distributions(), st.integers(0, 2**63 - 1))
def test_the_compiled_draw_equals_from_uniforms_bit_for_bit(dist, key):
    """draw_vehicle (what the envs run at a reset) gives from_uniforms' vehicle of the
    same stream's uniforms, and vehicle_row its to_array(), exactly."""
    from bicycle_env.vehicle.distributions import N_FIELDS, draw_vehicle
    from bicycle_env.common.episode_rng import new_stream, next_uniform
    from bicycle_env.vehicle.params import N_PARAMS

    encoding = dist.as_array()
    stream, copy = new_stream(key), new_stream(key)
    fields, row = np.zeros(N_FIELDS), np.zeros(N_PARAMS)
    for _ in range(3):
        draw_vehicle(stream, encoding, fields, row)
        expected = dist.from_uniforms([next_uniform(copy) for _ in range(dist.n_draws)])
        assert VehicleParams(*fields) == expected
        assert np.array_equal(row, expected.to_array())
    assert stream[0] == copy[0]
