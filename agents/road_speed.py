"""Target speed from the road, for controllers: the speed profile of the env's
current road (:mod:`bicycle_env.roads.speed_profile`), and a speed controller that tracks it.

With ``target_speed="road"`` the env itself follows the profile (its reward,
``info["target_speed"]`` at the vehicle, a preview in the observation); a
controller that plans ahead, or an env with a constant ``target_speed``, reads the
profile of ``env.unwrapped.road`` through :class:`RoadSpeed`.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from bicycle_env.roads.speed_profile import SpeedLimits, SpeedProfile, speed_profile

from .controllers import SpeedController

#: Default lead [s] of :class:`ProfileSpeedController`: it asks for the profile's
#: speed this far ahead, so that its PI loop (closed-loop time constant about
#: 1 / bandwidth = 1.25 s) starts braking before the profile does.
DEFAULT_SPEED_LEAD_TIME = 1.0


class RoadSpeed:
    """The speed profile of the current road of an env, computed once per road.

    Args:
        road: a callable returning the current :class:`bicycle_env.Road` (the env
            draws a new one at each reset of ``road="random"``).
        limits: the :class:`SpeedLimits` of the profile.
    """

    def __init__(self, road: Callable[[], Any], limits: SpeedLimits):
        if not callable(road):
            raise ValueError("road must be a callable returning the env's current Road")
        if not isinstance(limits, SpeedLimits):
            raise ValueError(f"limits must be a SpeedLimits, got {type(limits).__name__}")
        self.limits = limits
        self._road = road
        self._for_road: Any = None
        self._profile: SpeedProfile | None = None

    @classmethod
    def from_env(cls, env, limits: SpeedLimits) -> "RoadSpeed":
        """The road speed of ``env`` (a BicyclePlanarEnv, wrapped or not)."""
        base = getattr(env, "unwrapped", env)
        return cls(lambda: base.road, limits)

    def profile(self) -> SpeedProfile:
        """The profile of the road the env holds now."""
        road = self._road()
        if road is None:
            raise ValueError("the env has no road (road=None): a road speed needs one")
        if road is not self._for_road:
            self._profile = speed_profile(road, self.limits)
            self._for_road = road
        return self._profile

    def speed_at(self, s) -> np.ndarray:
        """Target speed [m/s] at arc length(s) s [m] of the current road."""
        return self.profile().speed_at(s)


class ProfileSpeedController:
    """A :class:`SpeedController` whose target is the road's speed profile
    ``lead_time`` ahead of the vehicle instead of the env's constant target speed.

    It has the speed controller's interface (``reset``, ``torque_command``, ``act``),
    so :class:`agents.controllers.BaselineDriver` combines it with any lateral
    controller.
    """

    def __init__(self, speed: SpeedController, road_speed: RoadSpeed, *,
                 lead_time: float = DEFAULT_SPEED_LEAD_TIME):
        if not isinstance(speed, SpeedController):
            raise ValueError(f"speed must be a SpeedController, got {type(speed).__name__}")
        if not isinstance(road_speed, RoadSpeed):
            raise ValueError(f"road_speed must be a RoadSpeed, got {type(road_speed).__name__}")
        if isinstance(lead_time, bool) or not isinstance(lead_time, (int, float)) or not (
                math.isfinite(lead_time) and lead_time >= 0):
            raise ValueError(f"lead_time must be a finite number >= 0 s, got {lead_time!r}")
        self.speed = speed
        self.road_speed = road_speed
        self.lead_time = float(lead_time)

    @classmethod
    def from_env(cls, env, limits: SpeedLimits, *, lead_time: float = DEFAULT_SPEED_LEAD_TIME,
                 **speed_kwargs) -> "ProfileSpeedController":
        """Track the speed profile of ``env``'s road within ``limits``;
        ``speed_kwargs`` go to :meth:`SpeedController.from_env`."""
        return cls(SpeedController.from_env(env, **speed_kwargs), RoadSpeed.from_env(env, limits),
                   lead_time=lead_time)

    def reset(self) -> None:
        """Start an episode: clear the PI integrator."""
        self.speed.reset()

    def target_speed(self, info: Mapping[str, float]) -> float:
        """The speed [m/s] asked for now: the profile ``lead_time`` ahead."""
        ahead = info["s"] + max(info["vx"], 0.0) * self.lead_time
        return float(self.road_speed.speed_at(ahead))

    def torque_command(self, obs, info: Mapping[str, float]) -> float:
        """Normalized torque command in [-1, 1] toward the road's speed."""
        return self.speed.torque_command(obs, {**info, "target_speed": self.target_speed(info)})

    def act(self, obs, info: Mapping[str, float]) -> np.ndarray:
        """[0, torque command]: speed only, wheels straight."""
        return np.array([0.0, self.torque_command(obs, info)], dtype=np.float32)

    __call__ = act
