"""Road friction as plain, validated data: mu presets and friction along the road.

``mu`` is the tire-road friction coefficient of the nonlinear tire (peak force
A = mu Fz, ``VehicleParams.mu``). The linear tire, Fy = C alpha, has no grip limit:
mu does not enter it, so :func:`require_grip_limited_tire` refuses friction
variation given to it.

**Presets** (:data:`MU_PRESETS`): the peak coefficient of road adhesion of
passenger-car tires, as ranges from J. Y. Wong, *Theory of Ground Vehicles* (3rd ed.,
2001, Table 1.3, "average values of coefficient of road adhesion", after Harned,
Johnston and Scharpf 1969), widened where R. K. Noon, *Engineering Analysis of
Vehicular Accidents* (CRC Press, 1994; as tabulated in Precision Mining's
"Coefficient of traction" appendix) gives a higher value:

=============  ==========  ===========  =====================================
preset         low - high  nominal      sources
=============  ==========  ===========  =====================================
dry_asphalt    0.8 - 0.9   0.85         Wong: asphalt and concrete, dry
wet_asphalt    0.5 - 0.7   0.6          Wong: asphalt, wet (Noon: 0.50)
snow           0.2 - 0.25  0.2          Wong: hard-packed snow 0.2; Noon 0.20-0.25
ice            0.1 - 0.15  0.1          Wong: ice 0.1; Noon 0.10-0.15
=============  ==========  ===========  =====================================

The nominal value is Wong's (the middle of his range where he gives one). The
envs' default mu = 1.0 (``VehicleParams``) is the package's own dry-road choice,
above these averages, as is the PAC2002 tire's 1.0489 of the CommonRoad vehicles.

**Along the road** (:class:`FrictionProfile`): patches of other grip, each a range
of arc length [s_start, s_end) [m] with its mu, over a base mu (``None``: the
vehicle's own ``VehicleParams.mu``). :meth:`FrictionProfile.as_arrays` is the flat
form a kernel reads: sorted edges and one mu per interval between them, found by a
count of the edges at or below s (``numpy.searchsorted(edges, s, side="right")``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .tires import is_grip_limited


def _require_mu(label: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{label} must be a real number, got {value!r}")
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{label} must be a positive finite friction coefficient, got {value!r}")


@dataclass(frozen=True)
class MuPreset:
    """A road surface's friction: the published range [low, high] and a nominal value."""

    name: str
    low: float
    high: float
    nominal: float
    source: str

    def __post_init__(self) -> None:
        for label in ("low", "high", "nominal"):
            _require_mu(f"MuPreset {self.name!r} {label}", getattr(self, label))
        if not self.low <= self.nominal <= self.high:
            raise ValueError(f"MuPreset {self.name!r}: need low <= nominal <= high, got "
                             f"{self.low!r}, {self.nominal!r}, {self.high!r}")


_WONG = "Wong, Theory of Ground Vehicles, 3rd ed. 2001, Table 1.3 (peak values)"
_NOON = "Noon, Engineering Analysis of Vehicular Accidents, 1994"

#: Name -> road surface friction (see the module docstring for the sources).
MU_PRESETS = {
    "dry_asphalt": MuPreset("dry_asphalt", 0.8, 0.9, 0.85, f"{_WONG}: asphalt and concrete, dry"),
    "wet_asphalt": MuPreset("wet_asphalt", 0.5, 0.7, 0.6, f"{_WONG}: asphalt, wet; {_NOON}: 0.50"),
    "snow": MuPreset("snow", 0.2, 0.25, 0.2, f"{_WONG}: snow, hard-packed, 0.2; {_NOON}: 0.20-0.25"),
    "ice": MuPreset("ice", 0.1, 0.15, 0.1, f"{_WONG}: ice, 0.1; {_NOON}: 0.10-0.15"),
}


def mu_preset(name: str) -> MuPreset:
    """The surface called ``name`` (a key of :data:`MU_PRESETS`)."""
    try:
        return MU_PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown friction preset {name!r}; expected one of {sorted(MU_PRESETS)}") from None


class FrictionPatch(NamedTuple):
    """Grip ``mu`` [-] on the arc-length range [start, end) [m] of the road."""

    start: float
    end: float
    mu: float


@dataclass(frozen=True)
class FrictionProfile:
    """Friction along the road: ``patches`` of other grip over ``base_mu``.

    Attributes:
        patches: ``FrictionPatch`` (or (start, end, mu) triples) [m, m, -]; each
            0 <= start < end, finite; they must not overlap (touching is fine) and are
            stored sorted by start.
        base_mu: mu [-] outside the patches; ``None``: the vehicle's ``VehicleParams.mu``.
    """

    patches: tuple = ()
    base_mu: float | None = None

    def __post_init__(self) -> None:
        if self.base_mu is not None:
            _require_mu("FrictionProfile.base_mu", self.base_mu)
            object.__setattr__(self, "base_mu", float(self.base_mu))
        patches = []
        for k, patch in enumerate(self.patches):
            try:
                start, end, mu = patch
            except (TypeError, ValueError):
                raise ValueError(f"FrictionProfile patch {k} must be (start, end, mu), got {patch!r}") from None
            for label, value in (("start", start), ("end", end)):
                if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
                        or not math.isfinite(value):
                    raise ValueError(f"FrictionProfile patch {k} {label} must be a finite arc length [m], "
                                     f"got {value!r}")
            if not 0.0 <= start < end:
                raise ValueError(f"FrictionProfile patch {k}: need 0 <= start < end, got start={start!r}, "
                                 f"end={end!r}")
            _require_mu(f"FrictionProfile patch {k} mu", mu)
            patches.append(FrictionPatch(float(start), float(end), float(mu)))
        patches.sort()
        for before, after in zip(patches, patches[1:]):
            if after.start < before.end:
                raise ValueError(f"FrictionProfile patches overlap: {before} and {after}")
        object.__setattr__(self, "patches", tuple(patches))

    @classmethod
    def from_presets(cls, patches, base: str | None = None) -> "FrictionProfile":
        """A profile whose patches name :data:`MU_PRESETS` surfaces: ``patches`` are
        (start, end, preset name) triples, ``base`` the surface elsewhere (``None``:
        the vehicle's mu); each surface at its nominal mu."""
        return cls(tuple((start, end, mu_preset(name).nominal) for start, end, name in patches),
                   None if base is None else mu_preset(base).nominal)

    def as_arrays(self, vehicle_mu: float | None) -> tuple[np.ndarray, np.ndarray]:
        """(edges, mu): float64 arrays, edges sorted (len n), mu of each interval
        (len n + 1): mu[k] holds for edges[k-1] <= s < edges[k] (mu[0] below edges[0],
        mu[n] from edges[n-1] on). Touching patches share an edge; ``vehicle_mu`` [-]
        fills the base when ``base_mu`` is None (``vehicle_mu=None``: NaN there, for a
        kernel that puts each vehicle's own mu in its place)."""
        base = self.base_mu if self.base_mu is not None else vehicle_mu
        if base is None:
            base = math.nan
        else:
            _require_mu("vehicle_mu", base)
        edges: list[float] = []
        values: list[float] = [float(base)]
        for patch in self.patches:
            if edges and edges[-1] == patch.start:
                values[-1] = patch.mu   # touching the previous patch: no base between
            else:
                edges.append(patch.start)
                values.append(patch.mu)
            edges.append(patch.end)
            values.append(float(base))
        return np.array(edges, dtype=np.float64), np.array(values, dtype=np.float64)

    def mu_at(self, s, vehicle_mu: float) -> np.ndarray:
        """mu [-] at arc lengths ``s`` [m] (scalar or array), the way a kernel reads
        :meth:`as_arrays`."""
        edges, values = self.as_arrays(vehicle_mu)
        return values[np.searchsorted(edges, np.asarray(s, dtype=np.float64), side="right")]

    @property
    def min_mu(self) -> float | None:
        """The lowest mu of the patches and the base (``None`` if that is the vehicle's
        and there are no patches)."""
        candidates = [p.mu for p in self.patches] + ([self.base_mu] if self.base_mu is not None else [])
        return min(candidates) if candidates else None


def require_grip_limited_tire(tire, what: str) -> None:
    """Refuse friction variation (``what``, e.g. "a friction profile" or "a mu range")
    given with a tire that has no grip limit (TireModel.grip_limited: the linear
    tire), so mu would change nothing. ``tire``: a name or ``TIRE_*`` code as
    ``tires.tire_model_code`` takes."""
    if not is_grip_limited(tire):
        raise ValueError(f"{what} was given with the linear tire, which has no grip limit "
                         "(Fy = C alpha does not depend on mu): use tire='nonlinear' "
                         "(e.g. BicyclePlanarNonlinear-v0), or leave the friction fixed")
