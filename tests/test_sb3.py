"""The stable-baselines3 adapter of the native vector env (bicycle_env.envs.sb3): the same
steps as SB3's own DummyVecEnv of Monitor-wrapped single envs, VecEnv sanity, the
attribute API, and a short PPO run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from gymnasium.utils.env_checker import data_equivalence  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize  # noqa: E402

from stable_baselines3.common.logger import configure  # noqa: E402

from bicycle_env import INFO_KEYS, TERMINATION_REASONS  # noqa: E402
from bicycle_env.envs.sb3 import ConcatVecEnv, SB3VecEnvAdapter, make_sb3_vec_env  # noqa: E402


def _without_wall_time(infos):
    """Infos with Monitor's wall-clock episode time ``t`` dropped (it differs run to run)."""
    out = []
    for info in infos:
        info = dict(info)
        if "episode" in info:
            info["episode"] = {k: v for k, v in info["episode"].items() if k != "t"}
        out.append(info)
    return out


def assert_same_vec_envs(a, b, steps, scale, action_seed=0, same_reward_dtype=True):
    """Reset and step two SB3 VecEnvs alike; obs, rewards, dones, infos and reset_infos
    must be identical. Returns (dones, time-limit truncations) counted."""
    assert np.array_equal(a.reset(), b.reset())
    assert data_equivalence(list(a.reset_infos), list(b.reset_infos), exact=True)
    rng = np.random.default_rng(action_seed)
    dones = truncations = 0
    for step in range(steps):
        actions = rng.uniform(-scale, scale, (a.num_envs,) + a.action_space.shape).astype(np.float32)
        out_a, out_b = a.step(actions), b.step(actions)
        if not same_reward_dtype:
            # SubprocVecEnv stacks the workers' Python floats (float64), DummyVecEnv and
            # the adapter keep float32: compare at float32.
            out_a = (out_a[0], out_a[1].astype(np.float32)) + tuple(out_a[2:])
        for item_a, item_b in zip(out_a[:3], out_b[:3]):
            assert item_a.dtype == item_b.dtype and np.array_equal(item_a, item_b), f"step {step}"
        assert data_equivalence(_without_wall_time(out_a[3]), _without_wall_time(out_b[3]), exact=True), \
            f"step {step}: infos differ"
        assert data_equivalence(list(a.reset_infos), list(b.reset_infos), exact=True), f"step {step}: reset_infos"
        dones += int(out_a[2].sum())
        truncations += sum(info["TimeLimit.truncated"] for info in out_a[3])
    return dones, truncations


@pytest.mark.parametrize("env_id", ["BicyclePlanar-v0", "BicyclePlanarNonlinear-v0"])
def test_native_adapter_equals_dummy_vec_env(env_id):
    kwargs = {"max_episode_steps": 40}
    dummy = make_sb3_vec_env(env_id, 5, seed=7, vector="dummy", **kwargs)
    native = make_sb3_vec_env(env_id, 5, seed=7, vector="native", **kwargs)
    assert isinstance(dummy, DummyVecEnv) and isinstance(native, SB3VecEnvAdapter)
    dones, truncations = assert_same_vec_envs(dummy, native, steps=250, scale=0.3)
    assert dones > 10 and truncations > 0
    # A reset without new seeds goes on with each env's stream in both.
    assert np.array_equal(dummy.reset(), native.reset())


def test_concatenated_vec_envs_equal_one_of_the_same_envs():
    kwargs = {"max_episode_steps": 40}
    whole = make_sb3_vec_env("BicyclePlanarNonlinear-v0", 5, seed=0, vector="native", **kwargs)
    # Parts seeded otherwise: seed() of the whole reseeds env i with 7 + i.
    parts = ConcatVecEnv([make_sb3_vec_env("BicyclePlanarNonlinear-v0", 3, seed=100, vector="native", **kwargs),
                          make_sb3_vec_env("BicyclePlanarNonlinear-v0", 2, seed=200, vector="dummy", **kwargs)])
    assert parts.num_envs == 5 and parts.seed(7) == whole.seed(7) == list(range(7, 12))
    dones, truncations = assert_same_vec_envs(whole, parts, steps=120, scale=0.3)
    assert dones > 5 and truncations > 0
    assert parts.get_attr("target_speed", [1, 4]) == [20.0, 20.0]
    assert parts.env_is_wrapped(Monitor) == [True] * 5
    with pytest.raises(ValueError, match="other spaces"):
        ConcatVecEnv([whole, make_sb3_vec_env("BicyclePlanar-v0", 1, vector="native", full_inputs=True)])


def test_subproc_vec_env_equals_native():
    # Subprocess workers find the ids through "bicycle_env:ID" (no import of their own).
    subproc = make_sb3_vec_env("BicyclePlanar-v0", 2, seed=3, vector="subproc")
    try:
        assert isinstance(subproc, SubprocVecEnv)
        native = make_sb3_vec_env("BicyclePlanar-v0", 2, seed=3, vector="native")
        assert_same_vec_envs(subproc, native, steps=60, scale=1.0, same_reward_dtype=False)
    finally:
        subproc.close()


def test_vec_env_sanity():
    n = 6
    venv = make_sb3_vec_env("BicyclePlanar-v0", n, seed=0, max_episode_steps=30)
    obs = venv.reset()
    assert obs.shape == (n,) + venv.observation_space.shape and obs.dtype == np.float32
    assert venv.observation_space == gym.make("BicyclePlanar-v0").observation_space
    assert venv.action_space == gym.make("BicyclePlanar-v0").action_space
    assert len(venv.reset_infos) == n and set(INFO_KEYS) <= set(venv.reset_infos[0])
    rng = np.random.default_rng(0)
    seen_done = seen_truncated = 0
    for _ in range(120):
        actions = rng.uniform(-0.5, 0.5, (n, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        assert obs.shape == (n, venv.observation_space.shape[0]) and obs.dtype == np.float32
        assert obs in gym.vector.utils.batch_space(venv.observation_space, n)
        assert rewards.shape == (n,) and rewards.dtype == np.float32
        assert dones.shape == (n,) and dones.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == n
        for i, info in enumerate(infos):
            assert isinstance(info["TimeLimit.truncated"], bool)
            assert set(INFO_KEYS) <= set(info) and all(isinstance(info[k], float) for k in INFO_KEYS)
            if dones[i]:
                final = info["terminal_observation"]
                assert final.shape == venv.observation_space.shape and final.dtype == np.float32
                assert not np.array_equal(final, obs[i])  # the returned obs is the reset one
                assert info["episode"]["l"] >= 1 and isinstance(info["episode"]["r"], float)
                # Truncated-not-terminated exactly when the episode has no termination reason.
                assert info["TimeLimit.truncated"] == (TERMINATION_REASONS[info["termination_code"]] == "")
                seen_done += 1
                seen_truncated += info["TimeLimit.truncated"]
            else:
                assert "terminal_observation" not in info and "episode" not in info
                assert not info["TimeLimit.truncated"]
    assert seen_done > 0 and seen_truncated > 0


def test_adapter_arguments_and_attributes():
    next_step = gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="same_step"):
        SB3VecEnvAdapter(next_step)
    with pytest.raises(TypeError, match="BicyclePlanarVectorEnv"):
        SB3VecEnvAdapter(gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="sync"))
    with pytest.raises(ValueError, match="vector"):
        make_sb3_vec_env("BicyclePlanar-v0", 2, vector="async")
    with pytest.raises(ValueError, match="unknown info key"):
        make_sb3_vec_env("BicyclePlanar-v0", 2, info_keys=("ay", "lateral_acceleration"))

    venv = make_sb3_vec_env("BicyclePlanar-v0", 3, seed=1, target_speed=15.0)
    assert venv.get_attr("dt") == [0.05] * 3
    assert venv.get_attr("target_speed", indices=[0, 2]) == [15.0, 15.0]
    assert venv.get_attr("params")[0] is venv.venv.unwrapped.params
    assert venv.has_attr("max_episode_steps") and not venv.has_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")
    with pytest.raises(NotImplementedError):
        venv.set_attr("target_speed", 10.0)
    with pytest.raises(NotImplementedError):
        venv.env_method("reset")
    assert venv.env_is_wrapped(Monitor) == [True] * 3
    assert venv.env_is_wrapped(gym.wrappers.TimeLimit) == [False] * 3
    assert venv.render() is None  # no render_mode

    # seed() applies at the next reset, as in SB3: env i is seeded seed + i.
    venv.seed(42)
    single = gym.make("BicyclePlanar-v0", target_speed=15.0)
    assert np.array_equal(venv.reset()[2], single.reset(seed=44)[0])

    lean = make_sb3_vec_env("BicyclePlanar-v0", 2, info_keys=("ay", "steer"))
    lean.reset()
    info = lean.step(np.zeros((2, 2), np.float32))[3][0]
    assert set(info) == {"ay", "steer", "termination_code", "TimeLimit.truncated"}
    # numeric_info=False: the reason's string too, as the single env gives it.
    worded = make_sb3_vec_env("BicyclePlanar-v0", 2, info_keys=("ay",), numeric_info=False)
    worded.reset()
    info = worded.step(np.zeros((2, 2), np.float32))[3][0]
    assert set(info) == {"ay", "termination_code", "termination_reason", "TimeLimit.truncated"}
    assert info["termination_reason"] == "" and type(info["termination_reason"]) is str


def test_the_adapter_takes_the_vector_envs_info_keys_and_checks_its_own():
    """By default the adapter copies the keys the vector env was made with (not every
    INFO_KEYS entry, which that env's info does not hold); given keys are checked as
    the envs check theirs, and must be among the vector env's."""
    venv = gym.make_vec("BicyclePlanar-v0", 2, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, info_keys=("ay", "vx"))
    adapter = SB3VecEnvAdapter(venv)
    assert adapter.info_keys == ("ay", "vx")
    adapter.reset()
    info = adapter.step(np.zeros((2, 2), np.float32))[3][1]
    assert set(info) == {"ay", "vx", "termination_code", "TimeLimit.truncated"}
    with pytest.raises(ValueError, match="not in the vector env's info"):
        SB3VecEnvAdapter(venv, info_keys=("ay", "steer"))
    with pytest.raises(ValueError, match="names a key twice"):
        SB3VecEnvAdapter(venv, info_keys=("ay", "ay"))
    with pytest.raises(ValueError, match="the string 'ay'"):
        SB3VecEnvAdapter(venv, info_keys="ay")


def test_render_tiles_one_frame_per_env_as_dummy_vec_env():
    pytest.importorskip("pygame")
    native = make_sb3_vec_env("BicyclePlanar-v0", 2, seed=0, render_mode="rgb_array")
    dummy = make_sb3_vec_env("BicyclePlanar-v0", 2, seed=0, vector="dummy", render_mode="rgb_array")
    native.reset()
    dummy.reset()
    frames = native.get_images()
    assert len(frames) == 2 and all(f.ndim == 3 and f.shape[2] == 3 and f.dtype == np.uint8 for f in frames)
    for frame, expected in zip(frames, dummy.get_images()):
        np.testing.assert_array_equal(frame, expected)
    np.testing.assert_array_equal(native.render(), dummy.render())
    native.close()
    dummy.close()


def test_ppo_trains_on_native_adapter(tmp_path):
    torch.set_num_threads(1)
    venv = VecNormalize(make_sb3_vec_env("BicyclePlanar-v0", 8, seed=0), norm_obs=False)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=256, n_epochs=1, seed=0, verbose=0,
                policy_kwargs={"net_arch": [32, 32]}, device="cpu")
    # A logger of its own: SB3's default makes an empty SB3-<date> folder in the temp folder.
    model.set_logger(configure(str(tmp_path / "sb3-log"), []))
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2000
    # Monitor-style episode infos reached SB3's episode buffer (ep_rew_mean).
    assert len(model.ep_info_buffer) > 0 and all("r" in ep and "l" in ep for ep in model.ep_info_buffer)
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (8, 2)
    eval_env = make_sb3_vec_env("BicyclePlanar-v0", 4, seed=100, max_episode_steps=50)
    returns, lengths = evaluate_policy(model, eval_env, n_eval_episodes=4, return_episode_rewards=True)
    assert len(returns) == 4 and all(1 <= n <= 50 for n in lengths)
