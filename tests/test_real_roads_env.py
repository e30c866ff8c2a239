"""Driving real roads in the kernels (issue 14): the local lane edges, closed circuits
(s wraps, laps, the preview across the start line), random starts, road sets and
``target_speed="road"``, in the single env and the native vector env alike."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode

from bicycle_env import TERMINATION_REASONS, Road
from checker_warnings import checker_warnings
from bicycle_env.roads.speed_profile import SpeedLimits, speed_profile
from bicycle_env.core.layouts import OBS_CURVATURE_SCALE, OBS_SPEED_SCALE
from bicycle_env.envs.spec import RANDOM_START_FRACTION, LaneKeepingSpec

DATA = Path(__file__).resolve().parents[1] / "bicycle_env" / "data"
ENV_ID = "BicyclePlanar-v0"


@pytest.fixture(scope="module")
def circuit():
    return Road.from_track_csv(DATA / "tracks" / "Norisring.csv")


@pytest.fixture(scope="module")
def opendrive_road():
    return Road.from_opendrive(DATA / "opendrive" / "curves.xodr", 1, -1)


def _assert_sync_equals_native(num_envs, mode, steps, seed, scale, **kwargs):
    sync = gym.make_vec(ENV_ID, num_envs, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode},
                        **kwargs)
    native = gym.make_vec(ENV_ID, num_envs, vectorization_mode="vector_entry_point", autoreset_mode=mode,
                          **kwargs)
    assert data_equivalence(sync.reset(seed=seed), native.reset(seed=seed), exact=True)
    rng = np.random.default_rng(seed)
    ends = 0
    for step in range(steps):
        actions = rng.uniform(-scale, scale, (num_envs, 2)).astype(np.float32)
        actions[:, 1] = np.abs(actions[:, 1])  # keep going: the episodes end off the lane or by time
        out_sync, out_native = sync.step(actions), native.step(actions)
        assert data_equivalence(out_sync, out_native, exact=True), f"step {step} differs"
        ends += int(out_sync[2].sum() + out_sync[3].sum())
    return ends, native


# --- single env = native vector env ----------------------------------------------------

@pytest.mark.parametrize("mode", (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP), ids=lambda m: m.name)
@pytest.mark.parametrize("case", ["opendrive", "circuit", "set"])
@pytest.mark.parametrize("road_speed", [False, True], ids=["constant_speed", "road_speed"])
def test_native_equals_sync_on_real_roads_with_random_starts(case, road_speed, mode, circuit, opendrive_road):
    road = {"opendrive": opendrive_road, "circuit": circuit, "set": [opendrive_road, circuit]}[case]
    kwargs = {"road": road, "random_start": True, "max_episode_steps": 50}
    if road_speed:
        kwargs["target_speed"] = "road"
    ends, native = _assert_sync_equals_native(3, mode, steps=160, seed=7, scale=0.2, **kwargs)
    assert ends >= 6, "the run should exercise autoresets"
    if case == "set":
        drawn = {id(native.unwrapped.road_of(i)) for i in range(3)}
        assert drawn <= {id(opendrive_road), id(circuit)}


@pytest.mark.parametrize("mode", (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP), ids=lambda m: m.name)
def test_native_equals_sync_on_a_fixed_circuit_from_its_start(mode, circuit):
    # Crash-prone actions: off the lane within a few dozen steps, many autoresets.
    ends, _ = _assert_sync_equals_native(4, mode, steps=200, seed=2, scale=1.0, road=circuit)
    assert ends >= 8


def test_a_given_road_runs_exactly_as_the_named_road():
    # The lane-table path (a Road given) and the generated roads' path (a name) agree
    # bit for bit on the same road: constant edges are a degenerate lane table.
    named = gym.make(ENV_ID, road="circle", max_episode_steps=300)
    given = gym.make(ENV_ID, road=Road.circle(150.0, 2500.0), max_episode_steps=300)
    assert given.unwrapped.task.lane_table and not named.unwrapped.task.lane_table
    assert data_equivalence(named.reset(seed=4), given.reset(seed=4), exact=True)
    rng = np.random.default_rng(1)
    for _ in range(300):
        action = rng.uniform(-0.2, 0.2, 2).astype(np.float32)
        a, b = named.step(action), given.step(action)
        assert data_equivalence(a, b, exact=True)
        if a[2] or a[3]:
            break


# --- varying lane width --------------------------------------------------------------

def _asymmetric_road():
    # A straight whose left edge narrows from 3 m to 0.5 m over 100 m and whose right
    # edge is 2.5 m throughout.
    return Road(np.array([0.0, 400.0]), np.zeros(2), boundary_s=np.array([0.0, 100.0, 400.0]),
                boundary_left=np.array([3.0, 0.5, 0.5]), boundary_right=np.array([2.5, 2.5, 2.5]))


def test_off_lane_and_the_lateral_observation_follow_the_local_edges():
    road = _asymmetric_road()
    env = gym.make(ENV_ID, road=road)
    obs, info = env.reset(seed=0, options={"state": {"y": 0.9}})
    assert obs[3] == pytest.approx(info["lateral_error"] / road.left_width_at(info["s"]), rel=1e-6)
    # Straight on at 0.9 m left: inside the edge until it has narrowed below 0.9 m.
    narrowing_at = 100.0 * (3.0 - 0.9) / (3.0 - 0.5)  # where the left edge is 0.9 m out
    while True:
        obs, _, terminated, truncated, info = env.step(np.array([0.0, 0.05], np.float32))
        if terminated or truncated:
            break
        assert info["lateral_error"] <= road.left_width_at(info["s"])
        assert obs[3] == pytest.approx(min(info["lateral_error"] / road.left_width_at(info["s"]), 1.0), rel=1e-5)
    assert TERMINATION_REASONS[info["termination_code"]] == "off_lane"
    assert info["lateral_error"] > road.left_width_at(info["s"])
    assert info["s"] == pytest.approx(narrowing_at, abs=1.5)  # one step at ~20 m/s is 1 m
    # On the right the edge is 2.5 m: 2 m right of the centreline is inside.
    obs, info = env.reset(seed=0, options={"state": {"y": -2.0}})
    assert obs[3] == pytest.approx(-2.0 / 2.5, rel=1e-6)
    _, _, terminated, _, info = env.step(np.array([0.0, 0.0], np.float32))
    assert not terminated


# --- closed circuits ------------------------------------------------------------------

def test_ten_laps_of_a_circuit_without_drift(circuit):
    from agents.controllers import BaselineDriver

    env = gym.make(ENV_ID, road=circuit, target_speed="road", max_episode_steps=10**6)
    driver = BaselineDriver.from_env(env, "pure_pursuit")
    obs, info = env.reset(seed=0)
    driver.reset()
    length = circuit.lap_length
    distance = 0.0
    previous_s = info["s"]
    worst_lateral = worst_s = 0.0
    steps = 0
    while info["lap"] < 10:
        obs, _, terminated, truncated, info = env.step(driver(obs, info))
        steps += 1
        assert not (terminated or truncated), TERMINATION_REASONS[info["termination_code"]]
        assert 0.0 <= info["s"] < length
        distance += (info["s"] - previous_s) % length  # forward progress, across the line too
        previous_s = info["s"]
        # The laps counted are the whole laps driven.
        assert info["lap"] == math.floor((distance + 1e-9) / length)
        if steps % 25 == 0:
            s, lateral, _ = circuit.to_frenet(info["x"], info["y"], info["yaw"], near_s=info["s"])
            worst_lateral = max(worst_lateral, abs(lateral - info["lateral_error"]))
            worst_s = max(worst_s, abs((s - info["s"] + 0.5 * length) % length - 0.5 * length))
    assert distance == pytest.approx(10 * length + info["s"], abs=1e-6)
    # The env's RK4-integrated road coordinates stay on the projection of the
    # position onto the sampled centreline after 23 km.
    assert worst_lateral < 0.01
    assert worst_s < 0.05


def test_preview_and_heading_look_across_the_start_line():
    # A circle road whose curvature differs near its start: the preview just before
    # the line must read the curvature just after it.
    radius = 200.0
    lap = 2.0 * math.pi * radius
    base = 1.0 / radius
    road = Road(np.array([0.0, 20.0, 20.0, lap]), np.array([1.5 * base, 1.5 * base, 0.5 * base, 0.5 * base]) * 1.0,
                closed=True)
    # Scaled to turn once round; a wide lane, as the steer below only roughly follows it.
    road = Road(road.knot_s, road.knot_curvature * (2.0 * math.pi / float(road.heading_at(lap))), closed=True,
                lane_width=20.0)
    env = gym.make(ENV_ID, road=road, max_episode_steps=200)
    s0 = lap - 12.0
    x, y, yaw = road.from_frenet(s0, 0.0, 0.0)
    obs, info = env.reset(seed=0, options={"state": {"x": x, "y": y, "yaw": yaw}})
    preview = env.unwrapped.task.preview_distances
    expected = np.clip(road.curvature_at(np.mod(info["s"] + np.array(preview), lap)) / OBS_CURVATURE_SCALE, -1, 1)
    np.testing.assert_allclose(obs[8:], expected, rtol=1e-6)
    assert obs[8 + preview.index(20.0)] == pytest.approx(3.0 * obs[8], rel=1e-6)
    # The heading error runs on smoothly across the line (the centreline heading with it).
    laps = []
    heading_errors = [info["heading_error"]]
    for _ in range(30):
        obs, _, terminated, _, info = env.step(np.array([0.02, 0.0], np.float32))
        assert not terminated
        laps.append(info["lap"])
        heading_errors.append(info["heading_error"])
    assert laps[0] == 0 and laps[-1] == 1 and info["s"] < 30.0
    assert np.max(np.abs(np.diff(heading_errors))) < 0.02


def test_a_closed_road_never_ends_and_an_open_one_does(opendrive_road, circuit):
    env = gym.make(ENV_ID, road=opendrive_road)
    x, y, yaw = opendrive_road.from_frenet(opendrive_road.length - 0.5, 0.0, 0.0)
    env.reset(seed=0, options={"state": {"x": x, "y": y, "yaw": yaw}})
    *_, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert terminated and TERMINATION_REASONS[info["termination_code"]] == "road_end"
    env = gym.make(ENV_ID, road=circuit)
    x, y, yaw = circuit.from_frenet(circuit.length - 0.5, 0.0, 0.0)
    env.reset(seed=0, options={"state": {"x": x, "y": y, "yaw": yaw}})
    *_, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert not terminated and info["lap"] == 1.0 and info["s"] < 20.0


# --- random starts and road sets ------------------------------------------------------------

def test_random_starts_spread_along_the_road_and_follow_the_seed(circuit, opendrive_road):
    for road, span in ((circuit, circuit.length), (opendrive_road, RANDOM_START_FRACTION * opendrive_road.length)):
        env = gym.make(ENV_ID, road=road, random_start=True)
        starts = []
        for seed in range(40):
            _, info = env.reset(seed=seed)
            starts.append(info["s"])
            s, lateral, _ = road.to_frenet(info["x"], info["y"], info["yaw"], near_s=info["s"])
            assert s == pytest.approx(info["s"], abs=1e-3)
            assert lateral == pytest.approx(info["lateral_error"], abs=1e-3)
            assert abs(info["lateral_error"]) <= 0.3
        starts = np.array(starts)
        assert starts.min() >= 0.0 and starts.max() < span
        assert starts.max() - starts.min() > 0.7 * span
        assert np.all(np.mod(starts, road.sample_spacing) == 0.0)  # at a sample of the centreline
        _, info = env.reset(seed=3)
        assert info["s"] == starts[3]
    _, info = gym.make(ENV_ID, road=circuit).reset(seed=3)
    assert info["s"] == 0.0  # off by default


def test_a_road_set_draws_each_road(circuit, opendrive_road):
    env = gym.make(ENV_ID, road=[opendrive_road, circuit])
    drawn = []
    for seed in range(30):
        env.reset(seed=seed)
        drawn.append(env.unwrapped.road)
    assert {id(r) for r in drawn} == {id(opendrive_road), id(circuit)}
    counts = sum(r is circuit for r in drawn)
    assert 5 <= counts <= 25


# --- the road's target speed ------------------------------------------------------------

def test_road_target_speed_in_info_observation_and_reward(opendrive_road):
    limits = SpeedLimits(max_speed=18.0, max_lateral_acceleration=2.0, max_acceleration=1.0,
                         max_deceleration=1.5)
    env = gym.make(ENV_ID, road=opendrive_road, target_speed="road", speed_limits=limits)
    profile = speed_profile(opendrive_road, limits)
    preview = np.array(env.unwrapped.task.preview_distances)
    n = len(preview)
    assert env.observation_space.shape == (8 + 2 * n,)
    from agents.controllers import BaselineDriver

    driver = BaselineDriver.from_env(env, "lqr")
    obs, info = env.reset(seed=1)
    assert info["vx"] == pytest.approx(profile.speed_at(0.0), rel=0.11)
    slowest = np.inf
    for _ in range(600):
        obs, reward, terminated, truncated, info = env.step(driver(obs, info))
        assert not terminated
        target = float(profile.speed_at(info["s"]))
        slowest = min(slowest, target)
        assert info["target_speed"] == pytest.approx(target, rel=1e-9)
        np.testing.assert_allclose(obs[8 + n:], np.clip(profile.speed_at(info["s"] + preview) / OBS_SPEED_SCALE,
                                                        -1, 1), rtol=1e-6)
        assert obs[5] == pytest.approx(np.clip((info["vx"] - target) / 10.0, -1, 1), rel=1e-5, abs=1e-7)
        weights = env.unwrapped.reward_weights
        assert info["reward_speed"] == pytest.approx(
            -weights.speed * min(1.0, ((info["vx"] - target) / weights.speed_scale) ** 2), rel=1e-9, abs=1e-12)
    assert slowest < 0.9 * limits.max_speed, "the road should slow the target in a bend"


# --- arguments and checkers -------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    ({"target_speed": "road"}, "target_speed='road' needs a fixed road"),
    ({"target_speed": "road", "road": None}, "target_speed='road' needs a fixed road"),
    ({"target_speed": "fast"}, "target_speed must be a positive finite number or 'road'"),
    ({"random_start": True}, "random_start=True needs a fixed road"),
    ({"random_start": "yes", "road": "straight"}, "random_start must be True or False"),
    ({"road": []}, "at least one Road"),
    ({"road": ["straight"]}, r"road\[0\] must be a Road"),
    ({"speed_limits": SpeedLimits(20.0, 3.0, 1.0, 1.0), "road": "straight"}, "speed_limits are for"),
    ({"speed_limits": {"max_speed": 20.0}, "road": "straight", "target_speed": "road"},
     "speed_limits: .*max_lateral_acceleration"),
    ({"speed_limits": {"max_speed": -1.0, "max_lateral_acceleration": 3.0, "max_acceleration": 1.0,
                       "max_deceleration": 1.0}, "road": "straight", "target_speed": "road"},
     "SpeedLimits.max_speed must be a positive number"),
])
def test_bad_arguments_are_refused_with_one_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LaneKeepingSpec(**kwargs)
    with pytest.raises(ValueError, match=match):
        gym.make_vec(ENV_ID, 2, vectorization_mode="vector_entry_point", **kwargs)


def test_a_road_whose_centreline_leaves_its_lane_is_refused():
    """Edges at or beyond the centreline on one side (a lane 3 m wide whose edges lie
    0.5 and 2.5 m to the centreline's left from s = 100 m on): every start would be
    off the lane, and the lateral-error observation's scale would change sign."""
    outside = Road.straight(300.0, boundary_s=[0.0, 100.0, 300.0], boundary_left=[1.8, 2.5, 2.5],
                            boundary_right=[1.8, -0.5, -0.5], name="offset")
    for road, label in ((outside, "road"), ([Road.straight(300.0), outside], r"road\[1\]")):
        with pytest.raises(ValueError, match=label + r" \('offset'\): its centreline leaves the lane, at "
                                                     r"s = 100 m the right edge is -0.5 m"):
            LaneKeepingSpec(road=road)
    touching = Road.straight(300.0, boundary_s=[0.0, 300.0], boundary_left=[3.0, 3.0], boundary_right=[0.0, 0.0])
    with pytest.raises(ValueError, match="right edge is 0 m"):
        gym.make(ENV_ID, road=touching)
    LaneKeepingSpec(road=Road.straight(300.0, boundary_s=[0.0, 300.0], boundary_left=[3.0, 0.1],
                                       boundary_right=[0.1, 3.0]))  # inside everywhere: accepted


def test_env_checkers_pass_with_the_new_options(circuit, opendrive_road):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for road in (circuit, [opendrive_road, circuit]):
        kwargs = {"road": road, "random_start": True, "target_speed": "road"}
        env = gym.make(ENV_ID, render_mode="rgb_array", **kwargs).unwrapped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
            sb3_check_env(gym.make(ENV_ID, **kwargs).unwrapped, warn=True)
        assert checker_warnings(caught) == []
        frame = env.render()
        assert frame.shape == (400, 600, 3)


# --- rendering -----------------------------------------------------------------------------

def test_native_frames_equal_sync_frames_on_a_road_set(circuit, opendrive_road):
    kwargs = {"road": [opendrive_road, circuit], "random_start": True, "render_mode": "rgb_array",
              "max_episode_steps": 30}
    sync = gym.make_vec(ENV_ID, 3, vectorization_mode="sync", **kwargs)
    native = gym.make_vec(ENV_ID, 3, vectorization_mode="vector_entry_point", **kwargs)
    sync.reset(seed=5)
    native.reset(seed=5)
    actions = np.tile(np.array([[0.02, 0.1]], np.float32), (3, 1))
    for _ in range(40):  # across an autoreset, which may draw another road
        sync.step(actions)
        native.step(actions)
    for frame, sync_frame in zip(native.render(), sync.render()):
        assert np.array_equal(frame, sync_frame)


def test_the_renderer_draws_the_road_edges():
    # A straight along +x, 1 m to its left edge and 4 m to its right: the asphalt
    # column under the car spans exactly those distances.
    from bicycle_env.envs.rendering import PIXELS_PER_METRE, ROAD_COLOUR

    road = Road(np.array([0.0, 300.0]), np.zeros(2), boundary_s=np.array([0.0]), boundary_left=np.array([1.0]),
                boundary_right=np.array([4.0]))
    env = gym.make(ENV_ID, road=road, render_mode="rgb_array")
    env.reset(seed=0, options={"state": {"x": 100.0, "y": 0.0}})
    frame = env.render()
    column = frame[:, 40]  # left of the car and the text box
    asphalt = np.flatnonzero(np.all(column == ROAD_COLOUR, axis=1))
    centre_row = frame.shape[0] / 2
    top_metres = (centre_row - asphalt.min()) / PIXELS_PER_METRE
    bottom_metres = (asphalt.max() - centre_row) / PIXELS_PER_METRE
    assert top_metres == pytest.approx(1.0, abs=0.3)
    assert bottom_metres == pytest.approx(4.0, abs=0.3)


def test_the_bisected_start_cursor_is_the_walked_one():
    # A start along the road finds its knot interval by bisection; it must be the one
    # the kernels' walk finds from any cursor (repeated knots, steps, included).
    from numba import njit

    from bicycle_env.core.road_kernels import _knot_interval, knot_interval_at

    @njit
    def walk(stack, n, s, cursor):
        return _knot_interval(stack, 0, n - 1, s, cursor)

    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(2, 30))
        knots = np.sort(np.round(rng.uniform(0.0, 40.0, n)))  # rounded: repeats
        knots[0] = 0.0
        stack = np.zeros((1, 3, n))
        stack[0, 0] = knots
        for s in np.concatenate([rng.uniform(-5.0, 50.0, 10), knots]):
            found = knot_interval_at(stack, 0, n, s)
            assert all(walk(stack, n, s, cursor) == found for cursor in range(n))


def test_a_figure_of_eight_is_driven_through_both_passes_single_equal_to_vector(tmp_path):
    """A circuit that crosses itself on a bridge: a lap drives over the crossing twice
    (at s = 0 and half a lap on) and the Frenet tracking stays with the pass being
    driven; the native vector env steps exactly as the single env."""
    from agents.controllers import BaselineDriver
    from test_tracks import figure_of_eight_rows, write_csv

    road = Road.from_track_csv(write_csv(tmp_path, figure_of_eight_rows()))
    env = gym.make(ENV_ID, road=road, target_speed="road", max_episode_steps=10**6)
    native = gym.make_vec(ENV_ID, 1, vectorization_mode="vector_entry_point", road=road, target_speed="road",
                          max_episode_steps=10**6)
    driver = BaselineDriver.from_env(env, "pure_pursuit")
    obs, info = env.reset(seed=0)
    native_obs, _ = native.reset(seed=0)
    driver.reset()
    crossings = []
    while info["lap"] < 1 or info["s"] < 0.6 * road.length:
        action = driver(obs, info)
        previous_s = info["s"]
        obs, reward, terminated, truncated, info = env.step(action)
        native_obs, native_reward, *_ , native_info = native.step(action[None])
        assert np.array_equal(obs, native_obs[0]) and reward == native_reward[0]
        assert not (terminated or truncated)
        for at in (0.0, 0.5 * road.length):
            if previous_s < at <= info["s"] or (at == 0.0 and info["s"] < previous_s):
                crossings.append((at, info["x"], info["y"], info["heading_error"], info["lateral_error"]))
        # the tracked coordinates are the projection near the tracked s, on this pass
        s, lateral, heading_error = road.to_frenet(info["x"], info["y"], info["yaw"], near_s=info["s"])
        assert abs(lateral - info["lateral_error"]) < 0.01
        assert abs(heading_error - info["heading_error"]) < 0.01
    # over the bridge, under it, and over it again
    assert [at for at, *_ in crossings] == [0.5 * road.length, 0.0, 0.5 * road.length]
    for _, x, y, heading_error, lateral_error in crossings:
        assert math.hypot(x - road.start_x, y - road.start_y) < 2.0
        assert abs(heading_error) < 0.1 and abs(lateral_error) < 1.0
