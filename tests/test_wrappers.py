"""The envs' wrappers (bicycle_env.envs.wrappers): physical-unit actions against the
normalised ones, their refusals, and the speed hold against its stated tolerances."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from bicycle_env import BicyclePlanarEnv, HoldSpeed, PhysicalActions, VehicleParams

IDS = ("BicyclePlanar-v0", "BicyclePlanarNonlinear-v0")
#: Vx of the speed-hold tests [m/s] (the report's runs).
SET_SPEED = 20.0
#: The speed hold's stated tolerances [m/s]: throughout a turn-in or step steer of
#: ay 3.6 m/s^2 at 20 m/s, and once settled (HoldSpeed's docstring).
HOLD_TOLERANCE = 0.01
SETTLED_TOLERANCE = 1e-4


def _physical_and_normalised_runs(env_id, steps, **kwargs):
    rng = np.random.default_rng(7)
    normalised = rng.uniform(-1.0, 1.0, (steps, 4 if kwargs.get("full_inputs") else 2))
    plain = gym.make(env_id, **kwargs)
    physical = PhysicalActions(gym.make(env_id, **kwargs))
    limits = physical.limits
    runs = []
    for env, actions in ((plain, normalised), (physical, normalised * limits)):
        env.reset(seed=3)
        rows = []
        for action in actions:
            obs, reward, terminated, truncated, info = env.step(action)
            rows.append(np.concatenate([obs, [reward], [info[k] for k in ("vx", "vy", "yaw_rate", "x", "y",
                                                                           "steer", "torque_front")]]))
            if terminated or truncated:
                break
        runs.append(np.array(rows))
    return runs


@pytest.mark.parametrize("kwargs", [{}, {"full_inputs": True}, {"road": None}], ids=str)
@pytest.mark.parametrize("env_id", IDS)
def test_physical_actions_give_the_normalised_actions_trajectory(env_id, kwargs):
    """Steer [rad] and torque [N m] divided by the env's limits drive the env as the
    normalised action does: the same trajectory to the ulp of the division (1e-12
    relative here), and the applied inputs are the physical values given."""
    plain, physical = _physical_and_normalised_runs(env_id, 120, **kwargs)
    assert plain.shape == physical.shape and len(plain) > 20
    assert np.allclose(physical, plain, rtol=1e-12, atol=1e-12)
    env = PhysicalActions(gym.make(env_id, **kwargs))
    env.reset(seed=0)
    steer, torque = 0.123, -812.5
    action = [steer, torque] + ([40.0, -0.05] if kwargs.get("full_inputs") else [])
    info = env.step(np.array(action))[4]
    assert info["steer"] == pytest.approx(steer, rel=1e-15) and info["torque_front"] == pytest.approx(torque, rel=1e-15)
    assert env.action_space.high.tolist() == env.limits.tolist()


def test_physical_actions_refuse_values_beyond_the_limits_naming_them():
    env = PhysicalActions(BicyclePlanarEnv(max_steer=0.2, max_torque=1000.0))
    env.reset(seed=0)
    env.step(np.array([0.2, 1000.0]))  # a limit itself passes
    env.step(np.array([0.1 * 2, -1000.0]))
    for action, match in [([0.25, 0.0], r"steer = 0\.25 rad is beyond the env's max_steer = 0\.2 rad"),
                          ([0.0, -1500.0], r"torque_front = -1500 N m is beyond the env's max_torque = 1000"),
                          ([math.nan, 0.0], "steer must be finite"),
                          ([0.1], r"action must be 2 values \('steer', 'torque_front'\)")]:
        with pytest.raises(ValueError, match=match):
            env.step(np.array(action))
    with pytest.raises(ValueError, match="needs a BicyclePlanar env"):
        PhysicalActions(gym.make("Pendulum-v1"))


def _hold(env_id, steer_of_time, seconds, params=None, **kwargs):
    """Run HoldSpeed(env, SET_SPEED) from SET_SPEED straight ahead (road=None) under the
    steer [rad] steer_of_time(t); the Vx samples and the last info."""
    env = PhysicalActions(HoldSpeed(gym.make(env_id, road=None, params=params, **kwargs), SET_SPEED))
    env.reset(options={"state": {"vx": SET_SPEED}})
    dt = env.unwrapped.dt
    speeds, ay = [], []
    for k in range(int(round(seconds / dt))):
        info = env.step(np.array([steer_of_time(k * dt)]))[4]
        speeds.append(info["vx"])
        ay.append(info["ay"])
    return np.array(speeds), np.array(ay), info


@pytest.mark.parametrize("env_id", IDS)
def test_hold_speed_holds_the_set_speed_on_a_steady_circle(env_id):
    """A constant 0.06 rad steer at 20 m/s (ay about 3.6 m/s^2, where the front tire
    takes about 300 N of drag off the car): Vx stays within HOLD_TOLERANCE of the set
    speed throughout (4.1e-3 m/s measured), and within SETTLED_TOLERANCE once the
    turn-in has settled, after 8 s (1.8e-5 m/s measured); the same steer without the
    wrapper and no torque loses more than 1 m/s in 10 s. With drag and rolling
    resistance on, the feed-forward holds it as closely."""
    speeds, ay, _ = _hold(env_id, lambda t: 0.06, 12.0)
    assert np.max(np.abs(speeds - SET_SPEED)) < HOLD_TOLERANCE
    assert np.max(np.abs(speeds[160:] - SET_SPEED)) < SETTLED_TOLERANCE
    assert np.mean(ay[160:]) > 3.4
    resisting = VehicleParams(drag_area=0.9, rolling_resistance=0.015)
    speeds, _, info = _hold(env_id, lambda t: 0.06, 12.0, params=resisting)
    assert info["drag_force"] > 200.0 and info["rolling_resistance_force"] > 400.0
    assert np.max(np.abs(speeds - SET_SPEED)) < HOLD_TOLERANCE
    assert np.max(np.abs(speeds[160:] - SET_SPEED)) < SETTLED_TOLERANCE
    free = BicyclePlanarEnv(road=None, tire="nonlinear" if "Nonlinear" in env_id else "linear")
    free.reset(options={"state": {"vx": SET_SPEED}})
    for _ in range(200):
        info = free.step(np.array([0.2, 0.0]))[4]
    assert info["vx"] < SET_SPEED - 1.0


@pytest.mark.parametrize("env_id", IDS)
def test_hold_speed_holds_the_set_speed_through_a_step_steer(env_id):
    """ISO 7401's step steer (0.06 rad at 1 s, ay 3.6 m/s^2, as handling tests drive
    it: speed held): Vx stays within HOLD_TOLERANCE of the set speed through the step
    (4.1e-3 m/s measured) and within SETTLED_TOLERANCE from 8 s on (3.9e-5 m/s)."""
    speeds, ay, _ = _hold(env_id, lambda t: 0.06 if t >= 1.0 else 0.0, 12.0)
    assert np.max(np.abs(speeds - SET_SPEED)) < HOLD_TOLERANCE
    assert np.max(np.abs(speeds[160:] - SET_SPEED)) < SETTLED_TOLERANCE
    assert ay[-1] > 3.4


def test_hold_speed_action_and_refusals():
    """The action is the normalised steer (and rear steer with full_inputs); the
    torque is the controller's, in info; bad arguments and a bad action are refused."""
    env = HoldSpeed(BicyclePlanarEnv(road=None, full_inputs=True), 15.0)
    assert env.action_space.shape == (2,)
    env.reset(options={"state": {"vx": 10.0}})
    info = env.step(np.array([0.0, 0.5], np.float32))[4]
    assert info["steer_rear"] == pytest.approx(0.5 * env.unwrapped.max_steer_rear)
    assert info["torque_front"] == info["speed_hold_torque"] > 0.0 and info["torque_rear"] == 0.0
    with pytest.raises(ValueError, match="action must have shape"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match="speed must be a finite number"):
        HoldSpeed(BicyclePlanarEnv(), math.inf)
    with pytest.raises(RuntimeError, match="reset"):
        HoldSpeed(BicyclePlanarEnv(), 10.0).step(np.zeros(1))
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([math.nan, 0.0]))
