"""The catalogue of scenarios: the report's experiments and the standard handling
tests, each a function that builds a :class:`~bicycle_env.studies.scenario.Scenario`
(see :data:`SCENARIOS`):

* the report's experiments: :func:`baseline_validation` (section 2),
  :func:`lateral_acceleration_gain` (3.2), :func:`understeer_pair` (1.2 and 3.3),
  :func:`steer_sweep` (3.4) and the tire curves :data:`TIRE_CURVES_3_1` (3.1);
* handling tests: :func:`iso4138_constant_speed` (steady-state circular driving,
  constant-speed steer ramp), :func:`iso7401_step_steer`, :func:`sine_with_dwell`
  (FMVSS 126), :func:`iso7975_braking_in_turn` (which only load transfer makes more
  than a speed change) and :func:`iso3888_double_lane_change` (closed loop).

The data classes (:mod:`bicycle_env.studies.scenario`) and the runner
(:func:`~bicycle_env.studies.runner.run_scenario`) are re-exported here, so that
``scenarios.run_scenario(scenarios.iso7401_step_steer())`` reads as one thing.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .driver import PathFollower, SpeedHold
from ..vehicle.params import GRAVITY, VehicleParams

from .scenario import (  # noqa: F401  (re-exported)
    CHANNELS,
    REPORT_INITIAL_SPEED,
    finite_real,
    DEFAULT_SCENARIO_DT,
    SMOOTH_INPUT_SPACING,
    STEER_CHANNELS,
    STEP_COUNT_TOLERANCE,
    Scenario,
    Schedule,
    TireSweep,
    Trajectory,
)
from .runner import (  # noqa: F401  (re-exported)
    MAX_RK4_STEP,
    STANDSTILL_TARGET_SPEED,
    env_limits,
    exact_limit,
    make_scenario_env,
    run_scenario,
    substeps_for,
)

# --- the report's experiments -----------------------------------------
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
#: ISO 7975 braking in a turn: the circle's radius [m], the initial lateral
#: acceleration [m/s^2] (the standard's 100 m and 5 m/s^2), the brake deceleration
#: [m/s^2] (one of the standard's series, which runs from about 2 m/s^2 to the
#: limit), the steer ramp's start and end [s], the brake onset [s] (after the steady
#: approach has settled), the brake ramp time [s] and the time recorded after the
#: onset [s] (the standard measures at 1 s).
ISO7975_RADIUS = 100.0
ISO7975_LATERAL_ACCELERATION = 5.0
ISO7975_DECELERATION = 4.0
ISO7975_STEER_RAMP = (0.5, 1.5)
ISO7975_BRAKE_AT = 5.0
ISO7975_BRAKE_RAMP_TIME = 0.15
ISO7975_RECORD_AFTER = 2.0
#: ISO 3888-1: entry speed [m/s] (see the scenario's notes for why not 80 km/h),
#: course length [m] and the straight run-out recorded after it [m].
DLC_SPEED = 60.0 / 3.6
DLC_COURSE_LENGTH = 110.0
DLC_RUN_OUT = 40.0


# Section 3.1: the tire curves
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
    return {"vx": finite_real("speed", speed)}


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


def brake_torques(params: VehicleParams, deceleration: float) -> tuple[float, float]:
    """Front and rear wheel torques [N m] (negative: braking) that decelerate the
    vehicle at ``deceleration`` [m/s^2] on a straight, shared between the axles in
    proportion to their loads under that deceleration (the ideal brake distribution:
    both axles use the same share of their grip)."""
    p = params
    total = p.mass * deceleration
    load_front, load_rear = p.axle_loads(-deceleration)
    front_share = load_front / (load_front + load_rear)
    return (-front_share * total * p.wheel_radius_front, -(1.0 - front_share) * total * p.wheel_radius_rear)


def iso7975_braking_in_turn(speed: float | None = None, params: VehicleParams | None = None,
                            radius: float = ISO7975_RADIUS,
                            lateral_acceleration: float = ISO7975_LATERAL_ACCELERATION,
                            deceleration: float = ISO7975_DECELERATION,
                            brake_at: float = ISO7975_BRAKE_AT,
                            ramp_time: float = ISO7975_BRAKE_RAMP_TIME) -> Scenario:
    """ISO 7975 braking in a turn, open loop: a steady turn at ``lateral_acceleration``
    on a circle of ``radius`` (the speed sqrt(ay R), or ``speed`` if given, held by a
    SpeedHold), then at ``brake_at`` the steer is held and both axles brake at
    ``deceleration`` (:func:`brake_torques`). metrics.braking_in_turn_metrics gives the
    yaw-rate, lateral-acceleration and path-curvature ratios 1 s after the onset."""
    params = params or VehicleParams()
    speed = math.sqrt(lateral_acceleration * radius) if speed is None else finite_real("speed", speed)
    if speed <= 0 or radius <= 0 or lateral_acceleration <= 0 or deceleration <= 0:
        raise ValueError("speed, radius, lateral_acceleration and deceleration must be > 0")
    steer = (lateral_acceleration / speed**2) * params.steady_state_steer(speed, 1.0)
    torque_front, torque_rear = brake_torques(params, deceleration)
    start, end = ISO7975_STEER_RAMP
    return Scenario(
        name="iso7975_braking_in_turn",
        description=(f"ISO 7975 braking in a turn: {lateral_acceleration:g} m/s^2 at {speed:.2f} m/s "
                     f"(steer {steer:.4f} rad), then {deceleration:g} m/s^2 of braking at {brake_at:g} s"),
        duration=brake_at + ISO7975_RECORD_AFTER,
        initial_state=_open_road_start(speed),
        inputs=({"steer": Schedule.ramp(start, end, 0.0, steer),
                 "torque_front": Schedule.step(torque_front, at=brake_at, ramp_time=ramp_time),
                 "torque_rear": Schedule.step(torque_rear, at=brake_at, ramp_time=ramp_time)},),
        controllers={"torque_front": SpeedHold(speed, until=brake_at)},
        reference="ISO 7975 (braking in a turn, open-loop test method)",
        notes=(
            f"The steer for {lateral_acceleration:g} m/s^2 on a {radius:g} m circle comes from linear "
            "theory (delta = (L + K_us V^2 / g) ay / V^2) and is held from the end of its ramp: the "
            "standard finds it in a steady run on the circle; with nonlinear tires the radius differs.",
            "A SpeedHold driver holds the speed until the brake onset, as the standard's driver "
            "holds the initial state; from the onset both torques follow the brake schedule.",
            f"The brakes reach {deceleration:g} m/s^2 on a straight road in {ramp_time:g} s, shared "
            "in proportion to the axle loads under that deceleration; in the turn the tires' side "
            "forces take part of it.",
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
    "iso7975_braking_in_turn": iso7975_braking_in_turn,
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
