"""Vehicle contexts in the envs: a VehicleDistribution drawn at every reset (native
equals sync step for step, the same seed the same vehicles), the context observation,
the actuators against their closed forms (lag step response, rate-limit slope, delay
exact to the step), the observation noise's mean and variance, and the checkers with
every option on."""

from __future__ import annotations

import math
import pickle
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode
from hypothesis import given, settings
from hypothesis import strategies as st

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env import BicyclePlanarEnv, VehicleParams
from bicycle_env.vehicle.actuators import MAX_DELAY_STEPS, Actuators, ObservationNoise
from bicycle_env.vehicle.distributions import (
    FIELD_NAMES,
    ParameterRange,
    PointLoad,
    VehicleDistribution,
)
from bicycle_env.core.layouts import (
    CONTEXT_NAMES,
    CONTEXT_RANGES,
    N_CONTEXT,
    N_OBS_FIXED,
    OBS_SPEED_SCALE,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from checker_warnings import checker_warnings  # noqa: E402
from test_vector_env import MODES, assert_same_run, make_pair  # noqa: E402

#: Passenger cars at any load and grip (8 substeps: the light, stiff CommonRoad cars,
#: loaded, need them at dt = 0.05 s).
CARS = VehicleDistribution(vehicles=("ford_escort", "bmw_320i", "vw_vanagon"), scales={"yaw_inertia": (0.9, 1.2)},
                           load=PointLoad((0.0, 300.0), (-0.5, 0.5), stiffness_follows_load=True),
                           mu=ParameterRange(0.3, 1.1))
#: Every actuator and sensor option on, some drawn per episode.
ACTUATORS = Actuators(steer_rate_limit=(0.4, 1.0), steer_lag=(0.05, 0.2), torque_lag=0.25, delay_steps=(0, 3))
#: Sensor noise, two deviations drawn per episode.
NOISE = ObservationNoise(vx=(0.1, 0.3), vy=0.05, yaw_rate=0.02, lateral_error=(0.02, 0.08), heading_error=0.01)
EVERYTHING = {"params": CARS, "substeps": 8, "context_obs": True, "actuators": ACTUATORS,
              "observation_noise": NOISE}


# --- single = vector, step for step ---------------------------------------------------

@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("env_id,kwargs", [
    ("BicyclePlanarNonlinear-v0", EVERYTHING),
    ("BicyclePlanarNonlinear-v0", dict(EVERYTHING, full_inputs=True, road="double_lane_change")),
    # the linear tire takes a distribution without a mu range
    ("BicyclePlanar-v0", dict(EVERYTHING, params=VehicleDistribution(("report", "bus_front_unit"),
                                                                    ranges={"a": (1.2, 1.8)}))),
], ids=["nonlinear", "nonlinear-full-inputs-dlc", "linear"])
def test_native_matches_sync_with_contexts_actuators_and_noise(env_id, kwargs, mode):
    sync, native = make_pair(env_id, 4, mode, max_episode_steps=60, **kwargs)
    terminations, truncations = assert_same_run(sync, native, steps=200, seed=3, scale=1.0)
    assert terminations + truncations >= 8, "the run should draw many vehicles"
    # every sub-env's current vehicle, as its single env has it
    assert native.unwrapped.vehicles == tuple(env.unwrapped.params for env in sync.envs)


def test_same_seed_same_vehicles_and_every_reset_draws_anew():
    env = gym.make("BicyclePlanarNonlinear-v0", **EVERYTHING)
    again = gym.make("BicyclePlanarNonlinear-v0", **EVERYTHING)
    env.reset(seed=7)
    again.reset(seed=7)
    drawn = [env.unwrapped.params]
    assert again.unwrapped.params == drawn[0]
    for _ in range(5):
        env.reset()
        drawn.append(env.unwrapped.params)
    assert len(set(drawn)) == len(drawn)
    assert all(CARS.mu.low <= p.mu <= CARS.mu.high for p in drawn)
    env.reset(seed=7)
    assert env.unwrapped.params == drawn[0]


def test_the_vehicle_draw_leaves_road_and_start_alone_and_follows_the_stream():
    """The episode stream draws the road, then the vehicle, then the start: the road
    is the one a fixed vehicle's env draws, and the vehicle is from_uniforms of the
    stream's next uniforms."""
    from bicycle_env.common.episode_rng import draw_episode_key, new_stream, next_uniform
    from bicycle_env.roads.road import Road

    env = BicyclePlanarEnv(tire="nonlinear", substeps=8, params=CARS)
    fixed = BicyclePlanarEnv(tire="nonlinear", substeps=8, params=CARS.vehicles[0])
    env.reset(seed=4)
    fixed.reset(seed=4)
    assert np.array_equal(env.road.profile, fixed.road.profile)
    stream = new_stream(draw_episode_key(np.random.default_rng(np.random.SeedSequence(4))))
    task = env.task
    Road.random_from_stream(stream, length=task.road_length, max_curvature=task.random_road_max_curvature,
                            lane_width=task.lane_width)
    assert env.params == CARS.from_uniforms([next_uniform(stream) for _ in range(CARS.n_draws)])


def test_explicit_params_option_and_its_refusals():
    env = gym.make("BicyclePlanarNonlinear-v0", **EVERYTHING)
    env.reset(seed=1)
    drawn_start = env.unwrapped.state
    bus = bicycle_env.vehicle.presets.preset("bus_front_unit")
    obs, info = env.reset(seed=1, options={"params": bus})
    assert env.unwrapped.params == bus
    assert np.array_equal(env.unwrapped.state, drawn_start)  # the vehicle draw is still made
    context = obs[-N_CONTEXT:]
    low, high = CONTEXT_RANGES["mass"]
    assert context[CONTEXT_NAMES.index("mass")] == np.float32(2 * (bus.mass - low) / (high - low) - 1)
    with pytest.raises(ValueError, match="options\\['params'\\] must be a VehicleParams"):
        env.reset(options={"params": {"mass": 1000.0}})
    with pytest.raises(ValueError, match="options\\['params'\\].*substeps"):
        env.reset(options={"params": VehicleParams(mass=200.0, yaw_inertia=300.0)})


def test_a_given_vehicle_lasts_one_episode():
    env = gym.make("BicyclePlanarNonlinear-v0")
    bus = bicycle_env.vehicle.presets.preset("bus_front_unit")
    env.reset(seed=0, options={"params": bus})
    assert env.unwrapped.params == bus
    env.reset(seed=0)
    assert env.unwrapped.params == VehicleParams()
    fresh = gym.make("BicyclePlanarNonlinear-v0")
    assert data_equivalence(env.reset(seed=3), fresh.reset(seed=3), exact=True)
    assert data_equivalence(env.step(np.array([0.2, 0.1])), fresh.step(np.array([0.2, 0.1])), exact=True)


def _given_vehicle_run(sync, native, options_by_reset, steps=90):
    """Reset both with each options of ``options_by_reset`` in turn (None: no reset),
    stepping random actions between; every item must be identical."""
    rng = np.random.default_rng(1)
    n_action = native.single_action_space.shape[0]
    for k, options in enumerate(options_by_reset):
        if options is not None or k == 0:
            seed = 11 if k == 0 else None
            # a copy each: SyncVectorEnv takes the reset mask out of the dict it is given
            assert data_equivalence(sync.reset(seed=seed, options=dict(options or {})),
                                    native.reset(seed=seed, options=dict(options or {})), exact=True), f"reset {k}"
        for step in range(steps):
            actions = rng.uniform(-1.0, 1.0, (native.num_envs, n_action)).astype(np.float32)
            assert data_equivalence(sync.step(actions), native.step(actions), exact=True), f"reset {k} step {step}"
        assert native.unwrapped.vehicles == tuple(env.unwrapped.params for env in sync.envs)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP], ids=lambda m: m.name)
@pytest.mark.parametrize("vehicles", ["shared", "per-sub-env", "distribution"])
def test_vector_reset_params_option_matches_sync(vehicles, mode):
    """``reset(options={"params": ...})`` on the native env equals SyncVectorEnv's
    passing it to each single env: the given vehicle for that episode (autoresets
    bring back the sub-env's own vehicle, or draw a new one), after the vehicle draw,
    so the starts are the same; with a reset mask only the flagged sub-envs take it."""
    bus = bicycle_env.vehicle.presets.preset("bus_front_unit")
    van = bicycle_env.vehicle.presets.preset("vw_vanagon")
    kwargs = {"max_episode_steps": 40, "substeps": 8}
    if vehicles == "per-sub-env":
        own = (VehicleParams(), van, VehicleParams(mass=2500.0))
        sync = gym.vector.SyncVectorEnv([lambda p=p: gym.make("BicyclePlanarNonlinear-v0", params=p, **kwargs)
                                         for p in own], autoreset_mode=mode)
        native = gym.make_vec("BicyclePlanarNonlinear-v0", 3, vectorization_mode="vector_entry_point",
                              autoreset_mode=mode, params=list(own), **kwargs)
    else:
        params = CARS if vehicles == "distribution" else VehicleParams()
        sync, native = make_pair("BicyclePlanarNonlinear-v0", 3, mode, params=params, **kwargs)
    _given_vehicle_run(sync, native, [{"params": bus}, None,
                                      {"params": van, "reset_mask": np.array([False, True, True])}])
    # the sequence form is the native env's own: sub-env i's vehicle is the i-th
    given = (van, bus, van)
    native.reset(seed=2, options={"params": given})
    assert native.unwrapped.vehicles == given
    assert native.unwrapped.params == given


def test_vector_reset_params_option_is_refused_naming_the_problem():
    native = gym.make_vec("BicyclePlanarNonlinear-v0", 2, vectorization_mode="vector_entry_point")
    native.reset(seed=0)
    before = native.unwrapped.vehicles
    for options, match in [({"params": {"mass": 1000.0}}, "options\\['params'\\] must be a VehicleParams or a "
                                                          "sequence of 2"),
                           ({"params": [VehicleParams()]}, "one per sub-env \\(2\\), got 1"),
                           ({"params": [VehicleParams(), "bus"]}, "options\\['params'\\]\\[1\\] must be a "
                                                                  "VehicleParams"),
                           ({"params": VehicleParams(mass=200.0, yaw_inertia=300.0)}, "substeps"),
                           ({"state": {}}, "unknown reset options \\['state'\\]")]:
        with pytest.raises(ValueError, match=match):
            native.reset(options=options)
    assert native.unwrapped.vehicles == before


def test_invalid_distributions_and_options_are_refused_naming_them():
    with pytest.raises(ValueError, match="linear tire"):
        gym.make("BicyclePlanar-v0", params=VehicleDistribution(mu=(0.3, 1.0)))
    with pytest.raises(ValueError, match="vehicles\\[1\\].*substeps"):
        gym.make("BicyclePlanar-v0", params=VehicleDistribution(("report", "ford_escort")), substeps=4)
    with pytest.raises(ValueError, match="linear tire"):
        gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="vector_entry_point",
                     params=VehicleDistribution(mu=(0.3, 1.0)))
    with pytest.raises(ValueError, match="context_obs"):
        BicyclePlanarEnv(context_obs="yes")
    for kwargs, match in [({"steer_lag": -0.1}, "steer_lag"), ({"torque_lag": math.nan}, "torque_lag"),
                          ({"steer_rate_limit": 0.0}, "steer_rate_limit"),
                          ({"delay_steps": MAX_DELAY_STEPS + 1}, "delay_steps"), ({"delay_steps": 1.5}, "delay_steps")]:
        with pytest.raises(ValueError, match=match):
            BicyclePlanarEnv(actuators=Actuators(**kwargs))
    with pytest.raises(ValueError, match="ObservationNoise.vy"):
        BicyclePlanarEnv(observation_noise={"vy": -1.0})
    with pytest.raises(ValueError, match="unknown ObservationNoise field"):
        BicyclePlanarEnv(observation_noise={"speed": 1.0})
    for value in [(0.3, 0.1), [0.1], (0.1, 0.2, 0.3), ParameterRange(0.1, 0.2, "log")]:
        with pytest.raises(ValueError, match="steer_lag|Actuators"):
            Actuators(steer_lag=value)
    with pytest.raises(ValueError, match="delay_steps"):
        Actuators(delay_steps=(0, MAX_DELAY_STEPS + 1))
    env = BicyclePlanarEnv(actuators=ACTUATORS)
    with pytest.raises(ValueError, match="'steer'.*beyond"):
        env.reset(options={"state": {"steer": 0.5}})


# --- the context observation -----------------------------------------------------------

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, database=None)


@SETTINGS
@given(st.sampled_from(["ford_escort", "bmw_320i", "vw_vanagon", "report"]), st.floats(0.7, 1.3),
       st.floats(0.05, 1.5), st.floats(0.0, 2000.0), st.integers(0, 2**31))
def test_every_drawn_vehicle_is_finite_and_its_observation_inside_the_space(name, scale, mu_high, payload, seed):
    dist = VehicleDistribution((name,), scales={"mass": (scale, 1.3)}, mu=(0.05, mu_high),
                               load=PointLoad((0.0, payload), (-0.4, 0.4)))
    env = BicyclePlanarEnv(tire="nonlinear", substeps=8, params=dist, context_obs=True,
                           observation_noise=NOISE, actuators=ACTUATORS)
    obs, _ = env.reset(seed=seed)
    params = env.params
    assert np.all(np.isfinite(params.to_array()))
    for field in FIELD_NAMES:
        low, high = dist.bounds(field)
        assert low - 1e-9 * abs(low) <= getattr(params, field) <= high + 1e-9 * abs(high)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
    expected = [np.clip(2 * (getattr(params, n) - CONTEXT_RANGES[n][0])
                        / (CONTEXT_RANGES[n][1] - CONTEXT_RANGES[n][0]) - 1, -1, 1) for n in CONTEXT_NAMES]
    assert np.allclose(obs[-N_CONTEXT:], expected, atol=1e-6)


def test_a_distribution_beyond_the_context_ranges_is_warned_about():
    wide = VehicleDistribution(("bus_front_unit",), scales={"mass": (1.0, 1.5)})
    with pytest.warns(UserWarning, match="mass spans"):
        BicyclePlanarEnv(params=wide, context_obs=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        BicyclePlanarEnv(params=wide)
        BicyclePlanarEnv(params=CARS, context_obs=True, tire="nonlinear", substeps=8)


def test_an_env_drawing_vehicles_pickles_mid_episode_and_goes_on_alike():
    env = gym.make("BicyclePlanarNonlinear-v0", **EVERYTHING)
    env.reset(seed=5)
    rng = np.random.default_rng(2)
    for _ in range(10):
        env.step(rng.uniform(-0.3, 0.3, 2))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.unwrapped.params == env.unwrapped.params
    for _ in range(3):
        for _ in range(30):
            a = rng.uniform(-1, 1, 2)
            assert data_equivalence(env.step(a), copy.step(a), exact=True)
        assert data_equivalence(env.reset(), copy.reset(), exact=True)
        assert copy.unwrapped.params == env.unwrapped.params


def test_context_observation_is_appended_and_off_by_default():
    assert BicyclePlanarEnv().observation_space.shape == (N_OBS_FIXED + 10,)
    env = BicyclePlanarEnv(context_obs=True)
    assert env.observation_space.shape == (N_OBS_FIXED + 10 + N_CONTEXT,)
    obs, _ = env.reset(seed=0)
    plain = BicyclePlanarEnv()
    plain_obs, _ = plain.reset(seed=0)
    assert np.array_equal(obs[:-N_CONTEXT], plain_obs)
    for _ in range(3):
        obs = env.step(np.array([0.1, 0.2], np.float32))[0]
        plain_obs = plain.step(np.array([0.1, 0.2], np.float32))[0]
    assert np.array_equal(obs[:-N_CONTEXT], plain_obs)
    # the report's vehicle on the reference ranges
    p = VehicleParams()
    for k, name in enumerate(CONTEXT_NAMES):
        low, high = CONTEXT_RANGES[name]
        assert obs[-N_CONTEXT + k] == np.float32(2 * (getattr(p, name) - low) / (high - low) - 1), name


# --- actuators against closed forms ----------------------------------------------------

def _steer_response(actuators, commands, dt=0.05, road=None):
    """The applied steer (info['steer']) after each command of a steer sequence."""
    env = BicyclePlanarEnv(road=road, actuators=actuators, dt=dt, max_steer=0.3)
    env.reset(seed=0)
    return np.array([env.step(np.array([c, 0.0]))[4]["steer"] for c in commands])


def test_steer_lag_step_response_is_one_minus_exp():
    tau, dt = 0.2, 0.05
    applied = _steer_response(Actuators(steer_lag=tau), [1.0] * 30, dt)
    t = dt * np.arange(1, 31)
    assert np.allclose(applied / 0.3, 1.0 - np.exp(-t / tau), rtol=0, atol=1e-12)


def test_torque_lag_step_response_is_one_minus_exp():
    tau, dt = 0.5, 0.05
    env = BicyclePlanarEnv(road=None, actuators=Actuators(torque_lag=tau), dt=dt)
    env.reset(seed=0)
    applied = np.array([env.step(np.array([0.0, 0.4]))[4]["torque_front"] for _ in range(40)])
    t = dt * np.arange(1, 41)
    assert np.allclose(applied, 0.4 * 2500.0 * (1.0 - np.exp(-t / tau)), rtol=1e-12, atol=0)


def test_steer_rate_limit_ramps_at_its_slope_and_stops_at_the_target():
    rate, dt = 0.5, 0.05
    applied = _steer_response(Actuators(steer_rate_limit=rate), [1.0] * 20 + [-1.0] * 30, dt)
    slope = np.diff(np.concatenate([[0.0], applied])) / dt
    assert np.allclose(slope[:12], rate)                     # 0.3 rad takes 0.6 s = 12 periods
    assert np.allclose(applied[11:20], 0.3)
    assert np.allclose(slope[20:44], -rate)                  # 0.6 rad down: 24 periods
    assert np.allclose(applied[43:], -0.3)


def test_delay_is_exact_to_the_step():
    rng = np.random.default_rng(0)
    commands = rng.uniform(-1, 1, 30)
    for k in (1, 3, MAX_DELAY_STEPS):
        applied = _steer_response(Actuators(delay_steps=k), commands)
        assert np.array_equal(applied[:k], np.zeros(k))
        assert np.array_equal(applied[k:], commands[:-k] * 0.3)


def test_actuator_state_is_in_the_state_option_info_and_pickles():
    env = BicyclePlanarEnv(actuators=Actuators(steer_lag=0.3, delay_steps=2))
    _, info = env.reset(seed=0, options={"state": {"steer": 0.1, "torque_front": -200.0}})
    assert info["steer"] == 0.1 and info["torque_front"] == -200.0
    # the lag starts from the given steer; the delay queue from zero commands
    assert env.step(np.zeros(2))[4]["steer"] == pytest.approx(0.1 * math.exp(-0.05 / 0.3), abs=1e-15)
    copy = pickle.loads(pickle.dumps(env))
    actions = np.random.default_rng(1).uniform(-1, 1, (10, 2))
    for a in actions:
        assert data_equivalence(env.step(a), copy.step(a), exact=True)


def test_ideal_actuators_by_default_equal_the_v0_behaviour():
    """All options off (the default and explicitly) give identical runs."""
    plain = gym.make("BicyclePlanarNonlinear-v0")
    off = gym.make("BicyclePlanarNonlinear-v0", actuators=Actuators(), observation_noise=ObservationNoise(),
                   context_obs=False, params=VehicleParams())
    assert data_equivalence(plain.reset(seed=2), off.reset(seed=2), exact=True)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        assert data_equivalence(plain.step(a), off.step(a), exact=True)


def test_ranged_actuators_are_drawn_per_episode_inside_their_ranges():
    env = BicyclePlanarEnv(actuators=ACTUATORS)
    drawn = []
    for seed in range(40):
        env.reset(seed=seed)
        drawn.append(env.episode_actuators)
    again = BicyclePlanarEnv(actuators=ACTUATORS)
    again.reset(seed=0)
    assert again.episode_actuators == drawn[0]
    for name in ("steer_rate_limit", "steer_lag"):
        low, high = ACTUATORS.bounds(name)
        values = [getattr(a, name) for a in drawn]
        assert all(low <= v < high for v in values) and len(set(values)) == len(values)
    assert {a.torque_lag for a in drawn} == {0.25}
    assert {a.delay_steps for a in drawn} == {0, 1, 2, 3}
    # the drawn delay is the one applied, exactly
    commands = np.random.default_rng(0).uniform(-1, 1, 12)
    for seed in range(4):
        env = BicyclePlanarEnv(road=None, actuators=Actuators(delay_steps=(0, 3)))
        env.reset(seed=seed)
        k = env.episode_actuators.delay_steps
        applied = np.array([env.step(np.array([c, 0.0]))[4]["steer"] for c in commands])
        assert np.array_equal(applied[k:], commands[:len(commands) - k] * 0.3) and not applied[:k].any()


# --- observation noise -----------------------------------------------------------------

def test_observation_noise_has_the_documented_mean_and_deviation():
    sigma = 0.4  # m/s on vx: observation entry 0 is vx / 40
    env = BicyclePlanarEnv(road=None, observation_noise=ObservationNoise(vx=sigma), target_speed=20.0)
    samples = []
    for seed in range(20):
        env.reset(seed=seed)
        for _ in range(100):
            obs, _, _, _, info = env.step(np.zeros(2))
            samples.append(obs[0] * OBS_SPEED_SCALE - info["vx"])
    samples = np.array(samples)
    n = len(samples)
    # float32 rounding of the observation adds ~1e-6 m/s; 5-sigma bounds on mean and variance
    assert abs(samples.mean()) < 5 * sigma / math.sqrt(n)
    assert abs(samples.var() / sigma**2 - 1.0) < 5 * math.sqrt(2.0 / n)
    # the same seed repeats the noise; another seed does not
    env.reset(seed=0)
    first = [env.step(np.zeros(2))[0][0] for _ in range(5)]
    env.reset(seed=0)
    assert [env.step(np.zeros(2))[0][0] for _ in range(5)] == first
    env.reset(seed=1)
    assert [env.step(np.zeros(2))[0][0] for _ in range(5)] != first



def test_ranged_noise_is_drawn_per_episode_after_everything_else():
    """Each reset draws a ranged deviation uniformly within its range (a fixed one
    stays), the same seed the same one; the draws come last, so the road, vehicle,
    start and actuators are those of the env with fixed noise; and the observation's
    noise has the episode's deviation."""
    ranged = ObservationNoise(vx=(0.1, 0.6), yaw_rate=0.02)
    drawing = dict(params=CARS, substeps=8, actuators=ACTUATORS, tire="nonlinear")  # a random road each reset
    env = BicyclePlanarEnv(observation_noise=ranged, **drawing)
    fixed = BicyclePlanarEnv(observation_noise=ObservationNoise(vx=0.1, yaw_rate=0.02), **drawing)
    drawn = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        _, fixed_info = fixed.reset(seed=seed)
        assert info == fixed_info and env.episode_actuators == fixed.episode_actuators
        assert env.params == fixed.params and np.array_equal(env.road.profile, fixed.road.profile)
        noise = env.episode_observation_noise
        assert 0.1 <= noise.vx <= 0.6 and noise.yaw_rate == 0.02 and noise.vy == 0.0
        drawn.append(noise.vx)
    # uniform on [0.1, 0.6]: 40 draws, mean 0.35 within 4 standard errors (0.144 / sqrt 40)
    assert abs(np.mean(drawn) - 0.35) < 4 * 0.5 / math.sqrt(12 * 40)
    env.reset(seed=3)
    again = env.episode_observation_noise
    env.reset(seed=3)
    assert env.episode_observation_noise == again
    # one long episode: the vx reading's spread is its episode's deviation
    env = BicyclePlanarEnv(road=None, observation_noise=ranged, target_speed=20.0)
    env.reset(seed=11)
    sigma = env.episode_observation_noise.vx
    errors = []
    for _ in range(2000):
        obs, _, _, _, info = env.step(np.zeros(2))
        errors.append(obs[0] * OBS_SPEED_SCALE - info["vx"])
    assert abs(np.std(errors) / sigma - 1.0) < 5 * math.sqrt(0.5 / len(errors))


def test_ranged_noise_bounds_are_refused_naming_them():
    for value, match in [((0.3, 0.1), "ObservationNoise.vx: low > high"), ((-0.1, 0.2), "ObservationNoise.vx"),
                         ([0.1], "ObservationNoise range is a \\(low, high\\) pair"),
                         ((0.1, 0.2, 0.3), "ObservationNoise range is a \\(low, high\\) pair"),
                         (ParameterRange(0.1, 0.2, "log"), "ObservationNoise ranges are uniform")]:
        with pytest.raises(ValueError, match=match):
            ObservationNoise(vx=value)
    assert ObservationNoise(vx=(0.2, 0.2)) == ObservationNoise(vx=0.2)
    assert ObservationNoise(vx=[0.1, 0.2]) == ObservationNoise(vx=(0.1, 0.2))  # as JSON gives a pair back
    assert ObservationNoise(heading_error=(0.0, 0.01)).any and not ObservationNoise().any


# --- the checkers with every option on --------------------------------------------------

@pytest.mark.parametrize("env_id", ["BicyclePlanarNonlinear-v0"])
def test_both_checkers_pass_with_every_option_on(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for checker, kwargs in ((check_env, {}), (sb3_check_env, {"warn": True})):
        env = gym.make(env_id, **EVERYTHING).unwrapped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            checker(env, **kwargs)
        assert checker_warnings(caught) == []


def test_native_vector_env_spaces_and_vehicles_with_a_distribution():
    envs = gym.make_vec("BicyclePlanarNonlinear-v0", 130, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.NEXT_STEP, **EVERYTHING)
    obs, _ = envs.reset(seed=0)
    assert envs.single_observation_space.shape == (N_OBS_FIXED + 10 + N_CONTEXT,)
    assert envs.observation_space.contains(obs)
    vehicles = envs.unwrapped.vehicles
    assert len(set(vehicles)) == 130 and envs.unwrapped.params == vehicles
    mu = obs[:, -N_CONTEXT + CONTEXT_NAMES.index("mu")]
    assert np.allclose(mu, [2 * v.mu / 1.5 - 1 for v in vehicles], atol=1e-6)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP], ids=lambda m: m.name)
def test_parallel_kernel_equals_serial_with_every_option_and_given_vehicles(mode):
    """The options' paths through the parallel kernel (numba's parfor lowering has
    dropped writes there before): enough envs for it, vehicles drawn and given by a
    reset option, a friction profile, ranged noise and actuators, autoresets."""
    from bicycle_env.envs import vector_env
    from bicycle_env.vehicle.friction import FrictionProfile

    n = vector_env.PARALLEL_MIN_ENVS + 3
    options = dict(EVERYTHING, friction_profile=FrictionProfile(((20.0, 60.0, 0.2),)))
    make = lambda parallel: gym.make_vec("BicyclePlanarNonlinear-v0", n, vectorization_mode="vector_entry_point",  # noqa: E731
                                         autoreset_mode=mode, parallel=parallel, max_episode_steps=40, **options)
    parallel, serial = make(True), make(False)
    assert parallel.unwrapped.parallel and not serial.unwrapped.parallel
    bus = bicycle_env.vehicle.presets.preset("bus_front_unit")
    rng = np.random.default_rng(2)
    for k, reset_options in enumerate([None, {"params": bus}]):
        assert data_equivalence(parallel.reset(seed=5 + k, options=reset_options),
                                serial.reset(seed=5 + k, options=reset_options), exact=True)
        if reset_options:
            assert parallel.unwrapped.vehicles == (bus,) * n
        for step in range(60):
            actions = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
            assert data_equivalence(parallel.step(actions), serial.step(actions), exact=True), (k, step)
        # after the autoresets (40-step episodes) every sub-env drew its own vehicle again
        assert parallel.unwrapped.vehicles == serial.unwrapped.vehicles
        assert bus not in parallel.unwrapped.vehicles


def test_ranged_actuators_and_noise_survive_the_spec_json_round_trip():
    from gymnasium.envs.registration import EnvSpec

    env = gym.make("BicyclePlanarNonlinear-v0", actuators=ACTUATORS, observation_noise=NOISE)
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.task.actuators == ACTUATORS and again.unwrapped.task.observation_noise == NOISE
    assert data_equivalence(env.reset(seed=3), again.reset(seed=3), exact=True)


def test_actuators_from_values_round_trip_by_name():
    """Actuators.from_values reads ACTUATOR_NAMES in order (the kernels' layout), the
    integer ones as int; a value list of the wrong length is refused."""
    from bicycle_env.vehicle.actuators import ACTUATOR_NAMES, INTEGER_ACTUATORS
    fixed = Actuators(steer_rate_limit=0.5, steer_lag=0.1, torque_lag=0.2, delay_steps=2)
    again = Actuators.from_values([float(fixed.bounds(name)[0]) for name in ACTUATOR_NAMES])
    assert again == fixed and all(type(getattr(again, name)) is int for name in INTEGER_ACTUATORS)
    with pytest.raises(ValueError):
        Actuators.from_values([0.5, 0.1, 0.2])


@pytest.mark.parametrize("road", ["random", "double_lane_change"])
def test_the_single_env_resets_by_the_shared_draw_sequence(road):
    """The single env's reset is lane_keeping.draw_episode (the vector env's too) run on
    the episode key of its np_random: the same road knots, vehicle, start, actuators and
    noise deviations as a direct call, and nothing drawn in Python besides."""
    from gymnasium.utils import seeding

    from bicycle_env.common.episode_rng import draw_episode_key, new_stream
    from bicycle_env.core.lane_keeping import episode_draw_kernel
    from bicycle_env.core.layouts import START, START_ACTUATORS, START_NOISE, START_SIZE
    from bicycle_env.vehicle.actuators import N_ACTUATORS, N_NOISY, NOISY_QUANTITIES
    from bicycle_env.vehicle.params import N_FIELDS
    distribution = VehicleDistribution(vehicles=("report", "bmw_320i"), mu=(0.5, 1.0))
    env = BicyclePlanarEnv(tire="nonlinear", road=road, params=distribution, random_start=False,
                           actuators=Actuators(steer_lag=(0.05, 0.2), delay_steps=(0, 3)),
                           observation_noise=ObservationNoise(vx=(0.0, 0.2), yaw_rate=0.01))
    env.reset(seed=11)
    task = env.task
    roads = task.road_stack(1, task.fixed_road())
    state, fields, params = np.zeros(START_SIZE), np.zeros(N_FIELDS), np.zeros(len(env.params.to_array()))
    generator, _ = seeding.np_random(11)
    assert not task.lane_table
    draw_episode_on_profiles = episode_draw_kernel(False, task.kernel_features)
    draw_episode_on_profiles(new_stream(draw_episode_key(generator)), task.reset_config(task.fixed_road()),
                             task.task_array(None), roads, 0, distribution.as_array(), fields, params, True, state)
    if road == "random":
        n = roads.n_knots[0]
        assert np.array_equal(env.road.knot_s, roads.profiles[0, 0, :n])
        assert np.array_equal(env.road.knot_curvature, roads.profiles[0, 1, :n])
    assert env.unwrapped.params == VehicleParams(*fields)
    assert np.array_equal(env.state, state[:START.applied_steer][:6])
    assert env.episode_actuators == Actuators.from_values(state[START_ACTUATORS:START_ACTUATORS + N_ACTUATORS])
    noise = env.episode_observation_noise
    assert [getattr(noise, name) for name in NOISY_QUANTITIES] == list(state[START_NOISE:START_NOISE + N_NOISY])
