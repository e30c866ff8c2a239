"""The kernels' features code (core.layouts.FEATURE_*): each task's kernels compile
its own optional stages only, and a kernel of more features than its task's drives
it bit for bit (a vehicle that reset options give with a CG height moves the env to
the kernels with load transfer)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env import PRESETS, Actuators, BicyclePlanarEnv, FrictionProfile, ObservationNoise, VehicleDistribution
from bicycle_env.core.layouts import (
    FEATURE_ACTUATORS,
    FEATURE_CONTEXT,
    FEATURE_FRICTION_PROFILE,
    FEATURE_LOAD_TRANSFER,
    FEATURE_OBSERVATION_NOISE,
    FEATURE_VEHICLE_DRAWS,
    T,
)
from bicycle_env.envs.spec import LaneKeepingSpec, vehicle_features

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("kwargs, features", [
    ({}, 0),
    ({"actuators": Actuators(steer_lag=0.1)}, FEATURE_ACTUATORS),
    ({"actuators": Actuators(delay_steps=(0, 2))}, FEATURE_ACTUATORS),
    ({"tire": "nonlinear", "friction_profile": FrictionProfile(patches=[(50.0, 100.0, 0.5)])},
     FEATURE_FRICTION_PROFILE),
    ({"observation_noise": ObservationNoise(vx=0.1)}, FEATURE_OBSERVATION_NOISE),
    ({"observation_noise": ObservationNoise(vx=(0.0, 0.1))}, FEATURE_OBSERVATION_NOISE),
    ({"context_obs": True}, FEATURE_CONTEXT),
    ({"params": PRESETS["bmw_320i"]}, FEATURE_LOAD_TRANSFER),
    ({"params": PRESETS["report"]}, 0),
    ({"params": VehicleDistribution(vehicles=("report", "bmw_320i"))},
     FEATURE_VEHICLE_DRAWS | FEATURE_LOAD_TRANSFER),
    # No vehicle of it has a CG height, and no range or scale gives one: no load transfer.
    ({"params": VehicleDistribution(vehicles=("report",), ranges={"mass": (1200.0, 1600.0)},
                                    scales={"cg_height": (0.5, 2.0)})},
     FEATURE_VEHICLE_DRAWS),
    ({"params": VehicleDistribution(vehicles=("report",), ranges={"cg_height": (0.0, 0.5)})},
     FEATURE_VEHICLE_DRAWS | FEATURE_LOAD_TRANSFER),
    ({"actuators": Actuators(steer_lag=0.1), "context_obs": True, "params": PRESETS["ford_escort"]},
     FEATURE_ACTUATORS | FEATURE_CONTEXT | FEATURE_LOAD_TRANSFER),
])
def test_a_tasks_features_are_its_optional_stages(kwargs, features):
    assert LaneKeepingSpec(**kwargs).kernel_features == features


@pytest.mark.parametrize("actuators", [Actuators(), Actuators(steer_lag=0.05), Actuators(steer_rate_limit=1.0)])
@pytest.mark.parametrize("noise", [ObservationNoise(), ObservationNoise(yaw_rate=(0.0, 0.01))])
@pytest.mark.parametrize("context_obs", [False, True])
@pytest.mark.parametrize("friction", [None, FrictionProfile(patches=[(10.0, 20.0, 0.7)])])
def test_the_features_agree_with_the_task_arrays_flags(actuators, noise, context_obs, friction):
    # The stages read their flags in the task array: the features code must have each
    # bit whose flag is on (else a stage would be skipped), and no other.
    task = LaneKeepingSpec(tire="nonlinear", actuators=actuators, observation_noise=noise, context_obs=context_obs,
                           friction_profile=friction)
    array = task.task_array(None)
    flags = {FEATURE_ACTUATORS: array[T.actuated] != 0.0, FEATURE_OBSERVATION_NOISE: array[T.noisy] != 0.0,
             FEATURE_CONTEXT: array[T.n_context] > 0, FEATURE_FRICTION_PROFILE: array[T.friction_start] != 0.0}
    assert {bit: bool(task.kernel_features & bit) for bit in flags} == flags


def test_a_vehicle_needs_load_transfer_for_a_cg_height_only():
    assert vehicle_features(PRESETS["vw_vanagon"]) == FEATURE_LOAD_TRANSFER
    assert vehicle_features(PRESETS["report"]) == 0
    assert vehicle_features(PRESETS["report"].replace(cg_height=1e-3)) == FEATURE_LOAD_TRANSFER


def _drive(env, steps, seed, options=None):
    # The observations, rewards and info values of ``steps`` steps of a fixed action
    # sequence after reset(seed, options).
    obs, info = env.reset(seed=seed, options=options)
    actions = np.random.default_rng(seed).uniform(-0.6, 0.6, (steps, env.action_space.shape[0]))
    trace = [(obs, 0.0, info)]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action.astype(np.float32))
        trace.append((obs, reward, info))
        if terminated or truncated:
            break
    return trace


def _same(one, other):
    assert len(one) == len(other)
    for (obs_a, reward_a, info_a), (obs_b, reward_b, info_b) in zip(one, other):
        assert np.array_equal(obs_a, obs_b)
        assert reward_a == reward_b
        assert info_a.keys() == info_b.keys()
        for key in info_a:
            assert np.array_equal(info_a[key], info_b[key], equal_nan=True), key


def test_a_given_vehicle_with_a_cg_height_transfers_load_in_a_default_env():
    # The nonlinear tire's forces follow the axle loads (the linear tire's do not).
    bmw = PRESETS["bmw_320i"]
    default = BicyclePlanarEnv(tire="nonlinear")
    given = _drive(default, 60, seed=3, options={"params": bmw})
    _same(given, _drive(BicyclePlanarEnv(tire="nonlinear", params=bmw), 60, seed=3))
    # Without load transfer the axle loads stay static: the check above can fail.
    static = _drive(BicyclePlanarEnv(tire="nonlinear", params=bmw.replace(cg_height=0.0)), 60, seed=3)
    assert not np.array_equal(given[-1][0], static[-1][0])
    # The task's own vehicle again, now on the kernels with load transfer: its bits.
    _same(_drive(default, 60, seed=5), _drive(BicyclePlanarEnv(tire="nonlinear"), 60, seed=5))


def test_the_vector_env_takes_load_transfer_for_a_given_vehicle():
    bmw = PRESETS["bmw_320i"]
    envs = gym.make_vec("BicyclePlanarNonlinear-v0", 3, vectorization_mode="vector_entry_point")
    reference = gym.make_vec("BicyclePlanarNonlinear-v0", 3, vectorization_mode="vector_entry_point", params=bmw)
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (40, 3, 2)).astype(np.float32)
    obs, _ = envs.reset(seed=7, options={"params": bmw})
    expected, _ = reference.reset(seed=7)
    assert np.array_equal(obs, expected)
    for step, action in enumerate(actions):
        obs, _, terminated, truncated, _ = envs.step(action)
        expected = reference.step(action)[0]
        assert np.array_equal(obs, expected)
        if np.any(terminated | truncated):  # a given vehicle lasts one episode: then the task's again
            break
    assert step >= 10
    # Without load transfer the same car drives otherwise: the check above can fail.
    static = gym.make_vec("BicyclePlanarNonlinear-v0", 3, vectorization_mode="vector_entry_point",
                          params=bmw.replace(cg_height=0.0))
    static.reset(seed=7)
    for action in actions[:step + 1]:
        static_obs = static.step(action)[0]
    assert not np.array_equal(static_obs, obs)
    envs.close()
    reference.close()
    static.close()


def test_a_distribution_without_cg_heights_takes_load_transfer_for_a_given_vehicle():
    # Its kernels have no load transfer (no draw has a CG height): a given car with one
    # moves both envs to kernels that have it. Without them the car would drive as the
    # same car without its CG height.
    bmw = PRESETS["bmw_320i"]
    no_cg_heights = VehicleDistribution(vehicles=("report",), ranges={"mass": (1200.0, 1600.0)})
    env = BicyclePlanarEnv(tire="nonlinear", params=no_cg_heights)
    given = _drive(env, 60, seed=3, options={"params": bmw})
    static = _drive(env, 60, seed=3, options={"params": bmw.replace(cg_height=0.0)})
    assert not np.array_equal(given[-1][0], static[-1][0])
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (40, 3, 2)).astype(np.float32)
    finals = []
    for car in (bmw, bmw.replace(cg_height=0.0)):
        envs = gym.make_vec("BicyclePlanarNonlinear-v0", 3, vectorization_mode="vector_entry_point",
                            params=no_cg_heights)
        envs.reset(seed=7, options={"params": car})
        for action in actions[:30]:
            obs = envs.step(action)[0]
        finals.append(obs)
        envs.close()
    assert not np.array_equal(*finals)


#: From an empty numba cache: the kernels of a default env compile none of the
#: optional stages; an env with actuators and noise compiles those two, no others; a
#: vector env on a distribution of vehicles without a CG height the draws, and no
#: load transfer.
COLD_STAGES_SCRIPT = """
import gymnasium as gym
import numpy as np
import bicycle_env
from bicycle_env.core import lane_keeping as lk
from bicycle_env.vehicle.distributions import draw_vehicle
stages = {"actuators": lk._actuate_block, "friction": lk._road_grip_block, "noise": lk._observe_with_noise,
          "context": lk._observe_context, "load transfer": lk._axle_loads_block, "vehicle draws": draw_vehicle}
def compiled():
    return sorted(name for name, kernel in stages.items() if kernel.signatures)
def drive(env):
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(2, dtype=np.float32))
drive(gym.make("BicyclePlanar-v0"))
print(compiled())
drive(bicycle_env.BicyclePlanarEnv(actuators=bicycle_env.Actuators(steer_lag=0.1),
                                   observation_noise=bicycle_env.ObservationNoise(vx=0.1)))
print(compiled())
envs = gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="vector_entry_point",
                    params=bicycle_env.VehicleDistribution(vehicles=("report",), ranges={"mass": (1200.0, 1600.0)}))
envs.reset(seed=0)
envs.step(np.zeros((2, 2), dtype=np.float32))
print(compiled())
"""


def test_each_env_compiles_only_its_tasks_optional_stages(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", COLD_STAGES_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["[]", "['actuators', 'noise']", "['actuators', 'noise', 'vehicle draws']"]
