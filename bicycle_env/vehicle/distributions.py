"""Distributions over vehicles: what a context-randomised episode draws.

A :class:`VehicleDistribution` is frozen, validated data. It draws, in this order:

1. a vehicle from ``vehicles`` (``VehicleParams`` or preset names of
   ``bicycle_env.vehicle.presets``), uniformly or by ``weights``;
2. for each ``VehicleParams`` field named in ``ranges``, a value from that
   :class:`ParameterRange` (it replaces the vehicle's), and for each field named in
   ``scales``, a factor from that range (it multiplies the vehicle's), in the
   dataclass's field order;
3. a payload (``load``, a :class:`PointLoad`): mass and position drawn, applied to
   mass, yaw inertia and CG together (see :meth:`PointLoad.apply`);
4. the friction coefficient from ``mu`` (a range; the road's, so not in ``ranges``).

Each draw maps one uniform number in [0, 1) (:meth:`VehicleDistribution.from_uniforms`
takes them, :attr:`VehicleDistribution.n_draws` says how many), so a seeded stream
gives the same vehicles, and :meth:`VehicleDistribution.sample` is just
``from_uniforms(rng.random(n_draws))``.

The envs draw a vehicle in compiled code (:func:`draw_vehicle`, from the episode's
stream) from the flat form :meth:`VehicleDistribution.as_array` (layout
:data:`DISTRIBUTION_NAMES`, then one rule per field, the vehicles' fields and their
cumulative weights): the same arithmetic as :meth:`VehicleDistribution.from_uniforms`,
so that both give the same vehicle bit for bit (``tests/test_distributions.py``).

Every distribution is checked when built: bounds finite, low <= high, inside each
field's validity (``params.NONNEGATIVE_FIELDS`` >= 0, ``SIGNED_FIELDS`` of either
sign, every other field > 0, and ``FIELD_MAXIMA``), unknown field names refused by
name, and a payload's position range inside the wheelbase of every vehicle the ranges
allow, so that every draw is a valid ``VehicleParams``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..common.kernels import kernel
from ..common.episode_rng import next_uniform
from ..common.layout import index_of
from .params import (
    F,
    FIELD_MAXIMA,
    FIELD_NAMES,
    N_FIELDS,
    NONNEGATIVE_FIELDS,
    SIGNED_FIELDS,
    VehicleParams,
    static_loads,
    vehicle_row,
)
from .presets import preset

#: ``VehicleParams`` field names, in their order.
SCALES = ("uniform", "log")


def _number(label: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{label} must be a real number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{label} must be finite, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ParameterRange:
    """A range [low, high] drawn uniformly (``scale="uniform"``) or log-uniformly
    (``"log"``: uniform in log x; needs low > 0). low == high gives that value."""

    low: float
    high: float
    scale: str = "uniform"

    def __post_init__(self) -> None:
        low = _number("ParameterRange.low", self.low)
        high = _number("ParameterRange.high", self.high)
        if low > high:
            raise ValueError(f"ParameterRange low > high: {low!r} > {high!r}")
        if self.scale not in SCALES:
            raise ValueError(f"ParameterRange.scale must be one of {SCALES}, got {self.scale!r}")
        if self.scale == "log" and not low > 0.0:
            raise ValueError(f"a log-uniform ParameterRange needs low > 0, got {low!r}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def at(self, u: float) -> float:
        """The value at quantile ``u`` in [0, 1): low + u (high - low), or its log form;
        kept inside [low, high] against rounding."""
        if self.scale == "log":
            value = self.low * math.exp(u * math.log(self.high / self.low))
        else:
            value = self.low + u * (self.high - self.low)
        return min(max(value, self.low), self.high)


def _as_range(label: str, value) -> ParameterRange:
    if isinstance(value, ParameterRange):
        return value
    try:
        low, high = value
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a ParameterRange or a (low, high) pair, got {value!r}") from None
    try:
        return ParameterRange(low, high)
    except ValueError as err:
        raise ValueError(f"{label}: {err}") from None


@dataclass(frozen=True)
class PointLoad:
    """A payload: a point mass [kg] at a position [m] ahead of the CG (negative:
    behind), on the vehicle's centreline, each drawn from its range.

    :meth:`apply` adds it to a vehicle with the CG at x = 0, front axle at x = a and
    rear axle at x = -b:

    * mass:      M = m + m_p
    * CG:        x_c = m_p x_p / M                      (moment balance about the old CG)
    * axles:     a' = a - x_c, b' = b + x_c             (the wheelbase is unchanged)
    * inertia:   Izz' = Izz + m x_c^2 + m_p (x_p - x_c)^2 = Izz + m m_p x_p^2 / M
                 (parallel-axis theorem for the body and the point mass about the new CG)
    * the static loads follow from a', b', M (``VehicleParams.static_load_*``): each
      axle gains the payload's share, Fzf' - Fzf = m_p g (b + x_p) / L.

    ``stiffness_follows_load``: also scale each axle's cornering stiffness by its new
    static load over the old (a tire whose stiffness is proportional to its load, as
    CommonRoad's); False keeps the tires' stiffness.
    """

    mass: ParameterRange
    position: ParameterRange
    stiffness_follows_load: bool = False

    def __post_init__(self) -> None:
        mass = _as_range("PointLoad.mass", self.mass)
        position = _as_range("PointLoad.position", self.position)
        if mass.low < 0.0:
            raise ValueError(f"PointLoad.mass must be >= 0 kg, got low {mass.low!r}")
        if position.scale == "log":
            raise ValueError("PointLoad.position is a signed coordinate: a log-uniform range does not apply")
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "position", position)
        if not isinstance(self.stiffness_follows_load, bool):
            raise ValueError(f"PointLoad.stiffness_follows_load must be a bool, got "
                             f"{self.stiffness_follows_load!r}")

    def apply(self, params: VehicleParams, payload_mass: float, position: float) -> VehicleParams:
        """``params`` carrying ``payload_mass`` [kg] at ``position`` [m] ahead of its CG."""
        total = params.mass + payload_mass
        shift = payload_mass * position / total
        changes = {
            "mass": total,
            "a": params.a - shift,
            "b": params.b + shift,
            "yaw_inertia": params.yaw_inertia + params.mass * payload_mass * position * position / total,
        }
        loaded = params.replace(**changes)
        if self.stiffness_follows_load:
            loaded = loaded.replace(
                cornering_stiffness_front=params.cornering_stiffness_front
                * loaded.static_load_front / params.static_load_front,
                cornering_stiffness_rear=params.cornering_stiffness_rear
                * loaded.static_load_rear / params.static_load_rear)
        return loaded


def _resolve_vehicle(k: int, vehicle) -> VehicleParams:
    if isinstance(vehicle, VehicleParams):
        return vehicle
    if isinstance(vehicle, str):
        return preset(vehicle)
    raise ValueError(f"VehicleDistribution.vehicles[{k}] must be a VehicleParams or a preset name, "
                     f"got {vehicle!r}")


@dataclass(frozen=True)
class VehicleDistribution:
    """A distribution over vehicles (see the module docstring for the order of draws).

    Attributes:
        vehicles: the vehicles to choose among (``VehicleParams`` or preset names).
        weights: their relative probabilities (non-negative, not all zero); ``None``:
            equal.
        ranges: ``VehicleParams`` field name -> ParameterRange (or (low, high)): the
            field's value is drawn from it.
        scales: field name -> ParameterRange of a factor on the chosen vehicle's value.
        load: a :class:`PointLoad`, or None.
        mu: the friction coefficient's range, or None (each vehicle keeps its own).
    """

    vehicles: tuple = (VehicleParams(),)
    weights: tuple | None = None
    ranges: Mapping[str, ParameterRange] = field(default_factory=dict)
    scales: Mapping[str, ParameterRange] = field(default_factory=dict)
    load: PointLoad | None = None
    mu: ParameterRange | None = None

    def __post_init__(self) -> None:
        vehicles = tuple(self.vehicles) if not isinstance(self.vehicles, (VehicleParams, str)) \
            else (self.vehicles,)
        if not vehicles:
            raise ValueError("VehicleDistribution.vehicles is empty")
        object.__setattr__(self, "vehicles", tuple(_resolve_vehicle(k, v) for k, v in enumerate(vehicles)))
        if self.weights is not None:
            weights = tuple(_number("VehicleDistribution.weights", w) for w in self.weights)
            if len(weights) != len(vehicles):
                raise ValueError(f"VehicleDistribution.weights has {len(weights)} entries for "
                                 f"{len(vehicles)} vehicles")
            if any(w < 0.0 for w in weights) or not sum(weights) > 0.0:
                raise ValueError(f"VehicleDistribution.weights must be >= 0 and not all zero, got {weights!r}")
            object.__setattr__(self, "weights", weights)
        for attr in ("ranges", "scales"):
            given = dict(getattr(self, attr))
            unknown = sorted(set(given) - set(FIELD_NAMES))
            if unknown:
                raise ValueError(f"VehicleDistribution.{attr} names unknown VehicleParams fields "
                                 f"{unknown}; known: {list(FIELD_NAMES)}")
            if "mu" in given:
                raise ValueError(f"VehicleDistribution.{attr}: give the friction range as mu=..., "
                                 "not as a vehicle field")
            ordered = {name: _as_range(f"VehicleDistribution.{attr}[{name!r}]", given[name])
                       for name in FIELD_NAMES if name in given}
            object.__setattr__(self, attr, ordered)
        both = sorted(set(self.ranges) & set(self.scales))
        if both:
            raise ValueError(f"VehicleDistribution: fields {both} are in both ranges and scales")
        if self.mu is not None:
            object.__setattr__(self, "mu", _as_range("VehicleDistribution.mu", self.mu))
        if self.load is not None and not isinstance(self.load, PointLoad):
            raise ValueError(f"VehicleDistribution.load must be a PointLoad or None, got {self.load!r}")
        self._check_bounds()

    def __hash__(self) -> int:
        # The mappings are stored as plain dicts (they pickle); hash their items.
        return hash((self.vehicles, self.weights, tuple(self.ranges.items()), tuple(self.scales.items()),
                     self.load, self.mu))

    # --- validation ---------------------------------------------------------
    def field_bounds(self, name: str) -> tuple[float, float]:
        """(lowest, highest) value field ``name`` can take before the payload and mu."""
        if name in self.ranges:
            r = self.ranges[name]
            return r.low, r.high
        values = [getattr(v, name) for v in self.vehicles]
        if name in self.scales:
            r = self.scales[name]
            # a field of either sign (SIGNED_FIELDS) may scale a negative value
            products = [v * factor for v in (min(values), max(values)) for factor in (r.low, r.high)]
            return min(products), max(products)
        return min(values), max(values)

    def bounds(self, name: str) -> tuple[float, float]:
        """(low, high): bounds of field ``name`` over every vehicle this distribution
        draws, payload and mu included (for normalising a context observation). Exact
        for the fields the payload leaves alone; outer bounds for mass, a, b, yaw
        inertia (and the stiffnesses when they follow the load), from the extremes of
        the payload's closed forms over the corners of the ranges."""
        if name not in FIELD_NAMES:
            raise ValueError(f"unknown VehicleParams field {name!r}; known: {list(FIELD_NAMES)}")
        if name == "mu" and self.mu is not None:
            return self.mu.low, self.mu.high
        low, high = self.field_bounds(name)
        if self.load is None or name not in ("mass", "a", "b", "yaw_inertia", "cornering_stiffness_front",
                                             "cornering_stiffness_rear"):
            return low, high
        if name == "mass":
            return low + self.load.mass.low, high + self.load.mass.high
        m_lo, m_hi = self.field_bounds("mass")
        corners = [(m, mp, xp) for m in (m_lo, m_hi) for mp in (self.load.mass.low, self.load.mass.high)
                   for xp in (self.load.position.low, self.load.position.high)]
        # x_c = m_p x_p / (m + m_p) is monotonic in each of m, m_p, x_p on either side of
        # x_p = 0, so its extremes lie at the corners (x_p = 0 gives 0, between them).
        shifts = [mp * xp / (m + mp) for m, mp, xp in corners]
        shift_lo, shift_hi = min(shifts), max(shifts)
        if name == "a":
            return low - shift_hi, high - shift_lo
        if name == "b":
            return low + shift_lo, high + shift_hi
        if name == "yaw_inertia":
            # m m_p x_p^2 / (m + m_p) grows with m, m_p and |x_p|
            p = self.load.position
            x2_lo = 0.0 if p.low <= 0.0 <= p.high else min(p.low * p.low, p.high * p.high)
            x2_hi = max(p.low * p.low, p.high * p.high)
            mp_lo, mp_hi = self.load.mass.low, self.load.mass.high
            return (low + m_lo * mp_lo * x2_lo / (m_lo + mp_lo),
                    high + m_hi * mp_hi * x2_hi / (m_hi + mp_hi))
        if not self.load.stiffness_follows_load:
            return low, high
        # C' = C (1 +- x_c / lever) (1 + m_p / m), lever b (front) or a (rear); interval
        # products of positive factors.
        lever_lo, lever_hi = self.field_bounds("b" if name == "cornering_stiffness_front" else "a")
        sign = 1.0 if name == "cornering_stiffness_front" else -1.0
        lever_terms = [sign * x / lever for x in (shift_lo, shift_hi) for lever in (lever_lo, lever_hi)]
        mass_lo = 1.0 + self.load.mass.low / m_hi
        mass_hi = 1.0 + self.load.mass.high / m_lo
        return low * (1.0 + min(lever_terms)) * mass_lo, high * (1.0 + max(lever_terms)) * mass_hi

    def _check_bounds(self) -> None:
        for name in FIELD_NAMES:
            if name == "mu":
                continue
            low, high = self.field_bounds(name)
            source = ("ranges" if name in self.ranges else "scales" if name in self.scales else "vehicles")
            if name in NONNEGATIVE_FIELDS:
                if not low >= 0.0:
                    raise ValueError(f"VehicleDistribution.{source}[{name!r}] allows {name} = {low!r}; "
                                     "it must stay >= 0")
            elif name not in SIGNED_FIELDS and not low > 0.0:
                raise ValueError(f"VehicleDistribution.{source}[{name!r}] allows {name} = {low!r}; "
                                 "it must stay > 0")
            if name in FIELD_MAXIMA and high > FIELD_MAXIMA[name]:
                raise ValueError(f"VehicleDistribution.{source}[{name!r}] allows {name} = {high!r}; "
                                 f"it must stay <= {FIELD_MAXIMA[name]}")
        if self.mu is not None and not self.mu.low > 0.0:
            raise ValueError(f"VehicleDistribution.mu allows mu = {self.mu.low!r}; it must stay > 0")
        if self.load is not None:
            # A payload between the axles moves the CG to a point between the old CG and
            # the payload, so a' and b' stay > 0 for every vehicle and payload mass.
            a_min = self.field_bounds("a")[0]
            b_min = self.field_bounds("b")[0]
            p = self.load.position
            if not (-b_min < p.low and p.high < a_min):
                raise ValueError(f"VehicleDistribution.load.position [{p.low!r}, {p.high!r}] m must lie "
                                 f"strictly between the axles of every vehicle it can load: inside "
                                 f"(-{b_min!r}, {a_min!r}) m of the CG")

    # --- drawing ------------------------------------------------------------
    @property
    def n_draws(self) -> int:
        """How many uniform numbers one vehicle takes (:meth:`from_uniforms`)."""
        return (1 + len(self.ranges) + len(self.scales) + (2 if self.load is not None else 0)
                + (1 if self.mu is not None else 0))

    @property
    def varies_friction(self) -> bool:
        """Whether it has a friction range (low < high), which the linear tire ignores:
        the envs are to refuse it there (``friction.require_grip_limited_tire``). The
        vehicles' own mu, which comes with each vehicle, does not count."""
        return self.mu is not None and self.mu.low < self.mu.high

    def _choose(self, u: float) -> VehicleParams:
        n = len(self.vehicles)
        if self.weights is None:
            return self.vehicles[min(int(u * n), n - 1)]
        cumulative = np.cumsum(self.weights)
        k = int(np.searchsorted(cumulative, u * cumulative[-1], side="right"))
        return self.vehicles[min(k, n - 1)]

    def from_uniforms(self, u) -> VehicleParams:
        """The vehicle drawn by the uniform numbers ``u`` (``n_draws`` of them, each in
        [0, 1)), in the order of the module docstring."""
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (self.n_draws,) or not np.all((u >= 0.0) & (u < 1.0)):
            raise ValueError(f"need {self.n_draws} uniform numbers in [0, 1), got {u!r}")
        draws = iter(u.tolist())
        params = self._choose(next(draws))
        changes = {}
        for name in FIELD_NAMES:
            if name in self.ranges:
                changes[name] = self.ranges[name].at(next(draws))
            elif name in self.scales:
                changes[name] = getattr(params, name) * self.scales[name].at(next(draws))
        if changes:
            params = params.replace(**changes)
        if self.load is not None:
            params = self.load.apply(params, self.load.mass.at(next(draws)), self.load.position.at(next(draws)))
        if self.mu is not None:
            params = params.replace(mu=self.mu.at(next(draws)))
        return params

    def sample(self, rng: np.random.Generator) -> VehicleParams:
        """One vehicle, drawn with ``rng`` (``n_draws`` calls' worth of ``rng.random``)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {rng!r}")
        return self.from_uniforms(rng.random(self.n_draws))

    # --- the kernels' form --------------------------------------------------
    def as_array(self) -> np.ndarray:
        """The flat float64 form :func:`draw_vehicle` reads: the header (layout ``D``),
        one rule (layout ``RULE``) per ``VehicleParams`` field, the vehicles' fields
        (``FIELD_NAMES`` order, one row each) and their cumulative weights."""
        n = len(self.vehicles)
        header = dict.fromkeys(DISTRIBUTION_NAMES, 0.0)
        header.update(n_vehicles=n, weighted=float(self.weights is not None))
        if self.load is not None:
            header.update(has_load=1.0, load_mass_low=self.load.mass.low, load_mass_high=self.load.mass.high,
                          load_mass_log=float(self.load.mass.scale == "log"),
                          load_position_low=self.load.position.low, load_position_high=self.load.position.high,
                          stiffness_follows_load=float(self.load.stiffness_follows_load))
        if self.mu is not None:
            header.update(has_mu=1.0, mu_low=self.mu.low, mu_high=self.mu.high,
                          mu_log=float(self.mu.scale == "log"))
        rules = np.zeros((N_FIELDS, N_RULE))
        for k, name in enumerate(FIELD_NAMES):
            for mode, table in ((RULE_RANGE, self.ranges), (RULE_SCALE, self.scales)):
                if name in table:
                    r = table[name]
                    rules[k] = [mode, r.low, r.high, float(r.scale == "log")]
        table = fields_rows(self.vehicles)
        cumulative = np.cumsum(self.weights) if self.weights is not None else np.zeros(n)
        return np.concatenate([[header[name] for name in DISTRIBUTION_NAMES], rules.ravel(), table.ravel(),
                               cumulative])




def fields_rows(vehicles: Sequence[VehicleParams]) -> np.ndarray:
    """float64 (len(vehicles), N_FIELDS): each vehicle's fields in FIELD_NAMES order,
    the rows draw_vehicle fills and vehicle_row reads (``VehicleParams(*row)`` is the
    vehicle again)."""
    return np.array([[getattr(v, name) for name in FIELD_NAMES] for v in vehicles],
                    dtype=np.float64).reshape(len(vehicles), N_FIELDS)

#: The header of :meth:`VehicleDistribution.as_array`: ``encoding[D.<name>]``.
DISTRIBUTION_NAMES = (
    "n_vehicles", "weighted",
    "has_load", "load_mass_low", "load_mass_high", "load_mass_log", "load_position_low",
    "load_position_high", "stiffness_follows_load",
    "has_mu", "mu_low", "mu_high", "mu_log",
)
D = index_of(DISTRIBUTION_NAMES, "DistributionIndex")
#: A field's rule: mode (RULE_*), the range's low and high, and 1.0 for log-uniform.
RULE_NAMES = ("mode", "low", "high", "log")
RULE = index_of(RULE_NAMES, "RuleIndex")
N_RULE = len(RULE_NAMES)
RULE_KEEP, RULE_RANGE, RULE_SCALE = range(3)
_RULES_START = len(DISTRIBUTION_NAMES)
_VEHICLES_START = _RULES_START + N_FIELDS * N_RULE


@kernel(inline="always")
def _range_at(u, low, high, log):
    # ParameterRange.at
    if log != 0.0:
        value = low * math.exp(u * math.log(high / low))
    else:
        value = low + u * (high - low)
    return min(max(value, low), high)


@kernel()
def draw_vehicle(stream, encoding, fields, row):
    """Draw a vehicle of the distribution ``encoding`` (:meth:`VehicleDistribution.as_array`)
    from ``stream`` (episode_rng, advanced by ``n_draws`` uniforms): its fields go to
    ``fields`` (float64[N_FIELDS]), its kernel row to ``row`` (float64[N_PARAMS]).
    :meth:`VehicleDistribution.from_uniforms` of the same uniforms, compiled."""
    n = int(encoding[D.n_vehicles])
    u = next_uniform(stream)
    if encoding[D.weighted] != 0.0:
        cumulative = encoding[_VEHICLES_START + n * N_FIELDS:]
        target = u * cumulative[n - 1]
        k = 0
        while k < n and cumulative[k] <= target:  # numpy.searchsorted(..., side="right")
            k += 1
    else:
        k = int(u * n)
    k = min(k, n - 1)
    base = _VEHICLES_START + k * N_FIELDS
    for f in range(N_FIELDS):
        fields[f] = encoding[base + f]
    for f in range(N_FIELDS):
        rule = _RULES_START + f * N_RULE
        mode = encoding[rule + RULE.mode]
        if mode != RULE_KEEP:
            value = _range_at(next_uniform(stream), encoding[rule + RULE.low], encoding[rule + RULE.high],
                              encoding[rule + RULE.log])
            fields[f] = value if mode == RULE_RANGE else fields[f] * value
    if encoding[D.has_load] != 0.0:
        # PointLoad.apply
        payload = _range_at(next_uniform(stream), encoding[D.load_mass_low], encoding[D.load_mass_high],
                            encoding[D.load_mass_log])
        position = _range_at(next_uniform(stream), encoding[D.load_position_low],
                             encoding[D.load_position_high], 0.0)
        fz_front, fz_rear = static_loads(fields)
        mass = fields[F.mass]
        total = mass + payload
        shift = payload * position / total
        fields[F.mass] = total
        fields[F.a] = fields[F.a] - shift
        fields[F.b] = fields[F.b] + shift
        fields[F.yaw_inertia] = fields[F.yaw_inertia] + mass * payload * position * position / total
        if encoding[D.stiffness_follows_load] != 0.0:
            loaded_front, loaded_rear = static_loads(fields)
            fields[F.cornering_stiffness_front] = fields[F.cornering_stiffness_front] * loaded_front / fz_front
            fields[F.cornering_stiffness_rear] = fields[F.cornering_stiffness_rear] * loaded_rear / fz_rear
    if encoding[D.has_mu] != 0.0:
        fields[F.mu] = _range_at(next_uniform(stream), encoding[D.mu_low], encoding[D.mu_high], encoding[D.mu_log])
    vehicle_row(fields, row)
