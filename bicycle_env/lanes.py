"""The lane buffer: the structure-of-arrays scratch of the batched kernels.

The env kernels step vehicles a block at a time. Each block gathers up to
``LANES`` vehicles from their records into one flat float64 buffer, one row of
``LANES`` entries per quantity (``buf[L_VX + j]`` is lane ``j``'s Vx), runs every
phase of the step as a loop over the lanes, and scatters the results back. The
arithmetic phases are loops of the same scalar functions the single-vehicle code
calls (``dynamics._rk4_substep``, ``road.frenet_rates``, ...), and LLVM vectorises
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

from .params import N_PARAMS

#: Vehicles per block. A block's buffer (``N_LANE_ROWS * LANES`` floats, 23 KB) stays
#: in a core's L1 cache; 64-vehicle blocks also split 4096 vehicles into 64 tasks
#: for the threads.
LANES = 64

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
N_LANE_ROWS = len(_ROWS)
#: Row offsets: ``buf[L_<NAME> + j]`` is lane j's value of row <name>.
(L_VX, L_VY, L_YAW_RATE, L_YAW, L_X, L_Y,
 L_STEER, L_SIN_STEER, L_COS_STEER, L_STEER_REAR, L_SIN_STEER_REAR, L_COS_STEER_REAR,
 L_FX_FRONT, L_FX_REAR, L_TORQUE_FRONT, L_TORQUE_REAR,
 L_VX_START, L_VY_START, L_YAW_START, L_VX_MID, L_VY_MID, L_YAW_MID,
 L_S, L_E, L_S_STAGE, L_E_STAGE, L_S_SUM, L_E_SUM, L_CURVATURE, L_ROAD_HEADING,
 L_STEER_CMD, L_TORQUE_CMD, L_TORQUE_REAR_CMD, L_STEER_REAR_CMD, L_PREV_STEER_CMD,
 L_ALPHA_FRONT, L_ALPHA_REAR, L_FY_FRONT, L_FY_REAR, L_AY, L_HEADING_ERROR,
 L_S_BEFORE, L_S_DOT, L_REWARD, L_STATUS) = (k * LANES for k in range(N_LANE_ROWS))
#: The vehicle state rows start at L_VX, one row per dynamics.S_* index.
L_STATE = L_VX
BUFFER_SIZE = N_LANE_ROWS * LANES


@njit(cache=True, inline="always")
def held_at(buf, j):
    """Lane j's ``dynamics.held_inputs`` tuple."""
    return (buf[L_STEER + j], buf[L_SIN_STEER + j], buf[L_COS_STEER + j], buf[L_STEER_REAR + j],
            buf[L_SIN_STEER_REAR + j], buf[L_COS_STEER_REAR + j], buf[L_FX_FRONT + j],
            buf[L_FX_REAR + j])


@njit(cache=True, inline="always")
def params_tuple(params):
    """The ``VehicleParams.to_array()`` array as a tuple, indexed by the same P_*
    constants: a tuple holds no reference count, so lane loops that read it still
    vectorise."""
    return (params[0], params[1], params[2], params[3], params[4], params[5], params[6],
            params[7], params[8], params[9], params[10], params[11], params[12], params[13],
            params[14])


assert N_PARAMS == 15, "params_tuple lists every P_* entry"
