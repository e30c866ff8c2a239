"""Roads: a centreline defined by its curvature profile.

A :class:`Road` is plain data: a piecewise-linear curvature profile kappa(s)
[1/m] through knots (s_k, kappa_k), a start pose and a lane width. Straights
(kappa = 0), arcs (constant kappa) and clothoids (kappa linear in s) are all
pieces of such a profile, so the curvature, and with it the steady-state steer
and lateral acceleration, is continuous wherever the road's designer wants it.

The vehicle is tracked in road (Frenet) coordinates: arc length s and lateral
error e (+ left of the centreline), whose rates (:func:`frenet_rates`) are
integrated together with the vehicle's own state; the heading error is yaw minus
the centreline heading at s, which is known in closed form. Tracking therefore costs the same at any road length, needs no search,
and a batched env keeps only the knots per vehicle. The sampled geometry (x, y,
heading every ``sample_spacing`` metres and at the end) is computed on first use, for
rendering, plotting and for placing a vehicle given in world coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from ..common.kernels import kernel
from ..common.episode_rng import draw_episode_key, new_stream, next_uniform, next_uniform_in
from ..vehicle.params import GRAVITY
from ..common.trig import sincos, wrap_angle  # noqa: F401  (wrap_angle is part of this module's API)


#: Default lane width [m]; lanes of motorways and main roads are 3.5-3.75 m.
DEFAULT_LANE_WIDTH = 3.6
#: Spacing of the sampled geometry [m]. Linear interpolation between samples is
#: off the true centreline by at most ds^2 kappa / 8: 0.3 mm for kappa < 0.01 1/m.
DEFAULT_SAMPLE_SPACING = 0.5
#: Floor on the Frenet scale factor 1 - kappa e: it reaches 0 only at the centre of
#: curvature, hundreds of lane widths away on any drivable road.
FRENET_MIN_SCALE = 0.05

# Rows of Road.as_array().
R_S, R_X, R_Y, R_HEADING, R_CURVATURE = range(5)

# Random roads (see Road.random): section lengths [m] and curvature range.
RANDOM_FIRST_STRAIGHT = 40.0
RANDOM_STRAIGHT = (40.0, 200.0)
RANDOM_CLOTHOID = (30.0, 90.0)
RANDOM_ARC = (20.0, 200.0)
RANDOM_CURVATURE_FRACTION = (0.25, 1.0)
RANDOM_S_BEND_PROBABILITY = 1.0 / 3.0


@dataclass(frozen=True, eq=False)
class Road:
    """A centreline: curvature kappa [1/m] piecewise linear in arc length s [m]
    through the knots (a knot repeated at the same s is a step in curvature), starting at (start_x, start_y) [m] with heading
    start_heading [rad], with a lane of ``lane_width`` [m]. Beyond the last knot the
    road ends (the env terminates there; a closed road wraps instead). Optional data
    for real roads: the edges as
    distances from the centreline along s (``boundary_*``, constant half lane widths
    when absent) and ``closed`` for a circuit."""

    knot_s: np.ndarray
    knot_curvature: np.ndarray
    lane_width: float = DEFAULT_LANE_WIDTH
    start_x: float = 0.0
    start_y: float = 0.0
    start_heading: float = 0.0
    name: str = "custom"
    sample_spacing: float = DEFAULT_SAMPLE_SPACING
    #: Lane boundaries as distances [m] from the centreline, piecewise linear in s
    #: through the knots ``boundary_s`` [m] (a repeated knot is a step): to the left
    #: edge ``boundary_left`` (+ left) and to the right edge ``boundary_right`` (+ right),
    #: held beyond the last knot. All three None (the default): half of ``lane_width``
    #: on either side everywhere. See :attr:`boundaries`.
    boundary_s: np.ndarray | None = None
    boundary_left: np.ndarray | None = None
    boundary_right: np.ndarray | None = None
    #: A circuit: the end pose is the start pose, and s wraps at :attr:`lap_length`.
    closed: bool = False

    def __post_init__(self) -> None:
        knot_s = np.ascontiguousarray(self.knot_s, dtype=np.float64)
        knot_k = np.ascontiguousarray(self.knot_curvature, dtype=np.float64)
        if knot_s.ndim != 1 or knot_s.shape != knot_k.shape or len(knot_s) < 2:
            raise ValueError(f"knot_s and knot_curvature must be 1-D of the same length >= 2, "
                             f"got shapes {knot_s.shape} and {knot_k.shape}")
        problem, bad = first_bad_knot(knot_s, knot_k)
        if problem == KNOT_NOT_FINITE:
            raise ValueError(f"road knots must be finite, knot {bad} is "
                             f"(s={float(knot_s[bad])!r}, curvature={float(knot_k[bad])!r})")
        if problem == KNOT_OUT_OF_ORDER:
            raise ValueError(f"knot_s must start at 0, not decrease (a repeated knot is a curvature "
                             f"step) and end beyond 0; got knot_s starting {knot_s[:4].tolist()} and "
                             f"ending {float(knot_s[-1])!r}")
        for key in ("lane_width", "sample_spacing"):
            value = getattr(self, key)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"Road.{key} must be a positive finite number, got {value!r}")
        for key in ("start_x", "start_y", "start_heading"):
            if not math.isfinite(getattr(self, key)):
                raise ValueError(f"Road.{key} must be finite, got {getattr(self, key)!r}")
        knot_s.setflags(write=False)
        knot_k.setflags(write=False)
        object.__setattr__(self, "knot_s", knot_s)
        object.__setattr__(self, "knot_curvature", knot_k)
        object.__setattr__(self, "closed", bool(self.closed))
        given = [getattr(self, key) is not None for key in BOUNDARY_FIELDS]
        if any(given):
            if not all(given):
                raise ValueError(f"give all of {BOUNDARY_FIELDS} or none, got {given}")
            for key, row in zip(BOUNDARY_FIELDS, checked_boundaries(
                    self.boundary_s, self.boundary_left, self.boundary_right)):
                object.__setattr__(self, key, row)

    @property
    def lap_length(self) -> float:
        """Arc length [m] at which s wraps: the length of a closed road, inf otherwise."""
        return self.length if self.closed else math.inf

    @cached_property
    def boundaries(self) -> np.ndarray:
        """float64 (3, n) read-only array: rows knot s [m], distance to the left edge
        [m, + left] and to the right edge [m, + right], piecewise linear in s (a
        repeated knot is a step), held beyond the ends. Without boundary knots: two
        knots at 0 and the length, half of ``lane_width`` either side."""
        if self.boundary_s is None:
            half = 0.5 * self.lane_width
            packed = np.array([[0.0, self.length], [half, half], [half, half]])
        else:
            packed = np.stack([self.boundary_s, self.boundary_left, self.boundary_right])
        packed.setflags(write=False)
        return packed

    def left_width_at(self, s) -> np.ndarray:
        """Distance [m] from the centreline to the left edge at arc length(s) s [m]."""
        return _interp_boundary(self.boundaries, 1, s)

    def right_width_at(self, s) -> np.ndarray:
        """Distance [m] from the centreline to the right edge at arc length(s) s [m]."""
        return _interp_boundary(self.boundaries, 2, s)

    @property
    def length(self) -> float:
        """Centreline length [m]."""
        return float(self.knot_s[-1])

    @property
    def ds(self) -> float:
        """Spacing of the sampled geometry [m]."""
        return self.sample_spacing

    @cached_property
    def profile(self) -> np.ndarray:
        """float64 (3, n_knots) read-only array the kernels read: rows knot s [m],
        curvature [1/m] and centreline heading [rad] at the knots."""
        packed = np.empty((3, len(self.knot_s)), dtype=np.float64)
        packed[0] = self.knot_s
        packed[1] = self.knot_curvature
        fill_knot_headings(packed, len(self.knot_s), self.start_heading)
        packed.setflags(write=False)
        return packed

    # --- sampled geometry (lazy) ---------------------------------------------
    @cached_property
    def _samples(self) -> np.ndarray:
        # Every sample_spacing from 0, and the end itself, so the samples span the
        # whole road (the last interval is then shorter).
        n = int(math.floor(self.length / self.sample_spacing)) + 1
        s = np.arange(n) * self.sample_spacing
        if s[-1] < self.length:
            s = np.append(s, self.length)
            n += 1
        heading = self.heading_at(s)
        # Simpson's rule on each sample interval (heading is known exactly).
        width = np.full(n - 1, self.sample_spacing)
        width[-1] = s[-1] - s[-2]
        mid = self.heading_at(s[:-1] + 0.5 * width)
        w = width / 6.0
        dx = w * (np.cos(heading[:-1]) + 4.0 * np.cos(mid) + np.cos(heading[1:]))
        dy = w * (np.sin(heading[:-1]) + 4.0 * np.sin(mid) + np.sin(heading[1:]))
        packed = np.empty((5, n), dtype=np.float64)
        packed[R_S] = s
        packed[R_X] = self.start_x + np.concatenate(([0.0], np.cumsum(dx)))
        packed[R_Y] = self.start_y + np.concatenate(([0.0], np.cumsum(dy)))
        packed[R_HEADING] = heading
        packed[R_CURVATURE] = np.interp(s, self.knot_s, self.knot_curvature)
        packed.setflags(write=False)
        return packed

    def as_array(self) -> np.ndarray:
        """float64 (5, n) read-only samples: rows s, x, y, heading, curvature."""
        return self._samples

    @property
    def s(self) -> np.ndarray:
        """Arc length of each sample [m]."""
        return self._samples[R_S]

    @property
    def x(self) -> np.ndarray:
        """Sampled centreline X [m]."""
        return self._samples[R_X]

    @property
    def y(self) -> np.ndarray:
        """Sampled centreline Y [m]."""
        return self._samples[R_Y]

    @property
    def heading(self) -> np.ndarray:
        """Sampled centreline heading [rad], continuous (not wrapped)."""
        return self._samples[R_HEADING]

    @property
    def curvature(self) -> np.ndarray:
        """Sampled centreline curvature [1/m]."""
        return self._samples[R_CURVATURE]

    def curvature_at(self, s) -> np.ndarray:
        """Curvature [1/m] at arc length(s) s [m] (held beyond the ends)."""
        return np.interp(s, self.knot_s, self.knot_curvature)

    def heading_at(self, s) -> np.ndarray:
        """Heading [rad] at arc length(s) s [m]: the exact integral of kappa(s), with
        the curvature held beyond either end (as the kernels' ``centreline_in``)."""
        s = np.asarray(s, dtype=np.float64)
        ks, kk, at_knots = self.profile
        seg_len = np.diff(ks)
        i = np.clip(np.searchsorted(ks, s, side="right") - 1, 0, len(ks) - 2)
        safe_len = np.where(seg_len > 0.0, seg_len, 1.0)
        slope = np.where((seg_len[i] > 0.0) & (s >= ks[0]), (kk[i + 1] - kk[i]) / safe_len[i], 0.0)
        beyond = s > ks[-1]
        u = np.where(beyond, seg_len[i], s - ks[i])
        heading = at_knots[i] + kk[i] * u + 0.5 * slope * u**2
        return np.where(beyond, heading + kk[-1] * (s - ks[-1]), heading)

    def nearest_segment(self, x: float, y: float) -> int:
        """Index of the sample segment starting nearest (x, y) [m]. Where the road
        passes the same place twice (laps of a circle) either pass may match."""
        i = int(np.argmin((self.x - x) ** 2 + (self.y - y) ** 2))
        return min(i, len(self.x) - 2)

    def to_frenet(self, x: float, y: float, yaw: float,
                  near_s: float | None = None) -> tuple[float, float, float]:
        """(s [m], lateral error [m, + left], heading error [rad, wrapped]) of a world
        pose, projected onto the nearest part of the centreline, or onto the part
        nearest arc length ``near_s`` [m] where the road passes a place twice."""
        if near_s is None:
            hint = self.nearest_segment(x, y)
        else:
            hint = int(min(max(near_s / self.sample_spacing, 0), len(self.x) - 2))
        _, s, lateral, road_heading = project_onto_samples(
            self.as_array(), float(x), float(y), hint)
        return s, lateral, float(wrap_angle(yaw - road_heading))

    def from_frenet(self, s: float, lateral: float, heading_error: float) -> tuple[float, float, float]:
        """World pose (x [m], y [m], yaw [rad]) of a Frenet pose on this road: the
        centreline point at ``s`` [m] integrated from the sample before it by Simpson's
        rule (so it lies on the road's own curve, not on a chord between samples;
        beyond either end the centreline goes on with the end's curvature), moved
        ``lateral`` [m, + left] along the normal."""
        samples = self.as_array()
        i = min(max(int(np.searchsorted(samples[R_S], s, side="right")) - 1, 0), samples.shape[1] - 2)
        u = float(s) - samples[R_S, i]
        start, mid, heading = samples[R_HEADING, i], *self.heading_at([samples[R_S, i] + 0.5 * u, s])
        px = samples[R_X, i] + u / 6.0 * (math.cos(start) + 4.0 * math.cos(mid) + math.cos(heading))
        py = samples[R_Y, i] + u / 6.0 * (math.sin(start) + 4.0 * math.sin(mid) + math.sin(heading))
        return px - lateral * math.sin(heading), py + lateral * math.cos(heading), heading + heading_error

    def max_speed(self, lateral_acceleration: float) -> float:
        """Speed [m/s] at which the tightest curve needs ``lateral_acceleration`` [m/s^2]."""
        kappa = float(np.max(np.abs(self.knot_curvature)))
        return math.inf if kappa == 0.0 else math.sqrt(lateral_acceleration / kappa)

    # --- constructors -------------------------------------------------------
    @classmethod
    def load(cls, path, **kwargs) -> "Road":
        """The Road of a file, read by the format its suffix names (:data:`ROAD_FORMATS`:
        ``.xodr`` OpenDRIVE, ``.csv`` racetrack database); ``kwargs`` go to that
        format's reader."""
        return road_format_for(path).read(path, **kwargs)

    @classmethod
    def from_opendrive(cls, path, road_id: str | None = None, lane_id: int = -1, **kwargs) -> "Road":
        """The centre of lane ``lane_id`` of an OpenDRIVE map, starting on road
        ``road_id``: see :func:`bicycle_env.roads.readers.opendrive.read_opendrive`."""
        return road_format("opendrive").read(path, road_id, lane_id, **kwargs)

    @classmethod
    def from_track_csv(cls, path, **kwargs) -> "Road":
        """A circuit from a racetrack-database CSV: see
        :func:`bicycle_env.roads.readers.tracks.read_track_csv`."""
        return road_format("track_csv").read(path, **kwargs)

    @classmethod
    def from_track(cls, x, y, width_right, width_left, closed: bool = True, **kwargs) -> "Road":
        """A smooth road through survey points: see
        :func:`bicycle_env.roads.readers.tracks.fit_track`."""
        return road_format("track_points").read(x, y, width_right, width_left, closed=closed, **kwargs)

    @classmethod
    def straight(cls, length: float, **kwargs) -> "Road":
        """A straight road of ``length`` [m] along the start heading."""
        kwargs.setdefault("name", "straight")
        return cls(np.array([0.0, length]), np.zeros(2), **kwargs)

    @classmethod
    def circle(cls, radius: float, length: float, *, left: bool = True, **kwargs) -> "Road":
        """A constant-radius road [m] (turning left by default), ``length`` [m] of arc,
        laps included. It starts on the arc: the entry is a curvature step."""
        if not (radius > 0 and math.isfinite(radius)):
            raise ValueError(f"radius must be a positive finite number, got {radius!r}")
        kappa = (1.0 if left else -1.0) / radius
        kwargs.setdefault("name", "circle")
        return cls(np.array([0.0, length]), np.array([kappa, kappa]), **kwargs)

    @classmethod
    def from_xy(cls, x, y, *, lane_width: float = DEFAULT_LANE_WIDTH, name: str = "custom",
                sample_spacing: float = DEFAULT_SAMPLE_SPACING) -> "Road":
        """A road through a dense polyline (x, y) [m]: a knot at every point, with
        the curvature estimated by finite differences. The rebuilt centreline follows
        the polyline closely when the points are dense and the path smooth; a
        smooth path known in closed form is better given through its curvature."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        seg = np.hypot(np.diff(x), np.diff(y))
        if len(seg) < 2 or np.any(seg <= 0):
            raise ValueError("a polyline needs at least three distinct points")
        s_raw = np.concatenate(([0.0], np.cumsum(seg)))
        heading = np.unwrap(np.arctan2(np.gradient(y, s_raw), np.gradient(x, s_raw)))
        return cls(s_raw, np.gradient(heading, s_raw), lane_width=lane_width,
                   start_x=float(x[0]), start_y=float(y[0]), start_heading=float(heading[0]),
                   name=name, sample_spacing=sample_spacing)

    @classmethod
    def double_lane_change(cls, length: float, *, lateral_offset: float = 3.5,
                           lane_width: float = DEFAULT_LANE_WIDTH) -> "Road":
        """The ISO 3888-1 double lane change course as a centreline.

        Sections along X [m]: entry lane 0-15, lateral transition 15-45, offset lane
        45-70 (shifted ``lateral_offset`` m to the left), transition back 70-95, exit
        lane 95-110, then straight on to ``length`` [m] of arc. The transitions are
        half-cosine ramps y(x); the curvature y'' / (1 + y'^2)^1.5 and arc length are
        evaluated in closed form every 5 cm. Peak curvature is about
        offset pi^2 / (2 * 25^2) = 0.0276 1/m on the return ramp: following the
        centreline needs 6.2 m/s^2 at 15 m/s; at the ISO test speed of 80 km/h only a
        driver who uses the width of the cone lanes gets through.
        """
        step = 0.05
        if length <= 110.0 + 1.0:
            raise ValueError(f"a double lane change needs length > 111 m, got {length!r}")
        knot_s = [0.0]
        knot_k = [0.0]
        x_done = 0.0
        s_done = 0.0
        for x0, span, sign in ((15.0, 30.0, 1.0), (70.0, 25.0, -1.0)):
            x = x0 + np.linspace(0.0, span, int(round(span / step)) + 1)
            w = math.pi / span
            slope = sign * 0.5 * lateral_offset * w * np.sin(w * (x - x0))
            bend = sign * 0.5 * lateral_offset * w * w * np.cos(w * (x - x0))
            stretch = np.sqrt(1.0 + slope * slope)
            s_ramp = s_done + (x0 - x_done) + np.concatenate(
                ([0.0], np.cumsum(0.5 * np.diff(x) * (stretch[1:] + stretch[:-1]))))
            # A cosine ramp starts and ends with a curvature step: repeated knots.
            knot_s += [s_ramp[0], *s_ramp, s_ramp[-1]]
            knot_k += [0.0, *(bend / stretch**3), 0.0]
            x_done, s_done = x0 + span, s_ramp[-1]
        knot_s.append(s_done + (length - x_done))
        knot_k.append(0.0)
        return cls(np.array(knot_s), np.array(knot_k), lane_width=lane_width,
                   name="double_lane_change")

    @classmethod
    def random(cls, rng: np.random.Generator, *, length: float, design_speed: float,
               max_lateral_acceleration: float = 0.3 * GRAVITY,
               lane_width: float = DEFAULT_LANE_WIDTH) -> "Road":
        """A procedurally generated road of at least ``length`` [m].

        It opens with a 40 m straight, so every episode starts settled, then
        alternates curves and straights (40-200 m). A curve is a clothoid entry
        (30-90 m), an arc (20-200 m) and a clothoid exit (30-90 m) to a straight;
        a third of the curves instead run straight into a curve of the opposite hand
        (an S-bend). Arc curvature is drawn in [0.25, 1] x kappa_max with a random
        hand, kappa_max = ``max_lateral_acceleration`` / ``design_speed``^2, so the
        tightest bend needs at most that lateral acceleration at the design speed
        (0.3 g by default, well inside the grip of mu = 1).
        """
        return cls.random_from_key(draw_episode_key(rng), length=length, design_speed=design_speed,
                                   max_lateral_acceleration=max_lateral_acceleration,
                                   lane_width=lane_width)

    @classmethod
    def random_from_key(cls, key: int, *, length: float, design_speed: float,
                        max_lateral_acceleration: float = 0.3 * GRAVITY,
                        lane_width: float = DEFAULT_LANE_WIDTH) -> "Road":
        """The random road of episode key ``key`` (see :mod:`bicycle_env.episode_rng`)."""
        return cls.random_from_stream(
            new_stream(key), length=length, lane_width=lane_width,
            max_curvature=random_road_max_curvature(design_speed, max_lateral_acceleration))

    @classmethod
    def random_from_stream(cls, stream: np.ndarray, *, length: float, max_curvature: float,
                           lane_width: float = DEFAULT_LANE_WIDTH) -> "Road":
        """The random road drawn next from an episode stream (advanced in place)."""
        knots = np.empty((2, random_road_max_knots(length)))
        n = random_road_knots(stream, length, max_curvature, knots[0], knots[1])
        return cls.random_from_knots(knots, n, lane_width=lane_width)

    @classmethod
    def random_from_knots(cls, knots: np.ndarray, n_knots: int, *,
                          lane_width: float = DEFAULT_LANE_WIDTH) -> "Road":
        """The random road of the first ``n_knots`` knots drawn into ``knots`` (row 0 the
        knots' arc length s [m], row 1 their curvature [1/m]; a RoadStack's profile rows
        as a compiled reset fills them). The knots are copied: the next reset draws over
        the array."""
        return cls(knots[0, :n_knots].copy(), knots[1, :n_knots].copy(), lane_width=lane_width, name="random")



class RoadFormat(NamedTuple):
    """A way to build a :class:`Road` from outside data: a reader module registers one
    (:func:`register_road_format`) when :mod:`bicycle_env.roads.readers` imports it.
    ``suffixes`` (lower case, with the dot) are the files :meth:`Road.load` and
    ``python -m bicycle_env.roads`` read with it; a format with none reads data in
    memory (survey points)."""

    name: str
    suffixes: tuple[str, ...]
    read: Callable[..., "Road"]
    description: str


#: The registered formats by name, in registration order.
ROAD_FORMATS: dict[str, RoadFormat] = {}


def register_road_format(road_format: RoadFormat) -> RoadFormat:
    """Add a format to :data:`ROAD_FORMATS`; a name or suffix taken already is refused."""
    taken = {suffix for known in ROAD_FORMATS.values() for suffix in known.suffixes}
    if road_format.name in ROAD_FORMATS or taken.intersection(road_format.suffixes):
        raise ValueError(f"road format {road_format.name!r} ({road_format.suffixes}) is registered already")
    ROAD_FORMATS[road_format.name] = road_format
    return road_format


def road_format(name: str) -> RoadFormat:
    """The registered format ``name``."""
    try:
        return ROAD_FORMATS[name]
    except KeyError:
        raise ValueError(f"unknown road format {name!r}; registered: {sorted(ROAD_FORMATS)}") from None


def road_format_for(path) -> RoadFormat:
    """The registered format that reads ``path``, by its suffix, or ValueError."""
    suffix = Path(path).suffix.lower()
    for known in ROAD_FORMATS.values():
        if suffix in known.suffixes:
            return known
    described = ", ".join(f"{known.description} ({'/'.join(known.suffixes)})"
                          for known in ROAD_FORMATS.values() if known.suffixes)
    raise ValueError(f"{path}: expected {described}, got {suffix!r}")


BOUNDARY_FIELDS = ("boundary_s", "boundary_left", "boundary_right")


KNOT_OK, KNOT_NOT_FINITE, KNOT_OUT_OF_ORDER = range(3)


@kernel()
def first_bad_knot(knot_s, knot_k):
    """(problem, index) of the first knot that breaks a Road's rules: KNOT_NOT_FINITE
    (a NaN or infinite s or curvature), else KNOT_OUT_OF_ORDER (s not starting at 0,
    decreasing, or ending at or before 0), else (KNOT_OK, -1). One compiled pass, as
    a random road is built at every reset."""
    for k in range(knot_s.shape[0]):
        if not (math.isfinite(knot_s[k]) and math.isfinite(knot_k[k])):
            return KNOT_NOT_FINITE, k
    if knot_s[0] != 0.0:
        return KNOT_OUT_OF_ORDER, 0
    for k in range(1, knot_s.shape[0]):
        if knot_s[k] < knot_s[k - 1]:
            return KNOT_OUT_OF_ORDER, k
    if knot_s[-1] <= 0.0:
        return KNOT_OUT_OF_ORDER, knot_s.shape[0] - 1
    return KNOT_OK, -1


def checked_boundaries(boundary_s, left, right) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read-only float64 copies of boundary knots (see Road.boundary_s), or ValueError."""
    rows = [np.array(row, dtype=np.float64) for row in (boundary_s, left, right)]
    if rows[0].ndim != 1 or len(rows[0]) < 1 or any(row.shape != rows[0].shape for row in rows):
        raise ValueError(f"boundary_s, boundary_left and boundary_right must be 1-D of the same "
                         f"length >= 1, got shapes {[row.shape for row in rows]}")
    bad = np.flatnonzero(~np.all(np.isfinite(np.stack(rows)), axis=0))
    if len(bad):
        raise ValueError(f"boundary knots must be finite, knot {bad[0]} is "
                         f"{[float(row[bad[0]]) for row in rows]}")
    if rows[0][0] != 0.0 or np.any(np.diff(rows[0]) < 0):
        raise ValueError(f"boundary_s must start at 0 and not decrease, got {rows[0][:4].tolist()}...")
    narrow = np.flatnonzero(rows[1] + rows[2] <= 0.0)
    if len(narrow):
        raise ValueError(f"the lane must have a positive width: at boundary knot {narrow[0]} "
                         f"(s={float(rows[0][narrow[0]])!r} m) left + right = "
                         f"{float(rows[1][narrow[0]] + rows[2][narrow[0]])!r} m")
    for row in rows:
        row.setflags(write=False)
    return rows[0], rows[1], rows[2]



def _interp_boundary(boundaries: np.ndarray, row: int, s) -> np.ndarray:
    # np.interp takes the right-hand value at a repeated knot: the step is at that s.
    return np.interp(s, boundaries[0], boundaries[row])


def knots_from_segments(length, turn, moment) -> tuple[np.ndarray, np.ndarray]:
    """Curvature knots (s [m], kappa [1/m]) of consecutive segments, each the linear
    kappa(u) = a + b u whose integral over the segment is ``turn`` [rad] and whose first
    moment (the integral of kappa u, u from the segment's start) is ``moment`` [rad m]:
    the L2 projection of a smooth curvature onto linear functions. The heading is then
    exact at every knot and each segment's first-order position error cancels; a knot
    is repeated where neighbouring segments disagree (a small curvature step)."""
    h = np.asarray(length, dtype=np.float64)
    turn = np.asarray(turn, dtype=np.float64)
    slope = (np.asarray(moment, dtype=np.float64) - 0.5 * turn * h) * 12.0 / h**3
    start_k = turn / h - 0.5 * slope * h
    ends = np.concatenate(([0.0], np.cumsum(h)))
    knot_s = np.column_stack([ends[:-1], ends[1:]]).ravel()
    knot_k = np.column_stack([start_k, start_k + slope * h]).ravel()
    return knot_s, knot_k


def random_road_max_curvature(design_speed: float, max_lateral_acceleration: float) -> float:
    """kappa_max [1/m] of random roads for a design speed [m/s] and lateral
    acceleration [m/s^2]."""
    if not (design_speed > 0 and math.isfinite(design_speed)):
        raise ValueError(f"design_speed must be a positive finite number, got {design_speed!r}")
    return max_lateral_acceleration / design_speed**2


def random_road_max_knots(length: float) -> int:
    """An upper bound on the knots of a random road of ``length`` [m]: each curve
    adds at least 50 m and at most four knots."""
    shortest_curve = RANDOM_CLOTHOID[0] + RANDOM_ARC[0]
    return 2 + 4 * (int(math.ceil(max(length - RANDOM_FIRST_STRAIGHT, 0.0) / shortest_curve)) + 1)


@kernel()
def random_road_knots(stream, length, max_curvature, knot_s, knot_k):
    """Fill ``knot_s``/``knot_k`` with a random road of at least ``length`` [m] drawn
    from ``stream`` (see Road.random); returns the knot count. The arrays need
    ``random_road_max_knots(length)`` entries."""
    knot_s[0] = 0.0
    knot_k[0] = 0.0
    knot_s[1] = RANDOM_FIRST_STRAIGHT
    knot_k[1] = 0.0
    n = 2
    s = RANDOM_FIRST_STRAIGHT
    kappa = 0.0
    while s < length and n + 4 <= knot_s.shape[0]:
        hand = 1.0 if next_uniform(stream) < 0.5 else -1.0
        if kappa != 0.0:  # an S-bend reverses the hand of the curve before
            hand = -1.0 if kappa > 0.0 else 1.0
        kappa = hand * max_curvature * next_uniform_in(stream, RANDOM_CURVATURE_FRACTION[0],
                                                       RANDOM_CURVATURE_FRACTION[1])
        s += next_uniform_in(stream, RANDOM_CLOTHOID[0], RANDOM_CLOTHOID[1])
        knot_s[n] = s
        knot_k[n] = kappa
        s += next_uniform_in(stream, RANDOM_ARC[0], RANDOM_ARC[1])
        knot_s[n + 1] = s
        knot_k[n + 1] = kappa
        n += 2
        if next_uniform(stream) >= RANDOM_S_BEND_PROBABILITY:
            s += next_uniform_in(stream, RANDOM_CLOTHOID[0], RANDOM_CLOTHOID[1])
            knot_s[n] = s
            knot_k[n] = 0.0
            s += next_uniform_in(stream, RANDOM_STRAIGHT[0], RANDOM_STRAIGHT[1])
            knot_s[n + 1] = s
            knot_k[n + 1] = 0.0
            n += 2
            kappa = 0.0
    return n


@kernel()
def fill_knot_headings(profile, n_knots, start_heading):
    """Row 2 of a profile: the centreline heading [rad] at each of the first
    ``n_knots`` knots, integrating the piecewise-linear curvature exactly."""
    profile[2, 0] = start_heading
    for i in range(1, n_knots):
        profile[2, i] = profile[2, i - 1] + 0.5 * (profile[0, i] - profile[0, i - 1]) * (
            profile[1, i] + profile[1, i - 1])


@kernel(inline="always")
def frenet_rates(vx, vy, lateral_error, heading_error, curvature):
    """(ds/dt [m/s], de/dt [m/s]) of a body moving at (vx, vy) [m/s] in its own
    frame, at lateral error e [m] and heading error [rad] from a centreline of the
    given curvature [1/m]. The heading error itself is not integrated: it is
    yaw - centreline heading(s), both known exactly, so a curvature step inside an
    integration step cannot leave a lasting heading offset."""
    sin_h, cos_h = sincos(heading_error)
    s_dot = (vx * cos_h - vy * sin_h) / max(1.0 - curvature * lateral_error, FRENET_MIN_SCALE)
    return s_dot, vx * sin_h + vy * cos_h



@kernel()
def project_onto_samples(samples, x, y, hint):
    """Project (x, y) onto the sampled centreline, searching from segment ``hint``.

    Returns (segment index, s [m], lateral error [m, + left], road heading [rad]).
    Beyond either end the end segment is extrapolated.
    """
    n_seg = samples.shape[1] - 1
    i = min(max(hint, 0), n_seg - 1)
    t = 0.0
    moved = 0
    for _ in range(samples.shape[1]):
        dx = samples[R_X, i + 1] - samples[R_X, i]
        dy = samples[R_Y, i + 1] - samples[R_Y, i]
        t = ((x - samples[R_X, i]) * dx + (y - samples[R_Y, i]) * dy) / (dx * dx + dy * dy)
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
    heading = samples[R_HEADING, i] + tu * (samples[R_HEADING, i + 1] - samples[R_HEADING, i])
    px = samples[R_X, i] + t * (samples[R_X, i + 1] - samples[R_X, i])
    py = samples[R_Y, i] + t * (samples[R_Y, i + 1] - samples[R_Y, i])
    lateral = -math.sin(heading) * (x - px) + math.cos(heading) * (y - py)
    return i, samples[R_S, i] + t * (samples[R_S, i + 1] - samples[R_S, i]), lateral, heading
