"""The Gymnasium env: a planar bicycle-model vehicle on a lane-keeping task."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .compile_notice import announce_cold_compile
from .dynamics import (
    N_INPUT,
    N_STATE,
    N_STATE_ON_ROAD,
    RK4_REAL_STABILITY_LIMIT,
    S_X,
    S_Y,
    STATE_NAMES,
    low_speed_lateral_rate,
    slip_model_code,
)
from .episode_rng import draw_episode_key, new_stream
from .lane_keeping import (
    DEFAULT_MAX_SIDESLIP,
    I_STEER,
    INFO_KEYS,
    N_OBS_FIXED,
    RECORD_SIZE,
    single_scratch,
    STATUS_INVALID_ACTION,
    TERMINATION_REASONS,
    RewardWeights,
    make_task_array,
    random_start_state,
    reset_record,
    step_record,
)
from .params import GRAVITY, VehicleParams
from .road import DEFAULT_LANE_WIDTH, Road, random_road_max_curvature
from .tires import tire_model_code

#: Curvature preview distances ahead of the vehicle [m].
DEFAULT_PREVIEW_DISTANCES = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0)
#: Generated roads are this long [m]: at the default 20 m/s a 1000-step (50 s)
#: episode covers 1000 m, so an agent that holds the target speed never reaches the end.
DEFAULT_ROAD_LENGTH = 2500.0
ROAD_NAMES = ("random", "straight", "circle", "double_lane_change")



class BicyclePlanarEnv(gym.Env):
    """
    ## Description

    A planar single-track ("bicycle") vehicle, driven by steer angle and wheel torque,
    that has to keep its lane at a target speed on a generated road. The dynamics are
    the seed report's (Vehicle Dynamics I, 2017) with its sign typo corrected: a rigid
    body with longitudinal, lateral and yaw degrees of freedom, axle forces from
    linear or the report's nonlinear tires, integrated with fixed-step RK4 (see
    :mod:`bicycle_env.dynamics` for the equations and the low-speed scheme). With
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

    ``Box(-1, 1, (8 + n_preview,), float32)``, computed from the state *after* the
    step (no lag). Each entry is a quantity divided by a fixed scale and clipped.

    | Num   | Observation                                         | Scale      |
    |-------|-----------------------------------------------------|------------|
    | 0     | longitudinal speed Vx                               | 40 m/s     |
    | 1     | lateral speed Vy                                    | 5 m/s      |
    | 2     | yaw rate r                                          | 1 rad/s    |
    | 3     | lateral error (+ left of the centreline)            | lane / 2   |
    | 4     | heading error (yaw - road heading, wrapped)         | 0.5 rad    |
    | 5     | speed error Vx - ``target_speed``                   | 10 m/s     |
    | 6     | previous steer command                              | 1          |
    | 7     | previous front torque command                       | 1          |
    | 8...  | road curvature at ``preview_distances`` ahead       | 0.02 1/m   |

    With ``road=None`` entries 3, 4 and 8... are 0.

    ## Rewards

    Per step, bounded in [``reward_weights.min_reward``, 1] ([-0.52, 1] by default)::

        progress * exp(-(e / 0.5 m)^2) - 0.1 min(1, (heading_error / 0.5 rad)^2)
        - 0.3 min(1, ((Vx - v_t) / 2 m/s)^2) - 0.1 min(1, (d steer_cmd / 0.1)^2)
        - 0.02 torque_cmd^2

    ``progress = clip((s' - s) / dt / v_t, 0, 1)`` is the speed along the centreline as
    a fraction of the target, capped at 1, and e the lateral error. Speed beyond the
    target earns nothing more; wiggling loses progress, centring and steer-rate reward;
    spinning makes no progress. Weights and scales: :class:`RewardWeights`. With
    ``road=None`` the reward is 0.

    ## Starting State

    At the start of the road, with lateral offset ~ U(-0.3, 0.3) m, heading error ~
    U(-0.03, 0.03) rad, Vx ~ ``target_speed`` * U(0.9, 1.1), Vy = r = 0. With
    ``road=None``: the origin, yaw 0, Vx = ``target_speed``, no randomisation.
    ``reset(options={"state": {"vx": 20.0, ...}})`` starts exactly at the given state
    (keys ``vx, vy, yaw_rate, yaw, x, y``, each a finite real number, Python or numpy,
    not a bool or a string); missing keys take the un-randomised start values above.

    ## Episode End

    ``terminated`` (``info["termination_reason"]`` says which):

    * ``"off_lane"``: the CG is further than half the lane width from the centreline;
    * ``"spin_out"``: heading error beyond pi/2, or body sideslip |atan2(Vy, Vx)| beyond
      ``max_sideslip`` (0.35 rad) above 2 m/s (this includes reversing);
    * ``"road_end"``: the vehicle has reached the end of the road.

    ``truncated`` after 1000 steps (50 s) when made with ``gymnasium.make``. With
    ``road=None`` the env never terminates.

    ## Info

    After ``reset`` and every ``step``, floats in SI units: state ``vx, vy, yaw_rate,
    yaw, x, y``; derived ``ay`` (Vy' + r Vx), ``alpha_front, alpha_rear, fy_front,
    fy_rear``; applied inputs ``steer, torque_front, torque_rear, steer_rear``; road
    ``lateral_error, heading_error, curvature, target_speed, s`` (arc length) and
    ``speed_along_road``; and the string ``termination_reason`` ("" while running).

    ## Arguments

    | Argument            | Default          | Meaning                                               |
    |---------------------|------------------|-------------------------------------------------------|
    | ``params``          | seed vehicle     | :class:`VehicleParams`                                |
    | ``tire``            | ``"linear"``     | ``"linear"`` or ``"nonlinear"`` (seed eq. 3a/3b)      |
    | ``slip``            | ``"small_angle"``| ``"small_angle"`` (seed) or ``"exact"`` slip angles   |
    | ``road``            | ``"random"``     | ``"random"``, ``"straight"``, ``"circle"``,           |
    |                     |                  | ``"double_lane_change"``, a :class:`Road`, or None    |
    | ``target_speed``    | 20.0             | m/s; also the design speed of generated roads         |
    | ``dt``              | 0.05             | control period [s]                                    |
    | ``substeps``        | 4                | RK4 steps per control period (even); a vehicle whose  |
    |                     |                  | low-speed lateral modes need more is refused          |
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
    | ``reward_weights``  | RewardWeights()  | reward weights and scales                             |
    | ``max_sideslip``    | 0.35             | rad, spin-out threshold                               |
    | ``render_mode``     | None             | ``"human"`` or ``"rgb_array"``                        |

    ## Version History

    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(
        self,
        params: VehicleParams | None = None,
        tire: str = "linear",
        slip: str = "small_angle",
        road: str | Road | None = "random",
        target_speed: float = 20.0,
        dt: float = 0.05,
        substeps: int = 4,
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
        reward_weights: RewardWeights | None = None,
        max_sideslip: float = DEFAULT_MAX_SIDESLIP,
        render_mode: str | None = None,
    ):
        announce_cold_compile("single env", reset_record, step_record)
        if params is None:
            params = VehicleParams()
        if not isinstance(params, VehicleParams):
            raise TypeError(f"params must be a VehicleParams, got {type(params).__name__}")
        reward_weights = RewardWeights() if reward_weights is None else reward_weights
        if not isinstance(reward_weights, RewardWeights):
            raise TypeError(f"reward_weights must be a RewardWeights, got {type(reward_weights).__name__}")
        for name, value in (("target_speed", target_speed), ("dt", dt), ("max_steer", max_steer),
                            ("max_torque", max_torque), ("max_torque_rear", max_torque_rear),
                            ("max_steer_rear", max_steer_rear), ("lane_width", lane_width),
                            ("road_length", road_length), ("circle_radius", circle_radius),
                            ("road_max_lateral_acceleration", road_max_lateral_acceleration),
                            ("max_sideslip", max_sideslip)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 2 \
                or substeps % 2:
            # Even: the road coordinates step with the vehicle state at mid-period.
            raise ValueError(f"substeps must be an even integer >= 2, got {substeps!r}")
        for name, value in (("max_steer", max_steer), ("max_steer_rear", max_steer_rear)):
            if value >= 0.5 * math.pi:
                raise ValueError(f"{name} must be below pi/2 rad, got {value!r}")
        # A stiff, light vehicle's lateral modes near standstill can be too fast for the
        # RK4 step: the integration then diverges (to inf) instead of the vehicle.
        rate = low_speed_lateral_rate(params)
        if rate * dt / substeps > RK4_REAL_STABILITY_LIMIT:
            needed = 2 * math.ceil(rate * dt / RK4_REAL_STABILITY_LIMIT / 2)
            raise ValueError(
                f"substeps={substeps} is too few for this vehicle at dt={dt}: its lateral "
                f"dynamics below the slip speed floor decay at {rate:.0f} 1/s, beyond what RK4 "
                f"integrates stably with a {1e3 * dt / substeps:.1f} ms step; use substeps >= "
                f"{needed} (or a larger VehicleParams.slip_speed_floor)")
        preview = np.asarray(preview_distances, dtype=np.float64)
        if preview.ndim != 1 or not np.all(np.isfinite(preview)) or np.any(preview < 0):
            raise ValueError(f"preview_distances must be finite distances >= 0 m, got {preview_distances!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, "
                             f"got {render_mode!r}")
        if road is not None and not isinstance(road, Road) and road not in ROAD_NAMES:
            raise ValueError(f"road must be one of {ROAD_NAMES}, a Road, or None, got {road!r}")

        self.params = params
        self.tire = tire
        self.slip = slip
        self.target_speed = float(target_speed)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.max_steer = float(max_steer)
        self.max_torque = float(max_torque)
        self.full_inputs = bool(full_inputs)
        self.max_torque_rear = float(max_torque_rear)
        self.max_steer_rear = float(max_steer_rear)
        self.lane_width = float(lane_width)
        self.road_length = float(road_length)
        self.road_max_lateral_acceleration = float(road_max_lateral_acceleration)
        self.circle_radius = float(circle_radius)
        self.preview_distances = tuple(float(d) for d in preview)
        self.reward_weights = reward_weights
        self.max_sideslip = float(max_sideslip)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self._tire_code = tire_model_code(tire)
        self._slip_code = slip_model_code(slip)

        self._road_spec = road
        self._params_array = params.to_array()
        self._n_action = N_INPUT if self.full_inputs else 2
        self._action_shape = (self._n_action,)
        self.action_space = spaces.Box(-1.0, 1.0, self._action_shape, dtype=np.float32)
        n_obs = N_OBS_FIXED + len(self.preview_distances)
        self.observation_space = spaces.Box(-1.0, 1.0, (n_obs,), dtype=np.float32)
        self._record = np.zeros(RECORD_SIZE, dtype=np.float64)
        self._scratch = single_scratch()
        self._obs = np.zeros(n_obs, dtype=np.float32)
        self._random_road_max_curvature = random_road_max_curvature(
            self.target_speed, self.road_max_lateral_acceleration)
        # A random road is drawn at each reset; until the first one, a straight stands in.
        self._set_road(self._build_road() if road != "random" else Road.straight(self.road_length, lane_width=self.lane_width))
        self._renderer = None
        self._trace: list[tuple[float, float]] = []

    # --- construction helpers ----------------------------------------------
    def _build_road(self) -> Road | None:
        """The fixed road of a named or given road spec (not "random")."""
        spec = self._road_spec
        if spec is None or isinstance(spec, Road):
            return spec
        if spec == "straight":
            return Road.straight(self.road_length, lane_width=self.lane_width)
        if spec == "circle":
            return Road.circle(self.circle_radius, self.road_length, lane_width=self.lane_width)
        return Road.double_lane_change(self.road_length, lane_width=self.lane_width)

    def _make_task(self) -> np.ndarray:
        road = self.road
        return make_task_array(
            dt=self.dt, substeps=self.substeps, tire_model=self._tire_code,
            slip_model=self._slip_code, max_steer=self.max_steer, max_torque=self.max_torque,
            max_torque_rear=self.max_torque_rear, max_steer_rear=self.max_steer_rear,
            target_speed=self.target_speed,
            lane_width=road.lane_width if road is not None else self.lane_width,
            max_sideslip=self.max_sideslip, reward=self.reward_weights,
            n_action=self._n_action, preview_distances=self.preview_distances,
        )

    def _set_road(self, road: Road | None) -> None:
        self.road = road
        self._profile = _NO_ROAD if road is None else road.profile
        self._task = self._make_task()

    def _nominal_start(self) -> dict[str, float]:
        start = dict.fromkeys(STATE_NAMES, 0.0)
        start["vx"] = self.target_speed
        if self.road is not None:
            start["x"] = self.road.start_x
            start["y"] = self.road.start_y
            start["yaw"] = self.road.start_heading
        return start

    # --- Gymnasium API ------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        given_state = _validate_reset_options(options)
        super().reset(seed=seed)
        # Everything random about the episode comes from one key (see episode_rng).
        stream = new_stream(draw_episode_key(self.np_random))
        if self._road_spec == "random":
            self._set_road(Road.random_from_stream(stream, length=self.road_length,
                                                   max_curvature=self._random_road_max_curvature,
                                                   lane_width=self.lane_width))
        state = np.zeros(N_STATE_ON_ROAD, dtype=np.float64)
        road = self.road
        if given_state is None and road is not None:
            random_start_state(stream, self._profile, road.start_x, road.start_y,
                               self.target_speed, state)
        else:
            start = self._nominal_start()
            start.update(given_state or {})
            state[:N_STATE] = [start[k] for k in STATE_NAMES]
            if road is not None:
                state[N_STATE:] = road.to_frenet(start["x"], start["y"], start["yaw"])[:2]
        reset_record(self._record, state, self._params_array, self._task, self._profile, self._obs,
                     self._scratch.floats, self._scratch.ints)
        self._trace = [(float(state[S_X]), float(state[S_Y]))]
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), self._get_info(0)

    def step(self, action):
        if type(action) is not np.ndarray:
            try:
                action = np.asarray(action, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"action must be an array of {self._n_action} floats, got {action!r}") from None
        if action.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {action.shape}")
        # One contiguous float64 layout for the kernels (the vector env's; a strided
        # view would not reshape into a block of one); widening a float32 command is
        # exact, and an array already in that layout is not copied.
        action = np.ascontiguousarray(action, dtype=np.float64)
        reward, status = step_record(self._record, action, self._params_array, self._task,
                                     self._profile, self._obs, self._scratch.floats, self._scratch.ints)
        if status == STATUS_INVALID_ACTION:
            raise ValueError(f"action must be finite, got {action!r}")
        if self.render_mode is not None:
            self._trace.append((self._record[S_X], self._record[S_Y]))
            if self.render_mode == "human":
                self.render()
        return self._obs.copy(), reward, status > 0, False, self._get_info(status)

    def _get_info(self, status: int) -> dict[str, Any]:
        info = dict(zip(INFO_KEYS, self._scratch.info_values().tolist()))
        info["termination_reason"] = TERMINATION_REASONS[status]
        return info

    @property
    def state(self) -> np.ndarray:
        """Copy of the physical state (vx, vy, yaw_rate, yaw, x, y) [SI]."""
        return self._record[:N_STATE].copy()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to the env")
            return None
        if self._renderer is None:
            from .rendering import TopDownRenderer
            self._renderer = TopDownRenderer(self.render_mode, self.metadata["render_fps"])
        return self._renderer.render(self.road, self._record[:N_STATE], self.params,
                                     self._scratch.info_values()[I_STEER], self._trace)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        # The renderer holds pygame objects (the module, surfaces, maybe a window) that
        # cannot be pickled or copied; a copy rebuilds its own at its first render().
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


_NO_ROAD = np.zeros((3, 0), dtype=np.float64)


def _validate_reset_options(options) -> dict[str, float] | None:
    if options is None:
        return None
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = set(options) - {"state"}
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; the only option is 'state'")
    state = options.get("state")
    if state is None:
        return None
    if not isinstance(state, dict):
        raise ValueError(f"options['state'] must be a dict, got {type(state).__name__}")
    unknown = set(state) - set(STATE_NAMES)
    if unknown:
        raise ValueError(f"unknown state key(s) {sorted(unknown)}; expected some of {list(STATE_NAMES)}")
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
