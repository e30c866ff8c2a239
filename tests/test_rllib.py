"""Ray RLlib's new API stack on the native vector env: one tiny PPO training iteration
with the env runner building ``gym.make_vec(..., vectorization_mode="vector_entry_point")``,
everything in this process (no remote env runners or learners).

Needs the ``rllib`` extra (``pip install -e ".[rllib]"``); skipped without it.
"""

from __future__ import annotations

import math

import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")
from ray.rllib.algorithms.ppo import PPOConfig  # noqa: E402

from bicycle_env import BicyclePlanarVectorEnv  # noqa: E402

#: Vehicles stepped as one batch by the local env runner.
ENVS_PER_RUNNER = 8
TRAIN_BATCH = 512
MINIBATCH = 64


@pytest.fixture
def local_ray():
    # Two CPUs is all the tiny run needs; no dashboard to start.
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    yield
    ray.shutdown()


def test_ppo_iteration_on_vector_entry_point(local_ray):
    config = (
        PPOConfig()
        .environment("bicycle_env:BicyclePlanar-v0")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=ENVS_PER_RUNNER,
                     gym_env_vectorize_mode="vector_entry_point")
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=TRAIN_BATCH, minibatch_size=MINIBATCH, num_epochs=1)
        .rl_module(model_config={"fcnet_hiddens": [32, 32]})
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        env = algo.env_runner.env.unwrapped
        assert isinstance(env, BicyclePlanarVectorEnv) and env.num_envs == ENVS_PER_RUNNER
        result = algo.train()
        runners = result["env_runners"]
        assert runners["num_env_steps_sampled"] >= TRAIN_BATCH
        # A random policy leaves the lane within a few dozen steps: the runner saw
        # complete episodes, so the vector env's autoreset went through RLlib.
        assert runners["num_episodes"] > 0 and math.isfinite(runners["episode_return_mean"])
        learner = result["learners"]["default_policy"]
        assert math.isfinite(learner["total_loss"])
    finally:
        algo.stop()
