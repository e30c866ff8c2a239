"""Formulas pinned where a looser test let a small slip through: each reward term
against its formula with distinct, non-default weights; every applied input under a
delay; the low-speed lateral rate against an eigen-solve and the model's own
Jacobian; a friction patch's edge inside the road. Each test names the slip it
catches (a term reading another's weight, one input of the delay queue left
unshifted, a few percent off the rate, an edge read on the wrong side)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bicycle_env import BicyclePlanarEnv, RewardWeights, VehicleParams
from bicycle_env.vehicle.actuators import Actuators
from bicycle_env.vehicle.dynamics import INPUT_NAMES, derivative, low_speed_lateral_rate
from bicycle_env.vehicle.friction import FrictionProfile
from bicycle_env.vehicle.presets import PRESETS

#: Weights and scales all different from each other and from the defaults, so that a
#: term that reads another term's weight or scale gives another value.
WEIGHTS = RewardWeights(heading=0.37, speed=0.23, steer_rate=0.71, torque=0.053, lateral_scale=0.8,
                        heading_scale=0.29, speed_scale=3.1, steer_rate_scale=0.17)


def expected_terms(info, steer_cmd, previous_steer_cmd, torque_cmd, dt, weights=WEIGHTS):
    """The reward terms of RewardWeights' docstring from one step's info values."""
    target = info["target_speed"]
    progress = min(max(info["speed_along_road"] / target, 0.0), 1.0)
    return {
        "reward_progress": progress * (
            (1.0 - weights.fine_centring) * math.exp(-(info["lateral_error"] / weights.lateral_scale) ** 2)
            + weights.fine_centring * math.exp(-(info["lateral_error"] / weights.fine_lateral_scale) ** 2)),
        "reward_heading": -weights.heading * min(1.0, (info["heading_error"] / weights.heading_scale) ** 2),
        "reward_speed": -weights.speed * min(1.0, ((info["vx"] - target) / weights.speed_scale) ** 2),
        "reward_steer_rate": -weights.steer_rate * min(
            1.0, ((steer_cmd - previous_steer_cmd) / weights.steer_rate_scale) ** 2),
        "reward_torque": -weights.torque * torque_cmd ** 2,
    }


def test_each_reward_term_follows_its_formula_with_its_own_weight():
    env = BicyclePlanarEnv(reward_weights=WEIGHTS, target_speed=17.0)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    previous_steer = 0.0
    unsaturated = {name: 0 for name in ("reward_heading", "reward_speed", "reward_steer_rate")}
    for _ in range(60):
        # small commands keep the car on the road and most penalties below their cap
        action = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.5, 0.5)], dtype=np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        expected = expected_terms(info, float(action[0]), previous_steer, float(action[1]), env.unwrapped.dt)
        for name, value in expected.items():
            assert info[name] == pytest.approx(value, rel=1e-12, abs=1e-15), name
        assert reward == pytest.approx(sum(expected.values()), rel=1e-12, abs=1e-15)
        for name in unsaturated:
            weight = getattr(WEIGHTS, name.removeprefix("reward_"))
            unsaturated[name] += 0.0 < -info[name] < weight
        previous_steer = float(action[0])
        assert not (terminated or truncated)
    # each capped penalty was exercised inside its cap, where its weight and scale show
    assert all(count > 10 for count in unsaturated.values()), unsaturated


def test_the_fine_centring_share_follows_its_formula():
    """RewardWeights.fine_centring moves its share of the centring to the narrow
    Gaussian of fine_lateral_scale; each weight read from its own field."""
    weights = RewardWeights(heading=0.37, speed=0.23, steer_rate=0.71, torque=0.053, lateral_scale=0.8,
                            heading_scale=0.29, speed_scale=3.1, steer_rate_scale=0.17, fine_centring=0.35,
                            fine_lateral_scale=0.09)
    env = BicyclePlanarEnv(reward_weights=weights, target_speed=17.0)
    env.reset(seed=37)  # a start 2.3 cm off the centreline, drifting to 0.5 m
    rng = np.random.default_rng(1)
    previous_steer, fine_ratios = 0.0, []
    for _ in range(40):
        action = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.5, 0.5)], dtype=np.float32)
        _, reward, terminated, _, info = env.step(action)
        expected = expected_terms(info, float(action[0]), previous_steer, float(action[1]), env.unwrapped.dt,
                                  weights)
        assert info["reward_progress"] == pytest.approx(expected["reward_progress"], rel=1e-12, abs=1e-15)
        assert reward == pytest.approx(sum(expected.values()), rel=1e-12, abs=1e-15)
        previous_steer = float(action[0])
        fine_ratios.append(abs(info["lateral_error"]) / weights.fine_lateral_scale)
        assert not terminated
    # the errors crossed the narrow scale, where the share shows
    assert min(fine_ratios) < 0.5 < 1.5 < max(fine_ratios)


@pytest.mark.parametrize("bad", [-0.1, 1.5, True, float("nan"), "0.5"])
def test_a_fine_centring_share_outside_0_1_is_refused(bad):
    with pytest.raises(ValueError, match="fine_centring must be a number in"):
        RewardWeights(fine_centring=bad)


@pytest.mark.parametrize("bad", [0.0, -0.05, float("inf")])
def test_a_fine_lateral_scale_not_positive_is_refused(bad):
    with pytest.raises(ValueError, match="fine_lateral_scale must be a finite number > 0"):
        RewardWeights(fine_lateral_scale=bad)


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_every_applied_input_is_the_command_delay_periods_earlier(delay):
    env = BicyclePlanarEnv(road=None, full_inputs=True, actuators=Actuators(delay_steps=delay))
    env.reset(seed=0)
    task = env.unwrapped.task
    scale = {"steer": task.max_steer, "torque_front": task.max_torque, "torque_rear": task.max_torque_rear,
             "steer_rear": task.max_steer_rear}
    commands = np.random.default_rng(delay).uniform(-1.0, 1.0, (12, len(INPUT_NAMES))).astype(np.float32)
    infos = [env.step(command)[4] for command in commands]
    applied = np.array([[info[name] for name in INPUT_NAMES] for info in infos])
    assert not applied[:delay].any()  # zero commands fill the queue at the reset
    expected = commands[:-delay].astype(np.float64) * np.array([scale[name] for name in INPUT_NAMES])
    np.testing.assert_array_equal(applied[delay:], expected)


def _lateral_matrices(params: VehicleParams):
    cf, cr, a, b = params.cornering_stiffness_front, params.cornering_stiffness_rear, params.a, params.b
    mass_matrix = np.diag([params.mass, params.yaw_inertia])
    damping = np.array([[cf + cr, a * cf - b * cr], [a * cf - b * cr, a * a * cf + b * b * cr]])
    return mass_matrix, damping


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_low_speed_lateral_rate_is_the_largest_eigenvalue(name):
    params = PRESETS[name]
    mass_matrix, damping = _lateral_matrices(params)
    eigen = np.linalg.eigvals(np.linalg.solve(mass_matrix, damping)).real.max() / params.slip_speed_floor
    assert low_speed_lateral_rate(params) == pytest.approx(eigen, rel=1e-12)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_low_speed_lateral_rate_is_the_stiffest_mode_of_the_models_jacobian(name):
    # At vx = 0 the small-angle slip is (vx delta - V_lat) / v_floor: linear in
    # (vy, r), so central differences of the model's own derivative are exact to
    # rounding, and the Jacobian's fastest decay is the rate.
    params = PRESETS[name]
    inputs = np.zeros(len(INPUT_NAMES))
    jacobian = np.empty((2, 2))
    for column, (index, step) in enumerate(((1, 1e-3), (2, 1e-4))):
        plus, minus = np.zeros(6), np.zeros(6)
        plus[index], minus[index] = step, -step
        jacobian[:, column] = (derivative(plus, inputs, params)[1:3] - derivative(minus, inputs, params)[1:3]) \
            / (2.0 * step)
    fastest = -np.linalg.eigvals(jacobian).real.min()
    assert low_speed_lateral_rate(params) == pytest.approx(fastest, rel=1e-8)


def test_low_speed_lateral_rate_of_the_report_vehicle():
    assert low_speed_lateral_rate(VehicleParams()) == pytest.approx(119.5, abs=0.05)  # docs/physics.md


def test_a_friction_patch_edge_inside_the_road_is_taken_on_its_own_side():
    start, end, patch_mu, base_mu = 100.37, 151.2, 0.3, 0.9
    env = BicyclePlanarEnv(tire="nonlinear", road="straight", params=VehicleParams(mu=base_mu),
                           friction_profile=FrictionProfile(((start, end, patch_mu),)))
    _, info = env.reset(seed=0, options={"state": {"vx": 20.0}})
    below, inside, beyond = [], [], []
    for _ in range(300):
        s_before = info["s"]
        _, _, terminated, truncated, info = env.step(np.array([0.0, 0.1], dtype=np.float32))
        # the tires take mu at the period's starting s; a patch holds from its start
        # (inclusive) to its end (exclusive)
        if s_before < start:
            below.append((s_before, info["mu"]))
        elif s_before < end:
            inside.append((s_before, info["mu"]))
        else:
            beyond.append((s_before, info["mu"]))
        assert not (terminated or truncated)
    assert {mu for _, mu in below} == {base_mu} and {mu for _, mu in beyond} == {base_mu}
    assert {mu for _, mu in inside} == {patch_mu}
    # the periods next to each edge were driven (a period covers about 1 m at 20 m/s)
    assert start - below[-1][0] < 1.5 and inside[0][0] - start < 1.5
    assert end - inside[-1][0] < 1.5 and beyond[0][0] - end < 1.5
