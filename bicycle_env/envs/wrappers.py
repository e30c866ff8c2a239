"""Gymnasium wrappers of a ``BicyclePlanar`` env for handling-test style driving.

* :class:`PhysicalActions`: the action in physical units, steer [rad] and wheel
  torque [N m], rescaled to the env's normalised action by its ``max_steer`` /
  ``max_torque`` (and, with ``full_inputs``, ``max_torque_rear`` / ``max_steer_rear``);
  a value beyond a limit is refused, not clipped.
* :class:`HoldSpeed`: a speed controller drives the front torque so that Vx holds a
  set speed, and the action is the steer alone (as ISO 4138 / 7401 drive a car).

They stack: ``PhysicalActions(HoldSpeed(env, 20.0))`` takes the steer in radians.
Both need the single env (``BicyclePlanarEnv``, made directly or with
``gymnasium.make``, wrapped or not).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..vehicle.dynamics import INPUT_NAMES, front_torque_for
from .spec import INPUT_LIMIT_ATTRIBUTES, INPUT_UNITS

#: Relative slack on the limits of :class:`PhysicalActions`: a value equal to a limit
#: must pass despite rounding (0.3 rad given as 0.1 * 3).
LIMIT_TOLERANCE = 1e-12
#: :class:`HoldSpeed`'s default gains: the loop with the feed-forward is a double
#: integrator under PI feedback, s^2 + kp s + ki = 0, which these make critically
#: damped with a natural frequency of 1 rad/s (a speed error decays like
#: (1 + t) exp(-t), t in s).
HOLD_SPEED_PROPORTIONAL_GAIN = 2.0   # 1/s
HOLD_SPEED_INTEGRAL_GAIN = 1.0       # 1/s^2


def bicycle_base_env(env: gym.Env, wrapper: str, also: tuple[str, ...] = ()) -> gym.Env:
    """``env.unwrapped``, checked to be a BicyclePlanar env for the wrapper named
    ``wrapper``: it has the input limits (INPUT_LIMIT_ATTRIBUTES), ``full_inputs``,
    ``dt``, ``params`` and the attributes ``also``."""
    base = env.unwrapped
    missing = [name for name in (*INPUT_LIMIT_ATTRIBUTES, "full_inputs", "dt", "params", *also)
               if not hasattr(base, name)]
    if missing:
        raise ValueError(f"{wrapper} needs a BicyclePlanar env; {type(base).__name__} lacks {missing}")
    return base


def _hold_speed_in(env: gym.Env) -> "HoldSpeed | None":
    while isinstance(env, gym.Wrapper):
        if isinstance(env, HoldSpeed):
            return env
        env = env.env
    return None


class PhysicalActions(gym.ActionWrapper):
    """The action in physical units: (steer [rad], torque_front [N m]), or with
    ``full_inputs=True`` (steer, torque_front, torque_rear [N m], steer_rear [rad]);
    over a :class:`HoldSpeed` wrapper, the steer alone (steer, and steer_rear with
    ``full_inputs``). Each entry is divided by the env's limit for it (``max_steer``,
    ``max_torque``, ``max_torque_rear``, ``max_steer_rear``) into the normalised
    action the env takes, so that the env applies the given value (to an ulp of the
    division and the env's multiplication back). The action space is the box of the
    limits (float64).

    Raises:
        ValueError: at ``step``, for an action of the wrong shape, not finite, or with
            an entry beyond its limit (by more than LIMIT_TOLERANCE relative), naming
            the entry, its value and the limit: the env itself would clip it silently.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = bicycle_base_env(env, "PhysicalActions")
        hold = _hold_speed_in(env)
        if hold is not None:
            indices = (0, 3) if base.full_inputs else (0,)
        else:
            indices = tuple(range(4 if base.full_inputs else 2))
        self.names = tuple(INPUT_NAMES[k] for k in indices)
        self.units = tuple(INPUT_UNITS[k] for k in indices)
        self._attributes = tuple(INPUT_LIMIT_ATTRIBUTES[k] for k in indices)
        #: Each entry's limit (the env's max_steer, max_torque, ...), SI.
        self.limits = np.array([float(getattr(base, name)) for name in self._attributes])
        self.action_space = spaces.Box(-self.limits, self.limits, dtype=np.float64)

    def action(self, action):
        values = np.asarray(action, dtype=np.float64)
        if values.shape != self.limits.shape:
            raise ValueError(f"action must be {len(self.names)} values {self.names}, got shape {values.shape}")
        for name, unit, attribute, value, limit in zip(self.names, self.units, self._attributes, values,
                                                       self.limits):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            if abs(value) > limit * (1.0 + LIMIT_TOLERANCE):
                raise ValueError(f"{name} = {value:g} {unit} is beyond the env's {attribute} = {limit:g} {unit}; "
                                 f"make the env with {attribute} >= {abs(value):g}")
        return np.clip(values / self.limits, -1.0, 1.0)


class HoldSpeed(gym.Wrapper):
    """Holds the longitudinal speed Vx at ``speed`` [m/s] with the front wheel torque,
    so that the action is the steer alone: the env's normalised steer command in
    [-1, 1] (with ``full_inputs=True``: steer and rear steer; the rear torque is 0).

    The controller, each control period, from the last ``info`` (the state at the
    start of the period and the front tire's force) and the period's steer delta::

        e  = speed - Vx
        I += e dt                         (held while the torque saturates: anti-windup)
        a  = kp e + ki I                  (the commanded dVx/dt)
        Qf = Rfe (m (a - r Vy) + Fyf sin delta + F_drag + F_roll) / cos delta

    clipped to the env's ``max_torque``. The last line is
    ``dynamics.front_torque_for``, the Vx equation solved for the torque: the
    feed-forward of the force the steered front tire takes away (Fyf sin delta), the r
    Vy coupling and the resistances, so that the PI feedback (kp =
    HOLD_SPEED_PROPORTIONAL_GAIN = 2 1/s, ki = HOLD_SPEED_INTEGRAL_GAIN = 1 1/s^2:
    critically damped at 1 rad/s) only takes up what the feed-forward misses (the
    change of Fyf over the period, rear steer, the nonlinear tire's drive-force
    limit). ``tests/test_wrappers.py``, the report's vehicle at 20 m/s, both tires,
    with and without resistances: within 0.01 m/s of the set speed through a turn-in
    or a step steer of 0.06 rad (ay 3.6 m/s^2), and within 1e-4 m/s once settled, 7 s
    later.

    ``speed`` may be changed between steps; ``reset`` clears the integral.
    ``info["speed_hold_torque"]`` is the torque it applied [N m].
    """

    def __init__(self, env: gym.Env, speed: float, proportional_gain: float = HOLD_SPEED_PROPORTIONAL_GAIN,
                 integral_gain: float = HOLD_SPEED_INTEGRAL_GAIN):
        super().__init__(env)
        base = bicycle_base_env(env, "HoldSpeed")
        for label, value in (("speed", speed), ("proportional_gain", proportional_gain),
                             ("integral_gain", integral_gain)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0.0:
                raise ValueError(f"HoldSpeed {label} must be a finite number >= 0, got {value!r}")
        if env.action_space.shape != ((4,) if base.full_inputs else (2,)):
            raise ValueError(f"HoldSpeed needs the env's own action (steer, torque[, ...]), got an action space "
                             f"of shape {env.action_space.shape}")
        self.speed = float(speed)
        self.proportional_gain = float(proportional_gain)
        self.integral_gain = float(integral_gain)
        self._full = bool(base.full_inputs)
        self.action_space = spaces.Box(-1.0, 1.0, (2 if self._full else 1,), dtype=np.float32)
        self._integral = 0.0
        self._info: dict[str, Any] | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._integral = 0.0
        self._info = info
        return obs, info

    def torque(self, steer: float) -> float:
        """The front torque [N m] for the next period under the steer ``steer`` [rad]
        (advances the integral)."""
        if self._info is None:
            raise RuntimeError("call reset() before step()")
        base = self.env.unwrapped
        info = self._info
        vx = float(info["vx"])
        error = self.speed - vx
        integral = self._integral + error * base.dt
        accel = self.proportional_gain * error + self.integral_gain * integral
        torque = front_torque_for(accel, vx, float(info["vy"]), float(info["yaw_rate"]), steer,
                                  float(info["fy_front"]), base.params)
        limit = float(base.max_torque)
        if abs(torque) <= limit:
            self._integral = integral
        return min(max(torque, -limit), limit)

    def step(self, action):
        command = np.asarray(action, dtype=np.float64)
        if command.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape} (the steer"
                             f"{' and rear steer' if self._full else ''}), got {command.shape}")
        base = self.env.unwrapped
        steer_cmd = min(max(float(command[0]), -1.0), 1.0)
        torque = self.torque(steer_cmd * float(base.max_steer)) if math.isfinite(steer_cmd) else 0.0
        inner = [steer_cmd if math.isfinite(command[0]) else command[0], torque / float(base.max_torque)]
        if self._full:
            inner += [0.0, command[1]]
        obs, reward, terminated, truncated, info = self.env.step(np.array(inner, dtype=np.float64))
        self._info = info
        return obs, reward, terminated, truncated, {**info, "speed_hold_torque": torque}
