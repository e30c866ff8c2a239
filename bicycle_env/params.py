"""Vehicle parameters as plain, validated data.

:class:`VehicleParams` holds the physical constants of the single-track (bicycle)
model. Its defaults are the vehicle of the seed report ("Modelling Planar Vehicle
Dynamics using Bicycle model", Vehicle Dynamics I, 2017). Everything is SI.

The compiled kernels do not take the dataclass: they take the flat ``float64``
array returned by :meth:`VehicleParams.to_array`, indexed by the ``P_*``
constants of this module, so that a batch of vehicles is just a 2-D array.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

#: Standard gravity [m/s^2]; the seed report's closed-form numbers use this value.
GRAVITY = 9.81

# Indices into the array produced by VehicleParams.to_array().
P_MASS = 0
P_YAW_INERTIA = 1
P_A = 2
P_B = 3
P_C_FRONT = 4
P_C_REAR = 5
P_RADIUS_FRONT = 6
P_RADIUS_REAR = 7
P_MU = 8
P_SHAPE = 9
P_FZ_FRONT = 10
P_FZ_REAR = 11
P_SLIP_SPEED_FLOOR = 12
P_INV_MASS = 13
P_INV_YAW_INERTIA = 14
N_PARAMS = 15


def _require(name: str, value: float, *, positive: bool = True) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"VehicleParams.{name} must be a real number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"VehicleParams.{name} must be finite, got {value!r}")
    if positive and not value > 0:
        raise ValueError(f"VehicleParams.{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the planar single-track vehicle (SI units).

    Defaults are the seed report's vehicle; ``mu`` is not given by the report and
    is chosen here as 1.0 (dry asphalt), nor is ``steering_ratio``, chosen as 16.0 (a
    passenger-car value; an assumption). ``bicycle_env.vehicles`` holds published
    vehicles.

    Attributes:
        mass: vehicle mass m [kg].
        yaw_inertia: yaw moment of inertia Izz about the CG [kg m^2].
        a: CG to front axle distance [m].
        b: CG to rear axle distance [m].
        cornering_stiffness_front: front axle cornering stiffness C_alpha_f [N/rad].
        cornering_stiffness_rear: rear axle cornering stiffness C_alpha_r [N/rad].
        wheel_radius_front: front effective rolling radius R_fe [m]; Fxf = Qf / R_fe.
        wheel_radius_rear: rear effective rolling radius R_re [m]; Fxr = Qr / R_re.
        mu: tire-road friction coefficient [-]; peak force of the nonlinear tire is mu Fz.
        shape_factor: the seed's B in Fy = A sin(B atan(C alpha / (A B))) [-]. It must
            lie in (0, 2]: then B atan(.) stays within [-pi, pi] and the force always has
            the sign of the slip angle; above 2 it reverses at large slip.
        slip_speed_floor: lower bound on |Vx| in the slip-angle denominator [m/s]. Below
            it the tires act as lateral dampers, which keeps the model finite at standstill
            and makes it converge to kinematic rolling; see ``dynamics`` for why.
        steering_ratio: overall steering ratio i_s [-]: steering-wheel angle = i_s x
            road-wheel angle. A presentation quantity (the ISO handling tests quote
            steering-wheel angles); it does not enter the dynamics or the kernels' array.
    """

    mass: float = 3090.0
    yaw_inertia: float = 5980.0
    a: float = 1.65
    b: float = 1.37
    cornering_stiffness_front: float = 76666.0
    cornering_stiffness_rear: float = 186300.0
    wheel_radius_front: float = 0.32
    wheel_radius_rear: float = 0.32
    mu: float = 1.0
    shape_factor: float = 2.0
    slip_speed_floor: float = 1.0
    steering_ratio: float = 16.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            _require(field.name, getattr(self, field.name))
        if self.shape_factor > 2.0:
            raise ValueError(
                f"VehicleParams.shape_factor must be in (0, 2], got {self.shape_factor!r}"
            )
        # Store plain floats so that equality, hashing and pickling do not depend on
        # whether the caller passed numpy scalars or ints.
        for field in dataclasses.fields(self):
            object.__setattr__(self, field.name, float(getattr(self, field.name)))
        # Finite fields can still give infinite derived values (mass=1e308: m g overflows).
        derived = self.to_array()
        if not np.all(np.isfinite(derived)) or np.any(derived[[P_FZ_FRONT, P_FZ_REAR, P_INV_MASS,
                                                               P_INV_YAW_INERTIA]] <= 0.0):
            raise ValueError(f"VehicleParams gives non-finite or zero derived values (static loads "
                             f"{derived[P_FZ_FRONT]!r}, {derived[P_FZ_REAR]!r} N, 1/mass "
                             f"{derived[P_INV_MASS]!r}, 1/yaw_inertia {derived[P_INV_YAW_INERTIA]!r}): "
                             f"mass={self.mass!r}, yaw_inertia={self.yaw_inertia!r} are out of range")

    # --- derived quantities -------------------------------------------------
    @property
    def wheelbase(self) -> float:
        """L = a + b [m]."""
        return self.a + self.b

    @property
    def static_load_front(self) -> float:
        """Fzf = b m g / L [N], the front axle's static normal load."""
        return self.b * self.mass * GRAVITY / self.wheelbase

    @property
    def static_load_rear(self) -> float:
        """Fzr = a m g / L [N], the rear axle's static normal load."""
        return self.a * self.mass * GRAVITY / self.wheelbase

    @property
    def understeer_gradient(self) -> float:
        """K_us = Fzf/Caf - Fzr/Car [rad/g]; > 0 understeer, < 0 oversteer."""
        return (
            self.static_load_front / self.cornering_stiffness_front
            - self.static_load_rear / self.cornering_stiffness_rear
        )

    @property
    def characteristic_speed(self) -> float:
        """sqrt(g L / K_us) [m/s]: the speed of peak yaw-rate gain of an understeering
        vehicle. ``inf`` for neutral steer, ``nan`` for oversteer (see ``critical_speed``)."""
        k = self.understeer_gradient
        if k == 0.0:
            return math.inf
        if k < 0.0:
            return math.nan
        return math.sqrt(GRAVITY * self.wheelbase / k)

    @property
    def critical_speed(self) -> float:
        """sqrt(-g L / K_us) [m/s]: above it an oversteering vehicle is unstable.
        ``inf`` for neutral steer and understeer."""
        k = self.understeer_gradient
        if k >= 0.0:
            return math.inf
        return math.sqrt(-GRAVITY * self.wheelbase / k)

    def steady_state_steer(self, speed: float, curvature: float) -> float:
        """Front steer [rad] of a steady turn of ``curvature`` [1/m] at ``speed`` [m/s]
        (Gillespie): delta = (L + K_us V^2 / g) kappa."""
        return (self.wheelbase + self.understeer_gradient * speed * speed / GRAVITY) * curvature

    def replace(self, **changes: float) -> "VehicleParams":
        """A copy with some fields changed (validated like a new instance)."""
        return dataclasses.replace(self, **changes)

    def to_array(self) -> np.ndarray:
        """The flat float64 array the compiled kernels read (see the ``P_*`` indices)."""
        out = np.empty(N_PARAMS, dtype=np.float64)
        out[P_MASS] = self.mass
        out[P_YAW_INERTIA] = self.yaw_inertia
        out[P_A] = self.a
        out[P_B] = self.b
        out[P_C_FRONT] = self.cornering_stiffness_front
        out[P_C_REAR] = self.cornering_stiffness_rear
        out[P_RADIUS_FRONT] = self.wheel_radius_front
        out[P_RADIUS_REAR] = self.wheel_radius_rear
        out[P_MU] = self.mu
        out[P_SHAPE] = self.shape_factor
        out[P_FZ_FRONT] = self.static_load_front
        out[P_FZ_REAR] = self.static_load_rear
        out[P_SLIP_SPEED_FLOOR] = self.slip_speed_floor
        out[P_INV_MASS] = 1.0 / self.mass
        out[P_INV_YAW_INERTIA] = 1.0 / self.yaw_inertia
        return out
