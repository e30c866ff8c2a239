"""The roads task, ``BicycleRoads-v0``: lane keeping on real roads and generated ones
with one policy. It is ``BicyclePlanarEnv`` with these settings (each can still be
given, and overrides the task's):

| argument            | the task's value                                            |
|---------------------|-------------------------------------------------------------|
| ``road``            | :func:`bicycle_env.roads.sets.training_roads`: 12 generated roads, the 3 shipped OpenDRIVE lanes, 12 circuits; one drawn per reset |
| ``target_speed``    | ``"road"``: the road's speed profile, with its preview      |
| ``speed_limits``    | :data:`ROADS_SPEED_LIMITS` (20 m/s, 0.3 g in bends, +1.5 / -2 m/s^2) |
| ``random_start``    | ``True``: a random point of the lap (a circuit) or of the first half (an open road) |
| ``preview_distances`` | :data:`ROADS_PREVIEW_DISTANCES`, 0 to 100 m              |
| ``curvature_scaling`` | ``"signed_sqrt"``: hairpins (to 0.25 1/m) without losing gentle bends |

and a time limit of :data:`ROADS_MAX_EPISODE_STEPS` steps, longer than a lap of any
shipped circuit at its speed profile, so an episode on a circuit that does not fail
drives a whole lap or more. ``python train.py --task roads`` trains on it with two
more settings, ``lateral_error_scaling="asinh"`` and ``RewardWeights(fine_centring=0.5)``
(``agents.training.ROADS_TRAINING_KWARGS``), which its run's config.json records.

**The preview's reach.** The farthest preview distance is the braking distance
from the top speed to the slowest bend the preview scale covers, at the braking
limit in force: with v_max = 20 m/s, a_lat = 0.3 g, kappa = 0.2 1/m (v = sqrt(a_lat /
kappa) = 3.8 m/s) and a_brake = 2 m/s^2, (v_max^2 - v^2) / (2 a_brake) = 96 m: the
preview reaches 100 m (:func:`braking_preview_distance`).
"""

from __future__ import annotations

import math
from typing import Any

from ..roads.sets import training_roads
from ..roads.speed_profile import SpeedLimits
from ..vehicle.params import GRAVITY
from .single_env import BicyclePlanarEnv
from .vector_env import BicyclePlanarVectorEnv

#: The roads task's speed limits: the generated roads' design speed (20 m/s) on
#: straights, their 0.3 g in bends, and longitudinal limits inside the 2.5 m/s^2 the
#: default front-wheel torque gives the default vehicle.
ROADS_SPEED_LIMITS = SpeedLimits(max_speed=20.0, max_lateral_acceleration=0.3 * GRAVITY,
                                 max_acceleration=1.5, max_deceleration=2.0)
#: The tightest bend the preview plans its reach for [1/m] (Shanghai's hairpin is 0.17).
ROADS_DESIGN_CURVATURE = 0.2
#: Curvature (and road speed) preview distances [m]: dense near the car, to 100 m.
ROADS_PREVIEW_DISTANCES = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 100.0)
#: Steps per episode (600 s at dt = 0.05 s): a lap of Spa, the longest circuit, takes
#: 403 s at its speed profile under these limits.
ROADS_MAX_EPISODE_STEPS = 12_000


def braking_preview_distance(limits: SpeedLimits = ROADS_SPEED_LIMITS,
                             curvature: float = ROADS_DESIGN_CURVATURE) -> float:
    """The distance [m] to brake from ``limits.max_speed`` to the speed of a bend of
    ``curvature`` [1/m] at ``limits.max_lateral_acceleration``, at ``limits.max_deceleration``."""
    bend_speed = math.sqrt(limits.max_lateral_acceleration / curvature)
    return max(limits.max_speed**2 - bend_speed**2, 0.0) / (2.0 * limits.max_deceleration)


#: The settings that make the task's observation (and its reward's target speed): an
#: agent trained on the task drives any one road, a circuit it never saw included,
#: through an env made with these and ``road=``.
ROADS_OBSERVATION_KWARGS = {"target_speed": "road", "speed_limits": ROADS_SPEED_LIMITS,
                            "preview_distances": ROADS_PREVIEW_DISTANCES, "curvature_scaling": "signed_sqrt"}


def roads_task_kwargs(**overrides: Any) -> dict[str, Any]:
    """The task's ``BicyclePlanarEnv`` arguments with ``overrides`` applied; the road set
    is built (read once per process) only when ``road`` is not given."""
    kwargs = {**ROADS_OBSERVATION_KWARGS, "random_start": True}
    kwargs.update(overrides)
    if "road" not in kwargs:
        kwargs["road"] = training_roads()
    return kwargs


def make_roads_env(**kwargs: Any) -> BicyclePlanarEnv:
    """``gym.make("BicycleRoads-v0", ...)``'s entry point."""
    return BicyclePlanarEnv(**roads_task_kwargs(**kwargs))


def make_roads_vector_env(num_envs: int = 1, **kwargs: Any) -> BicyclePlanarVectorEnv:
    """``gym.make_vec("BicycleRoads-v0", n, vectorization_mode="vector_entry_point")``'s entry point."""
    kwargs.setdefault("max_episode_steps", ROADS_MAX_EPISODE_STEPS)
    return BicyclePlanarVectorEnv(num_envs=num_envs, **roads_task_kwargs(**kwargs))
