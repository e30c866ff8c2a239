"""bicycle-env: Gymnasium environments for planar single-track vehicle dynamics.

``import bicycle_env`` registers:

* ``BicyclePlanar-v0``: linear tires (the report's eq. 3/4);
* ``BicyclePlanarNonlinear-v0``: the report's nonlinear tires (eq. 3a/3b).
"""

from __future__ import annotations

from .vehicle.dynamics import simulate
from .envs.single_env import BicyclePlanarEnv
from .vehicle.params import GRAVITY, VehicleParams
from .roads.road import Road
from .core.layouts import INFO_KEYS, TERMINATION_REASONS
from .envs.spec import LaneKeepingSpec, RewardWeights
from .vehicle.tires import lateral_force
from .envs.vector_env import BicyclePlanarVectorEnv
from .envs.registration import ENV_IDS, MAX_EPISODE_STEPS, register_envs
from .envs.wrappers import HoldSpeed, PhysicalActions
from .vehicle.actuators import Actuators, ObservationNoise
from .vehicle.distributions import ParameterRange, PointLoad, VehicleDistribution
from .vehicle.friction import FrictionPatch, FrictionProfile
from .vehicle.presets import PRESETS, preset
from .roads.speed_profile import SpeedLimits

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
