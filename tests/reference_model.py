"""Independent reference for the planar bicycle model, used by ``test_dynamics.py``.

A plain-Python/numpy transcription of the equations in ``docs/physics.md``; it
imports nothing from ``bicycle_env`` so that the tests compare the package against a
second, separately written model and against closed forms, never against itself.

Slip angles use the report's form alpha_f = delta_f - (Vy + a r)/Vx, alpha_r = delta_r -
(Vy - b r)/Vx, which is only meaningful for Vx well above the package's slip-speed floor
(1 m/s). Integration is scipy's DOP853 with rtol = atol = 1e-12, restarted at every input
change (inputs are held piecewise constant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

G = 9.81


@dataclass(frozen=True)
class Vehicle:
    """Raw physical constants (the report's vehicle by default); derived values computed here."""

    m: float = 3090.0
    izz: float = 5980.0
    a: float = 1.65
    b: float = 1.37
    cf: float = 76666.0
    cr: float = 186300.0
    rf: float = 0.32
    rr: float = 0.32
    mu: float = 1.0
    shape: float = 2.0

    @property
    def L(self) -> float:
        return self.a + self.b

    @property
    def fzf(self) -> float:
        return self.b * self.m * G / self.L

    @property
    def fzr(self) -> float:
        return self.a * self.m * G / self.L

    @property
    def k_us(self) -> float:
        """Understeer gradient Fzf/Cf - Fzr/Cr [rad/g]."""
        return self.fzf / self.cf - self.fzr / self.cr


REPORT_VEHICLE = Vehicle()


# --- tires ------------------------------------------------------------------------
def tire_linear(alpha, c, fz, mu=1.0, shape=2.0):
    """Fy = C alpha."""
    return c * alpha


def tire_nonlinear(alpha, c, fz, mu=1.0, shape=2.0):
    """Fy = A sin(B atan(C alpha / (A B))), A = mu Fz (report eq. 3a/3b)."""
    A = mu * fz
    return A * np.sin(shape * np.arctan(c * alpha / (A * shape)))


def tire_nonlinear_b2_closed_form(alpha, c, fz, mu=1.0):
    """The B = 2 identity: C alpha / (1 + (C alpha / (2 mu Fz))^2)."""
    x = c * alpha / (2.0 * mu * fz)
    return c * alpha / (1.0 + x * x)


TIRES = {"linear": tire_linear, "nonlinear": tire_nonlinear}


# --- equations of motion ----------------------------------------------------------
def slip_angle(vx, v_lat, steer, slip="report", floor=1.0):
    """Axle slip angle [rad]; the axle's contact point moves at (vx, v_lat) (body frame).

    * ``"report"``: delta - v_lat / vx, the report's form (valid for vx >> 0).
    * ``"floored"``: (vx delta - v_lat) / max(|vx|, floor), the same for vx > floor; in
      reverse the force still opposes lateral sliding, below the floor a lateral damper.
    * ``"exact"``: -atan2(v_w, max(|u_w|, floor)) with (u_w, v_w) the contact velocity in
      the wheel frame (rotated by the steer angle).
    """
    if slip == "report":
        return steer - v_lat / vx
    if slip == "floored":
        return (vx * steer - v_lat) / max(abs(vx), floor)
    if slip == "exact":
        u_w = vx * math.cos(steer) + v_lat * math.sin(steer)
        v_w = -vx * math.sin(steer) + v_lat * math.cos(steer)
        return -math.atan2(v_w, max(abs(u_w), floor))
    raise ValueError(slip)


def rhs(state, u, veh: Vehicle = REPORT_VEHICLE, tire: str = "linear", slip: str = "report",
        floor: float = 1.0):
    """d/dt (vx, vy, r, psi, X, Y) for held inputs u = (delta_f, Qf, Qr, delta_r)."""
    vx, vy, r, psi = state[0], state[1], state[2], state[3]
    df, qf, qr, dr = u
    fy = TIRES[tire]
    alpha_f = slip_angle(vx, vy + veh.a * r, df, slip, floor)
    alpha_r = slip_angle(vx, vy - veh.b * r, dr, slip, floor)
    fyf = fy(alpha_f, veh.cf, veh.fzf, veh.mu, veh.shape)
    fyr = fy(alpha_r, veh.cr, veh.fzr, veh.mu, veh.shape)
    fxf = qf / veh.rf
    fxr = qr / veh.rr
    if tire == "nonlinear":  # the grip-limited tire cannot transmit more than mu Fz
        fxf = min(max(fxf, -veh.mu * veh.fzf), veh.mu * veh.fzf)
        fxr = min(max(fxr, -veh.mu * veh.fzr), veh.mu * veh.fzr)
    sf, cf_ = math.sin(df), math.cos(df)
    sr, cr_ = math.sin(dr), math.cos(dr)
    fx_body = fxf * cf_ - fyf * sf + fxr * cr_ - fyr * sr
    fy_front = fxf * sf + fyf * cf_
    fy_rear = fxr * sr + fyr * cr_
    dvx = fx_body / veh.m + r * vy
    dvy = (fy_front + fy_rear) / veh.m - r * vx
    dr_dt = (veh.a * fy_front - veh.b * fy_rear) / veh.izz
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return [dvx, dvy, dr_dt, r, vx * cpsi - vy * spsi, vx * spsi + vy * cpsi]


def simulate_reference(initial_state, inputs, dt, veh: Vehicle = REPORT_VEHICLE, tire="linear",
                       slip="report", floor=1.0, rtol=1e-12, atol=1e-12):
    """DOP853 solution at t = 0, dt, ..., n dt through rows of held ``inputs`` (n, 4)."""
    y = np.asarray(initial_state, dtype=float)
    out = [y.copy()]
    for u in np.asarray(inputs, dtype=float):
        uu = tuple(float(v) for v in u)
        sol = solve_ivp(lambda t, s: rhs(s, uu, veh, tire, slip, floor), (0.0, dt), y,
                        method="DOP853", rtol=rtol, atol=atol)
        if not sol.success:  # pragma: no cover - the reference itself failed
            raise RuntimeError(sol.message)
        y = sol.y[:, -1]
        out.append(y.copy())
    return np.array(out)


def steady_state(vx, steer, veh: Vehicle = REPORT_VEHICLE, tire="linear"):
    """(vy, r, Qf): the steady turn at speed ``vx`` and front steer ``steer`` with the
    front torque that holds the speed (dVx/dt = dVy/dt = dr/dt = 0), solved numerically."""
    guess = [0.0, steer * yaw_rate_gain(vx, veh), 0.0]  # closed-form yaw rate

    def residual(z):
        vy, r, qf = z
        d = rhs([vx, vy, r, 0.0], (steer, qf, 0.0, 0.0), veh, tire)
        return [d[0] * veh.m, d[1] * veh.m, d[2] * veh.izz]

    z, _, _, msg = fsolve(residual, guess, full_output=True, xtol=1e-13)
    scale = veh.m * G * max(abs(steer), 1e-12)  # residual forces relative to m g delta
    if np.abs(residual(z)).max() > 1e-9 * scale:  # pragma: no cover
        raise RuntimeError(f"reference steady state did not converge: {msg}")
    return tuple(float(v) for v in z)


# --- closed forms -----------------------------------------------------------------
def lateral_acceleration_gain(v, veh: Vehicle = REPORT_VEHICLE):
    """ay / (g delta) = V^2 / (g L + K_us V^2) (Gillespie)."""
    return v * v / (G * veh.L + veh.k_us * v * v)


def yaw_rate_gain(v, veh: Vehicle = REPORT_VEHICLE):
    """r / delta = V / (L + K_us V^2 / g) [1/s]."""
    return v / (veh.L + veh.k_us * v * v / G)


def lateral_matrix(v, veh: Vehicle = REPORT_VEHICLE, floor=None):
    """Textbook linear lateral (Vy, r) system matrix at forward speed V, zero steer.

    With ``floor`` given, the tire terms divide by max(|V|, floor) instead of V (the
    ``"floored"`` slip angle: valid in reverse and below the floor); the Coriolis term
    -V r keeps the signed speed.
    """
    cf, cr, a, b, m, izz = veh.cf, veh.cr, veh.a, veh.b, veh.m, veh.izz
    w = v if floor is None else max(abs(v), floor)
    return np.array([
        [-(cf + cr) / (m * w), -(a * cf - b * cr) / (m * w) - v],
        [-(a * cf - b * cr) / (izz * w), -(a * a * cf + b * b * cr) / (izz * w)],
    ])
