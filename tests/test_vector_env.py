"""The native vector env (bicycle_env.envs.vector_env) against Gymnasium's SyncVectorEnv of
single envs: exact equivalence (autoresets included), autoreset semantics in both
modes, truncation, spaces, seeding, and refusal of bad actions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.utils.env_match import check_environments_match
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import bicycle_env
from bicycle_env import INFO_KEYS, BicyclePlanarEnv, BicyclePlanarVectorEnv
from bicycle_env.envs import vector_env

IDS = ("BicyclePlanar-v0", "BicyclePlanarNonlinear-v0")
MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
#: Random actions in the full box crash (off lane, spin) within a few dozen steps, so
#: a few hundred steps see many autoresets.
CRASH_SCALE = 1.0
#: Small random actions rarely leave the lane within a short episode.
GENTLE_SCALE = 0.05


def make_pair(env_id, num_envs, mode, **kwargs):
    """(sync of gym.make envs, native) vector envs of the same id and arguments."""
    sync = gym.make_vec(env_id, num_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **kwargs)
    native = gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point",
                          autoreset_mode=mode, **kwargs)
    return sync, native


def random_actions(rng, num_envs, n_action, scale, dtype=np.float32):
    return rng.uniform(-scale, scale, (num_envs, n_action)).astype(dtype)


def assert_same_run(sync, native, steps, seed, scale, action_seed=0):
    """Step both with the same actions; every returned item (obs, rewards,
    terminations, truncations and the whole info dict, final_obs/final_info
    included) must be identical. Returns (terminations, truncations) counted."""
    reset_sync, reset_native = sync.reset(seed=seed), native.reset(seed=seed)
    assert data_equivalence(reset_sync, reset_native, exact=True)
    rng = np.random.default_rng(action_seed)
    n_action = native.single_action_space.shape[0]
    terminations = truncations = 0
    for step in range(steps):
        actions = random_actions(rng, native.num_envs, n_action, scale)
        out_sync, out_native = sync.step(actions), native.step(actions)
        assert data_equivalence(out_sync, out_native, exact=True), f"step {step} differs"
        terminations += int(out_sync[2].sum())
        truncations += int(out_sync[3].sum())
    return terminations, truncations


# --- exact equivalence with SyncVectorEnv ------------------------------------------------

@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("env_id", IDS)
def test_matches_sync_with_autoresets(env_id, mode):
    sync, native = make_pair(env_id, 4, mode)
    terminations, _ = assert_same_run(sync, native, steps=300, seed=11, scale=CRASH_SCALE)
    assert terminations >= 10, "the run should exercise autoreset"
    # A reset without a seed goes on with each sub-env's own stream, as sync's does.
    assert data_equivalence(sync.reset(), native.reset(), exact=True)
    assert data_equivalence(sync.step(np.zeros((4, 2), np.float32)),
                            native.step(np.zeros((4, 2), np.float32)), exact=True)


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("kwargs", [
    {"road": "straight"},
    {"road": "double_lane_change"},
    {"road": "circle"},
    {"road": None},
    {"full_inputs": True},
    {"tire": "nonlinear", "slip": "exact", "substeps": 6},
], ids=lambda k: ",".join(f"{a}={b}" for a, b in k.items()))
def test_matches_sync_on_other_roads_and_inputs(kwargs, mode):
    # Short episodes, so that truncation and its autoreset are compared too.
    sync, native = make_pair("BicyclePlanar-v0", 3, mode, max_episode_steps=40, **kwargs)
    terminations, truncations = assert_same_run(sync, native, steps=150, seed=5, scale=0.3)
    assert terminations + truncations > 0


# --- a different vehicle in every sub-env ------------------------------------------

#: Vehicles far apart: light and stiff, the report's, heavy and oversteering at low
#: friction, and a long wheelbase with a small shape factor.
VEHICLES = (
    bicycle_env.VehicleParams(mass=1500.0, yaw_inertia=2500.0, a=1.1, b=1.4, cornering_stiffness_front=60000.0,
                              cornering_stiffness_rear=80000.0, mu=1.2),
    bicycle_env.VehicleParams(),
    bicycle_env.VehicleParams(mass=5000.0, yaw_inertia=15000.0, a=2.2, b=1.0,
                              cornering_stiffness_front=150000.0, cornering_stiffness_rear=120000.0,
                              mu=0.5),
    bicycle_env.VehicleParams(a=1.9, b=1.9, shape_factor=1.2, wheel_radius_front=0.36),
)


def make_per_vehicle_pair(env_id, mode, vehicles=VEHICLES, **kwargs):
    """(SyncVectorEnv of gym.make(env_id, params=vehicles[i]), native with params=vehicles)."""
    sync = gym.vector.SyncVectorEnv(
        [lambda p=p: gym.make(env_id, params=p, **kwargs) for p in vehicles], autoreset_mode=mode)
    native = gym.make_vec(env_id, len(vehicles), vectorization_mode="vector_entry_point",
                          autoreset_mode=mode, params=list(vehicles), **kwargs)
    return sync, native


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("road", ["random", "straight", "double_lane_change"])
@pytest.mark.parametrize("env_id", IDS)
def test_per_vehicle_params_match_sync_of_single_envs(env_id, road, mode):
    """params=[p0, p1, ...] gives sub-env i the vehicle p_i: step for step the
    SyncVectorEnv of gym.make(env_id, params=p_i), whole step tuples compared."""
    sync, native = make_per_vehicle_pair(env_id, mode, road=road)
    terminations, _ = assert_same_run(sync, native, steps=200, seed=5, scale=CRASH_SCALE)
    assert terminations >= 4, "the run should exercise autoreset"
    # the vehicles do differ: the same gentle actions give different yaw rates
    _, native_shared = make_per_vehicle_pair(env_id, mode, vehicles=(VEHICLES[1],) * 4, road=road)
    native.reset(seed=5)
    native_shared.reset(seed=5)
    actions = np.full((4, 2), 0.3, np.float32)
    for _ in range(5):
        info, shared_info = native.step(actions)[4], native_shared.step(actions)[4]
    assert np.array_equal(info["yaw_rate"][1], shared_info["yaw_rate"][1])
    assert not np.any(info["yaw_rate"][[0, 2, 3]] == shared_info["yaw_rate"][[0, 2, 3]])


def test_per_vehicle_params_in_blocks_of_64_match_one_vehicle_at_a_time():
    """A batch of 150 different vehicles (two full blocks and a remainder): each row
    must come out as the native env gives that vehicle alone."""
    rng = np.random.default_rng(3)
    vehicles = [bicycle_env.VehicleParams(mass=m, yaw_inertia=2.0 * m, mu=mu)
                for m, mu in zip(rng.uniform(2500.0, 5000.0, 150), rng.uniform(0.4, 1.2, 150))]
    batched = BicyclePlanarVectorEnv(num_envs=150, params=vehicles, road="circle")
    alone = [BicyclePlanarVectorEnv(num_envs=1, params=p, road="circle") for p in vehicles]
    obs, _ = batched.reset(seed=2)
    for i, env in enumerate(alone):
        env.reset(seed=2 + i)
    for _ in range(30):
        actions = rng.uniform(-0.5, 0.5, (150, 2)).astype(np.float32)
        obs, reward, terminated, truncated, info = batched.step(actions)
        for i, env in enumerate(alone):
            o, r, te, tr, inf = env.step(actions[i:i + 1])
            assert np.array_equal(o[0], obs[i]) and r[0] == reward[i] and te[0] == terminated[i]
            assert all(inf[k][0] == info[k][i] for k in INFO_KEYS)


def test_shape_factor_two_gives_the_same_bits_in_every_block():
    """The nonlinear tire at B = 2 has its own loops for blocks whose vehicles all have
    B = 2 (tires module docstring). The report's vehicle in such a block (alone, or
    beside another B = 2 vehicle) and in a block mixed with a B = 1.35 preset must
    give the same bits, for every info value, with both slip models. At mu 0.3 full
    torque exceeds mu Fz, so the drive force's grip limit is exercised too."""
    report = bicycle_env.VehicleParams(mu=0.3)
    bmw = bicycle_env.vehicle.presets.preset("bmw_320i").replace(mu=0.3)
    assert report.shape_factor == 2.0 and bmw.shape_factor != 2.0
    for slip in ("small_angle", "exact"):
        runs = []
        for vehicles in ((report, report.replace(mass=1.2 * report.mass)), (report, bmw), (report,)):
            env = BicyclePlanarVectorEnv(num_envs=len(vehicles), params=list(vehicles), tire="nonlinear",
                                         slip=slip, road="circle")
            env.reset(seed=4)
            steps = []
            for action in np.random.default_rng(0).uniform(-1.0, 1.0, (60, 2)).astype(np.float32):
                obs, reward, _, _, info = env.step(np.tile(action, (len(vehicles), 1)))
                steps.append((obs[0].copy(), reward[0], {k: info[k][0] for k in INFO_KEYS}))
            runs.append(steps)
        for other in runs[1:]:
            for (obs, reward, info), (obs_o, reward_o, info_o) in zip(runs[0], other):
                assert np.array_equal(obs, obs_o) and reward == reward_o
                assert all(info[k] == info_o[k] or (info[k] != info[k] and info_o[k] != info_o[k])
                           for k in INFO_KEYS)


def test_per_vehicle_params_are_checked_and_reported():
    with pytest.raises(ValueError, match="one per sub-env"):
        BicyclePlanarVectorEnv(num_envs=3, params=VEHICLES[:2])
    with pytest.raises(TypeError, match=r"params\[1\]"):
        BicyclePlanarVectorEnv(num_envs=2, params=[VEHICLES[0], "car"])
    # a vehicle too stiff for the RK4 step is refused, naming its row
    stiff = bicycle_env.VehicleParams(mass=300.0, yaw_inertia=100.0, cornering_stiffness_front=3e5,
                                      cornering_stiffness_rear=3e5)
    with pytest.raises(ValueError, match=r"params\[1\]: substeps=4 is too few"):
        BicyclePlanarVectorEnv(num_envs=2, params=[VEHICLES[0], stiff], substeps=4)
    envs = BicyclePlanarVectorEnv(num_envs=4, params=VEHICLES)
    assert envs.vehicles == VEHICLES and envs.params == VEHICLES
    shared = BicyclePlanarVectorEnv(num_envs=2, params=VEHICLES[0])
    assert shared.params == VEHICLES[0] and shared.vehicles == (VEHICLES[0],) * 2


def test_envs_from_one_task_spec_run_alike():
    """A LaneKeepingSpec makes both envs (from_task), and a spec that another env holds
    gives the same episodes; a bad spec argument is refused by the spec itself."""
    task = bicycle_env.LaneKeepingSpec(tire="nonlinear", road="circle", target_speed=15.0)
    single = BicyclePlanarEnv.from_task(task)
    assert single.task == task
    native = BicyclePlanarVectorEnv.from_task(single.task, num_envs=2, vehicles=VEHICLES[:2])
    assert native.task == task.replace(params=VEHICLES[0]) and native.vehicles == VEHICLES[:2]
    twin = BicyclePlanarEnv.from_task(task.replace(params=VEHICLES[1]))
    obs, _ = native.reset(seed=[4, 7])
    assert np.array_equal(twin.reset(seed=7)[0], obs[1])
    for _ in range(20):
        obs = native.step(np.full((2, 2), 0.2, np.float32))[0]
        assert np.array_equal(twin.step(np.full(2, 0.2, np.float32))[0], obs[1])
    with pytest.raises(ValueError, match="target_speed"):
        task.replace(target_speed=-1.0)
    with pytest.raises(TypeError, match="LaneKeepingSpec"):
        BicyclePlanarEnv.from_task({"tire": "linear"})


def test_reward_terms_in_info_add_up_to_the_reward():
    """info carries each reward term (MuJoCo v5 style); they sum to the reward, in the
    single env and the vector env alike (the vector env's equality with sync is above)."""
    env = gym.make("BicyclePlanar-v0")
    _, info = env.reset(seed=3)
    assert all(info[k] == 0.0 for k in bicycle_env.core.layouts.REWARD_TERMS)
    rng = np.random.default_rng(0)
    weights = env.unwrapped.task.reward_weights
    for _ in range(50):
        _, reward, terminated, truncated, info = env.step(rng.uniform(-0.2, 0.2, 2).astype(np.float32))
        terms = [info[k] for k in bicycle_env.core.layouts.REWARD_TERMS]
        assert reward == pytest.approx(sum(terms), abs=1e-15)
        assert 0.0 <= terms[0] <= 1.0
        assert all(-w <= t <= 0.0 for t, w in zip(terms[1:], (weights.heading, weights.speed,
                                                               weights.steer_rate, weights.torque)))
        if terminated or truncated:
            break
    # the torque term is exactly -w torque_cmd^2 for the command in the box
    env.reset(seed=3)
    info = env.step(np.array([0.0, 0.5], np.float32))[4]
    assert info["reward_torque"] == -weights.torque * 0.5 * 0.5


def test_matches_sync_with_float64_and_integer_actions():
    sync, native = make_pair("BicyclePlanar-v0", 2, AutoresetMode.NEXT_STEP)
    assert data_equivalence(sync.reset(seed=1), native.reset(seed=1), exact=True)
    for actions in (np.full((2, 2), 0.1), np.array([[0, 1], [1, 0]]), [[0.2, 0.0], [-0.2, 0.5]]):
        assert data_equivalence(sync.step(actions), native.step(actions), exact=True)


class _SubEnv(gym.Env):
    """Sub-env 0 of a one-env native vector env, seen as a single gym.Env, so that
    Gymnasium's own check_environments_match can compare it with gym.make."""

    def __init__(self, env_id, **kwargs):
        self.vec = gym.make_vec(env_id, 1, vectorization_mode="vector_entry_point",
                                autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        self.action_space = self.vec.single_action_space
        self.observation_space = self.vec.single_observation_space
        self.render_mode = None

    @staticmethod
    def _info(batched):
        info = {key: batched[key][0] for key in INFO_KEYS}
        info["termination_code"] = batched["termination_code"][0]
        if "termination_reason" in batched:  # numeric_info=False
            info["termination_reason"] = str(batched["termination_reason"][0])
        return info

    def reset(self, *, seed=None, options=None):
        obs, info = self.vec.reset(seed=seed)
        return obs[0], self._info(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.vec.step(np.asarray(action)[None])
        if terminated[0] or truncated[0]:  # report the final step, as a single env does
            return info["final_obs"][0], float(reward[0]), True if terminated[0] else False, \
                bool(truncated[0]), self._info(info["final_info"])
        return obs[0], float(reward[0]), False, False, self._info(info)


@pytest.mark.parametrize("env_id", IDS)
def test_check_environments_match(env_id):
    check_environments_match(gym.make(env_id), _SubEnv(env_id), num_steps=300, seed=3,
                             info_comparison="equivalence")


# --- autoreset -----------------------------------------------------------------------

def _first_termination(native, rng, n_action, max_steps=200):
    """Step with crash-prone actions until some sub-env terminates; returns
    (step index, row, actions so far, last step's output)."""
    history = []
    for step in range(max_steps):
        actions = random_actions(rng, native.num_envs, n_action, CRASH_SCALE)
        history.append(actions)
        out = native.step(actions)
        if out[2].any():
            return step, int(np.flatnonzero(out[2])[0]), history, out
    raise AssertionError("no sub-env terminated")


def _replay_single(env_id, seed, actions, **kwargs):
    """A single env seeded ``seed``: the last step's output after ``actions``, and
    the observation of the reset that follows."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=seed)
    for action in actions:
        out = env.step(action)
    return out, env.reset()[0]


def test_next_step_autoreset():
    native = gym.make_vec("BicyclePlanar-v0", 4, vectorization_mode="vector_entry_point")
    native.reset(seed=21)
    step, row, history, (obs, rewards, terminated, truncated, info) = _first_termination(
        native, np.random.default_rng(2), 2)
    single_out, single_reset_obs = _replay_single("BicyclePlanar-v0", 21 + row, [a[row] for a in history])
    assert single_out[2] and np.array_equal(obs[row], single_out[0])
    assert info["termination_code"][row] == single_out[4]["termination_code"] != 0
    assert "final_obs" not in info
    # The next step resets that row and ignores its action (a NaN there is accepted).
    actions = np.zeros((4, 2), np.float32)
    actions[row] = np.nan
    obs, rewards, terminated, truncated, info = native.step(actions)
    assert rewards[row] == 0.0 and not terminated[row] and not truncated[row]
    assert np.array_equal(obs[row], single_reset_obs)
    assert info["termination_code"][row] == 0 and info["s"][row] == 0.0
    # ... and the row is stepped again after that: the NaN is refused now.
    with pytest.raises(ValueError, match=rf"actions\[{row}\]"):
        native.step(actions)


@pytest.mark.parametrize("numeric_info", [True, False])
def test_same_step_autoreset(numeric_info):
    native = gym.make_vec("BicyclePlanar-v0", 4, vectorization_mode="vector_entry_point",
                          autoreset_mode="same_step", numeric_info=numeric_info)
    assert native.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    native.reset(seed=21)
    step, row, history, (obs, rewards, terminated, truncated, info) = _first_termination(
        native, np.random.default_rng(2), 2)
    single_out, single_reset_obs = _replay_single("BicyclePlanar-v0", 21 + row, [a[row] for a in history],
                                                  numeric_info=numeric_info)
    done = terminated | truncated
    assert np.array_equal(info["_final_obs"], done) and np.array_equal(info["_final_info"], done)
    assert np.array_equal(info["final_obs"][row], single_out[0])
    assert rewards[row] == single_out[1]
    assert info["final_info"]["termination_code"][row] == single_out[4]["termination_code"] != 0
    for key in INFO_KEYS:
        assert info["final_info"][key][row] == single_out[4][key]
    for i in np.flatnonzero(~done):
        assert info["final_obs"][i] is None and info["final_info"]["termination_code"][i] == 0
    # The returned observation and info are the new episode's.
    assert np.array_equal(obs[row], single_reset_obs)
    assert info["termination_code"][row] == 0 and info["s"][row] == 0.0
    if numeric_info:
        assert "termination_reason" not in info and "termination_reason" not in info["final_info"]
    else:  # the opt-in string, laid out as SyncVectorEnv lays it out: None where no info
        final_reasons = info["final_info"]["termination_reason"]
        assert final_reasons[row] == single_out[4]["termination_reason"] != ""
        assert all(final_reasons[i] is None for i in np.flatnonzero(~done))
        assert info["termination_reason"][row] == ""


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_truncation_at_max_episode_steps(mode):
    steps = 20
    native = gym.make_vec("BicyclePlanar-v0", 3, vectorization_mode="vector_entry_point",
                          max_episode_steps=steps, road=None, autoreset_mode=mode)
    assert native.max_episode_steps == steps
    start_obs, _ = native.reset(seed=0)
    # Some throttle and steer, so that the state moves away from the start.
    actions = np.tile(np.array([0.05, 0.2], np.float32), (3, 1))
    for k in range(1, steps):
        _, _, terminated, truncated, _ = native.step(actions)
        assert not terminated.any() and not truncated.any(), k
    obs, rewards, terminated, truncated, info = native.step(actions)
    assert truncated.all() and not terminated.any()
    if mode == AutoresetMode.SAME_STEP:
        # Without a road the start is deterministic: the reset obs is the first one.
        assert np.array_equal(obs, start_obs)
        assert all(not np.array_equal(final, start_obs[0]) for final in info["final_obs"])
        assert info["_final_info"].all()
        first_of_next = 1
    else:
        assert not np.array_equal(obs, start_obs)
        obs, rewards, terminated, truncated, _ = native.step(actions)  # the reset step
        assert np.array_equal(obs, start_obs) and not truncated.any() and (rewards == 0).all()
        first_of_next = 1
    # The step count restarts with the new episode.
    for k in range(first_of_next, steps):
        _, _, _, truncated, _ = native.step(actions)
        assert not truncated.any(), k
    assert native.step(actions)[3].all()


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_parallel_and_serial_kernels_agree(mode):
    # Enough vehicles that the full resets run the parallel reset kernel too.
    n = vector_env.PARALLEL_MIN_ENVS + 3
    make = lambda parallel: gym.make_vec("BicyclePlanar-v0", n, vectorization_mode="vector_entry_point",  # noqa: E731
                                         autoreset_mode=mode, parallel=parallel)
    parallel, serial = make(True), make(False)
    assert parallel.unwrapped.parallel and not serial.unwrapped.parallel
    assert data_equivalence(parallel.reset(seed=9), serial.reset(seed=9), exact=True)
    rng = np.random.default_rng(6)
    terminations = 0
    for step in range(80):
        actions = random_actions(rng, n, 2, CRASH_SCALE)
        out_parallel, out_serial = parallel.step(actions), serial.step(actions)
        assert data_equivalence(out_parallel, out_serial, exact=True), f"step {step}"
        terminations += int(out_parallel[2].sum())
    assert terminations > n
    # The default: serial below PARALLEL_MIN_ENVS, parallel from it.
    assert not gym.make_vec("BicyclePlanar-v0", n - 4, vectorization_mode="vector_entry_point").unwrapped.parallel
    assert gym.make_vec("BicyclePlanar-v0", n, vectorization_mode="vector_entry_point").unwrapped.parallel


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_road_of_is_the_road_of_this_episode(render_mode):
    """road_of(i) follows every reset of sub-env i (it once kept the first episode's
    random road when the env did not render): the road the single env draws from the
    same seed, knot for knot."""
    native = gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="vector_entry_point",
                          render_mode=render_mode).unwrapped
    single = gym.make("BicyclePlanar-v0").unwrapped
    for seed in (0, 1, 5):
        native.reset(seed=seed)
        for i in range(2):
            single.reset(seed=seed + i)
            road = native.road_of(i)
            assert np.array_equal(road.knot_s, single.road.knot_s)
            assert np.array_equal(road.knot_curvature, single.road.knot_curvature)
    if render_mode is not None:  # kept from frame to frame while rendering
        assert native.road_of(1) is native.road_of(1)


def test_registered_max_episode_steps():
    native = gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="vector_entry_point")
    assert native.max_episode_steps == bicycle_env.MAX_EPISODE_STEPS
    assert isinstance(native.unwrapped, BicyclePlanarVectorEnv)
    # The id's default vectorisation is the native one.
    assert isinstance(gym.make_vec("BicyclePlanarNonlinear-v0", 2).unwrapped, BicyclePlanarVectorEnv)


# --- spaces -------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [{}, {"full_inputs": True}, {"preview_distances": (0.0, 10.0)}])
def test_spaces(kwargs):
    n = 5
    native = gym.make_vec("BicyclePlanar-v0", n, vectorization_mode="vector_entry_point", **kwargs)
    single = gym.make("BicyclePlanar-v0", **kwargs)
    assert native.single_observation_space == single.observation_space
    assert native.single_action_space == single.action_space
    assert native.observation_space == batch_space(single.observation_space, n)
    assert native.action_space == batch_space(single.action_space, n)
    assert native.action_space.dtype == np.float32 and native.observation_space.dtype == np.float32
    assert native.action_space.shape == (n, 4 if kwargs.get("full_inputs") else 2)
    obs, info = native.reset(seed=0)
    assert obs.dtype == np.float32 and obs in native.observation_space
    native.action_space.seed(0)
    for _ in range(30):
        obs, rewards, terminated, truncated, info = native.step(native.action_space.sample())
        assert obs.dtype == np.float32 and obs.shape == native.observation_space.shape
        assert obs in native.observation_space
        assert rewards.dtype == np.float64 and rewards.shape == (n,)
        assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
        for key in INFO_KEYS:
            assert info[key].shape == (n,) and info[key].dtype == np.float64 and info["_" + key].all()


def test_returned_arrays_are_not_overwritten():
    native = gym.make_vec("BicyclePlanar-v0", 3, vectorization_mode="vector_entry_point")
    obs, info = native.reset(seed=0)
    kept = obs.copy(), info["vx"].copy()
    out = native.step(np.full((3, 2), 0.5, np.float32))
    native.step(np.full((3, 2), -0.5, np.float32))
    assert np.array_equal(obs, kept[0]) and np.array_equal(info["vx"], kept[1])
    assert not np.array_equal(out[0], obs)


# --- seeding --------------------------------------------------------------------------

def _run_native(num_envs, seed, actions, **kwargs):
    native = gym.make_vec("BicyclePlanar-v0", num_envs, vectorization_mode="vector_entry_point", **kwargs)
    outs = [native.reset(seed=seed)[0]]
    for a in actions:
        outs.append(native.step(a[:num_envs])[:4])
    return outs


def test_same_seed_same_run_and_different_seed_differs():
    actions = random_actions(np.random.default_rng(0), 4, 2, CRASH_SCALE)[None].repeat(60, 0)
    a, b, c = _run_native(4, 7, actions), _run_native(4, 7, actions), _run_native(4, 8, actions)
    assert data_equivalence(a, b, exact=True)
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_sub_env_results_do_not_depend_on_num_envs(mode):
    rng = np.random.default_rng(4)
    actions = [random_actions(rng, 7, 2, CRASH_SCALE) for _ in range(200)]
    small, large = _run_native(3, 100, actions, autoreset_mode=mode), _run_native(7, 100, actions,
                                                                                autoreset_mode=mode)
    assert np.array_equal(small[0], large[0][:3])
    for k, (s, l) in enumerate(zip(small[1:], large[1:])):
        for item_small, item_large in zip(s, l):
            assert np.array_equal(item_small, item_large[:3]), k
    assert sum(int(s[2].sum()) for s in small[1:]) > 5  # autoresets happened


def test_seed_list_and_none_entries():
    native = gym.make_vec("BicyclePlanar-v0", 3, vectorization_mode="vector_entry_point")
    obs_int, _ = native.reset(seed=10)
    obs_list, _ = native.reset(seed=[10, 11, 12])
    assert np.array_equal(obs_int, obs_list)
    # None keeps that sub-env's stream going: its next episode is not the seeded first one.
    obs_none, _ = native.reset(seed=[10, None, 12])
    assert np.array_equal(obs_none[[0, 2]], obs_int[[0, 2]]) and not np.array_equal(obs_none[1], obs_int[1])
    with pytest.raises(ValueError, match="seeds"):
        native.reset(seed=[1, 2])


# --- bad input ------------------------------------------------------------------------

@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_row_refused_and_nothing_changes(mode, bad):
    make = lambda: gym.make_vec("BicyclePlanar-v0", 4, vectorization_mode="vector_entry_point",  # noqa: E731
                                autoreset_mode=mode)
    native, twin = make(), make()
    native.reset(seed=3)
    twin.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = random_actions(rng, 4, 2, 0.2)
        native.step(a)
        twin.step(a)
    actions = random_actions(rng, 4, 2, 0.2)
    poisoned = actions.copy()
    poisoned[2, 1] = bad
    with pytest.raises(ValueError, match=r"actions\[2\] must be finite"):
        native.step(poisoned)
    # Nothing changed: the env goes on as its untouched twin, step for step, through
    # the episode ends and autoresets of the next 60 steps.
    for _ in range(60):
        assert data_equivalence(native.step(actions), twin.step(actions), exact=True)
        actions = random_actions(rng, 4, 2, 0.2)


@pytest.mark.parametrize("actions", [np.zeros((4, 3)), np.zeros((3, 2)), np.zeros(2), np.zeros((4, 2, 1)),
                                     [["a", "b"]] * 4, np.zeros((4, 2), dtype=object)])
def test_wrong_action_shape_or_type_refused(actions):
    make = lambda: gym.make_vec("BicyclePlanar-v0", 4, vectorization_mode="vector_entry_point")  # noqa: E731
    native, twin = make(), make()
    native.reset(seed=0)
    twin.reset(seed=0)
    if isinstance(actions, np.ndarray) and actions.dtype == object:
        actions[0, 0] = "x"
    with pytest.raises(ValueError, match="actions"):
        native.step(actions)
    good = random_actions(np.random.default_rng(1), 4, 2, 0.2)
    assert data_equivalence(native.step(good), twin.step(good), exact=True)


def test_step_before_reset_and_bad_arguments():
    native = gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="vector_entry_point")
    with pytest.raises(ResetNeeded):
        native.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="options"):
        native.reset(options={"state": {"vx": 1.0}})
    with pytest.raises(ValueError, match="num_envs"):
        BicyclePlanarVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="max_episode_steps"):
        BicyclePlanarVectorEnv(num_envs=1, max_episode_steps=0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        BicyclePlanarVectorEnv(num_envs=1, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="substeps"):
        BicyclePlanarVectorEnv(num_envs=1, substeps=3)
    with pytest.raises(ValueError, match="parallel"):
        BicyclePlanarVectorEnv(num_envs=1, parallel="yes")


def test_vector_env_pickles_after_rendering():
    """A vector env that has rendered copies to an identical continuation (the
    renderer is left out of its state and rebuilt on demand)."""
    import pickle

    envs = BicyclePlanarVectorEnv(num_envs=2, render_mode="rgb_array")
    envs.reset(seed=4)
    assert [frame.shape for frame in envs.render()] == [(400, 600, 3)] * 2
    twin = pickle.loads(pickle.dumps(envs))
    actions = np.array([[0.1, 0.2], [-0.1, 0.0]])
    for _ in range(5):
        a, b = envs.step(actions), twin.step(actions)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    # The copy carries the trails too: its frames are the original's.
    for frame, twin_frame in zip(envs.render(), twin.render()):
        np.testing.assert_array_equal(frame, twin_frame)
    envs.close()
    twin.close()


def test_a_pickle_of_another_record_layout_is_refused():
    """The kernels index records without bounds checks, so an env pickled by a
    version whose vehicle records were shorter (or longer) is refused on loading, not
    stepped past its rows' ends."""
    import pickle

    envs = BicyclePlanarVectorEnv(num_envs=3)
    envs.reset(seed=0)
    state = envs.__getstate__()
    state["_batch"] = state["_batch"]._replace(records=state["_batch"].records[:, :-2].copy())
    with pytest.raises(ValueError, match="make the env anew"):
        pickle.loads(pickle.dumps(envs)).__setstate__(state)
    single = BicyclePlanarEnv()
    single.reset(seed=0)
    state = single.__getstate__()
    state["_record"] = state["_record"][:-2].copy()
    with pytest.raises(ValueError, match="make the env anew"):
        pickle.loads(pickle.dumps(single)).__setstate__(state)
    # the env's own pickles load
    assert pickle.loads(pickle.dumps(envs)).num_envs == 3


@pytest.mark.parametrize("tamper", ["a field missing", "a task array of another layout"])
def test_a_pickle_of_another_task_layout_is_refused(tamper):
    """An env pickled by a version with fewer task settings, or whose task array was
    laid out otherwise (an entry more before the preview distances), is refused on
    loading: its kernels would read the previews as the new settings."""
    import pickle

    for env in (BicyclePlanarVectorEnv(num_envs=2), BicyclePlanarEnv()):
        env.reset(seed=0)
        state = env.__getstate__()
        old_spec = pickle.loads(pickle.dumps(state["task"]))
        if tamper == "a field missing":
            del old_spec.__dict__["lateral_error_scaling"]
        else:
            arrays = old_spec.__dict__["_task_arrays"]
            for half_lane, task in arrays.items():
                arrays[half_lane] = np.insert(task, len(task) - len(old_spec.preview_distances), 0.0)
        state["task"] = old_spec
        with pytest.raises(ValueError, match="task settings or task array differ"):
            pickle.loads(pickle.dumps(env)).__setstate__(state)
        assert pickle.loads(pickle.dumps(env)).task == env.task  # its own pickle loads


# --- resistances and sideslip: single = vector ---------------------------------------

#: Vehicles with drag and rolling resistance (and one without), mixed in one batch.
RESISTING_VEHICLES = (
    VEHICLES[0].replace(drag_area=0.65, rolling_resistance=0.013),
    VEHICLES[1],
    VEHICLES[2].replace(drag_area=4.0, air_density=1.1, rolling_resistance=0.008),
)


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("env_id", IDS)
def test_resistances_and_sideslip_match_sync_of_single_envs(env_id, mode):
    """With drag and rolling resistance on (per sub-env, and drawn from a distribution),
    the native env gives SyncVectorEnv's single envs step for step, info included
    (sideslip, drag_force, rolling_resistance_force), and the forces are not zero."""
    sync, native = make_per_vehicle_pair(env_id, mode, vehicles=RESISTING_VEHICLES, road="random")
    assert_same_run(sync, native, steps=150, seed=8, scale=CRASH_SCALE)
    info = native.step(np.zeros((3, 2), np.float32))[4]
    assert np.all(info["drag_force"][[0, 2]] > 0.0) and info["drag_force"][1] == 0.0
    assert np.all(info["rolling_resistance_force"][[0, 2]] > 0.0)
    assert np.allclose(info["sideslip"], np.arctan2(info["vy"], info["vx"]), rtol=1e-15, atol=0.0)
    drawn = bicycle_env.vehicle.distributions.VehicleDistribution(
        ranges={"drag_area": (0.0, 0.9), "rolling_resistance": (0.0, 0.02)})
    sync, native = make_pair(env_id, 3, mode, params=drawn, max_episode_steps=60)
    assert_same_run(sync, native, steps=130, seed=3, scale=0.3)



#: Vehicles with CG heights (and one without), resistances on one.
LOADED_VEHICLES = (
    VEHICLES[0].replace(cg_height=0.55),
    VEHICLES[1],
    VEHICLES[2].replace(cg_height=0.9, drag_area=3.0, rolling_resistance=0.01),
)


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
def test_load_transfer_matches_sync_of_single_envs(mode):
    """With CG heights (per sub-env and drawn from a distribution) the native env gives
    SyncVectorEnv's single envs step for step, info (fz_front, fz_rear) included,
    and the loads do move."""
    sync, native = make_per_vehicle_pair("BicyclePlanarNonlinear-v0", mode, vehicles=LOADED_VEHICLES,
                                         road="random")
    assert_same_run(sync, native, steps=150, seed=9, scale=CRASH_SCALE)
    # Braking: the loads of the vehicles with a CG height move (over a few steps, as a
    # sub-env that has just ended reports its reset state, at the static loads).
    static = np.array([v.static_load_front for v in LOADED_VEHICLES])
    moved = np.zeros(3, dtype=bool)
    for _ in range(5):
        info = native.step(np.tile(np.array([0.0, -1.0], np.float32), (3, 1)))[4]
        assert info["fz_front"][1] == static[1]
        moved |= info["fz_front"] != static
    assert moved[[0, 2]].all()
    drawn = bicycle_env.vehicle.distributions.VehicleDistribution(
        "bmw_320i", ranges={"cg_height": (0.0, 0.7)}, load=bicycle_env.PointLoad((0.0, 300.0), (-1.0, 1.0)))
    sync, native = make_pair("BicyclePlanarNonlinear-v0", 3, mode, params=drawn, max_episode_steps=60)
    assert_same_run(sync, native, steps=130, seed=3, scale=0.5)


def test_info_keys_choose_the_info_single_equal_to_vector():
    keys = ("s", "vx", "reward_progress", "fz_front")
    full = gym.make("BicyclePlanarNonlinear-v0")
    chosen = gym.make("BicyclePlanarNonlinear-v0", info_keys=keys)
    _, info_full = full.reset(seed=5)
    _, info = chosen.reset(seed=5)
    assert list(info) == [*keys, "termination_code"]
    assert all(info[key] == info_full[key] for key in info)
    rng = np.random.default_rng(5)
    for _ in range(30):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        a, b = full.step(action), chosen.step(action)
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]
        assert b[4] == {key: a[4][key] for key in b[4]}
    sync = gym.make_vec("BicyclePlanarNonlinear-v0", 6, vectorization_mode="sync", info_keys=keys)
    native = gym.make_vec("BicyclePlanarNonlinear-v0", 6, vectorization_mode="vector_entry_point", info_keys=keys)
    assert data_equivalence(sync.reset(seed=1), native.reset(seed=1), exact=True)
    for _ in range(40):
        actions = rng.uniform(-1, 1, (6, 2)).astype(np.float32)
        out_sync, out_native = sync.step(actions), native.step(actions)
        assert data_equivalence(out_sync, out_native, exact=True)
        assert set(out_native[4]) == {*keys, "termination_code"} | {f"_{k}" for k in (*keys, "termination_code")}
    # none at all: the termination code alone
    bare = gym.make("BicyclePlanar-v0", info_keys=())
    assert list(bare.reset(seed=0)[1]) == ["termination_code"]
    assert list(bare.step(np.zeros(2, np.float32))[4]) == ["termination_code"]


@pytest.mark.parametrize("info_keys, match", [
    (("s", "no_such_key"), r"unknown info key\(s\) \['no_such_key'\]"),
    (("s", "vx", "s"), "names a key twice"),
    ("s", "got the string 's'"),
    (3, "must be a sequence of info keys or None"),
])
def test_bad_info_keys_are_refused(info_keys, match):
    with pytest.raises(ValueError, match=match):
        BicyclePlanarEnv(info_keys=info_keys)
    with pytest.raises(ValueError, match=match):
        BicyclePlanarVectorEnv(num_envs=2, info_keys=info_keys)
