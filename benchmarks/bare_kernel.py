"""A bare batched RK4 kernel of the seed vehicle: the CPU ceiling for a batched env.

Linear tires, small-angle slip with the same 1 m/s floor, the six vehicle states,
no road, observation, reward or reset: only what any batched model of this
vehicle must compute. It is written out flat here, on purpose independent of the
package's kernels, so that the benchmark measures how far the full env step is
from the bare arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bicycle_env.params import VehicleParams


@njit(cache=True, inline="always")
def _rates(vx, vy, r, psi, sin_d, cos_d, delta, fx_f, m, izz, a, b, cf, cr, floor):
    inv_v = 1.0 / max(abs(vx), floor)
    fy_f = cf * (vx * delta - (vy + a * r)) * inv_v
    fy_r = -cr * (vy - b * r) * inv_v
    front_lat = fx_f * sin_d + fy_f * cos_d
    dvx = (fx_f * cos_d - fy_f * sin_d) / m + r * vy
    dvy = (front_lat + fy_r) / m - r * vx
    dr = (a * front_lat - b * fy_r) / izz
    c = math.cos(psi)
    s = math.sin(psi)
    return dvx, dvy, dr, r, vx * c - vy * s, vx * s + vy * c


@njit(cache=True, parallel=True)
def bare_rk4_batch(states, steer, torque, p, dt, substeps):
    """Advance ``states`` (n, 6) in place by ``dt`` under per-vehicle steer [rad] and
    front torque [N m]; ``p`` is VehicleParams.to_array()."""
    m, izz, a, b, cf, cr, rf = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    floor = p[12]
    h = dt / substeps
    for i in prange(states.shape[0]):
        delta = steer[i]
        sin_d = math.sin(delta)
        cos_d = math.cos(delta)
        fx_f = torque[i] / rf
        vx, vy, r, psi, x, y = states[i, 0], states[i, 1], states[i, 2], states[i, 3], states[i, 4], states[i, 5]
        for _ in range(substeps):
            k1 = _rates(vx, vy, r, psi, sin_d, cos_d, delta, fx_f, m, izz, a, b, cf, cr, floor)
            k2 = _rates(vx + 0.5 * h * k1[0], vy + 0.5 * h * k1[1], r + 0.5 * h * k1[2], psi + 0.5 * h * k1[3],
                        sin_d, cos_d, delta, fx_f, m, izz, a, b, cf, cr, floor)
            k3 = _rates(vx + 0.5 * h * k2[0], vy + 0.5 * h * k2[1], r + 0.5 * h * k2[2], psi + 0.5 * h * k2[3],
                        sin_d, cos_d, delta, fx_f, m, izz, a, b, cf, cr, floor)
            k4 = _rates(vx + h * k3[0], vy + h * k3[1], r + h * k3[2], psi + h * k3[3],
                        sin_d, cos_d, delta, fx_f, m, izz, a, b, cf, cr, floor)
            vx += h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            vy += h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            r += h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            psi += h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            x += h / 6.0 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            y += h / 6.0 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
        states[i, 0], states[i, 1], states[i, 2], states[i, 3], states[i, 4], states[i, 5] = vx, vy, r, psi, x, y


def make_states(n: int, speed: float = 20.0) -> np.ndarray:
    states = np.zeros((n, 6))
    states[:, 0] = speed
    return states


def default_params() -> np.ndarray:
    return VehicleParams().to_array()
