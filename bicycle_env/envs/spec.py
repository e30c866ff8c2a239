"""The lane-keeping task as data: :class:`LaneKeepingSpec`.

A :class:`LaneKeepingSpec` is the task's one public, frozen description: the vehicle,
the tire and slip models, the road source, the action scaling, the observation's
preview, the reward, the episode end. :func:`LaneKeepingSpec` validates every
argument; the single env, the vector env, the SB3 adapter and the baseline agents
all read the same spec (``env.unwrapped.task``). It also builds what the kernels
take (layouts in :mod:`bicycle_env.core.layouts`): the task array
(:meth:`LaneKeepingSpec.task_array`, layout ``T``), the reset configuration
(``RC``), the nominal start state and the spaces.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from gymnasium import logger, spaces

from ..vehicle.dynamics import (
    INPUT_NAMES,
    N_INPUT,
    N_STATE,
    RK4_REAL_STABILITY_LIMIT,
    STATE_NAMES,
    low_speed_lateral_rate,
    slip_model_code,
)
from ..vehicle.actuators import (
    ACTUATOR_NAMES,
    NOISY_QUANTITIES,
    Actuators,
    ObservationNoise,
)
from ..vehicle.distributions import VehicleDistribution, fields_rows
from ..vehicle.params import FIELD_NAMES
from ..vehicle.friction import FrictionProfile, require_grip_limited_tire
from ..vehicle.params import GRAVITY, F, VehicleParams, from_mapping
from ..roads.road import DEFAULT_LANE_WIDTH, Road, random_road_max_curvature, random_road_max_knots
from ..core.layouts import (
    INFO_KEYS,
    CONTEXT_NAMES,
    CONTEXT_RANGES,
    FEATURE_ACTUATORS,
    FEATURE_CONTEXT,
    FEATURE_FRICTION_PROFILE,
    FEATURE_LOAD_TRANSFER,
    FEATURE_OBSERVATION_NOISE,
    FEATURE_VEHICLE_DRAWS,
    N_CONTEXT,
    N_OBS_FIXED,
    OBSERVATION_NAMES,
    OBS_CURVATURE_SCALE,
    PREVIEW_START,
    RESET_NAMES,
    START,
    START_SIZE,
    TASK_NAMES,
)
from ..core.road_kernels import LANE_NAMES, RD, ROAD_TABLE_NAMES, RoadStack, lane_knots
from ..roads.speed_profile import SpeedLimits, speed_profile
from ..vehicle.tires import tire_model_code

def check_numeric_info(numeric_info) -> bool:
    """The envs' ``numeric_info`` argument: True (the default) leaves the string
    ``termination_reason`` out of ``info``, so that every value is a number for readers
    that take numbers only (``termination_code`` says the same); False adds it."""
    if not isinstance(numeric_info, (bool, np.bool_)):
        raise ValueError(f"numeric_info must be True or False, got {numeric_info!r}")
    return bool(numeric_info)


def check_info_keys(info_keys) -> tuple[str, ...]:
    """The envs' ``info_keys`` argument: None for every one of ``INFO_KEYS`` (the
    default), else the keys the info should hold, each once, in the order given
    (``termination_code`` is always there); a step builds a smaller info faster."""
    if info_keys is None:
        return INFO_KEYS
    if isinstance(info_keys, str):
        raise ValueError(f"info_keys must be a sequence of info keys or None, got the string {info_keys!r}")
    try:
        keys = tuple(info_keys)
    except TypeError:
        raise ValueError(f"info_keys must be a sequence of info keys or None, got {info_keys!r}") from None
    unknown = [key for key in keys if key not in INFO_KEYS]
    if unknown:
        raise ValueError(f"unknown info key(s) {unknown}; expected some of {list(INFO_KEYS)}")
    if len(set(keys)) != len(keys):
        raise ValueError(f"info_keys names a key twice: {list(keys)}")
    return keys


def check_reset_options(options, allowed: tuple[str, ...], note: str = "") -> dict[str, Any]:
    """An env's ``reset(options=...)``: None (returned as {}) or a dict whose keys are
    among ``allowed``; ``note`` ends the message that refuses another key."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset options {unknown}; the options are "
                         f"{' and '.join(repr(key) for key in allowed)}{note}")
    return options


#: The env attribute (a LaneKeepingSpec field) holding each input's limit, and the
#: limit's unit, in INPUT_NAMES order: a command of +-1 is +- that limit.
INPUT_LIMIT_ATTRIBUTES = ("max_steer", "max_torque", "max_torque_rear", "max_steer_rear")
INPUT_UNITS = ("rad", "N m", "N m", "rad")
if len(INPUT_LIMIT_ATTRIBUTES) != len(INPUT_NAMES) or len(INPUT_UNITS) != len(INPUT_NAMES):
    raise ImportError("INPUT_LIMIT_ATTRIBUTES and INPUT_UNITS must name every input of INPUT_NAMES")

#: Steps per episode of the registered lane-keeping ids and the vector env's default
#: (50 s at the default dt of 0.05 s).
MAX_EPISODE_STEPS = 1000


#: The fewest RK4 substeps per control period an env takes when ``substeps`` is not
#: given: the report's vehicle needs 4 at the default 0.05 s (2 would put its 119.5 1/s
#: low-speed rate at 2.99 times the step, past RK4's 2.785), and 4 is the accuracy
#: docs/physics.md section 6 records (5.6e-7 of each state's range), which a vehicle
#: soft enough for 2 keeps.
MIN_DEFAULT_SUBSTEPS = 4


def stable_substeps(params: VehicleParams, dt: float) -> int:
    """The fewest even RK4 substeps per control period of ``dt`` [s] that integrate
    the vehicle's low-speed lateral modes stably: rate * dt / substeps <=
    RK4_REAL_STABILITY_LIMIT, with the rate of ``dynamics.low_speed_lateral_rate``
    (what :meth:`LaneKeepingSpec.check_vehicle` requires)."""
    rate = low_speed_lateral_rate(params)
    substeps = max(2, 2 * math.ceil(rate * dt / RK4_REAL_STABILITY_LIMIT / 2))
    while rate * dt / substeps > RK4_REAL_STABILITY_LIMIT:  # against rounding at the boundary
        substeps += 2
    return substeps


#: Spin-out's default sideslip bound [rad] (``max_sideslip``; see
#: ``core.layouts.SPIN_MIN_SPEED``): kinematic rolling at full steer stays below
#: 0.2 rad, a recoverable slide below about 0.15 rad.
DEFAULT_MAX_SIDESLIP = 0.35
#: Curvature preview distances ahead of the vehicle [m].
DEFAULT_PREVIEW_DISTANCES = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0)
#: How a previewed curvature kappa [1/m] becomes an observation entry
#: (``curvature_scaling``), and the curvature that each maps to +-1:
#: ``"linear"``: clip(kappa / 0.02), full scale at a 50 m radius, which a generated road
#: never exceeds but a circuit's hairpin (0.13-0.17 1/m) does;
#: ``"signed_sqrt"``: sign(kappa) sqrt(min(|kappa| / 0.25, 1)), full scale at a 4 m
#: radius, so hairpins stay apart while a gentle bend keeps its resolution (0.002 1/m
#: reads 0.09, 0.02 reads 0.28, 0.13 reads 0.72).
CURVATURE_SCALINGS = {"linear": OBS_CURVATURE_SCALE, "signed_sqrt": 0.25}
#: How the lateral error e [m] becomes its observation entry (``lateral_error_scaling``),
#: with edge the distance from the centreline to the lane's edge on the vehicle's side:
#: ``"edge"``: clip(e / edge), linear, so that +-1 is the edge and a centimetre on a
#: circuit 6 m wide reads 0.0017;
#: ``"asinh"``: asinh(e / e0) / asinh(edge / e0) with e0 the value here [m], still +-1
#: at the edge, but linear within about e0 of the centreline with a slope of
#: 1 / (e0 asinh(edge / e0)) per metre, which depends on the lane's width only through
#: a logarithm: a centimetre reads 0.036 at a 6 m edge and 0.046 at 1.8 m.
LATERAL_ERROR_SCALINGS = {"edge": 0.0, "asinh": 0.05}
#: Generated roads are this long [m]: at the default 20 m/s a 1000-step (50 s)
#: episode covers 1000 m, so an agent that holds the target speed never reaches the end.
DEFAULT_ROAD_LENGTH = 2500.0
ROAD_NAMES = ("random", "straight", "circle", "double_lane_change")
#: ``target_speed="road"``: the target speed is the road's speed profile.
ROAD_TARGET_SPEED = "road"
#: A random start on an open road (``random_start=True``) is drawn from this fraction
#: of its length from the start, so that the episode has the rest of the road ahead;
#: on a closed road from the whole lap.
RANDOM_START_FRACTION = 0.5


def default_speed_limits(max_lateral_acceleration: float) -> SpeedLimits:
    """The limits of ``target_speed="road"`` without ``speed_limits``: 20 m/s on
    straights (the generated roads' design speed), ``max_lateral_acceleration`` in
    bends, and accelerating at 1.5 and braking at 2 m/s^2, inside the 2.5 m/s^2 the
    default front-wheel torque limit gives the default vehicle (2500 N m / 0.32 m /
    3090 kg)."""
    return SpeedLimits(max_speed=20.0, max_lateral_acceleration=max_lateral_acceleration,
                       max_acceleration=1.5, max_deceleration=2.0)


@dataclass(frozen=True)
class RewardWeights:
    """The lane-keeping reward's weights and scales::

        reward = progress * centring
                 - heading    * min(1, (heading_error / heading_scale)^2)
                 - speed      * min(1, ((vx - v_target) / speed_scale)^2)
                 - steer_rate * min(1, ((steer_cmd - previous steer_cmd) / steer_rate_scale)^2)
                 - torque     * torque_cmd^2

    with progress = clip(ds/dt / v_target, 0, 1) the speed along the centreline over
    the step and ::

        centring = (1 - fine_centring) exp(-(lateral_error / lateral_scale)^2)
                   + fine_centring exp(-(lateral_error / fine_lateral_scale)^2)

    (``fine_centring = 0`` by default: the wide Gaussian alone). A share of the narrow
    one pays for the last centimetres, which the wide one hardly tells apart, while
    the wide one keeps paying for progress away from the centreline. Each penalty
    term is in [0, 1], so a step earns at most 1 and at least ``min_reward``. The
    Gaussian centring term still pays for a few centimetres (0.99 at 5 cm with the
    default 0.5 m scale), which a quadratic over the half lane width (0.9992 at 5 cm)
    would not. Each term is in ``info`` (``REWARD_TERMS``).
    """

    heading: float = 0.1
    speed: float = 0.3
    steer_rate: float = 0.1
    torque: float = 0.02
    lateral_scale: float = 0.5       # m
    heading_scale: float = 0.5       # rad
    speed_scale: float = 2.0         # m/s
    steer_rate_scale: float = 0.1    # change of the normalized steer command per step
    fine_centring: float = 0.0       # share of the centring paid by the narrow Gaussian
    fine_lateral_scale: float = 0.05  # m

    def __post_init__(self) -> None:
        for name in ("heading", "speed", "steer_rate", "torque"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                               and value >= 0):
                raise ValueError(f"RewardWeights.{name} must be a finite number >= 0, got {value!r}")
        if isinstance(self.fine_centring, bool) or not (isinstance(self.fine_centring, (int, float))
                                                        and 0.0 <= self.fine_centring <= 1.0):
            raise ValueError(f"RewardWeights.fine_centring must be a number in [0, 1], got {self.fine_centring!r}")
        for name in ("lateral_scale", "heading_scale", "speed_scale", "steer_rate_scale", "fine_lateral_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                               and value > 0):
                raise ValueError(f"RewardWeights.{name} must be a finite number > 0, got {value!r}")

    @property
    def min_reward(self) -> float:
        """The lowest reward one step can give."""
        return -(self.heading + self.speed + self.steer_rate + self.torque)


def _require_centreline_in_lane(road: Road, label: str) -> None:
    # The task measures the lateral error from the centreline, which a start puts the
    # vehicle on, and scales it by the distance to the edge on its side: a centreline
    # outside the lane would start every episode off it and flip that scale's sign.
    # The edges are piecewise linear in s, so their knots decide.
    b = road.boundaries
    for row, side in ((1, "left"), (2, "right")):
        outside = np.flatnonzero(b[row] <= 0.0)
        if len(outside):
            k = outside[0]
            raise ValueError(f"{label} ({road.name!r}): its centreline leaves the lane, at s = {b[0, k]:g} m the "
                             f"{side} edge is {b[row, k]:g} m from it (it must be > 0 on both sides); give "
                             f"the lane's own centre as the centreline")


def fields_features(fields: np.ndarray) -> int:
    """The kernels' features (``core.layouts.FEATURE_*``) that driving the vehicles of
    the field rows ``fields`` (..., N_FIELDS; ``vehicle.params.F``) needs:
    FEATURE_LOAD_TRANSFER where one has a CG height above the ground, else none."""
    return FEATURE_LOAD_TRANSFER if np.any(np.asarray(fields)[..., F.cg_height] > 0.0) else 0


def vehicle_features(vehicle: VehicleParams) -> int:
    """:func:`fields_features` of the one vehicle ``vehicle``."""
    return fields_features(fields_rows((vehicle,)))


def distribution_features(distribution: VehicleDistribution) -> int:
    """The kernels' features that drawing from ``distribution`` needs:
    FEATURE_VEHICLE_DRAWS, and FEATURE_LOAD_TRANSFER where it can draw a CG height
    above the ground (``distribution.bounds("cg_height")``: a vehicle that has one,
    which a scale keeps, or a range that reaches above 0)."""
    return FEATURE_VEHICLE_DRAWS | (FEATURE_LOAD_TRANSFER if distribution.bounds("cg_height")[1] > 0.0 else 0)


@dataclass(frozen=True)
class LaneKeepingSpec:
    """The lane-keeping task, validated and frozen. Its fields are the arguments of
    :class:`bicycle_env.BicyclePlanarEnv` (whose docstring gives their units and
    defaults) less ``render_mode``; constructing one refuses a bad argument with a
    ``ValueError`` naming it. ``road`` is the road *source*: a name from
    ``ROAD_NAMES``, a :class:`Road`, a sequence of Roads (a road set: one drawn per
    episode; kept as a tuple), or None (the open-loop vehicle).

    Everything the envs derive from it is a method or property here: the spaces,
    the fixed road (:meth:`fixed_road`), the kernels' task array
    (:meth:`task_array`), the reset configuration and the nominal start.
    """

    params: VehicleParams = VehicleParams()
    tire: str = "linear"
    slip: str = "small_angle"
    road: str | Road | tuple[Road, ...] | None = "random"
    target_speed: float | str = 20.0
    dt: float = 0.05
    substeps: int | None = None
    max_steer: float = 0.3
    max_torque: float = 2500.0
    full_inputs: bool = False
    max_torque_rear: float = 2500.0
    max_steer_rear: float = 0.1
    lane_width: float = DEFAULT_LANE_WIDTH
    road_length: float = DEFAULT_ROAD_LENGTH
    road_max_lateral_acceleration: float = 0.3 * GRAVITY
    circle_radius: float = 150.0
    preview_distances: tuple[float, ...] = DEFAULT_PREVIEW_DISTANCES
    curvature_scaling: str = "linear"
    lateral_error_scaling: str = "edge"
    reward_weights: RewardWeights = RewardWeights()
    max_sideslip: float = DEFAULT_MAX_SIDESLIP
    random_start: bool = False
    speed_limits: SpeedLimits | None = None
    context_obs: bool = False
    actuators: Actuators = Actuators()
    observation_noise: ObservationNoise = ObservationNoise()
    friction_profile: FrictionProfile | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalise the fields once, here
        if not isinstance(self.params, VehicleDistribution):
            set_(self, "params", from_mapping(VehicleParams, self.params, "params"))
        set_(self, "reward_weights", from_mapping(RewardWeights, self.reward_weights, "reward_weights"))
        tire_model_code(self.tire)
        slip_model_code(self.slip)
        for name in ("target_speed", "dt", "max_steer", "max_torque", "max_torque_rear", "max_steer_rear",
                     "lane_width", "road_length", "circle_radius", "road_max_lateral_acceleration",
                     "max_sideslip"):
            value = getattr(self, name)
            if name == "target_speed" and isinstance(value, str) and value == ROAD_TARGET_SPEED:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number"
                                 + (f" or {ROAD_TARGET_SPEED!r}" if name == "target_speed" else "")
                                 + f", got {value!r}")
            set_(self, name, float(value))
        substeps = self.substeps
        # Not a field: replace() and as_kwargs() give None again, so that another
        # vehicle gets its own count.
        self.__dict__["_substeps_given"] = substeps is not None
        if substeps is None:
            substeps = self._default_substeps()
        elif isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 2 \
                or substeps % 2:
            # Even: the road coordinates step with the vehicle state at mid-period.
            raise ValueError(f"substeps must be an even integer >= 2 or None (automatic), got {substeps!r}")
        set_(self, "substeps", int(substeps))
        for name in ("max_steer", "max_steer_rear"):
            if getattr(self, name) >= 0.5 * math.pi:
                raise ValueError(f"{name} must be below pi/2 rad, got {getattr(self, name)!r}")
        set_(self, "full_inputs", bool(self.full_inputs))
        preview = np.asarray(self.preview_distances, dtype=np.float64)
        if preview.ndim != 1 or not np.all(np.isfinite(preview)) or np.any(preview < 0):
            raise ValueError(f"preview_distances must be finite distances >= 0 m, got "
                             f"{self.preview_distances!r}")
        set_(self, "preview_distances", tuple(float(d) for d in preview))
        if not isinstance(self.curvature_scaling, str) or self.curvature_scaling not in CURVATURE_SCALINGS:
            raise ValueError(f"curvature_scaling must be one of {tuple(CURVATURE_SCALINGS)}, got "
                             f"{self.curvature_scaling!r}")
        if not isinstance(self.lateral_error_scaling, str) or self.lateral_error_scaling not in LATERAL_ERROR_SCALINGS:
            raise ValueError(f"lateral_error_scaling must be one of {tuple(LATERAL_ERROR_SCALINGS)}, got "
                             f"{self.lateral_error_scaling!r}")
        road = self.road
        if isinstance(road, (list, tuple)):
            if not road:
                raise ValueError("road: a road set must hold at least one Road, got an empty sequence")
            for k, member in enumerate(road):
                if not isinstance(member, Road):
                    raise ValueError(f"road[{k}] must be a Road, got {type(member).__name__}")
            set_(self, "road", tuple(road))
        elif road is not None and not isinstance(road, Road) and (not isinstance(road, str)
                                                                   or road not in ROAD_NAMES):
            raise ValueError(f"road must be one of {ROAD_NAMES}, a Road, a sequence of Roads, or None, "
                             f"got {road!r}")
        for k, member in enumerate(self.road if isinstance(self.road, tuple) else (self.road,)):
            if isinstance(member, Road):
                _require_centreline_in_lane(member, "road" if not isinstance(self.road, tuple) else f"road[{k}]")
        if not isinstance(self.random_start, (bool, np.bool_)):
            raise ValueError(f"random_start must be True or False, got {self.random_start!r}")
        set_(self, "random_start", bool(self.random_start))
        for option, on in (("target_speed='road'", self.road_speed), ("random_start=True", self.random_start)):
            if on and (self.road is None or self.random_road):
                raise ValueError(f"{option} needs a fixed road or a road set, not road={self.road!r}")
        if self.road_speed:
            limits = self.speed_limits
            try:
                limits = default_speed_limits(self.road_max_lateral_acceleration) if limits is None \
                    else from_mapping(SpeedLimits, limits, "speed_limits")
            except TypeError as error:
                if not isinstance(limits, Mapping):
                    raise
                raise ValueError(f"speed_limits: {error}") from None  # a mapping short of a field
            set_(self, "speed_limits", limits)
        elif self.speed_limits is not None:
            raise ValueError(f"speed_limits are for target_speed='road', got target_speed={self.target_speed!r}")
        if not isinstance(self.context_obs, (bool, np.bool_)):
            raise ValueError(f"context_obs must be True or False, got {self.context_obs!r}")
        set_(self, "context_obs", bool(self.context_obs))
        set_(self, "actuators", from_mapping(Actuators, self.actuators, "actuators"))
        set_(self, "observation_noise", from_mapping(ObservationNoise, self.observation_noise,
                                                     "observation_noise"))
        if self.friction_profile is not None:
            if isinstance(self.friction_profile, Mapping):  # as EnvSpec.to_json writes it
                set_(self, "friction_profile", from_mapping(FrictionProfile, self.friction_profile,
                                                            "friction_profile"))
            if not isinstance(self.friction_profile, FrictionProfile):
                raise ValueError(f"friction_profile must be a FrictionProfile, a mapping of its fields, or "
                                 f"None, got {type(self.friction_profile).__name__}")
            require_grip_limited_tire(self.tire, "a friction profile")
            if self.road is None:
                raise ValueError("a friction profile lies along a road's arc length: it needs a road, "
                                 "not road=None")
        if isinstance(self.params, VehicleDistribution):
            self.check_distribution(self.params)
            if self.context_obs:
                self._warn_clipped_context(self.params)
        else:
            self.check_vehicle(self.params)
        if self.friction_profile is not None:
            self._require_patches_on_the_road()

    def _require_patches_on_the_road(self) -> None:
        # A patch that starts at or beyond the end of every road (an open road's end, a
        # circuit's lap, where s wraps) would never be driven on: most likely a typo in
        # its arc length, or a profile meant for another road.
        # A random road is at least road_length long and may run on by a bend: a patch
        # must start within road_length.
        if isinstance(self.road, (Road, tuple)):
            longest, what = max(road.length for road in self.stack_roads()), "the longest road"
        else:
            longest, what = self.road_length, "road_length"
        for k, patch in enumerate(self.friction_profile.patches):
            if patch.start >= longest:
                raise ValueError(f"friction_profile patch {k} starts at s = {patch.start:g} m, at or beyond the "
                                 f"end of {what} ({longest:g} m): it would never be driven on")

    @staticmethod
    def _warn_clipped_context(distribution: VehicleDistribution) -> None:
        # Beyond CONTEXT_RANGES an entry clips: vehicles that differ would look alike.
        for name in CONTEXT_NAMES:
            low, high = distribution.bounds(name)
            ref_low, ref_high = CONTEXT_RANGES[name]
            if low < ref_low or high > ref_high:
                logger.warn(f"context_obs: the distribution's {name} spans [{low:g}, {high:g}], beyond the "
                            f"context's reference range [{ref_low:g}, {ref_high:g}]; the entry clips there")

    @property
    def distribution(self) -> VehicleDistribution | None:
        """The distribution each reset draws its vehicle from, or None (``params`` is
        the one vehicle)."""
        return self.params if isinstance(self.params, VehicleDistribution) else None

    @property
    def first_vehicle(self) -> VehicleParams:
        """The vehicle before the first reset: ``params``, or the distribution's first."""
        return self.params if self.distribution is None else self.params.vehicles[0]

    @property
    def substeps_given(self) -> bool:
        """Whether ``substeps`` was given (False: chosen for the vehicle, see
        :meth:`_default_substeps`)."""
        return self.__dict__.get("_substeps_given", True)

    def _default_substeps(self) -> int:
        # substeps=None: the fewest even count from MIN_DEFAULT_SUBSTEPS up that every
        # vehicle params can be (a distribution's every draw, by its stiffest corners)
        # integrates stably.
        if isinstance(self.params, VehicleDistribution):
            vehicles = [vehicle for _, _, vehicle in self._stiffest_draws(self.params)]
        else:
            vehicles = [self.params]
        return max(MIN_DEFAULT_SUBSTEPS, *(stable_substeps(vehicle, self.dt) for vehicle in vehicles))

    def covering(self, vehicles) -> "LaneKeepingSpec":
        """This task with its chosen (not given) substeps raised, if need be, to what
        each of ``vehicles`` needs (VehicleParams, or mappings of their fields; others
        are left for the caller to refuse): the vector env's sequence of vehicles.
        Itself when substeps were given or already suffice."""
        if self.substeps_given:
            return self
        needed = self.substeps
        for vehicle in vehicles:
            try:
                needed = max(needed, stable_substeps(from_mapping(VehicleParams, vehicle, "params"), self.dt))
            except (TypeError, ValueError):
                continue
        if needed == self.substeps:
            return self
        spec = self.replace(substeps=needed)
        spec.__dict__["_substeps_given"] = False
        return spec

    @staticmethod
    def _stiffest_draws(distribution: VehicleDistribution):
        # (k, worst, vehicle) for the four stiffest vehicles the distribution can draw
        # from each of its base vehicles k (see check_distribution); worst holds the
        # fields they share.
        for k, base in enumerate(distribution.vehicles):
            one = dataclasses.replace(distribution, vehicles=(base,), weights=None)
            low = {name: one.bounds(name)[0] for name in FIELD_NAMES}
            high = {name: one.bounds(name)[1] for name in FIELD_NAMES}
            worst = dict(low, cornering_stiffness_front=high["cornering_stiffness_front"],
                         cornering_stiffness_rear=high["cornering_stiffness_rear"])
            for a in (low["a"], high["a"]):
                for b in (low["b"], high["b"]):
                    yield k, worst, VehicleParams(**dict(worst, a=a, b=b))

    def check_distribution(self, distribution: VehicleDistribution) -> None:
        """Refuse a distribution that could draw a vehicle :meth:`check_vehicle` refuses,
        or a friction range with the linear tire. The lateral rate grows with the
        stiffnesses and falls with mass, yaw inertia and the slip speed floor, and it is
        convex in (a, b) (the largest eigenvalue of a sum of rank-one terms linear in
        them), so its largest value over the distribution's bounds is at a corner of
        theirs: checking those four vehicles of each of its base vehicles covers every
        draw."""
        if distribution.varies_friction:
            require_grip_limited_tire(self.tire, "a VehicleDistribution with a mu range")
        for k, worst, vehicle in self._stiffest_draws(distribution):
            try:
                self.check_vehicle(vehicle)
            except ValueError as error:
                raise ValueError(
                    f"params: the VehicleDistribution can draw from its vehicles[{k}] a vehicle as "
                    f"light and stiff as mass={worst['mass']:g} kg, yaw_inertia="
                    f"{worst['yaw_inertia']:g} kg m^2, stiffnesses "
                    f"{worst['cornering_stiffness_front']:g}, {worst['cornering_stiffness_rear']:g} "
                    f"N/rad, slip_speed_floor={worst['slip_speed_floor']:g} m/s: {error}") from None

    def check_vehicle(self, params: VehicleParams) -> None:
        """Refuse a vehicle this task cannot integrate stably: a stiff, light vehicle's
        lateral modes near standstill can be too fast for the RK4 step, and the
        integration would then diverge (to inf) instead of the vehicle."""
        if not isinstance(params, VehicleParams):
            raise TypeError(f"params must be a VehicleParams, got {type(params).__name__}")
        rate = low_speed_lateral_rate(params)
        if rate * self.dt / self.substeps > RK4_REAL_STABILITY_LIMIT:
            needed = 2 * math.ceil(rate * self.dt / RK4_REAL_STABILITY_LIMIT / 2)
            raise ValueError(
                f"substeps={self.substeps} is too few for this vehicle at dt={self.dt}: its lateral "
                f"dynamics below the slip speed floor decay at {rate:.0f} 1/s, beyond what RK4 "
                f"integrates stably with a {1e3 * self.dt / self.substeps:.1f} ms step; use substeps >= "
                f"{needed} (or a larger VehicleParams.slip_speed_floor)")

    def checked_params_option(self, value, label: str = "options['params']") -> VehicleParams:
        """``value`` of a ``reset(options={"params": ...})``, checked: a VehicleParams
        this task can integrate (a ValueError naming ``label`` otherwise)."""
        if not isinstance(value, VehicleParams):
            raise ValueError(f"{label} must be a VehicleParams, got {type(value).__name__}")
        try:
            self.check_vehicle(value)
        except ValueError as error:
            raise ValueError(f"{label}: {error}") from None
        return value

    def as_kwargs(self) -> dict:
        """The fields by name: the env arguments that make this task (``substeps`` None
        where it was chosen for the vehicle, so that another vehicle gets its own)."""
        kwargs = {f.name: getattr(self, f.name) for f in fields(self)}
        if not self.substeps_given:
            kwargs["substeps"] = None
        return kwargs

    def replace(self, **changes) -> "LaneKeepingSpec":
        """A copy with some fields changed (validated like a new spec)."""
        return type(self)(**{**self.as_kwargs(), **changes})

    # --- derived ----------------------------------------------------------------
    @property
    def tire_model(self) -> int:
        """The ``tires.TIRE_*`` code."""
        return tire_model_code(self.tire)

    @property
    def slip_model(self) -> int:
        """The ``dynamics.SLIP_*`` code."""
        return slip_model_code(self.slip)

    @property
    def n_action(self) -> int:
        return N_INPUT if self.full_inputs else 2

    @property
    def road_speed(self) -> bool:
        """Whether the target speed is the road's speed profile (``target_speed="road"``)."""
        return isinstance(self.target_speed, str)

    @property
    def kernel_features(self) -> int:
        """The kernels' features code (``core.layouts.FEATURE_*`` bits): the optional
        stages this task runs, which its kernels compile (those without them compile
        faster): the task array's "actuated", "friction_start", "noisy" and
        "n_context" settings, and with a vehicle distribution its draws and, where it
        can draw a CG height, load transfer (:func:`distribution_features`), with a
        vehicle of a CG height load transfer. A vehicle that reset options give may
        need load transfer besides: :func:`vehicle_features`."""
        return ((FEATURE_ACTUATORS if not self.actuators.ideal else 0)
                | (FEATURE_FRICTION_PROFILE if self.friction_profile is not None else 0)
                | (FEATURE_OBSERVATION_NOISE if self.observation_noise.any else 0)
                | (FEATURE_CONTEXT if self.n_context > 0 else 0)
                | (distribution_features(self.params) if isinstance(self.params, VehicleDistribution)
                   else vehicle_features(self.params)))

    @property
    def road_set(self) -> bool:
        """Whether each reset draws the episode's road from a set (``road=[...]``)."""
        return isinstance(self.road, tuple)

    @property
    def lane_table(self) -> bool:
        """Whether the kernels read a RoadStack's lane table and lap data: for a given
        Road or road set, a road target speed or random starts. The generated and
        named roads otherwise keep the constant half lane and no laps."""
        return isinstance(self.road, (Road, tuple)) or self.road_speed or self.random_start

    @property
    def nominal_target_speed(self) -> float:
        """The target speed [m/s] as one number: ``target_speed``, or with
        ``target_speed="road"`` the speed limits' ``max_speed``."""
        return self.speed_limits.max_speed if self.road_speed else self.target_speed

    def stack_roads(self) -> tuple[Road, ...]:
        """The roads of a lane-table task (see :attr:`lane_table`), in RoadStack order."""
        if self.road_set:
            return self.road
        return (self.fixed_road(),)

    def speed_knots(self, road: Road) -> tuple[np.ndarray, np.ndarray] | None:
        """(s [m], v^2 [m^2/s^2]) knots of the road's target speed with
        ``target_speed="road"`` (speed_profile within ``speed_limits``), else None."""
        if not self.road_speed:
            return None
        knots = speed_profile(road, self.speed_limits).as_array()
        return knots[0], knots[1]

    def road_stack(self, n_vehicles: int, road: Road | None = None) -> RoadStack:
        """The RoadStack the kernels drive, for ``n_vehicles`` vehicles. Lane-table
        tasks: every road of :meth:`stack_roads` with its lane table, lap data and
        samples (each vehicle on road 0 until a reset draws one). Random roads: one
        road per vehicle, room for the knots each reset draws (the straight of 2 knots
        until then). Otherwise the one ``road`` (the fixed road, or None for none) with
        placeholders."""
        road_index = np.zeros(n_vehicles, dtype=np.int64)
        if self.random_road:
            return RoadStack(np.arange(n_vehicles, dtype=np.int64),
                             np.zeros((n_vehicles, 3, random_road_max_knots(self.road_length))),
                             np.full(n_vehicles, 2, dtype=np.int64),
                             np.zeros((1, len(LANE_NAMES), 2)), np.zeros((1, len(ROAD_TABLE_NAMES))),
                             np.zeros((1, 2, 1)))
        if not self.lane_table:
            profile = np.zeros((3, 0)) if road is None else road.profile
            return RoadStack(road_index, np.array(profile)[None], np.array([profile.shape[1]], dtype=np.int64),
                             np.zeros((1, len(LANE_NAMES), 2)), np.zeros((1, len(ROAD_TABLE_NAMES))),
                             np.zeros((1, 2, 1)))
        roads = self.stack_roads()
        lanes = [lane_knots(r, *(self.speed_knots(r) or ())) for r in roads]
        stack = RoadStack(
            road_index,
            np.zeros((len(roads), 3, max(len(r.knot_s) for r in roads))),
            np.array([len(r.knot_s) for r in roads], dtype=np.int64),
            np.zeros((len(roads), len(LANE_NAMES), max(lane.shape[1] for lane in lanes))),
            np.zeros((len(roads), len(ROAD_TABLE_NAMES))),
            np.zeros((len(roads), 2, max(len(r.s) for r in roads))))
        for k, (r, lane) in enumerate(zip(roads, lanes)):
            profile = r.profile
            stack.profiles[k, :, :profile.shape[1]] = profile
            stack.lanes[k, :, :lane.shape[1]] = lane
            stack.samples[k, 0, :len(r.s)] = r.x
            stack.samples[k, 1, :len(r.s)] = r.y
            table = stack.table[k]
            table[RD.lap_length] = r.length if r.closed else 0.0
            table[RD.lap_heading] = profile[2, -1] - profile[2, 0] if r.closed else 0.0
            table[RD.n_lane_knots] = lane.shape[1]
            table[RD.sample_spacing] = r.sample_spacing
            table[RD.n_samples] = len(r.s)
            if self.random_start:
                table[RD.start_span] = r.length if r.closed else RANDOM_START_FRACTION * r.length
        return stack

    @property
    def random_road(self) -> bool:
        """Whether every reset draws a new road."""
        return isinstance(self.road, str) and self.road == "random"

    @property
    def random_road_max_curvature(self) -> float:
        """The largest curvature [1/m] of the random roads: the tightest bend needs
        ``road_max_lateral_acceleration`` at ``target_speed``."""
        return random_road_max_curvature(self.nominal_target_speed, self.road_max_lateral_acceleration)

    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (self.n_action,), dtype=np.float32)

    @property
    def n_context(self) -> int:
        """Context entries at the end of the observation (N_CONTEXT, or 0)."""
        return N_CONTEXT if self.context_obs else 0

    def observation_structure(self) -> dict[str, int]:
        """The observation's parts in order, each with its number of entries, as MuJoCo
        v5 envs publish theirs: the fixed entries (``OBSERVATION_NAMES``, one each), the
        curvature preview, the target-speed preview (0 unless ``target_speed="road"``)
        and the context (0 unless ``context_obs``; its entries ``CONTEXT_NAMES``)."""
        n_preview = len(self.preview_distances)
        return {**dict.fromkeys(OBSERVATION_NAMES, 1), "curvature_preview": n_preview,
                "target_speed_preview": n_preview if self.road_speed else 0, "context": self.n_context}

    def observation_space(self) -> spaces.Box:
        # A road target speed adds its preview after the curvature's; the context follows.
        n_preview = len(self.preview_distances) * (2 if self.road_speed else 1)
        return spaces.Box(-1.0, 1.0, (N_OBS_FIXED + n_preview + self.n_context,), dtype=np.float32)

    def fixed_road(self) -> Road | None:
        """The road of a named or given road source; for ``"random"`` the straight that
        stands in until the first reset draws one; for a road set its first road."""
        road = self.road
        if road is None or isinstance(road, Road):
            return road
        if isinstance(road, tuple):
            return road[0]
        if road in ("straight", "random"):
            return Road.straight(self.road_length, lane_width=self.lane_width)
        if road == "circle":
            return Road.circle(self.circle_radius, self.road_length, lane_width=self.lane_width)
        return Road.double_lane_change(self.road_length, lane_width=self.lane_width)

    def drawn_road(self, roads: RoadStack, i: int) -> Road | None:
        """The road a reset drew for vehicle ``i`` of ``roads`` (the RoadStack the
        reset filled): a random road built from its knots, or the one of the road set;
        None where the task's road is fixed (no draw)."""
        if self.random_road:
            return Road.random_from_knots(roads.profiles[i], int(roads.n_knots[i]), lane_width=self.lane_width)
        if self.road_set:
            return self.road[int(roads.road_index[i])]
        return None

    def nominal_start(self, road: Road | None) -> dict[str, float]:
        """The un-randomised start on ``road``: its start pose at the target speed (the
        road's there with ``target_speed="road"``; the origin, yaw 0, without a road)."""
        start = dict.fromkeys(STATE_NAMES, 0.0)
        start["vx"] = self.nominal_target_speed
        if self.road_speed and road is not None:
            start["vx"] = float(speed_profile(road, self.speed_limits).speed_at(0.0))
        if road is not None:
            start["x"] = road.start_x
            start["y"] = road.start_y
            start["yaw"] = road.start_heading
        return start

    def nominal_state(self, road: Road | None, given: dict[str, float] | None = None) -> np.ndarray:
        """``nominal_start`` as a float64[START_SIZE] start state, with the state and
        applied-input values ``given`` by name (a reset's ``options["state"]``) in
        their place: the pose and velocities; with ``given`` on ``road``, the pose's
        road coordinates (else 0: a start drawn on a road replaces them, and a start
        without a road has none); the applied inputs (0 unless given); the actuators
        and the noise key 0, for the reset's draws to fill."""
        values = given or {}
        start = self.nominal_start(road)
        start.update({k: v for k, v in values.items() if k in STATE_NAMES})
        state = np.zeros(START_SIZE)
        state[:N_STATE] = [start[k] for k in STATE_NAMES]
        if road is not None and given is not None:
            state[N_STATE:START.applied_steer] = road.to_frenet(start["x"], start["y"], start["yaw"])[:2]
        for k, name in enumerate(INPUT_NAMES):
            state[START.applied_steer + k] = values.get(name, 0.0)
        return state

    def task_array(self, road: Road | None) -> np.ndarray:
        """The task constants for the kernels (layout ``T``, then the preview), on
        ``road`` (its lane width; the spec's without a road). Roads of the same lane
        width share one array, which the kernels only read: the single env draws a
        random road at every reset, and the array is not rebuilt each time."""
        half_lane = 0.5 * (road.lane_width if road is not None else self.lane_width)
        built = self.__dict__.setdefault("_task_arrays", {})
        task = built.get(half_lane)
        if task is None:
            task = built[half_lane] = self._build_task_array(half_lane)
        return task

    def check_pickled_layout(self) -> None:
        """Refuse (ValueError) this spec, an unpickled one, unless it has every field of
        this version and each task array it built is the one this version builds: the
        kernels read the task array by this version's offsets (layouts.T), without
        bounds checks. Both envs' ``__setstate__`` call it."""
        current = all(field.name in self.__dict__ for field in fields(self)) and all(
            np.array_equal(task, self._build_task_array(half_lane), equal_nan=True)
            for half_lane, task in self.__dict__.get("_task_arrays", {}).items())
        if not current:
            raise ValueError("this env was pickled by a bicycle_env whose task settings or task array differ from "
                             "this version's: make the env anew")

    def _build_task_array(self, half_lane: float) -> np.ndarray:
        reward = self.reward_weights
        max_sideslip = self.max_sideslip
        values = {
            "dt": self.dt, "substeps": self.substeps, "tire": self.tire_model, "slip": self.slip_model,
            "max_steer": self.max_steer, "max_torque": self.max_torque,
            "max_torque_rear": self.max_torque_rear, "max_steer_rear": self.max_steer_rear,
            "target_speed": self.nominal_target_speed,
            "half_lane": half_lane,
            "max_sideslip": max_sideslip,
            # |vy| / |vx| at the sideslip limit, for sideslip_exceeds (the cone test).
            "sideslip_slope": math.tan(max_sideslip if max_sideslip < 0.5 * math.pi
                                       else math.pi - min(max_sideslip, math.pi)),
            "w_heading": reward.heading, "w_speed": reward.speed, "w_steer_rate": reward.steer_rate,
            "w_torque": reward.torque, "lateral_scale": reward.lateral_scale,
            "heading_scale": reward.heading_scale, "speed_scale": reward.speed_scale,
            "steer_rate_scale": reward.steer_rate_scale,
            "n_action": self.n_action, "n_preview": len(self.preview_distances),
            "curvature_scale": CURVATURE_SCALINGS[self.curvature_scaling],
            "curvature_sqrt": float(self.curvature_scaling == "signed_sqrt"),
            "lateral_asinh_scale": LATERAL_ERROR_SCALINGS[self.lateral_error_scaling],
            "w_fine_centring": reward.fine_centring, "fine_lateral_scale": reward.fine_lateral_scale,
            "lane_table": float(self.lane_table), "road_speed": float(self.road_speed),
            "n_context": self.n_context,
            "actuated": float(not self.actuators.ideal),
            **{f"{name}_{end}": bound for name in ACTUATOR_NAMES
               for end, bound in zip(("low", "high"), self.actuators.bounds(name))},
            "noisy": float(self.observation_noise.any),
            **{f"noise_{name}_{end}": bound for name in NOISY_QUANTITIES
               for end, bound in zip(("low", "high"), self.observation_noise.bounds(name))},
        }
        # NaN stands for the vehicle's mu, which a distribution draws at each reset.
        edges, mu = (np.zeros(0), np.zeros(0)) if self.friction_profile is None \
            else self.friction_profile.as_arrays(None)
        values["n_friction_edges"] = len(edges)
        # After the preview distances and the context's centres and inverse half-widths.
        values["friction_start"] = 0.0 if self.friction_profile is None \
            else PREVIEW_START + len(self.preview_distances) + 2 * N_CONTEXT
        low, high = np.array([CONTEXT_RANGES[name] for name in CONTEXT_NAMES]).T
        return np.concatenate([[values[name] for name in TASK_NAMES], self.preview_distances,
                               0.5 * (low + high), 2.0 / (high - low), edges, mu])

    def reset_config(self, road: Road | None) -> np.ndarray:
        """The reset configuration for the batched kernels (layout ``RC``)."""
        values = {"start_x": road.start_x if road is not None else 0.0,
                  "start_y": road.start_y if road is not None else 0.0,
                  "random_road": float(self.random_road), "on_road": float(self.road is not None),
                  "road_length": self.road_length, "max_curvature": self.random_road_max_curvature,
                  "road_set": float(self.road_set)}
        return np.array([values[name] for name in RESET_NAMES])
