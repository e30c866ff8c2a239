"""Bare batched RK4 kernels of the report's vehicle: the CPU ceiling for a batched env.

Linear tires, small-angle slip with the same 1 m/s floor, the six vehicle states,
no road, observation, reward or reset: only what any batched model of this
vehicle must compute. They are written out flat here, on purpose independent of the
package's kernels, so that the benchmark measures how far the full env step is
from the bare arithmetic. Two forms:

* ``bare_rk4_batch``: one vehicle per loop iteration, all six states in registers
  (the straightforward kernel; ``math.sin`` keeps it scalar);
* ``bare_rk4_batch_simd``: blocks of 64 vehicles in a structure-of-arrays buffer,
  one RK4 substep per pass over the block, with the vectorisable ``trig.sincos``
  (the only piece taken from the package), so that LLVM steps four vehicles per
  AVX2 instruction: the layout of the env's block kernels, without the env.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bicycle_env.vehicle.params import VehicleParams
from bicycle_env.common.trig import sincos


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


BLOCK = 64
_VX, _VY, _R, _PSI, _X, _Y = (k * BLOCK for k in range(6))


@njit(cache=True, error_model="numpy")
def _simd_substep(buf, m, delta, sin_d, cos_d, fx_f, m_, izz, a, b, cf, cr, floor, h):
    for j in range(m):
        vx, vy, r, psi, x, y = buf[_VX + j], buf[_VY + j], buf[_R + j], buf[_PSI + j], buf[_X + j], buf[_Y + j]
        d, sd, cd, fx = delta[j], sin_d[j], cos_d[j], fx_f[j]
        k1 = _rates_simd(vx, vy, r, psi, sd, cd, d, fx, m_, izz, a, b, cf, cr, floor)
        k2 = _rates_simd(vx + 0.5 * h * k1[0], vy + 0.5 * h * k1[1], r + 0.5 * h * k1[2], psi + 0.5 * h * k1[3],
                         sd, cd, d, fx, m_, izz, a, b, cf, cr, floor)
        k3 = _rates_simd(vx + 0.5 * h * k2[0], vy + 0.5 * h * k2[1], r + 0.5 * h * k2[2], psi + 0.5 * h * k2[3],
                         sd, cd, d, fx, m_, izz, a, b, cf, cr, floor)
        k4 = _rates_simd(vx + h * k3[0], vy + h * k3[1], r + h * k3[2], psi + h * k3[3],
                         sd, cd, d, fx, m_, izz, a, b, cf, cr, floor)
        buf[_VX + j] = vx + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        buf[_VY + j] = vy + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        buf[_R + j] = r + h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        buf[_PSI + j] = psi + h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
        buf[_X + j] = x + h / 6.0 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
        buf[_Y + j] = y + h / 6.0 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])


@njit(cache=True, inline="always")
def _rates_simd(vx, vy, r, psi, sin_d, cos_d, delta, fx_f, m, izz, a, b, cf, cr, floor):
    inv_v = 1.0 / max(abs(vx), floor)
    fy_f = cf * (vx * delta - (vy + a * r)) * inv_v
    fy_r = -cr * (vy - b * r) * inv_v
    front_lat = fx_f * sin_d + fy_f * cos_d
    s, c = sincos(psi)
    return ((fx_f * cos_d - fy_f * sin_d) / m + r * vy, (front_lat + fy_r) / m - r * vx,
            (a * front_lat - b * fy_r) / izz, r, vx * c - vy * s, vx * s + vy * c)


@njit(cache=True, error_model="numpy", parallel=True)
def bare_rk4_batch_simd(states, steer, torque, p, dt, substeps):
    """``bare_rk4_batch`` in blocks of BLOCK vehicles (see the module docstring)."""
    m_, izz, a, b, cf, cr, rf = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    floor = p[12]
    h = dt / substeps
    n = states.shape[0]
    for blk in prange((n + BLOCK - 1) // BLOCK):
        lo = blk * BLOCK
        m = min(BLOCK, n - lo)
        buf = np.empty(6 * BLOCK)
        delta = np.empty(BLOCK)
        sin_d = np.empty(BLOCK)
        cos_d = np.empty(BLOCK)
        fx_f = np.empty(BLOCK)
        for j in range(m):
            for k in range(6):
                buf[k * BLOCK + j] = states[lo + j, k]
            delta[j] = steer[lo + j]
            sin_d[j], cos_d[j] = sincos(steer[lo + j])
            fx_f[j] = torque[lo + j] / rf
        for _ in range(substeps):
            _simd_substep(buf, m, delta, sin_d, cos_d, fx_f, m_, izz, a, b, cf, cr, floor, h)
        for j in range(m):
            for k in range(6):
                states[lo + j, k] = buf[k * BLOCK + j]


def make_states(n: int, speed: float = 20.0) -> np.ndarray:
    states = np.zeros((n, 6))
    states[:, 0] = speed
    return states


def default_params() -> np.ndarray:
    return VehicleParams().to_array()
