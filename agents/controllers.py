"""Classical lane-keeping controllers that drive a :class:`bicycle_env.BicyclePlanarEnv`
through the same Gymnasium interface as a learned agent.

Every controller is a small object with ``reset()`` (call it after ``env.reset``)
and ``act(obs, info) -> action``, a float32 array of shape (2,) in [-1, 1]: the
env's normalized [steer command, front torque command]. ``controller(obs, info)``
is the same as ``act``. Build one from the env it will drive with
``Controller.from_env(env)``: it reads the env's task (``env.unwrapped.task``, a
:class:`bicycle_env.LaneKeepingSpec`): the vehicle ``params``, the control period
``dt``, the actuator scales ``max_steer`` [rad] and ``max_torque`` [N m] and the
``target_speed`` [m/s].

**What they observe.** The env's observation is normalized and clipped, so these
controllers read the physical quantities in ``info`` instead (``vx, vy, yaw_rate,
lateral_error, heading_error, curvature, s, x, y, yaw, steer, fy_front,
target_speed``, all SI), and the road ahead from ``env.unwrapped.road`` (curvature
preview, look-ahead point). A PPO agent sees ``obs`` only, which carries the same
state (scaled) and a curvature preview; the controllers ignore ``obs``.

Controllers:

* :class:`LQRLaneKeeper`: discrete LQR on the linear lateral-error dynamics
  (Rajamani, *Vehicle Dynamics and Control*, 2nd ed., sec. 2.5 and 3.2), gain-
  scheduled on Vx, plus the exact steady-state curvature feed-forward of
  Rajamani eq. 3.12 (wheelbase term, understeer term, and the heading-error offset
  the feedback would otherwise fight).
* :class:`PurePursuit`: geometric look-ahead steering from the rear axle, with the
  understeer term added and the look-ahead angle measured from the rear axle's
  direction of travel (its slip angle is 0.03 rad at 0.3 g); without either term
  its lateral error grows several-fold (docs/performance.md, "Why the code is as it
  is").
* :class:`SpeedController`: PI on the speed error with anti-windup and a feed-
  forward for the drag of the front lateral force (the model has no aero or
  rolling drag; ``-Fyf sin(delta)`` is what slows it in a bend).
* :class:`BaselineDriver`: a lateral and a speed controller combined into the env
  action.

Sign conventions (the env's): lateral error + left of the centreline, heading
error = yaw - road heading, steer + left, yaw rate + counter-clockwise.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

try:
    import scipy.linalg
except ModuleNotFoundError as err:  # an extra: name the one to install, not only the module
    raise ImportError('agents.controllers needs scipy: pip install "bicycle-env[train]"', name=err.name) from err

from bicycle_env.vehicle.dynamics import front_torque_for
from bicycle_env.vehicle.params import GRAVITY, VehicleParams
from bicycle_env.roads.road import frenet_rates
from bicycle_env.envs.spec import LaneKeepingSpec

# --- gain schedule -------------------------------------------------------------
#: Speeds [m/s] at which LQR gains are computed; gains are interpolated linearly in
#: between and held beyond the ends. The error model scales with 1/Vx, so below a
#: few m/s it stops describing the (kinematic) crawling vehicle: holding the 2 m/s
#: gain there keeps the controller finite and gentle.
SCHEDULE_MIN_SPEED = 2.0
SCHEDULE_MAX_SPEED = 40.0
SCHEDULE_SPEED_STEP = 1.0
#: Below this |Vx| [m/s] the error model is evaluated at this speed (it is
#: singular at Vx = 0).
MODEL_MIN_SPEED = 0.5

#: Default look-ahead time [s] of the LQR's curvature feed-forward. The steer acts
#: on the path through the yaw and lateral dynamics (time constants ~0.1-0.2 s at
#: 20 m/s) and the zero-order hold (dt / 2): feeding forward the curvature this far
#: ahead roughly cancels that lag on the clothoids: of the look-aheads tried it leaves
#: the least settled RMS lateral error (measured: see docs/performance.md).
DEFAULT_PREVIEW_TIME = 0.15

#: LQR feed-forward variants (see :class:`LQRLaneKeeper`).
FEEDFORWARD_MODES = ("full", "steer", "none")

#: Pure pursuit look-ahead: distance = clip(time * Vx, min, max) [s, m, m]. Shorter
#: look-ahead tracks tighter but loses damping, longer cuts the bends: the time is the
#: shortest tried that holds the lane from 10 to 30 m/s on both tire models
#: (measured: see docs/performance.md).
DEFAULT_LOOKAHEAD_TIME = 0.8
DEFAULT_MIN_LOOKAHEAD = 6.0
DEFAULT_MAX_LOOKAHEAD = 40.0

#: Speed controller: closed-loop natural frequency [rad/s] and damping ratio of the
#: PI loop on the (integrator) plant dVx/dt = Fx / m. 0.8 rad/s settles a 2 m/s
#: start-speed error in ~6 s without saturating the 2.5 m/s^2 torque limit for long.
DEFAULT_SPEED_BANDWIDTH = 0.8
DEFAULT_SPEED_DAMPING = 1.0

#: ``info`` keys each controller reads.
LQR_INFO_KEYS = ("vx", "vy", "yaw_rate", "lateral_error", "heading_error", "curvature", "s")
PURE_PURSUIT_INFO_KEYS = ("vx", "vy", "yaw_rate", "x", "y", "yaw", "s")
SPEED_INFO_KEYS = ("vx", "vy", "yaw_rate", "steer", "fy_front")


# --- the linear lateral-error model ----------------------------------------------

def lateral_error_model(params: VehicleParams, vx: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time lateral-error dynamics at longitudinal speed ``vx`` [m/s].

    Rajamani eq. 2.45 with axle cornering stiffnesses (Rajamani's 2 C_alpha is our
    C_alpha) and the corrected bicycle equations of ``bicycle_env.vehicle.dynamics``::

        d/dt x = A x + B delta + E psi_dot_des,   x = [e1, e1', e2, e2']

    with e1 the CG's lateral error [m, + left], e2 = yaw - road heading [rad],
    delta the front steer [rad] and psi_dot_des = Vx kappa the road's yaw rate
    [rad/s]. Linear tires, small angles, Vx constant.

    Returns:
        (A (4, 4), B (4,), E (4,)).
    """
    _check_params(params)
    v = _model_speed(vx)
    m, iz, a, b = params.mass, params.yaw_inertia, params.a, params.b
    cf, cr = params.cornering_stiffness_front, params.cornering_stiffness_rear
    moment = a * cf - b * cr           # N/rad: yaw moment per unit body slip
    inertia_term = a * a * cf + b * b * cr
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [0.0, -(cf + cr) / (m * v), (cf + cr) / m, -moment / (m * v)],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, -moment / (iz * v), moment / iz, -inertia_term / (iz * v)],
    ])
    B = np.array([0.0, cf / m, 0.0, a * cf / iz])
    E = np.array([0.0, -moment / (m * v) - v, 0.0, -inertia_term / (iz * v)])
    return A, B, E


def lateral_error_state(info: Mapping[str, float], who: str = "lateral_error_state") -> np.ndarray:
    """The state x = [e1 [m], e1' [m/s], e2 [rad], e2' [rad/s]] of
    :func:`lateral_error_model` measured from the env's ``info`` (the formulas are in
    :class:`LQRLaneKeeper`); ``who`` names the caller in the error for missing keys."""
    _require_info(info, LQR_INFO_KEYS, who)
    vx, vy, r = info["vx"], info["vy"], info["yaw_rate"]
    e1, e2, kappa = info["lateral_error"], info["heading_error"], info["curvature"]
    # The env's own road-coordinate rates (bicycle_env.roads.road.frenet_rates).
    s_dot, e1_dot = frenet_rates(vx, vy, e1, e2, kappa)
    return np.array([e1, e1_dot, e2, r - kappa * s_dot])


def steady_state_cornering(params: VehicleParams, vx: float, curvature: float) -> tuple[float, float]:
    """Steady-state front steer [rad] and heading error [rad] of the linear vehicle
    following a path of constant ``curvature`` [1/m, + left] at ``vx`` [m/s] with
    zero lateral error.

    The steer is the Gillespie / Rajamani steady-state steer::

        delta_ss = L kappa + K_us Vx^2 kappa / g     (K_us in rad/g)

    and the heading error is minus the body slip angle, e2_ss = -b kappa +
    a m Vx^2 kappa / (C_alpha_r L) (Rajamani eq. 3.13 with axle stiffnesses): the car
    points into the bend at low speed and out of it at speed. Both solve
    ``A x + B delta + E Vx kappa = 0`` for x = [0, 0, e2_ss, 0] exactly.
    """
    _check_params(params)
    if not math.isfinite(curvature):
        raise ValueError(f"curvature must be finite, got {curvature!r}")
    v = _model_speed(vx)
    steer = params.steady_state_steer(v, curvature)
    heading_error = (-params.b * curvature
                     + params.a * params.mass * v * v * curvature
                     / (params.cornering_stiffness_rear * params.wheelbase))
    return steer, heading_error


def discretise_zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation over ``dt`` [s] (the env holds each action for
    one control period): exp([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]."""
    _check_positive("dt", dt)
    n = A.shape[0]
    B = np.asarray(B, dtype=np.float64).reshape(n, -1)
    block = np.zeros((n + B.shape[1], n + B.shape[1]))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = scipy.linalg.expm(block * dt)
    return phi[:n, :n], phi[:n, n:]


@dataclass(frozen=True)
class LQRWeights:
    """LQR cost by Bryson's rule: each weight is 1 / (acceptable size)^2.

    The cost is sum_k x_k' Q x_k + R delta_k^2 with Q = diag(1 / scale^2) over
    [e1, e1', e2, e2'] and R = 1 / steer^2. A scale of ``inf`` drops the term.

    Attributes:
        lateral_error: acceptable lateral error [m].
        lateral_rate: acceptable lateral error rate [m/s].
        heading_error: acceptable heading error [rad].
        heading_rate: acceptable heading error rate [rad/s].
        steer: acceptable feedback steer [rad] (the feed-forward is not penalised).
    """

    lateral_error: float = 0.05
    lateral_rate: float = math.inf
    heading_error: float = 0.02
    heading_rate: float = math.inf
    steer: float = 0.01

    def __post_init__(self) -> None:
        for name in ("lateral_error", "lateral_rate", "heading_error", "heading_rate", "steer"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 \
                    or math.isnan(value):
                raise ValueError(f"LQRWeights.{name} must be > 0 (inf drops the term), got {value!r}")
        if math.isinf(self.steer):
            raise ValueError("LQRWeights.steer must be finite: the steer cost keeps the gain bounded")

    @property
    def Q(self) -> np.ndarray:
        """State weight diag(1 / scale^2) over [e1, e1', e2, e2']."""
        scales = (self.lateral_error, self.lateral_rate, self.heading_error, self.heading_rate)
        return np.diag([1.0 / s**2 for s in scales])

    @property
    def R(self) -> np.ndarray:
        """Input weight [[1 / steer^2]]."""
        return np.array([[1.0 / self.steer**2]])


def lqr_gain(params: VehicleParams, vx: float, dt: float,
             weights: LQRWeights = LQRWeights()) -> np.ndarray:
    """Discrete LQR gain K (shape (4,)) for delta = -K x at speed ``vx`` [m/s],
    control period ``dt`` [s]: the error model discretised with a zero-order hold,
    the discrete algebraic Riccati equation solved by
    :func:`scipy.linalg.solve_discrete_are`."""
    A, B, _ = lateral_error_model(params, vx)
    Ad, Bd = discretise_zoh(A, B, dt)
    P = scipy.linalg.solve_discrete_are(Ad, Bd, weights.Q, weights.R)
    K = np.linalg.solve(weights.R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    return K.ravel()


@functools.lru_cache(maxsize=32)
def _gain_schedule(params: VehicleParams, dt: float, weights: LQRWeights,
                   speeds: tuple[float, ...]) -> np.ndarray:
    # Cached: every reset of every evaluation env would otherwise solve ~40 DAREs.
    gains = np.array([lqr_gain(params, v, dt, weights) for v in speeds])
    gains.setflags(write=False)
    return gains


def default_schedule_speeds() -> tuple[float, ...]:
    """The default gain-schedule grid [m/s]: 2, 3, ..., 40."""
    n = int(round((SCHEDULE_MAX_SPEED - SCHEDULE_MIN_SPEED) / SCHEDULE_SPEED_STEP)) + 1
    return tuple(float(v) for v in np.linspace(SCHEDULE_MIN_SPEED, SCHEDULE_MAX_SPEED, n))


def schedule_speeds(speeds=None) -> tuple[float, ...]:
    """A gain-schedule grid [m/s]: ``speeds`` checked (positive, increasing), or the
    default grid when None."""
    speeds = default_schedule_speeds() if speeds is None else tuple(float(v) for v in speeds)
    if len(speeds) < 1 or not all(math.isfinite(v) and v > 0 for v in speeds) or any(
            v1 <= v0 for v0, v1 in zip(speeds, speeds[1:])):
        raise ValueError(f"speeds must be increasing positive speeds [m/s], got {speeds!r}")
    return speeds


# --- controllers -------------------------------------------------------------------

class LQRLaneKeeper:
    """Gain-scheduled discrete LQR steering with steady-state curvature feed-forward.

    ``delta = delta_ff - K(Vx) x`` with x = [e1, e1', e2, e2'] measured from ``info``::

        e1  = lateral_error
        e1' = vx sin(e2) + vy cos(e2)                    (exact Frenet rate)
        e2  = heading_error
        e2' = yaw_rate - kappa s',  s' = (vx cos e2 - vy sin e2) / (1 - kappa e1)

    and the feed-forward of Rajamani eq. 3.12, written through the steady state
    (:func:`steady_state_cornering`) so that its terms are checked in one place::

        delta_ff = delta_ss + k3 e2_ss = L kappa + K_us Vx^2 kappa / g + k3 e2_ss

    ``delta_ss`` is the steer a steady turn needs (wheelbase + understeer terms);
    ``k3 e2_ss`` cancels the feedback's reaction to the heading-error offset e2_ss
    that a car at zero lateral error in a steady turn necessarily has (its body slip),
    so the steady-state lateral error is zero on the linear model. kappa is the road
    curvature ``preview_time`` seconds ahead (``env.unwrapped.road``).

    Args:
        params: the vehicle [SI].
        dt: control period [s] (the env's; gains are discretised with it).
        max_steer: steer angle of a unit command [rad].
        road: a callable returning the current :class:`bicycle_env.Road` (the env
            draws a new one at each reset), or None to feed forward the curvature at
            the vehicle (``info["curvature"]``) only.
        weights: the LQR cost.
        preview_time: feed-forward look-ahead [s]; 0 for none; None (default):
            :data:`DEFAULT_PREVIEW_TIME` with a road, 0 without.
        speeds: gain-schedule grid [m/s], increasing.
        feedforward: ``"full"`` (Rajamani eq. 3.12, the default), ``"steer"`` (the
            steady-state steer L kappa + K_us Vx^2 kappa / g without the k3 e2_ss
            term: the feedback then holds a steady lateral offset of about
            k3 e2_ss / k1 in a bend, 8 cm at 20 m/s on a 150 m radius), or ``"none"``.
    """

    def __init__(self, params: VehicleParams, dt: float, max_steer: float, *,
                 road: Callable[[], Any] | None = None, weights: LQRWeights = LQRWeights(),
                 preview_time: float | None = None,
                 speeds: tuple[float, ...] | None = None, feedforward: str = "full"):
        _check_params(params)
        if feedforward not in FEEDFORWARD_MODES:
            raise ValueError(f"feedforward must be one of {FEEDFORWARD_MODES}, got {feedforward!r}")
        _check_positive("dt", dt)
        _check_positive("max_steer", max_steer)
        if not isinstance(weights, LQRWeights):
            raise ValueError(f"weights must be an LQRWeights, got {type(weights).__name__}")
        if preview_time is None:
            preview_time = DEFAULT_PREVIEW_TIME if road is not None else 0.0
        if isinstance(preview_time, bool) or not isinstance(preview_time, (int, float)) or not (
                math.isfinite(preview_time) and preview_time >= 0):
            raise ValueError(f"preview_time must be a finite number >= 0 s, got {preview_time!r}")
        if preview_time > 0 and road is None:
            raise ValueError("preview_time > 0 needs the road (pass road=, or use from_env)")
        speeds = schedule_speeds(speeds)
        self.params = params
        self.dt = float(dt)
        self.max_steer = float(max_steer)
        self.weights = weights
        self.preview_time = float(preview_time)
        self.feedforward = feedforward
        self.speeds = np.array(speeds)
        self.gains = _gain_schedule(params, self.dt, weights, speeds)
        self._road = road

    @classmethod
    def from_env(cls, env, **kwargs) -> "LQRLaneKeeper":
        """A keeper for ``env`` (a BicyclePlanarEnv, wrapped or not); ``kwargs`` as
        for the constructor."""
        base, task = _unwrap(env)
        kwargs.setdefault("road", lambda: base.road)
        return cls(task.params, task.dt, task.max_steer, **kwargs)

    def reset(self) -> None:
        """Start an episode (the controller is static: nothing to clear)."""

    def gain(self, vx: float) -> np.ndarray:
        """The scheduled gain K(vx) (shape (4,)) for delta = -K x [rad per SI unit]."""
        if not math.isfinite(vx):
            raise ValueError(f"vx must be finite, got {vx!r}")
        if len(self.speeds) == 1:
            return self.gains[0].copy()
        return np.array([np.interp(abs(vx), self.speeds, self.gains[:, j])
                         for j in range(self.gains.shape[1])])

    def error_state(self, info: Mapping[str, float]) -> np.ndarray:
        """x = [e1 [m], e1' [m/s], e2 [rad], e2' [rad/s]] from the env's ``info``."""
        return lateral_error_state(info, type(self).__name__)

    def feedforward_curvature(self, info: Mapping[str, float]) -> float:
        """Road curvature [1/m] ``preview_time`` ahead of the vehicle."""
        if self.preview_time == 0.0:
            return float(info["curvature"])
        road = self._road()
        if road is None:
            raise ValueError("the env has no road (road=None): lane keeping needs one")
        ahead = info["s"] + max(info["vx"], 0.0) * self.preview_time
        if road.closed:  # across the start line of a circuit
            ahead = math.fmod(ahead, road.lap_length)
        return float(road.curvature_at(ahead))

    def steer_angle(self, obs, info: Mapping[str, float]) -> float:
        """Front steer [rad], before saturation at ``max_steer``."""
        x = self.error_state(info)
        vx = info["vx"]
        K = self.gain(vx)
        steer = -float(K @ x)
        if self.feedforward != "none":
            steer_ss, heading_ss = steady_state_cornering(self.params, vx, self.feedforward_curvature(info))
            steer += steer_ss
            if self.feedforward == "full":
                # Rajamani eq. 3.12: k3 e2_ss stops the feedback fighting the body slip.
                steer += K[2] * heading_ss
        return steer

    def steer_command(self, obs, info: Mapping[str, float]) -> float:
        """Normalized steer command in [-1, 1]."""
        return _clip_unit(self.steer_angle(obs, info) / self.max_steer)

    def act(self, obs, info: Mapping[str, float]) -> np.ndarray:
        """[steer command, 0]: steering only (combine with a speed controller in a
        :class:`BaselineDriver` to also hold the speed)."""
        return _action(self.steer_command(obs, info), 0.0)

    __call__ = act


class PurePursuit:
    """Pure-pursuit steering toward a point on the centreline ahead of the rear axle.

    The look-ahead point P lies ``ld = clip(lookahead_time * Vx, min, max)`` [m] of
    arc beyond the rear axle's station (s - b). The circle through the rear axle,
    tangent to its direction of travel and through P, has curvature
    ``kappa = 2 sin(alpha) / |P - rear|`` with alpha the angle to P; the steer is the
    kinematic (Ackermann) steer for it plus the understeer term::

        delta = atan(L kappa) + K_us Vx^2 kappa / g

    With ``slip_compensation`` the direction of travel is the rear axle's velocity
    (yaw + atan2(vy - b r, vx)), not the heading: in a bend the rear tires slip by
    alpha_r = Fyr / C_alpha_r, and textbook pure pursuit, which assumes they roll,
    would settle inside the bend by about ld alpha_r / 2.

    Args:
        params: the vehicle [SI].
        max_steer: steer angle of a unit command [rad].
        road: a callable returning the current :class:`bicycle_env.Road`.
        lookahead_time, min_lookahead, max_lookahead: look-ahead [s, m, m].
        understeer_compensation: add the K_us term.
        slip_compensation: aim from the rear axle's velocity direction.
    """

    def __init__(self, params: VehicleParams, max_steer: float, road: Callable[[], Any], *,
                 lookahead_time: float = DEFAULT_LOOKAHEAD_TIME,
                 min_lookahead: float = DEFAULT_MIN_LOOKAHEAD,
                 max_lookahead: float = DEFAULT_MAX_LOOKAHEAD,
                 understeer_compensation: bool = True, slip_compensation: bool = True):
        _check_params(params)
        _check_positive("max_steer", max_steer)
        if not callable(road):
            raise ValueError("road must be a callable returning the env's current Road")
        _check_positive("lookahead_time", lookahead_time)
        _check_positive("min_lookahead", min_lookahead)
        _check_positive("max_lookahead", max_lookahead)
        if max_lookahead < min_lookahead:
            raise ValueError(f"max_lookahead ({max_lookahead}) must be >= min_lookahead ({min_lookahead})")
        self.params = params
        self.max_steer = float(max_steer)
        self.lookahead_time = float(lookahead_time)
        self.min_lookahead = float(min_lookahead)
        self.max_lookahead = float(max_lookahead)
        self.understeer_compensation = bool(understeer_compensation)
        self.slip_compensation = bool(slip_compensation)
        self._road = road

    @classmethod
    def from_env(cls, env, **kwargs) -> "PurePursuit":
        """A pure-pursuit steerer for ``env``; ``kwargs`` as for the constructor."""
        base, task = _unwrap(env)
        return cls(task.params, task.max_steer, lambda: base.road, **kwargs)

    def reset(self) -> None:
        """Start an episode (nothing to clear)."""

    def lookahead(self, vx: float) -> float:
        """Look-ahead arc length [m] at speed ``vx`` [m/s]."""
        return min(max(self.lookahead_time * abs(vx), self.min_lookahead), self.max_lookahead)

    def path_curvature(self, info: Mapping[str, float]) -> float:
        """Curvature [1/m] of the arc from the rear axle through the look-ahead point."""
        _require_info(info, PURE_PURSUIT_INFO_KEYS, type(self).__name__)
        road = self._road()
        if road is None:
            raise ValueError("the env has no road (road=None): lane keeping needs one")
        b = self.params.b
        yaw, vx = info["yaw"], info["vx"]
        rear_x = info["x"] - b * math.cos(yaw)
        rear_y = info["y"] - b * math.sin(yaw)
        target_s = info["s"] - b + self.lookahead(vx)
        if road.closed:  # across the start line of a circuit
            target_s = target_s % road.lap_length
        px = float(np.interp(target_s, road.s, road.x))
        py = float(np.interp(target_s, road.s, road.y))
        course = yaw
        if self.slip_compensation and vx > MODEL_MIN_SPEED:
            course += math.atan2(info["vy"] - b * info["yaw_rate"], vx)
        dx, dy = px - rear_x, py - rear_y
        distance_sq = max(dx * dx + dy * dy, MIN_LOOKAHEAD_SQ)
        lateral = -math.sin(course) * dx + math.cos(course) * dy
        return 2.0 * lateral / distance_sq

    def steer_angle(self, obs, info: Mapping[str, float]) -> float:
        """Front steer [rad], before saturation."""
        kappa = self.path_curvature(info)
        steer = math.atan(self.params.wheelbase * kappa)
        if self.understeer_compensation:
            vx = info["vx"]
            steer += self.params.understeer_gradient * vx * vx * kappa / GRAVITY
        return steer

    def steer_command(self, obs, info: Mapping[str, float]) -> float:
        """Normalized steer command in [-1, 1]."""
        return _clip_unit(self.steer_angle(obs, info) / self.max_steer)

    def act(self, obs, info: Mapping[str, float]) -> np.ndarray:
        """[steer command, 0]: steering only."""
        return _action(self.steer_command(obs, info), 0.0)

    __call__ = act


class SpeedController:
    """PI speed control on the front wheel torque, with anti-windup and feed-forward.

    The commanded longitudinal acceleration is ``a = kp (v_t - vx) + ki I`` with
    ``kp = 2 zeta wn``, ``ki = wn^2`` (the closed loop of the integrator plant
    dVx/dt = a is then s^2 + 2 zeta wn s + wn^2). The torque realises it through
    the body-x force balance of the bicycle model::

        m (dVx/dt - r Vy) = Fxf cos(delta) - Fyf sin(delta)
        =>  Qf = Rfe (m (a - r Vy) + Fyf sin(delta)) / cos(delta)

    so the lateral-force drag ``-Fyf sin(delta)`` (the model's only resistance) and
    the r Vy coupling are fed forward with the last applied steer and front force
    from ``info``. Anti-windup by conditional integration: the integrator holds
    while the torque is saturated in the direction the error pushes it.

    Args:
        params: the vehicle [SI].
        dt: control period [s] (integration step of I).
        max_torque: torque of a unit command [N m].
        target_speed: [m/s]; ``info["target_speed"]`` overrides it when present.
        bandwidth: closed-loop natural frequency wn [rad/s].
        damping: closed-loop damping ratio zeta [-].
        feedforward: add the drag and coupling feed-forward.
    """

    def __init__(self, params: VehicleParams, dt: float, max_torque: float, target_speed: float, *,
                 bandwidth: float = DEFAULT_SPEED_BANDWIDTH, damping: float = DEFAULT_SPEED_DAMPING,
                 feedforward: bool = True):
        _check_params(params)
        for name, value in (("dt", dt), ("max_torque", max_torque), ("target_speed", target_speed),
                            ("bandwidth", bandwidth), ("damping", damping)):
            _check_positive(name, value)
        self.params = params
        self.dt = float(dt)
        self.max_torque = float(max_torque)
        self.target_speed = float(target_speed)
        self.kp = 2.0 * damping * bandwidth          # 1/s
        self.ki = bandwidth * bandwidth              # 1/s^2
        self.feedforward = bool(feedforward)
        self.integral = 0.0                          # m (integral of the speed error)

    @classmethod
    def from_env(cls, env, **kwargs) -> "SpeedController":
        """A speed controller for ``env`` at its target speed."""
        _, task = _unwrap(env)
        return cls(task.params, task.dt, task.max_torque, task.nominal_target_speed, **kwargs)

    def reset(self) -> None:
        """Start an episode: clear the integrator."""
        self.integral = 0.0

    def torque(self, obs, info: Mapping[str, float]) -> float:
        """Front wheel torque [N m] within +-max_torque; advances the integrator."""
        _require_info(info, SPEED_INFO_KEYS, type(self).__name__)
        target = float(info.get("target_speed", self.target_speed))
        error = target - info["vx"]
        m, radius = self.params.mass, self.params.wheel_radius_front
        steer = info["steer"]
        # cos(delta) >= cos(max_steer) > 0 for any steer the env accepts (< pi/2).
        cos_steer = math.cos(steer)

        def torque_for(integral: float) -> float:
            accel = self.kp * error + self.ki * integral
            if self.feedforward:
                return front_torque_for(accel, info["vx"], info["vy"], info["yaw_rate"], steer,
                                        info["fy_front"], self.params)
            return radius * m * accel / cos_steer

        candidate = self.integral + error * self.dt
        unsaturated = torque_for(candidate)
        # Conditional integration: integrate unless that drives the torque further
        # into saturation.
        if abs(unsaturated) <= self.max_torque or unsaturated * error < 0.0:
            self.integral = candidate
        return min(max(torque_for(self.integral), -self.max_torque), self.max_torque)

    def torque_command(self, obs, info: Mapping[str, float]) -> float:
        """Normalized torque command in [-1, 1]."""
        return _clip_unit(self.torque(obs, info) / self.max_torque)

    def act(self, obs, info: Mapping[str, float]) -> np.ndarray:
        """[0, torque command]: speed only, wheels straight."""
        return _action(0.0, self.torque_command(obs, info))

    __call__ = act


#: Lateral controllers by name, for :meth:`BaselineDriver.from_env`.
LATERAL_CONTROLLERS = {"lqr": LQRLaneKeeper, "pure_pursuit": PurePursuit}


class BaselineDriver:
    """A lateral controller (steer) and a :class:`SpeedController` (torque) as one
    policy: ``act(obs, info)`` is the env action [steer cmd, torque cmd]."""

    def __init__(self, lateral, speed: SpeedController):
        for name, part, method in (("lateral", lateral, "steer_command"),
                                   ("speed", speed, "torque_command")):
            if not (callable(getattr(part, method, None)) and callable(getattr(part, "reset", None))):
                raise ValueError(f"{name} must have reset() and {method}(obs, info), got {part!r}")
        self.lateral = lateral
        self.speed = speed

    @classmethod
    def from_env(cls, env, lateral: str = "lqr", lateral_kwargs: dict | None = None,
                 speed_kwargs: dict | None = None) -> "BaselineDriver":
        """A driver for ``env`` with the lateral controller named ``lateral``
        (one of :data:`LATERAL_CONTROLLERS`)."""
        if lateral not in LATERAL_CONTROLLERS:
            raise ValueError(f"lateral must be one of {sorted(LATERAL_CONTROLLERS)}, got {lateral!r}")
        return cls(LATERAL_CONTROLLERS[lateral].from_env(env, **(lateral_kwargs or {})),
                   SpeedController.from_env(env, **(speed_kwargs or {})))

    def reset(self) -> None:
        """Start an episode."""
        self.lateral.reset()
        self.speed.reset()

    def act(self, obs, info: Mapping[str, float]) -> np.ndarray:
        """The env action: float32 (2,) in [-1, 1]."""
        return _action(self.lateral.steer_command(obs, info), self.speed.torque_command(obs, info))

    __call__ = act


# --- helpers -----------------------------------------------------------------------

#: Floor on the squared look-ahead distance [m^2] (the point can never coincide
#: with the rear axle on a sane road; this only keeps the division finite).
MIN_LOOKAHEAD_SQ = 1.0


def _unwrap(env):
    """(the unwrapped env, its LaneKeepingSpec): the task says the vehicle and the
    scaling, the env the road of the current episode."""
    base = getattr(env, "unwrapped", env)
    task = getattr(base, "task", None)
    if not isinstance(task, LaneKeepingSpec):
        raise ValueError(f"expected a BicyclePlanarEnv (wrapped or not); {type(base).__name__} "
                         f"has no LaneKeepingSpec 'task'")
    if not hasattr(base, "road"):
        raise ValueError(f"expected a BicyclePlanarEnv (wrapped or not); {type(base).__name__} has no 'road'")
    return base, task


def _check_params(params) -> None:
    if not isinstance(params, VehicleParams):
        raise ValueError(f"params must be a VehicleParams, got {type(params).__name__}")


def _check_positive(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _model_speed(vx: float) -> float:
    if not math.isfinite(vx):
        raise ValueError(f"vx must be finite, got {vx!r}")
    return max(abs(float(vx)), MODEL_MIN_SPEED)


def _require_info(info, keys, who: str) -> None:
    if not isinstance(info, Mapping):
        raise ValueError(f"{who} needs the env's info dict, got {type(info).__name__}")
    missing = [k for k in keys if k not in info]
    if missing:
        raise ValueError(f"{who} needs info keys {missing} (the env's step/reset info)")


def _clip_unit(value: float) -> float:
    return min(max(value, -1.0), 1.0)


def _action(steer_cmd: float, torque_cmd: float) -> np.ndarray:
    return np.array([steer_cmd, torque_cmd], dtype=np.float32)
