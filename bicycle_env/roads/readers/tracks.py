"""Race circuits from survey points: a smooth curvature profile through noisy data.

:func:`fit_track` (also ``Road.from_track``) takes centreline points with the track
width to either side, :func:`read_track_csv` (also ``Road.from_track_csv``) reads
them from the TUMFTM racetrack-database format
(https://github.com/TUMFTM/racetrack-database): a header
``# x_m,y_m,w_tr_right_m,w_tr_left_m`` and one point per row, the rows a closed loop
whose last point is not repeated.

The fit. A parametric smoothing spline of degree 5 (scipy's ``splprep``, periodic
for a closed track, chord-length parameter) is fitted to the points. Its curvature
becomes a :class:`Road` profile as in the OpenDRIVE reader: on segments of at most
``KNOT_SPACING`` of the parameter that do not straddle the spline's knots, the
linear curvature with the same integral and first moment (8-point Gauss-Legendre),
so the heading is exact at every knot and the Road follows the spline to millimetres
over a whole lap (2 to 4 mm on the shipped circuits when the spline interpolates).
The smoothing is the largest of ``SMOOTHING_STEPS`` (target RMS residuals, a fifth of
the tolerance down to interpolation) for which every survey point lies within
``tolerance`` (0.25 m by default) of the Road's centreline, measured by projecting
the point onto the centreline the Road integrates from its own curvature. A closed
track then closes exactly: a correction c0 + c1 cos(2 pi s / L) + c2 sin(2 pi s / L)
of the curvature (a few 1e-6 1/m on the shipped circuits), found by Newton's method,
makes the heading turn by a whole number of turns and the end meet the start; the
tolerance is checked after it. The curvature is periodic, so it is continuous across
the start line.

The widths. Each point's widths to the left and right are kept, moved by the point's
lateral distance from the fitted centreline so the track edges stay where the survey
put them: the Road's ``boundary_left``/``boundary_right`` knots are at the feet of the points (their
projections onto the centreline), and its ``lane_width`` is twice the smallest of them.

Bad input (NaN, too few points, a repeated point, a width that is not positive,
points out of order: a turn of more than 90 degrees from one chord to the next, or a
crossing of chords less than 100 m apart along the track) raises a ValueError naming
the row. A centreline that crosses itself further apart (a bridge or tunnel, as
Suzuka's figure of eight) is read: the Road's arc length tells the passes apart. scipy is needed
(``pip install bicycle-env[maps]``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..road import DEFAULT_SAMPLE_SPACING, Road, RoadFormat, knots_from_segments, register_road_format

#: Largest distance [m] of a survey point from the fitted centreline, by default.
TRACK_TOLERANCE = 0.25
#: Largest spacing [m] of curvature knots along the fitted centreline.
KNOT_SPACING = 1.0
#: Target RMS residuals tried, as fractions of the tolerance (0: interpolation).
SMOOTHING_STEPS = (0.2, 0.1, 0.05, 0.02, 0.0)
#: Fewest points a track needs (a periodic quintic spline needs more than 5).
MIN_POINTS = 8
#: The racetrack-database columns.
CSV_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
SPLINE_DEGREE = 5
CLOSURE_ITERATIONS = 6
#: The sharpest turn [rad] between one survey chord and the next: beyond it the points
#: run back on themselves (survey points of a hairpin turn by a few tens of degrees).
MAX_POINT_TURN = math.radians(90.0)
#: The least distance [m] along the track between two chords that cross: a bridge or
#: tunnel (a figure of eight) has the passes far apart; a closer crossing is a tangle.
MIN_CROSSING_SEPARATION = 100.0

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(8)


def _scipy_interpolate():
    try:
        from scipy import interpolate
    except ImportError:
        raise ImportError("fitting a track needs scipy: pip install 'bicycle-env[maps]'") from None
    return interpolate


def read_track_csv(path, *, tolerance: float = TRACK_TOLERANCE, name: str | None = None,
                   sample_spacing: float = DEFAULT_SAMPLE_SPACING) -> Road:
    """A closed circuit from a racetrack-database CSV file (see the module docstring)."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read the file: {err}") from None
    rows, labels = [], []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("#"):
            columns = tuple(c.strip() for c in text.lstrip("#").split(","))
            if rows or columns != CSV_COLUMNS:
                raise ValueError(f"{path}: line {number}: expected the header "
                                 f"'# {','.join(CSV_COLUMNS)}' first, got {text!r}")
            continue
        fields = text.split(",")
        try:
            values = [float(field) for field in fields]
        except ValueError:
            raise ValueError(f"{path}: line {number}: not four numbers: {text!r}") from None
        if len(values) != len(CSV_COLUMNS):
            raise ValueError(f"{path}: line {number}: {len(values)} columns, expected "
                             f"{len(CSV_COLUMNS)} ({','.join(CSV_COLUMNS)})")
        rows.append(values)
        labels.append(f"{path.name} line {number}")
    data = np.array(rows, dtype=np.float64).reshape(-1, len(CSV_COLUMNS))
    return _fit(data[:, 0], data[:, 1], data[:, 2], data[:, 3], closed=True, tolerance=tolerance,
                name=name or path.stem, labels=labels, sample_spacing=sample_spacing)


def fit_track(x, y, width_right, width_left, *, closed: bool = True,
              tolerance: float = TRACK_TOLERANCE, name: str = "track",
              sample_spacing: float = DEFAULT_SAMPLE_SPACING) -> Road:
    """A Road through survey points (x, y) [m] with the track widths to the right and
    left [m] of each, closed (a circuit; the last point is not the first again) or
    open (a road from the first point to the last). See the module docstring."""
    arrays = [np.asarray(a, dtype=np.float64) for a in (x, y, width_right, width_left)]
    if any(a.ndim != 1 or a.shape != arrays[0].shape for a in arrays):
        raise ValueError(f"x, y, width_right and width_left must be 1-D of the same length, got "
                         f"shapes {[a.shape for a in arrays]}")
    return _fit(*arrays, closed=closed, tolerance=tolerance, name=name,
                labels=[f"point {i}" for i in range(len(arrays[0]))], sample_spacing=sample_spacing)


def _check_points(x, y, width_right, width_left, closed, labels) -> None:
    if len(x) < MIN_POINTS:
        raise ValueError(f"a track needs at least {MIN_POINTS} points, got {len(x)}")
    for column, values in (("x", x), ("y", y), ("width_right", width_right), ("width_left", width_left)):
        bad = np.flatnonzero(~np.isfinite(values))
        if len(bad):
            raise ValueError(f"{labels[bad[0]]}: {column} is {float(values[bad[0]])!r}")
        if column.startswith("width"):
            bad = np.flatnonzero(values <= 0.0)
            if len(bad):
                raise ValueError(f"{labels[bad[0]]}: {column} {float(values[bad[0]])!r} must be positive")
    nxt = np.roll(np.arange(len(x)), -1) if closed else np.arange(1, len(x))
    this = np.arange(len(nxt))
    repeated = np.flatnonzero(np.hypot(x[nxt] - x[this], y[nxt] - y[this]) == 0.0)
    if len(repeated):
        i = repeated[0]
        raise ValueError(f"{labels[nxt[i]]}: the same point as {labels[i]}"
                         + (" (a closed track does not repeat its first point)" if closed else ""))
    _check_order(x, y, closed, labels)


def _check_order(x, y, closed, labels) -> None:
    """Refuse points out of order: a turn of more than MAX_POINT_TURN between one
    chord and the next (rows swapped or a block reversed run back on themselves), or
    a crossing of two chords less than MIN_CROSSING_SEPARATION apart along the track
    (a loop that small is a tangle, not a circuit). Crossings further apart are a
    bridge or tunnel (a figure of eight): the track is read, and the Road's arc length
    keeps each pass apart."""
    px, py = (np.append(x, x[0]), np.append(y, y[0])) if closed else (x, y)
    dx, dy = np.diff(px), np.diff(py)
    chord = np.hypot(dx, dy)
    turn_cos = (dx[:-1] * dx[1:] + dy[:-1] * dy[1:]) / (chord[:-1] * chord[1:])
    if closed:
        turn_cos = np.append(turn_cos, (dx[-1] * dx[0] + dy[-1] * dy[0]) / (chord[-1] * chord[0]))
    back = np.flatnonzero(turn_cos < math.cos(MAX_POINT_TURN))
    if len(back):
        k = back[0] + 1
        angle = math.degrees(math.acos(max(-1.0, float(turn_cos[back[0]]))))
        raise ValueError(f"{labels[k % len(labels)]}: the track turns by {angle:.0f} degrees at this point "
                         f"(more than {math.degrees(MAX_POINT_TURN):.0f}): are the points out of order?")
    along = np.concatenate(([0.0], np.cumsum(chord)))
    for i, j in _crossings(x, y, closed):
        apart = along[j] - along[i + 1]
        if closed:
            apart = min(apart, along[-1] - along[j + 1] + along[i])
        if apart < MIN_CROSSING_SEPARATION:
            raise ValueError(f"the centreline crosses itself {apart:.1f} m along the track from the crossing "
                             f"(less than {MIN_CROSSING_SEPARATION:g} m): the segment from {labels[i]} to the "
                             f"next point crosses the segment from {labels[j]}; are the points out of order?")


def _crossings(x, y, closed):
    """(i, j), i < j, of every pair of non-adjacent segments that cross (segment k runs
    from point k to the next)."""
    ax, ay = x, y
    bx, by = (np.roll(x, -1), np.roll(y, -1)) if closed else (x[1:], y[1:])
    ax, ay = ax[:len(bx)], ay[:len(bx)]
    n = len(bx)
    j = np.arange(n)

    def orient(px, py, qx, qy, rx, ry):
        return np.sign((qx - px) * (ry - py) - (qy - py) * (rx - px))

    for start in range(0, n, 256):
        i = np.arange(start, min(start + 256, n))[:, None]
        far = (j[None, :] > i + 1) & ~(closed & (i == 0) & (j[None, :] == n - 1))
        o1 = orient(ax[i], ay[i], bx[i], by[i], ax[None, :], ay[None, :])
        o2 = orient(ax[i], ay[i], bx[i], by[i], bx[None, :], by[None, :])
        o3 = orient(ax[None, :], ay[None, :], bx[None, :], by[None, :], ax[i], ay[i])
        o4 = orient(ax[None, :], ay[None, :], bx[None, :], by[None, :], bx[i], by[i])
        hit = far & (o1 * o2 < 0) & (o3 * o4 < 0)
        for row, col in np.argwhere(hit):
            yield int(i[row, 0]), int(col)


def _spline_knots(spline, t_end, closed):
    """Curvature knots (s, kappa) of the spline's L2 projection onto piecewise-linear
    curvature (see road.knots_from_segments) on segments at most KNOT_SPACING long
    that do not straddle the spline's own knots; the segments' ends in the spline
    parameter; and the start point and heading."""
    interpolate = _scipy_interpolate()
    breaks = np.unique(np.clip(spline[0], 0.0, t_end))
    pieces = [np.linspace(a, b, int(math.ceil((b - a) / KNOT_SPACING)) + 1)[:-1]
              for a, b in zip(breaks[:-1], breaks[1:])]
    grid = np.append(np.concatenate(pieces), t_end)
    half = 0.5 * np.diff(grid)

    def speed_and_turn_rate(t):
        dx, dy = interpolate.splev(t.ravel(), spline, der=1)
        ddx, ddy = interpolate.splev(t.ravel(), spline, der=2)
        speed2 = dx * dx + dy * dy
        return np.sqrt(speed2).reshape(t.shape), ((dx * ddy - dy * ddx) / speed2).reshape(t.shape)

    nodes = (grid[:-1] + half)[:, None] + half[:, None] * _GAUSS_NODES[None, :]
    speed, turn_rate = speed_and_turn_rate(nodes)
    inner_half = 0.5 * (nodes - grid[:-1, None])
    inner = grid[:-1, None, None] + inner_half[..., None] * (1.0 + _GAUSS_NODES)
    arc_to_node = inner_half * np.sum(_GAUSS_WEIGHTS * speed_and_turn_rate(inner)[0], axis=-1)
    length = half * np.sum(_GAUSS_WEIGHTS * speed, axis=1)
    turn_estimate = half * np.sum(_GAUSS_WEIGHTS * turn_rate, axis=1)
    dx, dy = interpolate.splev(grid, spline, der=1)
    heading = np.arctan2(dy, dx)
    # The heading change from the tangents (exact), on the branch of the quadrature.
    turn = turn_estimate + (np.diff(heading) - turn_estimate + math.pi) % (2.0 * math.pi) - math.pi
    moment = half * np.sum(_GAUSS_WEIGHTS * turn_rate * arc_to_node, axis=1)
    knot_s, knot_k = knots_from_segments(length, turn, moment)
    if closed:
        knot_k[-1] = knot_k[0]  # continuous across the start line (the closure absorbs it)
    x0, y0 = interpolate.splev(0.0, spline)
    return knot_s, knot_k, grid, (float(x0), float(y0), float(heading[0]))


def _end_pose(knot_s, knot_k, start):
    """(heading turned [rad], x, y [m]) at the last knot, integrating the
    piecewise-linear curvature exactly in heading and by Simpson's rule in position."""
    h = np.diff(knot_s)
    heading = start[2] + np.concatenate(([0.0], np.cumsum(0.5 * h * (knot_k[1:] + knot_k[:-1]))))
    mid = heading[:-1] + 0.5 * h * (0.75 * knot_k[:-1] + 0.25 * knot_k[1:])
    x = start[0] + np.sum(h / 6.0 * (np.cos(heading[:-1]) + 4.0 * np.cos(mid) + np.cos(heading[1:])))
    y = start[1] + np.sum(h / 6.0 * (np.sin(heading[:-1]) + 4.0 * np.sin(mid) + np.sin(heading[1:])))
    return heading[-1] - start[2], x, y


def _close(knot_s, knot_k, start):
    """Curvature corrected by c0 + c1 cos(2 pi s / L) + c2 sin(2 pi s / L) so that the
    road ends at its start, a whole number of turns round."""
    length = knot_s[-1]
    basis = np.stack([np.ones_like(knot_s), np.cos(2 * math.pi * knot_s / length),
                      np.sin(2 * math.pi * knot_s / length)])
    # A whole number of turns: +-1 for a loop, 0 for a figure of eight.
    turns = round(_end_pose(knot_s, knot_k, start)[0] / (2.0 * math.pi))

    def miss(c):
        turned, x, y = _end_pose(knot_s, knot_k + c @ basis, start)
        return np.array([turned - 2.0 * math.pi * turns, (x - start[0]) / length, (y - start[1]) / length])

    c = np.zeros(3)
    for _ in range(CLOSURE_ITERATIONS):
        error = miss(c)
        if np.max(np.abs(error)) < 1e-13:
            break
        step = 1e-7
        jacobian = np.column_stack([(miss(c + step * e) - error) / step for e in np.eye(3)])
        c = c - np.linalg.solve(jacobian, error)
    return knot_k + c @ basis


def _fit(x, y, width_right, width_left, *, closed, tolerance, name, labels, sample_spacing) -> Road:
    if not (tolerance > 0 and math.isfinite(tolerance)):
        raise ValueError(f"tolerance must be a positive finite number [m], got {tolerance!r}")
    _check_points(x, y, width_right, width_left, closed, labels)
    interpolate = _scipy_interpolate()
    px, py = (np.append(x, x[0]), np.append(y, y[0])) if closed else (x, y)
    t = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))))
    worst = None
    for fraction in SMOOTHING_STEPS:
        smoothing = len(x) * (fraction * tolerance) ** 2
        spline, _ = interpolate.splprep([px, py], u=t, k=SPLINE_DEGREE, s=smoothing,
                                        per=1 if closed else 0, quiet=2)
        knot_s, knot_k, grid, start = _spline_knots(spline, t[-1], closed)
        if closed:
            knot_k = _close(knot_s, knot_k, start)
        road = Road(knot_s, knot_k, start_x=start[0], start_y=start[1], start_heading=start[2],
                    name=name, sample_spacing=sample_spacing, closed=closed)
        point_s = np.interp(t[:len(x)], grid, knot_s[::2].tolist() + [knot_s[-1]])
        foot_s, lateral = np.array([road.to_frenet(xi, yi, 0.0, near_s=si)[:2]
                                    for xi, yi, si in zip(x, y, point_s)]).T
        worst = int(np.argmax(np.abs(lateral)))
        if abs(lateral[worst]) <= tolerance:
            break
    else:
        raise ValueError(f"{labels[worst]}: {abs(lateral[worst]):.3f} m from the fitted centreline even "
                         f"without smoothing (tolerance {tolerance} m): the points are too sparse "
                         f"for their bends")
    left = width_left + lateral
    right = width_right - lateral
    outside = np.flatnonzero(np.minimum(left, right) <= 0.0)
    if len(outside):
        raise ValueError(f"{labels[outside[0]]}: the fitted centreline lies outside the track "
                         f"(widths {width_left[outside[0]]!r} left, {width_right[outside[0]]!r} right, "
                         f"{lateral[outside[0]]!r} m off)")
    # Widths at the feet of the points (the first point starts the road at s = 0).
    boundary_s = np.maximum.accumulate(np.clip(foot_s, 0.0, road.length))
    boundary_s[0] = 0.0
    if closed:
        boundary_s, left, right = (np.append(boundary_s, road.length), np.append(left, left[0]),
                                   np.append(right, right[0]))
    return Road(road.knot_s, road.knot_curvature, lane_width=2.0 * float(min(left.min(), right.min())),
                start_x=road.start_x, start_y=road.start_y, start_heading=road.start_heading,
                name=name, sample_spacing=sample_spacing, boundary_s=boundary_s,
                boundary_left=left, boundary_right=right, closed=closed)


def fit_errors(road: Road, x, y) -> np.ndarray:
    """Lateral distance [m] of each point (x, y) from the road's centreline, each
    projected near the arc length of its nearest sample (for checks and tables)."""
    out = np.empty(len(x))
    for i, (xi, yi) in enumerate(zip(x, y)):
        out[i] = road.to_frenet(float(xi), float(yi), 0.0)[1]
    return out


register_road_format(RoadFormat("track_csv", (".csv",), read_track_csv, "a racetrack-database track"))
register_road_format(RoadFormat("track_points", (), fit_track, "survey points of a circuit"))
