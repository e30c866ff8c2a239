"""The Gymnasium env: registration, checkers, spaces, inputs, info, reset, episodes."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import bicycle_env
from bicycle_env import TERMINATION_REASONS, BicyclePlanarEnv, Road, VehicleParams
from checker_warnings import checker_warnings

ENV_IDS = ["BicyclePlanar-v0", "BicyclePlanarNonlinear-v0"]
STATE_KEYS = ["vx", "vy", "yaw_rate", "yaw", "x", "y"]
REQUIRED_INFO = STATE_KEYS + [
    "ay", "alpha_front", "alpha_rear", "fy_front", "fy_rear",
    "steer", "torque_front", "torque_rear", "steer_rear",
    "lateral_error", "heading_error", "curvature", "target_speed",
]


# --- registration -------------------------------------------------------------

def test_ids_registered_with_tires_and_time_limit():
    for env_id, tire in zip(ENV_IDS, ["linear", "nonlinear"]):
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == bicycle_env.MAX_EPISODE_STEPS
        env = gym.make(env_id)
        assert env.unwrapped.tire == tire
        assert isinstance(env.unwrapped.params, VehicleParams)
        env.close()


def test_registration_is_idempotent_without_warnings():
    import importlib

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bicycle_env.register_envs()
        importlib.reload(bicycle_env)
    assert all(env_id in gym.registry for env_id in ENV_IDS)


def test_module_prefixed_id_works_in_fresh_process():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('bicycle_env:BicyclePlanar-v0')\n"
        "obs, info = env.reset(seed=1)\n"
        "print(obs.shape[0], info['vx'] > 0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["18", "True"]


def test_import_does_not_import_drawing_libraries():
    code = "import sys, bicycle_env; print('pygame' in sys.modules, 'matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]


# --- the checkers ---------------------------------------------------------------

@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env_passes_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert checker_warnings(caught) == []
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env_passes_without_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    assert checker_warnings(caught) == []


# --- spaces and types -------------------------------------------------------------

@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spaces_types_and_bounds(env_id):
    env = gym.make(env_id)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.observation_space.dtype == np.float32
    assert np.all(np.isfinite(env.observation_space.low))
    assert np.all(np.isfinite(env.observation_space.high))
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert type(reward) is float
        assert type(terminated) is bool and type(truncated) is bool
        assert env.observation_space.contains(obs)
        if terminated:
            obs, info = env.reset()


def test_full_inputs_action_space_drives_rear_axle():
    env = BicyclePlanarEnv(full_inputs=True, road=None)
    assert env.action_space.shape == (4,)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.5, 0.5], np.float32))
    assert info["torque_rear"] == pytest.approx(0.5 * env.max_torque_rear)
    assert info["steer_rear"] == pytest.approx(0.5 * env.max_steer_rear)
    assert info["torque_front"] == 0.0 and info["steer"] == 0.0
    # Rear steer alone turns the car the other way: r -> Vx (tan df - tan dr) / L.
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, 0.5], np.float32))
    assert info["yaw_rate"] < 0


def test_report_inputs_are_in_range():
    env = BicyclePlanarEnv()
    assert env.max_steer >= 0.2 and env.max_torque >= 2200.0


# --- actions: scaling, saturation, refusal -----------------------------------------

def test_action_scaling_and_saturation():
    env = BicyclePlanarEnv(road=None)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5, -0.25], np.float32))
    assert info["steer"] == pytest.approx(0.5 * env.max_steer)
    assert info["torque_front"] == pytest.approx(-0.25 * env.max_torque)
    _, _, _, _, info = env.step(np.array([7.0, -3.0]))
    assert info["steer"] == env.max_steer and info["torque_front"] == -env.max_torque
    _, _, _, _, info = env.step([0.1, 0.2])  # a list is accepted
    assert info["steer"] == pytest.approx(0.1 * env.max_steer)


@pytest.mark.parametrize("bad", [
    np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.array([-np.inf, 0.0], np.float32),
    np.zeros(3), np.zeros((2, 1)), np.zeros(1), [0.0], "left",
])
def test_bad_action_raises_and_changes_nothing(bad):
    env = BicyclePlanarEnv()
    env.reset(seed=5)
    env.step(np.array([0.1, 0.1], np.float32))
    state_before = env.state
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    np.testing.assert_array_equal(env.state, state_before)
    # and it continues exactly as an untouched twin would
    twin = BicyclePlanarEnv()
    twin.reset(seed=5)
    twin.step(np.array([0.1, 0.1], np.float32))
    a = env.step(np.array([0.2, 0.0], np.float32))
    b = twin.step(np.array([0.2, 0.0], np.float32))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1] and a[4] == b[4]


# --- info -------------------------------------------------------------------------

@pytest.mark.parametrize("env_id", ENV_IDS)
def test_info_keys_after_reset_and_step(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    assert set(REQUIRED_INFO) <= set(info)
    assert all(type(info[k]) is np.float64 and math.isfinite(info[k]) for k in REQUIRED_INFO)
    _, _, _, _, info = env.step(np.array([0.2, 0.3], np.float32))
    assert set(REQUIRED_INFO) <= set(info)
    assert info["termination_code"] == 0 and TERMINATION_REASONS[info["termination_code"]] == ""


def test_info_is_consistent_with_the_state_and_model():
    """ay equals dVy/dt + r Vx from the dynamics; slip and forces match the tire model."""
    from bicycle_env.vehicle.dynamics import derivative

    params = VehicleParams()
    env = BicyclePlanarEnv(road=None)
    env.reset(seed=0)
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([0.4, 0.2], np.float32))
    state = [info[k] for k in STATE_KEYS]
    np.testing.assert_array_equal(state, env.unwrapped.state)
    inputs = [info["steer"], info["torque_front"], info["torque_rear"], info["steer_rear"]]
    d = derivative(state, inputs, params)
    assert info["ay"] == pytest.approx(d[1] + info["yaw_rate"] * info["vx"], rel=1e-12)
    alpha_f = info["steer"] - (info["vy"] + params.a * info["yaw_rate"]) / info["vx"]
    alpha_r = -(info["vy"] - params.b * info["yaw_rate"]) / info["vx"]
    assert info["alpha_front"] == pytest.approx(alpha_f, rel=1e-12)
    assert info["alpha_rear"] == pytest.approx(alpha_r, rel=1e-12)
    assert info["fy_front"] == pytest.approx(params.cornering_stiffness_front * alpha_f, rel=1e-12)
    assert info["fy_rear"] == pytest.approx(params.cornering_stiffness_rear * alpha_r, rel=1e-12)


def test_observation_has_no_lag():
    """The observation after a step describes the state after it."""
    env = BicyclePlanarEnv(road="straight")
    env.reset(seed=0, options={"state": {"vx": 20.0}})
    obs, _, _, _, info = env.step(np.array([0.5, 1.0], np.float32))
    assert obs[0] == pytest.approx(info["vx"] / 40.0, rel=1e-6)
    assert obs[2] == pytest.approx(info["yaw_rate"] / 1.0, rel=1e-6, abs=1e-7)
    assert obs[3] == pytest.approx(info["lateral_error"] / 1.8, rel=1e-6, abs=1e-7)
    assert obs[6] == pytest.approx(0.5) and obs[7] == pytest.approx(1.0)


# --- reset ------------------------------------------------------------------------

def test_reset_with_state_starts_exactly_there():
    env = BicyclePlanarEnv(road="straight")
    state = {"vx": 12.5, "vy": 0.25, "yaw_rate": -0.1, "yaw": 0.05, "x": 30.0, "y": 0.4}
    _, info = env.reset(seed=0, options={"state": state})
    for key, value in state.items():
        assert info[key] == value
    _, info = env.reset(seed=0, options={"state": {"vx": 7.0}})
    assert info["vx"] == 7.0 and info["vy"] == 0.0 and info["x"] == 0.0 and info["y"] == 0.0
    assert info["yaw"] == 0.0


@pytest.mark.parametrize("options, match", [
    ({"stat": {}}, "unknown reset option"),
    ({"state": {"speed": 3.0}}, "unknown state key"),
    ({"state": {"vx": float("nan")}}, "finite"),
    ({"state": {"y": float("inf")}}, "finite"),
    ({"state": {"vx": "fast"}}, "number"),
    ({"state": [1, 2]}, "dict"),
])
def test_bad_reset_options_refused_and_env_stays_usable(options, match):
    env = BicyclePlanarEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)
    obs, info = env.reset(seed=1)
    assert np.all(np.isfinite(obs))
    env.step(env.action_space.sample())


# --- determinism and roads --------------------------------------------------------

def _rollout(env_id, seed, steps=200):
    env = gym.make(env_id)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trajectory = [obs]
    rewards = []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample() * 0.2)
        trajectory.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            obs, info = env.reset()
    return np.array(trajectory), np.array(rewards), env.unwrapped.road


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_gives_bit_identical_episodes(env_id):
    a_obs, a_rew, _ = _rollout(env_id, 11)
    b_obs, b_rew, _ = _rollout(env_id, 11)
    assert a_obs.tobytes() == b_obs.tobytes()
    assert a_rew.tobytes() == b_rew.tobytes()


def test_different_seeds_give_different_roads():
    roads = [_rollout("BicyclePlanar-v0", seed, steps=1)[2] for seed in range(5)]
    for i in range(len(roads)):
        for j in range(i + 1, len(roads)):
            n = min(len(roads[i].x), len(roads[j].x))
            assert not np.allclose(roads[i].curvature[:n], roads[j].curvature[:n])


@pytest.mark.parametrize("seed", range(10))
def test_generated_roads_are_drivable_at_target_speed(seed):
    rng = np.random.default_rng(seed)
    road = Road.random(rng, length=2500.0, design_speed=20.0)
    assert road.length >= 2500.0
    assert 3.5 <= road.lane_width <= 3.7
    # tightest bend needs at most 0.3 g at the design speed
    assert np.max(np.abs(road.curvature)) * 20.0**2 <= 0.3 * 9.81 * (1 + 1e-9)
    # continuous curvature: at most kappa_max over a 30 m clothoid per 0.5 m sample
    assert np.max(np.abs(np.diff(road.curvature))) <= 0.3 * 9.81 / 400.0 * 0.5 / 30.0 * 2.0 + 1e-12
    assert np.any(road.curvature > 0) and np.any(road.curvature < 0)
    # the sampled geometry is the integral of the heading: chords point along the
    # heading at their midpoint (to O(ds^2) of the curvature-slope jump at knots),
    # and a ten times finer sampling lands on the same points
    # (every ds from 0, and the last sample at the length: a shorter last chord)
    step_heading = np.arctan2(np.diff(road.y), np.diff(road.x))
    mid = road.heading_at(0.5 * (road.s[:-1] + road.s[1:]))
    assert np.max(np.abs(np.angle(np.exp(1j * (step_heading - mid))))) < 1e-5
    fine = Road(road.knot_s, road.knot_curvature, sample_spacing=road.ds / 10)
    uniform = 10 * np.arange(len(road.s) - 1)
    np.testing.assert_allclose(fine.s[uniform], road.s[:-1], atol=1e-9)
    np.testing.assert_allclose(fine.x[uniform], road.x[:-1], atol=1e-6)
    np.testing.assert_allclose(fine.y[uniform], road.y[:-1], atol=1e-6)
    assert fine.s[-1] == road.s[-1] == road.length
    np.testing.assert_allclose((fine.x[-1], fine.y[-1]), (road.x[-1], road.y[-1]), atol=1e-6)


def test_road_tracking_matches_geometry_on_a_circle():
    """On a circle of radius R centred at (0, R), lateral error is R - distance to centre."""
    radius = 150.0
    env = BicyclePlanarEnv(road="circle", circle_radius=radius)
    for angle, offset in [(0.3, 0.5), (2.0, -1.2), (4.0, 0.0), (7.0, 1.0)]:
        rho = radius - offset
        x, y = rho * math.sin(angle), radius - rho * math.cos(angle)
        _, info = env.reset(options={"state": {"x": x, "y": y, "yaw": angle + 0.01}})
        assert info["lateral_error"] == pytest.approx(offset, abs=1e-3)
        assert info["curvature"] == pytest.approx(1.0 / radius)
        assert info["heading_error"] == pytest.approx(0.01, abs=1e-4)
        # a place passed twice may match on either lap
        lap = 2 * math.pi * radius
        assert (info["s"] - radius * angle + 0.5 * lap) % lap - 0.5 * lap == pytest.approx(0.0, abs=1e-2)
    # driving round: s keeps growing past one lap
    env.reset(options={"state": {"x": 0.0, "y": 0.0, "vx": 20.0}})
    feed_forward = env.params.wheelbase / radius + env.params.understeer_gradient * 400 / 9.81 / radius
    _, info = env.reset(options={"state": {"x": 0.0, "y": 0.0, "vx": 20.0}})
    for _ in range(1200):
        steer = feed_forward - 0.1 * info["lateral_error"] - 0.5 * info["heading_error"]
        torque = 0.2 * (20.0 - info["vx"])
        _, _, terminated, _, info = env.step(np.array([steer / env.max_steer, torque], np.float32))
        assert not terminated
    assert info["s"] > 2 * math.pi * radius


def test_named_roads_and_custom_road():
    for name in ["straight", "circle", "double_lane_change"]:
        env = BicyclePlanarEnv(road=name)
        obs, info = env.reset(seed=0)
        assert env.road.name == name and np.all(np.isfinite(obs))
    road = Road.straight(500.0, lane_width=3.5)
    env = BicyclePlanarEnv(road=road)
    env.reset(seed=0)
    assert env.road is road


def test_double_lane_change_geometry():
    road = Road.double_lane_change(300.0)
    # the offset section is 3.5 m to the left (the centreline is rebuilt from its
    # estimated curvature, so it reproduces the course to about a millimetre)
    assert np.allclose(road.y[(road.x > 47) & (road.x < 68)], 3.5, atol=1e-3)
    assert np.allclose(road.y[road.x < 15], 0.0, atol=1e-9)
    assert np.allclose(road.y[road.x > 96], 0.0, atol=1e-3)
    # half-cosine ramps: peak curvature offset pi^2 / (2 l^2), l = 30 m out, 25 m back
    first = road.curvature[(road.x > 14) & (road.x < 46)]
    second = road.curvature[(road.x > 69) & (road.x < 96)]
    assert np.max(np.abs(first)) == pytest.approx(math.pi**2 * 3.5 / (2 * 30.0**2), rel=0.02)
    assert np.max(np.abs(second)) == pytest.approx(math.pi**2 * 3.5 / (2 * 25.0**2), rel=0.02)


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="tire"):
        BicyclePlanarEnv(tire="square")
    with pytest.raises(ValueError, match="slip"):
        BicyclePlanarEnv(slip="big")
    with pytest.raises(ValueError, match="road"):
        BicyclePlanarEnv(road="moon")
    with pytest.raises(ValueError, match="dt"):
        BicyclePlanarEnv(dt=0.0)
    with pytest.raises(ValueError, match="substeps"):
        BicyclePlanarEnv(substeps=0)
    with pytest.raises(ValueError, match="target_speed"):
        BicyclePlanarEnv(target_speed=float("nan"))
    with pytest.raises(ValueError, match="render_mode"):
        BicyclePlanarEnv(render_mode="ascii")
    with pytest.raises(TypeError, match="params"):
        BicyclePlanarEnv(params=3090.0)
    # A mapping is a vehicle's fields (tests/test_clients.py), checked as the fields are.
    with pytest.raises(ValueError, match="masss"):
        BicyclePlanarEnv(params={"masss": 1000.0})
    with pytest.raises(TypeError, match="reward_weights"):
        BicyclePlanarEnv(reward_weights=[0.1, 0.3])


def test_params_argument_changes_the_vehicle():
    heavy = VehicleParams(mass=6000.0)
    env = gym.make("BicyclePlanar-v0", params=heavy, road=None)
    assert env.unwrapped.params is heavy
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.0, 1.0], np.float32))
    light = BicyclePlanarEnv(road=None)
    light.reset(seed=0)
    _, _, _, _, info_light = light.step(np.array([0.0, 1.0], np.float32))
    gain_heavy = info["vx"] - 20.0
    gain_light = info_light["vx"] - 20.0
    assert gain_heavy == pytest.approx(gain_light * 3090.0 / 6000.0, rel=1e-9)


# --- the task ---------------------------------------------------------------------

def test_open_loop_vehicle_has_zero_reward_and_never_terminates():
    env = gym.make("BicyclePlanar-v0", road=None)
    _, info = env.reset(seed=0)
    assert info["x"] == 0.0 and info["y"] == 0.0 and info["vx"] == 20.0
    steps = 0
    truncated = False
    while not truncated:
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 1.0], np.float32))
        assert reward == 0.0 and not terminated
        steps += 1
    assert steps == bicycle_env.MAX_EPISODE_STEPS
    assert info["lateral_error"] == 0.0 and info["curvature"] == 0.0


def _drive_until_terminated(env, action, start_speed, max_steps):
    """Hold ``action`` from a straight start at ``start_speed`` [m/s]; the last info
    and whether the episode terminated."""
    env.reset(seed=0, options={"state": {"vx": start_speed}})
    for _ in range(max_steps):
        _, _, terminated, _, info = env.step(np.array(action, np.float32))
        if terminated:
            return True, info
    return False, info


def test_leaving_the_lane_terminates_with_reason():
    env = BicyclePlanarEnv(road="straight")
    terminated, info = _drive_until_terminated(env, [0.3, 0.0], 20.0, 200)
    assert terminated and TERMINATION_REASONS[info["termination_code"]] == "off_lane"
    assert abs(info["lateral_error"]) > env.lane_width / 2


def test_spin_out_terminates_with_reason():
    env = BicyclePlanarEnv(road="straight", tire="nonlinear", lane_width=1000.0)
    terminated, info = _drive_until_terminated(env, [1.0, 1.0], 35.0, 400)
    assert terminated and TERMINATION_REASONS[info["termination_code"]] == "spin_out"


def test_road_end_terminates_with_reason():
    env = BicyclePlanarEnv(road=Road.straight(30.0))
    terminated, info = _drive_until_terminated(env, [0.0, 0.0], 20.0, 40)
    assert terminated and TERMINATION_REASONS[info["termination_code"]] == "road_end"
    assert info["s"] >= 30.0


def test_reward_is_bounded_and_rewards_centred_progress():
    env = BicyclePlanarEnv(road="straight")
    env.reset(seed=0, options={"state": {"vx": 20.0}})
    _, reward, _, _, info = env.step(np.array([0.0, 0.0], np.float32))
    # on the centreline at the target speed: progress 1, centring 1, tiny speed penalty
    assert reward == pytest.approx(1.0, abs=1e-3)
    env.reset(seed=0, options={"state": {"vx": 20.0, "y": 1.2}})
    _, off_centre, _, _, _ = env.step(np.array([0.0, 0.0], np.float32))
    assert off_centre == pytest.approx(math.exp(-(1.2 / 0.5) ** 2), abs=5e-3)
    env.reset(seed=0, options={"state": {"vx": 20.0, "y": 0.05}})
    _, near_centre, _, _, _ = env.step(np.array([0.0, 0.0], np.float32))
    assert near_centre == pytest.approx(math.exp(-(0.05 / 0.5) ** 2), abs=1e-3)
    assert near_centre < reward - 0.008  # five centimetres cost about 1% of a step
    env.reset(seed=0, options={"state": {"vx": 40.0}})
    _, too_fast, _, _, _ = env.step(np.array([0.0, 0.0], np.float32))
    assert too_fast < reward - 0.25
    low = env.reward_weights.min_reward
    rng = np.random.default_rng(0)
    for _ in range(20):
        env.reset(seed=int(rng.integers(1000)))
        for _ in range(100):
            _, r, terminated, _, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            assert low <= r <= 1.0
            if terminated:
                break


def test_reward_cannot_be_farmed_by_wiggling_or_spinning():
    def episode_return(steer, steps=300):
        env = BicyclePlanarEnv(road="straight", tire="nonlinear")
        _, info = env.reset(seed=0, options={"state": {"vx": 20.0}})
        total = 0.0
        for k in range(steps):
            torque = np.clip(0.5 * (20.0 - info["vx"]), -1.0, 1.0)
            _, r, terminated, _, info = env.step(np.array([steer(k), torque], np.float32))
            total += r
            if terminated:
                break
        return total

    straight = episode_return(lambda k: 0.0)
    wiggle = episode_return(lambda k: 0.15 * (-1) ** (k // 5))
    spin = episode_return(lambda k: 1.0)
    assert straight > 0.95 * 300
    assert wiggle < straight - 10
    assert spin < 0.2 * straight


# Road coordinates take one RK4 step per control period: on curvature-continuous
# roads they match the geometry to micrometres; the double lane change's cosine ramps
# start and end with curvature steps, which cost about 2 mm of arc length and 0.2 mm
# of lateral error per crossing (measured 2.0e-3 and 1.8e-4 m).
@pytest.mark.parametrize("road, s_tol, lateral_tol", [
    ("random", 1e-4, 1e-5), ("circle", 1e-4, 1e-5), ("double_lane_change", 5e-3, 5e-4)])
def test_road_coordinates_agree_with_the_geometry_after_driving(road, s_tol, lateral_tol):
    """The integrated Frenet coordinates (s, e, heading error) match a geometric
    projection of the world pose onto a finely sampled centreline after 40 s of
    driving (2 cm samples: the chords are within 0.05 mm of the arcs)."""
    import dataclasses

    env = BicyclePlanarEnv(road=road, target_speed=15.0, lane_width=10.0)
    _, info = env.reset(seed=2)
    params = env.params
    reference = dataclasses.replace(env.road, sample_spacing=0.02)
    worst = 0.0
    for k in range(800):
        steer = (params.wheelbase * info["curvature"] - 0.2 * info["lateral_error"]
                 - 0.8 * info["heading_error"] + 0.03 * math.sin(0.7 * k * env.dt))
        torque = 0.3 * (15.0 - info["vx"])
        _, _, terminated, _, info = env.step(np.array([steer / env.max_steer, torque], np.float32))
        assert not terminated, info
        if k % 50 == 49:
            s, lateral, heading_error = reference.to_frenet(info["x"], info["y"], info["yaw"],
                                                            near_s=info["s"])
            assert info["s"] == pytest.approx(s, abs=s_tol)
            assert info["heading_error"] == pytest.approx(heading_error, abs=1e-5)
            worst = max(worst, abs(info["lateral_error"] - lateral))
    assert worst < lateral_tol


def test_road_heading_agrees_with_the_kernel_beyond_both_ends():
    """Road.heading_at (plots, rendering, from_frenet) and the kernels' centreline_in
    (the env) give the same heading, also before the start and after the end."""
    from bicycle_env.core.road_kernels import centreline_in

    road = Road(np.array([0.0, 50.0, 100.0]), np.array([0.002, 0.01, 0.01]))
    profiles = np.ascontiguousarray(road.profile).reshape((1, 3, road.profile.shape[1]))
    n_knots = profiles.shape[2]
    cursor = 0
    for s in np.linspace(-30.0, 130.0, 161):
        kappa, heading, cursor = centreline_in(profiles, 0, n_knots, s, cursor)
        assert float(road.heading_at(s)) == pytest.approx(heading, abs=1e-12), s
        assert float(road.curvature_at(s)) == pytest.approx(kappa, abs=1e-15), s


def test_strided_and_float32_actions_step_as_contiguous_float64():
    """A view into a larger array (strided), a Fortran-ordered row and a float32 action
    are the same command as a fresh float64 array."""
    rows = np.array([[0.1, 9.0], [0.3, 9.0]])
    fortran = np.asfortranarray(np.array([[0.1, 0.3], [5.0, 5.0]]))
    variants = [np.array([0.1, 0.3]), rows[:, 0], fortran[0], np.array([0.1, 0.3], dtype=np.float32)]
    results = []
    for action in variants:
        env = gym.make("BicyclePlanar-v0")
        env.reset(seed=5)
        results.append(env.step(action)[:2])
    for obs, reward in results[1:3]:
        assert np.array_equal(obs, results[0][0]) and reward == results[0][1]
    obs32, reward32 = results[3]  # float32 0.1 is not float64 0.1: close, not equal
    assert np.allclose(obs32, results[0][0], atol=1e-6)


# --- substeps chosen for the vehicle, sideslip and resistances in info ---------------

def test_default_substeps_are_the_fewest_the_vehicle_integrates_stably_from_four():
    """substeps=None (the default): the report's vehicle keeps 4 (the v0 ids are
    unchanged), the Ford Escort preset, too stiff for 4 at standstill, gets the 6 its
    refusal names; a given count is honoured, or refused with that message; a
    distribution gets what its stiffest draw needs."""
    from bicycle_env.vehicle.dynamics import RK4_REAL_STABILITY_LIMIT, low_speed_lateral_rate
    from bicycle_env.vehicle.distributions import VehicleDistribution
    from bicycle_env.vehicle.presets import preset
    escort = preset("ford_escort")
    assert BicyclePlanarEnv().substeps == 4
    for env_id in ENV_IDS:
        assert gym.make(env_id).unwrapped.substeps == 4
    env = BicyclePlanarEnv(params=escort)
    rate_times_dt = low_speed_lateral_rate(escort) * env.dt
    assert env.substeps == 6
    assert rate_times_dt / 6 <= RK4_REAL_STABILITY_LIMIT < rate_times_dt / 4
    env.reset(seed=0)
    env.step(np.array([1.0, 1.0], np.float32))
    with pytest.raises(ValueError, match=r"substeps=4 is too few .* use substeps >= 6"):
        BicyclePlanarEnv(params=escort, substeps=4)
    assert BicyclePlanarEnv(params=escort, substeps=8).substeps == 8
    soft = VehicleParams(slip_speed_floor=2.0)  # half the report's low-speed rate: 2 substeps suffice
    assert BicyclePlanarEnv(params=soft, substeps=2).substeps == 2  # a given count is honoured
    assert BicyclePlanarEnv(params=soft).substeps == 4  # never fewer than 4 by default
    with pytest.raises(ValueError, match="substeps"):
        BicyclePlanarEnv(substeps=3)
    assert BicyclePlanarEnv(params=VehicleDistribution(("report", "ford_escort"))).substeps == 6
    # a longer period: the tight even count for its step (10 at 0.1 s)
    slow = BicyclePlanarEnv(params=escort, dt=0.1).substeps
    assert slow % 2 == 0 and 2 * rate_times_dt / slow <= RK4_REAL_STABILITY_LIMIT < 2 * rate_times_dt / (slow - 2)
    # the task made with the report's vehicle gives the Escort its own count
    task = BicyclePlanarEnv().task
    assert not task.substeps_given and task.replace(params=escort).substeps == 6
    assert BicyclePlanarEnv(substeps=4).task.substeps_given


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_info_sideslip_is_the_body_sideslip_angle(env_id):
    """info["sideslip"] = atan2(vy, vx) [rad], to an ulp or two, over a spinning
    episode (sideslip beyond pi/2), at rest (0) and in reverse."""
    env = gym.make(env_id, road=None)
    _, info = env.reset(seed=0, options={"state": {"vx": 0.0}})
    assert info["sideslip"] == 0.0
    _, info = env.reset(seed=0, options={"state": {"vx": -3.0, "vy": 0.5}})
    assert info["sideslip"] == pytest.approx(math.atan2(0.5, -3.0), rel=1e-15)
    env.reset(seed=0, options={"state": {"vx": 30.0}})
    angles = []
    for _ in range(200):
        info = env.step(np.array([1.0, 1.0], np.float32))[4]
        expected = math.atan2(info["vy"], info["vx"])
        assert info["sideslip"] == pytest.approx(expected, rel=4e-16, abs=1e-300)
        angles.append(info["sideslip"])
    assert max(np.abs(angles)) > 0.1


def test_info_resistance_forces_and_a_coast_down():
    """drag_force = 0.5 rho C_d A vx |vx| and rolling_resistance_force = c_rr m g (above
    the slip speed floor) in info, 0 for the report's vehicle; coasting with no torque
    slows the env's car as they say: dvx/dt = -(F_drag + F_roll) / m."""
    params = VehicleParams(drag_area=0.8, rolling_resistance=0.012)
    env = BicyclePlanarEnv(params=params, road=None)
    _, info = env.reset(options={"state": {"vx": 25.0}})
    assert info["drag_force"] == pytest.approx(0.5 * 1.225 * 0.8 * 25.0 ** 2, rel=1e-15)
    assert info["rolling_resistance_force"] == pytest.approx(0.012 * params.mass * 9.81, rel=1e-15)
    previous = info
    for _ in range(40):
        info = env.step(np.zeros(2, np.float32))[4]
        mean_force = 0.5 * (info["drag_force"] + previous["drag_force"]) + info["rolling_resistance_force"]
        assert (info["vx"] - previous["vx"]) / env.dt == pytest.approx(-mean_force / params.mass, rel=1e-3)
        previous = info
    plain = BicyclePlanarEnv(road=None)
    _, info = plain.reset(options={"state": {"vx": 25.0}})
    assert info["drag_force"] == 0.0 and info["rolling_resistance_force"] == 0.0



def _measured_longitudinal_acceleration(previous, info, dt):
    """ax = dVx/dt - r Vy over one control period, from the states at its two ends
    (the trapezoid rule for r Vy): what the vehicle did, not what the model held."""
    rate_vy = 0.5 * (info["yaw_rate"] * info["vy"] + previous["yaw_rate"] * previous["vy"])
    return (info["vx"] - previous["vx"]) / dt - rate_vy


def test_info_axle_loads_follow_the_periods_own_acceleration():
    """With cg_height > 0, info["fz_front"] and info["fz_rear"] are the static loads
    less and plus m h ax / L for the step's own body longitudinal acceleration ax,
    summing to m g: the first braking step already loads the front axle, and ax
    matches the acceleration the states show over the period to within what one
    fixed-point step of the load loop leaves (at most mu h / L of the change in ax
    from the period before, vehicle/dynamics.py), where loads one period late would
    miss it by the whole change. With cg_height 0 they are the static loads."""
    params = VehicleParams(cg_height=0.6, mu=0.8)
    contraction = params.mu * params.cg_height / params.wheelbase
    # a torque limit past the front axle's grip (mu Fzf R = 3.5 kN m): braking at the limit
    env = gym.make("BicyclePlanarNonlinear-v0", params=params, road=None, max_torque=8000.0)
    _, info = env.reset(seed=0, options={"state": {"vx": 22.0}})
    assert (info["fz_front"], info["fz_rear"]) == (params.static_load_front, params.static_load_rear)
    dt = env.unwrapped.dt
    rng = np.random.default_rng(1)
    transfer = params.mass * params.cg_height / params.wheelbase
    measured_before = 0.0
    worst_lag_error = 0.0
    for k in range(200):
        previous = info
        action = rng.uniform(-1.0, 1.0, 2).astype(np.float32) if k >= 20 else np.array([0.0, -1.0], np.float32)
        info = env.step(action)[4]
        assert info["fz_front"] + info["fz_rear"] == pytest.approx(params.mass * 9.81, rel=1e-12)
        held = (params.static_load_front - info["fz_front"]) / transfer
        assert (params.static_load_rear - info["fz_rear"]) / transfer == pytest.approx(-held, rel=1e-9, abs=1e-9)
        measured = _measured_longitudinal_acceleration(previous, info, dt)
        assert abs(held - measured) <= 1.5 * contraction * abs(measured - measured_before) + 0.15, k
        worst_lag_error = max(worst_lag_error, abs(measured - measured_before))
        if k == 0:  # the brake onset moves the loads in its own period
            assert info["fz_front"] > 1.1 * params.static_load_front
        if 5 <= k < 20:  # braking straight at the grip limit: ax is the deceleration
            assert measured < -3.0 and info["fz_front"] > 1.1 * params.static_load_front
        measured_before = measured
    assert worst_lag_error > 5.0  # the random inputs swing ax: loads a period late would fail above
    plain = BicyclePlanarEnv(road=None)
    plain.reset(seed=0)
    for _ in range(10):
        info = plain.step(np.array([0.3, -1.0], np.float32))[4]
        assert (info["fz_front"], info["fz_rear"]) == (plain.params.static_load_front, plain.params.static_load_rear)


def test_simulate_takes_the_load_transfer_as_the_env_does():
    """simulate (the scenarios' and notebooks' integrator) and the env hold the same
    axle loads over each period (from the previous period's ax): 200 random steps of
    the nonlinear tire at the grip limit with a CG height give the same states, bit
    for bit."""
    params = VehicleParams(cg_height=0.6, mu=0.8)
    env = BicyclePlanarEnv(params=params, road=None, tire="nonlinear", max_torque=8000.0)
    env.reset(seed=0, options={"state": {"vx": 22.0}})
    actions = np.random.default_rng(2).uniform(-1.0, 1.0, (200, 2))
    states = [[22.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
    for action in actions:
        info = env.step(action)[4]
        states.append([info[k] for k in STATE_KEYS])
    inputs = np.zeros((200, 4))
    inputs[:, 0] = actions[:, 0] * env.max_steer
    inputs[:, 1] = actions[:, 1] * env.max_torque
    assert np.array_equal(bicycle_env.simulate(states[0], inputs, env.dt, params, tire="nonlinear"), states)


# --- observation structure --------------------------------------------------------

@pytest.mark.parametrize("kwargs", [{}, {"target_speed": "road", "road": "circle"}, {"context_obs": True},
                                    {"preview_distances": (0.0, 40.0, 80.0), "target_speed": "road",
                                     "road": "circle", "context_obs": True}])
def test_observation_structure_names_every_entry_in_order(kwargs):
    """The structure's sizes add up to the observation, in the docstring's order, the same
    for the single and the vector env; and each named fixed entry is its quantity over
    the docstring's scale after a step (the index from the layout OB)."""
    from bicycle_env.core.layouts import OB, OBSERVATION_NAMES
    env = gym.make("BicyclePlanarNonlinear-v0", **kwargs)
    structure = env.unwrapped.observation_structure
    assert OBSERVATION_NAMES == ("vx", "vy", "yaw_rate", "lateral_error", "heading_error", "speed_error",
                                 "previous_steer", "previous_torque")  # the docstring table's rows 0-7
    assert list(structure) == [*OBSERVATION_NAMES, "curvature_preview", "target_speed_preview", "context"]
    assert sum(structure.values()) == env.observation_space.shape[0]
    n_preview = len(kwargs.get("preview_distances", env.unwrapped.task.preview_distances))
    assert structure["curvature_preview"] == n_preview
    assert structure["target_speed_preview"] == (n_preview if kwargs.get("target_speed") == "road" else 0)
    assert structure["context"] == (11 if kwargs.get("context_obs") else 0)
    vector = gym.make_vec("BicyclePlanarNonlinear-v0", 2, vectorization_mode="vector_entry_point", **kwargs)
    assert vector.unwrapped.observation_structure == structure
    vector.close()
    env.reset(seed=3)
    obs, _, _, _, info = env.step(np.array([0.3, 0.4], dtype=np.float32))
    expected = {"vx": info["vx"] / 40.0, "vy": info["vy"] / 5.0, "yaw_rate": info["yaw_rate"] / 1.0,
                "heading_error": info["heading_error"] / 0.5,
                "speed_error": (info["vx"] - info["target_speed"]) / 10.0,
                "previous_steer": 0.3, "previous_torque": 0.4}
    for name, value in expected.items():
        assert obs[getattr(OB, name)] == pytest.approx(np.clip(value, -1, 1), abs=1e-6), name
    env.close()
