"""Vehicle contexts (issue 13) on real roads (issue 14) together: the two features
share the record, the start state, the episode stream and the observation."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from bicycle_env import BicyclePlanarEnv, Road, VehicleParams
from bicycle_env.core.layouts import CONTEXT_NAMES, CONTEXT_RANGES, N_CONTEXT, N_OBS_FIXED

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_contexts import EVERYTHING  # noqa: E402
from test_vector_env import assert_same_run, make_pair  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "bicycle_env" / "data"


@pytest.fixture(scope="module")
def roads():
    return [Road.from_track_csv(DATA / "tracks" / "Norisring.csv"),
            Road.from_opendrive(DATA / "opendrive" / "curves.xodr", 1, -1)]


@pytest.mark.parametrize("mode", (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP), ids=lambda m: m.name)
def test_native_equals_sync_with_contexts_on_a_road_set_at_road_speed(mode, roads):
    kwargs = dict(EVERYTHING, road=roads, random_start=True, target_speed="road", max_episode_steps=40)
    sync, native = make_pair("BicyclePlanarNonlinear-v0", 4, mode, **kwargs)
    terminations, truncations = assert_same_run(sync, native, steps=150, seed=11, scale=0.5)
    assert terminations + truncations >= 8, "the run should draw many roads, starts and vehicles"
    assert native.unwrapped.vehicles == tuple(env.unwrapped.params for env in sync.envs)


def test_context_follows_the_road_speed_preview(roads):
    road = roads[1]
    plain = BicyclePlanarEnv(road=road, target_speed="road")
    informed = BicyclePlanarEnv(road=road, target_speed="road", context_obs=True)
    n_preview = len(plain.task.preview_distances)
    assert plain.observation_space.shape == (N_OBS_FIXED + 2 * n_preview,)
    assert informed.observation_space.shape == (N_OBS_FIXED + 2 * n_preview + N_CONTEXT,)
    obs, _ = informed.reset(seed=2)
    plain_obs, _ = plain.reset(seed=2)
    for _ in range(5):
        assert np.array_equal(obs[:-N_CONTEXT], plain_obs)
        obs = informed.step(np.array([0.0, 0.3], np.float32))[0]
        plain_obs = plain.step(np.array([0.0, 0.3], np.float32))[0]
    p = VehicleParams()
    for k, name in enumerate(CONTEXT_NAMES):
        low, high = CONTEXT_RANGES[name]
        assert obs[-N_CONTEXT + k] == np.float32(2 * (getattr(p, name) - low) / (high - low) - 1), name


def test_noisy_observation_keeps_the_local_edges_and_the_road_speed(roads):
    # Noise this small leaves every entry as the noiseless env has it, so the noisy
    # pass must scale by the same local lane edges and road target speed.
    from bicycle_env.vehicle.actuators import ObservationNoise

    road = roads[0]  # a circuit: its hairpins bring the road's speed below the cap
    tiny = ObservationNoise(vx=1e-9, vy=1e-9, yaw_rate=1e-9, lateral_error=1e-9, heading_error=1e-9)
    noisy = BicyclePlanarEnv(road=road, target_speed="road", random_start=True, observation_noise=tiny)
    plain = BicyclePlanarEnv(road=road, target_speed="road", random_start=True)
    cap = plain.task.speed_limits.max_speed
    slow = 0
    for seed in range(4):
        obs, _ = noisy.reset(seed=seed)
        plain_obs, info = plain.reset(seed=seed)
        for _ in range(40):
            np.testing.assert_allclose(obs, plain_obs, atol=1e-6)
            slow += info["target_speed"] < 0.9 * cap
            obs = noisy.step(np.array([0.0, 0.1], np.float32))[0]
            plain_obs, _, terminated, _, info = plain.step(np.array([0.0, 0.1], np.float32))
            if terminated:
                break
    assert slow > 0, "some steps should have a road speed below the cap"
