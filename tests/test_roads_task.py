"""The roads task (BicycleRoads-v0) and the curvature preview's scalings."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env import Road
from bicycle_env.core.layouts import N_OBS_FIXED
from bicycle_env.envs.roads_task import (
    ROADS_MAX_EPISODE_STEPS,
    ROADS_PREVIEW_DISTANCES,
    ROADS_SPEED_LIMITS,
    braking_preview_distance,
)
from bicycle_env.envs.spec import CURVATURE_SCALINGS
from bicycle_env.roads import sets

pytest.importorskip("scipy")  # the circuits are fitted with scipy

from test_vector_env import MODES, assert_same_run, make_pair  # noqa: E402


def preview_entries(env_kwargs: dict, n_preview: int) -> np.ndarray:
    env = gym.make("BicyclePlanar-v0", **env_kwargs)
    obs, _ = env.reset(seed=0)
    env.close()
    return obs[N_OBS_FIXED:N_OBS_FIXED + n_preview]


@pytest.mark.parametrize("radius", [400.0, 150.0, 50.0, 20.0, 5.0, 3.0])
@pytest.mark.parametrize("given_road", [False, True])
def test_curvature_entries_against_the_closed_forms(radius, given_road):
    """On a circle every preview point has curvature 1/R: linear clip(kappa / 0.02),
    signed_sqrt sign(kappa) sqrt(min(|kappa| / 0.25, 1)), both for a named road (the
    block's vectorised preview) and a given Road (the lane table's, point by point)."""
    kappa = 1.0 / radius
    road = Road.circle(radius, 2.0 * math.pi * radius * 3) if given_road else "circle"
    distances = (0.0, 1.0, 2.0)
    for scaling, expected in (("linear", min(kappa / 0.02, 1.0)),
                              ("signed_sqrt", math.sqrt(min(kappa / 0.25, 1.0)))):
        kwargs = {"road": road, "preview_distances": distances, "curvature_scaling": scaling,
                  "target_speed": min(20.0, math.sqrt(2.0 * radius))}
        if not given_road:
            kwargs["circle_radius"] = radius
        entries = preview_entries(kwargs, len(distances))
        np.testing.assert_allclose(entries, expected, rtol=2e-6, atol=1e-7)


def test_signed_sqrt_keeps_the_sign_and_the_order_of_bends():
    """A right-hand circle reads negative; tighter bends read larger, up to 0.25 1/m."""
    values = []
    for radius in (100.0, 30.0, 10.0, 6.0, 4.5):
        road = Road.circle(radius, 2.0 * math.pi * radius * 3, left=False)
        values.append(preview_entries({"road": road, "preview_distances": (0.0,),
                                       "curvature_scaling": "signed_sqrt", "target_speed": 3.0}, 1)[0])
    assert all(v < 0 for v in values)
    assert all(a > b for a, b in zip(values, values[1:]))  # more negative as the bend tightens


def test_default_scaling_is_the_v0_one():
    assert CURVATURE_SCALINGS["linear"] == 0.02
    env = gym.make("BicyclePlanar-v0")
    assert env.unwrapped.task.curvature_scaling == "linear"


@pytest.mark.parametrize("bad", ["sqrt", "", None, 0.25, "LINEAR"])
def test_unknown_curvature_scaling_refused(bad):
    with pytest.raises(ValueError, match="curvature_scaling must be one of"):
        gym.make("BicyclePlanar-v0", curvature_scaling=bad)


def test_preview_reaches_the_braking_distance():
    """The rule: brake from the top speed to the design bend's speed at the braking limit."""
    limits = ROADS_SPEED_LIMITS
    bend_speed = math.sqrt(limits.max_lateral_acceleration / 0.2)
    expected = (limits.max_speed**2 - bend_speed**2) / (2 * limits.max_deceleration)
    assert braking_preview_distance() == pytest.approx(expected)
    assert 95.0 < braking_preview_distance() < 97.0
    assert max(ROADS_PREVIEW_DISTANCES) >= braking_preview_distance()


def test_episode_limit_covers_a_lap_of_every_training_circuit():
    from bicycle_env.roads.speed_profile import speed_profile

    dt = 0.05
    for road in sets.circuits(sets.TRAINING_CIRCUITS):
        profile = speed_profile(road, ROADS_SPEED_LIMITS)
        v = profile.speed
        lap_time = float(np.sum(2.0 * np.diff(profile.s) / (v[1:] + v[:-1])))
        assert lap_time / dt < ROADS_MAX_EPISODE_STEPS, road.name


def test_training_and_held_out_circuits_are_apart_and_shipped():
    assert not set(sets.TRAINING_CIRCUITS) & set(sets.HELD_OUT_CIRCUITS)
    shipped = {p.stem for p in (sets.DATA / "tracks").glob("*.csv")}
    assert set(sets.TRAINING_CIRCUITS) | set(sets.HELD_OUT_CIRCUITS) == shipped
    held_out = {road.name for road in sets.held_out_circuits()}
    assert not held_out & {road.name for road in sets.training_roads()}


def test_the_registered_task_holds_its_settings():
    env = gym.make("BicycleRoads-v0")
    task = env.unwrapped.task
    assert env.spec.max_episode_steps == ROADS_MAX_EPISODE_STEPS
    assert task.road == sets.training_roads()
    assert task.road_speed and task.random_start
    assert task.preview_distances == ROADS_PREVIEW_DISTANCES
    assert task.curvature_scaling == "signed_sqrt"
    n = len(ROADS_PREVIEW_DISTANCES)
    assert env.observation_space.shape == (N_OBS_FIXED + 2 * n,)
    # an argument overrides the task's
    assert gym.make("BicycleRoads-v0", curvature_scaling="linear").unwrapped.task.curvature_scaling == "linear"
    env.close()


def test_the_road_set_is_drawn_uniformly():
    """Each of the task's roads is drawn with frequency 1/n: over 40 n seeded resets,
    every road's count lies within 4.5 binomial standard deviations of 40."""
    roads = sets.training_roads()
    n = len(roads)
    env = gym.make("BicycleRoads-v0")
    position = {id(road): k for k, road in enumerate(roads)}
    counts = np.zeros(n, dtype=int)
    for seed in range(40 * n):
        env.reset(seed=seed)
        counts[position[id(env.unwrapped.road)]] += 1
    env.close()
    p = 1.0 / n
    sd = math.sqrt(40 * n * p * (1 - p))
    assert np.all(np.abs(counts - 40) <= 4.5 * sd), counts


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_native_env_equals_sync_of_single_envs_step_for_step(mode):
    """The task's every option on (road set, road speed and its preview, random starts,
    signed-sqrt curvature): native = SyncVectorEnv of gym.make envs, everything returned."""
    sync, native = make_pair("BicycleRoads-v0", 4, mode)
    terminations, _ = assert_same_run(sync, native, steps=250, seed=21, scale=1.0, action_seed=2)
    assert terminations >= 4, "the run should see autoresets"
    sync.close()
    native.close()


def test_env_checker_is_clean():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make("BicycleRoads-v0").unwrapped, skip_render_check=True)
