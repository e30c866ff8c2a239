"""A small closed-loop driver for the handling scenarios: path following and speed hold.

The ISO 3888-1 double lane change needs a driver that follows the course, and the
constant-speed tests (ISO 4138 steer ramp, ISO 7401 step steer) need one that holds
the speed. Both controllers here are plain frozen dataclasses of gains, so a
:class:`~bicycle_env.studies.catalogue.Scenario` that uses them stays printable and
serialisable; they read only the env's ``info`` (and, for the path follower, the
road's curvature profile), never the internal state.

This is deliberately not the ``agents`` package (learned or scripted lane-keeping
policies): it is a reference driver with a closed-form design, good enough to take
the vehicle through a manoeuvre the same way every time.

Path follower design
--------------------
Steady-state cornering of the linear single-track model needs the steer
``delta_ss = (L + K_us V^2 / g) kappa`` for a path of curvature kappa [1/m]
(Gillespie), so the path curvature responds to steer with the gain
``G = 1 / (L + K_us V^2 / g)`` [1/(m rad)]. Near the path the lateral error e and the
course-angle error chi (yaw + sideslip - road heading) obey ``de/dt = V chi`` and
``dchi/dt = V G (delta - delta_ss)``. With

    delta = delta_ss(kappa ahead) - k_e e - k_chi chi,
    k_e = omega^2 / (V^2 G),  k_chi = 2 zeta omega / (V G),

the error dynamics are ``e'' + 2 zeta omega e' + omega^2 e = 0``: a second-order
loop of bandwidth omega and damping zeta at every speed. omega is kept well below
the vehicle's own lateral modes (6.3 rad/s at 20 m/s for the report's vehicle), which the
design above neglects. The feed-forward reads the curvature ``preview_time`` ahead
to make up for the lag of those modes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from ..vehicle.dynamics import front_torque_for
from ..vehicle.params import VehicleParams

#: Speeds below this [m/s] are treated as this in the gain design: the loop gains
#: grow like 1/V^2 and would demand full lock at a crawl.
DRIVER_MIN_DESIGN_SPEED = 2.0

#: Default steer limit of the path follower [rad]. A power of two, so that the
#: env's command = steer / max_steer is exact in binary floating point.
DEFAULT_DRIVER_MAX_STEER = 0.5
#: Default wheel-torque limit of the speed holder [N m]; a power of two (see above).
DEFAULT_DRIVER_MAX_TORQUE = 4096.0


def _positive(owner: str, name: str, value: float, *, allow_zero: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{owner}.{name} must be {'>=' if allow_zero else '>'} 0, got {value!r}")


@dataclass(frozen=True)
class PathFollower:
    """Front-steer path follower: curvature feed-forward plus lateral and course-angle
    feedback, with gains scheduled on speed so the error loop has a fixed bandwidth.

    Attributes:
        bandwidth: natural frequency omega of the lateral-error loop [rad/s].
        damping: damping ratio zeta of the lateral-error loop [-].
        preview_time: the feed-forward uses the road curvature this far ahead,
            at the current speed [s].
        max_steer: the steer command saturates at +-max_steer [rad].
    """

    bandwidth: float = 1.5
    damping: float = 1.0
    preview_time: float = 0.15
    max_steer: float = DEFAULT_DRIVER_MAX_STEER

    def __post_init__(self) -> None:
        _positive("PathFollower", "bandwidth", self.bandwidth)
        _positive("PathFollower", "damping", self.damping)
        _positive("PathFollower", "preview_time", self.preview_time, allow_zero=True)
        _positive("PathFollower", "max_steer", self.max_steer)
        if self.max_steer >= 0.5 * math.pi:
            raise ValueError(f"PathFollower.max_steer must be below pi/2 rad, got {self.max_steer!r}")

    def steer(self, info: Mapping[str, float], road, params: VehicleParams) -> float:
        """Front steer [rad] for the vehicle described by ``info`` on ``road``.

        ``info`` needs ``vx, vy, s, lateral_error, heading_error`` [SI]; ``road`` is a
        :class:`~bicycle_env.roads.road.Road` (its ``curvature_at`` is the preview).
        """
        if road is None:
            raise ValueError("PathFollower needs a road: run the scenario on an env with a road")
        vx = float(info["vx"])
        speed = max(abs(vx), DRIVER_MIN_DESIGN_SPEED)
        kappa_ahead = float(road.curvature_at(float(info["s"]) + speed * self.preview_time))
        steer_per_curvature = params.steady_state_steer(speed, 1.0)
        # The path's tangent is the velocity direction, not the body axis: in a steady
        # corner the body yaws inside the path by the sideslip, which is no error.
        course_error = float(info["heading_error"]) + math.atan2(float(info["vy"]), speed)
        gain_per_steer = 1.0 / steer_per_curvature
        k_lateral = self.bandwidth**2 / (speed * speed * gain_per_steer)
        k_course = 2.0 * self.damping * self.bandwidth / (speed * gain_per_steer)
        steer = (steer_per_curvature * kappa_ahead - k_lateral * float(info["lateral_error"])
                 - k_course * course_error)
        return min(max(steer, -self.max_steer), self.max_steer)

    def to_dict(self) -> dict[str, Any]:
        return {"type": "PathFollower", **dataclasses.asdict(self)}


@dataclass(frozen=True)
class SpeedHold:
    """Front-wheel torque that holds the longitudinal speed Vx at ``speed``.

    It cancels the longitudinal force the steered front tire takes away
    (``Fyf sin delta``, the drag that makes the report's vehicles slow down in a
    turn) and the ``r Vy`` term, and adds proportional feedback on the speed error::

        Qf = Rfe (m gain (speed - Vx) + Fyf sin df - m r Vy) / cos df

    Attributes:
        speed: target longitudinal speed [m/s].
        gain: speed-error feedback rate [1/s]; the error decays like exp(-gain t).
        max_torque: the torque saturates at +-max_torque [N m].
        until: the time [s] from which the scenario's own schedule of the channel
            drives it instead (a brake application after a steady approach, ISO
            7975); None: the speed is held throughout.
    """

    speed: float
    gain: float = 2.0
    max_torque: float = DEFAULT_DRIVER_MAX_TORQUE
    until: float | None = None

    def __post_init__(self) -> None:
        _positive("SpeedHold", "speed", self.speed)
        _positive("SpeedHold", "gain", self.gain)
        _positive("SpeedHold", "max_torque", self.max_torque)
        if self.until is not None:
            _positive("SpeedHold", "until", self.until, allow_zero=True)

    def active(self, t: float) -> bool:
        """Whether the controller drives its channel over the period starting at ``t`` [s]."""
        return self.until is None or t < self.until

    def torque(self, info: Mapping[str, float], params: VehicleParams) -> float:
        """Front wheel torque [N m] for the vehicle described by ``info`` (needs
        ``vx, vy, yaw_rate, steer, fy_front``)."""
        torque = front_torque_for(self.gain * (self.speed - float(info["vx"])), float(info["vx"]),
                                  float(info["vy"]), float(info["yaw_rate"]), float(info["steer"]),
                                  float(info["fy_front"]), params)
        return min(max(torque, -self.max_torque), self.max_torque)

    def to_dict(self) -> dict[str, Any]:
        return {"type": "SpeedHold", **dataclasses.asdict(self)}


CONTROLLER_TYPES = {"PathFollower": PathFollower, "SpeedHold": SpeedHold}


def controller_from_dict(data: Mapping[str, Any]) -> PathFollower | SpeedHold:
    """Rebuild a controller from its :meth:`to_dict` form."""
    data = dict(data)
    kind = data.pop("type", None)
    if kind not in CONTROLLER_TYPES:
        raise ValueError(f"unknown controller type {kind!r}; expected one of {sorted(CONTROLLER_TYPES)}")
    return CONTROLLER_TYPES[kind](**data)
