"""agents.imitation: the MPC teacher's data (labels are the teacher's clean actions,
the env was driven with the noisy ones, any number of workers gives the same data),
behaviour cloning (it fits), and the regularizer on PPO's optimizer (it pulls)."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

pytest.importorskip("scipy")
pytest.importorskip("osqp")

from agents import imitation, training  # noqa: E402

SEED = 5


def roads_env_kwargs() -> tuple[str, dict]:
    return training.task_env("roads", "linear")


def small_settings(**changes) -> imitation.ImitationSettings:
    # three episodes: one clean, one with half the noise, one with all of it
    values = {"steps": 180, "episode_steps": 60, "workers": 1, **changes}
    return imitation.ImitationSettings(**values)


@pytest.fixture(scope="module")
def teacher_data() -> imitation.TeacherData:
    env_id, kwargs = roads_env_kwargs()
    return imitation.collect_teacher_data(env_id, kwargs, small_settings(), SEED)


def replay(actions: np.ndarray, episode: int) -> np.ndarray:
    """The observations the roads env gives when driven by ``actions`` from the reset
    of collection episode ``episode``."""
    env_id, kwargs = roads_env_kwargs()
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=SEED + episode)
    seen = [obs]
    for action in actions[:-1]:
        obs, *_ = env.step(action)
        seen.append(obs)
    env.close()
    return np.array(seen, dtype=np.float32)


def test_labels_are_the_teachers_clean_actions_and_noise_drove_the_env(teacher_data):
    settings = small_settings()
    n = settings.episode_steps
    assert len(teacher_data) == settings.steps == 3 * n  # the roads task's episodes outlast 60 steps
    assert teacher_data.observations.dtype == np.float32 and teacher_data.actions.shape == (3 * n, 2)
    assert np.all(np.abs(teacher_data.actions) <= 1.0)
    # episode 0 (no noise): its labels are the actions that drove it
    clean = slice(0, n)
    np.testing.assert_array_equal(replay(teacher_data.actions[clean], 0), teacher_data.observations[clean])
    # the teacher chose those labels: the same driver on the same reset gives them
    env_id, kwargs = roads_env_kwargs()
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=SEED)
    teacher = imitation.mpc_teacher(env)
    for k in range(5):
        action = teacher(obs, info)
        np.testing.assert_array_equal(action, teacher_data.actions[k])
        obs, _, _, _, info = env.step(action)
    env.close()
    # episode 2 (the full noise): the env was driven off the labels' path
    noisy = slice(2 * n, 3 * n)
    driven = replay(teacher_data.actions[noisy], 2)
    assert not np.allclose(driven[10:], teacher_data.observations[noisy][10:], atol=1e-3)
    assert imitation.noise_level(settings, 0) == 0 and imitation.noise_level(settings, 2) == settings.noise


def test_workers_give_the_same_data_as_one_process(teacher_data, monkeypatch):
    monkeypatch.setattr(imitation.os, "cpu_count", lambda: 2)  # two processes even on a 1-CPU machine
    assert imitation.collection_processes(small_settings(workers=2)) == 2
    env_id, kwargs = roads_env_kwargs()
    two = imitation.collect_teacher_data(env_id, kwargs, small_settings(workers=2), SEED)
    np.testing.assert_array_equal(two.observations, teacher_data.observations)
    np.testing.assert_array_equal(two.actions, teacher_data.actions)


def test_teacher_data_saves_and_loads(tmp_path, teacher_data):
    path = tmp_path / imitation.TEACHER_DATA_FILE
    teacher_data.save(path)
    loaded = imitation.TeacherData.load(path)
    np.testing.assert_array_equal(loaded.observations, teacher_data.observations)
    np.testing.assert_array_equal(loaded.actions, teacher_data.actions)
    with pytest.raises(ValueError, match="pair up"):
        imitation.TeacherData(teacher_data.observations, teacher_data.actions[:-1])
    with pytest.raises(ValueError, match="empty"):
        imitation.TeacherData(np.zeros((0, 3), np.float32), np.zeros((0, 2), np.float32))


@pytest.mark.parametrize("bad", [{"teacher": "lqr"}, {"steps": 0}, {"noise": -0.1}, {"noise": float("nan")},
                                 {"epochs": 1.5}, {"learning_rate": 0.0}, {"regularization_weight": -1.0},
                                 {"steer_emphasis": -1.0}, {"workers": True}])
def test_settings_refuse_bad_values(bad):
    with pytest.raises(ValueError):
        imitation.ImitationSettings(**bad)


def test_no_teacher_collects_nothing():
    settings = imitation.ImitationSettings(teacher="none")
    assert not settings.enabled
    with pytest.raises(ValueError, match="no teacher"):
        imitation.collect_teacher_data(*roads_env_kwargs(), settings, SEED)


def ppo_model(n_envs: int = 2):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    env_id, kwargs = roads_env_kwargs()
    venv = VecNormalize(training.make_training_env(env_id, n_envs, 0, "native", **kwargs))
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, seed=0, device="cpu",
                policy_kwargs={"net_arch": [32, 32]})
    return model, venv


def test_cloning_fits_the_teacher_and_seeds_the_normaliser(teacher_data):
    import torch

    model, venv = ppo_model()
    settings = small_settings(epochs=200, batch_size=64)
    value_before = [p.detach().clone() for p in model.policy.mlp_extractor.value_net.parameters()]
    losses = imitation.behaviour_clone(model.policy, venv, teacher_data, settings, seed=0)
    assert len(losses) == settings.epochs
    assert losses[-1] < 0.1 * losses[0]
    np.testing.assert_allclose(venv.obs_rms.mean, teacher_data.observations.mean(axis=0), rtol=1e-5, atol=1e-6)
    # the deterministic action of the cloned policy is the teacher's, near enough
    with torch.no_grad():
        loss = float(imitation.teacher_loss(model.policy, venv, teacher_data, settings))
    assert loss == pytest.approx(losses[-1], rel=0.5)
    normalised = venv.normalize_obs(teacher_data.observations)
    predicted, _ = model.predict(normalised, deterministic=True)
    assert np.sqrt(np.mean((predicted[:, 0] - teacher_data.actions[:, 0]) ** 2)) < 0.05
    # the value net is PPO's to learn
    for before, after in zip(value_before, model.policy.mlp_extractor.value_net.parameters()):
        torch.testing.assert_close(before, after)
    venv.close()


def test_the_regularizer_pulls_every_optimizer_step_toward_the_teacher(teacher_data):
    import torch

    model, venv = ppo_model()
    imitation.seed_normalizer(venv, teacher_data)
    settings = small_settings(regularization_batch=64, steer_emphasis=0.0)  # every sample alike
    optimizer = model.policy.optimizer
    with torch.no_grad():
        before = float(imitation.teacher_loss(model.policy, venv, teacher_data, settings))
    regularizer = imitation.TeacherRegularizer(model.policy, venv, teacher_data, settings, seed=0)
    for _ in range(50):  # optimizer steps with no loss of PPO's: the regularizer's gradient alone
        optimizer.zero_grad()
        optimizer.step()
    assert regularizer.steps == 50
    with torch.no_grad():
        after = float(imitation.teacher_loss(model.policy, venv, teacher_data, settings))
    assert after < 0.5 * before
    # the normaliser's statistics are read at every step, not kept from the start
    loss_now = float(imitation.teacher_loss(model.policy, venv, teacher_data, settings).detach())
    venv.obs_rms.mean = venv.obs_rms.mean + 3.0 * np.sqrt(venv.obs_rms.var)
    assert float(imitation.teacher_loss(model.policy, venv, teacher_data, settings).detach()) != pytest.approx(loss_now)
    regularizer.remove()
    frozen = [p.detach().clone() for p in model.policy.parameters()]
    optimizer.zero_grad(set_to_none=True)
    optimizer.step()  # no gradient anywhere now: nothing moves
    assert regularizer.steps == 50
    for old, new in zip(frozen, model.policy.parameters()):
        torch.testing.assert_close(old, new)
    with pytest.raises(ValueError, match="regularization_weight"):
        imitation.TeacherRegularizer(model.policy, venv, teacher_data, small_settings(regularization_weight=0.0), 0)
    venv.close()


def test_the_regularizer_draws_hard_steering_as_often_as_its_weights_say(teacher_data):
    """Sample i is drawn with probability (1 + e a_i^2) / sum_j (1 + e a_j^2), a the
    teacher's steer command: the share of the draws where |a| > 0.5 is that sum's
    (within 5 binomial standard deviations), far above the data's own share; with
    e = 0 the draws are uniform."""
    model, venv = ppo_model()
    steer = teacher_data.actions[:, 0].astype(np.float64)
    hard = np.abs(steer) > 0.5
    assert 0 < hard.sum() < len(steer)
    for emphasis in (20.0, 0.0):
        settings = small_settings(regularization_batch=512, steer_emphasis=emphasis)
        regularizer = imitation.TeacherRegularizer(model.policy, venv, teacher_data, settings, seed=3)
        drawn = np.concatenate([regularizer.draw().numpy() for _ in range(40)])
        weights = 1.0 + emphasis * steer ** 2
        expected = weights[hard].sum() / weights.sum()
        share = hard[drawn].mean()
        assert abs(share - expected) < 5.0 * np.sqrt(expected * (1.0 - expected) / len(drawn)), (emphasis, share)
        if emphasis > 0:
            assert expected > 3.0 * hard.mean()  # the hard steering drawn far more often than it occurs
        else:
            assert expected == pytest.approx(hard.mean())  # alike: the data's own share
        regularizer.remove()
    venv.close()


def test_a_resumed_run_keeps_the_sampling_its_config_recorded():
    """--resume builds the ImitationSettings from config.json: a run recorded before
    steer_emphasis resumes drawing alike (0), a later one with what it recorded, and a
    run without a teacher with none."""
    from dataclasses import asdict

    from agents import training

    recorded = asdict(imitation.ImitationSettings(steer_emphasis=7.0))
    assert training.recorded_imitation_settings({"imitation": {"settings": recorded}}).steer_emphasis == 7.0
    legacy = {k: v for k, v in recorded.items() if k != "steer_emphasis"}
    assert training.recorded_imitation_settings({"imitation": {"settings": legacy}}).steer_emphasis == 0.0
    assert imitation.ImitationSettings().steer_emphasis > 0
    assert training.recorded_imitation_settings({}) is None
