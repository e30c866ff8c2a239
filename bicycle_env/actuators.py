"""Actuators between the action and the vehicle, and noise between the vehicle and the
observation: plain, validated data and the small compiled functions the kernels apply.

:class:`Actuators` (all off by default, which is the ideal actuator of the v0 ids):

* ``delay_steps`` k: the command applied in a control period is the action given k
  periods before (zeros before the first action); exact to the step.
* ``steer_lag`` tau_s [s] and ``torque_lag`` tau_q [s]: a first-order lag
  tau u' = u_target - u on the steer angles (front and rear) and the wheel torques.
  The target is held over each period, and the applied input is the lag's exact
  discretisation at the start of the period, held over it:
  u_n = u_target + (u_{n-1} - u_target) exp(-dt / tau). A step of the target from 0
  to 1 is applied as 1 - exp(-n dt / tau) in the n-th period, the continuous step
  response at t = n dt.
* ``steer_rate_limit`` [rad/s]: the applied steer angles (front and rear) change by
  at most steer_rate_limit * dt per period, after the lag.

The applied inputs are the actuators' state: they are in the info (``steer``,
``torque_front``, ...), in the record (so they pickle and the vector env carries
them), and ``reset(options={"state": {"steer": ...}})`` sets them. The observation's
"previous command" entries and the reward's steer-rate term stay the agent's own
commands.

:class:`ObservationNoise`: zero-mean Gaussian noise of a standard deviation per
measured quantity (SI units), added to that quantity before it is scaled into the
observation (and before clipping; the info keeps the true values). The draws come
from a counter-based stream keyed at each reset from the episode's stream
(``episode_rng.counter_normal``), so the same seed gives the same noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

#: The largest ``Actuators.delay_steps`` (the record keeps this many past commands).
MAX_DELAY_STEPS = 8


def _non_negative(label: str, value, *, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{label} must be a real number, got {value!r}")
    if math.isnan(value) or value < 0.0 or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{label} must be {'>= 0 or inf' if allow_inf else 'finite and >= 0'}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Actuators:
    """The steer and torque actuators (see the module docstring).

    Attributes:
        steer_rate_limit: largest rate of the applied steer angles [rad/s]; ``inf``: none.
        steer_lag: first-order time constant of the steer angles [s]; 0: none.
        torque_lag: first-order time constant of the wheel torques [s]; 0: none.
        delay_steps: control periods between an action and its application, 0 to
            ``MAX_DELAY_STEPS``.
    """

    steer_rate_limit: float = math.inf
    steer_lag: float = 0.0
    torque_lag: float = 0.0
    delay_steps: int = 0

    def __post_init__(self) -> None:
        rate = _non_negative("Actuators.steer_rate_limit", self.steer_rate_limit, allow_inf=True)
        if not rate > 0.0:
            raise ValueError(f"Actuators.steer_rate_limit must be > 0 (inf: no limit), got {rate!r}")
        object.__setattr__(self, "steer_rate_limit", rate)
        for name in ("steer_lag", "torque_lag"):
            object.__setattr__(self, name, _non_negative(f"Actuators.{name}", getattr(self, name)))
        delay = self.delay_steps
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) \
                or not 0 <= delay <= MAX_DELAY_STEPS:
            raise ValueError(f"Actuators.delay_steps must be an integer in [0, {MAX_DELAY_STEPS}], got {delay!r}")
        object.__setattr__(self, "delay_steps", int(delay))

    @property
    def ideal(self) -> bool:
        """Whether every actuator is off (the command is applied as given)."""
        return self == Actuators()

    def lag_retention(self, lag: float, dt: float) -> float:
        """exp(-dt / lag): the share of the previous input a period keeps (0 without lag)."""
        return math.exp(-dt / lag) if lag > 0.0 else 0.0


#: The measured quantities ObservationNoise perturbs, in its field order.
NOISY_QUANTITIES = ("vx", "vy", "yaw_rate", "lateral_error", "heading_error")


@dataclass(frozen=True)
class ObservationNoise:
    """Standard deviations of zero-mean Gaussian sensor noise, each finite and >= 0
    (0: exact). ``vx`` enters observation entries 0 and 5 (the speed and the speed
    error come from one speed sensor), the others entries 1 to 4.

    Attributes:
        vx: longitudinal speed [m/s].
        vy: lateral speed [m/s].
        yaw_rate: yaw rate [rad/s].
        lateral_error: lateral offset from the centreline [m].
        heading_error: heading relative to the road [rad].
    """

    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0
    lateral_error: float = 0.0
    heading_error: float = 0.0

    def __post_init__(self) -> None:
        for field in fields(self):
            object.__setattr__(self, field.name, _non_negative(f"ObservationNoise.{field.name}",
                                                               getattr(self, field.name)))

    @property
    def any(self) -> bool:
        """Whether any deviation is above 0."""
        return any(getattr(self, name) > 0.0 for name in NOISY_QUANTITIES)


@njit(cache=True, inline="always")
def lagged(previous, target, retention):
    """A first-order lag's input after one period: target + (previous - target) retention."""
    return target + (previous - target) * retention


@njit(cache=True, inline="always")
def rate_limited(previous, target, max_change):
    """``target``, or ``previous`` moved towards it by ``max_change`` (> 0, or inf)
    when it is further away (so that within reach the target is met exactly)."""
    change = target - previous
    if change > max_change:
        return previous + max_change
    if change < -max_change:
        return previous - max_change
    return target
