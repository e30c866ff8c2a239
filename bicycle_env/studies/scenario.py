"""Handling scenarios as data: input schedules, scenarios, recorded trajectories.

A :class:`Scenario` is plain, frozen data: an initial state, a duration and control
period, and for each vehicle the input schedules over time of the four physical
inputs (front steer [rad], front and rear wheel torque [N m], rear steer [rad]),
each a piecewise-linear :class:`Schedule`; optionally a closed-loop driver on some
channels (:mod:`bicycle_env.studies.driver`) and a road. Its ``notes`` record every choice
made where the source (the report, whose figures were lost in the text
extraction, or a standard that leaves a value to the tester) does not fix one.
Scenarios print readably and round-trip through JSON (:meth:`Scenario.to_dict`).
A :class:`Trajectory` is one vehicle's recorded run.

The report's and the standards' scenarios are in :mod:`bicycle_env.studies.catalogue`;
:mod:`bicycle_env.studies.runner` plays a scenario on the env.

Timing convention. Row k of a trajectory is the env's ``info`` after k steps, at
t_k = k dt; row 0 is the state at reset, with zero inputs. The open-loop input
applied over the step [t_k, t_k+1) is the schedule at the step's midpoint
t_k + dt/2 (the best zero-order hold of a ramp, and exact for a step placed on the
grid), and it is recorded in row k + 1 (``info`` reports the input last applied):
``Trajectory.input_time`` gives those midpoints. A closed-loop channel is computed
from row k's ``info``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .driver import PathFollower, SpeedHold, controller_from_dict
from ..core.layouts import TERMINATION_REASONS
from ..vehicle.dynamics import INPUT_NAMES, N_INPUT, STATE_NAMES
from ..vehicle.params import VehicleParams
from ..vehicle.tires import lateral_force

# --- time grid and integration ----------------------------------------------
#: Initial speed of the report's runs [m/s]. The report never states it (it was in
#: the lost figures); docs/physics.md measures the report's K_us method from 20 m/s.
REPORT_INITIAL_SPEED = 20.0
#: Control period of the catalogue scenarios [s]: 100 Hz resolves the ISO timing
#: figures (response times of about 0.1-0.3 s) to a few per cent by interpolation.
DEFAULT_SCENARIO_DT = 0.01
#: Spacing of the breakpoints a smooth input (a sine) is sampled with [s]: half the
#: default control period, so the midpoint samples lie on the exact curve to
#: 1.5e-5 of the amplitude at 0.7 Hz.
SMOOTH_INPUT_SPACING = 0.005
#: Relative tolerance for duration / dt to count as a whole number of steps.
STEP_COUNT_TOLERANCE = 1e-9

CHANNELS = INPUT_NAMES  # ("steer", "torque_front", "torque_rear", "steer_rear")
STEER_CHANNELS = ("steer", "steer_rear")


def finite_real(name: str, value: Any) -> float:
    """``value`` as a float, refusing what is not a finite real number (naming it)."""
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
        times = tuple(finite_real("Schedule.times[...]", t) for t in self.times)
        values = tuple(finite_real("Schedule.values[...]", v) for v in self.values)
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
        ramp_time = finite_real("ramp_time", ramp_time)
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
            ``{"steer": PathFollower(...)}`` and/or ``{"torque_front": SpeedHold(...)}``;
            a SpeedHold with ``until`` hands its channel to the channel's schedule
            from that time on (the schedule is not used before it).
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
        duration = finite_real("Scenario.duration", self.duration)
        dt = finite_real("Scenario.dt", self.dt)
        if duration <= 0 or dt <= 0:
            raise ValueError(f"Scenario.duration and dt must be > 0 s, got {duration!r} and {dt!r}")
        state = dict(self.initial_state)
        unknown = set(state) - set(STATE_NAMES)
        if unknown:
            raise ValueError(f"unknown initial_state key(s) {sorted(unknown)}; expected some "
                             f"of {list(STATE_NAMES)}")
        state = {k: finite_real(f"initial_state[{k!r}]", v) for k, v in state.items()}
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
                if channel in controllers and getattr(controllers[channel], "until", None) is None:
                    raise ValueError(f"channel {channel!r} has both a schedule and a controller (a SpeedHold "
                                     "with until= hands its channel to the schedule)")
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
        peaks = [v[channel].peak for v in self.inputs if channel in v]
        if isinstance(ctrl, SpeedHold):
            return max([ctrl.max_torque, *peaks])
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
            if torque_ctrl is not None and torque_ctrl.active(t):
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
# Tire curves (a sweep of slip angle, not a time history)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class TireSweep:
    """Lateral axle force against slip angle, for both axles and both tire models.

    Attributes:
        name, description, reference, notes: as for :class:`Scenario`.
        max_slip: the sweep covers slip angles from -max_slip to max_slip [rad].
        n_points: samples in the sweep.
    """

    name: str
    description: str
    max_slip: float
    n_points: int = 401
    reference: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (finite_real("TireSweep.max_slip", self.max_slip) > 0):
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


# ---------------------------------------------------------------------------
# Trajectories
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
        last = infos[-1]
        # The env's info holds the code (numeric_info=True, the default) or the string too.
        if "termination_reason" in last:
            reason = str(last["termination_reason"])
        else:
            reason = TERMINATION_REASONS[int(last.get("termination_code", 0))]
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

    def to_dict(self) -> dict[str, np.ndarray]:
        """``{"time": ..., "vx": ..., ...}``: every array (for ``np.savez``, pandas)."""
        return {"time": self.time.copy(), **{k: v.copy() for k, v in self.data.items()}}
