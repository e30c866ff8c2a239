"""The Magic Formula and linear_load tires and combined slip (issue #24 items 3 and 4):
closed forms, the special case that is the report's tire, the friction circle's
bounds, and the envs with every new option on (single = vector step for step,
Gymnasium's checkers clean)."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from checker_warnings import checker_warnings
from gymnasium.utils.env_checker import check_env, data_equivalence
from hypothesis import given, settings
from hypothesis import strategies as st

from bicycle_env import VehicleParams
from bicycle_env.vehicle.presets import PRESETS
from bicycle_env.vehicle.tires import (
    TIRE_MODELS,
    TIRE_TABLE,
    is_grip_limited,
    lateral_force,
)

C_ALPHA = 76666.0
FZ = 13751.2


def magic_formula(alpha, b, c, d, e):
    """Pacejka's Magic Formula, written here from its definition with numpy's libm."""
    x = b * alpha
    return d * np.sin(c * np.arctan(x - e * (x - np.arctan(x))))


@pytest.mark.parametrize("b, c, e, mu", [(10.0, 1.9, 0.97, 1.0), (15.47, 1.3507, -0.0074722, 1.0489),
                                         (5.0, 2.0, 1.0, 0.3), (8.0, 1.2, -2.5, 0.8)])
def test_magic_formula_matches_its_closed_form(b, c, e, mu):
    alpha = np.linspace(-0.6, 0.6, 241)
    got = lateral_force("magic_formula", alpha, C_ALPHA, FZ, mu, mf_b=b, mf_c=c, mf_e=e)
    np.testing.assert_allclose(got, magic_formula(alpha, b, c, mu * FZ, e), rtol=1e-14, atol=1e-10)
    assert np.all(np.abs(got) <= mu * FZ) and np.all(np.sign(got) == np.sign(alpha))


@pytest.mark.parametrize("shape", [0.4, 1.0, 1.3507, 1.6, 2.0])
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_magic_formula_with_e_zero_is_the_report_tire(shape, mu):
    """E = 0, C = the report's B, B = C_alpha / (mu Fz B_report), D = mu Fz: then
    D sin(C atan(B alpha)) = mu Fz sin(B_r atan(C_alpha alpha / (mu Fz B_r))), the
    report's tire (docs/physics.md), within 1e-12 relative."""
    alpha = np.concatenate([np.linspace(-0.8, 0.8, 321), [1e-9, -3e-7, 2.5]])
    report = lateral_force("nonlinear", alpha, C_ALPHA, FZ, mu, shape)
    explicit = lateral_force("magic_formula", alpha, C_ALPHA, FZ, mu, shape,
                             mf_b=C_ALPHA / (mu * FZ * shape), mf_c=shape, mf_e=0.0)
    derived = lateral_force("magic_formula", alpha, C_ALPHA, FZ, mu, shape)  # B, C left 0: derived
    for got in (explicit, derived):
        nonzero = report != 0.0
        assert np.max(np.abs(got[nonzero] - report[nonzero]) / np.abs(report[nonzero])) < 1e-12


def test_default_vehicle_row_derives_the_report_tire():
    """VehicleParams' derived B and C (fields left 0) make the kernels' Magic Formula
    the report's tire at the static loads."""
    p = PRESETS["bmw_320i"].replace(mf_b_front=0.0, mf_c_front=0.0, mf_b_rear=0.0, mf_c_rear=0.0,
                                    mf_e_front=0.0, mf_e_rear=0.0)
    row = p.to_row()
    assert row.mf_c_front == row.mf_c_rear == p.shape_factor
    assert row.mf_b_front == p.cornering_stiffness_front / (p.mu * p.static_load_front * p.shape_factor)
    assert row.mf_b_rear == p.cornering_stiffness_rear / (p.mu * p.static_load_rear * p.shape_factor)


def test_linear_load_is_the_slope_at_zero_and_follows_the_load():
    p = PRESETS["ford_escort"]
    row = p.to_row()
    for axle, c, fz in (("front", p.cornering_stiffness_front, p.static_load_front),
                        ("rear", p.cornering_stiffness_rear, p.static_load_rear)):
        b, cc = getattr(row, f"mf_b_{axle}"), getattr(row, f"mf_c_{axle}")
        lin = lateral_force("linear_load", 0.01, c, fz, p.mu, p.shape_factor, mf_b=b, mf_c=cc)
        assert lin == pytest.approx(c * 0.01, rel=1e-14)  # C_alpha at the static load
        assert lateral_force("linear_load", 0.01, c, 1.2 * fz, p.mu, p.shape_factor, mf_b=b, mf_c=cc) == \
            pytest.approx(1.2 * lin, rel=1e-14)
        h = 1e-7
        mf = lateral_force("magic_formula", np.array([h, -h]), c, fz, p.mu, p.shape_factor, mf_b=b, mf_c=cc,
                           mf_e=getattr(row, f"mf_e_{axle}"))
        assert (mf[0] - mf[1]) / (2 * h) == pytest.approx(lin / 0.01, rel=1e-9)


def test_magic_formula_fields_are_validated_naming_the_field():
    for field, bad, message in (("mf_c_front", 2.5, r"mf_c_front must be <= 2"),
                                ("mf_e_rear", 1.5, r"mf_e_rear must be <= 1"),
                                ("mf_b_rear", -1.0, r"mf_b_rear must be >= 0"),
                                ("mf_e_front", math.inf, r"mf_e_front must be finite")):
        with pytest.raises(ValueError, match=message):
            VehicleParams(**{field: bad})
    assert VehicleParams(mf_e_front=-3.0).mf_e_front == -3.0


def test_combined_rows_are_generated_for_the_grip_limited_tires():
    assert set(TIRE_MODELS) == {"linear", "nonlinear", "magic_formula", "linear_load",
                                "nonlinear_combined", "magic_formula_combined"}
    assert all(is_grip_limited(name) for name in TIRE_MODELS if name.endswith("_combined"))
    combined = TIRE_TABLE[TIRE_MODELS["nonlinear_combined"]]
    assert TIRE_TABLE[combined.closed_form].name == "" and TIRE_TABLE[combined.closed_form].grip_limited


_PURE = {"nonlinear_combined": "nonlinear", "magic_formula_combined": "magic_formula"}


@settings(max_examples=300, deadline=None)
@given(tire=st.sampled_from(sorted(_PURE)), alpha=st.floats(-1.5, 1.5), used=st.floats(-1.0, 1.0),
       mu=st.floats(0.1, 1.5), load=st.floats(500.0, 4e4), shape=st.floats(0.05, 2.0),
       e=st.floats(-3.0, 1.0), stiffness_per_load=st.floats(5.0, 30.0))
def test_friction_circle_bounds_the_resultant(tire, alpha, used, mu, load, shape, e, stiffness_per_load):
    """sqrt(Fx^2 + Fy^2) <= mu Fz for every slip angle and drive force within +-mu Fz,
    and with Fx = 0 the side force is the pure-slip one, bit for bit."""
    c_alpha = stiffness_per_load * load
    peak = mu * load
    fx = used * peak
    kwargs = {"mf_e": e} if tire.startswith("magic") else {}
    fy = float(lateral_force(tire, alpha, c_alpha, load, mu, shape, drive_force=fx, **kwargs))
    assert math.hypot(fx, fy) <= peak * (1.0 + 1e-12)
    pure = float(lateral_force(_PURE[tire], alpha, c_alpha, load, mu, shape, **kwargs))
    assert float(lateral_force(tire, alpha, c_alpha, load, mu, shape, drive_force=0.0, **kwargs)) == pure
    assert abs(fy) <= abs(pure)
    if abs(used) == 1.0:
        assert fy == 0.0


def test_drive_force_outside_the_grip_refused():
    with pytest.raises(ValueError, match="drive_force"):
        lateral_force("nonlinear_combined", 0.1, C_ALPHA, FZ, 1.0, drive_force=1.01 * FZ)


def test_combined_slip_shrinks_the_side_force_under_braking():
    """Braking in a steady turn: the side force a combined-slip tire gives shrinks (the
    car runs wide: less yaw rate) while the pure-slip tire's does not."""
    p = VehicleParams(mu=0.8)
    runs = {}
    for tire in ("nonlinear", "nonlinear_combined"):
        env = gym.make("BicyclePlanarNonlinear-v0", tire=tire, params=p, road=None)
        env.reset(seed=0)
        for _ in range(40):
            _, _, _, _, info = env.step(np.array([0.15, 0.0], np.float32))
        steady = info["yaw_rate"]
        for _ in range(6):
            _, _, _, _, info = env.step(np.array([0.15, -0.6], np.float32))
        runs[tire] = (steady, info["yaw_rate"])
    assert runs["nonlinear"][0] == runs["nonlinear_combined"][0]  # no drive force: pure slip, bit for bit
    assert runs["nonlinear_combined"][1] < runs["nonlinear"][1]


#: Every new option on: Magic Formula with combined slip, load transfer, resistances.
NEW_OPTIONS = {"tire": "magic_formula_combined",
                   "params": PRESETS["bmw_320i"].replace(cg_height=0.55, drag_area=0.65, rolling_resistance=0.012)}


@pytest.mark.parametrize("tire", ["magic_formula", "magic_formula_combined", "linear_load", "nonlinear_combined"])
def test_single_env_equals_vector_env_step_for_step(tire):
    kwargs = {**NEW_OPTIONS, "tire": tire}
    sync = gym.make_vec("BicyclePlanarNonlinear-v0", 4, vectorization_mode="sync", **kwargs)
    native = gym.make_vec("BicyclePlanarNonlinear-v0", 4, vectorization_mode="vector_entry_point", **kwargs)
    assert data_equivalence(sync.reset(seed=2), native.reset(seed=2), exact=True)
    rng = np.random.default_rng(2)
    for step in range(150):
        actions = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        assert data_equivalence(sync.step(actions), native.step(actions), exact=True), f"step {step}"


def test_env_checkers_clean_with_the_new_options():
    """Gymnasium's check_env and SB3's, as tests/test_env.py runs them on the ids."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("BicyclePlanarNonlinear-v0", render_mode="rgb_array", **NEW_OPTIONS).unwrapped)
        sb3_check_env(gym.make("BicyclePlanarNonlinear-v0", **NEW_OPTIONS).unwrapped, warn=True)
    assert checker_warnings(caught) == []
