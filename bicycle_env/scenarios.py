"""Handling scenarios as data, and a runner that plays them on the Gymnasium env.

A :class:`Scenario` is plain, frozen data: an initial state, a duration and control
period, and for each vehicle the input schedules over time of the four physical
inputs (front steer [rad], front and rear wheel torque [N m], rear steer [rad]),
each a piecewise-linear :class:`Schedule`; optionally a closed-loop driver on some
channels (:mod:`bicycle_env.driver`) and a road. Its ``notes`` record every choice
made where the source (the report, whose figures were lost in the text
extraction, or a standard that leaves a value to the tester) does not fix one.
Scenarios print readably and round-trip through JSON (:meth:`Scenario.to_dict`).

:func:`run_scenario` plays a scenario on :class:`~bicycle_env.env.BicyclePlanarEnv`
and returns a :class:`Trajectory`: the time grid and every ``info`` quantity as
arrays. Multi-vehicle scenarios (the report's understeer pair) run one env per
vehicle, stepped in lockstep, and return one trajectory per vehicle.

Timing convention. Row k of a trajectory is the env's ``info`` after k steps, at
t_k = k dt; row 0 is the state at reset, with zero inputs. The open-loop input
applied over the step [t_k, t_k+1) is the schedule at the step's midpoint
t_k + dt/2 (the best zero-order hold of a ramp, and exact for a step placed on the
grid), and it is recorded in row k + 1 (``info`` reports the input last applied):
``Trajectory.input_time`` gives those midpoints. A closed-loop channel is computed
from row k's ``info``.

The catalogue (see :data:`SCENARIOS`):

* the report's experiments: :func:`baseline_validation` (section 2),
  :func:`lateral_acceleration_gain` (3.2), :func:`understeer_pair` (1.2 and 3.3),
  :func:`steer_sweep` (3.4) and the tire curves :data:`TIRE_CURVES_3_1` (3.1);
* handling tests: :func:`iso4138_constant_speed` (steady-state circular driving,
  constant-speed steer ramp), :func:`iso7401_step_steer`, :func:`sine_with_dwell`
  (FMVSS 126) and :func:`iso3888_double_lane_change` (closed loop).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .driver import PathFollower, SpeedHold, controller_from_dict
from .dynamics import INPUT_NAMES, N_INPUT, STATE_NAMES
from .params import GRAVITY, VehicleParams
from .tires import lateral_force

# --- time grid and integration ----------------------------------------------
#: Control period of the catalogue scenarios [s]: 100 Hz resolves the ISO timing
#: figures (response times of about 0.1-0.3 s) to a few per cent by interpolation.
DEFAULT_SCENARIO_DT = 0.01
#: Longest RK4 step the runner takes [s] (the env's default: 0.05 s / 4 substeps).
#: physics.md measures the RK4 error at 1.1e-4 of each state's range with 0.05 s
#: steps; at 0.0125 s it is about 4e-7.
MAX_RK4_STEP = 0.0125
#: Spacing of the breakpoints a smooth input (a sine) is sampled with [s]: half the
#: default control period, so the midpoint samples lie on the exact curve to
#: 1.5e-5 of the amplitude at 0.7 Hz.
SMOOTH_INPUT_SPACING = 0.005
#: Relative tolerance for duration / dt to count as a whole number of steps.
STEP_COUNT_TOLERANCE = 1e-9
#: The env needs a positive target speed; a scenario starting at rest uses this [m/s]
#: (only the observation scaling reads it; the state is given exactly at reset).
STANDSTILL_TARGET_SPEED = 1.0

# --- the report's experiments -----------------------------------------
#: Initial speed of the report's runs [m/s]. The report never states it (it was in
#: the lost figures); physics.md measures the report's K_us method from 20 m/s.
REPORT_INITIAL_SPEED = 20.0
#: Simulated time of the report's runs [s] (its plots' time axes were lost; 10 s
#: shows the K_us drift that physics.md measured at 0.5, 2, 5 and 10 s).
REPORT_DURATION = 10.0
#: Front steer of the understeer pair's two vehicles [rad] (report sections 1.2, 3.3).
UNDERSTEER_PAIR_STEER = (0.09, 0.10)
#: Front wheel torque of the pair [N m]: 100 in section 1.2, 32 in section 3.3.
UNDERSTEER_PAIR_TORQUE_1_2 = 100.0
UNDERSTEER_PAIR_TORQUE_3_3 = 32.0
#: Section 3.4: front steer swept between these [rad] with this front torque [N m].
SWEEP_STEER_RANGE = (-0.2, 0.2)
SWEEP_TORQUE = 2200.0
#: Section 3.4's initial speed [m/s]: 2200 N m accelerates the report's vehicle at
#: 2.2 m/s^2, so 10 m/s ends a 10 s run at about 30 m/s instead of 42 m/s.
SWEEP_INITIAL_SPEED = 10.0
#: Section 2: the steer step [rad], its start and end [s], ramp time [s] and the
#: constant front torque [N m] of the baseline run (all chosen: see its notes).
BASELINE_STEER = 0.05
BASELINE_STEER_ON = 1.0
BASELINE_STEER_OFF = 6.0
BASELINE_RAMP = 0.5
BASELINE_TORQUE = 200.0

# --- handling tests ---------------------------------------------------------
#: 80 km/h [m/s], the test speed of ISO 7401, FMVSS 126 and ISO 3888-1.
ISO_TEST_SPEED = 80.0 / 3.6
#: ISO 4138 constant-speed method: steer ramp start [s], duration [s], and the
#: lateral acceleration its end reaches in linear theory [m/s^2].
ISO4138_RAMP_START = 1.0
ISO4138_RAMP_DURATION = 30.0
ISO4138_TARGET_LATERAL_ACCELERATION = 0.6 * GRAVITY
#: ISO 7401 step steer: steady-state lateral acceleration [m/s^2] (the standard's
#: 4 m/s^2), steer start [s], steer ramp time [s] and time recorded after it [s].
ISO7401_LATERAL_ACCELERATION = 4.0
ISO7401_STEER_START = 0.5
ISO7401_RAMP_TIME = 0.1
ISO7401_SETTLE_TIME = 4.0
#: Sine with dwell (FMVSS 126): frequency [Hz], dwell [s], amplitude as a multiple
#: of the steer that gives 0.3 g in steady state, start of steer [s] and the time
#: recorded after the end of steer [s].
SWD_FREQUENCY = 0.7
SWD_DWELL = 0.5
SWD_REFERENCE_LATERAL_ACCELERATION = 0.3 * GRAVITY
SWD_AMPLITUDE_FACTOR = 6.5
SWD_STEER_START = 0.5
SWD_RECORD_AFTER = 2.5
#: ISO 3888-1: entry speed [m/s] (see the scenario's notes for why not 80 km/h),
#: course length [m] and the straight run-out recorded after it [m].
DLC_SPEED = 60.0 / 3.6
DLC_COURSE_LENGTH = 110.0
DLC_RUN_OUT = 40.0
#: Steer limit of a scenario whose every steer is zero [rad]: any positive value
#: does; a power of two keeps the command exact.
UNUSED_LIMIT = 1.0

CHANNELS = INPUT_NAMES  # ("steer", "torque_front", "torque_rear", "steer_rear")
STEER_CHANNELS = ("steer", "steer_rear")


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


# ---------------------------------------------------------------------------
# Schedules
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Schedule:
    """An input u(t) piecewise linear through breakpoints (t_k, u_k).

    ``times`` [s] must not decrease; a time given twice is a step (the value jumps
    at that instant, right-continuous). Before the first breakpoint the first value
    holds, after the last the last value. Units are the input's: rad for steer,
    N m for torque.
    """

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        times = tuple(_finite("Schedule.times[...]", t) for t in self.times)
        values = tuple(_finite("Schedule.values[...]", v) for v in self.values)
        if len(times) == 0 or len(times) != len(values):
            raise ValueError(f"a Schedule needs as many times as values (>= 1), got "
                             f"{len(times)} and {len(values)}")
        diffs = np.diff(times)
        if np.any(diffs < 0):
            raise ValueError(f"Schedule.times must not decrease, got {times}")
        if np.any((diffs[1:] == 0) & (diffs[:-1] == 0)):
            raise ValueError("a Schedule time may appear at most twice (a step)")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    # --- constructors ---------------------------------------------------------
    @classmethod
    def constant(cls, value: float) -> "Schedule":
        """u(t) = value."""
        return cls((0.0,), (value,))

    @classmethod
    def step(cls, value: float, at: float = 0.0, ramp_time: float = 0.0,
             initial: float = 0.0) -> "Schedule":
        """``initial`` until ``at`` [s], then a linear ramp over ``ramp_time`` [s]
        (0: a step) to ``value``, held after."""
        ramp_time = _finite("ramp_time", ramp_time)
        if ramp_time < 0:
            raise ValueError(f"ramp_time must be >= 0 s, got {ramp_time!r}")
        return cls((at, at + ramp_time), (initial, value))

    @classmethod
    def ramp(cls, start: float, end: float, initial: float, final: float) -> "Schedule":
        """``initial`` until ``start`` [s], linear to ``final`` at ``end`` [s], held after."""
        if not end > start:
            raise ValueError(f"a ramp needs end > start, got {start!r} and {end!r}")
        return cls((start, end), (initial, final))

    @classmethod
    def from_function(cls, func: Callable[[np.ndarray], np.ndarray], start: float,
                      end: float, spacing: float = SMOOTH_INPUT_SPACING) -> "Schedule":
        """Sample a callable u(t) on [start, end] every ``spacing`` [s] (the last
        interval ends exactly at ``end``), so the scenario keeps plain data."""
        if not (end > start and spacing > 0):
            raise ValueError("from_function needs end > start and spacing > 0")
        n = int(math.ceil((end - start) / spacing - STEP_COUNT_TOLERANCE))
        t = np.linspace(start, end, n + 1)
        u = np.asarray(func(t), dtype=np.float64)
        if u.shape != t.shape:
            raise ValueError(f"func must map an array of times to an array of the same "
                             f"shape, got {u.shape} for {t.shape}")
        return cls(tuple(t.tolist()), tuple(u.tolist()))

    def then(self, other: "Schedule") -> "Schedule":
        """This schedule followed by ``other``, whose first breakpoint must not be
        earlier than this one's last (equal times make a step)."""
        if other.times[0] < self.times[-1]:
            raise ValueError("the second schedule must start at or after the first one's end")
        return Schedule(self.times + other.times, self.values + other.values)

    # --- evaluation -----------------------------------------------------------
    def __call__(self, t):
        """u at time(s) t [s]: a float for a scalar t, else an array."""
        times = np.asarray(self.times)
        values = np.asarray(self.values)
        tt = np.asarray(t, dtype=np.float64)
        # side="right" picks the segment after a step at exactly t (right-continuous).
        i = np.clip(np.searchsorted(times, tt, side="right") - 1, 0, len(times) - 1)
        j = np.minimum(i + 1, len(times) - 1)
        span = times[j] - times[i]
        frac = np.where(span > 0, (tt - times[i]) / np.where(span > 0, span, 1.0), 0.0)
        out = values[i] + np.clip(frac, 0.0, 1.0) * (values[j] - values[i])
        return float(out) if out.ndim == 0 else out

    @property
    def peak(self) -> float:
        """max |u| over all time (a piecewise-linear function peaks at a breakpoint)."""
        return float(np.max(np.abs(self.values)))

    def to_dict(self) -> dict[str, list[float]]:
        return {"times": list(self.times), "values": list(self.values)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Sequence[float]]) -> "Schedule":
        return cls(tuple(data["times"]), tuple(data["values"]))

    def __repr__(self) -> str:
        n = len(self.times)
        if n <= 6:
            pts = ", ".join(f"({t:g}, {v:g})" for t, v in zip(self.times, self.values))
        else:
            pts = (f"({self.times[0]:g}, {self.values[0]:g}), ... {n - 2} more ..., "
                   f"({self.times[-1]:g}, {self.values[-1]:g})")
        return f"Schedule[{pts}]"


# ---------------------------------------------------------------------------
# Scenarios
# ---------------------------------------------------------------------------

Controller = PathFollower | SpeedHold
#: Which controller may drive which channel.
CONTROLLER_CHANNELS = {PathFollower: ("steer",), SpeedHold: ("torque_front",)}


@dataclass(frozen=True)
class Scenario:
    """A manoeuvre as data.

    Attributes:
        name: identifier (the catalogue key).
        description: one line saying what it is.
        duration: simulated time [s].
        dt: control period [s]; inputs are held over each period.
        initial_state: start values of ``vx, vy, yaw_rate, yaw, x, y`` [SI]; missing
            keys are 0.
        inputs: one mapping per vehicle from channel (``steer``, ``torque_front``,
            ``torque_rear``, ``steer_rear``) to :class:`Schedule`; a channel missing
            from it and from ``controllers`` is held at 0. The number of mappings is
            the vehicle count: the understeer pair has two, run in lockstep.
        controllers: closed-loop channels, the same for every vehicle:
            ``{"steer": PathFollower(...)}`` and/or ``{"torque_front": SpeedHold(...)}``.
        road: ``None`` (open road, the report's open-loop vehicle) or a road name the
            env accepts (``"double_lane_change"``, ...).
        reference: the report section or standard it reproduces.
        notes: every choice made where the source did not fix a value.
    """

    name: str
    description: str
    duration: float
    dt: float = DEFAULT_SCENARIO_DT
    initial_state: Mapping[str, float] = field(default_factory=lambda: {"vx": REPORT_INITIAL_SPEED})
    inputs: tuple[Mapping[str, Schedule], ...] = ({},)
    controllers: Mapping[str, Controller] = field(default_factory=dict)
    road: str | None = None
    reference: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        duration = _finite("Scenario.duration", self.duration)
        dt = _finite("Scenario.dt", self.dt)
        if duration <= 0 or dt <= 0:
            raise ValueError(f"Scenario.duration and dt must be > 0 s, got {duration!r} and {dt!r}")
        state = dict(self.initial_state)
        unknown = set(state) - set(STATE_NAMES)
        if unknown:
            raise ValueError(f"unknown initial_state key(s) {sorted(unknown)}; expected some "
                             f"of {list(STATE_NAMES)}")
        state = {k: _finite(f"initial_state[{k!r}]", v) for k, v in state.items()}
        inputs = tuple(dict(v) for v in self.inputs)
        if not inputs:
            raise ValueError("a Scenario needs at least one vehicle (one inputs mapping)")
        controllers = dict(self.controllers)
        for channel, ctrl in controllers.items():
            allowed = CONTROLLER_CHANNELS.get(type(ctrl))
            if allowed is None:
                raise ValueError(f"controllers[{channel!r}] must be a PathFollower or SpeedHold, "
                                 f"got {type(ctrl).__name__}")
            if channel not in allowed:
                raise ValueError(f"a {type(ctrl).__name__} drives {allowed}, not {channel!r}")
        if "steer" in controllers and self.road is None:
            raise ValueError("a PathFollower needs a road: set Scenario.road")
        for k, vehicle_inputs in enumerate(inputs):
            for channel, schedule in vehicle_inputs.items():
                if channel not in CHANNELS:
                    raise ValueError(f"unknown input channel {channel!r}; expected one of {CHANNELS}")
                if not isinstance(schedule, Schedule):
                    raise ValueError(f"inputs[{k}][{channel!r}] must be a Schedule, got "
                                     f"{type(schedule).__name__}")
                if channel in controllers:
                    raise ValueError(f"channel {channel!r} has both a schedule and a controller")
                if channel in STEER_CHANNELS and schedule.peak >= 0.5 * math.pi:
                    raise ValueError(f"inputs[{k}][{channel!r}] reaches {schedule.peak} rad; "
                                     "steer must stay below pi/2")
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "initial_state", state)
        object.__setattr__(self, "inputs", inputs)
        object.__setattr__(self, "controllers", controllers)
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))

    def __hash__(self) -> int:
        # The mappings are dicts (picklable, printable); hash the serialised form.
        return hash(self.to_json(sort_keys=True))

    # --- derived ----------------------------------------------------------------
    @property
    def n_vehicles(self) -> int:
        """Vehicles run in lockstep (2 for the understeer pair)."""
        return len(self.inputs)

    @property
    def n_steps(self) -> int:
        """Control periods in ``duration`` (rounded up)."""
        return int(math.ceil(self.duration / self.dt - STEP_COUNT_TOLERANCE))

    @property
    def initial_speed(self) -> float:
        """Initial Vx [m/s]."""
        return float(self.initial_state.get("vx", 0.0))

    def time_grid(self) -> np.ndarray:
        """Sample times t_k = k dt [s], k = 0 ... n_steps."""
        return np.arange(self.n_steps + 1) * self.dt

    def schedule(self, channel: str, vehicle: int = 0) -> Schedule | None:
        """The open-loop schedule of a channel (None if held at 0 or closed loop)."""
        if channel not in CHANNELS:
            raise ValueError(f"unknown input channel {channel!r}; expected one of {CHANNELS}")
        return self.inputs[vehicle].get(channel)

    def input_peak(self, channel: str) -> float:
        """Largest |input| a channel can take over all vehicles [rad or N m]: the
        schedule's peak or the controller's saturation limit."""
        ctrl = self.controllers.get(channel)
        if isinstance(ctrl, PathFollower):
            return ctrl.max_steer
        if isinstance(ctrl, SpeedHold):
            return ctrl.max_torque
        peaks = [v[channel].peak for v in self.inputs if channel in v]
        return max(peaks, default=0.0)

    def inputs_at(self, t: float, info: Mapping[str, float] | None = None, road=None,
                  params: VehicleParams | None = None, vehicle: int = 0) -> np.ndarray:
        """The physical inputs (steer, torque_front, torque_rear, steer_rear) [SI] to
        hold over the control period starting at ``t`` [s].

        Open-loop channels are sampled at the period's midpoint; closed-loop ones are
        computed from ``info`` (the env's info at ``t``), the env's ``road`` and
        ``params``.
        """
        u = np.zeros(N_INPUT)
        mid = t + 0.5 * self.dt
        for k, channel in enumerate(CHANNELS):
            schedule = self.inputs[vehicle].get(channel)
            if schedule is not None:
                u[k] = schedule(mid)
        if self.controllers:
            if info is None:
                raise ValueError(f"scenario {self.name!r} is closed loop: inputs_at needs info")
            params = params or VehicleParams()
            steer_ctrl = self.controllers.get("steer")
            if steer_ctrl is not None:
                u[0] = steer_ctrl.steer(info, road, params)
            torque_ctrl = self.controllers.get("torque_front")
            if torque_ctrl is not None:
                u[1] = torque_ctrl.torque(info, params)
        return u

    # --- serialisation ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (see :meth:`from_dict`)."""
        return {
            "name": self.name,
            "description": self.description,
            "duration": self.duration,
            "dt": self.dt,
            "initial_state": dict(self.initial_state),
            "inputs": [{c: s.to_dict() for c, s in v.items()} for v in self.inputs],
            "controllers": {c: ctrl.to_dict() for c, ctrl in self.controllers.items()},
            "road": self.road,
            "reference": self.reference,
            "notes": list(self.notes),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Scenario":
        data = dict(data)
        data["inputs"] = tuple({c: Schedule.from_dict(s) for c, s in v.items()}
                               for v in data.get("inputs", [{}]))
        data["controllers"] = {c: controller_from_dict(d)
                               for c, d in data.get("controllers", {}).items()}
        data["notes"] = tuple(data.get("notes", ()))
        return cls(**data)

    def to_json(self, **kwargs) -> str:
        return json.dumps(self.to_dict(), **kwargs)

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed (validated like a new instance)."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> str:
        """A readable multi-line summary: inputs, controllers and notes."""
        lines = [f"{self.name}: {self.description}",
                 f"  reference: {self.reference or '-'}",
                 f"  duration {self.duration:g} s, dt {self.dt:g} s, initial state {self.initial_state}",
                 f"  road: {self.road}"]
        for k, vehicle_inputs in enumerate(self.inputs):
            for channel, schedule in vehicle_inputs.items():
                lines.append(f"  vehicle {k} {channel}: {schedule!r}")
        for channel, ctrl in self.controllers.items():
            lines.append(f"  {channel}: {ctrl!r}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


# ---------------------------------------------------------------------------
# Section 3.1: tire curves (a sweep of slip angle, not a time history)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class TireSweep:
    """Lateral axle force against slip angle, for both axles and both tire models.

    Attributes:
        name, description, reference, notes: as for :class:`Scenario`.
        max_slip: the sweep covers [-max_slip, max_slip] [rad].
        n_points: samples in the sweep.
    """

    name: str
    description: str
    max_slip: float
    n_points: int = 401
    reference: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (_finite("TireSweep.max_slip", self.max_slip) > 0):
            raise ValueError(f"TireSweep.max_slip must be > 0 rad, got {self.max_slip!r}")
        if isinstance(self.n_points, bool) or not isinstance(self.n_points, int) or self.n_points < 2:
            raise ValueError(f"TireSweep.n_points must be an integer >= 2, got {self.n_points!r}")

    def evaluate(self, params: VehicleParams | None = None) -> dict[str, np.ndarray]:
        """``slip`` [rad] and ``{linear,nonlinear}_{front,rear}`` lateral forces [N]."""
        p = params or VehicleParams()
        slip = np.linspace(-self.max_slip, self.max_slip, self.n_points)
        out = {"slip": slip}
        axles = (("front", p.cornering_stiffness_front, p.static_load_front),
                 ("rear", p.cornering_stiffness_rear, p.static_load_rear))
        for tire in ("linear", "nonlinear"):
            for axle, stiffness, load in axles:
                out[f"{tire}_{axle}"] = lateral_force(tire, slip, stiffness, load, p.mu, p.shape_factor)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "notes": list(self.notes)}


TIRE_CURVES_3_1 = TireSweep(
    name="tire_curves",
    description="Lateral tire force against slip angle, linear and nonlinear, front and rear axle",
    max_slip=0.6,
    reference="report section 3.1 (Fig. 'Variation of lateral tire force with side slip angle')",
    notes=(
        "The report plots the curves its vehicles visited; the slip range is not given. "
        "+-0.6 rad spans both nonlinear peaks (alpha* = 2 mu Fz / C_alpha: 0.359 rad front, "
        "0.178 rad rear for the report's vehicle with mu = 1) and the fall beyond them.",
        "mu is not given by the report; VehicleParams.mu (1.0, dry asphalt) is used.",
        "The report's figure also shows the operating points of its runs; "
        "report.py overlays those of the section 3.4 runs.",
    ),
)


# ---------------------------------------------------------------------------
# The catalogue
# ---------------------------------------------------------------------------

def steady_state_lateral_gain(speed: float, params: VehicleParams | None = None) -> float:
    """Linear-theory steady-state ay / (g delta) at ``speed`` [m/s]: V^2/(g L + K_us V^2).
    Used only to size the handling tests' steer amplitudes (as a test driver would,
    from a prior steady-state run)."""
    p = params or VehicleParams()
    return speed * speed / (GRAVITY * p.wheelbase + p.understeer_gradient * speed * speed)


def _open_road_start(speed: float) -> dict[str, float]:
    return {"vx": _finite("speed", speed)}


def baseline_validation(speed: float = REPORT_INITIAL_SPEED) -> Scenario:
    """Section 2: the run the report uses to validate its baseline model."""
    steer = Schedule((BASELINE_STEER_ON, BASELINE_STEER_ON + BASELINE_RAMP,
                      BASELINE_STEER_OFF, BASELINE_STEER_OFF + BASELINE_RAMP),
                     (0.0, BASELINE_STEER, BASELINE_STEER, 0.0))
    return Scenario(
        name="baseline_validation",
        description="Steer on, hold, steer off at constant front torque: the baseline model's check",
        duration=REPORT_DURATION,
        initial_state=_open_road_start(speed),
        inputs=({"steer": steer, "torque_front": Schedule.constant(BASELINE_TORQUE)},),
        reference="report section 2 (inputs and outputs of the baseline model)",
        notes=(
            "The report's section 2 shows its four inputs (front steer, rear steer, front and "
            "rear torque) only as lost figures. Chosen: front steer 0 -> 0.05 rad ramped over "
            "0.5 s from 1 s, held, back to 0 over 0.5 s from 6 s; front torque 200 N m "
            "throughout; rear torque 0 and rear steer 0 (the report holds rear steer at 0).",
            f"Initial speed {speed:g} m/s (not given in the text).",
        ),
    )


def lateral_acceleration_gain(speed: float = REPORT_INITIAL_SPEED,
                              steer: float = UNDERSTEER_PAIR_STEER[0],
                              torque: float = UNDERSTEER_PAIR_TORQUE_3_3) -> Scenario:
    """Section 3.2: Linear Vehicle 1's run, from which the report plots both sides of
    Gacc = (ay/g)/delta_f = Vx^2/(g L + Vx^2 K_us) against time."""
    return Scenario(
        name="lateral_acceleration_gain",
        description="Step front steer with a constant front torque; Gacc LHS and RHS against time",
        duration=REPORT_DURATION,
        initial_state=_open_road_start(speed),
        inputs=({"steer": Schedule.step(steer), "torque_front": Schedule.constant(torque)},),
        reference="report section 3.2 (Linear Vehicle 1) and section 4.4",
        notes=(
            f"Input 1 (front steer) was a lost figure. Chosen: a step to {steer:g} rad at t = 0, "
            "held: Linear Vehicle 1 also feeds the report's K_us block (section 4.1), whose first "
            "vehicle steers 0.09 rad.",
            f"Input 2 (front force) was a lost figure. Chosen: {torque:g} N m front torque, the "
            "section 3.3 value for the same vehicle. Inputs 3 and 4 (rear force, rear steer) "
            "are 0 as the report states.",
            f"Initial speed {speed:g} m/s (not given in the text).",
            "The report describes the LHS as 'huge (negative)' at first. With the sign typo "
            "of its eq. 6/7 corrected (physics.md) the first lateral acceleration has the sign "
            "of the steer, so the LHS starts positive, near C_alpha_f / (m g) = 2.53, and rises "
            "to the RHS; a negative start is what the typo's -Fyf cos delta gives.",
        ),
    )


def understeer_pair(torque: float = UNDERSTEER_PAIR_TORQUE_1_2,
                    speed: float = REPORT_INITIAL_SPEED,
                    steer: tuple[float, float] = UNDERSTEER_PAIR_STEER) -> Scenario:
    """Sections 1.2 and 3.3: two linear vehicles at delta_f = 0.09 and 0.10 rad with the
    same front torque, run in lockstep; the report's K_us formula compares them."""
    section = {UNDERSTEER_PAIR_TORQUE_1_2: "1.2", UNDERSTEER_PAIR_TORQUE_3_3: "3.3"}.get(torque)
    name = f"understeer_pair_{section.replace('.', '_')}" if section else "understeer_pair"
    return Scenario(
        name=name,
        description=(f"Two vehicles, front steer {steer[0]:g} and {steer[1]:g} rad, "
                     f"front torque {torque:g} N m each, for the report's K_us formula"),
        duration=REPORT_DURATION,
        initial_state=_open_road_start(speed),
        inputs=tuple({"steer": Schedule.step(d), "torque_front": Schedule.constant(torque)}
                     for d in steer),
        reference=(f"report section {section}" if section else "report sections 1.2/3.3"),
        notes=(
            "Steer is a step at t = 0, held (the report gives constant angles).",
            f"Initial speed {speed:g} m/s for both vehicles (not given in the text; physics.md "
            "measures the method's drift from 20 m/s).",
            "Rear torque and rear steer are 0 as the report states.",
            "The two vehicles slow down at different rates (the front tire force has a "
            "longitudinal component -Fyf sin delta), which the formula's single speed V ignores: "
            "its K_us drifts upward with time (physics.md; metrics.kus_report_method).",
        ),
    )


def steer_sweep(speed: float = SWEEP_INITIAL_SPEED, duration: float = REPORT_DURATION,
                steer_range: tuple[float, float] = SWEEP_STEER_RANGE,
                torque: float = SWEEP_TORQUE) -> Scenario:
    """Section 3.4: front steer swept from -0.2 to 0.2 rad with 2200 N m front torque;
    the report compares Vx, Vy, r and psi of a linear and a nonlinear vehicle."""
    return Scenario(
        name="steer_sweep",
        description=(f"Front steer ramped {steer_range[0]:g} -> {steer_range[1]:g} rad with "
                     f"{torque:g} N m front torque (run once per tire model)"),
        duration=duration,
        initial_state=_open_road_start(speed),
        inputs=({"steer": Schedule((0.0, duration), steer_range),
                 "torque_front": Schedule.constant(torque)},),
        reference="report section 3.4 (Linear Vehicle 2 against the Non-Linear Vehicle)",
        notes=(
            "The report says only 'front steer angle -0.2 to 0.2' (its 'delta_r' is a typo for "
            "delta_f). Chosen: a linear ramp from -0.2 rad at t = 0 to +0.2 rad at the end.",
            f"Duration {duration:g} s and initial speed {speed:g} m/s are not given. 2200 N m "
            "at the front wheels accelerates the vehicle at about 2.2 m/s^2, so a slow start "
            "keeps the end speed near 30 m/s.",
            "The comparison needs both tire models: report.py runs this scenario twice.",
        ),
    )


def iso4138_constant_speed(speed: float = REPORT_INITIAL_SPEED,
                           params: VehicleParams | None = None,
                           max_lateral_acceleration: float = ISO4138_TARGET_LATERAL_ACCELERATION,
                           ramp_duration: float = ISO4138_RAMP_DURATION) -> Scenario:
    """ISO 4138 steady-state circular driving, constant-speed method: a slow front
    steer ramp at a held speed; the understeer gradient is the slope of
    delta - L ay / V^2 against ay / g (metrics.iso4138_metrics)."""
    steer_end = max_lateral_acceleration / GRAVITY / steady_state_lateral_gain(speed, params)
    end = ISO4138_RAMP_START + ramp_duration
    return Scenario(
        name="iso4138_constant_speed",
        description=(f"ISO 4138 constant-speed steer ramp 0 -> {steer_end:.4f} rad over "
                     f"{ramp_duration:g} s at {speed:g} m/s"),
        duration=end,
        initial_state=_open_road_start(speed),
        inputs=({"steer": Schedule.ramp(ISO4138_RAMP_START, end, 0.0, steer_end)},),
        controllers={"torque_front": SpeedHold(speed)},
        reference="ISO 4138 (steady-state circular driving behaviour), constant-speed test method",
        notes=(
            "Of the ISO 4138 methods (constant radius, constant steer, constant speed) the "
            "constant-speed steer ramp is used: it needs no path controller and gives the whole "
            "curve delta(ay) in one quasi-steady run.",
            "Road-wheel angle stands in for steering-wheel angle (the model has no steering "
            "ratio), so the gradient is in rad of road-wheel steer per g.",
            f"The ramp reaches {max_lateral_acceleration / GRAVITY:g} g in linear theory at its end "
            f"after {ramp_duration:g} s (ay rate about "
            f"{max_lateral_acceleration / ramp_duration:.2f} m/s^3): slow enough that the "
            "response lags the ramp by a constant, which a regression with intercept removes.",
            "A SpeedHold driver keeps Vx at the test speed (the standard's constant speed).",
        ),
    )


def iso7401_step_steer(speed: float = ISO_TEST_SPEED, params: VehicleParams | None = None,
                       lateral_acceleration: float = ISO7401_LATERAL_ACCELERATION,
                       ramp_time: float = ISO7401_RAMP_TIME,
                       hold_speed: bool = True) -> Scenario:
    """ISO 7401 step steer: a fast ramp to a steer giving ``lateral_acceleration`` in
    steady state; metrics.step_steer_metrics gives response time, peak response time
    and overshoot of the yaw rate (and lateral acceleration)."""
    steer = lateral_acceleration / GRAVITY / steady_state_lateral_gain(speed, params)
    controllers = {"torque_front": SpeedHold(speed)} if hold_speed else {}
    return Scenario(
        name="iso7401_step_steer",
        description=(f"ISO 7401 step steer to {steer:.4f} rad ({ramp_time:g} s ramp) at {speed:g} m/s"),
        duration=ISO7401_STEER_START + ramp_time + ISO7401_SETTLE_TIME,
        initial_state=_open_road_start(speed),
        inputs=({"steer": Schedule.step(steer, at=ISO7401_STEER_START, ramp_time=ramp_time)},),
        controllers=controllers,
        reference="ISO 7401 (lateral transient response, step steer input)",
        notes=(
            f"Steer amplitude from linear theory for {lateral_acceleration:g} m/s^2 steady-state "
            "lateral acceleration (the standard's 4 m/s^2); the standard finds it in a trial run.",
            f"Ramp time {ramp_time:g} s (the standard asks for a ramp as fast as possible, "
            "0.05-0.15 s); the time reference is 50 % of the steer.",
            ("A SpeedHold driver keeps Vx at the test speed, so the steady state is that of the "
             "test speed and not of a slowly decaying one." if hold_speed else
             "Torque 0: the speed decays slowly through the turn."),
            "Road-wheel angle stands in for steering-wheel angle.",
        ),
    )


def sine_with_dwell_steer(amplitude: float, start: float = SWD_STEER_START,
                          frequency: float = SWD_FREQUENCY, dwell: float = SWD_DWELL) -> Schedule:
    """The FMVSS 126 sine-with-dwell steer: A sin(2 pi f (t - start)) for 3/4 period,
    a ``dwell`` [s] at the second peak (-A), then the last 1/4 period back to 0."""
    period = 1.0 / frequency
    omega = 2.0 * math.pi * frequency
    first = Schedule.from_function(lambda t: amplitude * np.sin(omega * (t - start)),
                                   start, start + 0.75 * period)
    dwell_end = start + 0.75 * period + dwell
    last = Schedule.from_function(lambda t: amplitude * np.sin(omega * (t - start - dwell)),
                                  dwell_end, start + period + dwell)
    # Pin the corners (sin(2 pi) is 2e-16, not 0): the steer starts and ends at exactly
    # 0 and dwells at exactly -A.
    values = (0.0, *first.values[1:-1], -amplitude, -amplitude, *last.values[1:-1], 0.0)
    return Schedule(first.times + last.times, values)


def sine_with_dwell(speed: float = ISO_TEST_SPEED, params: VehicleParams | None = None,
                    amplitude: float | None = None,
                    amplitude_factor: float = SWD_AMPLITUDE_FACTOR) -> Scenario:
    """FMVSS 126 sine with dwell at 0.7 Hz with a 500 ms dwell; metrics.sine_with_dwell_metrics
    gives the yaw-rate ratios 1.0 s and 1.75 s after the end of steer."""
    if amplitude is None:
        amplitude = amplitude_factor * SWD_REFERENCE_LATERAL_ACCELERATION / GRAVITY / \
            steady_state_lateral_gain(speed, params)
    steer_end = SWD_STEER_START + 1.0 / SWD_FREQUENCY + SWD_DWELL
    return Scenario(
        name="sine_with_dwell",
        description=(f"Sine with dwell, {SWD_FREQUENCY:g} Hz, {SWD_DWELL * 1e3:g} ms dwell, "
                     f"amplitude {amplitude:.4f} rad at {speed:g} m/s"),
        duration=steer_end + SWD_RECORD_AFTER,
        initial_state=_open_road_start(speed),
        inputs=({"steer": sine_with_dwell_steer(amplitude)},),
        reference="FMVSS No. 126 (ESC), sine with dwell manoeuvre; yaw-rate ratios at 1.0 and 1.75 s",
        notes=(
            f"Amplitude {amplitude_factor:g} x the steer that gives 0.3 g in steady state "
            "(FMVSS 126 increases it from 1.5 A to 6.5 A; the largest decides). A comes from "
            "linear theory here instead of the standard's slowly increasing steer test.",
            "The first lobe steers left (positive); the dwell is at the negative peak.",
            "Torque 0: the standard's vehicle coasts (throttle released) at 80 km/h.",
            "Road-wheel angle stands in for steering-wheel angle.",
        ),
    )


def iso3888_double_lane_change(speed: float = DLC_SPEED,
                               follower: PathFollower | None = None) -> Scenario:
    """ISO 3888-1 double lane change driven by the reference path follower along the
    course centreline (``Road.double_lane_change``) at a held speed."""
    duration = (DLC_COURSE_LENGTH + DLC_RUN_OUT) / speed
    return Scenario(
        name="iso3888_double_lane_change",
        description=f"ISO 3888-1 double lane change at {speed * 3.6:g} km/h, path follower + speed hold",
        duration=duration,
        initial_state=_open_road_start(speed),
        controllers={"steer": follower or PathFollower(), "torque_front": SpeedHold(speed)},
        road="double_lane_change",
        reference="ISO 3888-1 (severe lane change, double lane change track)",
        notes=(
            f"Entry speed {speed * 3.6:g} km/h instead of the standard's 80 km/h: the course here "
            "is a smooth centreline (half-cosine transitions, Road.double_lane_change) whose peak "
            "curvature (0.0276 1/m) needs 1.4 g at 80 km/h, more than mu = 1 gives. A driver who "
            "uses the cone lanes' width gets through at 80 km/h with less; this follower keeps to "
            "the centreline.",
            "The vehicle starts at the course entry at speed, on the centreline.",
            "A SpeedHold driver holds Vx (the standard releases the throttle at entry).",
            "Cone lanes for the metrics: widths 1.1 w + 0.25, 1.2 w + 0.25, 1.3 w + 0.25 m for "
            "sections 1, 3, 5, w the vehicle width (metrics.DLC_VEHICLE_WIDTH, an assumption: the "
            "report gives none), centred on the centreline.",
        ),
    )


#: Scenario factories by name; each takes keyword overrides (speed, ...).
SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "baseline_validation": baseline_validation,
    "lateral_acceleration_gain": lateral_acceleration_gain,
    "understeer_pair_1_2": lambda **kw: understeer_pair(torque=UNDERSTEER_PAIR_TORQUE_1_2, **kw),
    "understeer_pair_3_3": lambda **kw: understeer_pair(torque=UNDERSTEER_PAIR_TORQUE_3_3, **kw),
    "steer_sweep": steer_sweep,
    "iso4138_constant_speed": iso4138_constant_speed,
    "iso7401_step_steer": iso7401_step_steer,
    "sine_with_dwell": sine_with_dwell,
    "iso3888_double_lane_change": iso3888_double_lane_change,
}


def make_scenario(name: str, **kwargs) -> Scenario:
    """A catalogue scenario by name (see :data:`SCENARIOS`), e.g.
    ``make_scenario("iso7401_step_steer", speed=25.0)``."""
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; expected one of {sorted(SCENARIOS)}") from None
    return factory(**kwargs)


# ---------------------------------------------------------------------------
# Trajectories and the runner
# ---------------------------------------------------------------------------

@dataclass
class Trajectory:
    """One vehicle's recorded run: ``time`` [s] and every ``info`` quantity as arrays.

    ``data`` maps each numeric ``info`` key (``vx, vy, yaw_rate, yaw, x, y, ay,
    alpha_front, ..., steer, torque_front, ...``; see the env's docs) to a float64
    array aligned with ``time``. ``traj["ay"]`` reads one. ``termination_reason`` is
    the env's (empty if it ran to the end).
    """

    time: np.ndarray
    data: dict[str, np.ndarray]
    dt: float
    scenario: str = ""
    tire: str = "linear"
    params: VehicleParams = field(default_factory=VehicleParams)
    termination_reason: str = ""

    @classmethod
    def from_infos(cls, infos: Sequence[Mapping[str, Any]], dt: float, **kwargs) -> "Trajectory":
        """Stack a list of env infos (the first at t = 0) sampled every ``dt`` [s]."""
        if not infos:
            raise ValueError("a Trajectory needs at least one info")
        keys = [k for k, v in infos[0].items()
                if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)]
        data = {k: np.array([float(info[k]) for info in infos]) for k in keys}
        reason = str(infos[-1].get("termination_reason", ""))
        kwargs.setdefault("termination_reason", reason)
        return cls(time=np.arange(len(infos)) * dt, data=data, dt=dt, **kwargs)

    def __getitem__(self, key: str) -> np.ndarray:
        if key == "time":
            return self.time
        try:
            return self.data[key]
        except KeyError:
            raise KeyError(f"{key!r} is not recorded; recorded: {sorted(self.data)}") from None

    def __contains__(self, key: str) -> bool:
        return key == "time" or key in self.data

    def __len__(self) -> int:
        return len(self.time)

    def keys(self) -> list[str]:
        return ["time", *self.data]

    @property
    def speed(self) -> np.ndarray:
        """Absolute speed sqrt(vx^2 + vy^2) [m/s]."""
        return np.hypot(self.data["vx"], self.data["vy"])

    @property
    def input_time(self) -> np.ndarray:
        """Midpoint [s] of the control period whose input row k records (t_k - dt/2)."""
        return self.time - 0.5 * self.dt

    def value_at(self, key: str, t: float) -> float:
        """``key`` linearly interpolated at time ``t`` [s]."""
        return float(np.interp(t, self.time, self[key]))

    def to_dict(self) -> dict[str, np.ndarray]:
        """``{"time": ..., "vx": ..., ...}``: every array (for ``np.savez``, pandas)."""
        return {"time": self.time.copy(), **{k: v.copy() for k, v in self.data.items()}}


def exact_limit(peak: float, below: float | None = None) -> float:
    """The smallest power of two >= ``peak`` (at least 2^-20): with it as the env's
    limit, the command input / limit and the env's command * limit are exact in
    binary floating point, so the env applies exactly the scheduled input. If that
    power of two is not below ``below`` (steer must stay under pi/2), ``peak``
    itself is returned (then the round trip is exact to 1 ulp)."""
    if peak <= 0:
        return UNUSED_LIMIT
    limit = 2.0 ** max(math.ceil(math.log2(peak)), -20)
    if below is not None and limit >= below:
        if peak >= below:
            raise ValueError(f"an input peak of {peak!r} is not below the limit {below!r}")
        return peak
    return limit


def env_limits(scenario: Scenario) -> dict[str, float]:
    """The env keyword limits (max_steer, max_torque, max_torque_rear,
    max_steer_rear) that let it apply every input of ``scenario`` exactly."""
    half_pi = 0.5 * math.pi
    return {
        "max_steer": exact_limit(scenario.input_peak("steer"), half_pi),
        "max_torque": exact_limit(scenario.input_peak("torque_front")),
        "max_torque_rear": exact_limit(scenario.input_peak("torque_rear")),
        "max_steer_rear": exact_limit(scenario.input_peak("steer_rear"), half_pi),
    }


def substeps_for(dt: float) -> int:
    """RK4 substeps per control period so that no step exceeds MAX_RK4_STEP; even and
    at least 2, as the env requires (its road coordinates step at mid-period)."""
    n = max(1, int(math.ceil(dt / MAX_RK4_STEP - STEP_COUNT_TOLERANCE)))
    return n + n % 2


def make_scenario_env(scenario: Scenario, params: VehicleParams | None = None,
                      tire: str = "linear", slip: str = "small_angle",
                      substeps: int | None = None, **env_kwargs):
    """A :class:`~bicycle_env.env.BicyclePlanarEnv` set up for ``scenario``: its road,
    control period, four-input action and limits that apply the inputs exactly."""
    from .env import BicyclePlanarEnv

    speed = scenario.initial_speed
    kwargs = dict(params=params, tire=tire, slip=slip, road=scenario.road,
                  target_speed=speed if speed > 0 else STANDSTILL_TARGET_SPEED,
                  dt=scenario.dt, substeps=substeps or substeps_for(scenario.dt),
                  full_inputs=True, **env_limits(scenario))
    kwargs.update(env_kwargs)
    return BicyclePlanarEnv(**kwargs)


def run_scenario(scenario: Scenario, params: VehicleParams | None = None, tire: str = "linear",
                 slip: str = "small_angle", substeps: int | None = None, **env_kwargs):
    """Play ``scenario`` on BicyclePlanarEnv and record it.

    Args:
        scenario: what to run.
        params: the vehicle (default: the report's).
        tire: ``"linear"`` or ``"nonlinear"``.
        slip: the env's slip-angle model.
        substeps: RK4 steps per control period (default: enough for MAX_RK4_STEP).
        **env_kwargs: passed on to the env (they override the runner's choices).

    Returns:
        A :class:`Trajectory` for a one-vehicle scenario; for an n-vehicle scenario a
        tuple of n trajectories on the same time grid (the vehicles are stepped in
        lockstep, one env each). A run stops early if the env terminates (only on a
        road: off lane, spin-out, road end); ``termination_reason`` says why.
    """
    from .wrappers import ScenarioReplay

    params = params or VehicleParams()
    replays = [ScenarioReplay(make_scenario_env(scenario, params, tire, slip, substeps, **env_kwargs),
                              scenario, vehicle=k) for k in range(scenario.n_vehicles)]
    for replay in replays:
        replay.reset()
    running = list(replays)
    while running:
        for replay in list(running):
            _, _, terminated, truncated, _ = replay.step(None)
            if terminated or truncated:
                running.remove(replay)
    trajectories = tuple(replay.trajectory() for replay in replays)
    for replay in replays:
        replay.close()
    return trajectories[0] if scenario.n_vehicles == 1 else trajectories
