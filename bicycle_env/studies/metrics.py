"""Handling metrics: the report's Gacc and K_us, and the ISO test figures.

Everything here reads recorded runs: a :class:`~bicycle_env.studies.catalogue.Trajectory`
(anything with ``traj["ay"]``-style arrays, ``.time``, ``.dt`` and ``.params``), or a
stream of env ``info`` dicts (:class:`HandlingEstimator`, for training-time
monitoring). Nothing here integrates the model, so every number is a measurement of
the simulated vehicle, checked in the tests against closed forms.

Lateral acceleration gain (report sections 1.3, 3.2), both sides as time series::

    LHS  Gacc = (ay / g) / delta_f                 (gacc_lhs)
    RHS  Gacc = Vx^2 / (g L + Vx^2 K_us)          (gacc_rhs)

Understeer coefficient K_us [rad/g], three ways:

* :func:`kus_analytic`: Fzf / Caf - Fzr / Car from the parameters (linear range).
* :func:`kus_report_method`: exactly the report's two-vehicle formula (section 1.2)
  ``g (delta2 - delta1) / (ay2 - ay1) - g L / V^2``, V the mean of the two absolute
  speeds, as a time series. It assumes both vehicles run at one speed; they do not
  (the steered tire's drag differs), so it drifts upward with time: 0.099 at 0.5 s to
  0.198 at 10 s from 20 m/s with 100 N m (physics.md). Kept as the report did it.
* :func:`kus_steady_state`: one vehicle, quasi-steady samples only: the steady-state
  relation ``delta_f - delta_r = L ay / Vx^2 + K_us ay / g`` (Gillespie) fitted by
  least squares of ``y = delta_f - delta_r - L ay / Vx^2`` on ``x = ay / g``
  (:class:`KusFit`). With a spread of lateral accelerations (a slow ramp) the fit is
  ``y = c0 + K_us x + c3 x^3``: c0 absorbs the constant lag behind a ramp and c3 the
  odd nonlinearity, so K_us is the gradient at ay = 0; at one operating point it is
  the ratio through the origin, ``g delta / ay - g L / Vx^2``.

ISO figures: :func:`step_steer_metrics` (ISO 7401), :func:`lateral_mode` (natural
frequency and damping of the lateral modes from a step response),
:func:`iso4138_metrics`, :func:`sine_with_dwell_metrics` (FMVSS 126),
:func:`braking_in_turn_metrics` (ISO 7975) and :func:`double_lane_change_metrics`
(ISO 3888-1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..vehicle.params import GRAVITY, NEUTRAL_STEER_TOLERANCE, VehicleParams

# --- steady-state detection and fitting --------------------------------------
#: Through-origin fit instead of regression when the quasi-steady samples' ay/g
#: spans less than this [g]. A step steer's samples span a little (the speed decays:
#: 0.47-0.54 g in the report's run), too little to fit a slope and a curvature.
REGRESSION_MIN_SPAN = 0.1
#: Fewest quasi-steady samples an estimate is given from.
MIN_FIT_SAMPLES = 10

# --- ISO 7401 step steer -----------------------------------------------------
#: Response time is to this fraction of the steady-state value.
RESPONSE_FRACTION = 0.9
#: The steady-state value is the mean over this final part of the run [s].
STEADY_WINDOW = 1.0
#: Below this overshoot the response counts as having no peak (peak time nan).
MIN_OVERSHOOT = 1e-4

# --- FMVSS 126 sine with dwell ------------------------------------------------
#: Yaw-rate ratios are taken this long after the end of steer [s], and their limits.
SWD_RATIO_TIMES = (1.0, 1.75)
SWD_RATIO_LIMITS = (0.35, 0.20)
#: Responsiveness: lateral displacement at this time after the start of steer [s]
#: must reach this [m] (vehicles up to 3500 kg gross mass).
SWD_DISPLACEMENT_TIME = 1.07
SWD_MIN_DISPLACEMENT = 1.83
#: A steer sample counts as nonzero above this fraction of the peak (for finding the
#: start and end of steer when they are not given).
SWD_STEER_ZERO_FRACTION = 1e-6

# --- ISO 7975 braking in a turn -----------------------------------------------------
#: The figures are taken this long after the brake onset [s] (the standard's t_n), and
#: the initial state is the mean over this window before it [s].
BRAKING_MEASURE_AFTER = 1.0
BRAKING_INITIAL_WINDOW = 0.5

# --- ISO 4138 -------------------------------------------------------------------
#: Lateral accelerations [g] fitted for the understeer gradient (KusFit's odd cubic,
#: so the range may go past the linear range; the nonlinear tire's peak is near 0.9 g).
ISO4138_FIT_RANGE = (0.02, 0.5)
#: Lateral accelerations [g] at which the local gradient is also reported.
ISO4138_REPORT_LEVELS = (0.1, 0.3, 0.5)
#: The linear range [g] over which the yaw-rate gain r / delta is fitted.
ISO4138_LINEAR_RANGE = (0.02, 0.15)
#: Samples this long after the ramp starts [s] are used (the start transient decays).
ISO4138_SETTLE_TIME = 2.0

# --- ISO 3888-1 -------------------------------------------------------------------
#: Vehicle width w [m] for the cone lanes. The report gives none; 1.9 m is the
#: renderer's body width for this vehicle (a 3.1 t SUV / van).
DLC_VEHICLE_WIDTH = 1.9
#: Cone-lane sections of ISO 3888-1 on Road.double_lane_change: (name, x start [m],
#: x end [m], width factor on w, width allowance [m]): lane width = factor w + allowance.
DLC_CONE_SECTIONS = (
    ("entry", 0.0, 15.0, 1.1, 0.25),
    ("offset", 45.0, 70.0, 1.2, 0.25),
    ("exit", 95.0, 110.0, 1.3, 0.25),
)


def _params_of(traj, params: VehicleParams | None) -> VehicleParams:
    if params is not None:
        return params
    p = getattr(traj, "params", None)
    return p if isinstance(p, VehicleParams) else VehicleParams()


def _time_of(traj) -> np.ndarray:
    return np.asarray(traj["time"], dtype=np.float64)


# ---------------------------------------------------------------------------
# Gacc and K_us
# ---------------------------------------------------------------------------

def kus_analytic(params: VehicleParams | None = None) -> float:
    """K_us = Fzf / Caf - Fzr / Car [rad/g] with static loads Fzf = b m g / L,
    Fzr = a m g / L: > 0 understeer. 0.0904673 rad/g for the report's vehicle."""
    return (params or VehicleParams()).understeer_gradient


def gacc_lhs(traj) -> np.ndarray:
    """(ay / g) / delta_f [-] at every sample (nan where delta_f = 0)."""
    ay = np.asarray(traj["ay"], dtype=np.float64)
    steer = np.asarray(traj["steer"], dtype=np.float64)
    out = np.full_like(ay, np.nan)
    np.divide(ay / GRAVITY, steer, out=out, where=steer != 0.0)
    return out


def gacc_rhs(traj, kus=None, params: VehicleParams | None = None) -> np.ndarray:
    """Vx^2 / (g L + Vx^2 K_us) [-] at every sample, Vx the recorded speed.

    ``kus`` [rad/g]: a number, an array aligned with the samples (e.g. the report
    method's series), or None for :func:`kus_analytic` of the run's vehicle.
    """
    p = _params_of(traj, params)
    k = kus_analytic(p) if kus is None else np.asarray(kus, dtype=np.float64)
    vx2 = np.asarray(traj["vx"], dtype=np.float64) ** 2
    return vx2 / (GRAVITY * p.wheelbase + vx2 * k)


def kus_report_method(traj1, traj2, params: VehicleParams | None = None) -> np.ndarray:
    """The report's two-vehicle K_us [rad/g] as a time series (section 1.2, 4.5)::

        K_us = g (delta_f2 - delta_f1) / (ay2 - ay1) - g L / V^2,
        V = (sqrt(vx1^2 + vy1^2) + sqrt(vx2^2 + vy2^2)) / 2

    Both trajectories must share the time grid. nan where ay2 = ay1 (at t = 0).
    """
    p = _params_of(traj1, params)
    n = len(_time_of(traj1))
    if len(_time_of(traj2)) != n:
        raise ValueError("the two trajectories must have the same time grid")
    d_steer = np.asarray(traj2["steer"], dtype=np.float64) - np.asarray(traj1["steer"], dtype=np.float64)
    d_ay = np.asarray(traj2["ay"], dtype=np.float64) - np.asarray(traj1["ay"], dtype=np.float64)
    speed = 0.5 * (np.hypot(traj1["vx"], traj1["vy"]) + np.hypot(traj2["vx"], traj2["vy"]))
    ratio = np.full(n, np.nan)
    np.divide(d_steer, d_ay, out=ratio, where=d_ay != 0.0)
    return GRAVITY * ratio - GRAVITY * p.wheelbase / speed**2


@dataclass(frozen=True)
class QuasiSteady:
    """Which samples count as steady-state cornering.

    Attributes:
        max_ay_rate: |d ay / dt| at most this [m/s^3].
        max_yaw_acceleration: |d r / dt| at most this [rad/s^2].
        min_steer: |delta_f - delta_r| at least this [rad] (else there is no corner).
        min_speed: Vx at least this [m/s] (the slip-angle model's range).
        min_lateral_acceleration: |ay| at least this [m/s^2].
        max_lateral_acceleration: |ay| at most this [m/s^2] (default: no limit; set it
            to keep to the linear range, e.g. 0.3 g).

    The defaults pass a settled step response (where only the slow speed decay moves
    ay, by about 0.04 m/s^3 in the report's runs) and the ISO 4138 ramp (0.2 m/s^3,
    0.01 rad/s^2 at 20 m/s), and reject the lateral modes' transient until it is below
    about 1 % of a 0.5 g steady state (a transient of amplitude A decays at about
    4.5 1/s and oscillates at 4.4 rad/s at 20 m/s, so its rate is about 6 A).
    """

    max_ay_rate: float = 0.25
    max_yaw_acceleration: float = 0.02
    min_steer: float = 0.005
    min_speed: float = 5.0
    min_lateral_acceleration: float = 0.2
    max_lateral_acceleration: float = math.inf

    def __post_init__(self) -> None:
        for name in ("max_ay_rate", "max_yaw_acceleration", "min_steer", "min_speed",
                     "min_lateral_acceleration", "max_lateral_acceleration"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) \
                    or value < 0:
                raise ValueError(f"QuasiSteady.{name} must be a number >= 0, got {value!r}")

    def accepts(self, ay, ay_rate, yaw_acceleration, steer, vx):
        """Elementwise: does each sample count as quasi-steady?"""
        return ((np.abs(ay_rate) <= self.max_ay_rate)
                & (np.abs(yaw_acceleration) <= self.max_yaw_acceleration)
                & (np.abs(steer) >= self.min_steer)
                & (np.asarray(vx) >= self.min_speed)
                & (np.abs(ay) >= self.min_lateral_acceleration)
                & (np.abs(ay) <= self.max_lateral_acceleration))


def _net_steer(traj) -> np.ndarray:
    steer = np.asarray(traj["steer"], dtype=np.float64)
    if "steer_rear" in traj:
        steer = steer - np.asarray(traj["steer_rear"], dtype=np.float64)
    return steer


def quasi_steady_mask(traj, quasi_steady: QuasiSteady | None = None) -> np.ndarray:
    """Boolean mask of the quasi-steady samples of a trajectory (rates by central
    differences; row 0, the state before any input, is never steady)."""
    q = quasi_steady or QuasiSteady()
    t = _time_of(traj)
    ay = np.asarray(traj["ay"], dtype=np.float64)
    if len(t) < 3:
        return np.zeros(len(t), dtype=bool)
    mask = q.accepts(ay, np.gradient(ay, t), np.gradient(np.asarray(traj["yaw_rate"]), t),
                     _net_steer(traj), traj["vx"])
    mask[0] = False
    return mask


class KusFit:
    """Running least-squares fit of the steady-state steer relation, from sufficient
    statistics (so it pools any number of samples, vehicles or rollouts in constant
    memory).

    With y = delta_f - delta_r - L ay / Vx^2 [rad] and x = ay / g [g], steady-state
    cornering gives y = K_us x in the linear range. Beyond it y is still odd in x
    (left and right turns are mirror images) and its first correction is cubic, both
    from the tires and, even with linear tires, from the model's cos delta and
    Fx sin delta terms (0.65 % on the chord slope over 0.05-0.3 g). So the
    ``"regression"`` fit is ``y = c0 + K_us x + c3 x^3``: K_us is the gradient at
    ay = 0, whatever range the samples cover, and c0 absorbs a constant lag behind
    a slow ramp. ``"ratio"`` is the through-origin fit ``y = K_us x`` (the
    single-operating-point estimate ``g delta / ay - g L / Vx^2``).
    """

    #: Powers of x in the regression basis.
    POWERS = (0, 1, 3)

    def __init__(self) -> None:
        self.n = 0
        self._xtx = np.zeros((3, 3))
        self._xty = np.zeros(3)
        self.x_min = math.inf
        self.x_max = -math.inf

    def add(self, x, y) -> None:
        """Add sample(s) x [g], y [rad]."""
        x = np.atleast_1d(np.asarray(x, dtype=np.float64))
        y = np.atleast_1d(np.asarray(y, dtype=np.float64))
        if x.size == 0:
            return
        basis = np.column_stack([x**k for k in self.POWERS])
        self.n += x.size
        self._xtx += basis.T @ basis
        self._xty += basis.T @ y
        self.x_min = min(self.x_min, float(x.min()))
        self.x_max = max(self.x_max, float(x.max()))

    def add_samples(self, steer, ay, vx, wheelbase: float) -> None:
        """Add samples from net steer [rad], ay [m/s^2] and Vx [m/s]."""
        ay = np.asarray(ay, dtype=np.float64)
        vx = np.asarray(vx, dtype=np.float64)
        self.add(ay / GRAVITY, np.asarray(steer, dtype=np.float64) - wheelbase * ay / vx**2)

    def merge(self, other: "KusFit") -> "KusFit":
        """A new fit with both fits' samples."""
        out = KusFit()
        out.n = self.n + other.n
        out._xtx = self._xtx + other._xtx
        out._xty = self._xty + other._xty
        out.x_min, out.x_max = min(self.x_min, other.x_min), max(self.x_max, other.x_max)
        return out

    @property
    def span(self) -> float:
        """max - min of the fitted ay / g [g] (0 without samples)."""
        return self.x_max - self.x_min if self.n else 0.0

    def coefficients(self) -> np.ndarray:
        """(c0 [rad], K_us [rad/g], c3 [rad/g^3]) of the regression (nan if singular)."""
        try:
            return np.linalg.solve(self._xtx, self._xty)
        except np.linalg.LinAlgError:
            return np.full(3, np.nan)

    def kus(self, method: str = "auto") -> float:
        """K_us [rad/g]: ``"regression"`` (gradient at ay = 0 of the odd-cubic fit with
        intercept), ``"ratio"`` (through the origin), or ``"auto"`` (regression when ay/g
        spans REGRESSION_MIN_SPAN, else ratio). nan below MIN_FIT_SAMPLES samples."""
        if method not in ("auto", "regression", "ratio"):
            raise ValueError(f"method must be 'auto', 'regression' or 'ratio', got {method!r}")
        if self.n < MIN_FIT_SAMPLES:
            return math.nan
        if method == "auto":
            method = "regression" if self.span >= REGRESSION_MIN_SPAN else "ratio"
        if method == "ratio":
            return float(self._xty[1] / self._xtx[1, 1]) if self._xtx[1, 1] > 0 else math.nan
        return float(self.coefficients()[1])

    def gradient_at(self, lateral_acceleration: float) -> float:
        """Local understeer gradient d y / d x [rad/g] of the regression at
        ``lateral_acceleration`` [g]: K_us + 3 c3 x^2."""
        _, k, c3 = self.coefficients()
        return float(k + 3.0 * c3 * lateral_acceleration**2)


def kus_steady_state(traj, params: VehicleParams | None = None,
                     quasi_steady: QuasiSteady | None = None, method: str = "auto",
                     mask: np.ndarray | None = None) -> float:
    """K_us [rad/g] of one vehicle from its quasi-steady samples (see the module
    docstring). ``mask`` overrides the quasi-steady selection. nan if too few."""
    p = _params_of(traj, params)
    if mask is None:
        mask = quasi_steady_mask(traj, quasi_steady)
    fit = KusFit()
    fit.add_samples(_net_steer(traj)[mask], np.asarray(traj["ay"])[mask],
                    np.asarray(traj["vx"])[mask], p.wheelbase)
    return fit.kus(method)


# ---------------------------------------------------------------------------
# ISO 7401 step steer
# ---------------------------------------------------------------------------

def crossing_time(t: np.ndarray, y: np.ndarray, level: float, after: float = -math.inf) -> float:
    """First time >= ``after`` [s] at which y reaches ``level`` (linear interpolation
    between samples); nan if it never does."""
    t = np.asarray(t, dtype=np.float64)
    d = np.asarray(y, dtype=np.float64) - level
    for i in np.flatnonzero((t[1:] >= after) & ((d[:-1] * d[1:] < 0) | (d[1:] == 0))):
        crossing = t[i + 1] if d[i + 1] == 0 else t[i] + (t[i + 1] - t[i]) * d[i] / (d[i] - d[i + 1])
        if crossing >= after:
            return float(crossing)
    return math.nan


def _peak_time(t: np.ndarray, y: np.ndarray, i: int) -> tuple[float, float]:
    """Time and value of the maximum near sample i, refined by a parabola through
    samples i-1, i, i+1 (exact for a locally quadratic peak)."""
    if i <= 0 or i >= len(y) - 1:
        return float(t[i]), float(y[i])
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    curvature = y0 - 2.0 * y1 + y2
    if curvature >= 0:
        return float(t[i]), float(y1)
    shift = 0.5 * (y0 - y2) / curvature
    h = t[i + 1] - t[i]
    return float(t[i] + shift * h), float(y1 - 0.25 * (y0 - y2) * shift)


def step_response(t, y, t_reference: float, steady_window: float = STEADY_WINDOW) -> dict[str, float]:
    """ISO 7401 figures of a step response y(t) with time reference ``t_reference``
    [s] (50 % of the input step).

    Returns ``steady`` (mean of y over the last ``steady_window`` s), ``response_time``
    (from the reference to the first RESPONSE_FRACTION of the change) [s],
    ``peak_time`` (reference to the peak of the change; nan without overshoot) [s],
    ``peak`` and ``overshoot`` ((peak - steady) / (steady - initial), 0 without one).
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    initial = float(np.interp(t_reference, t, y))
    steady = float(np.mean(y[t >= t[-1] - steady_window]))
    change = steady - initial
    if change == 0:
        raise ValueError("the response does not change: no step response to measure")
    sign = 1.0 if change > 0 else -1.0
    response = crossing_time(t, y, initial + RESPONSE_FRACTION * change, after=t_reference)
    after = t >= t_reference
    i = int(np.flatnonzero(after)[np.argmax(sign * y[after])])
    t_peak, peak = _peak_time(t, sign * y, i)
    peak *= sign
    overshoot = (peak - steady) / change
    has_peak = overshoot > MIN_OVERSHOOT and t_peak < t[-1] - steady_window
    return {
        "initial": initial,
        "steady": steady,
        "response_time": response - t_reference,
        "peak_time": t_peak - t_reference if has_peak else math.nan,
        "peak": peak if has_peak else steady,
        "overshoot": overshoot if has_peak else 0.0,
    }


def steer_reference_time(traj, fraction: float = 0.5) -> float:
    """Time [s] at which the steer has made ``fraction`` of its change from its first
    applied value to its last, on the inputs' own time base (``input_time``)."""
    steer = np.asarray(traj["steer"], dtype=np.float64)
    t_in = _time_of(traj) - 0.5 * traj.dt
    first, last = steer[1], steer[-1]
    if first == last:
        raise ValueError("the steer does not change: not a step steer")
    return crossing_time(t_in[1:], steer[1:], first + fraction * (last - first))


def step_steer_metrics(traj, steady_window: float = STEADY_WINDOW) -> dict[str, float]:
    """ISO 7401 step-steer figures of a trajectory: for the yaw rate and the lateral
    acceleration, response time (to 90 %), peak response time and overshoot, with
    the 50 %-steer time as reference; plus steady-state gains.

    Keys: ``t_reference`` [s], ``steer`` [rad] (final), ``yaw_rate_steady`` [rad/s],
    ``yaw_rate_gain`` [1/s], ``yaw_rate_response_time``, ``yaw_rate_peak_time`` [s],
    ``yaw_rate_overshoot`` [-], and the same ``lateral_acceleration_*`` ([m/s^2];
    gain in g/rad), and ``speed`` [m/s] (mean Vx over the steady window).
    """
    t = _time_of(traj)
    t_ref = steer_reference_time(traj)
    steer = float(np.asarray(traj["steer"])[-1])
    out: dict[str, float] = {"t_reference": t_ref, "steer": steer,
                             "speed": float(np.mean(np.asarray(traj["vx"])[t >= t[-1] - steady_window]))}
    for key, name, scale in (("yaw_rate", "yaw_rate", 1.0), ("ay", "lateral_acceleration", GRAVITY)):
        r = step_response(t, traj[key], t_ref, steady_window)
        out[f"{name}_steady"] = r["steady"]
        out[f"{name}_gain"] = r["steady"] / scale / steer
        out[f"{name}_response_time"] = r["response_time"]
        out[f"{name}_peak_time"] = r["peak_time"]
        out[f"{name}_overshoot"] = r["overshoot"]
    return out


def lateral_mode(traj, t_start: float, t_end: float | None = None,
                 signal: str = "yaw_rate") -> dict[str, float]:
    """Natural frequency and damping of the lateral (sideslip / yaw) modes, fitted to
    the response after the inputs stop changing (e.g. after a step steer's ramp).

    With constant inputs and speed the linear model's response is a constant plus two
    modes, so the uniformly sampled signal obeys ``y[k+2] = c1 y[k+1] + c2 y[k] + c0``
    exactly (Prony's method); the roots z of ``z^2 - c1 z - c2`` give the eigenvalues
    ``lambda = ln(z) / dt``. Returns ``omega_n`` [rad/s], ``zeta`` [-], ``omega_d``
    [rad/s] and the eigenvalues' ``real`` part [1/s] (``omega_d`` 0 for real roots).
    """
    t = _time_of(traj)
    t_end = t[-1] if t_end is None else t_end
    sel = (t >= t_start) & (t <= t_end)
    y = np.asarray(traj[signal], dtype=np.float64)[sel]
    if len(y) < 8:
        raise ValueError("lateral_mode needs at least 8 samples in [t_start, t_end]")
    scale = np.max(np.abs(y - y[-1])) or 1.0
    y = (y - y[-1]) / scale
    design = np.column_stack([y[1:-1], y[:-2], np.ones(len(y) - 2)])
    (c1, c2, _), *_ = np.linalg.lstsq(design, y[2:], rcond=None)
    roots = np.roots([1.0, -c1, -c2]).astype(complex)
    dt = float(np.mean(np.diff(t[sel])))
    lam = np.log(roots) / dt
    # The conjugate pair (or the slower real root sets the settling).
    lam = lam[np.argmax(lam.imag)] if np.any(np.abs(lam.imag) > 0) else lam[np.argmax(lam.real)]
    omega_n = float(abs(lam))
    return {"omega_n": omega_n, "zeta": float(-lam.real / omega_n),
            "omega_d": float(abs(lam.imag)), "real": float(lam.real)}


# ---------------------------------------------------------------------------
# ISO 4138 steady-state circular driving (constant-speed method)
# ---------------------------------------------------------------------------

def iso4138_metrics(traj, params: VehicleParams | None = None,
                    fit_range: tuple[float, float] = ISO4138_FIT_RANGE,
                    ramp_start: float | None = None,
                    settle_time: float = ISO4138_SETTLE_TIME) -> dict[str, float]:
    """Understeer gradient of a constant-speed steer ramp (ISO 4138).

    Fits :class:`KusFit`'s regression to ``delta_f - delta_r - L ay / Vx^2`` against
    ``ay / g`` over ``fit_range`` [g], on samples from ``settle_time`` [s] after the
    ramp starts (detected from the steer if ``ramp_start`` is None). Returns
    ``understeer_gradient`` [rad/g] (at ay = 0; ``understeer_gradient_deg`` in deg/g),
    ``understeer_gradient_at_<level>g`` (local gradient at ISO4138_REPORT_LEVELS),
    ``characteristic_speed`` sqrt(g L / K) [m/s] (inf for |K| below
    ``params.NEUTRAL_STEER_TOLERANCE``, as for VehicleParams; nan for oversteer),
    ``yaw_rate_gain`` r / delta [1/s] (slope, with intercept, over ISO4138_LINEAR_RANGE),
    ``max_lateral_acceleration`` [g] reached, ``speed`` [m/s] (mean Vx), and the fit's
    ``fit_intercept`` c0 [rad] (the lag behind the ramp) and ``fit_cubic`` c3 [rad/g^3].
    At the steering wheel, as ISO 4138 quotes them, with the vehicle's
    ``VehicleParams.steering_ratio`` i_s: ``understeer_gradient_steering_wheel_deg``
    i_s K [deg of steering-wheel angle per g], and ``steering_wheel_angle_gradient_deg``
    d(delta_H)/d(ay/g) = i_s (K + g L / V^2) [deg per g] at the run's speed V.
    """
    p = _params_of(traj, params)
    t = _time_of(traj)
    ay = np.asarray(traj["ay"], dtype=np.float64)
    steer = _net_steer(traj)
    if ramp_start is None:
        moving = np.flatnonzero(np.abs(steer) > 0)
        if len(moving) == 0:
            raise ValueError("the steer never moves: not a steer ramp")
        ramp_start = float(t[moving[0]])
    x = np.abs(ay) / GRAVITY
    sel = (t >= ramp_start + settle_time) & (x >= fit_range[0]) & (x <= fit_range[1])
    if np.count_nonzero(sel) < MIN_FIT_SAMPLES:
        raise ValueError(f"fewer than {MIN_FIT_SAMPLES} samples in {fit_range} g after the "
                         "ramp has settled: ramp further or slower")
    fit = KusFit()
    fit.add_samples(steer[sel], ay[sel], np.asarray(traj["vx"])[sel], p.wheelbase)
    k = fit.kus("regression")
    speed = float(np.mean(np.asarray(traj["vx"])[sel]))
    out = {
        "understeer_gradient": k,
        "understeer_gradient_deg": math.degrees(k),
        "understeer_gradient_steering_wheel_deg": p.steering_ratio * math.degrees(k),
        "steering_wheel_angle_gradient_deg": p.steering_ratio * math.degrees(
            k + GRAVITY * p.wheelbase / (speed * speed)),
        "characteristic_speed": (math.inf if abs(k) < NEUTRAL_STEER_TOLERANCE
                                 else math.sqrt(GRAVITY * p.wheelbase / k) if k > 0 else math.nan),
    }
    for level in ISO4138_REPORT_LEVELS:
        out[f"understeer_gradient_at_{level:g}g".replace(".", "_")] = fit.gradient_at(level)
    linear = sel & (x >= ISO4138_LINEAR_RANGE[0]) & (x <= ISO4138_LINEAR_RANGE[1])
    c0, _, c3 = fit.coefficients()
    out["fit_intercept"] = float(c0)
    out["fit_cubic"] = float(c3)
    out["yaw_rate_gain"] = (float(np.polyfit(steer[linear], np.asarray(traj["yaw_rate"])[linear], 1)[0])
                            if np.count_nonzero(linear) >= MIN_FIT_SAMPLES else math.nan)
    out["max_lateral_acceleration"] = float(np.max(np.abs(ay))) / GRAVITY
    out["speed"] = speed
    out["fit_samples"] = int(fit.n)
    return out


# ---------------------------------------------------------------------------
# FMVSS 126 sine with dwell
# ---------------------------------------------------------------------------

def _steer_window(traj) -> tuple[float, float]:
    steer = np.asarray(traj["steer"], dtype=np.float64)
    t_in = _time_of(traj) - 0.5 * traj.dt
    on = np.flatnonzero(np.abs(steer) > SWD_STEER_ZERO_FRACTION * np.max(np.abs(steer)))
    if len(on) == 0:
        raise ValueError("the steer is zero throughout: no sine with dwell")
    # Row k's input is held over (t_k - dt, t_k]: steer starts at the beginning of the
    # first nonzero period and ends at the end of the last.
    return float(t_in[on[0]] - 0.5 * traj.dt), float(t_in[on[-1]] + 0.5 * traj.dt)


def sine_with_dwell_metrics(traj, steer_start: float | None = None,
                            steer_end: float | None = None) -> dict[str, Any]:
    """FMVSS 126 figures of a sine-with-dwell run.

    ``steer_start`` / ``steer_end`` [s] (beginning and completion of steer) default to
    where the recorded steer is nonzero. Returns ``peak_yaw_rate`` [rad/s] (the first
    yaw-rate peak after the steer changes sign, i.e. of the second lobe's direction),
    ``yaw_rate_ratio_1_00`` and ``yaw_rate_ratio_1_75`` (yaw rate 1.0 s and 1.75 s after
    completion of steer over that peak, signed: negative once the yaw rate has reversed),
    ``lateral_displacement`` [m] 1.07 s after the start of steer (along the first lobe's
    side, in the initial heading frame), and the pass flags of the standard's limits.
    """
    t = _time_of(traj)
    detected = _steer_window(traj)
    start = detected[0] if steer_start is None else steer_start
    end = detected[1] if steer_end is None else steer_end
    steer = np.asarray(traj["steer"], dtype=np.float64)
    t_in = t - 0.5 * traj.dt
    first_sign = float(np.sign(steer[np.flatnonzero(np.abs(steer) > 0)[0]]))
    sign_change = crossing_time(t_in, steer, 0.0, after=start + 2.0 * traj.dt)
    r = np.asarray(traj["yaw_rate"], dtype=np.float64)
    window = (t >= sign_change) & (t <= end + SWD_RATIO_TIMES[0])
    i = int(np.flatnonzero(window)[np.argmax(-first_sign * r[window])])
    _, peak = _peak_time(t, -first_sign * r, i)
    peak *= -first_sign
    out: dict[str, Any] = {"steer_start": start, "steer_end": end, "peak_yaw_rate": peak}
    for dt_after, limit in zip(SWD_RATIO_TIMES, SWD_RATIO_LIMITS):
        key = f"{dt_after:.2f}".replace(".", "_")
        if end + dt_after > t[-1]:
            raise ValueError(f"the run ends before {dt_after} s after the end of steer")
        ratio = float(np.interp(end + dt_after, t, r)) / peak
        out[f"yaw_rate_ratio_{key}"] = ratio
        out[f"passes_ratio_{key}"] = bool(ratio <= limit)
    yaw0 = float(np.interp(start, t, traj["yaw"]))
    x0, y0 = float(np.interp(start, t, traj["x"])), float(np.interp(start, t, traj["y"]))
    t_disp = start + SWD_DISPLACEMENT_TIME
    dx = float(np.interp(t_disp, t, traj["x"])) - x0
    dy = float(np.interp(t_disp, t, traj["y"])) - y0
    lateral = -math.sin(yaw0) * dx + math.cos(yaw0) * dy
    out["lateral_displacement"] = first_sign * lateral
    out["passes_displacement"] = bool(first_sign * lateral >= SWD_MIN_DISPLACEMENT)
    return out


# ---------------------------------------------------------------------------
# ISO 7975 braking in a turn
# ---------------------------------------------------------------------------

def braking_in_turn_metrics(traj, brake_at: float, after: float = BRAKING_MEASURE_AFTER,
                            window: float = BRAKING_INITIAL_WINDOW) -> dict[str, float]:
    """ISO 7975 figures of a braking-in-a-turn run whose brakes come on at ``brake_at``
    [s]: the initial values (means over ``window`` before the onset) of yaw rate r0,
    lateral acceleration ay0, speed vx0 and sideslip; the same ``after`` [s] past the
    onset (r1, ay1, vx1); the mean deceleration over that second from the states,
    -(vx1 - vx0) / after; and the ratios

        yaw_rate_ratio = r1 / r0,   lateral_acceleration_ratio = ay1 / ay0,
        curvature_ratio = (r1 / vx1) / (r0 / vx0),

    the last the path curvature's (yaw rate over speed, sideslip changes aside) after
    over before: above 1 the car turns into the bend as it brakes, below 1 it runs
    wide. A car that kept its path would have yaw_rate_ratio = vx1 / vx0."""
    t = _time_of(traj)
    if not (t[0] <= brake_at - window and brake_at + after <= t[-1]):
        raise ValueError(f"the run ({t[0]:g}-{t[-1]:g} s) must cover {window:g} s before the onset at "
                         f"{brake_at:g} s and {after:g} s after it")
    before = (t >= brake_at - window) & (t < brake_at)
    out: dict[str, float] = {"brake_at": float(brake_at), "after": float(after)}
    for key, name in (("yaw_rate", "yaw_rate"), ("ay", "lateral_acceleration"), ("vx", "speed"),
                      ("sideslip", "sideslip")):
        values = np.asarray(traj[key], dtype=np.float64)
        out[f"{name}_initial"] = float(np.mean(values[before]))
        out[f"{name}_after"] = float(np.interp(brake_at + after, t, values))
    out["deceleration"] = -(out["speed_after"] - out["speed_initial"]) / after
    out["yaw_rate_ratio"] = out["yaw_rate_after"] / out["yaw_rate_initial"]
    out["lateral_acceleration_ratio"] = out["lateral_acceleration_after"] / out["lateral_acceleration_initial"]
    out["curvature_ratio"] = out["yaw_rate_ratio"] * out["speed_initial"] / out["speed_after"]
    out["sideslip_change"] = out["sideslip_after"] - out["sideslip_initial"]
    return out


# ---------------------------------------------------------------------------
# ISO 3888-1 double lane change
# ---------------------------------------------------------------------------

def double_lane_change_metrics(traj, vehicle_width: float = DLC_VEHICLE_WIDTH) -> dict[str, Any]:
    """ISO 3888-1 figures of a double lane change on ``Road.double_lane_change``.

    Per cone section (entry, offset, exit): ``max_lateral_error_<section>`` [m] of the
    CG from the centreline, ``allowed_<section>`` [m] ((cone-lane width - w) / 2, the
    CG deviation at which the body touches a cone line), and ``cleared_cones``.
    Also ``completed`` (reached the end of the course without the env terminating),
    ``max_lateral_acceleration`` [m/s^2], ``max_yaw_rate`` [rad/s], ``max_steer`` [rad],
    ``max_sideslip`` [rad] and ``mean_speed`` [m/s] over the course.
    """
    x = np.asarray(traj["x"], dtype=np.float64)
    e = np.asarray(traj["lateral_error"], dtype=np.float64)
    course = (x >= DLC_CONE_SECTIONS[0][1]) & (x <= DLC_CONE_SECTIONS[-1][2])
    out: dict[str, Any] = {"completed": bool(x[-1] >= DLC_CONE_SECTIONS[-1][2]
                                             and not getattr(traj, "termination_reason", ""))}
    cleared = out["completed"]
    for name, x0, x1, factor, allowance in DLC_CONE_SECTIONS:
        sel = (x >= x0) & (x <= x1)
        worst = float(np.max(np.abs(e[sel]))) if np.any(sel) else math.nan
        allowed = 0.5 * (factor * vehicle_width + allowance - vehicle_width)
        out[f"max_lateral_error_{name}"] = worst
        out[f"allowed_{name}"] = allowed
        cleared = cleared and bool(worst <= allowed)
    out["cleared_cones"] = bool(cleared)
    out["max_lateral_acceleration"] = float(np.max(np.abs(np.asarray(traj["ay"])[course])))
    out["max_yaw_rate"] = float(np.max(np.abs(np.asarray(traj["yaw_rate"])[course])))
    out["max_steer"] = float(np.max(np.abs(np.asarray(traj["steer"])[course])))
    out["max_sideslip"] = float(np.max(np.abs(np.arctan2(traj["vy"], traj["vx"])[course])))
    out["mean_speed"] = float(np.mean(np.asarray(traj["vx"])[course]))
    return out


# ---------------------------------------------------------------------------
# Online: Gacc and K_us from a stream of env infos
# ---------------------------------------------------------------------------

class HandlingEstimator:
    """Gacc and K_us of one vehicle from its env ``info`` dicts, step by step.

    Feed every info of an episode in order with :meth:`update` and call
    :meth:`end_episode` at each reset, so no rate is taken across a reset. A sample
    counts only if it is quasi-steady (:class:`QuasiSteady`; rates by backward
    differences over ``dt``), so the agent's transients do not bias the estimates.

    * K_us: :class:`KusFit` over every accepted sample since construction (a vehicle
      property: the estimate sharpens as samples accumulate); :meth:`kus`.
    * Gacc: mean LHS (ay/g)/delta_f and RHS Vx^2/(g L + Vx^2 K_us) over the accepted
      samples since the last :meth:`reset_window` (they depend on speed, so a window
      shows the current operating point). The RHS uses the analytic K_us of
      ``params`` if given, else the running estimate.
    """

    def __init__(self, dt: float, params: VehicleParams | None = None,
                 quasi_steady: QuasiSteady | None = None):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        self.dt = float(dt)
        self.params = params
        self.quasi_steady = quasi_steady or QuasiSteady()
        self._wheelbase = (params or VehicleParams()).wheelbase
        self.fit = KusFit()
        self._previous: tuple[float, float] | None = None
        self.samples = 0
        self.reset_window()

    def reset_window(self) -> None:
        """Start a new Gacc averaging window (e.g. each rollout)."""
        self.window_samples = 0
        self.window_accepted = 0
        self._lhs: list[float] = []
        self._rhs_vx2: list[float] = []

    def end_episode(self) -> None:
        """Forget the previous sample: the next info starts a new episode."""
        self._previous = None

    def update(self, info: Mapping[str, Any]) -> bool:
        """Add one info; returns whether it counted as quasi-steady."""
        ay = float(info["ay"])
        r = float(info["yaw_rate"])
        previous, self._previous = self._previous, (ay, r)
        self.samples += 1
        self.window_samples += 1
        if previous is None:
            return False
        steer = float(info["steer"]) - float(info.get("steer_rear", 0.0))
        vx = float(info["vx"])
        ok = bool(self.quasi_steady.accepts(ay, (ay - previous[0]) / self.dt,
                                            (r - previous[1]) / self.dt, steer, vx))
        if not ok:
            return False
        self.fit.add_samples(steer, ay, vx, self._wheelbase)
        self.window_accepted += 1
        if float(info["steer"]) != 0.0:
            self._lhs.append(ay / GRAVITY / float(info["steer"]))
        self._rhs_vx2.append(vx * vx)
        return True

    def kus(self, method: str = "auto") -> float:
        """Running K_us estimate [rad/g] (nan until MIN_FIT_SAMPLES samples)."""
        return self.fit.kus(method)

    def gacc(self) -> float:
        """Mean (ay/g)/delta_f over the window's accepted samples (nan if none)."""
        return float(np.mean(self._lhs)) if self._lhs else math.nan

    def gacc_rhs(self, kus: float | None = None) -> float:
        """Mean Vx^2/(g L + Vx^2 K_us) over the window's accepted samples (nan if none)."""
        if not self._rhs_vx2:
            return math.nan
        if kus is None:
            kus = kus_analytic(self.params) if self.params is not None else self.kus()
        vx2 = np.asarray(self._rhs_vx2)
        return float(np.mean(vx2 / (GRAVITY * self._wheelbase + vx2 * kus)))

    def summary(self) -> dict[str, float]:
        """``gacc``, ``gacc_rhs``, ``kus``, ``kus_samples``, ``quasi_steady_fraction``."""
        return {
            "gacc": self.gacc(),
            "gacc_rhs": self.gacc_rhs(),
            "kus": self.kus(),
            "kus_samples": float(self.fit.n),
            "quasi_steady_fraction": (self.window_accepted / self.window_samples
                                      if self.window_samples else math.nan),
        }


def handling_from_infos(episodes, dt: float, params: VehicleParams | None = None,
                        quasi_steady: QuasiSteady | None = None) -> dict[str, float]:
    """Gacc and K_us of recorded env infos, for users without stable-baselines3.

    ``episodes``: one vehicle's info dicts, either one sequence (one episode) or a
    sequence of such sequences (rates are never taken across episodes). ``dt`` is the
    env's control period [s]. Returns :meth:`HandlingEstimator.summary`.
    """
    episodes = list(episodes)
    if episodes and isinstance(episodes[0], Mapping):
        episodes = [episodes]
    est = HandlingEstimator(dt, params, quasi_steady)
    for episode in episodes:
        for info in episode:
            est.update(info)
        est.end_episode()
    return est.summary()
