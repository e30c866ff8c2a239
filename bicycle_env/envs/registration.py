"""The registered env ids and their Gymnasium registration."""

from __future__ import annotations

import argparse

import gymnasium as gym

from .roads_task import ROADS_MAX_EPISODE_STEPS
from .spec import MAX_EPISODE_STEPS

ENV_IDS = {
    "BicyclePlanar-v0": {"tire": "linear"},
    "BicyclePlanarNonlinear-v0": {"tire": "nonlinear"},
}
#: The roads task (:mod:`bicycle_env.envs.roads_task`): made by its own entry points,
#: which build its road set, with episodes as long as a lap of the longest circuit.
TASK_IDS = {
    "BicycleRoads-v0": ("bicycle_env.envs.roads_task:make_roads_env",
                        "bicycle_env.envs.roads_task:make_roads_vector_env", ROADS_MAX_EPISODE_STEPS),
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
    for env_id, (entry_point, vector_entry_point, max_episode_steps) in TASK_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point,
                         max_episode_steps=max_episode_steps)



def native_env_id(text: str) -> str:
    """A registered env id with a native vector env (``vector_entry_point``)."""
    try:
        spec = gym.spec(text)
    except gym.error.Error as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    if spec.vector_entry_point is None:
        raise argparse.ArgumentTypeError(f"{text} has no native vector env")
    return text
