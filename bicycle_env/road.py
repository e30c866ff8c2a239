"""Roads: a centreline sampled at uniform arc length, and compiled tracking kernels.

A :class:`Road` is plain data: arrays of arc length s [m], position x, y [m],
heading theta [rad, continuous, not wrapped] and curvature kappa [1/m], sampled
every ``ds`` metres, plus a lane width. Generated roads are built from a
piecewise-linear curvature profile kappa(s): straights (kappa = 0), arcs
(constant kappa) and clothoids (kappa linear in s) between them, so that the
curvature, and with it the steady-state steer and lateral acceleration, is
continuous. Heading and position follow by integrating kappa(s).

The tracking kernels project the vehicle onto the centreline with a local search
that starts from the previous match, so a step costs O(distance travelled / ds)
and a road that loops back over itself (a circle) is tracked without confusion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .params import GRAVITY

#: Default lane width [m]; lanes of motorways and main roads are 3.5-3.75 m.
DEFAULT_LANE_WIDTH = 3.6
#: Arc-length sampling of the centreline [m]. Linear interpolation between samples
#: has a position error of ds^2 kappa / 8, under 0.3 mm for kappa < 0.01 1/m.
DEFAULT_SAMPLE_SPACING = 0.5

# Rows of Road.as_array().
R_S, R_X, R_Y, R_HEADING, R_CURVATURE = range(5)


@dataclass(frozen=True, eq=False)
class Road:
    """A centreline sampled at uniform arc length ``ds`` [m], with a lane width [m]."""

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    ds: float = DEFAULT_SAMPLE_SPACING
    lane_width: float = DEFAULT_LANE_WIDTH
    name: str = "custom"
    _packed: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.x)
        if n < 2:
            raise ValueError("a road needs at least two samples")
        for key in ("y", "heading", "curvature"):
            if len(getattr(self, key)) != n:
                raise ValueError(f"Road.{key} has {len(getattr(self, key))} samples, x has {n}")
        if not (self.ds > 0 and math.isfinite(self.ds)):
            raise ValueError(f"Road.ds must be a positive finite number, got {self.ds!r}")
        if not (self.lane_width > 0 and math.isfinite(self.lane_width)):
            raise ValueError(f"Road.lane_width must be a positive finite number, got {self.lane_width!r}")
        packed = np.empty((5, n), dtype=np.float64)
        packed[R_S] = np.arange(n) * self.ds
        packed[R_X] = self.x
        packed[R_Y] = self.y
        packed[R_HEADING] = self.heading
        packed[R_CURVATURE] = self.curvature
        if not np.all(np.isfinite(packed)):
            raise ValueError("road samples must be finite")
        packed.setflags(write=False)
        object.__setattr__(self, "_packed", packed)

    @property
    def length(self) -> float:
        """Centreline length [m]."""
        return (len(self.x) - 1) * self.ds

    @property
    def s(self) -> np.ndarray:
        """Arc length of each sample [m]."""
        return self._packed[R_S]

    def as_array(self) -> np.ndarray:
        """float64 (5, n) read-only array of rows s, x, y, heading, curvature."""
        return self._packed

    def nearest_segment(self, x: float, y: float) -> int:
        """Index of the segment starting at the sample nearest (x, y) [m]. Where the
        road passes the same place twice (laps of a circle) either pass may match."""
        i = int(np.argmin((self.x - x) ** 2 + (self.y - y) ** 2))
        return min(i, len(self.x) - 2)

    def max_speed(self, lateral_acceleration: float) -> float:
        """Speed [m/s] at which the tightest curve needs ``lateral_acceleration`` [m/s^2]."""
        kappa = float(np.max(np.abs(self.curvature)))
        return math.inf if kappa == 0.0 else math.sqrt(lateral_acceleration / kappa)

    # --- constructors -------------------------------------------------------
    @classmethod
    def from_curvature(cls, knot_s, knot_curvature, *, ds: float = DEFAULT_SAMPLE_SPACING,
                       lane_width: float = DEFAULT_LANE_WIDTH, start_heading: float = 0.0,
                       name: str = "custom") -> "Road":
        """A road whose curvature [1/m] is piecewise linear through the knots (s, kappa),
        starting at the origin with heading ``start_heading`` [rad]."""
        knot_s = np.asarray(knot_s, dtype=np.float64)
        knot_curvature = np.asarray(knot_curvature, dtype=np.float64)
        if knot_s.ndim != 1 or knot_s.shape != knot_curvature.shape or len(knot_s) < 2:
            raise ValueError("knot_s and knot_curvature must be 1-D of the same length >= 2")
        if knot_s[0] != 0.0 or np.any(np.diff(knot_s) <= 0):
            raise ValueError("knot_s must start at 0 and increase strictly")
        n = int(math.floor(knot_s[-1] / ds)) + 1
        s = np.arange(n) * ds
        kappa = np.interp(s, knot_s, knot_curvature)
        # Exact integral of a piecewise-linear curvature between samples: trapezoid
        # (knots falling between samples cost O(ds^2) once per knot).
        heading = start_heading + np.concatenate(([0.0], np.cumsum(0.5 * ds * (kappa[1:] + kappa[:-1]))))
        mid = 0.5 * (heading[1:] + heading[:-1])
        x = np.concatenate(([0.0], np.cumsum(ds * np.cos(mid))))
        y = np.concatenate(([0.0], np.cumsum(ds * np.sin(mid))))
        return cls(x, y, heading, kappa, ds=ds, lane_width=lane_width, name=name)

    @classmethod
    def straight(cls, length: float, **kwargs) -> "Road":
        """A straight road of ``length`` [m] along +X."""
        kwargs.setdefault("name", "straight")
        return cls.from_curvature([0.0, length], [0.0, 0.0], **kwargs)

    @classmethod
    def circle(cls, radius: float, length: float, *, left: bool = True, **kwargs) -> "Road":
        """A constant-radius road [m] (turning left by default), ``length`` [m] of arc,
        laps included. It starts on the arc: the entry is a curvature step."""
        if not (radius > 0 and math.isfinite(radius)):
            raise ValueError(f"radius must be a positive finite number, got {radius!r}")
        kappa = (1.0 if left else -1.0) / radius
        kwargs.setdefault("name", "circle")
        return cls.from_curvature([0.0, length], [kappa, kappa], **kwargs)

    @classmethod
    def double_lane_change(cls, length: float, *, lateral_offset: float = 3.5,
                           ds: float = DEFAULT_SAMPLE_SPACING,
                           lane_width: float = DEFAULT_LANE_WIDTH) -> "Road":
        """The ISO 3888-1 double lane change course as a centreline.

        Sections along X [m]: entry lane 0-15, lateral transition 15-45, offset lane
        45-70 (shifted ``lateral_offset`` m to the left), transition back 70-95, exit
        lane 95-110, then straight to ``length``. The transitions are half-cosine
        ramps. Peak curvature is offset pi^2 / (2 * 25^2) = 0.0276 1/m on the return
        ramp: following the centreline needs 6.2 m/s^2 at 15 m/s; at the ISO test
        speed of 80 km/h only a driver who uses the width of the cone lanes gets through.
        """
        x = np.arange(0.0, length + ds, ds)
        y = np.zeros_like(x)
        ramp_up = (x >= 15.0) & (x < 45.0)
        y[ramp_up] = 0.5 * lateral_offset * (1.0 - np.cos(math.pi * (x[ramp_up] - 15.0) / 30.0))
        y[(x >= 45.0) & (x < 70.0)] = lateral_offset
        ramp_down = (x >= 70.0) & (x < 95.0)
        y[ramp_down] = 0.5 * lateral_offset * (1.0 + np.cos(math.pi * (x[ramp_down] - 70.0) / 25.0))
        return cls.from_xy(x, y, ds=ds, lane_width=lane_width, name="double_lane_change")

    @classmethod
    def from_xy(cls, x, y, *, ds: float = DEFAULT_SAMPLE_SPACING,
                lane_width: float = DEFAULT_LANE_WIDTH, name: str = "custom") -> "Road":
        """A road through a dense polyline (x, y) [m], resampled at arc length ``ds``."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        seg = np.hypot(np.diff(x), np.diff(y))
        if np.any(seg <= 0):
            raise ValueError("polyline points must be distinct")
        s_raw = np.concatenate(([0.0], np.cumsum(seg)))
        s = np.arange(0.0, s_raw[-1], ds)
        xs = np.interp(s, s_raw, x)
        ys = np.interp(s, s_raw, y)
        heading = np.unwrap(np.arctan2(np.gradient(ys, ds), np.gradient(xs, ds)))
        curvature = np.gradient(heading, ds)
        return cls(xs, ys, heading, curvature, ds=ds, lane_width=lane_width, name=name)

    @classmethod
    def random(cls, rng: np.random.Generator, *, length: float, design_speed: float,
               max_lateral_acceleration: float = 0.3 * GRAVITY,
               lane_width: float = DEFAULT_LANE_WIDTH,
               ds: float = DEFAULT_SAMPLE_SPACING) -> "Road":
        """A procedurally generated road of at least ``length`` [m].

        Alternates straights (40-200 m) and curves. A curve is a clothoid entry
        (30-90 m), an arc (20-200 m) and a clothoid exit; a third of the curves run
        straight into a curve of the opposite hand (an S-bend) instead of exiting to a
        straight. Curve curvature is drawn in [0.25, 1] x kappa_max with a random hand,
        where kappa_max = ``max_lateral_acceleration`` / ``design_speed``^2, so the
        tightest bend needs at most that lateral acceleration at the design speed
        (0.3 g by default, well inside the grip of mu = 1). The road starts with a
        40 m straight so every episode begins settled.
        """
        if not (design_speed > 0 and math.isfinite(design_speed)):
            raise ValueError(f"design_speed must be a positive finite number, got {design_speed!r}")
        kappa_max = max_lateral_acceleration / design_speed**2
        knot_s = [0.0, 40.0]
        knot_k = [0.0, 0.0]
        s = 40.0
        kappa = 0.0
        while s < length:
            new_kappa = rng.choice((-1.0, 1.0)) * rng.uniform(0.25, 1.0) * kappa_max
            if kappa != 0.0 and np.sign(new_kappa) == np.sign(kappa):
                new_kappa = -new_kappa
            s += rng.uniform(30.0, 90.0)
            knot_s.append(s)
            knot_k.append(new_kappa)
            s += rng.uniform(20.0, 200.0)
            knot_s.append(s)
            knot_k.append(new_kappa)
            kappa = new_kappa
            if rng.uniform() < 2.0 / 3.0:
                s += rng.uniform(30.0, 90.0)
                knot_s.append(s)
                knot_k.append(0.0)
                s += rng.uniform(40.0, 200.0)
                knot_s.append(s)
                knot_k.append(0.0)
                kappa = 0.0
        return cls.from_curvature(knot_s, knot_k, ds=ds, lane_width=lane_width, name="random")


# ---------------------------------------------------------------------------
# Compiled tracking kernels. ``road`` is Road.as_array(), ``ds`` its spacing.
# ---------------------------------------------------------------------------

@njit(cache=True, inline="always")
def wrap_angle(angle):
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def project_onto_road(road, ds, x, y, hint):
    """Project (x, y) onto the centreline, searching from segment ``hint``.

    Returns (segment index, s [m], lateral error [m, + left], road heading [rad],
    curvature [1/m]). Beyond either end the last segment is extrapolated, so s
    can be < 0 or > length there.
    """
    n_seg = road.shape[1] - 1
    i = min(max(hint, 0), n_seg - 1)
    t = 0.0
    moved = 0
    for _ in range(road.shape[1]):
        dx = road[R_X, i + 1] - road[R_X, i]
        dy = road[R_Y, i + 1] - road[R_Y, i]
        t = ((x - road[R_X, i]) * dx + (y - road[R_Y, i]) * dy) / (dx * dx + dy * dy)
        # Outside a bend the point can lie beyond the end of one segment and before
        # the start of the next: then the nearest point is the vertex between them.
        if t > 1.0 and i < n_seg - 1:
            if moved < 0:
                t = 1.0
                break
            i += 1
            moved = 1
        elif t < 0.0 and i > 0:
            if moved > 0:
                t = 0.0
                break
            i -= 1
            moved = -1
        else:
            break
    tu = min(max(t, 0.0), 1.0)
    heading = road[R_HEADING, i] + tu * (road[R_HEADING, i + 1] - road[R_HEADING, i])
    curvature = road[R_CURVATURE, i] + tu * (road[R_CURVATURE, i + 1] - road[R_CURVATURE, i])
    px = road[R_X, i] + t * (road[R_X, i + 1] - road[R_X, i])
    py = road[R_Y, i] + t * (road[R_Y, i + 1] - road[R_Y, i])
    lateral = -math.sin(heading) * (x - px) + math.cos(heading) * (y - py)
    return i, (i + t) * ds, lateral, heading, curvature


@njit(cache=True, inline="always")
def curvature_at(road, ds, s):
    """Centreline curvature [1/m] at arc length s [m], held constant beyond the ends."""
    n = road.shape[1]
    u = s / ds
    if u <= 0.0:
        return road[R_CURVATURE, 0]
    if u >= n - 1:
        return road[R_CURVATURE, n - 1]
    i = int(u)
    f = u - i
    return road[R_CURVATURE, i] + f * (road[R_CURVATURE, i + 1] - road[R_CURVATURE, i])
