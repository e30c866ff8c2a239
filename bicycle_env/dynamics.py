"""Planar single-track (bicycle) dynamics and their fixed-step integration.

This module is the one source of truth for the equations of motion: the single
env, the vector env, the scenarios and the metrics all call these kernels.

Frames and signs: body frame, x forward, y left, yaw rate r counter-clockwise
positive; world frame X, Y with yaw psi from the X axis. Forces are per axle.

Equations (the seed report's, with its sign typo in eq. 6/7 corrected, and the
standard rear-steer terms added; see ``shared/notes/physics.md``)::

    Fxf = Qf / Rfe,  Fxr = Qr / Rre
    alpha_f = delta_f - (Vy + a r) / Vx,  alpha_r = delta_r - (Vy - b r) / Vx
    m (dVx/dt - r Vy) = Fxf cos df - Fyf sin df + Fxr cos dr - Fyr sin dr
    m (dVy/dt + r Vx) = Fxf sin df + Fyf cos df + Fxr sin dr + Fyr cos dr
    Izz dr/dt         = a (Fxf sin df + Fyf cos df) - b (Fxr sin dr + Fyr cos dr)
    dpsi/dt = r,  dX/dt = Vx cos psi - Vy sin psi,  dY/dt = Vx sin psi + Vy cos psi

Low speed, standstill and reverse
---------------------------------
The slip angle ``delta - V_lat / Vx`` is singular at Vx = 0, and the lateral
dynamics are stiff at low speed (eigenvalues grow like 1/Vx, about 120 1/s at
1 m/s for the seed vehicle), which breaks any fixed-step integrator. We write the
slip angle in its velocity form and bound the denominator::

    alpha = (Vx delta - V_lat) / max(|Vx|, v_floor)        (small-angle, default)
    alpha = atan2(-v_w, max(|u_w|, v_floor))                (exact, wheel frame)

with V_lat = Vy + a r (front) or Vy - b r (rear), (u_w, v_w) the axle velocity in
the wheel frame, and ``v_floor = VehicleParams.slip_speed_floor`` (1 m/s). Above
the floor this is the textbook slip angle (for Vx > 0 exactly the seed's form; in
reverse it keeps the force opposing the lateral sliding, which the seed's form
does not). Below it each axle is a lateral damper of constant rate C / v_floor:
the stiffness stays bounded at every speed (so RK4 with the default 12.5 ms step
is stable with a margin of about 1.9 on the worst eigenvalue), the model is
continuous, and its steady state is kinematic rolling (the axle's lateral
velocity goes to Vx delta, so r -> Vx (df - dr) / L with small-angle slip and
Vx (tan df - tan dr) / L with exact slip), which is what a real car does when it
crawls. There is no switch between models and nothing to tune but the floor.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .params import (
    P_A,
    P_B,
    P_C_FRONT,
    P_C_REAR,
    P_FZ_FRONT,
    P_FZ_REAR,
    P_MASS,
    P_MU,
    P_RADIUS_FRONT,
    P_RADIUS_REAR,
    P_SHAPE,
    P_SLIP_SPEED_FLOOR,
    P_YAW_INERTIA,
    VehicleParams,
)
from .road import centreline_at, frenet_rates
from .tires import tire_force, tire_model_code

# State vector layout [SI]: longitudinal and lateral body velocity [m/s], yaw rate
# [rad/s], yaw [rad], world position [m].
S_VX, S_VY, S_YAW_RATE, S_YAW, S_X, S_Y = range(6)
N_STATE = 6
STATE_NAMES = ("vx", "vy", "yaw_rate", "yaw", "x", "y")
# Road (Frenet) coordinates appended when following a road: arc length [m] and
# lateral error [m, + left of the centreline].
S_ROAD_S, S_LATERAL_ERROR = range(6, 8)
N_STATE_ON_ROAD = 8

# Input vector layout: front steer [rad], front wheel torque [N m], rear wheel
# torque [N m], rear steer [rad]. The same order as the env's full action.
U_STEER, U_TORQUE_FRONT, U_TORQUE_REAR, U_STEER_REAR = range(4)
N_INPUT = 4
INPUT_NAMES = ("steer", "torque_front", "torque_rear", "steer_rear")

SLIP_SMALL_ANGLE = 0
SLIP_EXACT = 1
SLIP_MODELS = {"small_angle": SLIP_SMALL_ANGLE, "exact": SLIP_EXACT}


def slip_model_code(slip: str | int) -> int:
    """The ``SLIP_*`` code of a slip-angle model given by name or code."""
    if isinstance(slip, str):
        try:
            return SLIP_MODELS[slip]
        except KeyError:
            raise ValueError(
                f"unknown slip-angle model {slip!r}; expected one of {sorted(SLIP_MODELS)}"
            ) from None
    if slip in (SLIP_SMALL_ANGLE, SLIP_EXACT):
        return int(slip)
    raise ValueError(f"unknown slip-angle model code {slip!r}")


@njit(cache=True, inline="always")
def axle_slip_angle(vx, lateral_velocity, steer, speed_floor, slip_model):
    """Slip angle [rad] of an axle whose contact point moves at (vx, lateral_velocity)
    in the body frame, steered by ``steer`` [rad]. See the module docstring."""
    if slip_model == SLIP_SMALL_ANGLE:
        return (vx * steer - lateral_velocity) / max(abs(vx), speed_floor)
    cos_s = math.cos(steer)
    sin_s = math.sin(steer)
    u_wheel = vx * cos_s + lateral_velocity * sin_s
    v_wheel = -vx * sin_s + lateral_velocity * cos_s
    return math.atan2(-v_wheel, max(abs(u_wheel), speed_floor))


@njit(cache=True, inline="always")
def axle_lateral_forces(vx, vy, yaw_rate, steer, steer_rear, params, tire_model, slip_model):
    """(alpha_f, alpha_r, Fyf, Fyr): slip angles [rad] and lateral axle forces [N]."""
    a = params[P_A]
    b = params[P_B]
    floor = params[P_SLIP_SPEED_FLOOR]
    alpha_f = axle_slip_angle(vx, vy + a * yaw_rate, steer, floor, slip_model)
    alpha_r = axle_slip_angle(vx, vy - b * yaw_rate, steer_rear, floor, slip_model)
    mu = params[P_MU]
    shape = params[P_SHAPE]
    fy_f = tire_force(tire_model, alpha_f, params[P_C_FRONT], mu * params[P_FZ_FRONT], shape)
    fy_r = tire_force(tire_model, alpha_r, params[P_C_REAR], mu * params[P_FZ_REAR], shape)
    return alpha_f, alpha_r, fy_f, fy_r


@njit(cache=True, inline="always")
def body_accelerations(vx, vy, yaw_rate, steer, torque_f, torque_r, steer_rear, params,
                       tire_model, slip_model):
    """(dVx/dt, dVy/dt, dr/dt, ay): body-frame accelerations [m/s^2, rad/s^2] and the
    lateral acceleration ay = dVy/dt + r Vx [m/s^2]."""
    a = params[P_A]
    b = params[P_B]
    m = params[P_MASS]
    fx_f = torque_f / params[P_RADIUS_FRONT]
    fx_r = torque_r / params[P_RADIUS_REAR]
    _, _, fy_f, fy_r = axle_lateral_forces(
        vx, vy, yaw_rate, steer, steer_rear, params, tire_model, slip_model
    )
    sin_f = math.sin(steer)
    cos_f = math.cos(steer)
    sin_r = math.sin(steer_rear)
    cos_r = math.cos(steer_rear)
    front_lateral = fx_f * sin_f + fy_f * cos_f  # body-y force of the front axle
    rear_lateral = fx_r * sin_r + fy_r * cos_r
    force_x = fx_f * cos_f - fy_f * sin_f + fx_r * cos_r - fy_r * sin_r
    force_y = front_lateral + rear_lateral
    yaw_moment = a * front_lateral - b * rear_lateral
    ay = force_y / m
    return force_x / m + yaw_rate * vy, ay - yaw_rate * vx, yaw_moment / params[P_YAW_INERTIA], ay


@njit(cache=True, inline="always")
def state_derivative(vx, vy, yaw_rate, yaw, inputs, params, tire_model, slip_model):
    """Time derivative of the state (vx, vy, yaw_rate, yaw, x, y)."""
    dvx, dvy, dr, _ = body_accelerations(
        vx, vy, yaw_rate, inputs[U_STEER], inputs[U_TORQUE_FRONT], inputs[U_TORQUE_REAR],
        inputs[U_STEER_REAR], params, tire_model, slip_model,
    )
    cos_y = math.cos(yaw)
    sin_y = math.sin(yaw)
    return dvx, dvy, dr, yaw_rate, vx * cos_y - vy * sin_y, vx * sin_y + vy * cos_y


@njit(cache=True)
def rk4_advance(state, inputs, params, tire_model, slip_model, dt, substeps, profile, cursor):
    """Advance ``state`` in place by ``dt`` [s] with ``substeps`` classic RK4 steps,
    the inputs held constant (zero-order hold).

    ``state`` is float64[6] (vx, vy, yaw_rate, yaw, x, y), or float64[8] with the
    road coordinates (s, lateral error) appended when the vehicle follows a road
    whose centreline is ``profile`` (``Road.profile``); pass a (3, 0) array for no
    road. Returns the updated knot cursor (see ``road.centreline_at``).
    """
    on_road = profile.shape[1] > 0
    h = dt / substeps
    vx = state[S_VX]
    vy = state[S_VY]
    r = state[S_YAW_RATE]
    psi = state[S_YAW]
    x = state[S_X]
    y = state[S_Y]
    s = state[S_ROAD_S] if on_road else 0.0
    e = state[S_LATERAL_ERROR] if on_road else 0.0
    # Stage rates of (vx, vy, r, psi, x, y) from the vehicle and (s, e) from the road.
    k = np.zeros((4, 8))
    for _ in range(substeps):
        for stage in range(4):
            c = 0.0 if stage == 0 else (h if stage == 3 else 0.5 * h)
            p = stage - 1 if stage > 0 else 0
            vx_i = vx + c * k[p, 0]
            vy_i = vy + c * k[p, 1]
            psi_i = psi + c * k[p, 3]
            rates = state_derivative(vx_i, vy_i, r + c * k[p, 2], psi_i, inputs, params,
                                     tire_model, slip_model)
            for j in range(6):
                k[stage, j] = rates[j]
            if on_road:
                kappa, road_heading, cursor = centreline_at(profile, s + c * k[p, 6], cursor)
                road_rates = frenet_rates(vx_i, vy_i, e + c * k[p, 7], psi_i - road_heading, kappa)
                k[stage, 6] = road_rates[0]
                k[stage, 7] = road_rates[1]
        w = h / 6.0
        vx += w * (k[0, 0] + 2.0 * k[1, 0] + 2.0 * k[2, 0] + k[3, 0])
        vy += w * (k[0, 1] + 2.0 * k[1, 1] + 2.0 * k[2, 1] + k[3, 1])
        r += w * (k[0, 2] + 2.0 * k[1, 2] + 2.0 * k[2, 2] + k[3, 2])
        psi += w * (k[0, 3] + 2.0 * k[1, 3] + 2.0 * k[2, 3] + k[3, 3])
        x += w * (k[0, 4] + 2.0 * k[1, 4] + 2.0 * k[2, 4] + k[3, 4])
        y += w * (k[0, 5] + 2.0 * k[1, 5] + 2.0 * k[2, 5] + k[3, 5])
        s += w * (k[0, 6] + 2.0 * k[1, 6] + 2.0 * k[2, 6] + k[3, 6])
        e += w * (k[0, 7] + 2.0 * k[1, 7] + 2.0 * k[2, 7] + k[3, 7])
    state[S_VX] = vx
    state[S_VY] = vy
    state[S_YAW_RATE] = r
    state[S_YAW] = psi
    state[S_X] = x
    state[S_Y] = y
    if on_road:
        state[S_ROAD_S] = s
        state[S_LATERAL_ERROR] = e
    return cursor


# ---------------------------------------------------------------------------
# Thin Python entry points (tests, scenarios, metrics, notebooks).
# ---------------------------------------------------------------------------

def derivative(state, inputs, params: VehicleParams | None = None, tire="linear",
               slip="small_angle") -> np.ndarray:
    """d(state)/dt as a float64[6] array, for one state and input vector."""
    p = (params or VehicleParams()).to_array()
    s = np.asarray(state, dtype=np.float64)
    u = np.asarray(inputs, dtype=np.float64)
    return np.array(state_derivative(s[S_VX], s[S_VY], s[S_YAW_RATE], s[S_YAW], u, p,
                                     tire_model_code(tire), slip_model_code(slip)))


def simulate(initial_state, inputs, dt: float, params: VehicleParams | None = None,
             tire="linear", slip="small_angle", substeps: int = 4) -> np.ndarray:
    """Integrate from ``initial_state`` through a sequence of held inputs.

    Args:
        initial_state: (vx, vy, yaw_rate, yaw, x, y) [SI].
        inputs: array (n, 4) of (steer, torque_front, torque_rear, steer_rear), each
            row held for ``dt`` seconds.
        dt: hold period [s]; ``substeps`` RK4 steps are taken per period.

    Returns:
        float64 array (n + 1, 6): the state at t = 0, dt, ..., n dt.
    """
    p = (params or VehicleParams()).to_array()
    u = np.ascontiguousarray(inputs, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != N_INPUT:
        raise ValueError(f"inputs must have shape (n, {N_INPUT}), got {u.shape}")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    if int(substeps) < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps!r}")
    return _simulate(np.array(initial_state, dtype=np.float64), u, p, tire_model_code(tire),
                     slip_model_code(slip), float(dt), int(substeps))


@njit(cache=True)
def _simulate(state, inputs, params, tire_model, slip_model, dt, substeps):
    out = np.empty((inputs.shape[0] + 1, N_STATE))
    out[0] = state
    no_road = np.empty((3, 0))
    for i in range(inputs.shape[0]):
        rk4_advance(state, inputs[i], params, tire_model, slip_model, dt, substeps, no_road, 0)
        out[i + 1] = state
    return out
