"""The block buffer: the structure-of-arrays scratch of the batched kernels.

The env kernels step vehicles a block at a time. Each block gathers up to
``BLOCK_SIZE`` vehicles from their records into one flat float64 buffer, one row of
``BLOCK_SIZE`` entries per quantity (``buf[L_VX + j]`` is slot ``j``'s Vx), runs every
phase of the step as a loop over the slots, and scatters the results back. The
arithmetic phases are loops of the same scalar functions the single-vehicle code
calls (``dynamics.rk4_substep``, ``road.frenet_rates``, ...), and LLVM vectorises
them: four vehicles per AVX2 instruction. That needs, in each such loop:

* no call that LLVM cannot vectorise (``math.sin`` and friends: see ``trig``);
* no refcounted object (so the parameters enter as a tuple, ``params_tuple``);
* the numpy error model (no ZeroDivisionError branch in a division);
* and a single buffer addressed at constant row offsets, so that LLVM can see
  that the rows do not overlap (separate arrays would need a runtime alias check
  per pair, beyond its limit).

The single env runs the same kernels on a block of one vehicle.
"""

from __future__ import annotations

from numba import njit

from .dynamics import held_inputs, rk4_substep
from .params import N_PARAMS

#: Vehicles per block. A block's buffer (``N_BLOCK_ROWS * BLOCK_SIZE`` floats, 23 KB) stays
#: in a core's L1 cache; 64-vehicle blocks also split 4096 vehicles into 64 tasks
#: for the threads.
BLOCK_SIZE = 64

_ROWS = (
    # vehicle state, in dynamics.S_* order
    "vx", "vy", "yaw_rate", "yaw", "x", "y",
    # held inputs, in dynamics.held_inputs order, then the wheel torques [N m]
    "steer", "sin_steer", "cos_steer", "steer_rear", "sin_steer_rear", "cos_steer_rear",
    "fx_front", "fx_rear", "torque_front", "torque_rear",
    # vehicle (vx, vy, yaw) at the start and middle of the period, for the road coordinates
    "vx_start", "vy_start", "yaw_start", "vx_mid", "vy_mid", "yaw_mid",
    # road coordinates, the RK4 stage values and sums, and the centreline lookup
    "s", "e", "s_stage", "e_stage", "s_sum", "e_sum", "curvature", "road_heading",
    # normalised commands
    "steer_cmd", "torque_cmd", "torque_rear_cmd", "steer_rear_cmd", "prev_steer_cmd",
    # observed and scored
    "alpha_front", "alpha_rear", "fy_front", "fy_rear", "ay", "heading_error",
    "s_before", "s_dot", "reward", "status",
)
N_BLOCK_ROWS = len(_ROWS)
#: Row offsets: ``buf[L_<NAME> + j]`` is slot j's value of row <name>.
(L_VX, L_VY, L_YAW_RATE, L_YAW, L_X, L_Y,
 L_STEER, L_SIN_STEER, L_COS_STEER, L_STEER_REAR, L_SIN_STEER_REAR, L_COS_STEER_REAR,
 L_FX_FRONT, L_FX_REAR, L_TORQUE_FRONT, L_TORQUE_REAR,
 L_VX_START, L_VY_START, L_YAW_START, L_VX_MID, L_VY_MID, L_YAW_MID,
 L_S, L_E, L_S_STAGE, L_E_STAGE, L_S_SUM, L_E_SUM, L_CURVATURE, L_ROAD_HEADING,
 L_STEER_CMD, L_TORQUE_CMD, L_TORQUE_REAR_CMD, L_STEER_REAR_CMD, L_PREV_STEER_CMD,
 L_ALPHA_FRONT, L_ALPHA_REAR, L_FY_FRONT, L_FY_REAR, L_AY, L_HEADING_ERROR,
 L_S_BEFORE, L_S_DOT, L_REWARD, L_STATUS) = (k * BLOCK_SIZE for k in range(N_BLOCK_ROWS))
#: The vehicle state rows start at L_VX, one row per dynamics.S_* index.
L_STATE = L_VX
BUFFER_SIZE = N_BLOCK_ROWS * BLOCK_SIZE


@njit(cache=True, inline="always")
def held_at(buf, j):
    """Slot j's ``dynamics.held_inputs`` tuple."""
    return (buf[L_STEER + j], buf[L_SIN_STEER + j], buf[L_COS_STEER + j], buf[L_STEER_REAR + j],
            buf[L_SIN_STEER_REAR + j], buf[L_COS_STEER_REAR + j], buf[L_FX_FRONT + j],
            buf[L_FX_REAR + j])


@njit(cache=True, inline="always")
def params_tuple(params):
    """The ``VehicleParams.to_array()`` array as a tuple, indexed by the same P_*
    constants: a tuple holds no reference count, so block loops that read it still
    vectorise."""
    return (params[0], params[1], params[2], params[3], params[4], params[5], params[6],
            params[7], params[8], params[9], params[10], params[11], params[12], params[13],
            params[14])


assert N_PARAMS == 15, "params_tuple lists every P_* entry"


# --- the vehicle over a block ------------------------------------------------
# The equations of bicycle_env.dynamics over slots 0..m-1 of a block buffer.
# ``params`` is params_tuple(...); tire_model and slip_model must be compile-time
# constants for the loops to vectorise (the callers dispatch on them).

@njit(cache=True, inline="always")
def held_inputs_block(buf, m, params, tire_model):
    """Fill the held-input rows of slots 0..m-1 from their steer and torque rows."""
    for j in range(m):
        held = held_inputs(buf[L_STEER + j], buf[L_TORQUE_FRONT + j], buf[L_TORQUE_REAR + j],
                           buf[L_STEER_REAR + j], params, tire_model)
        buf[L_SIN_STEER + j] = held[1]
        buf[L_COS_STEER + j] = held[2]
        buf[L_SIN_STEER_REAR + j] = held[4]
        buf[L_COS_STEER_REAR + j] = held[5]
        buf[L_FX_FRONT + j] = held[6]
        buf[L_FX_REAR + j] = held[7]


@njit(cache=True, inline="always")
def _copy_road_drive_rows(buf, m, vx_row, vy_row, yaw_row):
    for j in range(m):
        buf[vx_row + j] = buf[L_VX + j]
        buf[vy_row + j] = buf[L_VY + j]
        buf[yaw_row + j] = buf[L_YAW + j]


@njit(cache=True, inline="always")
def advance_vehicle_block(buf, m, params, tire_model, slip_model, dt, substeps):
    """``substeps`` (even) RK4 steps of dt / substeps for the vehicle rows of slots
    0..m-1 under their held inputs (the substeps of rk4_advance); the (vx, vy, yaw)
    rows at the start and middle of the period are kept for advance_road_block."""
    h = dt / substeps
    _copy_road_drive_rows(buf, m, L_VX_START, L_VY_START, L_YAW_START)
    for i in range(substeps):
        for j in range(m):
            v = rk4_substep(buf[L_VX + j], buf[L_VY + j], buf[L_YAW_RATE + j], buf[L_YAW + j],
                             buf[L_X + j], buf[L_Y + j], h, held_at(buf, j), params, tire_model,
                             slip_model)
            buf[L_VX + j] = v[0]
            buf[L_VY + j] = v[1]
            buf[L_YAW_RATE + j] = v[2]
            buf[L_YAW + j] = v[3]
            buf[L_X + j] = v[4]
            buf[L_Y + j] = v[5]
        if 2 * (i + 1) == substeps:
            _copy_road_drive_rows(buf, m, L_VX_MID, L_VY_MID, L_YAW_MID)
