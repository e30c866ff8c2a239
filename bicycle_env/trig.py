"""Sine, cosine and angle wrapping that compile to SIMD code.

The batched kernels (``bicycle_env.block``) step many vehicles in loops that LLVM
vectorises, four vehicles per AVX2 instruction. A loop that calls ``math.sin``
cannot be vectorised (numba's LLVM has no vector math library unless Intel SVML is
installed), and the vehicle's yaw enters every RK4 stage through its sine and
cosine. :func:`sincos` is therefore written out in plain arithmetic: a
three-part Cody-Waite reduction by pi/2 and the minimax polynomials of fdlibm's
``__kernel_sin``/``__kernel_cos`` on [-pi/4, pi/4], with the quadrant chosen by
arithmetic instead of branches.

Accuracy: an absolute error within 1 ulp of 1 against ``math.sin``/``math.cos``
(< 2.3e-16, ``tests/test_kernels.py``) while |x| < 2^20 pi/2 (1.6e6 rad), the range
in which the reduction by the three parts of pi/2 is exact. Near a zero of sin or
cos far from the origin the *relative* error is larger (fdlibm's last, fourth part
of pi/2 is left out): harmless for a yaw angle, whose sine and cosine enter sums of
order one; a yaw angle stays far inside it (a vehicle
spinning at 10 rad/s for an hour reaches 3.6e4 rad). NaN and inf give NaN.
"""

from __future__ import annotations

import math

import numpy as np

from numba import njit

# pi/2 split into three parts of 33 significant bits each: k * part is exact for
# |k| < 2^20, so x - k pi/2 loses nothing to rounding (fdlibm's pio2_1/2/3).
_PIO2_HI = 1.57079632673412561417e+00
_PIO2_MID = 6.07710050630396597660e-11
_PIO2_LO = 2.02226624871116645580e-21
_TWO_OVER_PI = 6.36619772367581382433e-01

# Minimax coefficients on [-pi/4, pi/4] (fdlibm k_sin.c and k_cos.c):
# sin y = y + y^3 (S1 + y^2 S2 + ...), cos y = 1 - y^2/2 + y^4 (C1 + y^2 C2 + ...).
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI


@njit(cache=True)
def sincos(x):
    """(sin x, cos x) of an angle x [rad], vectorisable (see the module docstring)."""
    quadrant = np.floor(x * _TWO_OVER_PI + 0.5)
    y = ((x - quadrant * _PIO2_HI) - quadrant * _PIO2_MID) - quadrant * _PIO2_LO
    z = y * y
    sin_y = y + y * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cos_y = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    # Quadrant q of x: sin x = (+sin y, +cos y, -sin y, -cos y)[q mod 4], and cos x the
    # same sequence shifted by one. The bits of q are taken in floating point (an int
    # conversion of a NaN quadrant would be undefined), so that NaN and inf give NaN.
    half = np.floor(0.5 * quadrant)
    odd = quadrant - 2.0 * half == 1.0
    sin_negative = half - 2.0 * np.floor(0.5 * half)          # bit 1 of q
    half_next = np.floor(0.5 * (quadrant + 1.0))
    cos_negative = half_next - 2.0 * np.floor(0.5 * half_next)  # bit 1 of q + 1
    sin_x = (1.0 - 2.0 * sin_negative) * (cos_y if odd else sin_y)
    cos_x = (1.0 - 2.0 * cos_negative) * (sin_y if odd else cos_y)
    return sin_x, cos_x


@njit(cache=True)
def wrap_angle(angle):
    """Angle [rad] wrapped to [-pi, pi), vectorisable (np.floor, not the modulo's
    library call)."""
    wrapped = angle - _TWO_PI * np.floor((angle + math.pi) * _INV_TWO_PI)
    # The product can round across an integer next to an odd multiple of pi; the
    # selects put such a result back inside [-pi, pi).
    wrapped = wrapped + _TWO_PI if wrapped < -math.pi else wrapped
    return wrapped - _TWO_PI if wrapped >= math.pi else wrapped
