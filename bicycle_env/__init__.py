"""bicycle-env: Gymnasium environments for planar single-track vehicle dynamics.

``import bicycle_env`` registers:

* ``BicyclePlanar-v0``: linear tires (the report's eq. 3/4);
* ``BicyclePlanarNonlinear-v0``: the report's nonlinear tires (eq. 3a/3b);
* ``BicycleRoads-v0``: the roads task (real and generated roads, the road's speed).
"""

from __future__ import annotations

# First: the package's cached kernels follow its whole source (common/kernel_cache.py),
# which numba settles as each kernel is decorated.
from .common import kernel_cache

kernel_cache.install()

from .vehicle.dynamics import simulate  # noqa: E402
from .envs.single_env import BicyclePlanarEnv  # noqa: E402
from .vehicle.params import GRAVITY, VehicleParams  # noqa: E402
from .roads.road import Road  # noqa: E402
from .core.layouts import INFO_KEYS, TERMINATION_REASONS  # noqa: E402
from .envs.spec import LaneKeepingSpec, RewardWeights  # noqa: E402
from .vehicle.tires import lateral_force  # noqa: E402
from .envs.vector_env import BicyclePlanarVectorEnv  # noqa: E402
from .envs.registration import ENV_IDS, MAX_EPISODE_STEPS, register_envs  # noqa: E402
from .envs.wrappers import HoldSpeed, PhysicalActions  # noqa: E402
from .vehicle.actuators import Actuators, ObservationNoise  # noqa: E402
from .vehicle.distributions import ParameterRange, PointLoad, VehicleDistribution  # noqa: E402
from .vehicle.friction import FrictionPatch, FrictionProfile  # noqa: E402
from .vehicle.presets import PRESETS, preset  # noqa: E402
from .roads.speed_profile import SpeedLimits  # noqa: E402

__all__ = [
    "ENV_IDS",
    "MAX_EPISODE_STEPS",
    "Actuators",
    "BicyclePlanarEnv",
    "BicyclePlanarVectorEnv",
    "FrictionPatch",
    "FrictionProfile",
    "GRAVITY",
    "HoldSpeed",
    "INFO_KEYS",
    "LaneKeepingSpec",
    "ObservationNoise",
    "PRESETS",
    "ParameterRange",
    "PhysicalActions",
    "PointLoad",
    "Road",
    "RewardWeights",
    "SpeedLimits",
    "TERMINATION_REASONS",
    "VehicleDistribution",
    "VehicleParams",
    "lateral_force",
    "preset",
    "simulate",
]
__version__ = "0.1.0"

register_envs()
