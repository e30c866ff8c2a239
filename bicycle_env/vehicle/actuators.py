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

Each may also be a range, (low, high) or a uniform ``ParameterRange`` (integers for
``delay_steps``, each equally likely): every reset then draws the episode's value
from the episode's stream, after the start state (:func:`draw_episode_actuators`).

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

from ..common.kernels import kernel
from ..common.episode_rng import next_uniform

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

    steer_rate_limit: float | tuple = math.inf
    steer_lag: float | tuple = 0.0
    torque_lag: float | tuple = 0.0
    delay_steps: int | tuple = 0

    def __post_init__(self) -> None:
        for name in ACTUATOR_NAMES:
            value = getattr(self, name)
            low, high = _pair(value)
            if name in INTEGER_ACTUATORS:
                for end in (low, high):
                    if isinstance(end, bool) or not isinstance(end, (int, np.integer)) \
                            or not 0 <= end <= MAX_DELAY_STEPS:
                        raise ValueError(f"Actuators.{name} must be an integer in [0, {MAX_DELAY_STEPS}] "
                                         f"or a range of them, got {value!r}")
                low, high = int(low), int(high)
            else:
                low, high = (_non_negative(f"Actuators.{name}", end, allow_inf=name == "steer_rate_limit")
                             for end in (low, high))
                if name == "steer_rate_limit" and not low > 0.0:
                    raise ValueError(f"Actuators.steer_rate_limit must be > 0 (inf: no limit), got {value!r}")
            _store_range(self, name, value, low, high)

    def bounds(self, name: str) -> tuple[float, float]:
        """(low, high) of field ``name`` (equal for a fixed value)."""
        return _pair(getattr(self, name))

    @classmethod
    def from_values(cls, values) -> "Actuators":
        """The fixed actuators of one episode from its values in ACTUATOR_NAMES order
        (as the kernels keep them: INTEGER_ACTUATORS ones made ``int``)."""
        return cls(**{name: int(value) if name in INTEGER_ACTUATORS else float(value)
                      for name, value in zip(ACTUATOR_NAMES, values, strict=True)})

    @property
    def ideal(self) -> bool:
        """Whether every actuator is off (the command is applied as given)."""
        return self == Actuators()


#: Actuators' fields, in the order of their draws and of their task-array bounds.
ACTUATOR_NAMES = ("steer_rate_limit", "steer_lag", "torque_lag", "delay_steps")
N_ACTUATORS = len(ACTUATOR_NAMES)
#: The fields counted in control periods (whole numbers, each equally likely when ranged).
INTEGER_ACTUATORS = ("delay_steps",)
#: Per entry of ACTUATOR_NAMES, whether it is one of INTEGER_ACTUATORS (for the kernels).
ACTUATOR_IS_INTEGER = tuple(name in INTEGER_ACTUATORS for name in ACTUATOR_NAMES)


def _pair(value, owner: str = "Actuators") -> tuple:
    if isinstance(value, list) and len(value) == 2:
        value = tuple(value)  # a (low, high) tuple as JSON gives it back (EnvSpec.to_json)
    if isinstance(value, tuple) or (hasattr(value, "low") and hasattr(value, "high")):
        if getattr(value, "scale", "uniform") != "uniform":
            raise ValueError(f"{owner} ranges are uniform, got {value!r}")
        if isinstance(value, tuple) and len(value) != 2:
            raise ValueError(f"an {owner} range is a (low, high) pair, got {value!r}")
        low, high = (value.low, value.high) if hasattr(value, "low") else value
        return low, high
    if isinstance(value, list):
        raise ValueError(f"an {owner} range is a (low, high) pair, got {value!r}")
    return value, value


def _store_range(config, name: str, given, low, high) -> None:
    # A checked (low, high) of field ``name`` of the frozen ``config``, as the field
    # keeps it: one value when the ends are equal (a fixed setting), else the pair.
    if low > high:
        raise ValueError(f"{type(config).__name__}.{name}: low > high in {given!r}")
    object.__setattr__(config, name, low if low == high else (low, high))


@kernel(inline="always")
def _draw_between(stream, low, high):
    # A fixed value takes no draw, so that fixed actuators leave the stream alone.
    if low == high:
        return low
    return low + (high - low) * next_uniform(stream)


@kernel(inner=True)
def draw_episode_actuators(stream, bounds, out):
    """The episode's actuators: ``bounds`` (float64[2 N_ACTUATORS], (low, high) of each
    of ACTUATOR_NAMES) to ``out`` (float64[N_ACTUATORS], ACTUATOR_NAMES order), each
    ranged one drawn from ``stream`` uniformly, in that order (an INTEGER_ACTUATORS
    one a whole number, each equally likely)."""
    for k in range(N_ACTUATORS):
        low = bounds[2 * k]
        high = bounds[2 * k + 1]
        if ACTUATOR_IS_INTEGER[k] and low != high:
            out[k] = min(low + math.floor((high - low + 1.0) * next_uniform(stream)), high)
        else:
            out[k] = _draw_between(stream, low, high)


@kernel(inline="always")
def lag_retention(lag, dt):
    """exp(-dt / lag): the share of the previous input a period keeps (0 without lag)."""
    return math.exp(-dt / lag) if lag > 0.0 else 0.0


#: The measured quantities ObservationNoise perturbs, in its field order.
NOISY_QUANTITIES = ("vx", "vy", "yaw_rate", "lateral_error", "heading_error")
N_NOISY = len(NOISY_QUANTITIES)


@dataclass(frozen=True)
class ObservationNoise:
    """Standard deviations of zero-mean Gaussian sensor noise, each finite and >= 0
    (0: exact). ``vx`` enters observation entries 0 and 5 (the speed and the speed
    error come from one speed sensor), the others entries 1 to 4. Each may also be a
    range, (low, high) or a uniform ``ParameterRange``: every reset then draws the
    episode's deviation from the episode's stream, after the noise's key
    (:func:`draw_episode_noise`), so that a fixed deviation leaves the stream as it was.

    Attributes:
        vx: longitudinal speed [m/s].
        vy: lateral speed [m/s].
        yaw_rate: yaw rate [rad/s].
        lateral_error: lateral offset from the centreline [m].
        heading_error: heading relative to the road [rad].
    """

    vx: float | tuple = 0.0
    vy: float | tuple = 0.0
    yaw_rate: float | tuple = 0.0
    lateral_error: float | tuple = 0.0
    heading_error: float | tuple = 0.0

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            low, high = (_non_negative(f"ObservationNoise.{field.name}", end)
                         for end in _pair(value, "ObservationNoise"))
            _store_range(self, field.name, value, low, high)

    def bounds(self, name: str) -> tuple[float, float]:
        """(low, high) of the deviation ``name`` (equal for a fixed one)."""
        return _pair(getattr(self, name))

    @property
    def any(self) -> bool:
        """Whether any deviation can be above 0."""
        return any(self.bounds(name)[1] > 0.0 for name in NOISY_QUANTITIES)


@kernel(inner=True)
def draw_episode_noise(stream, bounds, out):
    """The episode's sensor noise: ``bounds`` (float64[2 N_NOISY], (low, high) of each
    of NOISY_QUANTITIES) to ``out`` (float64[N_NOISY]), each ranged one drawn from ``stream``
    uniformly."""
    for k in range(N_NOISY):
        out[k] = _draw_between(stream, bounds[2 * k], bounds[2 * k + 1])


@kernel(inline="always")
def lagged(previous, target, retention):
    """A first-order lag's input after one period: target + (previous - target) retention."""
    return target + (previous - target) * retention


@kernel(inline="always")
def rate_limited(previous, target, max_change):
    """``target``, or ``previous`` moved towards it by ``max_change`` (> 0, or inf)
    when it is further away (so that within reach the target is met exactly)."""
    change = target - previous
    if change > max_change:
        return previous + max_change
    if change < -max_change:
        return previous - max_change
    return target
