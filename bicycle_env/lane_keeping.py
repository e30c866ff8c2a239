"""The lane-keeping task as compiled block kernels: inputs, observation, reward
and termination on top of :mod:`bicycle_env.dynamics`.

One vehicle's mutable data lives in a flat float64 *record* (state, road
coordinates, the previous command and the road-search cursor), and the task's
constants in a flat float64 *task* array built by :func:`make_task_array`. The
kernels (``step_block``, ``reset_block``, ``observe_block``) take a block of up to
``block.BLOCK_SIZE`` records at once through a block buffer (see :mod:`bicycle_env.block`)
and write each vehicle's observation, reward, status and info values (an
(N_INFO, n) array) out. The vector env runs them on blocks of 64; the single env on
a block of one (``step_record``, ``reset_record``), so there is one implementation
of the task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from .dynamics import (
    N_INPUT,
    N_STATE,
    N_STATE_ON_ROAD,
    S_LATERAL_ERROR,
    S_ROAD_S,
    S_VX,
    S_VY,
    S_X,
    S_Y,
    S_YAW,
    S_YAW_RATE,
    U_STEER,
    U_STEER_REAR,
    U_TORQUE_FRONT,
    U_TORQUE_REAR,
    SLIP_EXACT,
    SLIP_SMALL_ANGLE,
    axle_lateral_forces,
    body_accelerations,
)
from .episode_rng import next_uniform_in
from .block import (
    BUFFER_SIZE,
    L_ALPHA_FRONT,
    L_ALPHA_REAR,
    L_AY,
    L_CURVATURE,
    L_E,
    L_FY_FRONT,
    L_FY_REAR,
    L_HEADING_ERROR,
    L_PREV_STEER_CMD,
    L_REWARD,
    L_ROAD_HEADING,
    L_S,
    L_S_BEFORE,
    L_S_DOT,
    L_STATE,
    L_STEER,
    L_STEER_CMD,
    L_STEER_REAR,
    L_STEER_REAR_CMD,
    L_TORQUE_CMD,
    L_TORQUE_FRONT,
    L_TORQUE_REAR,
    L_TORQUE_REAR_CMD,
    L_VX,
    L_VY,
    L_X,
    L_Y,
    L_YAW,
    L_YAW_RATE,
    BLOCK_SIZE,
    advance_vehicle_block,
    held_at,
    held_inputs_block,
    params_tuple,
)
from .road import advance_road_block, curvature_in, lookup_centreline_block
from .tires import TIRE_LINEAR, TIRE_REPORT_NONLINEAR
from .trig import wrap_angle

# --- the record -------------------------------------------------------------
# [0:6] vehicle state, [6:8] road coordinates (s, lateral error; see
# dynamics.S_ROAD_S), [8:12] previous normalized command (steer, torque front,
# torque rear, steer rear), [12] the road-profile cursor. The info values of the last
# step or reset are not kept here: the kernels write them to a separate info array.
REC_PREV_COMMAND = N_STATE_ON_ROAD
REC_CURSOR = REC_PREV_COMMAND + N_INPUT     # knot interval of the last lookup (as float)
RECORD_SIZE = REC_CURSOR + 1

#: ``info`` keys, in the row order of the kernels' info array (N_INFO, n_vehicles),
#: all float [SI]. ``s`` is the arc length along the
#: centreline [m]; ``speed_along_road`` its rate over the last step [m/s].
INFO_KEYS = (
    "vx", "vy", "yaw_rate", "yaw", "x", "y",
    "ay", "alpha_front", "alpha_rear", "fy_front", "fy_rear",
    "steer", "torque_front", "torque_rear", "steer_rear",
    "lateral_error", "heading_error", "curvature", "target_speed",
    "s", "speed_along_road",
)
(I_VX, I_VY, I_YAW_RATE, I_YAW, I_X, I_Y, I_AY, I_ALPHA_F, I_ALPHA_R, I_FY_F, I_FY_R,
 I_STEER, I_TORQUE_F, I_TORQUE_R, I_STEER_R, I_LAT_ERR, I_HEAD_ERR, I_CURV, I_TARGET,
 I_S, I_S_DOT) = range(len(INFO_KEYS))
N_INFO = len(INFO_KEYS)

# --- outcomes of a step -----------------------------------------------------
STATUS_INVALID_ACTION = -1
STATUS_RUNNING = 0
STATUS_OFF_LANE = 1
STATUS_SPIN_OUT = 2
STATUS_ROAD_END = 3
#: ``info["termination_reason"]`` for each non-negative status.
TERMINATION_REASONS = ("", "off_lane", "spin_out", "road_end")

# --- observation ------------------------------------------------------------
# Each entry is a physical quantity divided by its scale and clipped to [-1, 1].
OBS_SPEED_SCALE = 40.0          # m/s, for vx
OBS_LATERAL_SPEED_SCALE = 5.0   # m/s, for vy
OBS_YAW_RATE_SCALE = 1.0        # rad/s
OBS_HEADING_SCALE = 0.5         # rad, for the heading error
OBS_SPEED_ERROR_SCALE = 10.0    # m/s, for vx - target speed
OBS_CURVATURE_SCALE = 0.02      # 1/m (a 50 m radius)
N_OBS_FIXED = 8                 # entries before the curvature preview

# Start-state randomisation on a road (uniform, half-widths).
START_LATERAL_OFFSET = 0.3      # m
START_HEADING_ERROR = 0.03      # rad
START_SPEED_FRACTION = 0.1      # of the target speed

#: Spin-out: body sideslip atan2(vy, vx) beyond this [rad] while faster than
#: SPIN_MIN_SPEED, or heading error beyond pi/2. Kinematic rolling at full steer
#: stays below 0.2 rad, a recoverable slide below about 0.15 rad.
DEFAULT_MAX_SIDESLIP = 0.35
SPIN_MIN_SPEED = 2.0            # m/s; below it the sideslip angle is ill-conditioned


@dataclass(frozen=True)
class RewardWeights:
    """The lane-keeping reward's weights and scales::

        reward = progress * exp(-(lateral_error / lateral_scale)^2)
                 - heading    * min(1, (heading_error / 0.5 rad)^2)
                 - speed      * min(1, ((vx - v_target) / speed_scale)^2)
                 - steer_rate * min(1, ((steer_cmd - previous steer_cmd) / steer_rate_scale)^2)
                 - torque     * torque_cmd^2

    with progress = clip(ds/dt / v_target, 0, 1) the speed along the centreline over
    the step. Each penalty term is in [0, 1], so a step earns at most 1 and at least
    ``min_reward``. The Gaussian centring term still pays for a few centimetres
    (0.99 at 5 cm with the default 0.5 m scale), which a quadratic over the half lane
    width (0.9992 at 5 cm) would not.
    """

    heading: float = 0.1
    speed: float = 0.3
    steer_rate: float = 0.1
    torque: float = 0.02
    lateral_scale: float = 0.5       # m
    speed_scale: float = 2.0         # m/s
    steer_rate_scale: float = 0.1    # change of the normalized steer command per step

    def __post_init__(self) -> None:
        for name in ("heading", "speed", "steer_rate", "torque"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                               and value >= 0):
                raise ValueError(f"RewardWeights.{name} must be a finite number >= 0, got {value!r}")
        for name in ("lateral_scale", "speed_scale", "steer_rate_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                               and value > 0):
                raise ValueError(f"RewardWeights.{name} must be a finite number > 0, got {value!r}")

    @property
    def min_reward(self) -> float:
        """The lowest reward one step can give."""
        return -(self.heading + self.speed + self.steer_rate + self.torque)


# --- the task array ---------------------------------------------------------
(T_DT, T_SUBSTEPS, T_TIRE, T_SLIP, T_MAX_STEER, T_MAX_TORQUE, T_MAX_TORQUE_REAR,
 T_MAX_STEER_REAR, T_TARGET_SPEED, T_HALF_LANE, T_MAX_SIDESLIP,
 T_W_HEADING, T_W_SPEED, T_W_STEER_RATE, T_W_TORQUE, T_LATERAL_SCALE, T_SPEED_SCALE,
 T_STEER_RATE_SCALE, T_N_ACTION, T_N_PREVIEW, T_SIDESLIP_SLOPE) = range(21)
T_PREVIEW = 21  # preview distances [m] follow


def make_task_array(*, dt, substeps, tire_model, slip_model, max_steer, max_torque,
                    max_torque_rear, max_steer_rear, target_speed, lane_width,
                    max_sideslip, reward: RewardWeights, n_action,
                    preview_distances) -> np.ndarray:
    """Pack the task constants for the kernels (see the ``T_*`` indices)."""
    preview = np.asarray(preview_distances, dtype=np.float64)
    task = np.empty(T_PREVIEW + len(preview), dtype=np.float64)
    task[T_DT] = dt
    task[T_SUBSTEPS] = substeps
    task[T_TIRE] = tire_model
    task[T_SLIP] = slip_model
    task[T_MAX_STEER] = max_steer
    task[T_MAX_TORQUE] = max_torque
    task[T_MAX_TORQUE_REAR] = max_torque_rear
    task[T_MAX_STEER_REAR] = max_steer_rear
    task[T_TARGET_SPEED] = target_speed
    task[T_HALF_LANE] = 0.5 * lane_width
    task[T_MAX_SIDESLIP] = max_sideslip
    # |vy| / |vx| at the sideslip limit, for sideslip_exceeds (the cone test).
    task[T_SIDESLIP_SLOPE] = math.tan(max_sideslip if max_sideslip < 0.5 * math.pi
                                      else math.pi - min(max_sideslip, math.pi))
    task[T_W_HEADING] = reward.heading
    task[T_W_SPEED] = reward.speed
    task[T_W_STEER_RATE] = reward.steer_rate
    task[T_W_TORQUE] = reward.torque
    task[T_LATERAL_SCALE] = reward.lateral_scale
    task[T_SPEED_SCALE] = reward.speed_scale
    task[T_STEER_RATE_SCALE] = reward.steer_rate_scale
    task[T_N_ACTION] = n_action
    task[T_N_PREVIEW] = len(preview)
    task[T_PREVIEW:] = preview
    return task


@njit(cache=True, inline="always")
def _clip_unit(value):
    return min(max(value, -1.0), 1.0)


@njit(cache=True)
def random_start_state(stream, profile, start_x, start_y, target_speed, state):
    """Fill ``state`` (float64[8]) with the randomised start at s = 0 of a road whose
    centreline starts at (start_x, start_y) [m] with the heading in ``profile``:
    lateral offset, heading error and speed drawn from ``stream`` (in that order)."""
    offset = next_uniform_in(stream, -START_LATERAL_OFFSET, START_LATERAL_OFFSET)
    heading_error = next_uniform_in(stream, -START_HEADING_ERROR, START_HEADING_ERROR)
    speed_factor = 1.0 + next_uniform_in(stream, -START_SPEED_FRACTION, START_SPEED_FRACTION)
    heading = profile[2, 0]
    state[S_VX] = target_speed * speed_factor
    state[S_VY] = 0.0
    state[S_YAW_RATE] = 0.0
    state[S_YAW] = heading + heading_error
    state[S_X] = start_x - offset * math.sin(heading)
    state[S_Y] = start_y + offset * math.cos(heading)
    state[S_ROAD_S] = 0.0
    state[S_LATERAL_ERROR] = offset



@njit(cache=True, inline="always")
def sideslip_exceeds(vx, vy, max_sideslip, slope):
    """|atan2(vy, vx)| > max_sideslip [rad] without the arctangent: the body velocity
    lies outside the cone |vy| <= slope vx about +x (limit below pi/2, slope its
    tangent) or inside the cone about -x (limit in [pi/2, pi), slope tan(pi - limit)).
    A comparison of products, so that the scoring loop vectorises. For finite
    velocities (the kernels test the speed first, which is False for NaN)."""
    if max_sideslip < 0.5 * math.pi:
        return not (vx > 0.0 and abs(vy) <= slope * vx)
    if max_sideslip < math.pi:
        return vx < 0.0 and abs(vy) < -slope * vx
    return False


# --- the block kernels ---------------------------------------------------------
# A block of up to BLOCK_SIZE vehicles, records[rows[j]] for slots j < m, is stepped
# (or observed after a reset) phase by phase in a block buffer (see bicycle_env.block).
# Scalar work per slot (the record, the road searches, exp) sits in plain loops; the
# arithmetic phases run in loops that LLVM vectorises, specialised on the tire and
# slip models by _vehicle_phase/_forces_phase.

@njit(cache=True, inline="always")
def _forces_block(buf, m, params, tire_model, slip_model):
    for j in range(m):
        held = held_at(buf, j)
        vx = buf[L_VX + j]
        vy = buf[L_VY + j]
        r = buf[L_YAW_RATE + j]
        alpha_f, alpha_r, fy_f, fy_r = axle_lateral_forces(vx, vy, r, held, params, tire_model, slip_model)
        buf[L_AY + j] = body_accelerations(vx, vy, r, held, params, tire_model, slip_model)[3]
        buf[L_ALPHA_FRONT + j] = alpha_f
        buf[L_ALPHA_REAR + j] = alpha_r
        buf[L_FY_FRONT + j] = fy_f
        buf[L_FY_REAR + j] = fy_r


# One compiled copy of each arithmetic phase per model pair, with the model codes as
# constants so that the branches on them fold away and the loops vectorise. They take
# only the buffer and scalars, so each compiles once, whatever arrays the env passes.

@njit(cache=True, error_model="numpy")
def _vehicle_linear_small_angle(buf, m, params, dt, substeps):
    held_inputs_block(buf, m, params, TIRE_LINEAR)
    advance_vehicle_block(buf, m, params, TIRE_LINEAR, SLIP_SMALL_ANGLE, dt, substeps)


@njit(cache=True, error_model="numpy")
def _vehicle_linear_exact(buf, m, params, dt, substeps):
    held_inputs_block(buf, m, params, TIRE_LINEAR)
    advance_vehicle_block(buf, m, params, TIRE_LINEAR, SLIP_EXACT, dt, substeps)


@njit(cache=True, error_model="numpy")
def _vehicle_nonlinear_small_angle(buf, m, params, dt, substeps):
    held_inputs_block(buf, m, params, TIRE_REPORT_NONLINEAR)
    advance_vehicle_block(buf, m, params, TIRE_REPORT_NONLINEAR, SLIP_SMALL_ANGLE, dt, substeps)


@njit(cache=True, error_model="numpy")
def _vehicle_nonlinear_exact(buf, m, params, dt, substeps):
    held_inputs_block(buf, m, params, TIRE_REPORT_NONLINEAR)
    advance_vehicle_block(buf, m, params, TIRE_REPORT_NONLINEAR, SLIP_EXACT, dt, substeps)


@njit(cache=True, error_model="numpy")
def _forces_linear_small_angle(buf, m, params):
    _forces_block(buf, m, params, TIRE_LINEAR, SLIP_SMALL_ANGLE)


@njit(cache=True, error_model="numpy")
def _forces_linear_exact(buf, m, params):
    _forces_block(buf, m, params, TIRE_LINEAR, SLIP_EXACT)


@njit(cache=True, error_model="numpy")
def _forces_nonlinear_small_angle(buf, m, params):
    _forces_block(buf, m, params, TIRE_REPORT_NONLINEAR, SLIP_SMALL_ANGLE)


@njit(cache=True, error_model="numpy")
def _forces_nonlinear_exact(buf, m, params):
    _forces_block(buf, m, params, TIRE_REPORT_NONLINEAR, SLIP_EXACT)


@njit(cache=True, error_model="numpy")
def _inputs_linear(buf, m, params):
    held_inputs_block(buf, m, params, TIRE_LINEAR)


@njit(cache=True, error_model="numpy")
def _inputs_nonlinear(buf, m, params):
    held_inputs_block(buf, m, params, TIRE_REPORT_NONLINEAR)


@njit(cache=True, inline="always")
def _vehicle_phase(buf, m, params, tire_model, slip_model, dt, substeps):
    """Held inputs from the steer/torque rows, then the vehicle's RK4 substeps."""
    if tire_model == TIRE_LINEAR:
        if slip_model == SLIP_SMALL_ANGLE:
            _vehicle_linear_small_angle(buf, m, params, dt, substeps)
        else:
            _vehicle_linear_exact(buf, m, params, dt, substeps)
    elif slip_model == SLIP_SMALL_ANGLE:
        _vehicle_nonlinear_small_angle(buf, m, params, dt, substeps)
    else:
        _vehicle_nonlinear_exact(buf, m, params, dt, substeps)


@njit(cache=True, inline="always")
def _forces_phase(buf, m, params, tire_model, slip_model):
    """Slip angles, lateral forces and ay of the vehicle rows."""
    if tire_model == TIRE_LINEAR:
        if slip_model == SLIP_SMALL_ANGLE:
            _forces_linear_small_angle(buf, m, params)
        else:
            _forces_linear_exact(buf, m, params)
    elif slip_model == SLIP_SMALL_ANGLE:
        _forces_nonlinear_small_angle(buf, m, params)
    else:
        _forces_nonlinear_exact(buf, m, params)


@njit(cache=True, inline="always")
def _load_record(buf, j, record):
    # The vehicle state and road coordinates of a record (or a start state) into slot j.
    buf[L_VX + j] = record[S_VX]
    buf[L_VY + j] = record[S_VY]
    buf[L_YAW_RATE + j] = record[S_YAW_RATE]
    buf[L_YAW + j] = record[S_YAW]
    buf[L_X + j] = record[S_X]
    buf[L_Y + j] = record[S_Y]
    buf[L_S + j] = record[S_ROAD_S]
    buf[L_E + j] = record[S_LATERAL_ERROR]


@njit(cache=True, error_model="numpy")
def observe_block(buf, m, rows, records, params, task, profiles, n_knots, cursors, obs, info):
    """Observe slots 0..m-1 (after a step or a reset): slip angles, forces and ay
    under the held inputs in the buffer, the centreline at s, the observation
    ``obs[rows[j]]`` and the info values, written to column
    ``rows[j]`` of ``info`` (N_INFO, num_envs). ``params`` is params_tuple(...).
    Writes the vehicle, road and command rows back to the records."""
    _forces_phase(buf, m, params, int(task[T_TIRE]), int(task[T_SLIP]))
    on_road = n_knots[rows[0]] > 0
    if on_road:
        lookup_centreline_block(buf, m, rows, profiles, n_knots, cursors, L_S)
        for j in range(m):
            buf[L_HEADING_ERROR + j] = wrap_angle(buf[L_YAW + j] - buf[L_ROAD_HEADING + j])
    else:
        for j in range(m):
            buf[L_CURVATURE + j] = 0.0
            buf[L_HEADING_ERROR + j] = 0.0
    target = task[T_TARGET_SPEED]
    half_lane = task[T_HALF_LANE]
    n_preview = int(task[T_N_PREVIEW])
    for j in range(m):
        i = rows[j]
        record = records[i]
        vx = buf[L_VX + j]
        vy = buf[L_VY + j]
        r = buf[L_YAW_RATE + j]
        s = buf[L_S + j]
        lateral = buf[L_E + j]
        heading_error = buf[L_HEADING_ERROR + j]
        for k in range(N_STATE):
            record[k] = buf[L_STATE + k * BLOCK_SIZE + j]
        record[S_ROAD_S] = s
        record[S_LATERAL_ERROR] = lateral
        record[REC_PREV_COMMAND + U_STEER] = buf[L_STEER_CMD + j]
        record[REC_PREV_COMMAND + U_TORQUE_FRONT] = buf[L_TORQUE_CMD + j]
        record[REC_PREV_COMMAND + U_TORQUE_REAR] = buf[L_TORQUE_REAR_CMD + j]
        record[REC_PREV_COMMAND + U_STEER_REAR] = buf[L_STEER_REAR_CMD + j]
        record[REC_CURSOR] = cursors[j]
        # The info values leave as one (N_INFO, num_envs) array, a column per vehicle:
        # each key is then a contiguous row, and no transposing copy is needed.
        for k in range(N_STATE):
            info[I_VX + k, i] = buf[L_STATE + k * BLOCK_SIZE + j]
        info[I_AY, i] = buf[L_AY + j]
        info[I_ALPHA_F, i] = buf[L_ALPHA_FRONT + j]
        info[I_ALPHA_R, i] = buf[L_ALPHA_REAR + j]
        info[I_FY_F, i] = buf[L_FY_FRONT + j]
        info[I_FY_R, i] = buf[L_FY_REAR + j]
        info[I_STEER, i] = buf[L_STEER + j]
        info[I_TORQUE_F, i] = buf[L_TORQUE_FRONT + j]
        info[I_TORQUE_R, i] = buf[L_TORQUE_REAR + j]
        info[I_STEER_R, i] = buf[L_STEER_REAR + j]
        info[I_LAT_ERR, i] = lateral
        info[I_HEAD_ERR, i] = heading_error
        info[I_CURV, i] = buf[L_CURVATURE + j]
        info[I_TARGET, i] = target
        info[I_S, i] = s
        info[I_S_DOT, i] = buf[L_S_DOT + j]

        o = obs[i]
        o[0] = _clip_unit(vx / OBS_SPEED_SCALE)
        o[1] = _clip_unit(vy / OBS_LATERAL_SPEED_SCALE)
        o[2] = _clip_unit(r / OBS_YAW_RATE_SCALE)
        o[3] = _clip_unit(lateral / half_lane)
        o[4] = _clip_unit(heading_error / OBS_HEADING_SCALE)
        o[5] = _clip_unit((vx - target) / OBS_SPEED_ERROR_SCALE)
        o[6] = buf[L_STEER_CMD + j]
        o[7] = buf[L_TORQUE_CMD + j]
        if on_road:
            preview_cursor = cursors[j]
            n = n_knots[i]
            for k in range(n_preview):
                kappa, preview_cursor = curvature_in(profiles, i, n, s + task[T_PREVIEW + k], preview_cursor)
                o[N_OBS_FIXED + k] = _clip_unit(kappa / OBS_CURVATURE_SCALE)
        else:
            for k in range(n_preview):
                o[N_OBS_FIXED + k] = 0.0


@njit(cache=True, error_model="numpy")
def step_block(buf, m, rows, records, actions, params, task, profiles, n_knots, cursors, obs,
               rewards, status, info):
    """One control period for the vehicles records[rows[j]], j < m (finite actions:
    the caller checks): apply actions[rows[j]], integrate, observe, score; their
    reward and STATUS_* code go to rewards[rows[j]] and status[rows[j]]."""
    n_action = int(task[T_N_ACTION])
    max_steer = task[T_MAX_STEER]
    max_torque = task[T_MAX_TORQUE]
    max_torque_rear = task[T_MAX_TORQUE_REAR]
    max_steer_rear = task[T_MAX_STEER_REAR]
    for j in range(m):
        i = rows[j]
        record = records[i]
        _load_record(buf, j, record)
        cursors[j] = int(record[REC_CURSOR])
        buf[L_S_BEFORE + j] = record[S_ROAD_S]
        buf[L_PREV_STEER_CMD + j] = record[REC_PREV_COMMAND + U_STEER]
        # Commands saturate at the box; an action of length 2 drives front steer and
        # front torque only.
        steer_cmd = _clip_unit(actions[i, 0])
        torque_cmd = _clip_unit(actions[i, 1])
        torque_rear_cmd = 0.0
        steer_rear_cmd = 0.0
        if n_action == N_INPUT:
            torque_rear_cmd = _clip_unit(actions[i, 2])
            steer_rear_cmd = _clip_unit(actions[i, 3])
        buf[L_STEER_CMD + j] = steer_cmd
        buf[L_TORQUE_CMD + j] = torque_cmd
        buf[L_TORQUE_REAR_CMD + j] = torque_rear_cmd
        buf[L_STEER_REAR_CMD + j] = steer_rear_cmd
        buf[L_STEER + j] = steer_cmd * max_steer
        buf[L_TORQUE_FRONT + j] = torque_cmd * max_torque
        buf[L_TORQUE_REAR + j] = torque_rear_cmd * max_torque_rear
        buf[L_STEER_REAR + j] = steer_rear_cmd * max_steer_rear

    dt = task[T_DT]
    _vehicle_phase(buf, m, params, int(task[T_TIRE]), int(task[T_SLIP]), dt, int(task[T_SUBSTEPS]))
    on_road = n_knots[rows[0]] > 0
    if on_road:
        advance_road_block(buf, m, rows, profiles, n_knots, cursors, dt)
    for j in range(m):
        buf[L_S_DOT + j] = (buf[L_S + j] - buf[L_S_BEFORE + j]) / dt if on_road else 0.0
    observe_block(buf, m, rows, records, params, task, profiles, n_knots, cursors, obs, info)
    if not on_road:
        for j in range(m):
            rewards[rows[j]] = 0.0
            status[rows[j]] = STATUS_RUNNING
        return

    # The reward's penalty terms, each in [0, 1] (RewardWeights).
    target = task[T_TARGET_SPEED]
    w_heading = task[T_W_HEADING]
    w_speed = task[T_W_SPEED]
    w_steer_rate = task[T_W_STEER_RATE]
    w_torque = task[T_W_TORQUE]
    inv_speed_scale = 1.0 / task[T_SPEED_SCALE]
    inv_steer_rate_scale = 1.0 / task[T_STEER_RATE_SCALE]
    for j in range(m):
        heading = buf[L_HEADING_ERROR + j] / OBS_HEADING_SCALE
        speed_error = (buf[L_VX + j] - target) * inv_speed_scale
        steer_rate = (buf[L_STEER_CMD + j] - buf[L_PREV_STEER_CMD + j]) * inv_steer_rate_scale
        torque_cmd = buf[L_TORQUE_CMD + j]
        buf[L_REWARD + j] = (- w_heading * min(1.0, heading * heading)
                             - w_speed * min(1.0, speed_error * speed_error)
                             - w_steer_rate * min(1.0, steer_rate * steer_rate)
                             - w_torque * torque_cmd * torque_cmd)
    # progress * centring, with progress = clip(ds/dt / v_target, 0, 1), and the outcome.
    half_lane = task[T_HALF_LANE]
    lateral_scale = task[T_LATERAL_SCALE]
    max_sideslip = task[T_MAX_SIDESLIP]
    slope = task[T_SIDESLIP_SLOPE]
    for j in range(m):
        i = rows[j]
        lateral = buf[L_E + j]
        progress = min(max(buf[L_S_DOT + j] / target, 0.0), 1.0)
        rewards[i] = progress * math.exp(-(lateral / lateral_scale) ** 2) + buf[L_REWARD + j]
        vx = buf[L_VX + j]
        vy = buf[L_VY + j]
        if abs(lateral) > half_lane:
            status[i] = STATUS_OFF_LANE
        elif abs(buf[L_HEADING_ERROR + j]) > 0.5 * math.pi or (
                vx * vx + vy * vy > SPIN_MIN_SPEED * SPIN_MIN_SPEED
                and sideslip_exceeds(vx, vy, max_sideslip, slope)):
            status[i] = STATUS_SPIN_OUT
        elif buf[L_S + j] >= profiles[i, 0, n_knots[i] - 1]:
            status[i] = STATUS_ROAD_END
        else:
            status[i] = STATUS_RUNNING


@njit(cache=True, error_model="numpy")
def reset_block(buf, m, rows, states, records, params, task, profiles, n_knots, cursors, obs, info):
    """Start the vehicles records[rows[j]], j < m, at states[j] (float64[8]: vehicle
    state and road coordinates; the road part is ignored without a road) with zero
    inputs, and observe them."""
    on_road = n_knots[rows[0]] > 0
    for j in range(m):
        _load_record(buf, j, states[j])  # a start state has the record's first 8 entries
        if not on_road:
            buf[L_S + j] = 0.0
            buf[L_E + j] = 0.0
        cursors[j] = 0
        for row in (L_STEER_CMD, L_TORQUE_CMD, L_TORQUE_REAR_CMD, L_STEER_REAR_CMD, L_STEER,
                    L_TORQUE_FRONT, L_TORQUE_REAR, L_STEER_REAR, L_S_DOT):
            buf[row + j] = 0.0
    if int(task[T_TIRE]) == TIRE_LINEAR:
        _inputs_linear(buf, m, params)
    else:
        _inputs_nonlinear(buf, m, params)
    observe_block(buf, m, rows, records, params, task, profiles, n_knots, cursors, obs, info)


# --- one vehicle: the single env ---------------------------------------------------

_SINGLE_REWARD = BUFFER_SIZE            # float work array: block buffer, reward, info
_SINGLE_INFO = BUFFER_SIZE + 1
_SINGLE_ROW, _SINGLE_CURSOR, _SINGLE_N_KNOTS, _SINGLE_STATUS = range(4)   # int work array


class SingleScratch(NamedTuple):
    """The work arrays of the block kernels for a block of one vehicle, kept by the
    single env so that a step allocates nothing: one float64 array (the block buffer,
    the reward, the info values) and one int64 array (row, cursor, knot count,
    status), two arguments for numba to unbox per call."""

    floats: np.ndarray
    ints: np.ndarray

    def info_values(self) -> np.ndarray:
        """The N_INFO info values of the last step or reset (a view, INFO_KEYS order)."""
        return self.floats[_SINGLE_INFO:]


def single_scratch() -> SingleScratch:
    """Fresh work arrays for reset_record/step_record."""
    return SingleScratch(np.zeros(_SINGLE_INFO + N_INFO), np.zeros(4, dtype=np.int64))


@njit(cache=True)
def reset_record(record, state, params, task, profile, obs, floats, ints):
    """Start a record at ``state`` (float64[8]: vehicle state and road coordinates;
    the road part is ignored without a road) with zero inputs; fills ``obs`` and the
    info values of the SingleScratch arrays ``floats``/``ints``. The block kernels on
    a block of one."""
    ints[_SINGLE_ROW] = 0
    ints[_SINGLE_N_KNOTS] = profile.shape[1]
    rows = ints[_SINGLE_ROW:_SINGLE_ROW + 1]
    reset_block(floats[:BUFFER_SIZE], rows.shape[0], rows,
                state.reshape((1, state.shape[0])), record.reshape((1, record.shape[0])), params_tuple(params),
                task, profile.reshape((1,) + profile.shape), ints[_SINGLE_N_KNOTS:_SINGLE_N_KNOTS + 1],
                ints[_SINGLE_CURSOR:_SINGLE_CURSOR + 1], obs.reshape((1, obs.shape[0])),
                floats[_SINGLE_INFO:].reshape((N_INFO, 1)))


@njit(cache=True)
def step_record(record, action, params, task, profile, obs, floats, ints):
    """One control period: validate and apply ``action``, integrate, observe, score.

    Returns (reward, status), status one of the ``STATUS_*`` codes. With an invalid
    (non-finite) action nothing is changed and the status is STATUS_INVALID_ACTION.
    The block kernels on a block of one; the info values go to the SingleScratch
    arrays ``floats``/``ints``.
    """
    for k in range(int(task[T_N_ACTION])):
        if not math.isfinite(action[k]):
            return 0.0, STATUS_INVALID_ACTION
    ints[_SINGLE_ROW] = 0
    ints[_SINGLE_N_KNOTS] = profile.shape[1]
    rows = ints[_SINGLE_ROW:_SINGLE_ROW + 1]
    step_block(floats[:BUFFER_SIZE], rows.shape[0], rows,
               record.reshape((1, record.shape[0])), action.reshape((1, action.shape[0])), params_tuple(params),
               task, profile.reshape((1,) + profile.shape), ints[_SINGLE_N_KNOTS:_SINGLE_N_KNOTS + 1],
               ints[_SINGLE_CURSOR:_SINGLE_CURSOR + 1], obs.reshape((1, obs.shape[0])),
               floats[_SINGLE_REWARD:_SINGLE_REWARD + 1], ints[_SINGLE_STATUS:_SINGLE_STATUS + 1],
               floats[_SINGLE_INFO:].reshape((N_INFO, 1)))
    return floats[_SINGLE_REWARD], ints[_SINGLE_STATUS]
