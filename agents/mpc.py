"""A linear model-predictive lane keeper: the lateral-error model of
:mod:`agents.controllers`, the road's curvature (and speed) ahead over the horizon,
steer and steer-rate limits, one quadratic program per control period solved by OSQP.

**Model.** The LQR's error dynamics (Rajamani eq. 2.45, :func:`lateral_error_model`),
x = [e1, e1', e2, e2'], discretised with a zero-order hold at the env's control
period for the steer and for the road's yaw rate psi_dot_des = v kappa::

    x_{k+1} = Ad x_k + Bd delta_k + Ed v_k kappa_k,   k = 0 .. N-1

The matrices are those of the speed band nearest the current Vx (the LQR's gain-
schedule grid, 2 to 40 m/s in 1 m/s steps); the road ahead enters through the
vector terms only: the station s_k advances with the planned speed v_k (the road's
speed profile when the keeper is given one, else the current Vx) and kappa_k is the
curvature at the middle of step k (wrapping on a closed road).

**Cost.** Tracking the steady state of the curvature at each step (the reference
the LQR's feed-forward builds in, :func:`steady_state_cornering`): with
r_k = [0, 0, e2_ss(v_k, kappa_k), 0] and u_k = delta_ss(v_k, kappa_k),

    sum_{k<N} (x_k - r_k)' Q (x_k - r_k) + R (delta_k - u_k)^2 + (x_N - r_N)' P (x_N - r_N)

with Bryson weights Q, R (:class:`LQRWeights`, :data:`DEFAULT_WEIGHTS`) and P the
solution of the discrete algebraic Riccati equation of the band. With that terminal
cost and no active constraint the first move is exactly the infinite-horizon LQR's:
on a straight the keeper is the LQR of the same weights; what it adds is the preview
and the limits.

**Constraints.** |delta_k| <= max_steer and |delta_k - delta_{k-1}| <= max_steer_rate dt,
with delta_{-1} the steer the env applied last (``info["steer"]``).

**Solver.** The sparse QP over (x_0..x_N, delta_0..delta_{N-1}) is set up once per
speed band (OSQP factorises its matrices then); each step updates only the vectors
(the measured x_0, the road terms, the references, the bounds around the last steer)
and warm-starts from the band's previous solution. Should OSQP not converge within
its iteration limit (``solve_failures`` counts it) the keeper holds the last steer.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any, Callable, Mapping

import numpy as np

try:
    import scipy.linalg
    import scipy.sparse as sparse
except ModuleNotFoundError as err:  # an extra: name the one to install, not only the module
    raise ImportError('agents.mpc needs scipy: pip install "bicycle-env[train]"', name=err.name) from err

from bicycle_env.vehicle.params import VehicleParams

from .controllers import (
    MODEL_MIN_SPEED,
    LQRWeights,
    discretise_zoh,
    lateral_error_model,
    lateral_error_state,
    schedule_speeds,
    steady_state_cornering,
)
from .road_speed import RoadSpeed

#: Default horizon [steps]: 1 s at the env's 0.05 s period, 20 m of road at
#: 20 m/s; beyond it the terminal (LQR) cost stands in for the rest. A longer
#: horizon does not track better: the model's matrices are those of the current
#: speed band, so where the profile brakes or accelerates, predictions far ahead are
#: the least faithful (measured: see docs/performance.md).
DEFAULT_HORIZON = 20
#: Default cost: the LQR's Bryson weights with a steer deviation of 0.05 rad
#: acceptable (the LQR's 0.01 rad is for the feedback on top of its feed-forward).
#: The MPC's steer penalty is on the deviation from the steady-state steer of the
#: curvature ahead, which on a clothoid is not the steer the path needs: a 0.01 rad
#: scale held the steer back (settled RMS on curves.xodr 7.4 mm against 1.4 mm).
DEFAULT_WEIGHTS = LQRWeights(steer=0.05)
#: Default steer-rate limit [rad/s] at the road wheels: a driver's fast handwheel
#: rate of about 900 deg/s through a 16:1 steering ratio.
DEFAULT_MAX_STEER_RATE = 1.0
#: OSQP's absolute and relative tolerances: 1e-6 rad of steer is far below anything
#: the vehicle responds to, and warm-started solves converge in tens of iterations.
DEFAULT_TOLERANCE = 1e-6
#: OSQP iteration limit per solve.
MAX_ITERATIONS = 4000
#: Convergence of the planned stations over the horizon [m].
FIXED_POINT_TOLERANCE = 1e-6
#: Error-state size of the lateral model.
N_ERROR_STATE = 4


class MPCLaneKeeper:
    """Linear MPC steering on the lateral-error model (module docstring).

    Args:
        params: the vehicle [SI].
        dt: control period [s] (the env's; the model is discretised with it).
        max_steer: steer angle of a unit command [rad]; also the steer limit.
        road: a callable returning the current :class:`bicycle_env.Road`.
        road_speed: the road's speed profile (:class:`agents.road_speed.RoadSpeed`)
            for the planned speed over the horizon; None plans at the current Vx.
        horizon: prediction steps N.
        weights: Q and R (Bryson's rule, as the LQR's; :data:`DEFAULT_WEIGHTS`).
        max_steer_rate: steer-rate limit [rad/s].
        speeds: the speed bands [m/s] (one QP each, built when first needed).
        tolerance: OSQP's eps_abs and eps_rel.

    Attributes:
        solve_failures: steps at which OSQP did not converge (the last steer held).
        solve_seconds: wall time [s] spent building the QP's vectors and solving it,
            summed over the solves.
        solves: solves so far.
    """

    def __init__(self, params: VehicleParams, dt: float, max_steer: float, road: Callable[[], Any], *,
                 road_speed: RoadSpeed | None = None, horizon: int = DEFAULT_HORIZON,
                 weights: LQRWeights = DEFAULT_WEIGHTS, max_steer_rate: float = DEFAULT_MAX_STEER_RATE,
                 speeds: tuple[float, ...] | None = None, tolerance: float = DEFAULT_TOLERANCE):
        if not isinstance(params, VehicleParams):
            raise ValueError(f"params must be a VehicleParams, got {type(params).__name__}")
        for name, value in (("dt", dt), ("max_steer", max_steer), ("max_steer_rate", max_steer_rate),
                            ("tolerance", tolerance)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not callable(road):
            raise ValueError("road must be a callable returning the env's current Road")
        if road_speed is not None and not isinstance(road_speed, RoadSpeed):
            raise ValueError(f"road_speed must be a RoadSpeed or None, got {type(road_speed).__name__}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1 step, got {horizon!r}")
        if not isinstance(weights, LQRWeights):
            raise ValueError(f"weights must be an LQRWeights, got {type(weights).__name__}")
        speeds = schedule_speeds(speeds)
        self.params = params
        self.dt = float(dt)
        self.max_steer = float(max_steer)
        self.max_steer_rate = float(max_steer_rate)
        self.horizon = int(horizon)
        self.weights = weights
        self.speeds = np.array(speeds)
        self.tolerance = float(tolerance)
        self.road_speed = road_speed
        self._road = road
        self._bands: dict[int, _BandQP] = {}
        self.solve_failures = 0
        self.solve_seconds = 0.0
        self.solves = 0

    @classmethod
    def from_env(cls, env, **kwargs) -> "MPCLaneKeeper":
        """A keeper for ``env`` (a BicyclePlanarEnv, wrapped or not): its vehicle,
        period, steer scale and road; ``kwargs`` as for the constructor."""
        base = getattr(env, "unwrapped", env)
        return cls(base.params, base.dt, base.max_steer, lambda: base.road, **kwargs)

    def reset(self) -> None:
        """Start an episode (nothing to clear: the QPs and their warm starts are kept)."""

    def band(self, vx: float) -> int:
        """Index of the speed band [m/s] nearest |vx|."""
        if not math.isfinite(vx):
            raise ValueError(f"vx must be finite, got {vx!r}")
        return int(np.argmin(np.abs(self.speeds - abs(vx))))

    def road_ahead(self, info: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """(planned speed v_k [m/s] at the start of each step, curvature kappa_k [1/m]
        at the middle of each step), k = 0 .. N, over the horizon from ``info["s"]``."""
        road = self._road()
        if road is None:
            raise ValueError("the env has no road (road=None): lane keeping needs one")
        n = self.horizon + 1
        v0 = max(info["vx"], 0.0)
        s = info["s"] + v0 * self.dt * np.arange(n)
        v = np.full(n, v0)
        if self.road_speed is not None:
            # s_k = s_{k-1} + v_{k-1} dt with v_k the profile's speed at s_k (k >= 1),
            # solved by fixed-point sweeps: sweep j makes s_0..s_j exact, and the
            # sweeps stop when nothing moves (after a few, not N: v varies slowly in s).
            for _ in range(n):
                v[1:] = self.road_speed.speed_at(s[1:])
                moved = s.copy()
                s[1:] = s[0] + self.dt * np.cumsum(v[:-1])
                if np.max(np.abs(s - moved)) < FIXED_POINT_TOLERANCE:
                    break
            v[1:] = self.road_speed.speed_at(s[1:])
        middle = s + 0.5 * v * self.dt
        if road.closed:
            middle = np.mod(middle, road.lap_length)
        return v, road.curvature_at(middle)

    def plan(self, info: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray] | None:
        """Solve the QP for the state in ``info``: (steer delta_0..N-1 [rad], states
        x_0..x_N (N+1, 4)), or None when OSQP did not converge."""
        x0 = lateral_error_state(info, type(self).__name__)
        if "steer" not in info:
            raise ValueError(f"{type(self).__name__} needs info key 'steer' (the applied steer)")
        index = self.band(info["vx"])
        qp = self._bands.get(index)
        if qp is None:
            qp = self._bands[index] = _BandQP(self, float(self.speeds[index]))
        v, kappa = self.road_ahead(info)
        start = time.perf_counter()
        solution = qp.solve(x0, float(info["steer"]), v, kappa)
        self.solve_seconds += time.perf_counter() - start
        self.solves += 1
        return solution

    def steer_angle(self, obs, info: Mapping[str, float]) -> float:
        """Front steer [rad] within the steer and steer-rate limits."""
        solution = self.plan(info)
        if solution is None:
            self.solve_failures += 1
            return float(info["steer"])
        steer = float(solution[0][0])
        # OSQP meets the bounds to its tolerance; clip so the limits hold exactly.
        rate = self.max_steer_rate * self.dt
        return min(max(steer, info["steer"] - rate, -self.max_steer), info["steer"] + rate, self.max_steer)

    def steer_command(self, obs, info: Mapping[str, float]) -> float:
        """Normalized steer command in [-1, 1]."""
        return min(max(self.steer_angle(obs, info) / self.max_steer, -1.0), 1.0)

    def act(self, obs, info: Mapping[str, float]) -> np.ndarray:
        """[steer command, 0]: steering only (pair it with a speed controller in a
        :class:`agents.controllers.BaselineDriver`)."""
        return np.array([self.steer_command(obs, info), 0.0], dtype=np.float32)

    __call__ = act


@functools.lru_cache(maxsize=256)
def band_model(params: VehicleParams, dt: float, weights: LQRWeights,
               speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, Ed, P) of a speed band [m/s]: the lateral-error model discretised with
    a zero-order hold over ``dt`` [s] for the steer (Bd) and the road's yaw rate (Ed),
    and the solution P of its discrete algebraic Riccati equation with the weights'
    Q and R. Cached (read-only arrays): every keeper of every evaluation env needs
    the same few."""
    A, B, E = lateral_error_model(params, speed)
    Ad, BEd = discretise_zoh(A, np.column_stack([B, E]), dt)
    Bd, Ed = BEd[:, 0].copy(), BEd[:, 1].copy()
    P = scipy.linalg.solve_discrete_are(Ad, Bd.reshape(-1, 1), weights.Q, weights.R)
    for array in (Ad, Bd, Ed, P):
        array.setflags(write=False)
    return Ad, Bd, Ed, P


class _BandQP:
    """The QP of one speed band: matrices fixed, vectors updated per solve.

    Variables z = [x_0, ..., x_N, delta_0, ..., delta_{N-1}]. Constraint rows:
    x_0 = x_meas (4); the dynamics Ad x_k + Bd delta_k - x_{k+1} = -Ed v_k kappa_k
    (4 N); delta_0 within the steer limit and the rate window round the last steer
    (1); delta_k within the steer limit (N - 1) and delta_k - delta_{k-1} within the
    rate window (N - 1).
    """

    def __init__(self, keeper: MPCLaneKeeper, speed: float):
        import osqp  # an optional dependency (bicycle-env[train] / [test])

        n, N = N_ERROR_STATE, keeper.horizon
        self.keeper = keeper
        Ad, Bd, self.Ed, P = band_model(keeper.params, keeper.dt, keeper.weights, speed)
        Q, R = keeper.weights.Q, keeper.weights.R
        self.n_x = n * (N + 1)
        cost = sparse.block_diag([sparse.kron(sparse.eye(N), Q), P, R[0, 0] * sparse.eye(N)],
                                 format="csc")
        self.Q_diag, self.R_scalar, self.P = np.diag(Q), float(R[0, 0]), P
        dynamics = sparse.hstack([
            sparse.kron(sparse.eye(N, N + 1), Ad) - sparse.kron(sparse.eye(N, N + 1, k=1), sparse.eye(n)),
            sparse.kron(sparse.eye(N), Bd.reshape(n, 1)),
        ])
        initial = sparse.hstack([sparse.eye(n), sparse.csc_matrix((n, self.n_x - n + N))])
        steer_rows = sparse.hstack([sparse.csc_matrix((N, self.n_x)), sparse.eye(N)])
        rate_rows = sparse.hstack([sparse.csc_matrix((N - 1, self.n_x)),
                                   sparse.eye(N - 1, N, k=1) - sparse.eye(N - 1, N)])
        constraints = sparse.vstack([initial, dynamics, steer_rows, rate_rows], format="csc")
        self.row_dynamics = n
        self.row_steer = n + n * N
        self.row_rate = self.row_steer + N
        self.lower = np.zeros(constraints.shape[0])
        self.upper = np.zeros(constraints.shape[0])
        rate = keeper.max_steer_rate * keeper.dt
        self.lower[self.row_steer:self.row_rate] = -keeper.max_steer
        self.upper[self.row_steer:self.row_rate] = keeper.max_steer
        self.lower[self.row_rate:] = -rate
        self.upper[self.row_rate:] = rate
        self.cost = cost
        self.q = np.zeros(cost.shape[0])
        self.solver = osqp.OSQP()
        self.solver.setup(cost, self.q, constraints, self.lower, self.upper, verbose=False,
                          eps_abs=keeper.tolerance, eps_rel=keeper.tolerance,
                          max_iter=MAX_ITERATIONS, warm_starting=True, polishing=False)
        self.solved = osqp.SolverStatus.OSQP_SOLVED
        # The steady state per unit curvature is c0 + c2 v^2 (steer: L + K_us v^2 / g;
        # heading: -b + a m v^2 / (C_r L)): two evaluations of steady_state_cornering
        # give both coefficients exactly, so the formulas stay in one place.
        (steer_1, heading_1), (steer_2, heading_2) = (
            steady_state_cornering(keeper.params, v, 1.0) for v in (1.0, 2.0))
        self.steer_per_curvature = (steer_1 - (steer_2 - steer_1) / 3.0, (steer_2 - steer_1) / 3.0)
        self.heading_per_curvature = (heading_1 - (heading_2 - heading_1) / 3.0,
                                      (heading_2 - heading_1) / 3.0)

    def solve(self, x0: np.ndarray, last_steer: float, v: np.ndarray, kappa: np.ndarray):
        keeper = self.keeper
        n, N = N_ERROR_STATE, keeper.horizon
        # References: the steady state of the curvature at each step.
        v_sq = np.maximum(v, MODEL_MIN_SPEED) ** 2
        steer_ref = (self.steer_per_curvature[0] + self.steer_per_curvature[1] * v_sq) * kappa
        heading_ref = (self.heading_per_curvature[0] + self.heading_per_curvature[1] * v_sq) * kappa
        # q = -W r: only e2 (index 2 of each state) and the steers have references.
        q = self.q
        q[:] = 0.0
        q[2:n * N:n] = -self.Q_diag[2] * heading_ref[:N]
        q[n * N:self.n_x] = -self.P[:, 2] * heading_ref[N]
        q[self.n_x:] = -self.R_scalar * steer_ref[:N]
        lower, upper = self.lower, self.upper
        lower[:n] = upper[:n] = x0
        disturbance = -np.outer(v[:N] * kappa[:N], self.Ed).ravel()
        lower[self.row_dynamics:self.row_steer] = disturbance
        upper[self.row_dynamics:self.row_steer] = disturbance
        rate = keeper.max_steer_rate * keeper.dt
        lower[self.row_steer] = max(-keeper.max_steer, last_steer - rate)
        upper[self.row_steer] = min(keeper.max_steer, last_steer + rate)
        self.solver.update(q=q, l=lower, u=upper)
        result = self.solver.solve(raise_error=False)
        if result.info.status_val != self.solved or result.x is None or not np.all(np.isfinite(result.x)):
            return None
        return result.x[self.n_x:], result.x[:self.n_x].reshape(N + 1, n)
