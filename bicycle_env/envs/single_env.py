"""The Gymnasium env: a planar bicycle-model vehicle on a lane-keeping task."""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple, Sequence

import gymnasium as gym
import numpy as np

from ..common.kernels import kernel
from ..core.block import BUFFER_SIZE
from ..vehicle.actuators import N_ACTUATORS, N_NOISY, Actuators, ObservationNoise
from ..common.compile_notice import announce_cold_compile
from ..vehicle.distributions import VehicleDistribution
from ..vehicle.dynamics import INPUT_NAMES, N_STATE, S, STATE_NAMES
from ..common.episode_rng import draw_episode_key, new_stream
from ..vehicle.friction import FrictionProfile
from ..core.lane_keeping import episode_draw_kernel, reset_block, step_block
from ..vehicle.params import GRAVITY, N_FIELDS, N_PARAMS, VehicleParams
from ..roads.road import DEFAULT_LANE_WIDTH, Road
from ..core.road_kernels import RoadStack
from ..roads.speed_profile import SpeedLimits
from .rendering import TopDownRenderer
from .spec import (
    DEFAULT_MAX_SIDESLIP,
    DEFAULT_PREVIEW_DISTANCES,
    DEFAULT_ROAD_LENGTH,
    INPUT_LIMIT_ATTRIBUTES,
    LaneKeepingSpec,
    check_info_keys,
    check_reset_options,
    check_numeric_info,
    RewardWeights,
    vehicle_features,
)
from ..core.layouts import (
    ALL_FEATURES,
    INFO_KEYS,
    N_INFO,
    ACT_ACTUATORS,
    ACT_NOISE,
    ACTUATION_SIZE,
    RECORD_SIZE,
    START,
    START_SIZE,
    STATUS_INVALID_ACTION,
    STATUS_RUNNING,
    TERMINATION_REASONS,
    I,
    T,
    info_rows,
)


_FLOAT64 = np.dtype(np.float64)
#: The keys ``reset(options=...)`` takes.
RESET_OPTIONS = ("state", "params")


class BicyclePlanarEnv(gym.Env):
    """
    ## Description

    A planar single-track ("bicycle") vehicle, driven by steer angle and wheel torque,
    that has to keep its lane at a target speed on a generated road, or on a real one
    (an OpenDRIVE lane or a race circuit, :class:`Road`). The dynamics are
    the report's (Vehicle Dynamics I, 2017) with its sign typo corrected: a rigid
    body with longitudinal, lateral and yaw degrees of freedom, axle forces from
    linear or the report's nonlinear tires, integrated with fixed-step RK4 (see
    :mod:`bicycle_env.vehicle.dynamics` for the equations and the low-speed scheme). With
    ``road=None`` it is the report's open-loop vehicle: no lane, reward 0, never
    terminated.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, scaled linearly; values outside the box saturate.
    NaN, infinite or wrongly shaped actions raise ``ValueError`` and change nothing.

    | Num | Action                         | Scaled to                  | Unit |
    |-----|--------------------------------|----------------------------|------|
    | 0   | front steer angle command      | +-``max_steer`` (0.3)      | rad  |
    | 1   | front wheel torque command     | +-``max_torque`` (2500)    | N m  |

    With ``full_inputs=True`` the action is ``Box(-1, 1, (4,), float32)``:

    | Num | Action                         | Scaled to                      | Unit |
    |-----|--------------------------------|--------------------------------|------|
    | 0   | front steer angle command      | +-``max_steer`` (0.3)          | rad  |
    | 1   | front wheel torque command     | +-``max_torque`` (2500)        | N m  |
    | 2   | rear wheel torque command      | +-``max_torque_rear`` (2500)   | N m  |
    | 3   | rear steer angle command       | +-``max_steer_rear`` (0.1)     | rad  |

    Torque is at the wheel: negative torque brakes, and reverses from standstill.
    With the nonlinear tire the drive force Q / R is limited to +-mu Fz.

    ## Observation Space

    ``Box(-1, 1, (8 + n_preview,), float32)`` (``8 + 2 n_preview`` with
    ``target_speed="road"``), computed from the state *after* the step (no lag). Each
    entry is a quantity divided by a scale and clipped.

    | Num   | Name (``observation_structure``) | Observation                          | Scale      |
    |-------|------------------------|------------------------------------------------|------------|
    | 0     | ``vx``                 | longitudinal speed Vx                          | 40 m/s     |
    | 1     | ``vy``                 | lateral speed Vy                               | 5 m/s      |
    | 2     | ``yaw_rate``           | yaw rate r                                     | 1 rad/s    |
    | 3     | ``lateral_error``      | lateral error (+ left of the centreline)       | edge (a)   |
    | 4     | ``heading_error``      | heading error (yaw - road heading, wrapped)    | 0.5 rad    |
    | 5     | ``speed_error``        | speed error Vx - target speed (b)              | 10 m/s     |
    | 6     | ``previous_steer``     | previous steer command                         | 1          |
    | 7     | ``previous_torque``    | previous front torque command                  | 1          |
    | 8...  | ``curvature_preview``  | road curvature at ``preview_distances`` ahead (d) | 0.02 1/m |
    | 8 + n_preview... | ``target_speed_preview`` | target speed at ``preview_distances`` ahead (c) | 40 m/s |

    ``env.unwrapped.observation_structure`` (and the vector env's) maps these names, and
    ``context``, to their numbers of entries, in this order, as MuJoCo v5 envs do;
    ``bicycle_env.core.layouts.OB`` holds the fixed entries' indices.

    (a) the distance from the centreline to the lane's edge at s on the vehicle's
    side (left for e >= 0), so that +-1 is the edge: half the lane width on generated
    roads, the road's own boundaries (``Road.left_width_at``/``right_width_at``) on a
    real one. With ``lateral_error_scaling="asinh"`` the entry is asinh(e / 0.05 m) /
    asinh(edge / 0.05 m) instead: still +-1 at the edges, but a centimetre reads 0.036
    at a 6 m edge rather than 0.0017 (``spec.LATERAL_ERROR_SCALINGS``). (b)
    ``target_speed``, or with ``target_speed="road"`` the road's speed at s. (c) only
    with ``target_speed="road"``. (d) with ``curvature_scaling="signed_sqrt"`` the entry
    is sign(kappa) sqrt(min(|kappa| / 0.25 1/m, 1)) instead, which keeps hairpins
    (0.13-0.17 1/m on the circuits) apart without losing gentle bends (0.02 1/m reads
    0.28). On a closed road the previews look across the start line. With ``road=None``
    entries 3, 4 and 8... are 0.
    With ``observation_noise``, entries
    0-5 are computed from noisy readings of Vx, Vy, r, the lateral and the heading error
    (zero-mean Gaussian, the standard deviations of :class:`ObservationNoise` in SI
    units, drawn from the episode's stream; ``info`` keeps the true values).

    With ``context_obs=True`` the vehicle's parameters follow (11 more entries): each
    mapped linearly from a fixed reference range onto [-1, 1] (``2 (x - low) / (high -
    low) - 1``, clipped; ``bicycle_env.core.layouts.CONTEXT_RANGES``), the same ranges whatever
    distribution the env draws from, so that an entry always means the same value:

    | Num       | Context entry                  | low - high        | Unit     |
    |-----------|--------------------------------|-------------------|----------|
    | c + 0     | mass                           | 500 - 20000       | kg       |
    | c + 1     | yaw_inertia                    | 500 - 200000      | kg m^2   |
    | c + 2     | a (CG to front axle)           | 0.5 - 4.0         | m        |
    | c + 3     | b (CG to rear axle)            | 0.5 - 4.0         | m        |
    | c + 4     | cornering_stiffness_front      | 20000 - 300000    | N/rad    |
    | c + 5     | cornering_stiffness_rear       | 20000 - 300000    | N/rad    |
    | c + 6     | wheel_radius_front             | 0.2 - 0.6         | m        |
    | c + 7     | wheel_radius_rear              | 0.2 - 0.6         | m        |
    | c + 8     | mu                             | 0 - 1.5           | -        |
    | c + 9     | shape_factor                   | 0 - 2             | -        |
    | c + 10    | slip_speed_floor               | 0 - 5             | m/s      |

    (c = 8 + ``len(preview_distances)``, or 8 + twice that with ``target_speed="road"``.)

    ## Rewards

    Per step, bounded in [``reward_weights.min_reward``, 1] ([-0.52, 1] by default)::

        progress * exp(-(e / 0.5 m)^2) - 0.1 min(1, (heading_error / 0.5 rad)^2)
        - 0.3 min(1, ((Vx - v_t) / 2 m/s)^2) - 0.1 min(1, (d steer_cmd / 0.1)^2)
        - 0.02 torque_cmd^2

    ``progress = clip((s' - s) / dt / v_t, 0, 1)`` is the speed along the centreline as
    a fraction of the target, capped at 1, and e the lateral error; v_t is the target
    speed at s (``target_speed``, or the road's with ``target_speed="road"``). Speed beyond the
    target earns nothing more; wiggling loses progress, centring and steer-rate reward;
    spinning makes no progress. Weights and scales: :class:`RewardWeights`; its
    ``fine_centring`` share (0 by default) moves part of the centring term to a narrow
    Gaussian, ``exp(-(e / fine_lateral_scale)^2)``, which pays for the last centimetres.
    With ``road=None`` the reward is 0.

    ## Starting State

    At the start of the road, with lateral offset ~ U(-0.3, 0.3) m, heading error ~
    U(-0.03, 0.03) rad, Vx ~ target speed * U(0.9, 1.1), Vy = r = 0. With
    ``random_start=True`` the start is at a centreline sample (every
    ``Road.sample_spacing``) drawn first, uniformly in the whole lap of a closed road or
    the first half of an open one; with a road set (``road=[r0, r1, ...]``) each reset
    first draws the episode's road, uniformly. All of it comes from the episode's
    random stream (seeded by ``reset(seed=...)``), as the native vector env draws it. With
    ``road=None``: the origin, yaw 0, Vx = ``target_speed``, no randomisation.
    ``reset(options={"state": {"vx": 20.0, ...}})`` starts exactly at the given state
    (keys ``vx, vy, yaw_rate, yaw, x, y``, and the actuators' applied inputs ``steer,
    torque_front, torque_rear, steer_rear`` within +-their ``max_*``; each a finite real
    number, Python or numpy, not a bool or a string); missing keys take the
    un-randomised start values above (applied inputs 0).

    With ``params`` a :class:`~bicycle_env.vehicle.distributions.VehicleDistribution`, every
    reset draws the episode's vehicle from the episode's random stream (after the road,
    before the start), so the same seed gives the same vehicles; ``env.unwrapped.params``
    is the current one. ``reset(options={"params": VehicleParams(...)})`` drives that
    vehicle this episode instead (the draw is still made, so the start is unchanged).

    ## Friction

    The tires' friction coefficient is the vehicle's ``VehicleParams.mu``. With a
    ``friction_profile`` it is the profile's mu at the vehicle's arc length s instead
    (its base, or the vehicle's mu where the base is None), looked up at the start of
    every control period and held through it: a patch edge is resolved to one period
    (Vx dt, 1 m at 20 m/s). The same profile lies along every road of a road set and
    every random road, from s = 0 (on a closed road, within the lap).
    ``info["mu"]`` is the value the tires had. The linear tire has no grip limit, so a
    profile given with it is refused. The context observation's mu entry is the
    vehicle's own.

    ## Episode End

    ``terminated`` (``TERMINATION_REASONS[info["termination_code"]]`` says which):

    * ``"off_lane"``: the CG is beyond the lane's edge at s (half the lane width either
      side of the centreline on generated roads; a real road's own boundaries);
    * ``"spin_out"``: heading error beyond pi/2, or body sideslip |atan2(Vy, Vx)| beyond
      ``max_sideslip`` (0.35 rad) above 2 m/s (this includes reversing);
    * ``"road_end"``: the vehicle has reached the end of the road; never on a closed
      road (``Road.closed``, a circuit), where s wraps at the lap length and
      ``info["lap"]`` counts the laps: its episodes end by time.

    ``truncated`` after 1000 steps (50 s) when made with ``gymnasium.make``. With
    ``road=None`` the env never terminates.

    ## Info

    After ``reset`` and every ``step``, numpy float64 scalars in SI units (numeric
    readers such as TorchRL's take their dtype): state ``vx, vy, yaw_rate, yaw, x, y``;
    derived ``ay`` (Vy' + r Vx), ``alpha_front, alpha_rear, fy_front, fy_rear``; applied
    inputs ``steer, torque_front, torque_rear, steer_rear`` (after the actuators: their
    state); road ``lateral_error,
    heading_error, curvature, target_speed, s`` (arc length, in [0, lap length) on a
    closed road) and ``speed_along_road``; ``lap``, the laps completed on a closed road
    (net: rolling back over the start line takes one off; 0 on an open road);
    ``mu``, the friction coefficient under the tires (see Friction); the reward's terms ``reward_progress`` (>= 0) and ``reward_heading, reward_speed,
    reward_steer_rate, reward_torque`` (<= 0), which add up to the reward (all 0 after a
    reset); ``termination_code``, an int64 (0 while running, else the index in
    ``bicycle_env.TERMINATION_REASONS``, whose entry is the reason's string). Every
    value is a number, so that numeric readers (TorchRL's ``auto_register_info_dict``
    and ``check_env_specs``) take the info as it is; ``numeric_info=False`` adds the
    string ``termination_reason`` ("" while running).

    ## Arguments

    | Argument            | Default          | Meaning                                               |
    |---------------------|------------------|-------------------------------------------------------|
    | ``params``          | report's vehicle | :class:`VehicleParams`, or a                          |
    |                     |                  | :class:`~bicycle_env.vehicle.distributions.VehicleDistribution` |
    |                     |                  | drawn at every reset (a mu range needs the nonlinear  |
    |                     |                  | tire; every vehicle it can draw must integrate stably)|
    | ``tire``            | ``"linear"``     | ``"linear"`` or ``"nonlinear"`` (report eq. 3a/3b)      |
    | ``slip``            | ``"small_angle"``| ``"small_angle"`` (seed) or ``"exact"`` slip angles   |
    | ``road``            | ``"random"``     | ``"random"``, ``"straight"``, ``"circle"``,           |
    |                     |                  | ``"double_lane_change"``, a :class:`Road`, a sequence |
    |                     |                  | of Roads (one drawn per episode), or None             |
    | ``target_speed``    | 20.0             | m/s; also the design speed of generated roads; or     |
    |                     |                  | ``"road"``: the road's speed profile (a fixed road or |
    |                     |                  | a road set only)                                      |
    | ``dt``              | 0.05             | control period [s]                                    |
    | ``substeps``        | None             | RK4 steps per control period (even); None: the fewest |
    |                     | (automatic)      | from 4 up that integrate the vehicle's low-speed      |
    |                     |                  | lateral modes stably (4 for the report's vehicle; a   |
    |                     |                  | distribution: every vehicle it can draw); a given     |
    |                     |                  | count too few for the vehicle is refused              |
    | ``max_steer``       | 0.3              | rad                                                   |
    | ``max_torque``      | 2500.0           | N m                                                   |
    | ``full_inputs``     | False            | 4-D action with rear torque and rear steer            |
    | ``max_torque_rear`` | 2500.0           | N m (``full_inputs`` only)                            |
    | ``max_steer_rear``  | 0.1              | rad (``full_inputs`` only)                            |
    | ``lane_width``      | 3.6              | m                                                     |
    | ``road_length``     | 2500.0           | m, of generated and named roads                       |
    | ``road_max_lateral_acceleration`` | 0.3 g | m/s^2 at ``target_speed`` in the tightest bend   |
    | ``circle_radius``   | 150.0            | m, for ``road="circle"``                              |
    | ``preview_distances`` | 0, 5, ..., 80  | m ahead, for the curvature preview                    |
    | ``curvature_scaling`` | ``"linear"``   | or ``"signed_sqrt"``: the curvature entries' scale (d) |
    | ``lateral_error_scaling`` | ``"edge"`` | or ``"asinh"``: the lateral error entry's scale (a) |
    | ``reward_weights``  | RewardWeights()  | reward weights and scales                             |
    | ``max_sideslip``    | 0.35             | rad, spin-out threshold                               |
    | ``numeric_info``    | True             | numbers only; False adds the string                   |
    |                     |                  | ``termination_reason`` to info                        |
    | ``info_keys``       | None (all)       | the info keys to return (``termination_code`` always):|
    |                     |                  | fewer make a faster step                              |
    | ``render_mode``     | None             | ``"human"`` or ``"rgb_array"``                        |
    | ``random_start``    | False            | start anywhere along the road (a fixed road or a road |
    |                     |                  | set only)                                             |
    | ``speed_limits``    | None             | :class:`SpeedLimits` of ``target_speed="road"``; None: |
    |                     |                  | 20 m/s, ``road_max_lateral_acceleration``, 1.5 m/s^2  |
    |                     |                  | accelerating, 2 m/s^2 braking                         |
    | ``context_obs``     | False            | append the vehicle's parameters to the observation    |
    | ``actuators``       | Actuators()      | :class:`~bicycle_env.vehicle.actuators.Actuators`: delay      |
    |                     | (ideal)          | [periods], steer and torque lags [s], steer rate      |
    |                     |                  | limit [rad/s]; each fixed or a (low, high) range drawn |
    |                     |                  | at every reset (``episode_actuators``)                |
    | ``observation_noise`` | ObservationNoise() | :class:`~bicycle_env.vehicle.actuators.ObservationNoise`: |
    |                     | (none)           | sensor noise deviations [SI]; each fixed or a (low,   |
    |                     |                  | high) range drawn at every reset                      |
    |                     |                  | (``episode_observation_noise``)                       |
    | ``friction_profile`` | None            | :class:`~bicycle_env.vehicle.friction.FrictionProfile`: grip  |
    |                     |                  | patches along every road's arc length (the nonlinear  |
    |                     |                  | tire and a road only; see Friction below)             |

    The arguments (all but ``render_mode``) are validated into a frozen
    :class:`LaneKeepingSpec`, ``env.unwrapped.task``, which the vector env, the SB3
    adapter and the baseline agents read too.

    ## Version History

    * v0: initial release. Added since, as keyword arguments whose defaults keep every
      v0 episode as it was: real roads' own lane edges, closed circuits
      (``info["lap"]``), road sets, ``random_start``, ``target_speed="road"`` and
      ``speed_limits``; ``params`` may be a VehicleDistribution; ``context_obs``,
      ``actuators``, ``observation_noise``; ``friction_profile`` and ``info["mu"]``.
    * v0, info change: ``numeric_info`` defaults to True, so the info no longer holds
      the string ``termination_reason`` (read
      ``bicycle_env.TERMINATION_REASONS[info["termination_code"]]``, or make the env
      with ``numeric_info=False`` to have the string back). Episodes are unchanged.
    * v0, added: ``curvature_scaling``; the roads task ``BicycleRoads-v0``
      (:mod:`bicycle_env.envs.roads_task`) bundles it with a road set of real and
      generated roads, the road's speed and random starts.
    * v0, added: ``lateral_error_scaling`` and ``RewardWeights.fine_centring`` (with
      ``fine_lateral_scale``), whose defaults keep the observation and the reward.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(
        self,
        params: VehicleParams | VehicleDistribution | None = None,
        tire: str = "linear",
        slip: str = "small_angle",
        road: str | Road | Sequence[Road] | None = "random",
        target_speed: float | str = 20.0,
        dt: float = 0.05,
        substeps: int | None = None,
        max_steer: float = 0.3,
        max_torque: float = 2500.0,
        full_inputs: bool = False,
        max_torque_rear: float = 2500.0,
        max_steer_rear: float = 0.1,
        lane_width: float = DEFAULT_LANE_WIDTH,
        road_length: float = DEFAULT_ROAD_LENGTH,
        road_max_lateral_acceleration: float = 0.3 * GRAVITY,
        circle_radius: float = 150.0,
        preview_distances=DEFAULT_PREVIEW_DISTANCES,
        curvature_scaling: str = "linear",
        lateral_error_scaling: str = "edge",
        reward_weights: RewardWeights | None = None,
        max_sideslip: float = DEFAULT_MAX_SIDESLIP,
        numeric_info: bool = True,
        info_keys: Sequence[str] | None = None,
        render_mode: str | None = None,
        random_start: bool = False,
        speed_limits: SpeedLimits | None = None,
        context_obs: bool = False,
        actuators: Actuators | None = None,
        observation_noise: ObservationNoise | None = None,
        friction_profile: FrictionProfile | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, "
                             f"got {render_mode!r}")
        # The spec validates every other argument.
        self.task = LaneKeepingSpec(
            params=params, tire=tire, slip=slip, road=road, target_speed=target_speed, dt=dt,
            substeps=substeps, max_steer=max_steer, max_torque=max_torque, full_inputs=full_inputs,
            max_torque_rear=max_torque_rear, max_steer_rear=max_steer_rear, lane_width=lane_width,
            road_length=road_length, road_max_lateral_acceleration=road_max_lateral_acceleration,
            circle_radius=circle_radius, preview_distances=preview_distances,
            curvature_scaling=curvature_scaling, lateral_error_scaling=lateral_error_scaling,
            reward_weights=reward_weights, max_sideslip=max_sideslip, random_start=random_start,
            speed_limits=speed_limits, context_obs=context_obs, actuators=actuators,
            observation_noise=observation_noise, friction_profile=friction_profile)
        self.numeric_info = check_numeric_info(numeric_info)
        self.info_keys = check_info_keys(info_keys)
        # The rows of the chosen keys (None: all, in INFO_KEYS order, as they lie).
        self._info_rows = None if self.info_keys == INFO_KEYS else np.array(info_rows(self.info_keys), dtype=np.int64)
        self._info_template = dict.fromkeys(self.info_keys + ("termination_code",))
        self._bind_kernels(self.task.kernel_features)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.task.dt))}
        self.action_space = self.task.action_space()
        self.observation_space = self.task.observation_space()
        #: The observation's parts in order and their sizes (``LaneKeepingSpec.observation_structure``).
        self.observation_structure = self.task.observation_structure()
        self._action_shape = self.action_space.shape
        distribution = self.task.distribution
        #: The flat distribution draw_vehicle reads (empty: one fixed vehicle).
        self._distribution = np.zeros(0) if distribution is None else distribution.as_array()
        self._vehicle = self.task.first_vehicle
        self._fields = np.zeros(N_FIELDS)
        self._obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        # A random road is drawn at each reset; until the first one, a straight stands in.
        # A lane-table task (a given road or road set, ...) holds all its roads at once;
        # the others drive the one profile of the work array.
        fixed_road = self.task.fixed_road()
        stack = self.task.road_stack(1, fixed_road)
        task_size = self.task.task_array(fixed_road).shape[0]
        self._scratch = single_scratch(0 if self.task.lane_table else stack.profiles.shape[2], task_size)
        if not self.task.lane_table and fixed_road is not None:
            n_knots = fixed_road.profile.shape[1]
            self._scratch.profile()[:, :n_knots] = fixed_road.profile
            self._scratch.n_knots()[0] = n_knots
        self._bind_work_arrays(stack)
        self._params[0] = self._vehicle.to_array()
        self._reset_config = self.task.reset_config(fixed_road)
        self._set_road(fixed_road)
        self._renderer = None
        self._trace: list[tuple[float, float]] = []

    @classmethod
    def from_task(cls, task: LaneKeepingSpec, render_mode: str | None = None,
                  numeric_info: bool = True, info_keys: Sequence[str] | None = None) -> "BicyclePlanarEnv":
        """The env of a LaneKeepingSpec (``env.unwrapped.task`` of another env, say)."""
        if not isinstance(task, LaneKeepingSpec):
            raise TypeError(f"task must be a LaneKeepingSpec, got {type(task).__name__}")
        return cls(render_mode=render_mode, numeric_info=numeric_info, info_keys=info_keys, **task.as_kwargs())

    # The task's fields, read through the env (env.unwrapped.params, .dt, ...).
    @property
    def params(self) -> VehicleParams:
        """The current episode's vehicle (drawn at each reset from a distribution)."""
        return self._vehicle

    tire = property(lambda self: self.task.tire)
    slip = property(lambda self: self.task.slip)
    target_speed = property(lambda self: self.task.target_speed)
    dt = property(lambda self: self.task.dt)
    substeps = property(lambda self: self.task.substeps)
    max_steer = property(lambda self: self.task.max_steer)
    max_torque = property(lambda self: self.task.max_torque)
    full_inputs = property(lambda self: self.task.full_inputs)
    max_torque_rear = property(lambda self: self.task.max_torque_rear)
    max_steer_rear = property(lambda self: self.task.max_steer_rear)
    lane_width = property(lambda self: self.task.lane_width)
    road_length = property(lambda self: self.task.road_length)
    road_max_lateral_acceleration = property(lambda self: self.task.road_max_lateral_acceleration)
    circle_radius = property(lambda self: self.task.circle_radius)
    preview_distances = property(lambda self: self.task.preview_distances)
    reward_weights = property(lambda self: self.task.reward_weights)
    max_sideslip = property(lambda self: self.task.max_sideslip)
    random_start = property(lambda self: self.task.random_start)
    speed_limits = property(lambda self: self.task.speed_limits)

    def _bind_work_arrays(self, stack: RoadStack) -> None:
        # The env's views of its SingleScratch arrays (made anew after unpickling, which
        # copies each view apart): the info values, the record, the vehicle, the task
        # array and the RoadStack the reset's draws write (a lane-table task's stack, or
        # one of the work array's profile).
        scratch = self._scratch
        self._floats, self._ints = scratch
        self._info_values = scratch.info_values()
        self._record = scratch.record()
        self._params = scratch.params()
        self._task = scratch.task()
        if self.task.lane_table:
            self._roads = stack._replace(road_index=scratch.road_index())
            self._draw_roads = self._roads
            self._road_arrays = tuple(self._roads[1:])  # the step's arguments after road_index
        else:
            self._roads = self._road_arrays = None
            self._draw_roads = stack._replace(road_index=scratch.road_index(), profiles=scratch.profile()[None],
                                              n_knots=scratch.n_knots())

    @property
    def road(self) -> Road | None:
        """The road of the current episode (a fixed road, the last random one, one of a
        road set, or None)."""
        if self._road is None and self._road_drawn:
            # A random road becomes a Road when asked for: most episodes never are.
            self._road = self.task.drawn_road(self._draw_roads, 0)
        return self._road

    def _set_road(self, road: Road | None) -> None:
        self._road = road
        self._road_drawn = False
        self._task[:] = self.task.task_array(road)

    # --- Gymnasium API ------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = check_reset_options(options, RESET_OPTIONS)
        given_state = _validate_state_option(options)
        self._check_applied_inputs(given_state)
        given_params = self._validate_params_option(options)
        super().reset(seed=seed)
        # Everything random about the episode comes from one key (see episode_rng), drawn
        # by lane_keeping.draw_episode in the order the vector env draws it too: the
        # road, the vehicle, the start (unless options give one), the actuators and the
        # noise. The draws are made even when options give the vehicle, so that the
        # start stays the same.
        stream = new_stream(draw_episode_key(self.np_random))
        task = self.task
        state = np.zeros(START_SIZE, dtype=np.float64)
        roads = self._draw_roads
        self._draw_episode(stream, self._reset_config, self._task, roads, 0, self._distribution, self._fields,
                           self._params[0], given_state is None, state)
        if task.random_road:
            # Its knots are in the work array's profile (or the lane table's stack); its
            # lane width, and so the task array, is the task's.
            self._road = None
            self._road_drawn = True
        else:
            drawn = task.drawn_road(roads, 0)
            if drawn is not None:
                self._set_road(drawn)
        if self._distribution.shape[0]:
            self._vehicle = VehicleParams(*self._fields)
        elif self._vehicle is not task.params:
            # The vehicle an options["params"] gave lasted one episode: back to the task's.
            self._vehicle = task.params
            self._params[0] = task.params.to_array()
        if given_params is not None:
            self._vehicle = given_params
            self._params[0] = given_params.to_array()
            needed = vehicle_features(given_params)
            if needed & ~self._features:  # its kernels from now on: they drive the task's vehicle bit for bit too
                self._bind_kernels(self._features | needed)
        if given_state is not None or task.road is None:
            # No start was drawn: the nominal one, with what the options give; the draws
            # from the noise key on stand.
            state[:START.noise_key] = task.nominal_state(self.road, given_state)[:START.noise_key]
        if task.lane_table:
            self._kernels.run_record_on_roads(RECORD_RESET, self._floats, self._ints, state, self._obs,
                                              *self._road_arrays)
        else:
            self._kernels.run_record(RECORD_RESET, self._floats, self._ints, state, self._obs)
        self._trace = [(float(state[S.x]), float(state[S.y]))]
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), self._get_info(0)

    def step(self, action):
        if type(action) is not np.ndarray:
            try:
                action = np.asarray(action, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"action must be an array of {self._action_shape[0]} floats, got {action!r}") from None
        if action.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {action.shape}")
        # One contiguous float64 layout for the kernels (the vector env's; a strided
        # view would not reshape into a block of one); widening a float32 command is
        # exact, and an array already in that layout is not copied.
        if action.dtype is not _FLOAT64 or not action.flags.c_contiguous:
            action = action.astype(np.float64)  # a 1-D copy is contiguous
        if self._roads is None:
            reward, status = self._kernels.run_record(RECORD_STEP, self._floats, self._ints, action, self._obs)
        else:
            reward, status = self._kernels.run_record_on_roads(RECORD_STEP, self._floats, self._ints, action,
                                                               self._obs, *self._road_arrays)
        if status == STATUS_INVALID_ACTION:
            raise ValueError(f"action must be finite, got {action!r}")
        if self.render_mode is not None:
            self._trace.append((self._record[S.x], self._record[S.y]))
            if self.render_mode == "human":
                self.render()
        return self._obs.copy(), reward, status > 0, False, self._get_info(status)

    def _check_applied_inputs(self, given_state: dict[str, float] | None) -> None:
        # The actuators' state: within the action's scaling (what a command can reach).
        if not given_state:
            return
        limits = {name: getattr(self.task, attribute) for name, attribute in zip(INPUT_NAMES, INPUT_LIMIT_ATTRIBUTES)}
        for name, value in given_state.items():
            if name in limits and abs(value) > limits[name]:
                raise ValueError(f"options['state'][{name!r}] = {value!r} is beyond the actuator's range "
                                 f"+-{limits[name]!r}")

    def _validate_params_option(self, options: dict[str, Any]) -> VehicleParams | None:
        params = options.get("params")
        return None if params is None else self.task.checked_params_option(params)

    def _get_info(self, status: int) -> dict[str, Any]:
        # Iterating the array gives numpy scalars (tolist() would give Python floats).
        # A copy of a dict of the keys is filled, not a dict grown key by key.
        info = self._info_template.copy()
        info.update(zip(self.info_keys, self._info_values if self._info_rows is None
                        else self._info_values[self._info_rows]))
        info["termination_code"] = _TERMINATION_CODES[status]
        if not self.numeric_info:
            info["termination_reason"] = TERMINATION_REASONS[status]
        return info

    @property
    def episode_actuators(self) -> Actuators:
        """The current episode's actuators (each ranged one as drawn at the reset)."""
        first = RECORD_SIZE + ACT_ACTUATORS
        return Actuators.from_values(self._record[first:first + N_ACTUATORS])

    @property
    def episode_observation_noise(self) -> ObservationNoise:
        """The current episode's sensor noise (each ranged deviation as drawn at the
        reset)."""
        first = RECORD_SIZE + ACT_NOISE
        return ObservationNoise(*self._record[first:first + N_NOISY].tolist())

    @property
    def state(self) -> np.ndarray:
        """Copy of the physical state (vx, vy, yaw_rate, yaw, x, y) [SI]."""
        return self._record[:N_STATE].copy()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to the env")
            return None
        if self._renderer is None:
            self._renderer = TopDownRenderer(self.render_mode, self.metadata["render_fps"])
        return self._renderer.render(self.road, self._record[:N_STATE], self.params,
                                     self._info_values[I.steer], self._trace)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        # The renderer holds pygame objects (the module, surfaces, maybe a window) that
        # cannot be pickled or copied; a copy rebuilds its own at its first render().
        state = self.__dict__.copy()
        state["_renderer"] = None
        # compiled functions: found again from the task's models and the features
        del state["_kernels"], state["_draw_episode"]
        return state

    def __setstate__(self, state):
        scratch = state["_scratch"]
        layout_matches = scratch.ints.shape == (_SINGLE_N_INTS,) and scratch.floats.shape == (_single_floats_size(
            int(scratch.ints[_SINGLE_PROFILE_COLUMNS]), int(scratch.ints[_SINGLE_TASK_SIZE])),)
        if state["_record"].shape[0] != RECORD_SIZE + ACTUATION_SIZE or not layout_matches:
            raise ValueError(f"this env was pickled by a bicycle_env whose vehicle record has "
                             f"{state['_record'].shape[0]} entries (work arrays of {scratch.floats.shape[0]} "
                             f"and {scratch.ints.shape[0]}); this version's has {RECORD_SIZE + ACTUATION_SIZE}: "
                             f"make the env anew")
        state["task"].check_pickled_layout()
        self.__dict__.update(state)
        # The views of the work arrays, which a copy must share.
        self._bind_work_arrays(self._draw_roads)
        self._bind_kernels(state.get("_features", ALL_FEATURES))  # a pickle from before features: all of them

    def _bind_kernels(self, features: int) -> None:
        # The compiled kernels of the task's models and lane table for the kernel
        # ``features`` (core.layouts.FEATURE_*): the task's, and those of a vehicle that
        # reset options gave.
        task = self.task
        self._features = features
        self._kernels = single_env_kernels(task.tire_model, task.slip_model, features)
        self._draw_episode = episode_draw_kernel(task.lane_table, features)
        announce_cold_compile("single env", self._kernels.run_record_on_roads if task.lane_table
                              else self._kernels.run_record)


# --- one vehicle: the block kernels on a block of one ------------------------------

# The float work array: the block buffer, the reward, the info values, the vehicle's
# record and actuation state, its parameters, then the road's profile (3 rows of
# ints[_SINGLE_PROFILE_COLUMNS]) and the task array (ints[_SINGLE_TASK_SIZE] entries).
# An episode's float arrays lie in it, so that a step passes four arrays (the two
# work arrays, the action and the observation) where it passed eight: numba types and
# unboxes every array argument at every call (see docs/performance.md). The compiled
# code derives the same views in _vehicle_and_task and _road_of_profile.
_SINGLE_REWARD = BUFFER_SIZE
_SINGLE_INFO = _SINGLE_REWARD + 1
_SINGLE_RECORD = _SINGLE_INFO + N_INFO
_SINGLE_PARAMS = _SINGLE_RECORD + RECORD_SIZE + ACTUATION_SIZE
_SINGLE_PROFILE = _SINGLE_PARAMS + N_PARAMS
# The int work array: the block's row, the knot cursor, the profile's knot count, the
# step's status, the road's index (in a lane-table task's stack), and the sizes of the
# float array's last two parts.
(_SINGLE_ROW, _SINGLE_CURSOR, _SINGLE_N_KNOTS, _SINGLE_STATUS, _SINGLE_ROAD, _SINGLE_PROFILE_COLUMNS,
 _SINGLE_TASK_SIZE) = range(7)
_SINGLE_N_INTS = 7


#: ``info["termination_code"]`` of each status, made once (numpy scalars are immutable).
_TERMINATION_CODES = tuple(np.int64(status) for status in range(len(TERMINATION_REASONS)))


class SingleScratch(NamedTuple):
    """The work arrays of the block kernels for a block of one vehicle, kept by the
    single env so that a step allocates nothing: one float64 array (the block buffer,
    the reward, the info values, the vehicle's record and parameters, the road profile
    and the task array) and one int64 array (row, cursor, knot count, status, road
    index, sizes). The methods give views, which the env reads and writes."""

    floats: np.ndarray
    ints: np.ndarray

    def info_values(self) -> np.ndarray:
        """The N_INFO info values of the last step or reset (INFO_KEYS order)."""
        return self.floats[_SINGLE_INFO:_SINGLE_RECORD]

    def record(self) -> np.ndarray:
        """The vehicle's record (core.layouts.REC), then its actuation state (ACT)."""
        return self.floats[_SINGLE_RECORD:_SINGLE_PARAMS]

    def params(self) -> np.ndarray:
        """float64[1, N_PARAMS]: the episode's vehicle (VehicleParams.to_array)."""
        return self.floats[_SINGLE_PARAMS:_SINGLE_PROFILE].reshape(1, N_PARAMS)

    def profile(self) -> np.ndarray:
        """float64[3, columns]: a generated or named road's profile in its first
        ``n_knots()[0]`` columns (no columns for a lane-table task or none)."""
        columns = int(self.ints[_SINGLE_PROFILE_COLUMNS])
        return self.floats[_SINGLE_PROFILE:_SINGLE_PROFILE + 3 * columns].reshape(3, columns)

    def task(self) -> np.ndarray:
        """The task array (layout ``T``, then the preview)."""
        first = _SINGLE_PROFILE + 3 * int(self.ints[_SINGLE_PROFILE_COLUMNS])
        return self.floats[first:first + int(self.ints[_SINGLE_TASK_SIZE])]

    def n_knots(self) -> np.ndarray:
        """int64[1]: the knot count of ``profile()``."""
        return self.ints[_SINGLE_N_KNOTS:_SINGLE_N_KNOTS + 1]

    def road_index(self) -> np.ndarray:
        """int64[1]: the road driven (a RoadStack's ``road_index`` of one vehicle)."""
        return self.ints[_SINGLE_ROAD:_SINGLE_ROAD + 1]


def _single_floats_size(profile_columns: int, task_size: int) -> int:
    # The float work array's length for a profile and a task array of these sizes.
    return _SINGLE_PROFILE + 3 * profile_columns + task_size


def single_scratch(profile_columns: int, task_size: int) -> SingleScratch:
    """Fresh work arrays for the record kernels below, with room for a road profile of
    ``profile_columns`` knots and a task array of ``task_size`` entries."""
    ints = np.zeros(_SINGLE_N_INTS, dtype=np.int64)
    ints[_SINGLE_PROFILE_COLUMNS] = profile_columns
    ints[_SINGLE_TASK_SIZE] = task_size
    return SingleScratch(np.zeros(_single_floats_size(profile_columns, task_size)), ints)


@kernel(inline="always")
def _vehicle_and_task(floats, ints):
    # SingleScratch.record, .params and .task, in compiled code.
    task_first = _SINGLE_PROFILE + 3 * ints[_SINGLE_PROFILE_COLUMNS]
    return (floats[_SINGLE_RECORD:_SINGLE_PARAMS], floats[_SINGLE_PARAMS:_SINGLE_PROFILE].reshape((1, N_PARAMS)),
            floats[task_first:task_first + ints[_SINGLE_TASK_SIZE]])


@kernel(inline="always")
def _road_of_profile(floats, ints):
    # The RoadStack of one generated or named road (or none, no knots): the work
    # array's profile as road 0. The lane table, road table and samples, which only a
    # lane-table task reads (layouts.T.lane_table), are stand-ins of their types made of
    # the same profile, so that no argument is passed for them.
    columns = ints[_SINGLE_PROFILE_COLUMNS]
    profile = floats[_SINGLE_PROFILE:_SINGLE_PROFILE + 3 * columns].reshape((3, columns))
    profiles = profile.reshape((1, 3, columns))
    return RoadStack(ints[_SINGLE_ROAD:_SINGLE_ROAD + 1], profiles, ints[_SINGLE_N_KNOTS:_SINGLE_N_KNOTS + 1],
                     profiles, profile, profiles)


@kernel(inline="always")
def _reset_one(floats, ints, state, obs, roads, on_lane_table, tire_model, slip_model, features):
    record, params, task = _vehicle_and_task(floats, ints)
    ints[_SINGLE_ROW] = 0
    rows = ints[_SINGLE_ROW:_SINGLE_ROW + 1]
    reset_block(floats[:BUFFER_SIZE], rows.shape[0], rows, record[:RECORD_SIZE].reshape((1, RECORD_SIZE)),
                record[RECORD_SIZE:].reshape((1, ACTUATION_SIZE)), params, state.reshape((1, state.shape[0])),
                task, roads, ints[_SINGLE_CURSOR:_SINGLE_CURSOR + 1],
                obs.reshape((1, obs.shape[0])), floats[_SINGLE_INFO:_SINGLE_RECORD].reshape((N_INFO, 1)),
                on_lane_table, tire_model, slip_model, features)


@kernel(inline="always")
def _step_one(floats, ints, action, obs, roads, on_lane_table, tire_model, slip_model, features):
    record, params, task = _vehicle_and_task(floats, ints)
    for k in range(int(task[T.n_action])):
        if not math.isfinite(action[k]):
            return 0.0, STATUS_INVALID_ACTION
    ints[_SINGLE_ROW] = 0
    rows = ints[_SINGLE_ROW:_SINGLE_ROW + 1]
    step_block(floats[:BUFFER_SIZE], rows.shape[0], rows, record[:RECORD_SIZE].reshape((1, RECORD_SIZE)),
               record[RECORD_SIZE:].reshape((1, ACTUATION_SIZE)), params, action.reshape((1, action.shape[0])),
               task, roads, ints[_SINGLE_CURSOR:_SINGLE_CURSOR + 1],
               obs.reshape((1, obs.shape[0])), floats[_SINGLE_REWARD:_SINGLE_REWARD + 1],
               ints[_SINGLE_STATUS:_SINGLE_STATUS + 1], floats[_SINGLE_INFO:_SINGLE_RECORD].reshape((N_INFO, 1)),
               on_lane_table, tire_model, slip_model, features)
    return floats[_SINGLE_REWARD], ints[_SINGLE_STATUS]


#: ``mode`` of the record kernels (SingleEnvKernels): start the record at the vector
#: given (a start state), or apply it (an action) for one control period.
RECORD_RESET = 0
RECORD_STEP = 1


@kernel(inline="always")
def _run_one(mode, floats, ints, vector, obs, roads, on_lane_table, tire_model, slip_model, features):
    # A record kernel's body (SingleEnvKernels), on the RoadStack ``roads``.
    if mode == RECORD_RESET:
        _reset_one(floats, ints, vector, obs, roads, on_lane_table, tire_model, slip_model, features)
        return 0.0, STATUS_RUNNING
    return _step_one(floats, ints, vector, obs, roads, on_lane_table, tire_model, slip_model, features)


class SingleEnvKernels(NamedTuple):
    """The single env's compiled entry points for one pair of tire and slip models
    (:func:`single_env_kernels`), on the SingleScratch arrays ``floats`` and ``ints``
    (which hold the vehicle's record, its parameters, the task array and a generated
    or named road's profile):

    * ``run_record(mode, floats, ints, vector, obs)``, returning (reward, status):

      - ``mode`` RECORD_RESET: start the record at ``vector``, a start state
        (float64[START_SIZE], layout START; the road part is ignored without a
        road), with zero inputs, on the profile's road; fills ``obs`` and the info
        values; returns (0.0, STATUS_RUNNING);
      - ``mode`` RECORD_STEP: one control period with the action ``vector`` (validate
        and apply it, integrate, observe, score); status is a ``STATUS_*`` code; with a
        non-finite action nothing is changed and the status is STATUS_INVALID_ACTION;

    * ``run_record_on_roads(mode, ..., obs, profiles, n_knots, lanes, table,
      samples)``: the same for a lane-table task, on road ``ints[road index]`` of the
      RoadStack of the arrays given after ``obs`` (one by one: numba unboxes an array
      argument far faster than a tuple of them).

    Each is the block kernels on a block of one. Reset and step share one entry
    point so that the code both reach (the observation, the road lookups) is
    optimised and emitted by LLVM once per kernel, not once for each (the cold
    compile: docs/performance.md)."""

    run_record: Any
    run_record_on_roads: Any


@functools.cache
def single_env_kernels(tire_model: int, slip_model: int, features: int) -> SingleEnvKernels:
    """The single env's kernels for the ``TIRE_*`` and ``SLIP_*`` codes and the
    ``features`` code (``LaneKeepingSpec.kernel_features``): each combination is
    compiled (and cached on disk, keyed by the codes) on its first use alone, with the
    loops of its own models and optional stages only."""

    @kernel(_nrt=False)
    def run_record(mode, floats, ints, vector, obs):
        return _run_one(mode, floats, ints, vector, obs, _road_of_profile(floats, ints), False, tire_model,
                        slip_model, features)

    @kernel(_nrt=False)
    def run_record_on_roads(mode, floats, ints, vector, obs, profiles, n_knots, lanes, table, samples):
        roads = RoadStack(ints[_SINGLE_ROAD:_SINGLE_ROAD + 1], profiles, n_knots, lanes, table, samples)
        return _run_one(mode, floats, ints, vector, obs, roads, True, tire_model, slip_model, features)

    return SingleEnvKernels(run_record, run_record_on_roads)


def _validate_state_option(options: dict[str, Any]) -> dict[str, float] | None:
    # options["state"] of reset options that check_reset_options accepted.
    state = options.get("state")
    if state is None:
        return None
    if not isinstance(state, dict):
        raise ValueError(f"options['state'] must be a dict, got {type(state).__name__}")
    unknown = set(state) - set(STATE_NAMES) - set(INPUT_NAMES)
    if unknown:
        raise ValueError(f"unknown state key(s) {sorted(unknown)}; expected some of "
                         f"{list(STATE_NAMES + INPUT_NAMES)}")
    out = {}
    for key, value in state.items():
        # float() would also take True (1.0) and "3" (3.0): neither is a speed or a position.
        if isinstance(value, (bool, np.bool_, str, bytes)):
            raise ValueError(f"options['state'][{key!r}] must be a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:  # an int beyond the float range
            raise ValueError(f"options['state'][{key!r}] must be finite, got {value!r}") from None
        except (TypeError, ValueError):
            raise ValueError(f"options['state'][{key!r}] must be a number, got {value!r}") from None
        if not math.isfinite(number):
            raise ValueError(f"options['state'][{key!r}] must be finite, got {value!r}")
        out[key] = number
    return out
