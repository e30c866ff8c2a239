"""The roads as the compiled core reads them: the stacked road tables
(:class:`RoadStack`, its lane table ``LANE`` and per-road constants ``RD``), the
per-vehicle lookups of the centreline and lane at an arc length, and the block
kernels that advance a block's road coordinates and fill its curvature preview.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import literally, types
from numba.extending import overload

from ..common.kernels import OVERLOAD_OPTIONS, kernel
from ..roads.road import Road, frenet_rates
from .block import BLOCK_SIZE, LOOKUP_INTERVALS, PREVIEW_INTERVALS, ROW, copy_drive_rows, padded_slot_count
from ..common.layout import index_of

#: Rows of a RoadStack's lane table: knot s [m], distance to the left edge [m, + left],
#: to the right edge [m, + right], and the target speed squared [m^2/s^2], all piecewise
#: linear in s (a repeated knot is a step).
LANE_NAMES = ("s", "left", "right", "speed_sq")
LANE = index_of(LANE_NAMES, "LaneRow")
#: Per-road constants of a RoadStack, ``table[road, RD.<name>]``: the lap length [m]
#: (0 on an open road), the centreline's heading gain over a lap [rad], the lane
#: table's knot count, the spacing [m] and count of the sampled centreline, and the
#: span [m] of arc length a random start is drawn from (0: the start at s = 0).
ROAD_TABLE_NAMES = ("lap_length", "lap_heading", "n_lane_knots", "sample_spacing", "n_samples",
                    "start_span")
RD = index_of(ROAD_TABLE_NAMES, "RoadTableIndex")


class RoadStack(NamedTuple):
    """The roads the kernels drive, stacked: ``road_index`` (n_vehicles,) int64, each
    vehicle's road this episode; per road, ``profiles`` (n_roads, 3, max knots, each a
    Road.profile in its first ``n_knots[road]`` columns), ``lanes`` (n_roads, 4, max
    lane knots; rows ``LANE``, the first ``table[road, RD.n_lane_knots]`` columns),
    ``table`` (n_roads, len(ROAD_TABLE_NAMES)) and ``samples`` (n_roads, 2, max samples:
    the sampled centreline x, y [m] every ``RD.sample_spacing``, for starts along it).
    Generated roads use ``profiles``, ``n_knots`` and ``road_index`` only (the task's
    ``lane_table`` flag is 0) and hold placeholders in the others."""

    road_index: np.ndarray
    profiles: np.ndarray
    n_knots: np.ndarray
    lanes: np.ndarray
    table: np.ndarray
    samples: np.ndarray


def lane_knots(road: "Road", speed_s=None, speed_sq=None) -> np.ndarray:
    """float64 (4, n) lane table of ``road`` (rows ``LANE``): its boundaries, and the
    target speed squared given as knots (``speed_s`` [m], ``speed_sq`` [m^2/s^2]; zero
    without), on the union of both knot sets. The boundaries keep their own knots (and
    steps); at the speed knots they are interpolated, as is v^2 at theirs."""
    b = road.boundaries
    b_s = b[0]
    if b_s[-1] < road.length:  # held beyond the last knot: make the hold a knot
        b = np.concatenate([b, b[:, -1:]], axis=1)
        b[0, -1] = road.length
        b_s = b[0]
    if len(b_s) < 2:
        b = np.concatenate([b, b], axis=1)
        b[0, -1] = max(road.length, b[0, 0])
        b_s = b[0]
    if speed_s is None:
        return np.stack([b[0], b[1], b[2], np.zeros(len(b_s))])
    speed_s = np.asarray(speed_s, dtype=np.float64)
    speed_sq = np.asarray(speed_sq, dtype=np.float64)
    extra = speed_s[~np.isin(speed_s, b_s)]
    s = np.concatenate([b_s, extra])
    left = np.concatenate([b[1], np.interp(extra, b_s, b[1])])
    right = np.concatenate([b[2], np.interp(extra, b_s, b[2])])
    order = np.argsort(s, kind="stable")
    s = s[order]
    return np.stack([s, left[order], right[order], np.interp(s, speed_s, speed_sq)])

# ---------------------------------------------------------------------------
# Compiled kernels.
# ---------------------------------------------------------------------------

@kernel(inline="always")
def _knot_interval(profiles, road, last, s, cursor):
    # The knot interval [s_c, s_c+1) holding s (clamped to the first and last), found
    # by walking from ``cursor``: sequential queries cost O(1).
    c = min(max(cursor, 0), last - 1)
    while c < last - 1 and s >= profiles[road, 0, c + 1]:
        c += 1
    while c > 0 and s < profiles[road, 0, c]:
        c -= 1
    return c


@kernel()
def knot_interval_at(stack, road, n_knots, s):
    """The knot interval (cursor) that a walk from any cursor finds for s [m] on road
    ``road`` of a stack of knot tables (profiles or lane tables, knot s in row 0),
    by bisection: the last interval whose start is <= s (0 below the first knot).
    For a lookup far from the last one (a start along the road)."""
    hi = n_knots - 2  # the last interval
    if hi <= 0 or s < stack[road, 0, 1]:
        return 0
    lo = 1
    while lo < hi:  # knot lo <= s, and the answer lies in [lo, hi]
        mid = (lo + hi + 1) // 2
        if stack[road, 0, mid] <= s:
            lo = mid
        else:
            hi = mid - 1
    return lo


@kernel(inline="always")
def centreline_in(profiles, road, n_knots, s, cursor):
    """(kappa [1/m], heading [rad], knot cursor) of the centreline of road ``road`` of
    a stack of profiles (n_roads, 3, max_knots; each a Road.profile in its first
    ``n_knots`` columns) at arc length s [m]. ``cursor`` is the knot interval last
    used: the search walks from it, so sequential queries cost O(1). Beyond the ends
    the curvature is held and the heading extrapolated with it. The stack is read in
    place, so a batched env looks up thousands of roads without making views."""
    last = n_knots - 1
    c = _knot_interval(profiles, road, last, s, cursor)
    knot_s = profiles[road, 0, c]
    k0 = profiles[road, 1, c]
    if s >= profiles[road, 0, last]:
        k_last = profiles[road, 1, last]
        return k_last, profiles[road, 2, last] + k_last * (s - profiles[road, 0, last]), c
    span = profiles[road, 0, c + 1] - knot_s
    u = s - knot_s
    if s <= profiles[road, 0, 0] or span <= 0.0:
        return k0, profiles[road, 2, c] + k0 * u, c
    slope = (profiles[road, 1, c + 1] - k0) / span
    return k0 + slope * u, profiles[road, 2, c] + (k0 + 0.5 * slope * u) * u, c


@kernel(inline="always")
def curvature_in(profiles, road, n_knots, s, cursor):
    """(kappa [1/m], knot cursor): the curvature of :func:`centreline_in` alone, for
    the observation's preview."""
    last = n_knots - 1
    c = _knot_interval(profiles, road, last, s, cursor)
    if s >= profiles[road, 0, last]:
        return profiles[road, 1, last], c
    k0 = profiles[road, 1, c]
    span = profiles[road, 0, c + 1] - profiles[road, 0, c]
    if s <= profiles[road, 0, 0] or span <= 0.0:
        return k0, c
    return k0 + (profiles[road, 1, c + 1] - k0) / span * (s - profiles[road, 0, c]), c


@kernel(inline="always")
def curvatures_ahead_in(profiles, road, n_knots, s, cursor, kappa_at_s, distances, first, count, scale, out, row,
                        column):
    """:func:`curvature_in` at s + distances[first + k] [m] for k < count, divided by
    ``scale`` [1/m] and clipped to [-1, 1], into ``out[row, column + k]`` (the
    observation's preview). ``cursor`` is the knot interval holding s, whose curvature
    is ``kappa_at_s`` (a distance of 0 takes it). The interval's knots are kept while
    the points stay inside it, and the road's first and last knots are read only
    through it (they are its own knots when a point lies before or beyond the road), so
    a point costs a few comparisons and one product; a point outside it walks on from
    it, as curvature_in does, and the curvature is curvature_in's."""
    last = n_knots - 1
    c = -1  # no interval kept yet
    s_c = 0.0
    s_next = 0.0
    k_c = 0.0
    k_next = 0.0
    slope = 0.0
    flat = True
    for k in range(count):
        distance = distances[first + k]
        x = s + distance
        if distance == 0.0:
            kappa = kappa_at_s
        else:
            if not (c >= 0 and s_c <= x and (x < s_next or c == last - 1)):
                c = _knot_interval(profiles, road, last, x, cursor if c < 0 else c)
                s_c = profiles[road, 0, c]
                s_next = profiles[road, 0, c + 1]
                k_c = profiles[road, 1, c]
                k_next = profiles[road, 1, c + 1]
                span = s_next - s_c
                flat = span <= 0.0
                if not flat:
                    slope = (k_next - k_c) / span
            if x >= s_next:  # beyond the last knot (c is the last interval): held
                kappa = k_next
            elif flat or (x <= s_c and (c == 0 or x <= profiles[road, 0, 0])):
                # before (or on) the first knot: held (c > 0 only past repeated first knots)
                kappa = k_c
            else:
                kappa = k_c + slope * (x - s_c)
        out[row, column + k] = min(max(kappa / scale, -1.0), 1.0)


@kernel()
def lap_position(s, lap_length):
    """(s wrapped into [0, lap_length) [m], whole laps wrapped off) on a closed road of
    ``lap_length`` [m]; (s, 0) on an open one (lap_length 0)."""
    if lap_length > 0.0:
        turns = np.floor(s / lap_length)
        return s - turns * lap_length, turns
    return s, 0.0


@kernel()
def centreline_on(profiles, road, n_knots, s, cursor, lap_length, lap_heading):
    """:func:`centreline_in` on a road that may be closed (``lap_length`` [m] > 0, the
    heading gaining ``lap_heading`` [rad] a lap): s wraps at the lap, and the heading
    goes on continuously across the start line (the lookups within a step, and the
    preview, look beyond it before the vehicle's s wraps)."""
    s_lap, turns = lap_position(s, lap_length)
    if turns != 0.0:
        cursor = 0  # wrapped: the interval is near the start, not near the cursor
    kappa, heading, c = centreline_in(profiles, road, n_knots, s_lap, cursor)
    return kappa, heading + turns * lap_heading, c


@kernel()
def curvature_on(profiles, road, n_knots, s, cursor, lap_length):
    """:func:`curvature_in` with s wrapped at the lap of a closed road (centreline_on)."""
    s_lap, turns = lap_position(s, lap_length)
    if turns != 0.0:
        cursor = 0
    return curvature_in(profiles, road, n_knots, s_lap, cursor)


@kernel()
def lane_in(lanes, road, n_lane_knots, s, cursor, lap_length):
    """(left edge [m], right edge [m], target speed squared [m^2/s^2], cursor) of lane
    table ``lanes[road]`` (rows LANE) at s [m], wrapped at ``lap_length`` (0: open),
    held beyond the ends; the cursor as centreline_in's."""
    s, turns = lap_position(s, lap_length)
    if turns != 0.0:
        cursor = 0
    last = n_lane_knots - 1
    c = _knot_interval(lanes, road, last, s, cursor)
    if s >= lanes[road, 0, last]:
        return lanes[road, 1, last], lanes[road, 2, last], lanes[road, 3, last], c
    span = lanes[road, 0, c + 1] - lanes[road, 0, c]
    if s <= lanes[road, 0, 0] or span <= 0.0:
        return lanes[road, 1, c], lanes[road, 2, c], lanes[road, 3, c], c
    w = (s - lanes[road, 0, c]) / span
    return (lanes[road, 1, c] + w * (lanes[road, 1, c + 1] - lanes[road, 1, c]),
            lanes[road, 2, c] + w * (lanes[road, 2, c + 1] - lanes[road, 2, c]),
            lanes[road, 3, c] + w * (lanes[road, 3, c + 1] - lanes[road, 3, c]), c)


# --- road coordinates over a block -------------------------------------------
# The RK4 step of (s, e) for slots 0..m-1 of a block buffer (core.block),
# driven by the vehicle rows that advance_vehicle_block keeps.

# The lookup window's rows of slot j: knot t's arc length and curvature, and the
# heading at the start of interval t.
_WINDOW_S = ROW.lookup_knot_s_0
_WINDOW_CURVATURE = ROW.lookup_knot_curvature_0
_WINDOW_HEADING = ROW.lookup_knot_heading_0
# lookup_centreline_block selects between the window's intervals in one expression, as
# preview_curvatures_block does (no loop inside the loop over the slots).
if LOOKUP_INTERVALS != 2:
    raise ImportError("road_kernels.lookup_centreline_block is written out for 2 lookup intervals")


@kernel(inner=True, error_model="numpy", _nrt=False)
def load_centreline_window(buf, m, rows, roads, cursors):
    """The lookup window of slots 0..m-1 of a block buffer on generated roads (the
    profiles of the RoadStack ``roads``): the knots of LOOKUP_INTERVALS intervals from
    the interval cursors[j] on, among which lookup_centreline_block's vectorised form
    selects. Loaded once for the lookups of a step (from the cursors at its start) or
    of a reset: each vehicle's road is its own, so these are the loads that miss the
    cache."""
    road_index = roads.road_index
    profiles = roads.profiles
    n_knots = roads.n_knots
    for j in range(m):
        # Unsigned indices: numba then adds no wraparound test for negative ones.
        r = np.uint64(road_index[rows[j]])
        c = cursors[j]
        last = n_knots[r] - 1
        buf[ROW.lookup_window_start + j] = c
        for t in range(LOOKUP_INTERVALS + 1):
            knot = np.uint64(min(c + t, last))
            buf[_WINDOW_S + t * BLOCK_SIZE + j] = profiles[r, 0, knot]
            buf[_WINDOW_CURVATURE + t * BLOCK_SIZE + j] = profiles[r, 1, knot]
            if t < LOOKUP_INTERVALS:
                buf[_WINDOW_HEADING + t * BLOCK_SIZE + j] = profiles[r, 2, knot]


@kernel(inline="always")
def at_or_past_road_end(buf, j, profiles, road, n_knots, windowed):
    """Whether slot j's s [m] lies on or past the last knot of its road ``road`` of a
    stack of profiles. With ``windowed`` (a generated road, whose lookup window the
    step has loaded: load_centreline_window), the window's last knot, at or before the
    road's, is compared first, and the road's own is read only for an s past it: each
    vehicle's road is its own, so that read misses the cache."""
    s = buf[ROW.s + j]
    if windowed and s < buf[_WINDOW_S + LOOKUP_INTERVALS * BLOCK_SIZE + j]:
        return False
    return s >= profiles[road, 0, n_knots - 1]


def literal_road_kind(on_lane_table) -> bool:
    """The value of a kernel's ``on_lane_table`` argument, a literal bool (numba's
    BooleanLiteral) that says which roads the kernel drives: True for roads with lane
    tables (a task's ``lane_table``: real roads and road sets), False for generated and
    named road profiles. A kernel compiles the lookups of its own kind of road only;
    TypeError for a bool that is not a compile-time constant."""
    if not isinstance(on_lane_table, types.BooleanLiteral):
        raise TypeError(f"the road kernels take a literal on_lane_table, got {on_lane_table}")
    return on_lane_table.literal_value


@kernel(inner=True, error_model="numpy", _nrt=False)
def lookup_centreline_on_lane_tables(buf, m, rows, roads, cursors, s_row):
    """The curvature and heading rows of slots 0..m-1 at the arc lengths in row
    ``s_row``, each on its road ``roads.road_index[rows[j]]`` of the RoadStack
    ``roads`` of roads with lane tables, across the start line of a closed road
    (centreline_on, a search: a scalar loop), and each knot interval into
    ``cursors[j]``."""
    road_index = roads.road_index
    profiles = roads.profiles
    n_knots = roads.n_knots
    table = roads.table
    for j in range(m):
        r = road_index[rows[j]]
        kappa, heading, cursors[j] = centreline_on(profiles, r, n_knots[r], buf[s_row + j], cursors[j],
                                                   table[r, RD.lap_length], table[r, RD.lap_heading])
        buf[ROW.curvature + j] = kappa
        buf[ROW.road_heading + j] = heading


@kernel(inner=True, error_model="numpy", _nrt=False)
def lookup_centreline_block(buf, m, rows, roads, cursors, s_row):
    """Curvature and heading rows of slots 0..m-1 at the arc lengths in row
    ``s_row``, each on its generated or named road ``roads.road_index[rows[j]]`` of
    the RoadStack ``roads`` (centreline_in, and its knot interval into
    ``cursors[j]``); roads with lane tables take lookup_centreline_on_lane_tables
    (:func:`centreline_lookup` chooses).

    The lookup window (load_centreline_window) must hold the slots' roads: the step
    loads it in advance_road_block and the reset in reset_block, and observe_block's
    lookup and the reward's road-end test (at_or_past_road_end) read it after them. A
    point x inside the window, s_0 < x < s_2 of its knots s_0, s_1, s_2 (or x < s_2
    when it starts at the road's first interval), is looked up by a select between its
    two intervals, so the loop over the slots vectorises; the others (beyond the
    window, on or past the road's last knot, NaN) by centreline_in's walk from
    ``cursors[j]``. Both give the bits and interval of that walk: from any cursor it
    ends at the last interval whose start is at or below a (non-NaN) point, or the
    first, and the curvature and heading are the same expressions. Inside the window
    the interval has a positive span, and a point lies on or before the road's first
    knot only in the first interval of a window at the road's start."""
    road_index = roads.road_index
    profiles = roads.profiles
    n_knots = roads.n_knots
    # The points into a row of their own: the loop below then reads and writes rows at
    # constant offsets only, which LLVM sees do not overlap. That loop runs on whole
    # vectors of slots (block.padded_slot_count): the slots past m compute on what
    # their rows hold, and are not counted nor looked up again.
    padded = padded_slot_count(m)
    for j in range(padded):
        buf[ROW.lookup_point + j] = buf[s_row + j]
    for j in range(padded):
        # Every value is loaded before the choices, which are then selects (a load
        # inside a branch keeps LLVM from vectorising the loop).
        x = buf[ROW.lookup_point + j]
        start = buf[ROW.lookup_window_start + j]
        s_0 = buf[_WINDOW_S + j]
        s_1 = buf[_WINDOW_S + BLOCK_SIZE + j]
        s_2 = buf[_WINDOW_S + 2 * BLOCK_SIZE + j]
        k_0 = buf[_WINDOW_CURVATURE + j]
        k_1 = buf[_WINDOW_CURVATURE + BLOCK_SIZE + j]
        k_2 = buf[_WINDOW_CURVATURE + 2 * BLOCK_SIZE + j]
        h_0 = buf[_WINDOW_HEADING + j]
        h_1 = buf[_WINDOW_HEADING + BLOCK_SIZE + j]
        second = x >= s_1
        knot_s = s_1 if second else s_0
        k0 = k_1 if second else k_0
        span = (s_2 if second else s_1) - knot_s
        u = x - knot_s
        slope = ((k_2 if second else k_1) - k0) / span
        h0 = h_1 if second else h_0
        kappa = k0 + slope * u
        heading = h0 + (k0 + 0.5 * slope * u) * u
        # Held on and before the road's first knot (centreline_in's form).
        held = start == 0.0 and x <= s_0
        buf[ROW.curvature + j] = k0 if held else kappa
        buf[ROW.road_heading + j] = h0 + k0 * u if held else heading
        buf[ROW.lookup_cursor + j] = start + 1.0 if second else start
        within = (x > s_0 or start == 0.0) and x < s_2
        buf[ROW.lookup_within + j] = 1.0 if within else 0.0
    n_within = 0
    for j in range(m):
        # The others keep their cursor for the walk: from a NaN point it does not move.
        within = buf[ROW.lookup_within + j] != 0.0
        found = int(buf[ROW.lookup_cursor + j])
        cursors[j] = found if within else cursors[j]
        n_within += 1 if within else 0
    if n_within < m:
        for j in range(m):
            if buf[ROW.lookup_within + j] == 0.0:
                r = road_index[rows[j]]
                kappa, heading, cursors[j] = centreline_in(profiles, r, n_knots[r], buf[s_row + j], cursors[j])
                buf[ROW.curvature + j] = kappa
                buf[ROW.road_heading + j] = heading


def centreline_lookup(on_lane_table, buf, m, rows, roads, cursors, s_row):
    """The centreline's lookup of slots 0..m-1 at row ``s_row`` on the kernel's kind of
    road (``on_lane_table``, a literal bool: :func:`literal_road_kind`):
    lookup_centreline_on_lane_tables or lookup_centreline_block, the other not
    compiled. Compiled code only."""
    raise TypeError("centreline_lookup is for compiled code")


def centreline_window_load(on_lane_table, buf, m, rows, roads, cursors):
    """load_centreline_window on generated and named roads (``on_lane_table`` a literal
    False), nothing on roads with lane tables, whose lookups read no window. Compiled
    code only."""
    raise TypeError("centreline_window_load is for compiled code")


@overload(centreline_lookup, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _centreline_lookup_of_roads(on_lane_table, buf, m, rows, roads, cursors, s_row):
    if literal_road_kind(on_lane_table):
        def on_lane_tables(on_lane_table, buf, m, rows, roads, cursors, s_row):
            lookup_centreline_on_lane_tables(buf, m, rows, roads, cursors, s_row)
        return on_lane_tables

    def on_profiles(on_lane_table, buf, m, rows, roads, cursors, s_row):
        lookup_centreline_block(buf, m, rows, roads, cursors, s_row)
    return on_profiles


@overload(centreline_window_load, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _centreline_window_load_of_roads(on_lane_table, buf, m, rows, roads, cursors):
    if literal_road_kind(on_lane_table):
        return lambda on_lane_table, buf, m, rows, roads, cursors: None

    def on_profiles(on_lane_table, buf, m, rows, roads, cursors):
        load_centreline_window(buf, m, rows, roads, cursors)
    return on_profiles


# Compiled on its own and called for each stage, with the stage's vehicle rows copied
# into rows of its own (block.copy_drive_rows): inlined four times, its sine and cosine made
# advance_road_block the second-largest compile of the first single env
# (docs/performance.md, Why the code is as it is), and with the rows as arguments LLVM
# could not see that they do not overlap.
@kernel(inner=True, error_model="numpy", _nrt=False)
def _road_stage_block(buf, m, weight, next_step):
    """One RK4 stage of (s, e) for slots 0..m-1: the rates at the stage point, driven
    by the stage rows, added to the sums with ``weight`` (the first stage, weight 0,
    sets them), and the next stage point ``next_step`` [s] on."""
    for j in range(m):
        ds, de = frenet_rates(buf[ROW.stage_vx + j], buf[ROW.stage_vy + j], buf[ROW.e_stage + j],
                              buf[ROW.stage_yaw + j] - buf[ROW.road_heading + j], buf[ROW.curvature + j])
        if weight == 0.0:
            buf[ROW.s_sum + j] = ds
            buf[ROW.e_sum + j] = de
        else:
            buf[ROW.s_sum + j] = buf[ROW.s_sum + j] + weight * ds
            buf[ROW.e_sum + j] = buf[ROW.e_sum + j] + weight * de
        buf[ROW.s_stage + j] = buf[ROW.s + j] + next_step * ds
        buf[ROW.e_stage + j] = buf[ROW.lateral_error + j] + next_step * de


@kernel(inner=True, error_model="numpy", _nrt=False)
def advance_road_block(buf, m, rows, roads, cursors, dt, on_lane_table):
    """One RK4 step of dt for the road coordinates (s, e) of slots 0..m-1, driven by
    the vehicle rows at the start, middle and end of the period (after
    advance_vehicle_block, whose substeps must therefore be even).

    The vehicle's motion does not depend on the road, and the road coordinates change
    on the time scale of the vehicle's path, not of its tire dynamics, so one classic
    RK4 step per control period follows them as closely as the vehicle's own
    substeps (tests/test_env.py checks it against a projection onto the centreline).
    ``roads`` is a RoadStack of the kernel's kind of road (``on_lane_table``, a literal
    bool: :func:`literal_road_kind`); on roads with lane tables the lookups cross the
    start line of a closed road (the caller wraps s after the step). The
    curvature and road-heading rows must hold the centreline at s, and ``cursors``
    its knot interval (the lane-keeping kernels keep the last observation's lookup at
    s in the record): the first stage starts from them, without a lookup of its own."""
    literally(on_lane_table)
    half = 0.5 * dt
    centreline_window_load(on_lane_table, buf, m, rows, roads, cursors)
    # The stages on whole vectors of slots (block.padded_slot_count), whose rows past m
    # hold copies of a vehicle or what an earlier block left.
    padded = padded_slot_count(m)
    for j in range(padded):
        buf[ROW.s_stage + j] = buf[ROW.s + j]
        buf[ROW.e_stage + j] = buf[ROW.lateral_error + j]
    copy_drive_rows(buf, padded, ROW.vx_start, ROW.vy_start, ROW.yaw_start, ROW.stage_vx, ROW.stage_vy, ROW.stage_yaw)
    _road_stage_block(buf, padded, 0.0, half)
    centreline_lookup(on_lane_table, buf, m, rows, roads, cursors, ROW.s_stage)
    copy_drive_rows(buf, padded, ROW.vx_mid, ROW.vy_mid, ROW.yaw_mid, ROW.stage_vx, ROW.stage_vy, ROW.stage_yaw)
    _road_stage_block(buf, padded, 2.0, half)
    centreline_lookup(on_lane_table, buf, m, rows, roads, cursors, ROW.s_stage)
    _road_stage_block(buf, padded, 2.0, dt)  # driven by the middle's rows again
    centreline_lookup(on_lane_table, buf, m, rows, roads, cursors, ROW.s_stage)
    copy_drive_rows(buf, padded, ROW.vx, ROW.vy, ROW.yaw, ROW.stage_vx, ROW.stage_vy, ROW.stage_yaw)
    _road_stage_block(buf, padded, 1.0, 0.0)
    for j in range(padded):
        # y + dt/6 (k1 + 2 k2 + 2 k3 + k4), the sums accumulated in that order
        buf[ROW.s + j] = buf[ROW.s + j] + dt / 6.0 * buf[ROW.s_sum + j]
        buf[ROW.lateral_error + j] = buf[ROW.lateral_error + j] + dt / 6.0 * buf[ROW.e_sum + j]


# The preview rows of slot j: knot t's arc length and curvature, interval t's slope.
_KNOT_S = ROW.preview_knot_s_0
_KNOT_CURVATURE = ROW.preview_knot_curvature_0
_SLOPE = ROW.preview_slope_0
# preview_curvatures_block writes out one call per interval, with no loop over them
# and no literal_unroll: a loop inside the loop over the slots (or around it,
# offsetting its rows) keeps LLVM from vectorising that loop, and literal_unroll
# lengthens the cold compile (docs/performance.md).
if PREVIEW_INTERVALS != 4:
    raise ImportError("road_kernels.preview_curvatures_block is written out for 4 preview intervals")


@kernel(inline="always")
def _interval_slopes(buf, m, t):
    # Row t of the preview slopes: interval t's (k_t+1 - k_t) / span, as
    # curvature_in divides it, or NaN for a step.
    for j in range(m):
        span = buf[_KNOT_S + (t + 1) * BLOCK_SIZE + j] - buf[_KNOT_S + t * BLOCK_SIZE + j]
        slope = (buf[_KNOT_CURVATURE + (t + 1) * BLOCK_SIZE + j] - buf[_KNOT_CURVATURE + t * BLOCK_SIZE + j]) / span
        buf[_SLOPE + t * BLOCK_SIZE + j] = slope if span > 0.0 else math.nan


@kernel(inline="always")
def _interval_reached(buf, j, x, t, s_c, k_c, slope):
    # (start, curvature, slope) of preview interval t if x lies at or past its start,
    # else the ones given; loaded either way, so that the choice is a select.
    s_t = buf[_KNOT_S + t * BLOCK_SIZE + j]
    k_t = buf[_KNOT_CURVATURE + t * BLOCK_SIZE + j]
    slope_t = buf[_SLOPE + t * BLOCK_SIZE + j]
    reached = x >= s_t
    return s_t if reached else s_c, k_t if reached else k_c, slope_t if reached else slope


@kernel(inner=True, error_model="numpy", _nrt=False)
def preview_curvatures_block(buf, m, rows, roads, cursors, distances, first, count, scale, obs, column):
    """:func:`curvatures_ahead_in` for slots 0..m-1 of a block buffer, each on its road
    ``roads.road_index[rows[j]]`` of the RoadStack ``roads``, at the arc length in its
    s row, with ``cursors[j]`` the knot interval holding it and its curvature row the
    curvature there, into ``obs[rows[j], column + k]``; the distances must be >= 0.
    Compiled on its own (not inlined into each caller, for the cold compile's sake),
    with numpy's error model: a step's slope divides by zero.

    A slot whose points all lie within PREVIEW_INTERVALS knot intervals from that one
    (a generated road's do) is previewed by selects among those intervals, which the
    block's preview rows hold: the loop over the slots then vectorises, the slopes'
    divisions included. The others are previewed point by point, by
    curvatures_ahead_in. Both give curvature_in's bits: each point's interval is the
    last one starting at or below it, and its curvature the same expression."""
    road_index = roads.road_index
    profiles = roads.profiles
    n_knots = roads.n_knots
    farthest = 0.0
    for k in range(count):
        farthest = max(farthest, distances[first + k])
    n_within = 0
    for j in range(m):
        r = road_index[rows[j]]
        c = cursors[j]
        last = n_knots[r] - 1
        for t in range(PREVIEW_INTERVALS + 1):
            knot = min(c + t, last)
            buf[_KNOT_S + t * BLOCK_SIZE + j] = profiles[r, 0, knot]
            buf[_KNOT_CURVATURE + t * BLOCK_SIZE + j] = profiles[r, 1, knot]
        # The knot after the intervals, or the road's last. Knots past it are read as
        # the last (a point reaching them is beyond the end, which holds its curvature).
        end = min(c + PREVIEW_INTERVALS, last)
        buf[ROW.preview_road_start + j] = profiles[r, 0, 0]
        buf[ROW.preview_road_end + j] = profiles[r, 0, last] if end == last else math.inf
        # s + farthest bounds every s + distance (rounding is monotonic).
        within = end == last or buf[ROW.s + j] + farthest < profiles[r, 0, end]
        buf[ROW.preview_within + j] = 1.0 if within else 0.0
        n_within += 1 if within else 0
    if n_within > 0:
        padded = padded_slot_count(m)  # the slopes and selects on whole vectors of slots
        _interval_slopes(buf, padded, 0)
        _interval_slopes(buf, padded, 1)
        _interval_slopes(buf, padded, 2)
        _interval_slopes(buf, padded, 3)
        for k in range(count):
            distance = distances[first + k]
            for j in range(padded):
                x = buf[ROW.s + j] + distance
                s_c, k_c, slope = buf[_KNOT_S + j], buf[_KNOT_CURVATURE + j], buf[_SLOPE + j]
                s_c, k_c, slope = _interval_reached(buf, j, x, 1, s_c, k_c, slope)
                s_c, k_c, slope = _interval_reached(buf, j, x, 2, s_c, k_c, slope)
                s_c, k_c, slope = _interval_reached(buf, j, x, 3, s_c, k_c, slope)
                kappa = k_c + slope * (x - s_c)
                # Held on a step and before the first knot, and beyond the last; each
                # value loaded before the choice, which is then a select.
                road_start = buf[ROW.preview_road_start + j]
                kappa = k_c if math.isnan(slope) or x <= road_start else kappa
                k_last = buf[_KNOT_CURVATURE + PREVIEW_INTERVALS * BLOCK_SIZE + j]
                kappa = k_last if x >= buf[ROW.preview_road_end + j] else kappa
                kappa_at_s = buf[ROW.curvature + j]
                kappa = kappa_at_s if distance == 0.0 else kappa
                buf[ROW.preview_entry + j] = min(max(kappa / scale, -1.0), 1.0)
            entry = np.uint64(column + k)  # unsigned indices: no wraparound tests (lane_keeping.write_info)
            for j in range(m):
                obs[np.uint64(rows[j]), entry] = buf[ROW.preview_entry + j]
    if n_within < m:
        for j in range(m):
            if buf[ROW.preview_within + j] == 0.0:
                r = road_index[rows[j]]
                curvatures_ahead_in(profiles, r, n_knots[r], buf[ROW.s + j], cursors[j], buf[ROW.curvature + j],
                                    distances, first, count, scale, obs, rows[j], column)

