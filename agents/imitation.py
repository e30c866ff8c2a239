"""Learning from the MPC: the roads task's PPO agent starts from a copy of the
classical MPC driver and keeps being pulled toward it while PPO trains.

Three parts, each a function:

* :func:`collect_teacher_data`: drive the teacher (the MPC steering with the road-
  speed PI controller, as ``agents.real_roads`` drives it) on the training task's own
  roads and random starts, and record every observation with the teacher's action.
  In two episodes of three the action the env is given carries noise (held for
  :data:`NOISE_HOLD_STEPS` steps, as a driver's slip of the hand), while the
  recorded label stays the teacher's clean action: the data then shows how to come
  back to the line from where a learner's errors put it (Laskey et al., "DART", CoRL
  2017), not only the teacher's own path.
* :func:`behaviour_clone`: fit the policy's mean action to the labels by weighted
  least squares, with the observations normalised as the training run's VecNormalize
  will (its statistics are seeded from the data).
* :class:`TeacherRegularizer`: during PPO, every optimizer step adds the gradient of
  the same least-squares loss on a random minibatch of the data (a hook on the
  policy's optimizer), weighted by :attr:`ImitationSettings.regularization_weight`.
  Without it PPO walks away from the MPC's line in the hairpins as it trains
  (docs/training.md, "Learning from the MPC").

The settings are one frozen :class:`ImitationSettings`; a run's config.json records
them, and its teacher data is saved beside the model (``teacher_data.npz``) so that
``--resume`` keeps the same regularizer.

The teacher needs scipy and osqp, :func:`behaviour_clone` and
:class:`TeacherRegularizer` need torch (all in ``bicycle-env[train]``): each is
imported where it is used, so ``import agents.imitation`` needs only the core.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the env ids)
from bicycle_env.envs.roads_task import ROADS_SPEED_LIMITS

if TYPE_CHECKING:
    from .controllers import BaselineDriver

#: Teachers :func:`collect_teacher_data` knows (``train.py --teacher``); ``none``
#: trains PPO from scratch.
TEACHERS = ("mpc", "none")
#: Steps a noisy action is held for [env steps]: 0.2 s at the env's 0.05 s period, so
#: the noise moves the car off the line instead of being filtered out by the tires.
NOISE_HOLD_STEPS = 4
#: The torque command's noise as a share of the steer command's.
TORQUE_NOISE_SHARE = 0.5
#: File name of a run's teacher data.
TEACHER_DATA_FILE = "teacher_data.npz"


@dataclass(frozen=True)
class ImitationSettings:
    """How a run learns from the teacher (defaults: those of the runs in
    docs/training.md, "Learning from the MPC").

    Attributes:
        teacher: one of :data:`TEACHERS`.
        steps: the recording's budget [env steps]: ``steps / episode_steps``
            episodes of up to ``episode_steps`` each (a noisy episode that leaves the
            lane ends sooner, so the data holds a little less: 552,291 of 600,000
            in the roads task).
        episode_steps: the longest collection episode [env steps]; short episodes
            give more random starts, and so more roads and bends, per step.
        noise: the steer command's noise in every third episode (a standard
            deviation, in the command's [-1, 1] units; :func:`noise_level`): episode
            k gets none, half or all of it as k % 3 is 0, 1 or 2.
        epochs: passes of :func:`behaviour_clone` over the data.
        batch_size: its minibatch [samples].
        learning_rate: its Adam step size, decayed linearly to 0.
        steer_weight: the steer's weight in the least-squares loss (the torque's is
            1): the steer is what sets the line.
        regularization_weight: the loss's weight in PPO's gradient
            (:class:`TeacherRegularizer`); 0 turns it off.
        regularization_batch: samples per optimizer step of the regularizer.
        steer_emphasis: how much more often the regularizer draws a sample the more
            the teacher steers there: with probability proportional to
            1 + steer_emphasis a^2, a the teacher's steer command in [-1, 1]; 0 draws
            every sample alike. The tight bends where the MPC steers hard are a few
            percent of the data (|a| > 0.5 in 4.9% of seed 0's samples, 31% of the
            regularizer's draws at 20), and are where PPO left the MPC's line.
        workers: processes that collect (each drives its own episodes; the data is
            the same for any number).
    """

    teacher: str = "mpc"
    steps: int = 600_000
    episode_steps: int = 1_000
    noise: float = 0.08
    epochs: int = 30
    batch_size: int = 4_096
    learning_rate: float = 1e-3
    steer_weight: float = 4.0
    regularization_weight: float = 30.0
    regularization_batch: int = 1_024
    steer_emphasis: float = 20.0
    workers: int = field(default=2, compare=False)

    def __post_init__(self):
        if self.teacher not in TEACHERS:
            raise ValueError(f"teacher must be one of {list(TEACHERS)}, got {self.teacher!r}")
        for name in ("steps", "episode_steps", "epochs", "batch_size", "regularization_batch", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("noise", "learning_rate", "steer_weight", "regularization_weight", "steer_emphasis"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.learning_rate == 0 or self.steer_weight == 0:
            raise ValueError("learning_rate and steer_weight must be > 0")

    @property
    def enabled(self) -> bool:
        """Whether a run learns from a teacher at all."""
        return self.teacher != "none"

    def episodes(self) -> int:
        """Collection episodes: enough for :attr:`steps` at :attr:`episode_steps` each."""
        return -(-self.steps // self.episode_steps)


@dataclass(frozen=True)
class TeacherData:
    """Observations (N, obs dim) and the teacher's actions (N, 2), both float32, in
    the order the episodes were driven."""

    observations: np.ndarray
    actions: np.ndarray

    def __post_init__(self):
        if self.observations.ndim != 2 or self.actions.ndim != 2 or len(self.observations) != len(self.actions):
            raise ValueError(f"observations (N, d) and actions (N, 2) must pair up, got shapes "
                             f"{self.observations.shape} and {self.actions.shape}")
        if len(self.observations) == 0:
            raise ValueError("teacher data is empty")

    def __len__(self) -> int:
        return len(self.observations)

    def save(self, path: Path) -> None:
        np.savez_compressed(path, observations=self.observations, actions=self.actions)

    @classmethod
    def load(cls, path: Path) -> "TeacherData":
        with np.load(path) as data:
            return cls(data["observations"], data["actions"])


def mpc_teacher(env) -> BaselineDriver:
    """The MPC driver of ``agents.real_roads`` for ``env``'s vehicle now (build it after
    a reset: a vehicle distribution draws a new car at each, and the teacher is given
    the true one): MPC steering with the road's speed profile, the road-speed PI
    controller aiming 1 s ahead."""
    from .controllers import BaselineDriver, SpeedController
    from .mpc import MPCLaneKeeper
    from .road_speed import DEFAULT_SPEED_LEAD_TIME, ProfileSpeedController, RoadSpeed

    base = env.unwrapped
    vehicle = base.params  # this episode's draw
    road_speed = RoadSpeed.from_env(env, ROADS_SPEED_LIMITS)
    speed = SpeedController(vehicle, base.dt, base.max_torque, base.task.nominal_target_speed)
    return BaselineDriver(MPCLaneKeeper(vehicle, base.dt, base.max_steer, lambda: base.road, road_speed=road_speed),
                          ProfileSpeedController(speed, road_speed, lead_time=DEFAULT_SPEED_LEAD_TIME))


def noise_level(settings: ImitationSettings, episode: int) -> float:
    """The steer noise of collection episode ``episode``: none, half or all of
    :attr:`ImitationSettings.noise`, in turn."""
    return settings.noise * (episode % 3) / 2


def _collect_episodes(env_id: str, env_kwargs: dict[str, Any], settings: ImitationSettings, seed: int,
                      episodes: Sequence[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    # One worker's share: (observations, labels) per episode, in the order given.
    env = gym.make(env_id, **env_kwargs)
    out = []
    try:
        for episode in episodes:
            rng = np.random.default_rng([seed, episode])
            obs, info = env.reset(seed=seed + episode)
            teacher = mpc_teacher(env)
            level = noise_level(settings, episode)
            observations, labels = [], []
            noise = np.zeros(2, dtype=np.float32)
            for step in range(settings.episode_steps):
                action = np.asarray(teacher(obs, info), dtype=np.float32)
                observations.append(obs)
                labels.append(action)
                if level > 0:
                    if step % NOISE_HOLD_STEPS == 0:
                        noise = (rng.normal(0.0, level, 2) * (1.0, TORQUE_NOISE_SHARE)).astype(np.float32)
                    action = np.clip(action + noise, -1.0, 1.0)
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            out.append((np.array(observations, dtype=np.float32), np.array(labels, dtype=np.float32)))
    finally:
        env.close()
    return out


def collection_processes(settings: ImitationSettings) -> int:
    """The processes :func:`collect_teacher_data` records in: ``workers``, at most one
    per episode and per CPU."""
    return max(1, min(settings.workers, settings.episodes(), os.cpu_count() or 1))


def collect_teacher_data(env_id: str, env_kwargs: dict[str, Any], settings: ImitationSettings,
                         seed: int) -> TeacherData:
    """Drive the teacher for :meth:`ImitationSettings.episodes` episodes of the env
    ``gymnasium.make(env_id, **env_kwargs)`` (its own road draws and random starts;
    episode k resets with seed ``seed + k``, so runs whose seeds differ by a few share
    most of their episodes' road draws and starts) and record (observation, teacher action)
    at every step, the observation the one the action was chosen on. The result does
    not depend on :attr:`ImitationSettings.workers`."""
    if settings.teacher != "mpc":
        raise ValueError(f"no teacher to collect from (teacher={settings.teacher!r})")
    episodes = list(range(settings.episodes()))
    workers = collection_processes(settings)
    if workers == 1:
        parts = _collect_episodes(env_id, env_kwargs, settings, seed, episodes)
    else:
        # Episode k goes to worker k % workers; interleaving the results restores
        # the episode order. Fresh interpreters (spawn) load the kernels from
        # numba's cache, which this process's env has filled.
        gym.make(env_id, **env_kwargs).close()
        shares = [episodes[w::workers] for w in range(workers)]
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(_collect_episodes, *zip(*[(env_id, env_kwargs, settings, seed, share)
                                                               for share in shares])))
        parts = [None] * len(episodes)
        for share, result in zip(shares, results):
            for episode, part in zip(share, result):
                parts[episode] = part
    observations = np.concatenate([p[0] for p in parts])
    actions = np.concatenate([p[1] for p in parts])
    return TeacherData(observations[:settings.steps], actions[:settings.steps])


def seed_normalizer(venv, data: TeacherData) -> None:
    """Start a VecNormalize's observation statistics at the data's mean and variance
    (so the cloned policy sees its inputs as the training run will scale them)."""
    observations = data.observations.astype(np.float64)
    venv.obs_rms.mean = observations.mean(axis=0)
    venv.obs_rms.var = observations.var(axis=0)
    venv.obs_rms.count = float(len(observations))


def _normalised(venv, observations):
    # VecNormalize's own scaling (its current statistics), on a torch tensor.
    import torch

    mean = torch.as_tensor(venv.obs_rms.mean, dtype=torch.float32)
    std = torch.as_tensor(np.sqrt(venv.obs_rms.var + venv.epsilon), dtype=torch.float32)
    return torch.clamp((observations - mean) / std, -venv.clip_obs, venv.clip_obs)


def _mean_action(policy, observations):
    # The policy's mean action (the deterministic action before clipping).
    features = policy.extract_features(observations, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def _weighted_error(mean_actions, teacher_actions, settings: ImitationSettings):
    # The cloning loss: squared action errors, the steer's weighted by steer_weight.
    import torch

    weights = torch.tensor([settings.steer_weight, 1.0])
    return ((mean_actions - teacher_actions) ** 2 * weights).mean()


def _actor_parameters(policy) -> list:
    parameters = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    if not policy.share_features_extractor:
        parameters += list(policy.pi_features_extractor.parameters())
    return parameters


def teacher_loss(policy, venv, data: TeacherData, settings: ImitationSettings, index=None):
    """The weighted least-squares loss between the policy's mean action and the
    teacher's, over ``index`` (a tensor of sample indices; all samples if None)."""
    import torch

    observations = torch.as_tensor(data.observations)
    actions = torch.as_tensor(data.actions)
    if index is not None:
        observations, actions = observations[index], actions[index]
    return _weighted_error(_mean_action(policy, _normalised(venv, observations)), actions, settings)


def behaviour_clone(policy, venv, data: TeacherData, settings: ImitationSettings, seed: int) -> list[float]:
    """Fit the mean action of an SB3 actor-critic ``policy`` to ``data`` (its actor
    only: the value net learns in PPO). Seeds ``venv``'s observation statistics
    first. Returns the loss of each epoch (the mean over its minibatches)."""
    import torch

    seed_normalizer(venv, data)
    observations = _normalised(venv, torch.as_tensor(data.observations))
    actions = torch.as_tensor(data.actions)
    optimizer = torch.optim.Adam(_actor_parameters(policy), lr=settings.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    for epoch in range(settings.epochs):
        for group in optimizer.param_groups:
            group["lr"] = settings.learning_rate * (1 - epoch / settings.epochs)
        order = torch.randperm(len(data), generator=generator)
        total = 0.0
        for start in range(0, len(data), settings.batch_size):
            index = order[start:start + settings.batch_size]
            loss = _weighted_error(_mean_action(policy, observations[index]), actions[index], settings)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(index)
        losses.append(total / len(data))
    return losses


class TeacherRegularizer:
    """Adds ``regularization_weight`` x :func:`teacher_loss` on a random minibatch
    (:meth:`draw`: with replacement, weighted by ``steer_emphasis``) to the gradient
    of every step of ``policy.optimizer`` (PPO's), through a step pre-hook: PPO's own
    loss is untouched, and its gradient is clipped to ``max_grad_norm`` before the
    teacher's is added, which is not clipped (the pull is the same at every update
    whatever PPO's gradient is). :meth:`remove` takes the hook off."""

    def __init__(self, policy, venv, data: TeacherData, settings: ImitationSettings, seed: int):
        import torch

        if settings.regularization_weight <= 0:
            raise ValueError("regularization_weight must be > 0 for a TeacherRegularizer")
        self.policy = policy
        self.venv = venv
        self.data = data
        self.settings = settings
        self.generator = torch.Generator().manual_seed(seed)
        steer = torch.as_tensor(data.actions[:, 0], dtype=torch.float64)
        self.sample_weights = 1.0 + settings.steer_emphasis * steer ** 2
        self.steps = 0
        self._handle = policy.optimizer.register_step_pre_hook(self._add_gradient)

    def draw(self):
        """The next minibatch's sample indices (a torch int64 tensor)."""
        import torch

        batch = self.settings.regularization_batch
        if self.settings.steer_emphasis == 0:
            return torch.randint(0, len(self.data), (batch,), generator=self.generator)
        return torch.multinomial(self.sample_weights, batch, replacement=True, generator=self.generator)

    def _add_gradient(self, optimizer, args, kwargs) -> None:
        loss = teacher_loss(self.policy, self.venv, self.data, self.settings, self.draw())
        (self.settings.regularization_weight * loss).backward()
        self.steps += 1

    def remove(self) -> None:
        self._handle.remove()
