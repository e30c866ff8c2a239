"""The registered env ids and their Gymnasium registration."""

from __future__ import annotations

import argparse

import gymnasium as gym

#: Steps per episode of the registered ids (50 s at the default dt of 0.05 s).
MAX_EPISODE_STEPS = 1000

ENV_IDS = {
    "BicyclePlanar-v0": {"tire": "linear"},
    "BicyclePlanarNonlinear-v0": {"tire": "nonlinear"},
}


def register_envs() -> None:
    """Register ENV_IDS with Gymnasium (``import bicycle_env`` does)."""
    # Idempotent: a worker that re-imports the package must not re-register (Gymnasium
    # warns on overriding an id).
    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="bicycle_env.envs.single_env:BicyclePlanarEnv",
            vector_entry_point="bicycle_env.envs.vector_env:BicyclePlanarVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=kwargs,
        )



def native_env_id(text: str) -> str:
    """A registered env id with a native vector env (``vector_entry_point``)."""
    try:
        spec = gym.spec(text)
    except gym.error.Error as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    if spec.vector_entry_point is None:
        raise argparse.ArgumentTypeError(f"{text} has no native vector env")
    return text
