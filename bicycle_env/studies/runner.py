"""The scenario runner: plays a :class:`~bicycle_env.studies.scenario.Scenario` on
:class:`~bicycle_env.envs.single_env.BicyclePlanarEnv` through
:class:`~bicycle_env.studies.wrappers.ScenarioReplay` and returns a
:class:`~bicycle_env.studies.scenario.Trajectory`: the time grid and every ``info`` quantity
as arrays. Multi-vehicle scenarios (the report's understeer pair) run one env per
vehicle, stepped in lockstep, and return one trajectory per vehicle.
"""

from __future__ import annotations

import math

from ..envs.single_env import BicyclePlanarEnv
from ..vehicle.params import VehicleParams
from .scenario import STEP_COUNT_TOLERANCE, Scenario
from .wrappers import ScenarioReplay

#: Longest RK4 step the runner takes [s] (the env's default: 0.05 s / 4 substeps).
#: docs/physics.md (section 6) measures the RK4 error at 1.2e-4 to 1.7e-4 of each
#: state's range with 0.05 s steps, 4.8e-7 to 6.3e-7 at 0.0125 s.
MAX_RK4_STEP = 0.0125
#: The env needs a positive target speed; a scenario starting at rest uses this [m/s]
#: (only the observation scaling reads it; the state is given exactly at reset).
STANDSTILL_TARGET_SPEED = 1.0
#: Steer limit of a scenario whose every steer is zero [rad]: any positive value
#: does; a power of two keeps the command exact.
UNUSED_LIMIT = 1.0


def exact_limit(peak: float, below: float | None = None) -> float:
    """The smallest power of two >= ``peak`` (at least 2^-20): with it as the env's
    limit, the command input / limit and the env's command * limit are exact in
    binary floating point, so the env applies exactly the scheduled input. If that
    power of two is not below ``below`` (steer must stay under pi/2), ``peak``
    itself is returned (then the round trip is exact to 1 ulp)."""
    if peak <= 0:
        return UNUSED_LIMIT
    limit = 2.0 ** max(math.ceil(math.log2(peak)), -20)
    if below is not None and limit >= below:
        if peak >= below:
            raise ValueError(f"an input peak of {peak!r} is not below the limit {below!r}")
        return peak
    return limit


def env_limits(scenario: Scenario) -> dict[str, float]:
    """The env keyword limits (max_steer, max_torque, max_torque_rear,
    max_steer_rear) that let it apply every input of ``scenario`` exactly."""
    half_pi = 0.5 * math.pi
    return {
        "max_steer": exact_limit(scenario.input_peak("steer"), half_pi),
        "max_torque": exact_limit(scenario.input_peak("torque_front")),
        "max_torque_rear": exact_limit(scenario.input_peak("torque_rear")),
        "max_steer_rear": exact_limit(scenario.input_peak("steer_rear"), half_pi),
    }


def substeps_for(dt: float) -> int:
    """RK4 substeps per control period so that no step exceeds MAX_RK4_STEP; even and
    at least 2, as the env requires (its road coordinates step at mid-period)."""
    n = max(1, int(math.ceil(dt / MAX_RK4_STEP - STEP_COUNT_TOLERANCE)))
    return n + n % 2


def make_scenario_env(scenario: Scenario, params: VehicleParams | None = None,
                      tire: str = "linear", slip: str = "small_angle",
                      substeps: int | None = None, **env_kwargs):
    """A :class:`~bicycle_env.envs.single_env.BicyclePlanarEnv` set up for ``scenario``: its road,
    control period, four-input action and limits that apply the inputs exactly."""
    speed = scenario.initial_speed
    kwargs = dict(params=params, tire=tire, slip=slip, road=scenario.road,
                  target_speed=speed if speed > 0 else STANDSTILL_TARGET_SPEED,
                  dt=scenario.dt, substeps=substeps or substeps_for(scenario.dt),
                  full_inputs=True, **env_limits(scenario))
    kwargs.update(env_kwargs)
    return BicyclePlanarEnv(**kwargs)


def run_scenario(scenario: Scenario, params: VehicleParams | None = None, tire: str = "linear",
                 slip: str = "small_angle", substeps: int | None = None, **env_kwargs):
    """Play ``scenario`` on BicyclePlanarEnv and record it.

    Args:
        scenario: what to run.
        params: the vehicle (default: the report's).
        tire: ``"linear"`` or ``"nonlinear"``.
        slip: the env's slip-angle model.
        substeps: RK4 steps per control period (default: enough for MAX_RK4_STEP).
        **env_kwargs: passed on to the env (they override the runner's choices).

    Returns:
        A :class:`Trajectory` for a one-vehicle scenario; for an n-vehicle scenario a
        tuple of n trajectories on the same time grid (the vehicles are stepped in
        lockstep, one env each). A run stops early if the env terminates (only on a
        road: off lane, spin-out, road end); ``termination_reason`` says why.
    """
    params = params or VehicleParams()
    replays = [ScenarioReplay(make_scenario_env(scenario, params, tire, slip, substeps, **env_kwargs),
                              scenario, vehicle=k) for k in range(scenario.n_vehicles)]
    for replay in replays:
        replay.reset()
    running = list(replays)
    while running:
        for replay in list(running):
            _, _, terminated, truncated, _ = replay.step(None)
            if terminated or truncated:
                running.remove(replay)
    trajectories = tuple(replay.trajectory() for replay in replays)
    for replay in replays:
        replay.close()
    return trajectories[0] if scenario.n_vehicles == 1 else trajectories
