"""The flat layouts the compiled core reads, each a tuple of names
(:func:`bicycle_env.common.layout.index_of`): a vehicle's record (``REC``), its
actuation row (``ACT``), a start state (``START``), the info values (``INFO_KEYS``,
``I``), the step's outcomes, the observation's scales and context entries, the task
array (``T``) and the reset configuration (``RC``). The task's public, validated
description that fills them is :class:`bicycle_env.envs.spec.LaneKeepingSpec`.
"""

from __future__ import annotations

from ..common.layout import index_of
from ..vehicle.actuators import ACTUATOR_NAMES, MAX_DELAY_STEPS, NOISY_QUANTITIES
from ..vehicle.dynamics import INPUT_NAMES, ROAD_COORDINATE_NAMES, STATE_NAMES
from ..vehicle.params import P

# --- the record -------------------------------------------------------------
#: One vehicle's mutable data between steps: its state and road coordinates, the
#: previous normalised steer command (the steer-rate penalty's; no term reads the
#: other commands' previous values, so the record, which every step reads and writes,
#: does not keep them), the road-profile cursor (the knot interval of the last
#: lookup, as a float), the lane table's cursor, the laps, and the centreline at s.
#: The info values of the last step or reset are not kept here: the kernels write them
#: to a separate info array.
RECORD_NAMES = (STATE_NAMES + ROAD_COORDINATE_NAMES + ("prev_steer",)
                + ("cursor",)
                # the lane table's cursor (as "cursor", for RoadStack.lanes) and the laps
                # completed on a closed road (s wraps at the lap length)
                + ("lane_cursor", "lap")
                # the centreline's curvature [1/m] and heading [rad] at s, as the last
                # observation looked them up: the first stage of the next step's road
                # RK4 (road_kernels.advance_road_block) starts from them
                + ("curvature", "road_heading")
                # the body longitudinal acceleration [m/s^2] the last observation found,
                # which the next step's axle loads follow (dynamics.axle_loads)
                + ("ax",))
REC = index_of(RECORD_NAMES, "RecordIndex")
RECORD_SIZE = len(RECORD_NAMES)

#: A vehicle's actuator and sensor state (bicycle_env.actuators), beside its record:
#: the applied inputs [rad, N m], the observation noise's key and draw count, the
#: episode's actuators (ACTUATOR_NAMES: rate limit [rad/s], lags [s], delay [periods],
#: drawn at the reset when ranged) with their lags' retention per period,
#: exp(-dt / lag), the episode's sensor noise deviations (NOISE_DEVIATION_NAMES, SI;
#: drawn at the reset when ranged), and last the MAX_DELAY_STEPS normalised commands
#: of the delay queue (``delayed_0_*`` the latest), which only a task with actuators
#: reads, so that a reset without them writes the first lines of the row alone. Kept
#: out of the record, which every step reads and writes, because only a step with
#: actuators or noise on reads it: the records of a batch must fit a core's L2 cache
#: (measured: see docs/performance.md).
APPLIED_INPUT_NAMES = tuple("applied_" + name for name in INPUT_NAMES)
NOISE_DEVIATION_NAMES = tuple("noise_" + name for name in NOISY_QUANTITIES)
DELAY_QUEUE_NAMES = tuple(f"delayed_{k}_{name}" for k in range(MAX_DELAY_STEPS) for name in INPUT_NAMES)
ACTUATION_NAMES = (APPLIED_INPUT_NAMES + ("noise_key", "noise_count") + ACTUATOR_NAMES
                   + ("steer_retention", "torque_retention") + NOISE_DEVIATION_NAMES + DELAY_QUEUE_NAMES)
ACT = index_of(ACTUATION_NAMES, "ActuationIndex")
N_DELAYED = len(DELAY_QUEUE_NAMES)
ACTUATION_SIZE = len(ACTUATION_NAMES)
#: A start state, what a reset starts a record from: the vehicle state and road
#: coordinates, the actuators' applied inputs, the observation noise's key, the
#: episode's actuators and its sensor noise deviations.
START_NAMES = (STATE_NAMES + ROAD_COORDINATE_NAMES + APPLIED_INPUT_NAMES + ("noise_key",) + ACTUATOR_NAMES
               + NOISE_DEVIATION_NAMES)
START = index_of(START_NAMES, "StartIndex")
START_SIZE = len(START_NAMES)

#: The terms of the reward (RewardWeights), each as it enters the sum: the progress
#: term (>= 0) and the four penalties (<= 0). They add up to the step's reward.
REWARD_TERMS = ("reward_progress", "reward_heading", "reward_speed", "reward_steer_rate",
                "reward_torque")
#: ``info`` keys, in the row order of the kernels' info array (N_INFO, n_vehicles),
#: all float [SI]. ``s`` is the arc length along the centreline [m] (in [0, lap
#: length) on a closed road); ``speed_along_road`` its rate over the last step [m/s];
#: ``lap`` the laps completed on a closed road (0 on an open one); ``mu`` the friction
#: coefficient the tires had this step (the vehicle's, or a friction profile's at s);
#: ``sideslip`` the body sideslip atan2(vy, vx) [rad]; ``drag_force`` and
#: ``rolling_resistance_force`` the resistances along body x against vx [N]
#: (dynamics.resistance_forces; 0 without them); ``fz_front`` and ``fz_rear`` the
#: axle loads the tires had this step [N] (the static loads, or with a CG height those
#: of the step's own longitudinal acceleration: dynamics.period_axle_loads). Every key
#: costs the single env's step a numpy scalar and a dict entry, so info_keys= can drop them.
INFO_KEYS = (
    STATE_NAMES
    + ("ay", "alpha_front", "alpha_rear", "fy_front", "fy_rear", "sideslip", "drag_force",
       "rolling_resistance_force", "fz_front", "fz_rear")
    + INPUT_NAMES
    + ("lateral_error", "heading_error", "curvature", "target_speed", "s", "speed_along_road")
    + REWARD_TERMS
    + ("lap", "mu")
)
I = index_of(INFO_KEYS, "InfoIndex")  # noqa: E741  (the info layout, as S, U, P, T)
N_INFO = len(INFO_KEYS)


def info_rows(keys) -> tuple[int, ...]:
    """The rows of the info array (layout ``I``) that hold ``keys``, in their order."""
    return tuple(getattr(I, key) for key in keys)

# --- outcomes of a step -----------------------------------------------------
STATUS_INVALID_ACTION = -1
STATUS_RUNNING = 0
STATUS_OFF_LANE = 1
STATUS_SPIN_OUT = 2
STATUS_ROAD_END = 3
#: The reason of each non-negative status, indexed by ``info["termination_code"]``
#: (and ``info["termination_reason"]`` of an env made with ``numeric_info=False``).
TERMINATION_REASONS = ("", "off_lane", "spin_out", "road_end")


# --- observation ------------------------------------------------------------
# Each entry is a physical quantity divided by its scale and clipped to [-1, 1].
OBS_SPEED_SCALE = 40.0          # m/s, for vx
OBS_LATERAL_SPEED_SCALE = 5.0   # m/s, for vy
OBS_YAW_RATE_SCALE = 1.0        # rad/s
OBS_HEADING_SCALE = 0.5         # rad, for the heading error
OBS_SPEED_ERROR_SCALE = 10.0    # m/s, for vx - target speed
OBS_CURVATURE_SCALE = 0.02      # 1/m (a 50 m radius)
#: The observation's fixed entries, in order (the env docstring's table): the speeds,
#: yaw rate, lateral, heading and speed errors, then the previous steer and front
#: torque commands. The previews and the context follow (``observation_structure``).
OBSERVATION_NAMES = ("vx", "vy", "yaw_rate", "lateral_error", "heading_error", "speed_error",
                     "previous_steer", "previous_torque")
OB = index_of(OBSERVATION_NAMES, "ObservationIndex")
N_OBS_FIXED = len(OBSERVATION_NAMES)  # entries before the curvature preview

#: The vehicle context (``context_obs=True``): these ``VehicleParams`` fields, after the
#: curvature preview, each mapped linearly from its reference range [low, high] here
#: onto [-1, 1] (low -> -1, high -> +1) and clipped. The ranges are fixed, not the
#: distribution's, so that an entry means the same value whatever the env draws (a
#: policy trained on one distribution reads another's, or a fixed vehicle's,
#: correctly); they hold every preset of ``bicycle_env.vehicle.presets`` and the mu presets.
CONTEXT_RANGES = {
    "mass": (500.0, 20000.0),                           # kg
    "yaw_inertia": (500.0, 200000.0),                   # kg m^2
    "a": (0.5, 4.0),                                    # m
    "b": (0.5, 4.0),                                    # m
    "cornering_stiffness_front": (20000.0, 300000.0),   # N/rad
    "cornering_stiffness_rear": (20000.0, 300000.0),    # N/rad
    "wheel_radius_front": (0.2, 0.6),                   # m
    "wheel_radius_rear": (0.2, 0.6),                    # m
    "mu": (0.0, 1.5),                                   # -
    "shape_factor": (0.0, 2.0),                         # -
    "slip_speed_floor": (0.0, 5.0),                     # m/s
}
CONTEXT_NAMES = tuple(CONTEXT_RANGES)
N_CONTEXT = len(CONTEXT_NAMES)
#: The parameter-row column (``params.P``) of each context entry.
_FIELD_COLUMNS = {"cornering_stiffness_front": "c_front", "cornering_stiffness_rear": "c_rear",
                  "wheel_radius_front": "radius_front", "wheel_radius_rear": "radius_rear",
                  "shape_factor": "shape"}
CONTEXT_COLUMNS = tuple(getattr(P, _FIELD_COLUMNS.get(name, name)) for name in CONTEXT_NAMES)

# Start-state randomisation on a road (uniform, half-widths).
START_LATERAL_OFFSET = 0.3      # m
START_HEADING_ERROR = 0.03      # rad
START_SPEED_FRACTION = 0.1      # of the target speed

#: Spin-out: body sideslip atan2(vy, vx) beyond the task's ``max_sideslip`` [rad] while
#: faster than SPIN_MIN_SPEED, or heading error beyond pi/2.
SPIN_MIN_SPEED = 2.0            # m/s; below it the sideslip angle is ill-conditioned


# --- the task array ---------------------------------------------------------
#: The task constants the kernels read, ``task[T.<name>]``; the preview distances [m]
#: follow from ``PREVIEW_START``. Codes (tire, slip, n_action, n_preview) are stored
#: as floats.
TASK_NAMES = (
    "dt", "substeps", "tire", "slip", "max_steer", "max_torque", "max_torque_rear",
    "max_steer_rear", "target_speed", "half_lane", "max_sideslip", "sideslip_slope",
    "w_heading", "w_speed", "w_steer_rate", "w_torque", "lateral_scale", "heading_scale",
    "speed_scale", "steer_rate_scale", "n_action", "n_preview",
    # 1 where the roads are a RoadStack's lane table and lap data (a given Road or road
    # set, a road target speed, random starts), 0 for the generated and named roads
    # (the half lane is then the boundary); 1 where the target speed is the road's
    "lane_table", "road_speed",
    "n_context",
    # the actuators (1.0 when any is on), then the (low, high) bounds of each of
    # ACTUATOR_NAMES (equal when fixed)
    "actuated",
    *(f"{name}_{end}" for name in ACTUATOR_NAMES for end in ("low", "high")),
    # the observation noise (1.0 when on) and the (low, high) bounds of each of its
    # deviations (ObservationNoise, NOISE_DEVIATION_NAMES) [SI]
    "noisy", *(f"{name}_{end}" for name in NOISE_DEVIATION_NAMES for end in ("low", "high")),
    # the friction profile (FrictionProfile.as_arrays): its edge count n, and where in
    # the task array its n edges [m], then its n + 1 mu values, start (0: no profile;
    # a NaN mu: the vehicle's own there)
    "n_friction_edges", "friction_start",
    # the curvature preview's scale (the curvature read as +-1) [1/m], and 1 where the
    # entry is the signed square root of the scaled curvature (curvature_scaling)
    "curvature_scale", "curvature_sqrt",
    # the lateral error entry's e0 [m] (lateral_error_scaling "asinh"), 0 for e / edge
    "lateral_asinh_scale",
    # the reward's narrow centring Gaussian: its share, its scale [m] (RewardWeights)
    "w_fine_centring", "fine_lateral_scale",
)
T = index_of(TASK_NAMES, "TaskIndex")
#: Where the actuators (ACTUATOR_NAMES, in order) and the sensor noise deviations
#: (NOISE_DEVIATION_NAMES) start in the actuation row, the start state and the task
#: array's bounds: the kernels loop over them by these offsets, never by a name.
ACT_ACTUATORS = getattr(ACT, ACTUATOR_NAMES[0])
START_ACTUATORS = getattr(START, ACTUATOR_NAMES[0])
T_ACTUATOR_BOUNDS = getattr(T, ACTUATOR_NAMES[0] + "_low")
ACT_NOISE = getattr(ACT, NOISE_DEVIATION_NAMES[0])
START_NOISE = getattr(START, NOISE_DEVIATION_NAMES[0])
T_NOISE_BOUNDS = getattr(T, NOISE_DEVIATION_NAMES[0] + "_low")
#: The preview distances follow the names; after them, per context entry (CONTEXT_NAMES)
#: its centre and inverse half-width (2 N_CONTEXT values, centres first); then the
#: friction profile's edges and mu values (at ``T.friction_start``).
PREVIEW_START = len(TASK_NAMES)

# --- the kernels' optional stages ------------------------------------------
#: Bits of the kernels' ``features`` code: which optional stages a task has. Like the
#: tire and slip codes it is a compile-time constant (numba.literally), so that a
#: kernel compiles the stages of its own task only: an env without actuators, a
#: friction profile, observation noise, context entries, load transfer or a vehicle
#: distribution does not compile their loops, the largest parts of a cold compile
#: that a default env never runs (docs/performance.md, Cold compile).
#: ``LaneKeepingSpec.kernel_features`` gives a task's code; the stages still read
#: their settings from the task array and the vehicle rows, so that a kernel of more
#: features than its task's gives the same bits.
FEATURE_ACTUATORS = 1  # any actuator not ideal (task "actuated")
FEATURE_FRICTION_PROFILE = 2  # mu along the road (task "friction_start" > 0)
FEATURE_OBSERVATION_NOISE = 4  # noisy observations (task "noisy")
FEATURE_CONTEXT = 8  # context entries at the observation's end (task "n_context" > 0)
FEATURE_LOAD_TRANSFER = 16  # a vehicle with a CG height may drive (its parameter row's "load_transfer")
FEATURE_VEHICLE_DRAWS = 32  # each reset draws its vehicle from a distribution
#: Every feature: the code of a kernel that can run any task.
ALL_FEATURES = (FEATURE_ACTUATORS | FEATURE_FRICTION_PROFILE | FEATURE_OBSERVATION_NOISE | FEATURE_CONTEXT
                | FEATURE_LOAD_TRANSFER | FEATURE_VEHICLE_DRAWS)


#: What a reset needs besides the task array: the road's start point [m], whether
#: roads are random and whether there is one (0 or 1), the random roads' length [m]
#: and their largest curvature [1/m]; ``reset_config[RC.<name>]``.
RESET_NAMES = ("start_x", "start_y", "random_road", "on_road", "road_length", "max_curvature",
               # 1: each reset draws the episode's road from the set (road=[...])
               "road_set")
RC = index_of(RESET_NAMES, "ResetIndex")


