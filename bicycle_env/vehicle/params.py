"""Vehicle parameters as plain, validated data.

:class:`VehicleParams` holds the physical constants of the single-track (bicycle)
model. Its defaults are the vehicle of the report ("Modelling Planar Vehicle
Dynamics using Bicycle model", Vehicle Dynamics I, 2017). Everything is SI.

The compiled kernels do not take the dataclass: they take a :data:`VehicleRow`
(:meth:`VehicleParams.to_row`), a named tuple of floats, and a batch of vehicles is a
2-D float64 array of such rows (columns :data:`P`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import namedtuple
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from ..common.kernels import kernel
from ..common.layout import index_of

#: Standard gravity [m/s^2]; the report's closed-form numbers use this value.
GRAVITY = 9.81

#: The vehicle as the compiled kernels read it, in this order: the fields, then the
#: static axle loads and reciprocals derived from them (see VehicleParams.to_row).
#: Adding an entry here and in ``to_row`` is all a new kernel parameter needs: the
#: row layouts (``P``, the block rows, per-vehicle arrays) are generated from it.
PARAM_NAMES = (
    "mass", "yaw_inertia", "a", "b", "c_front", "c_rear", "radius_front", "radius_rear",
    "mu", "shape", "fz_front", "fz_rear", "slip_speed_floor", "inv_mass", "inv_yaw_inertia",
    # the resistances (dynamics.resistance_forces): 0.5 rho C_d A [kg/m], the rolling
    # resistance c_rr m g [N] and its slope below the slip speed floor [N s/m]
    "drag_factor", "rolling_force", "rolling_slope",
    # the load transfer m h / L [kg]: the axle load moved from the front to the rear
    # axle per m/s^2 of longitudinal acceleration (dynamics.axle_loads)
    "load_transfer",
    # the Magic Formula's B, C and E per axle (tires.magic_formula_force), B and C as
    # vehicle_row derives them where the fields leave them 0
    "mf_b_front", "mf_c_front", "mf_e_front", "mf_b_rear", "mf_c_rear", "mf_e_rear",
)
N_PARAMS = len(PARAM_NAMES)
#: The kernels' vehicle: a named tuple of floats (``p.a``, ``p.mu``), which numba keeps
#: in registers, so loops over vehicles that read it still vectorise.
VehicleRow = namedtuple("VehicleRow", PARAM_NAMES)
#: Column of each entry in a parameter array (``to_array()``, or the (n, N_PARAMS)
#: array of a batch): ``P.mu``.
P = index_of(PARAM_NAMES, "ParamIndex")


#: |K_us| [rad/g] below which a vehicle is neutral steer (``characteristic_speed`` and
#: ``critical_speed`` both infinite): Fz/C of two axles with the same stiffness per unit
#: load differ only by rounding (about 1e-17).
NEUTRAL_STEER_TOLERANCE = 1e-12
#: Fields that may be 0 (a resistance left out, a Magic Formula factor derived); every
#: other field must be > 0, except SIGNED_FIELDS.
NONNEGATIVE_FIELDS = ("drag_area", "air_density", "rolling_resistance", "cg_height",
                      "mf_b_front", "mf_c_front", "mf_b_rear", "mf_c_rear")
#: Fields of either sign (the Magic Formula's curvature factors E): finite, <= FIELD_MAXIMA.
SIGNED_FIELDS = ("mf_e_front", "mf_e_rear")
#: Upper limits of fields [-]: the report's B and the Magic Formula's C at most 2 (so
#: that C atan(.) stays within [-pi, pi] and the force has the sign of the slip), its E
#: at most 1 (so that its argument B alpha - E (B alpha - atan(B alpha)) grows with alpha).
FIELD_MAXIMA = {"shape_factor": 2.0, "mf_c_front": 2.0, "mf_c_rear": 2.0, "mf_e_front": 1.0, "mf_e_rear": 1.0}
#: Air density [kg/m^3] of the ISA at sea level, 15 degC: the default of
#: ``VehicleParams.air_density``.
SEA_LEVEL_AIR_DENSITY = 1.225

_Config = TypeVar("_Config")


def from_mapping(cls: type[_Config], value: Any, argument: str) -> _Config:
    """``value`` as a ``cls`` (a frozen dataclass such as :class:`VehicleParams`):
    ``None`` gives the defaults, an instance is returned as it is, and a mapping of
    field names to values (what ``EnvSpec.to_json`` writes for a dataclass argument,
    and all rl-zoo3's ``--env-kwargs`` can pass) is validated exactly as the
    constructor validates; an unknown key is refused naming it. ``argument`` names
    the argument in the messages."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        names = [field.name for field in dataclasses.fields(cls) if field.init]
        unknown = [key for key in value if key not in names]
        if unknown:
            raise ValueError(f"{argument}: unknown {cls.__name__} field(s) {unknown}; the fields are {names}")
        return cls(**value)
    raise TypeError(f"{argument} must be a {cls.__name__} or a mapping of its fields, got {type(value).__name__}")


def _require(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"VehicleParams.{name} must be a real number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"VehicleParams.{name} must be finite, got {value!r}")
    if name in NONNEGATIVE_FIELDS:
        if not value >= 0:
            raise ValueError(f"VehicleParams.{name} must be >= 0, got {value!r}")
    elif name not in SIGNED_FIELDS and not value > 0:
        raise ValueError(f"VehicleParams.{name} must be > 0, got {value!r}")
    if name in FIELD_MAXIMA and value > FIELD_MAXIMA[name]:
        bound = "in (0, 2]" if name == "shape_factor" else f"<= {FIELD_MAXIMA[name]}"
        raise ValueError(f"VehicleParams.{name} must be {bound}, got {value!r}")


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the planar single-track vehicle (SI units).

    Defaults are the report's vehicle; ``mu`` is not given by the report and
    is chosen here as 1.0 (dry asphalt), nor is ``steering_ratio``, chosen as 16.0 (a
    passenger-car value; an assumption). ``bicycle_env.vehicle.presets`` holds published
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
        shape_factor: the report's B in Fy = A sin(B atan(C alpha / (A B))) [-]. It must
            lie in (0, 2]: then B atan(.) stays within [-pi, pi] and the force always has
            the sign of the slip angle; above 2 it reverses at large slip.
        slip_speed_floor: lower bound on |Vx| in the slip-angle denominator [m/s]. Below
            it the tires act as lateral dampers, which keeps the model finite at standstill
            and makes it converge to kinematic rolling; see ``dynamics`` for why.
        steering_ratio: overall steering ratio i_s [-]: steering-wheel angle = i_s x
            road-wheel angle. A presentation quantity (the ISO handling tests quote
            steering-wheel angles); it does not enter the dynamics or the kernels' array.
        drag_area: aerodynamic drag coefficient times frontal area C_d A [m^2]; the drag
            force 0.5 rho C_d A Vx |Vx| [N] opposes Vx. 0 (the report's model: no drag).
        air_density: air density rho [kg/m^3] of the drag force (1.225, the ISA at sea
            level, 15 degC; it acts only with drag_area > 0).
        rolling_resistance: rolling resistance coefficient c_rr [-]; the force
            c_rr m g [N] opposes Vx, falling linearly to 0 below slip_speed_floor (a
            continuous force, so that a car at rest stays at rest). 0 (the report's model).
        cg_height: height h of the CG above the ground [m]. The axle loads follow the
            longitudinal acceleration ax: Fzf = Fzf_static - m h ax / L and Fzr =
            Fzr_static + m h ax / L (quasi-static, from the acceleration at the end of
            the previous control period; ``dynamics`` module docstring), in the
            nonlinear tire's grip limit mu Fz and the drive force's. 0: the static
            loads always (the report's model).
        mf_b_front, mf_b_rear: the Magic Formula's stiffness factor B [1/rad] of each
            axle (``tire="magic_formula"``: Fy = D sin(C atan(B alpha - E (B alpha -
            atan(B alpha)))), D = mu Fz). 0 (the default): C_alpha / (mu Fz_static C), so
            that the formula's slope at zero slip, B C D, is the axle's cornering
            stiffness at its static load.
        mf_c_front, mf_c_rear: the Magic Formula's shape factor C [-], in (0, 2]. 0 (the
            default): shape_factor, so that with E = 0 the formula is the report's tire.
        mf_e_front, mf_e_rear: the Magic Formula's curvature factor E [-], at most 1
            (either sign). 0 by default.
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
    drag_area: float = 0.0
    air_density: float = SEA_LEVEL_AIR_DENSITY
    rolling_resistance: float = 0.0
    cg_height: float = 0.0
    mf_b_front: float = 0.0
    mf_c_front: float = 0.0
    mf_e_front: float = 0.0
    mf_b_rear: float = 0.0
    mf_c_rear: float = 0.0
    mf_e_rear: float = 0.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            _require(field.name, getattr(self, field.name))
        # Store plain floats so that equality, hashing and pickling do not depend on
        # whether the caller passed numpy scalars or ints.
        for field in dataclasses.fields(self):
            object.__setattr__(self, field.name, float(getattr(self, field.name)))
        # Finite fields can still give infinite derived values (mass=1e308: m g overflows;
        # a derived Magic Formula B of a shape factor near 0).
        row = self.to_row()
        for axle in ("front", "rear"):
            if not math.isfinite(getattr(row, f"mf_b_{axle}")):
                raise ValueError(f"VehicleParams.mf_b_{axle} derived as C_alpha / (mu Fz C) is not finite "
                                 f"(shape_factor={self.shape_factor!r}, mf_c_{axle}="
                                 f"{getattr(self, f'mf_c_{axle}')!r}): give mf_b_{axle}")
        if not np.all(np.isfinite(row)) or min(row.fz_front, row.fz_rear, row.inv_mass,
                                               row.inv_yaw_inertia) <= 0.0:
            raise ValueError(f"VehicleParams gives non-finite or zero derived values (static loads "
                             f"{row.fz_front!r}, {row.fz_rear!r} N, 1/mass "
                             f"{row.inv_mass!r}, 1/yaw_inertia {row.inv_yaw_inertia!r}): "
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

    def axle_loads(self, longitudinal_acceleration: float) -> tuple[float, float]:
        """(Fzf, Fzr) [N] at the body longitudinal acceleration ax [m/s^2] (quasi-static
        load transfer): Fzf = b m g / L - m h ax / L, Fzr = a m g / L + m h ax / L,
        each kept within [0, m g] (an axle that would lift carries nothing); the
        static loads when cg_height is 0. ``dynamics.axle_loads`` is the kernels' form."""
        transfer = self.mass * self.cg_height / self.wheelbase * longitudinal_acceleration
        total = self.static_load_front + self.static_load_rear
        return (min(max(self.static_load_front - transfer, 0.0), total),
                min(max(self.static_load_rear + transfer, 0.0), total))

    @property
    def understeer_gradient(self) -> float:
        """K_us = Fzf/Caf - Fzr/Car [rad/g]; > 0 understeer, < 0 oversteer."""
        return (
            self.static_load_front / self.cornering_stiffness_front
            - self.static_load_rear / self.cornering_stiffness_rear
        )

    @property
    def neutral_steer(self) -> bool:
        """|K_us| < NEUTRAL_STEER_TOLERANCE: neutral steer up to rounding."""
        return abs(self.understeer_gradient) < NEUTRAL_STEER_TOLERANCE

    @property
    def characteristic_speed(self) -> float:
        """sqrt(g L / K_us) [m/s]: the speed of peak yaw-rate gain of an understeering
        vehicle. ``inf`` for neutral steer (``neutral_steer``), ``nan`` for oversteer
        (see ``critical_speed``)."""
        k = self.understeer_gradient
        if self.neutral_steer:
            return math.inf
        if k < 0.0:
            return math.nan
        return math.sqrt(GRAVITY * self.wheelbase / k)

    @property
    def critical_speed(self) -> float:
        """sqrt(-g L / K_us) [m/s]: above it an oversteering vehicle is unstable.
        ``inf`` for neutral steer (``neutral_steer``) and understeer."""
        k = self.understeer_gradient
        if self.neutral_steer or k >= 0.0:
            return math.inf
        return math.sqrt(-GRAVITY * self.wheelbase / k)

    def steady_state_steer(self, speed: float, curvature: float) -> float:
        """Front steer [rad] of a steady turn of ``curvature`` [1/m] at ``speed`` [m/s]
        (Gillespie): delta = (L + K_us V^2 / g) kappa."""
        return (self.wheelbase + self.understeer_gradient * speed * speed / GRAVITY) * curvature

    def replace(self, **changes: float) -> "VehicleParams":
        """A copy with some fields changed (validated like a new instance)."""
        return dataclasses.replace(self, **changes)

    def to_row(self) -> VehicleRow:
        """The vehicle as the compiled kernels take it (see ``PARAM_NAMES``), built by
        :func:`vehicle_row`, the one map from fields to parameter columns."""
        return VehicleRow(*self.to_array().tolist())

    def to_array(self) -> np.ndarray:
        """``to_row()`` as a float64 array (N_PARAMS,), columns ``P``: one row of a batch's
        per-vehicle parameter array."""
        row = np.empty(N_PARAMS)
        vehicle_row(np.array([getattr(self, name) for name in FIELD_NAMES], dtype=np.float64), row)
        return row


#: The fields of ``VehicleParams`` in order: the columns of a fields row, which a
#: vehicle distribution draws into and :func:`vehicle_row` reads.
FIELD_NAMES = tuple(f.name for f in dataclasses.fields(VehicleParams))
#: Number of ``VehicleParams`` fields (``FIELD_NAMES``).
N_FIELDS = len(FIELD_NAMES)
#: Column of each field in a fields row (FIELD_NAMES order): ``F.mass``.
F = index_of(FIELD_NAMES, "FieldIndex")


@kernel(inline="always")
def static_loads(fields):
    """(Fzf, Fzr) [N] of a fields row: VehicleParams.static_load_front and _rear."""
    wheelbase = fields[F.a] + fields[F.b]
    return (fields[F.b] * fields[F.mass] * GRAVITY / wheelbase,
            fields[F.a] * fields[F.mass] * GRAVITY / wheelbase)


@kernel()
def vehicle_row(fields, row):
    """Fill ``row`` (float64[N_PARAMS], columns ``P``) from a fields row
    (float64[N_FIELDS], ``FIELD_NAMES`` order): the one map from a vehicle's fields
    to the parameters the kernels read, for VehicleParams.to_array and for the
    vehicles the kernels draw. The drag factor is 0.5 rho C_d A [kg/m] (the drag
    force over Vx |Vx|), the rolling force c_rr m g [N] (the rolling resistance above
    the slip speed floor) and its slope below the floor that over the floor; the Magic
    Formula's B and C those of the fields, or where a field is 0 C = shape_factor and
    B = C_alpha / (mu Fz_static C) (VehicleParams)."""
    fz_front, fz_rear = static_loads(fields)
    row[P.mass] = fields[F.mass]
    row[P.yaw_inertia] = fields[F.yaw_inertia]
    row[P.a] = fields[F.a]
    row[P.b] = fields[F.b]
    row[P.c_front] = fields[F.cornering_stiffness_front]
    row[P.c_rear] = fields[F.cornering_stiffness_rear]
    row[P.radius_front] = fields[F.wheel_radius_front]
    row[P.radius_rear] = fields[F.wheel_radius_rear]
    row[P.mu] = fields[F.mu]
    row[P.shape] = fields[F.shape_factor]
    row[P.fz_front] = fz_front
    row[P.fz_rear] = fz_rear
    row[P.slip_speed_floor] = fields[F.slip_speed_floor]
    row[P.inv_mass] = 1.0 / fields[F.mass]
    row[P.inv_yaw_inertia] = 1.0 / fields[F.yaw_inertia]
    row[P.drag_factor] = 0.5 * fields[F.air_density] * fields[F.drag_area]
    row[P.rolling_force] = fields[F.rolling_resistance] * fields[F.mass] * GRAVITY
    row[P.rolling_slope] = row[P.rolling_force] / fields[F.slip_speed_floor]
    row[P.load_transfer] = fields[F.mass] * fields[F.cg_height] / (fields[F.a] + fields[F.b])
    mu = fields[F.mu]
    shape = fields[F.shape_factor]
    c_front = fields[F.mf_c_front] if fields[F.mf_c_front] > 0.0 else shape
    c_rear = fields[F.mf_c_rear] if fields[F.mf_c_rear] > 0.0 else shape
    row[P.mf_c_front] = c_front
    row[P.mf_c_rear] = c_rear
    row[P.mf_b_front] = (fields[F.mf_b_front] if fields[F.mf_b_front] > 0.0
                         else fields[F.cornering_stiffness_front] / (mu * fz_front * c_front))
    row[P.mf_b_rear] = (fields[F.mf_b_rear] if fields[F.mf_b_rear] > 0.0
                        else fields[F.cornering_stiffness_rear] / (mu * fz_rear * c_rear))
    row[P.mf_e_front] = fields[F.mf_e_front]
    row[P.mf_e_rear] = fields[F.mf_e_rear]
