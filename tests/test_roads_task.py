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
from bicycle_env.envs.spec import CURVATURE_SCALINGS, LATERAL_ERROR_SCALINGS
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


@pytest.mark.parametrize("given_road", [False, True])
def test_lateral_error_entry_against_the_closed_forms(given_road):
    """edge: clip(e / edge); asinh: asinh(e / 0.05) / asinh(edge / 0.05), on a
    generated road (the half lane, 1.8 m) and a given Road (its own boundaries), on
    both sides of the centreline."""
    e0 = LATERAL_ERROR_SCALINGS["asinh"]
    road = Road.circle(150.0, 3000.0) if given_road else "random"
    seen = []
    for scaling, formula in (("edge", lambda e, edge: max(-1.0, min(1.0, e / edge))),
                             ("asinh", lambda e, edge: math.asinh(e / e0) / math.asinh(edge / e0))):
        env = gym.make("BicyclePlanar-v0", road=road, lateral_error_scaling=scaling)
        for seed in range(6):
            obs, info = env.reset(seed=seed)
            for _ in range(5):
                obs, _, terminated, _, info = env.step(np.array([0.02, 0.0], dtype=np.float32))
                if terminated:
                    break
                edge = env.unwrapped.road.left_width_at(info["s"]) if info["lateral_error"] >= 0 \
                    else env.unwrapped.road.right_width_at(info["s"])
                assert obs[3] == pytest.approx(formula(info["lateral_error"], edge), rel=1e-6, abs=1e-7)
                seen.append((scaling, np.sign(info["lateral_error"])))
        env.close()
    assert {("edge", -1.0), ("edge", 1.0), ("asinh", -1.0), ("asinh", 1.0)} <= set(seen)


def test_asinh_lateral_error_reads_a_centimetre_as_the_docs_say_and_one_at_the_edge():
    # A straight road keeps the car where its start puts it: a lateral offset of 1 cm,
    # and one at the lane's edge, read through the env.
    e0 = LATERAL_ERROR_SCALINGS["asinh"]
    assert math.asinh(0.01 / e0) / math.asinh(6.0 / e0) == pytest.approx(0.036, abs=5e-4)  # the docstrings
    assert math.asinh(0.01 / e0) / math.asinh(1.8 / e0) == pytest.approx(0.046, abs=5e-4)
    env = gym.make("BicyclePlanar-v0", road="straight", lateral_error_scaling="asinh")
    for offset, expected in ((0.01, 0.0465), (-0.01, -0.0465), (1.8, 1.0), (-1.8, -1.0)):
        obs, info = env.reset(seed=0, options={"state": {"vx": 20.0, "y": offset}})
        assert info["lateral_error"] == pytest.approx(offset, abs=1e-12)
        assert obs[3] == pytest.approx(expected, abs=5e-4)
    env.close()


def test_noisy_lateral_error_entry_uses_the_asinh_scaling():
    """With sensor noise the entry is computed from the noisy reading, through asinh:
    the reading is what the edge scaling shows (its entry times the edge, the same
    noise draws for the same seed), and the asinh entry is the formula at it."""
    noise = {"lateral_error": 0.02}
    e0, edge = LATERAL_ERROR_SCALINGS["asinh"], 1.8
    envs = {scaling: gym.make("BicyclePlanar-v0", lateral_error_scaling=scaling, observation_noise=noise)
            for scaling in ("edge", "asinh")}
    firsts = {scaling: env.reset(seed=4) for scaling, env in envs.items()}
    pairs = [(firsts["edge"][0][3], firsts["asinh"][0][3], firsts["edge"][1]["lateral_error"])]
    for _ in range(20):
        steps = {scaling: env.step(np.zeros(2, dtype=np.float32)) for scaling, env in envs.items()}
        if steps["edge"][2]:
            break
        pairs.append((steps["edge"][0][3], steps["asinh"][0][3], steps["edge"][4]["lateral_error"]))
    for edge_entry, asinh_entry, true_error in pairs:
        reading = float(edge_entry) * edge
        assert asinh_entry == pytest.approx(math.asinh(reading / e0) / math.asinh(edge / e0), abs=2e-6)
        assert abs(reading - true_error) > 1e-5  # the noise shows
    assert len(pairs) > 10


def test_default_lateral_error_scaling_is_the_v0_one():
    env = gym.make("BicyclePlanar-v0")
    assert env.unwrapped.task.lateral_error_scaling == "edge"
    assert LATERAL_ERROR_SCALINGS["edge"] == 0.0  # the kernels' switch: 0 reads e / edge


@pytest.mark.parametrize("bad", ["tanh", "", None, 0.05, "ASINH"])
def test_unknown_lateral_error_scaling_refused(bad):
    with pytest.raises(ValueError, match="lateral_error_scaling must be one of"):
        gym.make("BicyclePlanar-v0", lateral_error_scaling=bad)


@pytest.mark.parametrize("mode", MODES)
def test_native_env_equals_sync_with_the_fine_lateral_options(mode):
    options = {"lateral_error_scaling": "asinh", "reward_weights": {"fine_centring": 0.4, "fine_lateral_scale": 0.07}}
    sync, native = make_pair("BicycleRoads-v0", 4, mode, **options)
    terminations, _ = assert_same_run(sync, native, steps=150, seed=5, scale=1.0, action_seed=3)
    assert terminations > 0
    # the options change the run: against the task's own settings, same seed and actions
    plain, with_options = (gym.make_vec("BicycleRoads-v0", 4, vectorization_mode="vector_entry_point", **kwargs)
                           for kwargs in ({}, options))
    (obs_plain, _), (obs_options, _) = plain.reset(seed=5), with_options.reset(seed=5)
    np.testing.assert_array_equal(np.delete(obs_plain, 3, axis=1), np.delete(obs_options, 3, axis=1))
    assert not np.array_equal(obs_plain[:, 3], obs_options[:, 3])
    actions = np.full((4, 2), 0.01)
    assert not np.array_equal(plain.step(actions)[1], with_options.step(actions)[1])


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
