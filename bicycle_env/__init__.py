"""bicycle-env: Gymnasium environments for planar single-track vehicle dynamics.

``import bicycle_env`` registers:

* ``BicyclePlanar-v0``: linear tires (the report's eq. 3/4);
* ``BicyclePlanarNonlinear-v0``: the report's nonlinear tires (eq. 3a/3b).
"""

from __future__ import annotations

import gymnasium as gym

from .dynamics import simulate
from .env import BicyclePlanarEnv
from .params import GRAVITY, VehicleParams
from .road import Road
from .task import INFO_KEYS, TERMINATION_REASONS, LaneKeepingSpec, RewardWeights
from .tires import lateral_force
from .vector_env import BicyclePlanarVectorEnv

__all__ = [
    "BicyclePlanarEnv",
    "BicyclePlanarVectorEnv",
    "GRAVITY",
    "INFO_KEYS",
    "LaneKeepingSpec",
    "Road",
    "RewardWeights",
    "TERMINATION_REASONS",
    "VehicleParams",
    "lateral_force",
    "simulate",
]
__version__ = "0.1.0"

#: Steps per episode of the registered ids (50 s at the default dt of 0.05 s).
MAX_EPISODE_STEPS = 1000

ENV_IDS = {
    "BicyclePlanar-v0": {"tire": "linear"},
    "BicyclePlanarNonlinear-v0": {"tire": "nonlinear"},
}


def _register() -> None:
    # Idempotent: a worker that re-imports the package must not re-register (Gymnasium
    # warns on overriding an id).
    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="bicycle_env.env:BicyclePlanarEnv",
            vector_entry_point="bicycle_env.vector_env:BicyclePlanarVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=kwargs,
        )


_register()
