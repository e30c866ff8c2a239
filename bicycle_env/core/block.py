"""The block buffer: the structure-of-arrays scratch of the batched kernels.

The env kernels step vehicles a block at a time. Each block gathers up to
``BLOCK_SIZE`` vehicles (their records and their parameter rows) into one flat
float64 buffer, one row of ``BLOCK_SIZE`` entries per quantity (``buf[ROW.vx + j]``
is slot ``j``'s Vx), runs every phase of the step as a loop over the slots, and
scatters the results back. The arithmetic phases are loops of the same scalar
functions the single-vehicle code calls (``dynamics.rk4_substep``,
``road.frenet_rates``, ...), and LLVM vectorises them: four vehicles per AVX2
instruction. That needs, in each such loop:

* no call that LLVM cannot vectorise (``math.sin`` and friends: see ``trig``);
* no refcounted object (so a slot's vehicle and held inputs enter the scalar
  functions as named tuples of floats, ``vehicle_at`` and ``held_at``);
* the numpy error model (no ZeroDivisionError branch in a division);
* and a single buffer addressed at constant row offsets, so that LLVM can see
  that the rows do not overlap (separate arrays would need a runtime alias check
  per pair, beyond its limit).

Every vehicle in a block has its own parameter rows, so a batch can mix vehicles
at no cost to the loops. The single env runs the same kernels on a block of one.
"""

from __future__ import annotations

from numba import literally

from ..common.kernels import kernel
from ..vehicle.dynamics import (
    HELD_INPUT_NAMES,
    N_STATE,
    STATE_NAMES,
    HeldInputs,
    held_inputs,
    rk4_substep,
)
from ..common.layout import index_of
from .layouts import INFO_KEYS
from ..vehicle.params import N_PARAMS, PARAM_NAMES, VehicleRow

#: The knot intervals the curvature preview's vectorised form covers (the one
#: holding s and those after it; road_kernels.preview_curvatures_block, whose loops are
#: written out for this many, so it stays 4). A generated road's 80 m preview
#: crosses three knots or fewer (four take an S-bend of the shortest sections); one
#: that reaches further is taken point by point.
PREVIEW_INTERVALS = 4

#: The knot intervals the centreline lookups' vectorised form covers
#: (road_kernels.lookup_centreline_block, written out for this many): the one holding s
#: at the start of a step and the next. A step moves s by a few metres, and a generated
#: road's knots lie 20 m or more apart; a lookup beyond them is taken by the walk.
LOOKUP_INTERVALS = 2

#: The slots that one vector instruction of the vehicle phase holds at the widest (8
#: float64 with AVX-512, a multiple of AVX2's 4): the step runs that phase on a whole
#: number of them (padded_slot_count), so that LLVM's vector loop takes every slot and
#: its scalar remainder none, which cost about as much per slot as the vector loop per
#: vector.
VECTOR_SLOTS = 8

#: Vehicles per block. A block's buffer is ``N_BLOCK_ROWS * BLOCK_SIZE`` floats (about
#: 58 KB), of which each phase touches a few rows, which stay in a core's L1 cache;
#: 64-vehicle blocks also split 4096 vehicles into 64 blocks for the threads' tasks.
BLOCK_SIZE = 64

#: The rows of the block buffer. The vehicle's state rows and its parameter rows each
#: follow the order of their own layout (dynamics.S, params.P), so a record or a
#: parameter row is gathered with one loop.
BLOCK_ROWS = (
    STATE_NAMES
    # held inputs (dynamics.HeldInputs), then the wheel torques [N m]
    + HELD_INPUT_NAMES + ("torque_front", "torque_rear")
    + (
        # vehicle (vx, vy, yaw) at the start and middle of the period, for the road coordinates
        "vx_start", "vy_start", "yaw_start", "vx_mid", "vy_mid", "yaw_mid",
        # road coordinates, the RK4 stage values and sums, the vehicle (vx, vy, yaw) that
        # drives the stage, and the centreline lookup
        "s", "lateral_error", "s_stage", "e_stage", "s_sum", "e_sum", "stage_vx", "stage_vy", "stage_yaw",
        "curvature", "road_heading",
        # normalised commands
        "steer_cmd", "torque_cmd", "torque_rear_cmd", "steer_rear_cmd", "prev_steer_cmd",
        # observed and scored
        "alpha_front", "alpha_rear", "fy_front", "fy_rear", "ay", "heading_error",
        "s_before", "speed_along_road", "reward_progress", "reward_heading", "reward_speed",
        "reward_steer_rate", "reward_torque",
        # the lane at s: its left and right edges [m from the centreline] and the target
        # speed [m/s]; the lane table's cursor and the laps completed (as floats)
        "edge_left", "edge_right", "target_speed", "lane_cursor", "lap",
        # the vehicle's own mu [-] where a friction profile has put the road's in its
        # parameter row (lane_keeping._road_grip_block), for the context observation
        "vehicle_mu",
    )
    # the curvature preview (road_kernels.preview_curvatures_block): the arc length [m] and
    # curvature [1/m] of PREVIEW_INTERVALS + 1 knots from the start of the interval
    # holding s (those past the road's last knot read as the last), the intervals'
    # slopes [1/m^2] (NaN for a step), the road's end [m] if those knots reach it
    # (else inf), its first knot [m], whether every point lies within the intervals
    # (1.0) and one point's observation entry
    + tuple(f"preview_knot_s_{t}" for t in range(PREVIEW_INTERVALS + 1))
    + tuple(f"preview_knot_curvature_{t}" for t in range(PREVIEW_INTERVALS + 1))
    + tuple(f"preview_slope_{t}" for t in range(PREVIEW_INTERVALS))
    + ("preview_road_end", "preview_road_start", "preview_within", "preview_entry")
    # the centreline lookups' window (road_kernels.load_centreline_window): the knot
    # interval it starts at (as a float), the arc length [m] and curvature [1/m] of
    # LOOKUP_INTERVALS + 1 knots from there (those past the road's last knot read as
    # the last) and the heading [rad] at the start of each interval; a lookup's point
    # [m], whether it lies within the window (1.0) and the interval it found
    + ("lookup_window_start",)
    + tuple(f"lookup_knot_s_{t}" for t in range(LOOKUP_INTERVALS + 1))
    + tuple(f"lookup_knot_curvature_{t}" for t in range(LOOKUP_INTERVALS + 1))
    + tuple(f"lookup_knot_heading_{t}" for t in range(LOOKUP_INTERVALS))
    + ("lookup_point", "lookup_within", "lookup_cursor")
    # the vehicle (params.PARAM_NAMES)
    + PARAM_NAMES
    # the body longitudinal acceleration [m/s^2] that the next step's axle loads follow
    + ("ax",)
)
# Every info value is the block row of its name (lane_keeping.write_info copies them):
# the info keys that no row above holds get rows of their own here, at the end, so
# that a new info value is its name in layouts.INFO_KEYS and the phase that writes
# buf[ROW.<name> + j].
BLOCK_ROWS = BLOCK_ROWS + tuple(key for key in INFO_KEYS if key not in BLOCK_ROWS)
N_BLOCK_ROWS = len(BLOCK_ROWS)
#: Row offsets: ``buf[ROW.<name> + j]`` is slot j's value of row <name>.
ROW = index_of(BLOCK_ROWS, "BlockRow", stride=BLOCK_SIZE)
BUFFER_SIZE = N_BLOCK_ROWS * BLOCK_SIZE
#: The state rows start at ROW.vx (one per dynamics.S entry), the parameter rows at
#: ROW_PARAMS (one per params.P column).
ROW_STATE = ROW.vx
ROW_PARAMS = getattr(ROW, PARAM_NAMES[0])
#: The state, held-input and wheel-torque rows lead the buffer (BLOCK_ROWS above).
N_LEADING_VEHICLE_ROWS = BLOCK_ROWS.index("torque_rear") + 1


@kernel(inline="always")
def held_at(buf, j):
    """Slot j's ``dynamics.HeldInputs``."""
    return HeldInputs(steer=buf[ROW.steer + j], sin_steer=buf[ROW.sin_steer + j],
                      cos_steer=buf[ROW.cos_steer + j], steer_rear=buf[ROW.steer_rear + j],
                      sin_steer_rear=buf[ROW.sin_steer_rear + j],
                      cos_steer_rear=buf[ROW.cos_steer_rear + j], fx_front=buf[ROW.fx_front + j],
                      fx_rear=buf[ROW.fx_rear + j])


@kernel(inline="always")
def vehicle_at(buf, j):
    """Slot j's ``params.VehicleRow``, from its parameter rows. The constructor takes
    every field by name, so a field added to PARAM_NAMES and not here fails to compile."""
    return VehicleRow(
        mass=buf[ROW.mass + j], yaw_inertia=buf[ROW.yaw_inertia + j], a=buf[ROW.a + j],
        b=buf[ROW.b + j], c_front=buf[ROW.c_front + j], c_rear=buf[ROW.c_rear + j],
        radius_front=buf[ROW.radius_front + j], radius_rear=buf[ROW.radius_rear + j],
        mu=buf[ROW.mu + j], shape=buf[ROW.shape + j], fz_front=buf[ROW.fz_front + j],
        fz_rear=buf[ROW.fz_rear + j], slip_speed_floor=buf[ROW.slip_speed_floor + j],
        inv_mass=buf[ROW.inv_mass + j], inv_yaw_inertia=buf[ROW.inv_yaw_inertia + j],
        drag_factor=buf[ROW.drag_factor + j], rolling_force=buf[ROW.rolling_force + j],
        rolling_slope=buf[ROW.rolling_slope + j], load_transfer=buf[ROW.load_transfer + j],
        mf_b_front=buf[ROW.mf_b_front + j], mf_c_front=buf[ROW.mf_c_front + j],
        mf_e_front=buf[ROW.mf_e_front + j], mf_b_rear=buf[ROW.mf_b_rear + j],
        mf_c_rear=buf[ROW.mf_c_rear + j], mf_e_rear=buf[ROW.mf_e_rear + j])


# The loaders take the 2-D array and the row index, not the row: a row view costs an
# atomic increment and decrement of the array's reference count in the per-vehicle
# loops (measured: see docs/performance.md).

@kernel(inline="always")
def load_vehicle(buf, j, params, i):
    """Vehicle ``params[i]`` (a row of an (n, N_PARAMS) array, columns params.P) into
    slot j."""
    for k in range(N_PARAMS):
        buf[ROW_PARAMS + k * BLOCK_SIZE + j] = params[i, k]


@kernel(inline="always")
def load_vehicles(buf, m, rows, params):
    """The vehicles of slots 0..m-1: ``params[rows[j]]`` into slot j, or, when
    ``params`` has one row (a batch whose vehicles are all one passes that one), that
    row into every slot, a parameter row at a time (which vectorises; load_vehicle's
    slot at a time does not)."""
    if params.shape[0] == 1:
        for k in range(N_PARAMS):
            value = params[0, k]
            for j in range(m):
                buf[ROW_PARAMS + k * BLOCK_SIZE + j] = value
        return
    for j in range(m):
        load_vehicle(buf, j, params, rows[j])


@kernel(inline="always")
def load_state(buf, j, states, i):
    """The vehicle state in ``states[i]`` (its first N_STATE entries, dynamics.S
    order) into slot j."""
    for k in range(N_STATE):
        buf[ROW_STATE + k * BLOCK_SIZE + j] = states[i, k]


# --- the vehicle over a block ------------------------------------------------
# The equations of bicycle_env.vehicle.dynamics over slots 0..m-1 of a block buffer, each
# slot with its own vehicle. tire_model and slip_model must be compile-time
# constants for the loops to vectorise (the callers dispatch on them).

@kernel(inline="always")
def padded_slot_count(m):
    """m slots rounded up to a whole number of VECTOR_SLOTS (at most BLOCK_SIZE), for
    the phases that compute on the buffer alone; m itself below VECTOR_SLOTS (the
    single env's one slot, and the few of a small batch, are left as they were)."""
    if m < VECTOR_SLOTS:
        return m
    return min(BLOCK_SIZE, (m + VECTOR_SLOTS - 1) // VECTOR_SLOTS * VECTOR_SLOTS)


@kernel(inline="always")
def pad_vehicle_slots(buf, m, padded):
    """Slots m..padded-1 as copies of slot 0's vehicle: its state, held inputs,
    wheel torques, parameters and ax, which the vehicle phase reads. A phase run on
    ``padded`` slots computes these copies alongside and nothing reads them (every
    slot's arithmetic is its own); they are filled so that their arithmetic is on
    values of a real vehicle, never on a stale or unset buffer's (whose subnormal
    numbers would be slow)."""
    for row in range(N_LEADING_VEHICLE_ROWS):
        value = buf[row * BLOCK_SIZE]
        for j in range(m, padded):
            buf[row * BLOCK_SIZE + j] = value
    for k in range(N_PARAMS):
        value = buf[ROW_PARAMS + k * BLOCK_SIZE]
        for j in range(m, padded):
            buf[ROW_PARAMS + k * BLOCK_SIZE + j] = value
    for j in range(m, padded):
        buf[ROW.ax + j] = buf[ROW.ax]


@kernel(inline="always")
def held_inputs_block(buf, m, tire_model):
    """Fill the held-input rows of slots 0..m-1 from their steer and torque rows."""
    for j in range(m):
        held = held_inputs(buf[ROW.steer + j], buf[ROW.torque_front + j], buf[ROW.torque_rear + j],
                           buf[ROW.steer_rear + j], vehicle_at(buf, j), tire_model)
        buf[ROW.sin_steer + j] = held.sin_steer
        buf[ROW.cos_steer + j] = held.cos_steer
        buf[ROW.sin_steer_rear + j] = held.sin_steer_rear
        buf[ROW.cos_steer_rear + j] = held.cos_steer_rear
        buf[ROW.fx_front + j] = held.fx_front
        buf[ROW.fx_rear + j] = held.fx_rear


@kernel(inline="always")
def copy_drive_rows(buf, m, from_vx, from_vy, from_yaw, to_vx, to_vy, to_yaw):
    """The (vx, vy, yaw) rows that drive the road coordinates, copied for slots
    0..m-1 from one triple of rows into another: the vehicle's into those kept for
    the period's start and middle (advance_vehicle_block), and those into the road
    stage's (road_kernels.advance_road_block)."""
    for j in range(m):
        buf[to_vx + j] = buf[from_vx + j]
        buf[to_vy + j] = buf[from_vy + j]
        buf[to_yaw + j] = buf[from_yaw + j]


# Compiled on its own, not inlined into its caller: numba's inliner copies a callee's
# IR block by block, each block with the callee's whole scope, so a loop this large
# cost more to inline than to compile once (docs/performance.md, Cold compile).
@kernel(inner=True, error_model="numpy")
def advance_vehicle_block(buf, m, tire_model, slip_model, dt, substeps):
    """``substeps`` (even) RK4 steps of dt / substeps for the vehicle rows of slots
    0..m-1 under their held inputs (the substeps of dynamics.rk4_advance); the (vx,
    vy, yaw) rows at the start and middle of the period are kept for
    road_kernels.advance_road_block. The model codes are compile-time constants, as
    the phases' (core.lane_keeping)."""
    literally(tire_model)
    literally(slip_model)
    h = dt / substeps
    copy_drive_rows(buf, m, ROW.vx, ROW.vy, ROW.yaw, ROW.vx_start, ROW.vy_start, ROW.yaw_start)
    for i in range(substeps):
        for j in range(m):
            vx, vy, r, yaw, x, y = rk4_substep(
                buf[ROW.vx + j], buf[ROW.vy + j], buf[ROW.yaw_rate + j], buf[ROW.yaw + j],
                buf[ROW.x + j], buf[ROW.y + j], h, held_at(buf, j), vehicle_at(buf, j), tire_model,
                slip_model)
            buf[ROW.vx + j] = vx
            buf[ROW.vy + j] = vy
            buf[ROW.yaw_rate + j] = r
            buf[ROW.yaw + j] = yaw
            buf[ROW.x + j] = x
            buf[ROW.y + j] = y
        if 2 * (i + 1) == substeps:
            copy_drive_rows(buf, m, ROW.vx, ROW.vy, ROW.yaw, ROW.vx_mid, ROW.vy_mid, ROW.yaw_mid)
