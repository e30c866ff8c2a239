"""Target speed along a road: the fastest speed profile within a lateral-acceleration,
an acceleration and a braking limit.

The curvature limits the speed pointwise: a vehicle following the centreline at
speed v needs the lateral acceleration v^2 |kappa|, so ``v <= sqrt(a_lat / |kappa|)``,
capped at ``max_speed``. Acceleration and braking limit how fast that envelope can
be followed along s: with constant longitudinal acceleration a, d(v^2)/ds = 2 a, so
v^2 grows at most by ``2 a_accel ds`` going forward and falls at most by
``2 a_brake ds``. A forward pass (accelerate out of every bend) and a backward pass
(brake early enough for every bend) on a grid give the profile; both are exact for
piecewise-constant accelerations, so between grid points v^2 is linear in s and
:meth:`SpeedProfile.speed_at` interpolates v^2, not v.

On a closed road the passes run once round the lap starting from the slowest point
of the curvature envelope, which no constraint can lower further: the profile is
then periodic (the braking for the first bend starts on the last straight).

The accelerations are independent limits (no friction ellipse combining the lateral
and longitudinal demand); the lateral limit holds at every grid point and every
curvature knot, and between grid points to within the interpolation of v^2 against
the convex a_lat / |kappa(s)| (grid spacing 1 m by default).

For the env's kernels (``target_speed="road"``, previewed like curvature):
:meth:`SpeedProfile.as_array` is (s, v^2) knots, piecewise linear, the layout of a
Road's curvature knots; the envs stack them per road with the lane's edges
(``road.lane_knots``, a RoadStack's lane table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .road import Road

#: Default grid spacing [m] of :func:`speed_profile` (every curvature knot is added).
DEFAULT_PROFILE_SPACING = 1.0


@dataclass(frozen=True)
class SpeedLimits:
    """What bounds the target speed.

    Attributes:
        max_speed: the cap on straights [m/s], finite.
        max_lateral_acceleration: v^2 |kappa| at most this [m/s^2].
        max_acceleration: forward acceleration at most this [m/s^2]; inf for no limit.
        max_deceleration: braking at most this [m/s^2, > 0]; inf for no limit.
    """

    max_speed: float
    max_lateral_acceleration: float
    max_acceleration: float
    max_deceleration: float

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_lateral_acceleration", "max_acceleration", "max_deceleration"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
                    or not value > 0 or math.isnan(value):
                raise ValueError(f"SpeedLimits.{name} must be a positive number, got {value!r}")
        for name in ("max_speed", "max_lateral_acceleration"):
            if math.isinf(getattr(self, name)):
                raise ValueError(f"SpeedLimits.{name} must be finite (a straight would have no "
                                 f"speed limit), got {getattr(self, name)!r}")


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """A target speed v(s) along a road: ``speed`` [m/s] at the grid ``s`` [m], with
    v^2 linear in s between grid points (constant acceleration). On a closed road
    (``closed``) s wraps at the last grid point, the lap length, where the speed
    equals the speed at 0."""

    s: np.ndarray
    speed: np.ndarray
    closed: bool
    limits: SpeedLimits

    @property
    def length(self) -> float:
        """Arc length [m] the profile covers (the lap length on a closed road)."""
        return float(self.s[-1])

    def speed_at(self, s) -> np.ndarray:
        """Target speed [m/s] at arc length(s) s [m]: wrapped on a closed road, held
        beyond the ends of an open one."""
        s = np.asarray(s, dtype=np.float64)
        if self.closed:
            s = np.mod(s, self.length)
        return np.sqrt(np.interp(s, self.s, self.speed * self.speed))

    def acceleration_at(self, s) -> np.ndarray:
        """Longitudinal acceleration [m/s^2] the profile asks for at s [m]:
        d(v^2)/ds / 2 on the grid interval holding s (0 beyond an open road's ends)."""
        s = np.asarray(s, dtype=np.float64)
        if self.closed:
            s = np.mod(s, self.length)
        slope = 0.5 * np.diff(self.speed**2) / np.diff(self.s)
        i = np.searchsorted(self.s, s, side="right") - 1
        inside = (i >= 0) & (i < len(slope))
        return np.where(inside, slope[np.clip(i, 0, len(slope) - 1)], 0.0)

    def as_array(self) -> np.ndarray:
        """float64 (2, n) array: rows s [m] and v^2 [m^2/s^2], piecewise linear in s:
        the layout of curvature knots, for a kernel to preview like curvature."""
        return np.stack([self.s, self.speed * self.speed])


def speed_profile(road: Road, limits: SpeedLimits, *, spacing: float = DEFAULT_PROFILE_SPACING,
                  start_speed: float | None = None, end_speed: float | None = None) -> SpeedProfile:
    """The fastest target speed along ``road`` within ``limits`` (module docstring).

    Args:
        road: the road; its curvature knots are grid points, so curvature steps and
            the ends of arcs are met exactly.
        limits: speed, lateral, acceleration and braking limits.
        spacing: the largest grid spacing [m].
        start_speed, end_speed: on an open road, the speed [m/s] at its start (the
            forward pass accelerates from it) and the most it may be at the end (the
            backward pass brakes for it); None: no constraint. A closed road has
            neither.

    Returns:
        A :class:`SpeedProfile`.
    """
    if not isinstance(road, Road):
        raise ValueError(f"road must be a Road, got {type(road).__name__}")
    if not isinstance(limits, SpeedLimits):
        raise ValueError(f"limits must be a SpeedLimits, got {type(limits).__name__}")
    if isinstance(spacing, bool) or not isinstance(spacing, (int, float)) or not (
            math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be a positive finite number of metres, got {spacing!r}")
    for name, value in (("start_speed", start_speed), ("end_speed", end_speed)):
        if value is None:
            continue
        if road.closed:
            raise ValueError(f"{name} is for open roads: a closed road's profile is periodic")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite speed >= 0 m/s, got {value!r}")

    s = _grid(road, spacing)
    envelope = np.minimum(limits.max_speed**2,
                          limits.max_lateral_acceleration / np.maximum(_peak_curvature(road, s), 1e-300))
    if start_speed is not None:
        envelope[0] = min(envelope[0], start_speed**2)
    if end_speed is not None:
        envelope[-1] = min(envelope[-1], end_speed**2)
    gain = 2.0 * limits.max_acceleration * np.diff(s)   # largest rise of v^2 per interval
    loss = 2.0 * limits.max_deceleration * np.diff(s)   # largest fall of v^2 per interval
    if road.closed:
        v_sq = _periodic_passes(envelope, gain, loss)
    else:
        v_sq = _forward(envelope, gain)
        v_sq = _forward(v_sq[::-1], loss[::-1])[::-1]
    return SpeedProfile(s=s, speed=np.sqrt(v_sq), closed=road.closed, limits=limits)


def _grid(road: Road, spacing: float) -> np.ndarray:
    n = max(int(math.ceil(road.length / spacing)), 1)
    return np.unique(np.concatenate([np.linspace(0.0, road.length, n + 1), road.knot_s]))


def _peak_curvature(road: Road, s: np.ndarray) -> np.ndarray:
    # |kappa| at each grid point; at a repeated knot (a curvature step) the larger side.
    peak = np.abs(road.curvature_at(s))
    np.maximum.at(peak, np.searchsorted(s, road.knot_s), np.abs(road.knot_curvature))
    return peak


def _forward(v_sq: np.ndarray, gain: np.ndarray) -> np.ndarray:
    out = v_sq.copy()
    for i in range(len(gain)):
        out[i + 1] = min(out[i + 1], out[i] + gain[i])
    return out


def _periodic_passes(envelope: np.ndarray, gain: np.ndarray, loss: np.ndarray) -> np.ndarray:
    # The last grid point is the first again (s = lap length): drop it, run each pass
    # once round the loop from the envelope's minimum, and repeat point 0 at the end.
    n = len(envelope) - 1
    lap = envelope[:-1].copy()
    lap[0] = min(envelope[0], envelope[-1])
    start = int(np.argmin(lap))
    order = np.roll(np.arange(n), -start)
    forward = _forward(np.append(lap[order], lap[start]), gain[order])
    lap[order] = forward[:-1]
    back_order = np.roll(np.arange(n)[::-1], start + 1)   # start, start-1, ..., start+1
    # Going backward from point i to i-1 crosses interval i-1.
    backward = _forward(np.append(lap[back_order], lap[start]), loss[(back_order - 1) % n])
    lap[back_order] = backward[:-1]
    return np.append(lap, lap[0])
