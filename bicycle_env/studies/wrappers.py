"""Gymnasium wrappers: replay a scenario's schedule, and monitor Gacc / K_us.

* :class:`ScenarioReplay` drives any ``BicyclePlanar`` env (made directly or with
  ``gymnasium.make``, wrapped or not) with a :class:`~bicycle_env.studies.catalogue.Scenario`'s
  inputs in place of the agent's action, and records the trajectory.
* :class:`HandlingMonitor` is the Gymnasium-side hook for watching the report's
  handling metrics while anything (an agent, a script) drives the env, without
  stable-baselines3: it adds the running ``gacc`` and ``kus`` estimates to ``info``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from ..envs.spec import INPUT_LIMIT_ATTRIBUTES
from ..envs.wrappers import bicycle_base_env
from .metrics import HandlingEstimator, QuasiSteady
from ..vehicle.params import VehicleParams
from .scenario import CHANNELS, STEP_COUNT_TOLERANCE, Scenario, Trajectory

#: Relative slack when checking a schedule against the env's limits (a limit equal
#: to the peak must pass despite rounding).
LIMIT_TOLERANCE = 1e-12
#: The env's control period may differ from the scenario's by this much [s] before
#: the replay warns that the schedule is sampled on another grid.
DT_TOLERANCE = 1e-12


class ScenarioReplay(gym.Wrapper):
    """Play ``scenario``'s inputs on ``env`` and record every step.

    ``step(action)`` ignores ``action`` (pass ``None`` or anything): the input held
    over the period from t to t + dt is the scenario's (its schedule at the period's
    midpoint, or its closed-loop driver's output from the last ``info``), sent to the
    env as the command input / limit. ``reset()`` starts at the scenario's initial
    state unless ``options`` say otherwise. The episode is truncated once the
    scenario's duration is reached. :meth:`trajectory` returns what was recorded.

    Args:
        env: a BicyclePlanar env; it needs ``full_inputs=True`` if the scenario uses
            rear torque or rear steer, and limits (``max_steer``, ...) that cover the
            scenario's scheduled inputs (:func:`~bicycle_env.studies.catalogue.env_limits` gives
            ones that apply them exactly); closed-loop commands saturate at the env's
            limits. The schedule is sampled on the env's own ``dt``.
        scenario: what to play.
        vehicle: which vehicle of a multi-vehicle scenario this env is.

    Raises:
        ValueError: if the env cannot apply the scenario's inputs.
    """

    def __init__(self, env: gym.Env, scenario: Scenario, vehicle: int = 0):
        super().__init__(env)
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
        if not (isinstance(vehicle, int) and 0 <= vehicle < scenario.n_vehicles):
            raise ValueError(f"vehicle must be in 0..{scenario.n_vehicles - 1}, got {vehicle!r}")
        base = bicycle_base_env(env, "ScenarioReplay", also=("road",))
        self.scenario = scenario
        self.vehicle = vehicle
        if scenario.road is not None and base.road is None:
            raise ValueError(f"scenario {scenario.name!r} runs on road {scenario.road!r}; the env has none")
        limits = np.array([float(getattr(base, a)) for a in INPUT_LIMIT_ATTRIBUTES])
        self._n_action = len(CHANNELS) if base.full_inputs else 2
        # Channel order (steer, torque_front, torque_rear, steer_rear) = the action's.
        for k, (channel, attribute) in enumerate(zip(CHANNELS, INPUT_LIMIT_ATTRIBUTES)):
            if channel in scenario.controllers and getattr(scenario.controllers[channel], "until", None) is None:
                continue  # a closed-loop command saturates at the env's limit like an agent's
            schedule = scenario.schedule(channel, vehicle)
            peak = 0.0 if schedule is None else schedule.peak
            if peak == 0.0:
                continue
            if k >= self._n_action:
                raise ValueError(f"scenario {scenario.name!r} drives {channel}: make the env with "
                                 "full_inputs=True")
            if peak > limits[k] * (1.0 + LIMIT_TOLERANCE):
                raise ValueError(f"scenario {scenario.name!r} needs |{channel}| up to {peak:g} but "
                                 f"the env's {attribute} is {limits[k]:g}; make the env with "
                                 f"{attribute} >= {peak:g} (see bicycle_env.studies.runner.env_limits)")
        self._limits = limits[: self._n_action]
        self.dt = float(base.dt)
        if abs(self.dt - scenario.dt) > DT_TOLERANCE:
            gym.logger.warn(f"ScenarioReplay: env dt {self.dt} s differs from the scenario's "
                            f"{scenario.dt} s; the schedule is sampled every {self.dt} s")
        self.n_steps = int(math.ceil(scenario.duration / self.dt - STEP_COUNT_TOLERANCE))
        self._infos: list[dict[str, Any]] | None = None
        self._k = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options is None:
            options = {"state": dict(self.scenario.initial_state)}
        obs, info = self.env.reset(seed=seed, options=options)
        self._infos = [info]
        self._k = 0
        return obs, info

    def scheduled_inputs(self) -> np.ndarray:
        """The physical inputs (steer, torque_front, torque_rear, steer_rear) [SI] the
        next step will apply."""
        if self._infos is None:
            raise RuntimeError("call reset() before step()")
        base = self.env.unwrapped
        return self.scenario.inputs_at(self._k * self.dt, self._infos[-1], base.road,
                                       base.params, self.vehicle)

    def step(self, action=None):
        command = self.scheduled_inputs()[: self._n_action] / self._limits
        obs, reward, terminated, truncated, info = self.env.step(command)
        self._infos.append(info)
        self._k += 1
        truncated = bool(truncated or self._k >= self.n_steps)
        return obs, reward, terminated, truncated, info

    def trajectory(self) -> Trajectory:
        """The run so far: row 0 at reset, one row per step."""
        if self._infos is None:
            raise RuntimeError("call reset() first: nothing recorded")
        base = self.env.unwrapped
        return Trajectory.from_infos(self._infos, self.dt, scenario=self.scenario.name,
                                     tire=str(base.tire), params=base.params)


class HandlingMonitor(gym.Wrapper):
    """Adds the running handling estimates to every ``info`` (Gymnasium-side hook).

    ``info["gacc"]`` is the mean (ay/g)/delta_f and ``info["gacc_rhs"]`` the mean
    Vx^2/(g L + Vx^2 K_us) over the quasi-steady samples of the current episode;
    ``info["kus"]`` is the K_us estimate [rad/g] from all quasi-steady samples seen so
    far (nan until there are enough). :attr:`estimator` holds the
    :class:`~bicycle_env.studies.metrics.HandlingEstimator` itself.
    """

    def __init__(self, env: gym.Env, params: VehicleParams | None = None,
                 quasi_steady: QuasiSteady | None = None):
        super().__init__(env)
        base = env.unwrapped
        if params is None:
            params = getattr(base, "params", None)
        self.estimator = HandlingEstimator(float(base.dt), params, quasi_steady)

    def _annotate(self, info: dict[str, Any]) -> dict[str, Any]:
        est = self.estimator
        return {**info, "gacc": est.gacc(), "gacc_rhs": est.gacc_rhs(), "kus": est.kus()}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.estimator.end_episode()
        self.estimator.reset_window()
        self.estimator.update(info)
        return obs, self._annotate(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.estimator.update(info)
        return obs, reward, terminated, truncated, self._annotate(info)
