"""The lane-keeping task's block kernels: inputs, observation, reward and
termination on top of :mod:`bicycle_env.vehicle.dynamics`.

One vehicle's mutable data lives in a flat float64 *record* (layout
``layouts.REC``), its vehicle in a parameter row (``params.P``), and the task's
constants in the task array (``layouts.T``, from :meth:`LaneKeepingSpec.task_array`).
The kernels (``step_block``, ``reset_block``, ``observe_block``) take a block of
up to ``block.BLOCK_SIZE`` vehicles at once through a block buffer (see
:mod:`bicycle_env.core.block`), gathering each vehicle's record and parameter row, and
write each vehicle's observation, reward, status and info values (an (N_INFO, n)
array) out. The vector env runs them on blocks of 64
(``run_batch`` of ``envs.vector_env.batch_kernels``); the single env on a block of
one (``run_record`` of ``envs.single_env.single_env_kernels``), so there is one
implementation of the task.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import literally, types
from numba.extending import overload

from ..common.kernels import OVERLOAD_OPTIONS, kernel
from .block import (
    BLOCK_SIZE,
    ROW,
    ROW_PARAMS,
    ROW_STATE,
    advance_vehicle_block,
    held_at,
    held_inputs_block,
    load_state,
    load_vehicles,
    pad_vehicle_slots,
    padded_slot_count,
    vehicle_at,
)
from ..roads.road import fill_knot_headings, random_road_knots
from ..vehicle.distributions import draw_vehicle
from ..vehicle.actuators import (
    N_ACTUATORS,
    N_NOISY,
    draw_episode_actuators,
    draw_episode_noise,
    lag_retention,
    lagged,
    rate_limited,
)
from ..vehicle.dynamics import (
    N_INPUT,
    N_STATE,
    S,
    axle_lateral_forces,
    body_accelerations,
    body_sideslip,
    period_axle_loads,
    resistance_forces,
)
from ..common.episode_rng import counter_normal, next_counter_key, next_uniform, next_uniform_in
from ..vehicle.params import P
from .road_kernels import (
    RD,
    advance_road_block,
    at_or_past_road_end,
    centreline_in,
    centreline_lookup,
    curvature_on,
    knot_interval_at,
    lane_in,
    lap_position,
    literal_road_kind,
    load_centreline_window,
    preview_curvatures_block,
)
from .layouts import (
    ACT,
    ACT_ACTUATORS,
    ACT_NOISE,
    CONTEXT_COLUMNS,
    FEATURE_ACTUATORS,
    FEATURE_CONTEXT,
    FEATURE_FRICTION_PROFILE,
    FEATURE_LOAD_TRANSFER,
    FEATURE_OBSERVATION_NOISE,
    FEATURE_VEHICLE_DRAWS,
    INFO_KEYS,
    N_CONTEXT,
    N_DELAYED,
    N_OBS_FIXED,
    OB,
    OBS_HEADING_SCALE,
    OBS_LATERAL_SPEED_SCALE,
    OBS_SPEED_ERROR_SCALE,
    OBS_SPEED_SCALE,
    OBS_YAW_RATE_SCALE,
    PREVIEW_START,
    RC,
    REC,
    START,
    START_ACTUATORS,
    START_NOISE,
    SPIN_MIN_SPEED,
    START_HEADING_ERROR,
    START_LATERAL_OFFSET,
    START_SPEED_FRACTION,
    STATUS_OFF_LANE,
    STATUS_ROAD_END,
    STATUS_RUNNING,
    STATUS_SPIN_OUT,
    T,
    T_ACTUATOR_BOUNDS,
    T_NOISE_BOUNDS,
)
from ..vehicle.tires import CLOSED_FORM_SHAPE_FACTOR, TIRE_TABLE
from ..common.trig import wrap_angle


@kernel(inline="always")
def _clip_unit(value):
    return min(max(value, -1.0), 1.0)


@kernel(inner=True)
def random_start_state(stream, profile, start_x, start_y, target_speed, state):
    """Fill ``state`` (float64[8], layout dynamics.S) with the randomised start at
    s = 0 of a road whose centreline starts at (start_x, start_y) [m] with the heading
    in ``profile``: lateral offset, heading error and speed drawn from ``stream`` (in
    that order)."""
    random_start_at(stream, 0.0, start_x, start_y, profile[2, 0], target_speed, state)


@kernel(inner=True)
def random_start_at(stream, s, x, y, heading, target_speed, state):
    """:func:`random_start_state` at arc length s [m], where the centreline is at
    (x, y) [m] with ``heading`` [rad]."""
    offset = next_uniform_in(stream, -START_LATERAL_OFFSET, START_LATERAL_OFFSET)
    heading_error = next_uniform_in(stream, -START_HEADING_ERROR, START_HEADING_ERROR)
    speed_factor = 1.0 + next_uniform_in(stream, -START_SPEED_FRACTION, START_SPEED_FRACTION)
    state[S.vx] = target_speed * speed_factor
    state[S.vy] = 0.0
    state[S.yaw_rate] = 0.0
    state[S.yaw] = heading + heading_error
    state[S.x] = x - offset * math.sin(heading)
    state[S.y] = y + offset * math.cos(heading)
    state[S.s] = s
    state[S.lateral_error] = offset


@kernel(inner=True)
def draw_road(stream, roads, i):
    """Vehicle ``i``'s road this episode: one of the RoadStack's roads, uniformly, from
    ``stream`` (roads.road_index[i] is set; returned)."""
    n_roads = roads.profiles.shape[0]
    road_index = roads.road_index
    road_index[i] = min(int(next_uniform(stream) * n_roads), n_roads - 1)
    return road_index[i]


@kernel(inner=True)
def start_on_road(stream, roads, i, target_speed, road_speed, state):
    """Fill ``state`` with vehicle ``i``'s randomised start on its road of the RoadStack
    ``roads``: at s = 0, or (where the road's RD.start_span > 0) at a sample of its
    centreline drawn uniformly in [0, start_span) first; then as random_start_state,
    at ``target_speed`` [m/s] or (``road_speed``) at the road's target speed there."""
    r = roads.road_index[i]
    table = roads.table
    spacing = table[r, RD.sample_spacing]
    k = 0
    if table[r, RD.start_span] > 0.0:
        k = min(int(next_uniform_in(stream, 0.0, table[r, RD.start_span]) / spacing),
                int(table[r, RD.n_samples]) - 1)
    s = k * spacing
    n_knots = roads.n_knots[r]
    heading = centreline_in(roads.profiles, r, n_knots, s, knot_interval_at(roads.profiles, r, n_knots, s))[1]
    speed = target_speed
    if road_speed:
        n_lane = int(table[r, RD.n_lane_knots])
        speed = math.sqrt(lane_in(roads.lanes, r, n_lane, s, knot_interval_at(roads.lanes, r, n_lane, s),
                                  table[r, RD.lap_length])[2])
    random_start_at(stream, s, roads.samples[r, 0, k], roads.samples[r, 1, k], heading, speed, state)


def episode_start(stream, reset_config, task, roads, i, state, on_lane_table):
    """Vehicle ``i``'s start draws into ``state``: on a lane-table road
    (``on_lane_table``, a literal bool) :func:`start_on_road`, else on a generated road
    :func:`random_start_state` (none without a road). Compiled code only: each env
    compiles only the kind of start its roads take."""
    raise TypeError("episode_start is for compiled code")


@overload(episode_start, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _episode_start_of_roads(stream, reset_config, task, roads, i, state, on_lane_table):
    if literal_road_kind(on_lane_table):
        def start_on_lane_table(stream, reset_config, task, roads, i, state, on_lane_table):
            start_on_road(stream, roads, i, task[T.target_speed], task[T.road_speed] != 0.0, state)
        return start_on_lane_table

    def start_on_profile(stream, reset_config, task, roads, i, state, on_lane_table):
        if reset_config[RC.on_road] != 0.0:
            r = roads.road_index[i]
            random_start_state(stream, roads.profiles[r, :, :roads.n_knots[r]], reset_config[RC.start_x],
                               reset_config[RC.start_y], task[T.target_speed], state)
    return start_on_profile


@kernel(inner=True)
def draw_episode(stream, reset_config, task, roads, i, distribution, fields, params, draw_start, on_lane_table,
                 features, state):
    """The draws of vehicle ``i``'s reset from its episode stream, in the one order both
    envs take (the single env as vehicle 0 of a stack of one): the road (a random
    road's knots into ``roads.profiles[i]`` and ``roads.n_knots[i]``, or one of a road
    set into ``roads.road_index[i]``), the vehicle (from ``distribution``, unless empty,
    into ``fields`` and ``params``), the start into ``state`` (:func:`episode_start`,
    unless ``draw_start`` is False: the caller's start stands; without a road the
    caller's nominal one), then the actuators and the noise
    (:func:`start_actuators_and_noise`). ``on_lane_table`` is the task's
    ``lane_table`` flag as a literal bool, ``features`` its kernels' code (a vehicle is
    drawn only with FEATURE_VEHICLE_DRAWS); ``reset_config`` has the layout ``RC``; of
    ``task`` only the target speed, the road-speed flag and the actuator and noise
    bounds are read, which every road's task array shares."""
    literally(on_lane_table)
    literally(features)
    if reset_config[RC.random_road] != 0.0:
        n_knots = roads.n_knots
        profile = roads.profiles[i]
        n_knots[i] = random_road_knots(stream, reset_config[RC.road_length], reset_config[RC.max_curvature],
                                       profile[0], profile[1])
        fill_knot_headings(profile, n_knots[i], 0.0)
    elif reset_config[RC.road_set] != 0.0:
        draw_road(stream, roads, i)
    vehicle_draw_stage(features, stream, distribution, fields, params)
    if draw_start:
        episode_start(stream, reset_config, task, roads, i, state, on_lane_table)
    start_actuators_and_noise(stream, task, state)


@functools.cache
def episode_draw_kernel(on_lane_table: bool, features: int):
    """:func:`draw_episode` for callers in Python (the single env), for a task's
    ``lane_table`` flag and kernel ``features`` code: ``draw(stream, reset_config,
    task, roads, i, distribution, fields, params, draw_start, state)``. Each
    combination is compiled (and cached on disk) on its first use alone; a literal
    flag given from Python would be re-dispatched by numba at every call."""

    @kernel()
    def draw(stream, reset_config, task, roads, i, distribution, fields, params, draw_start, state):
        draw_episode(stream, reset_config, task, roads, i, distribution, fields, params, draw_start, on_lane_table,
                     features, state)
    return draw


@kernel(inner=True)
def start_actuators_and_noise(stream, task, start):
    """The last draws of a reset, into the start state ``start`` (layout layouts.START):
    the episode's actuators (each ranged one of the task's bounds), then the
    observation noise's key, then its ranged deviations."""
    draw_episode_actuators(stream, task[T_ACTUATOR_BOUNDS:T_ACTUATOR_BOUNDS + 2 * N_ACTUATORS],
                           start[START_ACTUATORS:START_ACTUATORS + N_ACTUATORS])
    start[START.noise_key] = next_counter_key(stream)
    draw_episode_noise(stream, task[T_NOISE_BOUNDS:T_NOISE_BOUNDS + 2 * N_NOISY],
                       start[START_NOISE:START_NOISE + N_NOISY])


@kernel(inline="always")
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
# step_block, observe_block and reset_block are compiled without numba's reference
# counting (_nrt=False): they only borrow the arrays their caller holds, and every
# count they would take is an atomic operation on an array's shared header, which the
# threads of a parallel batch would contend for block after block.
# A block of up to BLOCK_SIZE vehicles, records[rows[j]] for slots j < m, is stepped
# (or observed after a reset) phase by phase in a block buffer (see bicycle_env.core.block).
# Scalar work per slot (the record, the road searches, exp) sits in plain loops; the
# arithmetic phases run in loops that LLVM vectorises, specialised on the tire and
# slip models by vehicle_phase/forces_phase. A phase called once per block (scoring,
# the info values, the preview, the road coordinates, the RK4 loop, the held inputs)
# is a function of its own, not inlined: one call per block is nothing beside the
# block's loops, and each kernel compiles faster in smaller pieces, the shared ones
# once (docs/performance.md).

# One compiled copy of each arithmetic phase per model pair: numba.literally makes the
# model codes compile-time constants, so that only their tire and slip-angle forms are
# compiled in (bicycle_env.vehicle.tires.tire_force) and the loops vectorise. They take only the
# buffer and scalars, so each copy compiles once, whatever arrays the env passes.
# Not one advance_vehicle_block(buf, m, tire_fn, slip_fn, ...): numba 0.68 vectorises it, but
# keys its cache on the functions' addresses, so every new process would compile it again.

@kernel(inner=True, error_model="numpy")
def _vehicle_block_of_models(buf, m, tire_model, slip_model, dt, substeps, features):
    literally(tire_model)
    literally(slip_model)
    literally(features)
    axle_loads_stage(features, buf, m, tire_model, slip_model)
    _held_inputs_block_of_model(buf, m, tire_model)
    advance_vehicle_block(buf, m, tire_model, slip_model, dt, substeps)


@kernel(inline="always")
def _any_load_transfer(buf, m):
    # Whether a vehicle of slots 0..m-1 has a CG height (params.load_transfer > 0).
    for j in range(m):
        if buf[ROW.load_transfer + j] != 0.0:
            return True
    return False


@kernel(inner=True, error_model="numpy")
def _axle_loads_block(buf, m, tire_model, slip_model):
    # The axle loads of the period (dynamics.period_axle_loads: from ax under the new
    # inputs at its start) replace the static loads in the parameter rows, which the
    # step gathers afresh from the parameter array. Only blocks with load transfer
    # take it: the others keep their static loads, bit for bit.
    literally(tire_model)
    literally(slip_model)
    for j in range(m):
        fz_front, fz_rear = period_axle_loads(
            buf[ROW.vx + j], buf[ROW.vy + j], buf[ROW.yaw_rate + j], buf[ROW.steer + j],
            buf[ROW.torque_front + j], buf[ROW.torque_rear + j], buf[ROW.steer_rear + j], vehicle_at(buf, j),
            buf[ROW.ax + j], tire_model, slip_model)
        buf[ROW.fz_front + j] = fz_front
        buf[ROW.fz_rear + j] = fz_rear


@kernel(inner=True, error_model="numpy")
def _forces_block_of_models(buf, m, tire_model, slip_model):
    literally(tire_model)
    literally(slip_model)
    for j in range(m):
        held = held_at(buf, j)
        p = vehicle_at(buf, j)
        vx = buf[ROW.vx + j]
        vy = buf[ROW.vy + j]
        r = buf[ROW.yaw_rate + j]
        alpha_f, alpha_r, fy_f, fy_r = axle_lateral_forces(vx, vy, r, held, p, tire_model, slip_model)
        accelerations = body_accelerations(vx, vy, r, held, p, tire_model, slip_model)
        buf[ROW.ay + j] = accelerations[3]
        buf[ROW.ax + j] = accelerations[4]
        drag, rolling = resistance_forces(vx, p)
        buf[ROW.sideslip + j] = body_sideslip(vx, vy)
        buf[ROW.drag_force + j] = drag
        buf[ROW.rolling_resistance_force + j] = rolling
        buf[ROW.alpha_front + j] = alpha_f
        buf[ROW.alpha_rear + j] = alpha_r
        buf[ROW.fy_front + j] = fy_f
        buf[ROW.fy_rear + j] = fy_r


@kernel(inner=True, error_model="numpy")
def _held_inputs_block_of_model(buf, m, tire_model):
    literally(tire_model)
    held_inputs_block(buf, m, tire_model)


@kernel(inline="always")
def _all_closed_form(buf, m):
    # Whether every vehicle of slots 0..m-1 has the shape factor of the closed form.
    for j in range(m):
        if buf[ROW.shape + j] != CLOSED_FORM_SHAPE_FACTOR:
            return False
    return True


def _literal_codes(tire_model, slip_model):
    # The model codes of a phase's call, which the kernels pass as compile-time
    # constants (literally), or TypeError.
    if not (isinstance(tire_model, types.IntegerLiteral) and isinstance(slip_model, types.IntegerLiteral)):
        raise TypeError(f"the phases take literal model codes, got {tire_model} and {slip_model}")
    return tire_model.literal_value, slip_model.literal_value


def vehicle_phase(buf, m, tire_model, slip_model, dt, substeps, features):
    """Held inputs from the steer/torque rows, then the vehicle's RK4 substeps of slots
    0..m-1, in the loops of the tire and slip models (literal ``TIRE_*`` and
    ``SLIP_*`` codes): a block whose vehicles all have B = 2 takes those of the tire's
    closed form (TireModel.closed_form), which give the same bits; the axle loads of
    the period first where the literal ``features`` has FEATURE_LOAD_TRANSFER.
    Compiled code only."""
    raise TypeError("vehicle_phase is for compiled code")


def forces_phase(buf, m, tire_model, slip_model):
    """Slip angles, lateral forces and ay of the vehicle rows of slots 0..m-1, in the
    loops of the models (as vehicle_phase). Compiled code only."""
    raise TypeError("forces_phase is for compiled code")


def _has_feature(features, feature):
    # Whether the literal ``features`` code of a stage's call (layouts.FEATURE_*) has
    # ``feature``, or TypeError.
    if not isinstance(features, types.IntegerLiteral):
        raise TypeError(f"the optional stages take a literal features code, got {features}")
    return bool(features.literal_value & feature)


# The optional stages, each typed on the literal features code: a kernel without the
# feature compiles nothing of its stage but an empty function (which LLVM inlines away),
# one with it runs the stage where its task array asks for it, so that a kernel of more
# features than its task's gives the same bits. One overload each, not one factory over
# (bit, kernel), whose stages would take *args. Each overload's implementation is
# compiled once and called (common.kernels.OVERLOAD_OPTIONS).

def actuation_stage(features, buf, m, rows, actuations, task):
    """The actuators between the commands and the applied inputs (_actuate_block),
    with FEATURE_ACTUATORS. Compiled code only."""
    raise TypeError("actuation_stage is for compiled code")


def road_grip_stage(features, buf, m, task):
    """The friction profile's mu at s (_road_grip_block), with
    FEATURE_FRICTION_PROFILE. Compiled code only."""
    raise TypeError("road_grip_stage is for compiled code")


def noise_stage(features, buf, m, rows, actuations, obs, on_road, lateral_asinh_scale, task):
    """The noisy readings of the observation (_observe_with_noise), with
    FEATURE_OBSERVATION_NOISE. Compiled code only."""
    raise TypeError("noise_stage is for compiled code")


def context_stage(features, buf, m, rows, task, obs):
    """The observation's context entries (_observe_context), with FEATURE_CONTEXT.
    Compiled code only."""
    raise TypeError("context_stage is for compiled code")


def vehicle_draw_stage(features, stream, distribution, fields, params):
    """A reset's vehicle from the distribution ``distribution`` (draw_vehicle; none
    when it is empty), with FEATURE_VEHICLE_DRAWS. Compiled code only."""
    raise TypeError("vehicle_draw_stage is for compiled code")


def axle_loads_stage(features, buf, m, tire_model, slip_model):
    """The period's axle loads of a block with load transfer (_axle_loads_block),
    with FEATURE_LOAD_TRANSFER. Compiled code only."""
    raise TypeError("axle_loads_stage is for compiled code")


@overload(vehicle_draw_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _vehicle_draw_stage(features, stream, distribution, fields, params):
    if not _has_feature(features, FEATURE_VEHICLE_DRAWS):
        return lambda features, stream, distribution, fields, params: None

    def stage(features, stream, distribution, fields, params):
        if distribution.shape[0] > 0:
            draw_vehicle(stream, distribution, fields, params)
    return stage


@overload(axle_loads_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _axle_loads_stage(features, buf, m, tire_model, slip_model):
    if not _has_feature(features, FEATURE_LOAD_TRANSFER):
        return lambda features, buf, m, tire_model, slip_model: None

    def stage(features, buf, m, tire_model, slip_model):
        if _any_load_transfer(buf, m):
            _axle_loads_block(buf, m, tire_model, slip_model)
    return stage


@overload(actuation_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _actuation_stage(features, buf, m, rows, actuations, task):
    if not _has_feature(features, FEATURE_ACTUATORS):
        return lambda features, buf, m, rows, actuations, task: None

    def stage(features, buf, m, rows, actuations, task):
        if task[T.actuated] != 0.0:
            _actuate_block(buf, m, rows, actuations, task)
    return stage


@overload(road_grip_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _road_grip_stage(features, buf, m, task):
    if not _has_feature(features, FEATURE_FRICTION_PROFILE):
        return lambda features, buf, m, task: None

    def stage(features, buf, m, task):
        if task[T.friction_start] != 0.0:
            _road_grip_block(buf, m, task)
    return stage


@overload(noise_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _noise_stage(features, buf, m, rows, actuations, obs, on_road, lateral_asinh_scale, task):
    if not _has_feature(features, FEATURE_OBSERVATION_NOISE):
        return lambda features, buf, m, rows, actuations, obs, on_road, lateral_asinh_scale, task: None

    def stage(features, buf, m, rows, actuations, obs, on_road, lateral_asinh_scale, task):
        if task[T.noisy] != 0.0:
            _observe_with_noise(buf, m, rows, actuations, obs, on_road, lateral_asinh_scale)
    return stage


@overload(context_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _context_stage(features, buf, m, rows, task, obs):
    if not _has_feature(features, FEATURE_CONTEXT):
        return lambda features, buf, m, rows, task, obs: None

    def stage(features, buf, m, rows, task, obs):
        if int(task[T.n_context]) > 0:
            _observe_context(buf, m, rows, task, obs)
    return stage


# Overloads typed on the literal codes: each model pair compiles only its own loops
# (and the closed form's where its tire has one), when a kernel first needs it.

@overload(vehicle_phase, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _vehicle_phase_of_models(buf, m, tire_model, slip_model, dt, substeps, features):
    tire, slip = _literal_codes(tire_model, slip_model)
    # Only the bit the phase reads: the other features' kernels share its copies.
    load_transfer = FEATURE_LOAD_TRANSFER if _has_feature(features, FEATURE_LOAD_TRANSFER) else 0
    closed_form = TIRE_TABLE[tire].closed_form
    if closed_form is None:
        def phase(buf, m, tire_model, slip_model, dt, substeps, features):
            _vehicle_block_of_models(buf, m, tire, slip, dt, substeps, load_transfer)
        return phase

    def phase_with_closed_form(buf, m, tire_model, slip_model, dt, substeps, features):
        if _all_closed_form(buf, m):
            _vehicle_block_of_models(buf, m, closed_form, slip, dt, substeps, load_transfer)
        else:
            _vehicle_block_of_models(buf, m, tire, slip, dt, substeps, load_transfer)
    return phase_with_closed_form


@overload(forces_phase, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _forces_phase_of_models(buf, m, tire_model, slip_model):
    tire, slip = _literal_codes(tire_model, slip_model)
    closed_form = TIRE_TABLE[tire].closed_form
    if closed_form is None:
        def phase(buf, m, tire_model, slip_model):
            _forces_block_of_models(buf, m, tire, slip)
        return phase

    def phase_with_closed_form(buf, m, tire_model, slip_model):
        if _all_closed_form(buf, m):
            _forces_block_of_models(buf, m, closed_form, slip)
        else:
            _forces_block_of_models(buf, m, tire, slip)
    return phase_with_closed_form


@kernel(inline="always")
def _load_record(buf, j, records, i):
    # The vehicle state and road coordinates of records[i] (or of a start state) into slot j.
    load_state(buf, j, records, i)
    buf[ROW.s + j] = records[i, S.s]
    buf[ROW.lateral_error + j] = records[i, S.lateral_error]


@kernel(inner=True, error_model="numpy", _nrt=False)
def observe_block(buf, m, rows, records, actuations, task, roads, cursors, obs, on_lane_table, tire_model, slip_model,
                  features):
    """Observe slots 0..m-1 (after a step or a reset): slip angles, forces and ay
    under the held inputs in the buffer, the centreline and the lane at s (each slot on
    its road of the RoadStack ``roads``) into their rows, and the observation
    ``obs[rows[j]]``. Writes the vehicle, road and command rows back to the records.
    The info values are the buffer's rows of the same names (write_info).
    ``on_lane_table``, ``tire_model``, ``slip_model``, ``features``: the task's kind
    of road (road_kernels.literal_road_kind: its ``lane_table``) and codes, as
    compile-time constants."""
    literally(on_lane_table)
    literally(tire_model)
    literally(slip_model)
    literally(features)
    # On whole vectors of slots, as the step's vehicle phase (block.padded_slot_count):
    # the slots past m hold copies of slot 0's vehicle (block.pad_vehicle_slots).
    forces_phase(buf, padded_slot_count(m), tire_model, slip_model)
    road_index = roads.road_index
    n_knots = roads.n_knots
    road_speed = task[T.road_speed] != 0.0
    on_road = n_knots[road_index[rows[0]]] > 0
    if on_road:
        centreline_lookup(on_lane_table, buf, m, rows, roads, cursors, ROW.s)
        for j in range(m):
            buf[ROW.heading_error + j] = wrap_angle(buf[ROW.yaw + j] - buf[ROW.road_heading + j])
    else:
        for j in range(m):
            buf[ROW.curvature + j] = 0.0
            buf[ROW.road_heading + j] = 0.0
            buf[ROW.heading_error + j] = 0.0
    lateral_asinh_scale = task[T.lateral_asinh_scale]
    lane_stage(on_lane_table, buf, m, rows, task, roads, on_road, road_speed)
    for j in range(m):
        i = np.uint64(rows[j])  # unsigned: numba adds no wraparound test (see write_info)
        vx = buf[ROW.vx + j]
        vy = buf[ROW.vy + j]
        r = buf[ROW.yaw_rate + j]
        s = buf[ROW.s + j]
        lateral = buf[ROW.lateral_error + j]
        heading_error = buf[ROW.heading_error + j]
        for k in range(N_STATE):
            records[i, REC.vx + k] = buf[ROW_STATE + k * BLOCK_SIZE + j]
        records[i, REC.s] = s
        records[i, REC.lateral_error] = lateral
        records[i, REC.prev_steer] = buf[ROW.steer_cmd + j]
        records[i, REC.cursor] = cursors[j]
        records[i, REC.lane_cursor] = buf[ROW.lane_cursor + j]
        records[i, REC.lap] = buf[ROW.lap + j]
        records[i, REC.curvature] = buf[ROW.curvature + j]
        records[i, REC.road_heading] = buf[ROW.road_heading + j]
        records[i, REC.ax] = buf[ROW.ax + j]

        _observe_readings(buf, j, obs, i, vx, vy, r, lateral, heading_error, lateral_asinh_scale)
        obs[i, OB.previous_steer] = buf[ROW.steer_cmd + j]
        obs[i, OB.previous_torque] = buf[ROW.torque_cmd + j]
    _observe_preview(buf, m, rows, task, roads, cursors, obs, on_road, on_lane_table, road_speed)
    noise_stage(features, buf, m, rows, actuations, obs, on_road, lateral_asinh_scale, task)
    context_stage(features, buf, m, rows, task, obs)


@kernel(inner=True, error_model="numpy", _nrt=False)
def _observe_preview(buf, m, rows, task, roads, cursors, obs, on_road, on_lane_table, road_speed):
    # The preview entries: the road's curvature (and with road speeds its target speed)
    # at the preview distances ahead of s. A distance of 0 takes the curvature that
    # observe_block looked up at s (the same lookup from the same cursor, so the same
    # bits). A pass of its own, after the observation's other entries.
    literally(on_lane_table)
    n_preview = int(task[T.n_preview])
    if not on_road:
        for j in range(m):
            for k in range(n_preview):
                obs[rows[j], N_OBS_FIXED + k] = 0.0
        return
    preview_stage(on_lane_table, buf, m, rows, task, roads, cursors, obs, road_speed)
    if task[T.curvature_sqrt] != 0.0:
        for j in range(m):
            for k in range(n_preview):
                scaled = obs[rows[j], N_OBS_FIXED + k]
                obs[rows[j], N_OBS_FIXED + k] = math.copysign(math.sqrt(abs(scaled)), scaled)


# The choices between the two kinds of road (road_kernels.literal_road_kind), each
# typed on the kernel's literal on_lane_table: a kernel compiles the lookups of its own
# kind only (the lane tables' of real roads, or the generated profiles' windows).

def lane_stage(on_lane_table, buf, m, rows, task, roads, on_road, road_speed):
    """The lane's edges and target speed rows of slots 0..m-1: from the lane tables at
    s on roads with lane tables (_lane_from_tables), the task's half lane and target
    speed otherwise. Compiled code only."""
    raise TypeError("lane_stage is for compiled code")


def preview_stage(on_lane_table, buf, m, rows, task, roads, cursors, obs, road_speed):
    """The observation's preview entries of slots 0..m-1 on the kernel's kind of road:
    point by point on lane tables (_preview_on_lane_table), by
    road_kernels.preview_curvatures_block on profiles. Compiled code only."""
    raise TypeError("preview_stage is for compiled code")


def lap_wrap_stage(on_lane_table, buf, m, rows, roads, cursors):
    """The laps of a closed road (_wrap_laps) on roads with lane tables, nothing on
    profiles (which have no laps). Compiled code only."""
    raise TypeError("lap_wrap_stage is for compiled code")


def start_cursors_stage(on_lane_table, buf, m, rows, roads, cursors):
    """A reset's knot cursors at s of slots 0..m-1: by bisection on lane tables (a start
    along a long road), none to find on profiles (s = 0: the cursors stay 0), whose
    lookup window they load (road_kernels.load_centreline_window). Compiled code only."""
    raise TypeError("start_cursors_stage is for compiled code")


@overload(lane_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _lane_stage_of_roads(on_lane_table, buf, m, rows, task, roads, on_road, road_speed):
    if literal_road_kind(on_lane_table):
        def on_lane_tables(on_lane_table, buf, m, rows, task, roads, on_road, road_speed):
            if on_road:
                _lane_from_tables(buf, m, rows, task, roads, road_speed)
            else:
                _constant_lane(buf, m, task)
        return on_lane_tables
    return lambda on_lane_table, buf, m, rows, task, roads, on_road, road_speed: _constant_lane(buf, m, task)


@overload(preview_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _preview_stage_of_roads(on_lane_table, buf, m, rows, task, roads, cursors, obs, road_speed):
    if literal_road_kind(on_lane_table):
        def on_lane_tables(on_lane_table, buf, m, rows, task, roads, cursors, obs, road_speed):
            _preview_on_lane_table(buf, m, rows, task, roads, cursors, obs, road_speed)
        return on_lane_tables

    def on_profiles(on_lane_table, buf, m, rows, task, roads, cursors, obs, road_speed):
        preview_curvatures_block(buf, m, rows, roads, cursors, task, PREVIEW_START, int(task[T.n_preview]),
                                 task[T.curvature_scale], obs, N_OBS_FIXED)
    return on_profiles


@overload(lap_wrap_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _lap_wrap_stage_of_roads(on_lane_table, buf, m, rows, roads, cursors):
    if literal_road_kind(on_lane_table):
        def on_lane_tables(on_lane_table, buf, m, rows, roads, cursors):
            _wrap_laps(buf, m, rows, roads, cursors)
        return on_lane_tables
    return lambda on_lane_table, buf, m, rows, roads, cursors: None


@overload(start_cursors_stage, prefer_literal=True, jit_options=OVERLOAD_OPTIONS)
def _start_cursors_stage_of_roads(on_lane_table, buf, m, rows, roads, cursors):
    if literal_road_kind(on_lane_table):
        def on_lane_tables(on_lane_table, buf, m, rows, roads, cursors):
            for j in range(m):
                r = roads.road_index[rows[j]]
                s = buf[ROW.s + j]
                cursors[j] = knot_interval_at(roads.profiles, r, roads.n_knots[r], s)
                buf[ROW.lane_cursor + j] = knot_interval_at(roads.lanes, r, int(roads.table[r, RD.n_lane_knots]), s)
        return on_lane_tables

    def on_profiles(on_lane_table, buf, m, rows, roads, cursors):
        load_centreline_window(buf, m, rows, roads, cursors)
    return on_profiles


@kernel(inline="always")
def _constant_lane(buf, m, task):
    # The task's half lane on both sides and its target speed (no lane table).
    half_lane = task[T.half_lane]
    target = task[T.target_speed]
    for j in range(m):
        buf[ROW.edge_left + j] = half_lane
        buf[ROW.edge_right + j] = half_lane
        buf[ROW.target_speed + j] = target


@kernel(inline="always")
def _lane_from_tables(buf, m, rows, task, roads, road_speed):
    # The lane's edges at s from each slot's lane table, and its target speed (the
    # table's with road speeds, else the task's); the lane cursors move on.
    target = task[T.target_speed]
    lanes, table, road_index = roads.lanes, roads.table, roads.road_index
    for j in range(m):
        road = road_index[rows[j]]
        left, right, speed_sq, cursor = lane_in(lanes, road, int(table[road, RD.n_lane_knots]),
                                                buf[ROW.s + j], int(buf[ROW.lane_cursor + j]),
                                                table[road, RD.lap_length])
        buf[ROW.edge_left + j] = left
        buf[ROW.edge_right + j] = right
        buf[ROW.lane_cursor + j] = cursor
        buf[ROW.target_speed + j] = math.sqrt(speed_sq) if road_speed else target


@kernel(inline="always")
def _preview_on_lane_table(buf, m, rows, task, roads, cursors, obs, road_speed):
    # A road with a lane table (a closed one wraps): point by point.
    n_preview = int(task[T.n_preview])
    # The stack's arrays named once, outside the loop.
    road_index, profiles, n_knots = roads.road_index, roads.profiles, roads.n_knots
    lanes, table = roads.lanes, roads.table
    for j in range(m):
        i = rows[j]
        s = buf[ROW.s + j]
        preview_cursor = cursors[j]
        road = road_index[i]
        n = n_knots[road]
        lap_length = table[road, RD.lap_length]
        for k in range(n_preview):
            distance = task[PREVIEW_START + k]
            if distance == 0.0:
                kappa = buf[ROW.curvature + j]
            else:
                kappa, preview_cursor = curvature_on(profiles, road, n, s + distance, preview_cursor, lap_length)
            obs[i, N_OBS_FIXED + k] = _clip_unit(kappa / task[T.curvature_scale])
        if road_speed:
            lane_cursor = int(buf[ROW.lane_cursor + j])
            n_lane = int(table[road, RD.n_lane_knots])
            for k in range(n_preview):
                speed_sq, lane_cursor = lane_in(lanes, road, n_lane, s + task[PREVIEW_START + k],
                                                lane_cursor, lap_length)[2:]
                obs[i, N_OBS_FIXED + n_preview + k] = _clip_unit(math.sqrt(speed_sq) / OBS_SPEED_SCALE)


@kernel(inline="always")
def _observe_readings(buf, j, obs, i, vx, vy, r, lateral, heading_error, lateral_asinh_scale):
    # Observation entries 0-5 of slot j's readings (true, or the sensors' noisy ones),
    # scaled as the env's observation table says: the lateral error by the distance to
    # the lane's edge on the vehicle's side (+-1 at the edges; with an asinh scale e0 > 0,
    # asinh(e / e0) / asinh(edge / e0), spec.LATERAL_ERROR_SCALINGS), the speed error
    # from the target speed at s (observe_block puts both in the buffer).
    obs[i, OB.vx] = _clip_unit(vx / OBS_SPEED_SCALE)
    obs[i, OB.vy] = _clip_unit(vy / OBS_LATERAL_SPEED_SCALE)
    obs[i, OB.yaw_rate] = _clip_unit(r / OBS_YAW_RATE_SCALE)
    edge = buf[ROW.edge_left + j] if lateral >= 0.0 else buf[ROW.edge_right + j]
    if lateral_asinh_scale > 0.0:
        obs[i, OB.lateral_error] = _clip_unit(math.asinh(lateral / lateral_asinh_scale)
                                              / math.asinh(edge / lateral_asinh_scale))
    else:
        obs[i, OB.lateral_error] = _clip_unit(lateral / edge)
    obs[i, OB.heading_error] = _clip_unit(heading_error / OBS_HEADING_SCALE)
    obs[i, OB.speed_error] = _clip_unit((vx - buf[ROW.target_speed + j]) / OBS_SPEED_ERROR_SCALE)


@kernel(inner=True)
def _observe_with_noise(buf, m, rows, actuations, obs, on_road, lateral_asinh_scale):
    # Observation entries 0-5 again from the sensors' readings (ObservationNoise): five
    # draws per observation; the road's two only count on a road (without one the
    # lateral and heading errors stay 0). A pass of its own, so that the noiseless loop
    # stays lean.
    for j in range(m):
        i = rows[j]
        key = actuations[i, ACT.noise_key]
        count = actuations[i, ACT.noise_count]
        vx = buf[ROW.vx + j] + actuations[i, ACT.noise_vx] * counter_normal(key, count)
        vy = buf[ROW.vy + j] + actuations[i, ACT.noise_vy] * counter_normal(key, count + 1.0)
        r = buf[ROW.yaw_rate + j] + actuations[i, ACT.noise_yaw_rate] * counter_normal(key, count + 2.0)
        actuations[i, ACT.noise_count] = count + N_NOISY
        lateral = buf[ROW.lateral_error + j]
        heading_error = buf[ROW.heading_error + j]
        if on_road:
            lateral += actuations[i, ACT.noise_lateral_error] * counter_normal(key, count + 3.0)
            heading_error += actuations[i, ACT.noise_heading_error] * counter_normal(key, count + 4.0)
        _observe_readings(buf, j, obs, i, vx, vy, r, lateral, heading_error, lateral_asinh_scale)


@kernel(inner=True, error_model="numpy", _nrt=False)
def _observe_context(buf, m, rows, task, obs):
    # The vehicle context after the preview: each entry's parameter row, centred and
    # scaled (layouts.CONTEXT_RANGES; the centres and inverse half-widths follow the
    # preview distances in the task array).
    n_preview = int(task[T.n_preview])
    centres = PREVIEW_START + n_preview
    # The context is the observation's last N_CONTEXT entries (LaneKeepingSpec's
    # observation space lays it out), whatever previews come before it.
    first = obs.shape[1] - N_CONTEXT
    # The vehicle's mu, not the road's: a friction profile replaces the parameter row's.
    mu_row = ROW.vehicle_mu if task[T.friction_start] != 0.0 else ROW.mu
    for j in range(m):
        i = rows[j]
        for k in range(N_CONTEXT):
            row = mu_row if CONTEXT_COLUMNS[k] == P.mu else ROW_PARAMS + CONTEXT_COLUMNS[k] * BLOCK_SIZE
            value = buf[row + j]
            obs[i, first + k] = _clip_unit((value - task[centres + k]) * task[centres + N_CONTEXT + k])


@kernel(inner=True, error_model="numpy", _nrt=False)
def _score_block(buf, m, rows, task, roads, rewards, status, on_lane_table):
    # The reward's terms (RewardWeights; the penalties each in [-weight, 0]) into their
    # rows, their sum and the outcome, after observe_block (which finds the heading
    # error, the lane edges and the target speed). on_lane_table is the caller's literal
    # road kind, so that a generated road's kernel holds no lap test.
    literally(on_lane_table)
    w_heading = task[T.w_heading]
    w_speed = task[T.w_speed]
    w_steer_rate = task[T.w_steer_rate]
    w_torque = task[T.w_torque]
    inv_heading_scale = 1.0 / task[T.heading_scale]
    inv_speed_scale = 1.0 / task[T.speed_scale]
    inv_steer_rate_scale = 1.0 / task[T.steer_rate_scale]
    for j in range(padded_slot_count(m)):  # on whole vectors: the rows are the buffer's
        heading = buf[ROW.heading_error + j] * inv_heading_scale
        speed_error = (buf[ROW.vx + j] - buf[ROW.target_speed + j]) * inv_speed_scale
        steer_rate = (buf[ROW.steer_cmd + j] - buf[ROW.prev_steer_cmd + j]) * inv_steer_rate_scale
        torque_cmd = buf[ROW.torque_cmd + j]
        buf[ROW.reward_heading + j] = -(w_heading * min(1.0, heading * heading))
        buf[ROW.reward_speed + j] = -(w_speed * min(1.0, speed_error * speed_error))
        buf[ROW.reward_steer_rate + j] = -(w_steer_rate * min(1.0, steer_rate * steer_rate))
        buf[ROW.reward_torque + j] = -(w_torque * torque_cmd * torque_cmd)
    # progress * centring, with progress = clip(ds/dt / v_target, 0, 1), and the outcome.
    lateral_scale = task[T.lateral_scale]
    fine_share = task[T.w_fine_centring]
    fine_scale = task[T.fine_lateral_scale]
    max_sideslip = task[T.max_sideslip]
    slope = task[T.sideslip_slope]
    road_index = roads.road_index
    profiles = roads.profiles
    n_knots = roads.n_knots
    table = roads.table
    for j in range(m):
        i = np.uint64(rows[j])  # unsigned: numba adds no wraparound test (see write_info)
        road = np.uint64(road_index[i])
        lateral = buf[ROW.lateral_error + j]
        progress = min(max(buf[ROW.speed_along_road + j] / buf[ROW.target_speed + j], 0.0), 1.0)
        # Squares as products: numba compiles x ** 2 through a subroutine of its own
        # (the same bits: its loop multiplies 1.0 by x * x).
        coarse = lateral / lateral_scale
        centring = math.exp(-(coarse * coarse))
        if fine_share > 0.0:
            fine = lateral / fine_scale
            centring = (1.0 - fine_share) * centring + fine_share * math.exp(-(fine * fine))
        buf[ROW.reward_progress + j] = progress * centring
        rewards[i] = buf[ROW.reward_progress + j] + (
            buf[ROW.reward_heading + j] + buf[ROW.reward_speed + j] + buf[ROW.reward_steer_rate + j]
            + buf[ROW.reward_torque + j])
        vx = buf[ROW.vx + j]
        vy = buf[ROW.vy + j]
        # A closed road has no end: its episodes end by time.
        closed = on_lane_table and table[road, RD.lap_length] > 0.0
        if lateral > buf[ROW.edge_left + j] or -lateral > buf[ROW.edge_right + j]:
            status[i] = STATUS_OFF_LANE
        elif abs(buf[ROW.heading_error + j]) > 0.5 * math.pi or (
                vx * vx + vy * vy > SPIN_MIN_SPEED * SPIN_MIN_SPEED
                and sideslip_exceeds(vx, vy, max_sideslip, slope)):
            status[i] = STATUS_SPIN_OUT
        elif not closed and at_or_past_road_end(buf, j, profiles, road, n_knots[road], not on_lane_table):
            status[i] = STATUS_ROAD_END
        else:
            status[i] = STATUS_RUNNING


@kernel(inline="always")
def _no_reward(buf, m):
    # The reward terms of a reset, or of a step without a road: all zero.
    for j in range(m):
        buf[ROW.reward_progress + j] = 0.0
        buf[ROW.reward_heading + j] = 0.0
        buf[ROW.reward_speed + j] = 0.0
        buf[ROW.reward_steer_rate + j] = 0.0
        buf[ROW.reward_torque + j] = 0.0


#: The block row of each info value (layouts.INFO_KEYS order): every info key names the
#: row that holds its value.
INFO_ROWS = np.array([getattr(ROW, key) for key in INFO_KEYS], dtype=np.int64)


@kernel(inner=True, error_model="numpy", _nrt=False)
def write_info(buf, m, rows, info):
    """The info values of slots 0..m-1 into columns rows[j] of ``info`` (N_INFO,
    num_envs: each key a contiguous row, so the info dict takes rows, not a transposing
    copy). A step's rows are the block's less its resets, so they come in runs of
    consecutive rows; each run is copied a key at a time, as one contiguous range of
    that key's row, which vectorises (a vehicle's values lie a whole row of the info
    array apart). Its offsets are unsigned, so that numba adds no wraparound test for
    negative indices, which would keep the copy scalar."""
    start = 0
    while start < m:
        end = start + 1
        while end < m and rows[end] == rows[start] + (end - start):
            end += 1
        first_column = np.uint64(rows[start])
        length = np.uint64(end - start)
        for k in range(INFO_ROWS.shape[0]):
            first_slot = np.uint64(INFO_ROWS[k] + start)
            for t in range(length):
                info[k, first_column + t] = buf[first_slot + t]
        start = end


@kernel(inner=True, error_model="numpy", _nrt=False)
def _wrap_laps(buf, m, rows, roads, cursors):
    # s into [0, lap length) on closed roads, counting the laps (both ways: a vehicle
    # that rolls back over the start line loses one).
    road_index = roads.road_index
    table = roads.table
    for j in range(m):
        lap_length = table[road_index[rows[j]], RD.lap_length]
        if lap_length > 0.0:
            s, turns = lap_position(buf[ROW.s + j], lap_length)
            if turns != 0.0:
                buf[ROW.s + j] = s
                buf[ROW.lap + j] = buf[ROW.lap + j] + turns
                cursors[j] = 0
                buf[ROW.lane_cursor + j] = 0.0


@kernel(inline="always")
def _delayed_commands(actuations, i, delay, steer_cmd, torque_cmd, torque_rear_cmd, steer_rear_cmd):
    # The commands given ``delay`` periods ago (Actuators.delay_steps); vehicle i's
    # queue shifts by one and takes these.
    oldest = ACT.delayed_0_steer + (delay - 1) * N_INPUT
    out = (actuations[i, oldest], actuations[i, oldest + 1], actuations[i, oldest + 2], actuations[i, oldest + 3])
    for k in range((delay - 1) * N_INPUT - 1, -1, -1):
        actuations[i, ACT.delayed_0_steer + N_INPUT + k] = actuations[i, ACT.delayed_0_steer + k]
    actuations[i, ACT.delayed_0_steer] = steer_cmd
    actuations[i, ACT.delayed_0_steer + 1] = torque_cmd
    actuations[i, ACT.delayed_0_steer + 2] = torque_rear_cmd
    actuations[i, ACT.delayed_0_steer + 3] = steer_rear_cmd
    return out


@kernel(inner=True)
def _road_grip_block(buf, m, task):
    # The friction profile's mu at each slot's s replaces its vehicle's mu row (a NaN
    # interval keeps the vehicle's), held for the period: the block's rows are
    # gathered afresh from the parameter array every step, which keeps the vehicle's
    # own. A pass of its own, so that the loops without a profile stay lean.
    n_edges = int(task[T.n_friction_edges])
    edges = int(task[T.friction_start])
    values = edges + n_edges
    for j in range(m):
        buf[ROW.vehicle_mu + j] = buf[ROW.mu + j]
        s = buf[ROW.s + j]
        k = 0
        while k < n_edges and task[edges + k] <= s:  # the interval: edges[k-1] <= s < edges[k]
            k += 1
        mu = task[values + k]
        if not math.isnan(mu):
            buf[ROW.mu + j] = mu


@kernel(inner=True)
def _actuate_block(buf, m, rows, actuations, task):
    # The actuators (bicycle_env.vehicle.actuators) between the commands and the applied
    # inputs: delay, then lag, then the steer rate limit, from the record's applied
    # inputs, which take the new ones; each vehicle's actuators are its episode's (the
    # record's). A pass of its own, so that the ideal actuators' loop stays lean.
    dt = task[T.dt]
    for j in range(m):
        i = rows[j]
        delay = int(actuations[i, ACT.delay_steps])
        steer_retention = actuations[i, ACT.steer_retention]
        torque_retention = actuations[i, ACT.torque_retention]
        max_steer_change = actuations[i, ACT.steer_rate_limit] * dt
        steer_cmd = buf[ROW.steer_cmd + j]
        torque_cmd = buf[ROW.torque_cmd + j]
        torque_rear_cmd = buf[ROW.torque_rear_cmd + j]
        steer_rear_cmd = buf[ROW.steer_rear_cmd + j]
        if delay > 0:
            steer_cmd, torque_cmd, torque_rear_cmd, steer_rear_cmd = _delayed_commands(
                actuations, i, delay, steer_cmd, torque_cmd, torque_rear_cmd, steer_rear_cmd)
        steer = actuations[i, ACT.applied_steer]
        steer_rear = actuations[i, ACT.applied_steer_rear]
        steer = rate_limited(steer, lagged(steer, steer_cmd * task[T.max_steer], steer_retention),
                             max_steer_change)
        steer_rear = rate_limited(steer_rear, lagged(steer_rear, steer_rear_cmd * task[T.max_steer_rear],
                                                     steer_retention), max_steer_change)
        torque_front = lagged(actuations[i, ACT.applied_torque_front], torque_cmd * task[T.max_torque], torque_retention)
        torque_rear = lagged(actuations[i, ACT.applied_torque_rear], torque_rear_cmd * task[T.max_torque_rear],
                             torque_retention)
        buf[ROW.steer + j] = steer
        buf[ROW.steer_rear + j] = steer_rear
        buf[ROW.torque_front + j] = torque_front
        buf[ROW.torque_rear + j] = torque_rear
        actuations[i, ACT.applied_steer] = steer
        actuations[i, ACT.applied_torque_front] = torque_front
        actuations[i, ACT.applied_torque_rear] = torque_rear
        actuations[i, ACT.applied_steer_rear] = steer_rear


@kernel(inner=True, error_model="numpy", _nrt=False)
def step_block(buf, m, rows, records, actuations, params, actions, task, roads, cursors, obs, rewards, status,
               info, on_lane_table, tire_model, slip_model, features):
    """One control period for the vehicles records[rows[j]], j < m, each driving the
    vehicle params[rows[j]] (a row of the (n, N_PARAMS) parameter array, or its only
    row: a batch whose vehicles are all one passes that one; finite actions: the
    caller checks) on its road of the RoadStack ``roads``: apply
    actions[rows[j]], integrate, observe, score; their reward and STATUS_* code go to
    rewards[rows[j]] and status[rows[j]]. On a closed road s wraps at the lap length
    and the record's ``lap`` counts the laps. ``on_lane_table``, ``tire_model``,
    ``slip_model``, ``features``: the task's kind of road (its ``lane_table``:
    road_kernels.literal_road_kind), ``TIRE_*`` and ``SLIP_*`` codes and its
    layouts.FEATURE_* bits, which the caller passes as compile-time constants
    (literally), so that a kernel holds the lookups of its own roads and the loops of
    its own models and optional stages only."""
    literally(on_lane_table)
    literally(tire_model)
    literally(slip_model)
    literally(features)
    n_action = int(task[T.n_action])
    max_steer = task[T.max_steer]
    max_torque = task[T.max_torque]
    max_torque_rear = task[T.max_torque_rear]
    max_steer_rear = task[T.max_steer_rear]
    load_vehicles(buf, m, rows, params)
    for j in range(m):
        i = np.uint64(rows[j])  # unsigned: numba adds no wraparound test (see write_info)
        _load_record(buf, j, records, i)
        cursors[j] = int(records[i, REC.cursor])
        buf[ROW.lane_cursor + j] = records[i, REC.lane_cursor]
        buf[ROW.lap + j] = records[i, REC.lap]
        buf[ROW.curvature + j] = records[i, REC.curvature]
        buf[ROW.road_heading + j] = records[i, REC.road_heading]
        buf[ROW.s_before + j] = records[i, REC.s]
        buf[ROW.prev_steer_cmd + j] = records[i, REC.prev_steer]
        buf[ROW.ax + j] = records[i, REC.ax]
        # Commands saturate at the box; an action of length 2 drives front steer and
        # front torque only.
        steer_cmd = _clip_unit(actions[i, 0])
        torque_cmd = _clip_unit(actions[i, 1])
        torque_rear_cmd = 0.0
        steer_rear_cmd = 0.0
        if n_action == N_INPUT:
            torque_rear_cmd = _clip_unit(actions[i, 2])
            steer_rear_cmd = _clip_unit(actions[i, 3])
        buf[ROW.steer_cmd + j] = steer_cmd
        buf[ROW.torque_cmd + j] = torque_cmd
        buf[ROW.torque_rear_cmd + j] = torque_rear_cmd
        buf[ROW.steer_rear_cmd + j] = steer_rear_cmd
        buf[ROW.steer + j] = steer_cmd * max_steer
        buf[ROW.torque_front + j] = torque_cmd * max_torque
        buf[ROW.torque_rear + j] = torque_rear_cmd * max_torque_rear
        buf[ROW.steer_rear + j] = steer_rear_cmd * max_steer_rear
    actuation_stage(features, buf, m, rows, actuations, task)
    road_grip_stage(features, buf, m, task)

    dt = task[T.dt]
    padded = padded_slot_count(m)
    pad_vehicle_slots(buf, m, padded)
    vehicle_phase(buf, padded, tire_model, slip_model, dt, int(task[T.substeps]), features)
    on_road = roads.n_knots[roads.road_index[rows[0]]] > 0
    if on_road:
        advance_road_block(buf, m, rows, roads, cursors, dt, on_lane_table)
    for j in range(m):
        buf[ROW.speed_along_road + j] = (buf[ROW.s + j] - buf[ROW.s_before + j]) / dt if on_road else 0.0
    if on_road:
        lap_wrap_stage(on_lane_table, buf, m, rows, roads, cursors)
    observe_block(buf, m, rows, records, actuations, task, roads, cursors, obs, on_lane_table, tire_model, slip_model,
                  features)
    if on_road:
        _score_block(buf, m, rows, task, roads, rewards, status, on_lane_table)
    else:
        _no_reward(buf, m)
        for j in range(m):
            rewards[rows[j]] = 0.0
            status[rows[j]] = STATUS_RUNNING
    write_info(buf, m, rows, info)


@kernel(inner=True, error_model="numpy", _nrt=False)
def reset_block(buf, m, rows, records, actuations, params, states, task, roads, cursors, obs, info, on_lane_table,
                tire_model, slip_model, features):
    """Start the vehicles records[rows[j]], j < m, at states[j] (float64[START_SIZE],
    layout layouts.START: vehicle state and road coordinates, the road part ignored
    without a road; applied inputs; noise key; the episode's actuators and noise
    deviations) with zero commands (and, with actuators, an empty delay
    queue) and no laps, each driving the vehicle params[rows[j]] (or params' only row,
    as step_block) on its road of the RoadStack ``roads``, and observe them (the
    road kind, model and features codes as step_block's)."""
    literally(on_lane_table)
    literally(tire_model)
    literally(slip_model)
    literally(features)
    on_road = roads.n_knots[roads.road_index[rows[0]]] > 0
    actuated = task[T.actuated] != 0.0
    load_vehicles(buf, m, rows, params)
    for j in range(m):
        i = rows[j]
        _load_record(buf, j, states, j)  # a start state has the record's first 8 entries
        if not on_road:
            buf[ROW.s + j] = 0.0
            buf[ROW.lateral_error + j] = 0.0
        cursors[j] = 0
        for row in (ROW.steer_cmd, ROW.torque_cmd, ROW.torque_rear_cmd, ROW.steer_rear_cmd, ROW.speed_along_road,
                    ROW.lane_cursor, ROW.lap):
            buf[row + j] = 0.0
        buf[ROW.steer + j] = states[j, START.applied_steer]
        buf[ROW.torque_front + j] = states[j, START.applied_torque_front]
        buf[ROW.torque_rear + j] = states[j, START.applied_torque_rear]
        buf[ROW.steer_rear + j] = states[j, START.applied_steer_rear]
        actuations[i, ACT.applied_steer] = states[j, START.applied_steer]
        actuations[i, ACT.applied_torque_front] = states[j, START.applied_torque_front]
        actuations[i, ACT.applied_torque_rear] = states[j, START.applied_torque_rear]
        actuations[i, ACT.applied_steer_rear] = states[j, START.applied_steer_rear]
        if actuated:  # the queue is read only with actuators (_actuate_block)
            for k in range(ACT.delayed_0_steer, ACT.delayed_0_steer + N_DELAYED):
                actuations[i, k] = 0.0
        actuations[i, ACT.noise_key] = states[j, START.noise_key]
        actuations[i, ACT.noise_count] = 0.0
        for k in range(N_ACTUATORS):
            actuations[i, ACT_ACTUATORS + k] = states[j, START_ACTUATORS + k]
        actuations[i, ACT.steer_retention] = lag_retention(states[j, START.steer_lag], task[T.dt])
        actuations[i, ACT.torque_retention] = lag_retention(states[j, START.torque_lag], task[T.dt])
        for k in range(N_NOISY):
            actuations[i, ACT_NOISE + k] = states[j, START_NOISE + k]
    if on_road:
        start_cursors_stage(on_lane_table, buf, m, rows, roads, cursors)
    road_grip_stage(features, buf, m, task)
    _no_reward(buf, m)
    padded = padded_slot_count(m)
    pad_vehicle_slots(buf, m, padded)
    _held_inputs_block_of_model(buf, padded, tire_model)
    observe_block(buf, m, rows, records, actuations, task, roads, cursors, obs, on_lane_table, tire_model, slip_model,
                  features)
    write_info(buf, m, rows, info)
