"""Real RL clients that nobody here wrote, against both envs: Gymnasium's own vector
wrappers and spec round trips, TorchRL, rl-zoo3 and a CleanRL-style PPO loop. Each
client is imported as its users import it and skipped cleanly where it is not
installed (the ``[test]`` extra installs them all, so CI runs every test here).

The items of the "every client works" issue each have a test: per-sub-env frames
from the native vector env, ``AutoresetMode.DISABLED`` with masked resets, numeric
info values, spec JSON round trips with a custom vehicle, ``np_random_seed`` after a
seeded reset, and the rl-zoo3 hyperparameter file."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode

import bicycle_env
from bicycle_env import RewardWeights, VehicleParams

REPO = Path(__file__).resolve().parents[1]
IDS = ("BicyclePlanar-v0", "BicyclePlanarNonlinear-v0")
NATIVE = "vector_entry_point"


def native_vec(env_id, num_envs, **kwargs):
    return gym.make_vec(env_id, num_envs, vectorization_mode=NATIVE, **kwargs)


def sync_vec(env_id, num_envs, mode=AutoresetMode.NEXT_STEP, **kwargs):
    return gym.make_vec(env_id, num_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **kwargs)


# --- 1. one frame per sub-env, and Gymnasium's vector rendering wrappers ----------------

def test_native_render_gives_one_frame_per_sub_env_equal_to_sync():
    pytest.importorskip("pygame")
    native = native_vec("BicyclePlanar-v0", 3, render_mode="rgb_array")
    sync = sync_vec("BicyclePlanar-v0", 3, render_mode="rgb_array")
    native.reset(seed=5)
    sync.reset(seed=5)
    actions = np.tile(np.array([[0.1, 0.3]], np.float32), (3, 1))
    for _ in range(4):
        native.step(actions)
        sync.step(actions)
    frames, sync_frames = native.render(), sync.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    assert all(isinstance(f, np.ndarray) and f.dtype == np.uint8 and f.ndim == 3 for f in frames)
    # Different random roads and starts: the three frames differ from one another ...
    assert not np.array_equal(frames[0], frames[1])
    # ... and each is exactly the frame its single env draws.
    for frame, expected in zip(frames, sync_frames):
        np.testing.assert_array_equal(frame, expected)
    native.close()
    sync.close()


def test_gymnasium_record_video_over_the_native_env(tmp_path):
    pytest.importorskip("pygame")
    pytest.importorskip("moviepy")
    from gymnasium.wrappers.vector import RecordVideo

    envs = RecordVideo(native_vec("BicyclePlanar-v0", 4, render_mode="rgb_array"),
                       video_folder=str(tmp_path), step_trigger=lambda step: step == 0, video_length=20)
    envs.reset(seed=0)
    for _ in range(25):
        envs.step(np.zeros((4, 2), np.float32))
    envs.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_gymnasium_human_rendering_over_the_native_env(monkeypatch):
    pytest.importorskip("pygame")
    pytest.importorskip("cv2")  # the wrapper scales the frames with OpenCV
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from gymnasium.wrappers.vector import HumanRendering

    envs = HumanRendering(native_vec("BicyclePlanar-v0", 4, render_mode="rgb_array"))
    envs.reset(seed=0)
    for _ in range(3):
        envs.step(np.zeros((4, 2), np.float32))
    assert envs.window is not None and envs.num_rows * envs.num_cols >= 4
    envs.close()


# --- 2. AutoresetMode.DISABLED and masked resets ----------------------------------------

@pytest.mark.parametrize("kwargs", [{}, {"road": "straight"}], ids=["random-road", "straight"])
@pytest.mark.parametrize("env_id", IDS)
def test_disabled_autoreset_with_masked_resets_equals_sync(env_id, kwargs):
    mode = AutoresetMode.DISABLED
    sync = sync_vec(env_id, 4, mode, **kwargs)
    native = native_vec(env_id, 4, autoreset_mode=mode, **kwargs)
    assert native.metadata["autoreset_mode"] == mode
    assert data_equivalence(sync.reset(seed=3), native.reset(seed=3), exact=True)
    rng = np.random.default_rng(0)
    resets = 0
    for step in range(250):
        actions = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        out_sync, out_native = sync.step(actions), native.step(actions)
        assert data_equivalence(out_sync, out_native, exact=True), f"step {step} differs"
        done = out_sync[2] | out_sync[3]
        if done.any():
            resets += 1
            # (SyncVectorEnv pops the mask out of the options it is given.)
            assert data_equivalence(sync.reset(options={"reset_mask": done}),
                                    native.reset(options={"reset_mask": done}),
                                    exact=True), f"masked reset at step {step} differs"
    assert resets >= 5, "the run should exercise masked resets"


def test_disabled_mode_refuses_to_step_an_ended_sub_env_and_bad_masks():
    native = native_vec("BicyclePlanar-v0", 2, autoreset_mode="disabled", road="straight")
    native.reset(seed=0)
    # The errors SyncVectorEnv raises for the same masks.
    with pytest.raises(ValueError, match="reset_mask"):
        native.reset(options={"reset_mask": np.ones(3, dtype=bool)})
    with pytest.raises(ValueError, match="reset_mask"):
        native.reset(options={"reset_mask": np.zeros(2, dtype=bool)})
    with pytest.raises(TypeError, match="reset_mask"):
        native.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(TypeError, match="reset_mask"):
        native.reset(options={"reset_mask": [True, False]})
    with pytest.raises(ValueError, match="unknown"):
        native.reset(options={"reset_mask": np.ones(2, dtype=bool), "colour": 1})
    # Drive sub-env 0 off the lane; stepping it again without a reset is refused.
    for _ in range(200):
        _, _, terminated, truncated, _ = native.step(np.array([[1.0, 0.0], [0.0, 0.0]], np.float32))
        if terminated[0]:
            break
    assert terminated[0]
    with pytest.raises(ValueError, match="ended"):
        native.step(np.zeros((2, 2), np.float32))
    native.reset(options={"reset_mask": np.array([True, False])})
    native.step(np.zeros((2, 2), np.float32))


# --- 3. info values numeric readers can take ---------------------------------------------

@pytest.mark.parametrize("env_id", IDS)
def test_single_env_info_values_are_all_numpy_scalars_with_a_termination_code(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    assert set(info) == {*bicycle_env.INFO_KEYS, "termination_code"}
    for key, value in info.items():
        assert isinstance(value, np.generic), (key, type(value))
    assert info["termination_code"] == 0 and info["termination_code"].dtype == np.int64
    for _ in range(500):
        _, _, terminated, _, info = env.step(np.array([1.0, 1.0], np.float32))
        if terminated:
            break
    assert terminated and all(isinstance(value, np.generic) for value in info.values())
    code = int(info["termination_code"])
    assert bicycle_env.TERMINATION_REASONS[code] in ("off_lane", "spin_out")


@pytest.mark.parametrize("vectorization_mode", ["sync", NATIVE])
def test_numbers_only_by_default_and_numeric_info_false_adds_the_string(vectorization_mode):
    _, info = gym.make("BicyclePlanar-v0").reset(seed=0)
    assert "termination_reason" not in info and "termination_code" in info
    envs = gym.make_vec("BicyclePlanar-v0", 3, vectorization_mode=vectorization_mode)
    _, infos = envs.reset(seed=0)
    assert "termination_reason" not in infos and "_termination_reason" not in infos
    assert infos["termination_code"].dtype == np.int64
    # The opt-in string: the reason TERMINATION_REASONS gives for the code, in single and vector infos.
    env = gym.make("BicyclePlanar-v0", numeric_info=False)
    env.reset(seed=0)
    for _ in range(500):
        _, _, terminated, _, info = env.step(np.array([1.0, 1.0], np.float32))
        if terminated:
            break
    assert terminated and info["termination_reason"] == bicycle_env.TERMINATION_REASONS[info["termination_code"]]
    envs = gym.make_vec("BicyclePlanar-v0", 3, vectorization_mode=vectorization_mode, numeric_info=False)
    _, infos = envs.reset(seed=0)
    assert list(infos["termination_reason"]) == [""] * 3 and infos["_termination_reason"].all()
    with pytest.raises(ValueError, match="numeric_info"):
        gym.make("BicyclePlanar-v0", numeric_info="yes")


def test_torchrl_gym_env_registers_the_default_info_and_rolls_out():
    torch = pytest.importorskip("torch")
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    # The defaults, unchanged: TorchRL's info readers take numbers only, and every info value is one.
    env = torchrl_envs.GymEnv("BicyclePlanar-v0")
    env.auto_register_info_dict()
    rollout = env.rollout(100, break_when_any_done=False)
    assert rollout["next", "lateral_error"].shape == (100,)
    assert rollout["next", "termination_code"].dtype == torch.int64
    assert set(bicycle_env.INFO_KEYS) <= set(rollout["next"].keys())
    check_env_specs(env, seed=0)
    env.close()


#: A user's script: TorchRL steps ``num_envs`` envs in spawned worker processes
#: (gymnasium's AsyncVectorEnv), which find the plain id because each re-imports the
#: script's top level, ``import bicycle_env`` included, as spawn does.
TORCHRL_WORKERS_SCRIPT = """
import bicycle_env
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

if __name__ == "__main__":
    env = GymEnv("BicyclePlanar-v0", num_envs=8)
    assert env.batch_size == (8,), env.batch_size
    check_env_specs(env, seed=0)
    rollout = env.rollout(20, break_when_any_done=False)
    assert rollout.batch_size == (8, 20), rollout.batch_size
    env.close()
    print("ok")
"""


def test_torchrl_gym_env_of_8_envs_passes_check_env_specs_with_the_defaults(tmp_path):
    pytest.importorskip("torchrl.envs")
    script = tmp_path / "torchrl_workers.py"
    script.write_text(TORCHRL_WORKERS_SCRIPT)
    done = _run([str(script)], cwd=tmp_path, timeout=600)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-3000:]


def test_torchrl_over_the_native_vector_env_passes_check_env_specs():
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    native = native_vec("BicyclePlanar-v0", 8, autoreset_mode=AutoresetMode.DISABLED)
    env = torchrl_envs.GymWrapper(native)
    assert env.batch_size == (8,)
    env.auto_register_info_dict()
    check_env_specs(env, seed=0)
    rollout = env.rollout(50, break_when_any_done=False)
    assert rollout.batch_size == (8, 50)
    assert np.isfinite(rollout["next", "reward"].numpy()).all()
    env.close()


def test_torchrl_gym_env_with_worker_processes():
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    # Workers are spawned: the "module:id" form makes each import bicycle_env itself.
    env = torchrl_envs.GymEnv("bicycle_env:BicyclePlanar-v0", num_envs=2)
    check_env_specs(env, seed=0)
    env.close()


# --- 4. spec round trips and mappings for VehicleParams / RewardWeights -------------------

@pytest.mark.parametrize("env_id", IDS)
def test_spec_json_round_trip_with_a_custom_vehicle_and_weights(env_id):
    params = VehicleParams(mass=2500.0, yaw_inertia=4500.0)
    weights = RewardWeights(torque=0.002)
    env = gym.make(env_id, params=params, reward_weights=weights)
    spec = EnvSpec.from_json(env.spec.to_json())
    again = gym.make(spec)
    assert again.unwrapped.params == params
    assert again.unwrapped.reward_weights == weights
    first, second = env.reset(seed=1), again.reset(seed=1)
    assert data_equivalence(first, second, exact=True)
    action = np.array([0.2, 0.4], np.float32)
    assert data_equivalence(env.step(action), again.step(action), exact=True)


def test_mappings_are_accepted_and_validated_like_the_dataclasses():
    env = gym.make("BicyclePlanar-v0", params={"mass": 1500.0}, reward_weights={"torque": 0.002})
    assert env.unwrapped.params == VehicleParams(mass=1500.0)
    assert env.unwrapped.reward_weights == RewardWeights(torque=0.002)
    vec = native_vec("BicyclePlanar-v0", 2, params={"mass": 1500.0})
    assert vec.reset(seed=0) is not None
    with pytest.raises(ValueError, match="colour"):
        gym.make("BicyclePlanar-v0", params={"mass": 1500.0, "colour": "red"})
    with pytest.raises(ValueError, match="speed_scale_typo"):
        gym.make("BicyclePlanar-v0", reward_weights={"speed_scale_typo": 1.0})
    with pytest.raises(ValueError, match="mass"):
        gym.make("BicyclePlanar-v0", params={"mass": -1.0})


# --- 5. np_random_seed as Gymnasium's vector envs give it -----------------------------------

def test_np_random_seed_matches_sync_after_seeded_and_unseeded_resets():
    native, sync = native_vec("BicyclePlanar-v0", 3), sync_vec("BicyclePlanar-v0", 3)
    native.reset(seed=42)
    sync.reset(seed=42)
    assert tuple(native.np_random_seed) == tuple(sync.np_random_seed) == (42, 43, 44)
    native.reset(seed=[7, None, 9])
    sync.reset(seed=[7, None, 9])
    assert tuple(native.np_random_seed) == tuple(sync.np_random_seed)


# --- 6. rl-zoo3 ------------------------------------------------------------------------------

def _run(args, cwd, timeout=300):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_rl_zoo3_hyperparameters_are_train_py_settings():
    yaml = pytest.importorskip("yaml")
    from agents.training import PPOSettings, build_parser

    conf = yaml.safe_load((REPO / "hyperparams" / "ppo.yml").read_text())
    settings = PPOSettings()
    for env_id in IDS:
        entry = conf[env_id]
        assert entry["n_envs"] == build_parser().get_default("n_envs"), env_id  # the same update size
        for name in ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range", "ent_coef",
                     "vf_coef", "max_grad_norm"):
            assert entry[name] == getattr(settings, name), (env_id, name)
        schedule, initial = entry["learning_rate"].split("_")
        assert schedule == "lin" and float(initial) == settings.learning_rate
        assert entry["policy_kwargs"] == (f"dict(net_arch={settings.net_arch}, "
                                          f"log_std_init={settings.log_std_init})")


def test_rl_zoo3_trains_and_enjoys_with_a_custom_vehicle(tmp_path):
    # Not imported here: importing rl_zoo3 patches Gymnasium's TimeLimit for the
    # whole process (rl_zoo3.gym_patches), which would change later tests.
    if importlib.util.find_spec("rl_zoo3") is None:
        pytest.skip("rl_zoo3 is not installed")
    train = _run(["-m", "rl_zoo3.train", "--algo", "ppo", "--env", "BicyclePlanar-v0",
                  "--gym-packages", "bicycle_env", "--conf-file", str(REPO / "hyperparams" / "ppo.yml"),
                  "-n", "4096", "--log-folder", "logs", "--eval-freq", "-1", "--seed", "0",
                  "--env-kwargs", "params:dict(mass=1500.0)"], cwd=tmp_path)
    assert train.returncode == 0, train.stderr[-2000:]
    run = tmp_path / "logs" / "ppo" / "BicyclePlanar-v0_1"
    assert (run / "BicyclePlanar-v0.zip").is_file()
    assert (run / "BicyclePlanar-v0" / "vecnormalize.pkl").is_file()
    enjoy = _run(["-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", "BicyclePlanar-v0",
                  "--gym-packages", "bicycle_env", "--folder", "logs", "-n", "50", "--no-render",
                  "--deterministic"], cwd=tmp_path)
    assert enjoy.returncode == 0, enjoy.stderr[-2000:]


# --- a CleanRL-style loop ----------------------------------------------------------------------

def test_cleanrl_style_ppo_loop_on_the_native_env():
    torch = pytest.importorskip("torch")
    from torch import nn

    torch.manual_seed(0)
    envs = native_vec("BicyclePlanar-v0", 16)
    n_obs = envs.single_observation_space.shape[0]
    n_act = envs.single_action_space.shape[0]
    actor = nn.Sequential(nn.Linear(n_obs, 32), nn.Tanh(), nn.Linear(32, n_act))
    critic = nn.Sequential(nn.Linear(n_obs, 32), nn.Tanh(), nn.Linear(32, 1))
    log_std = nn.Parameter(torch.full((n_act,), -1.0))
    optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters(), log_std], lr=3e-4)
    obs, _ = envs.reset(seed=0)
    obs = torch.as_tensor(obs)
    n_steps, episodes = 64, 0
    for _ in range(2):
        buffer = []
        for _ in range(n_steps):
            with torch.no_grad():
                dist = torch.distributions.Normal(actor(obs), log_std.exp())
                action = dist.sample()
            next_obs, reward, terminated, truncated, _ = envs.step(action.clamp(-1, 1).numpy())
            assert next_obs.shape == (16, n_obs) and reward.shape == (16,)
            episodes += int((terminated | truncated).sum())
            buffer.append((obs, action, dist.log_prob(action).sum(-1), torch.as_tensor(reward),
                           torch.as_tensor(terminated | truncated)))
            obs = torch.as_tensor(next_obs)
        states, actions, old_logp, rewards, dones = map(torch.stack, zip(*buffer))
        returns = torch.zeros_like(rewards)
        running = critic(obs).squeeze(-1).detach()
        for t in reversed(range(n_steps)):
            running = rewards[t] + 0.99 * running * (~dones[t])
            returns[t] = running
        values = critic(states).squeeze(-1)
        logp = torch.distributions.Normal(actor(states), log_std.exp()).log_prob(actions).sum(-1)
        advantage = (returns - values).detach()
        ratio = (logp - old_logp).exp()
        loss = -torch.min(ratio * advantage, ratio.clamp(0.8, 1.2) * advantage).mean() \
            + 0.5 * (returns - values).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        assert torch.isfinite(loss)
    assert episodes > 0, "random exploration should end some episodes"
    envs.close()


def test_the_clients_page_names_every_client():
    section = (REPO / "docs" / "clients.md").read_text()
    assert section.startswith("# Use with")
    for client in ("stable-baselines3", "rl-zoo3", "RLlib", "TorchRL", "CleanRL",
                   "gymnasium.wrappers.vector"):
        assert client in section, client
