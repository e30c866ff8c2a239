"""The lane-keeping task as compiled per-vehicle kernels: inputs, observation,
reward and termination on top of :mod:`bicycle_env.dynamics`.

One vehicle's mutable data lives in a flat float64 *record* (state, the previous
command, the road-tracking memory and the ``info`` values), and the task's
constants in a flat float64 *task* array built by :func:`make_task_array`. The
single env holds one record; a batched env holds a 2-D array of them and calls
the same kernels row by row, so there is one implementation of the task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
    axle_lateral_forces,
    body_accelerations,
    held_inputs,
    rk4_advance,
)
from .episode_rng import next_uniform_in
from .road import centreline_at, wrap_angle

# --- the record -------------------------------------------------------------
# [0:6] vehicle state, [6:8] road coordinates (s, lateral error; see
# dynamics.S_ROAD_S), [8:12] previous normalized command (steer, torque front,
# torque rear, steer rear), [12] the road-profile cursor, then the info values.
REC_PREV_COMMAND = N_STATE_ON_ROAD
REC_CURSOR = REC_PREV_COMMAND + N_INPUT     # knot interval of the last lookup (as float)
REC_INFO = REC_CURSOR + 1

#: ``info`` keys, in record order, all float [SI]. ``s`` is the arc length along the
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
 I_S, I_S_DOT) = range(REC_INFO, REC_INFO + len(INFO_KEYS))
RECORD_SIZE = REC_INFO + len(INFO_KEYS)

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
 T_STEER_RATE_SCALE, T_N_ACTION, T_N_PREVIEW) = range(20)
T_PREVIEW = 20  # preview distances [m] follow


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
def observe(record, params, task, profile, obs):
    """Fill the record's info entries and ``obs`` from its state.

    Uses the inputs already in the record's info entries (the ones last applied).
    """
    vx = record[S_VX]
    vy = record[S_VY]
    r = record[S_YAW_RATE]
    tire = int(task[T_TIRE])
    slip = int(task[T_SLIP])
    steer = record[I_STEER]
    steer_rear = record[I_STEER_R]
    held = held_inputs(steer, record[I_TORQUE_F], record[I_TORQUE_R], steer_rear, params, tire)
    alpha_f, alpha_r, fy_f, fy_r = axle_lateral_forces(vx, vy, r, held, params, tire, slip)
    _, _, _, ay = body_accelerations(vx, vy, r, held, params, tire, slip)
    for k in range(N_STATE):
        record[REC_INFO + k] = record[k]
    record[I_AY] = ay
    record[I_ALPHA_F] = alpha_f
    record[I_ALPHA_R] = alpha_r
    record[I_FY_F] = fy_f
    record[I_FY_R] = fy_r
    target = task[T_TARGET_SPEED]
    record[I_TARGET] = target

    on_road = profile.shape[1] > 0
    s = record[S_ROAD_S]
    lateral = record[S_LATERAL_ERROR]
    cursor = int(record[REC_CURSOR])
    curvature = 0.0
    heading_error = 0.0
    if on_road:
        curvature, road_heading, cursor = centreline_at(profile, s, cursor)
        heading_error = wrap_angle(record[S_YAW] - road_heading)
        record[REC_CURSOR] = cursor
    record[I_S] = s
    record[I_LAT_ERR] = lateral
    record[I_HEAD_ERR] = heading_error
    record[I_CURV] = curvature

    obs[0] = _clip_unit(vx / OBS_SPEED_SCALE)
    obs[1] = _clip_unit(vy / OBS_LATERAL_SPEED_SCALE)
    obs[2] = _clip_unit(r / OBS_YAW_RATE_SCALE)
    obs[3] = _clip_unit(lateral / task[T_HALF_LANE])
    obs[4] = _clip_unit(heading_error / OBS_HEADING_SCALE)
    obs[5] = _clip_unit((vx - target) / OBS_SPEED_ERROR_SCALE)
    obs[6] = record[REC_PREV_COMMAND + U_STEER]
    obs[7] = record[REC_PREV_COMMAND + U_TORQUE_FRONT]
    preview_cursor = cursor
    for k in range(int(task[T_N_PREVIEW])):
        kappa = 0.0
        if on_road:
            kappa, _, preview_cursor = centreline_at(profile, s + task[T_PREVIEW + k], preview_cursor)
        obs[N_OBS_FIXED + k] = _clip_unit(kappa / OBS_CURVATURE_SCALE)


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


@njit(cache=True)
def reset_record(record, state, params, task, profile, obs):
    """Start a record at ``state`` (float64[8]: vehicle state and road coordinates;
    the road part is ignored without a road) with zero inputs; fills ``obs``."""
    for k in range(N_STATE_ON_ROAD):
        record[k] = state[k] if profile.shape[1] > 0 or k < N_STATE else 0.0
    for k in range(N_INPUT):
        record[REC_PREV_COMMAND + k] = 0.0
    record[I_STEER] = 0.0
    record[I_TORQUE_F] = 0.0
    record[I_TORQUE_R] = 0.0
    record[I_STEER_R] = 0.0
    record[REC_CURSOR] = 0.0
    record[I_S_DOT] = 0.0
    observe(record, params, task, profile, obs)


@njit(cache=True)
def step_record(record, action, params, task, profile, obs):
    """One control period: validate and apply ``action``, integrate, observe, score.

    Returns (reward, status), status one of the ``STATUS_*`` codes. With an invalid
    (non-finite) action nothing is changed and the status is STATUS_INVALID_ACTION.
    """
    n_action = int(task[T_N_ACTION])
    for k in range(n_action):
        if not math.isfinite(action[k]):
            return 0.0, STATUS_INVALID_ACTION
    # Commands saturate at the box; an action of length 2 drives front steer and
    # front torque only.
    steer_cmd = _clip_unit(action[0])
    torque_cmd = _clip_unit(action[1])
    torque_rear_cmd = 0.0
    steer_rear_cmd = 0.0
    if n_action == N_INPUT:
        torque_rear_cmd = _clip_unit(action[2])
        steer_rear_cmd = _clip_unit(action[3])
    steer = steer_cmd * task[T_MAX_STEER]
    torque_front = torque_cmd * task[T_MAX_TORQUE]
    torque_rear = torque_rear_cmd * task[T_MAX_TORQUE_REAR]
    steer_rear = steer_rear_cmd * task[T_MAX_STEER_REAR]
    previous_steer_cmd = record[REC_PREV_COMMAND + U_STEER]

    dt = task[T_DT]
    held = held_inputs(steer, torque_front, torque_rear, steer_rear, params, int(task[T_TIRE]))
    record[REC_CURSOR] = rk4_advance(record, held, params, int(task[T_TIRE]), int(task[T_SLIP]),
                                     dt, int(task[T_SUBSTEPS]), profile, int(record[REC_CURSOR]))
    record[REC_PREV_COMMAND + U_STEER] = steer_cmd
    record[REC_PREV_COMMAND + U_TORQUE_FRONT] = torque_cmd
    record[REC_PREV_COMMAND + U_TORQUE_REAR] = torque_rear_cmd
    record[REC_PREV_COMMAND + U_STEER_REAR] = steer_rear_cmd
    record[I_STEER] = steer
    record[I_TORQUE_F] = torque_front
    record[I_TORQUE_R] = torque_rear
    record[I_STEER_R] = steer_rear
    s_before = record[I_S]
    observe(record, params, task, profile, obs)

    if profile.shape[1] == 0:
        record[I_S_DOT] = 0.0
        return 0.0, STATUS_RUNNING

    s_dot = (record[I_S] - s_before) / dt
    record[I_S_DOT] = s_dot
    target = task[T_TARGET_SPEED]
    half_lane = task[T_HALF_LANE]
    lateral = record[I_LAT_ERR]
    heading_error = record[I_HEAD_ERR]
    progress = min(max(s_dot / target, 0.0), 1.0)
    centring = math.exp(-(lateral / task[T_LATERAL_SCALE]) ** 2)
    speed_error = (record[S_VX] - target) / task[T_SPEED_SCALE]
    steer_rate = (steer_cmd - previous_steer_cmd) / task[T_STEER_RATE_SCALE]
    reward = (
        progress * centring
        - task[T_W_HEADING] * min(1.0, (heading_error / OBS_HEADING_SCALE) ** 2)
        - task[T_W_SPEED] * min(1.0, speed_error * speed_error)
        - task[T_W_STEER_RATE] * min(1.0, steer_rate * steer_rate)
        - task[T_W_TORQUE] * torque_cmd * torque_cmd
    )

    status = STATUS_RUNNING
    vx = record[S_VX]
    vy = record[S_VY]
    if abs(lateral) > half_lane:
        status = STATUS_OFF_LANE
    elif abs(heading_error) > 0.5 * math.pi or (
        math.hypot(vx, vy) > SPIN_MIN_SPEED and abs(math.atan2(vy, vx)) > task[T_MAX_SIDESLIP]
    ):
        status = STATUS_SPIN_OUT
    elif record[I_S] >= profile[0, profile.shape[1] - 1]:
        status = STATUS_ROAD_END
    return reward, status
