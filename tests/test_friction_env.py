"""A friction profile in the envs: the tires read the profile's mu at the start of
each control period (its base, or each drawn vehicle's own mu), the nonlinear
tire's lateral force stays within mu Fz on a patch (the closed form of its peak),
one grip everywhere equals a vehicle of that mu, native equals sync, the checkers
pass, and what cannot work is refused."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import bicycle_env
from bicycle_env import Road, VehicleParams
from bicycle_env.vehicle.distributions import ParameterRange, VehicleDistribution
from bicycle_env.vehicle.friction import FrictionProfile, mu_preset

sys.path.insert(0, str(Path(__file__).resolve().parent))
from checker_warnings import checker_warnings  # noqa: E402
from test_vector_env import assert_same_run, make_pair  # noqa: E402

NONLINEAR = "BicyclePlanarNonlinear-v0"
#: Wet asphalt from 60 m, an ice patch at 120-180 m touching snow to 220 m, a dry
#: stretch from 400 m; the vehicle's own mu elsewhere.
PATCHES = FrictionProfile(((60.0, 120.0, mu_preset("wet_asphalt").nominal), (120.0, 180.0, 0.1),
                           (180.0, 220.0, 0.2), (400.0, 1000.0, 0.85)))
GRIP_RANGE = VehicleDistribution(("report",), mu=ParameterRange(0.5, 1.1))


def _drive(env, steps, action=(0.0, 0.2), seed=0, options=None):
    """(infos, mu expected from the profile at each step's starting s) of ``steps``
    constant-action steps; the reset's info first."""
    obs, info = env.reset(seed=seed, options=options)
    profile = env.unwrapped.task.friction_profile or FrictionProfile()
    vehicle_mu = env.unwrapped.params.mu
    infos, expected = [info], [profile.mu_at(info["s"], vehicle_mu)]
    for _ in range(steps):
        s_before = infos[-1]["s"]
        obs, reward, terminated, truncated, info = env.step(np.array(action))
        infos.append(info)
        expected.append(profile.mu_at(s_before, vehicle_mu))
        if terminated or truncated:
            break
    return infos, expected


def test_the_tires_take_the_profiles_mu_at_the_start_of_each_period():
    env = gym.make(NONLINEAR, road="straight", params=GRIP_RANGE, friction_profile=PATCHES)
    for seed in (0, 1):
        # on the centreline, heading along it: straight ahead stays on the road
        infos, expected = _drive(env, 600, seed=seed, options={"state": {"vx": 20.0}})
        seen = np.array([info["mu"] for info in infos])
        np.testing.assert_array_equal(seen, expected)
        # every interval was driven through, the drawn vehicle's own mu included
        assert {0.6, 0.1, 0.2, 0.85, env.unwrapped.params.mu} <= set(seen.tolist())
        assert infos[-1]["s"] > 400.0


def test_without_a_profile_the_tires_have_the_vehicles_mu():
    env = gym.make(NONLINEAR, params=GRIP_RANGE)
    empty = gym.make(NONLINEAR, road="straight", params=GRIP_RANGE, friction_profile=FrictionProfile())
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert info["mu"] == env.unwrapped.params.mu
        infos, _ = _drive(empty, 5, seed=seed)
        assert all(i["mu"] == empty.unwrapped.params.mu for i in infos)  # an empty profile: the vehicle's


def test_lateral_force_is_bounded_by_mu_fz_on_a_patch_and_not_beyond_it():
    """Full steer at 20 m/s: on the ice patch each axle's force is within its closed-
    form peak mu Fz (the tire's A = mu Fz), and on the dry road before it the front
    force is far beyond that bound, so the bound is the patch's doing."""
    params = VehicleParams()
    ice = FrictionProfile(((8.0, 400.0, 0.1),))
    # a lane wide enough, and a sideslip limit loose enough, for the slide on the ice
    env = gym.make(NONLINEAR, road="straight", params=params, friction_profile=ice, lane_width=200.0,
                   max_sideslip=3.0)
    infos, expected = _drive(env, 60, action=(0.3, 0.0), options={"state": {"vx": 20.0}})
    on_ice = [info for info, mu in zip(infos, expected) if mu == 0.1]
    dry = [info for info, mu in zip(infos, expected) if mu == params.mu]
    assert len(on_ice) >= 5 and len(dry) >= 5
    fz_front, fz_rear = params.static_load_front, params.static_load_rear
    for info in on_ice:
        assert abs(info["fy_front"]) <= 0.1 * fz_front * (1 + 1e-12)
        assert abs(info["fy_rear"]) <= 0.1 * fz_rear * (1 + 1e-12)
    assert max(abs(info["fy_front"]) for info in dry[1:]) > 3 * 0.1 * fz_front


@pytest.mark.parametrize("profile", [FrictionProfile(base_mu=0.4), FrictionProfile(((0.0, 1e7, 0.4),))],
                         ids=["base", "one-patch"])
def test_one_grip_everywhere_equals_a_vehicle_of_that_mu(profile):
    """The same run, bit for bit, whether mu = 0.4 comes from the profile or from
    the vehicle, on a bend tight enough at 22 m/s for low grip to bite."""
    road = Road.circle(80.0, 600.0)
    low_grip = VehicleParams(mu=0.4)
    with_profile = gym.make(NONLINEAR, road=road, target_speed=22.0, friction_profile=profile)
    with_vehicle = gym.make(NONLINEAR, road=road, target_speed=22.0, params=low_grip)
    a, _ = _drive(with_profile, 200, action=(0.6, 0.1), seed=4)
    b, _ = _drive(with_vehicle, 200, action=(0.6, 0.1), seed=4)
    assert len(a) == len(b) > 10
    for info_a, info_b in zip(a, b):
        assert info_a == info_b
    # and mu = 0.4 changed the run: the dry vehicle's differs
    dry, _ = _drive(gym.make(NONLINEAR, road=road, target_speed=22.0), 200, action=(0.6, 0.1), seed=4)
    assert [i["y"] for i in dry[:10]] != [i["y"] for i in a[:10]]


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP], ids=lambda m: m.name)
@pytest.mark.parametrize("kwargs", [
    {"road": "random"},
    {"road": [Road.circle(100.0, 700.0), Road.straight(900.0)], "random_start": True},
], ids=["random-roads", "road-set"])
def test_native_matches_sync_with_a_friction_profile(kwargs, mode):
    sync, native = make_pair(NONLINEAR, 4, mode, max_episode_steps=80, params=GRIP_RANGE,
                             friction_profile=PATCHES, **kwargs)
    terminations, truncations = assert_same_run(sync, native, steps=240, seed=5, scale=1.0)
    assert terminations + truncations >= 4


def test_both_checkers_pass_with_a_friction_profile():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for checker, kwargs in ((check_env, {}), (sb3_check_env, {"warn": True})):
        env = gym.make(NONLINEAR, params=GRIP_RANGE, friction_profile=PATCHES).unwrapped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            checker(env, **kwargs)
        assert checker_warnings(caught) == []


def test_a_profile_is_refused_where_it_cannot_work():
    with pytest.raises(ValueError, match="linear tire, which has no grip limit"):
        gym.make("BicyclePlanar-v0", friction_profile=PATCHES)
    with pytest.raises(ValueError, match="needs a road, not road=None"):
        gym.make(NONLINEAR, road=None, friction_profile=PATCHES)
    with pytest.raises(ValueError, match="friction_profile must be a FrictionProfile, a mapping of its fields, or None, got tuple"):
        gym.make(NONLINEAR, friction_profile=((0.0, 10.0, 0.3),))
    with pytest.raises(ValueError, match="friction_profile must be a FrictionProfile"):
        gym.make_vec(NONLINEAR, 2, vectorization_mode="vector_entry_point", friction_profile="ice")


def test_a_patch_beyond_every_road_is_refused():
    """A patch that starts at or past the end of the longest road (an open road's end,
    a circuit's lap) is never driven on: refused, naming it. One that reaches past the
    end is accepted."""
    beyond = FrictionProfile(((10.0, 20.0, 0.3), (150.0, 400.0, 0.2)))
    straddling = FrictionProfile(((90.0, 400.0, 0.2),))
    short, long_ = Road.straight(100.0), Road.straight(160.0)
    with pytest.raises(ValueError, match=r"patch 1 starts at s = 150 m, .* longest road \(100 m\)"):
        gym.make(NONLINEAR, road=short, friction_profile=beyond)
    gym.make(NONLINEAR, road=short, friction_profile=straddling)
    gym.make(NONLINEAR, road=[short, long_], friction_profile=beyond)  # the long road reaches it
    with pytest.raises(ValueError, match=r"patch 1 starts at s = 150 m, .* road_length \(120 m\)"):
        gym.make_vec(NONLINEAR, 2, vectorization_mode="vector_entry_point", road="random", road_length=120.0,
                     friction_profile=beyond)
    norisring = Road.from_track_csv(Path(bicycle_env.__file__).parent / "data" / "tracks" / "Norisring.csv")
    assert norisring.closed
    lap = norisring.length
    gym.make(NONLINEAR, road=norisring, friction_profile=FrictionProfile(((lap - 5.0, lap + 5.0, 0.2),)))
    with pytest.raises(ValueError, match="never be driven on"):
        gym.make(NONLINEAR, road=norisring, friction_profile=FrictionProfile(((lap, lap + 10.0, 0.2),)))


def test_a_profile_survives_pickling_and_the_task_spec():
    import pickle

    env = gym.make(NONLINEAR, road="straight", friction_profile=PATCHES)
    env.reset(seed=2)
    for _ in range(60):
        env.step(np.array([0.0, 0.3]))
    twin = pickle.loads(pickle.dumps(env))
    again = bicycle_env.BicyclePlanarEnv.from_task(env.unwrapped.task)
    again.reset(seed=2)
    for _ in range(60):
        again.step(np.array([0.0, 0.3]))
    seen = set()
    for _ in range(60):
        a, b, c = (e.step(np.array([0.0, 0.3])) for e in (env, twin, again))
        assert a[4] == b[4] == c[4]
        seen.add(a[4]["mu"])
    assert 0.6 in seen  # the wet stretch was driven on


def test_a_profile_survives_the_spec_json_round_trip():
    from gymnasium.envs.registration import EnvSpec

    env = gym.make(NONLINEAR, road="straight", friction_profile=PATCHES)
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.task.friction_profile == PATCHES
    with pytest.raises(ValueError, match="unknown FrictionProfile field"):
        gym.make(NONLINEAR, friction_profile={"patches": [], "mu": 0.3})


def test_the_context_shows_the_vehicles_mu_on_a_patch():
    """With context_obs, the mu entry is the vehicle's own (the table's), also on the
    ice, while the tires have the ice's."""
    from bicycle_env.core.layouts import CONTEXT_NAMES, CONTEXT_RANGES, N_CONTEXT

    env = gym.make(NONLINEAR, road="straight", params=GRIP_RANGE, friction_profile=PATCHES, context_obs=True)
    obs, info = env.reset(seed=4, options={"state": {"vx": 20.0}})
    low, high = CONTEXT_RANGES["mu"]
    k = CONTEXT_NAMES.index("mu") - N_CONTEXT
    expected = np.float32(2 * (env.unwrapped.params.mu - low) / (high - low) - 1)
    seen = set()
    for _ in range(200):
        obs, _, terminated, _, info = env.step(np.array([0.0, 0.2]))
        assert obs[k] == expected and not terminated
        seen.add(info["mu"])
    assert {0.6, 0.1, 0.2} <= seen
