"""Sine, cosine, arctangent and angle wrapping that compile to SIMD code.

The batched kernels (``bicycle_env.core.block``) step many vehicles in loops that LLVM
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

:func:`atan` is the arctangent the nonlinear tire (``tires``) uses, in the same style: the
argument is reduced by the addition formula atan x = atan c + atan((x - c)/(1 + c x))
about one of c = 0, 1/2, 1, 3/2 or infinity (where atan x = pi/2 - atan(1/x)), chosen
by comparisons that compile to selects, so that a single division serves every
interval; fdlibm's ``s_atan.c`` minimax polynomial then covers the reduced range
|t| <= 7/16. Accuracy: within 1 ulp of ``math.atan`` over the whole line
(``tests/test_kernels.py``); atan(+-inf) = +-pi/2, atan(+-0) = +-0, NaN gives NaN.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import kernel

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

# atan: the reduction's centres c and atan(c) split into a double and its remainder
# (fdlibm's atanhi/atanlo), and the thresholds between the intervals (fdlibm's).
_ATAN_HALF_HI = 4.63647609000806093515e-01
_ATAN_HALF_LO = 2.26987774529616870924e-17
_ATAN_ONE_HI = 7.85398163397448278999e-01
_ATAN_ONE_LO = 3.06161699786838301793e-17
_ATAN_THREE_HALVES_HI = 9.82793723247329054082e-01
_ATAN_THREE_HALVES_LO = 1.39033110312309984516e-17
_ATAN_INF_HI = 1.57079632679489655800e+00
_ATAN_INF_LO = 6.12323399573676603587e-17
_ATAN_SPLIT_HALF = 7.0 / 16.0
_ATAN_SPLIT_ONE = 11.0 / 16.0
_ATAN_SPLIT_THREE_HALVES = 19.0 / 16.0
_ATAN_SPLIT_INF = 39.0 / 16.0
# atan t = t - t (z T0 + z^2 T1 + ...), z = t^2, on |t| <= 7/16 (fdlibm's aT[]); the
# even and odd terms are summed in two Horner chains in w = z^2, as fdlibm does.
_T0 = 3.33333333333329318027e-01
_T1 = -1.99999999998764832476e-01
_T2 = 1.42857142725034663711e-01
_T3 = -1.11111104054623557880e-01
_T4 = 9.09088713343650656196e-02
_T5 = -7.69187620504482999495e-02
_T6 = 6.66107313738753120669e-02
_T7 = -5.83357013379057348645e-02
_T8 = 4.97687799461593236017e-02
_T9 = -3.65315727442169155270e-02
_T10 = 1.62858201153657823623e-02

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI


@kernel()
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


@kernel()
def wrap_angle(angle):
    """Angle [rad] wrapped to [-pi, pi), vectorisable (np.floor, not the modulo's
    library call)."""
    wrapped = angle - _TWO_PI * np.floor((angle + math.pi) * _INV_TWO_PI)
    # The product can round across an integer next to an odd multiple of pi; the
    # selects put such a result back inside [-pi, pi).
    wrapped = wrapped + _TWO_PI if wrapped < -math.pi else wrapped
    return wrapped - _TWO_PI if wrapped >= math.pi else wrapped


@kernel(error_model="numpy")
def atan(x):
    """Arctangent of x [rad], vectorisable (see the module docstring)."""
    u = abs(x)
    # t = (u - c) / (1 + c u) for the interval's centre c, as one division: the
    # numerators and denominators are selected, not the quotients. Centre 1/2 is
    # written (2u - 1) / (2 + u) and centre inf -1 / u, exact rescalings of that form.
    # A NaN fails every comparison and lands in the last interval: -1 / NaN is NaN.
    small = u < _ATAN_SPLIT_HALF
    half = u < _ATAN_SPLIT_ONE
    one = u < _ATAN_SPLIT_THREE_HALVES
    three_halves = u < _ATAN_SPLIT_INF
    numerator = (u if small else 2.0 * u - 1.0 if half else u - 1.0 if one
                 else u - 1.5 if three_halves else -1.0)
    denominator = (1.0 if small else 2.0 + u if half else u + 1.0 if one
                   else 1.0 + 1.5 * u if three_halves else u)
    t = numerator / denominator
    centre_hi = (0.0 if small else _ATAN_HALF_HI if half else _ATAN_ONE_HI if one
                 else _ATAN_THREE_HALVES_HI if three_halves else _ATAN_INF_HI)
    centre_lo = (0.0 if small else _ATAN_HALF_LO if half else _ATAN_ONE_LO if one
                 else _ATAN_THREE_HALVES_LO if three_halves else _ATAN_INF_LO)
    z = t * t
    w = z * z
    even = z * (_T0 + w * (_T2 + w * (_T4 + w * (_T6 + w * (_T8 + w * _T10)))))
    odd = w * (_T1 + w * (_T3 + w * (_T5 + w * (_T7 + w * _T9))))
    # atan u = atan c + atan t; the small correction t (even + odd) and atan(c)'s
    # remainder are added before the large terms, so that no bit of them is lost.
    result = centre_hi - ((t * (even + odd) - centre_lo) - t)
    return math.copysign(result, x)
