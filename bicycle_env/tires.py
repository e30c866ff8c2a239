"""Lateral tire models: axle force Fy [N] from slip angle alpha [rad].

Each model is one small compiled function of scalars, so the dynamics kernel, the
vector env, the scenarios and the metrics all evaluate the same expression. They
also work on plain Python floats (numba compiles them on first call) and, through
:func:`lateral_force`, on numpy arrays, which is what the tire-curve figures use.

Models (the report's section 1.1):

* ``TIRE_LINEAR``: Fy = C_alpha * alpha (report eq. 3 and 4).
* ``TIRE_REPORT_NONLINEAR``: Fy = A sin(B atan(C_alpha alpha / (A B))), A = mu Fz
  (report eq. 3a and 3b). Its slope at alpha = 0 is C_alpha; with B = 2 it is exactly
  C alpha / (1 + (C alpha / (2 mu Fz))^2), peaking at mu Fz when
  alpha = 2 mu Fz / C_alpha and falling towards 0 beyond (no plateau).

The nonlinear tire takes its arctangent and sine from :mod:`bicycle_env.trig`
(each within an ulp or so of libm's: see its docstring), not from ``math``: the block
kernels evaluate it 8 times per vehicle and RK4 substep (two axles, four stages: 32
times a control period at the default 4 substeps), and libm's calls would leave those loops
four scalar calls per SIMD lane group. The tire functions are inlined (numba's
``inline="always"``) into their callers for the same reason: a call the vectoriser
cannot see through keeps the whole loop scalar.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, vectorize

from .trig import atan, sincos

TIRE_LINEAR = 0
TIRE_REPORT_NONLINEAR = 1

#: Names accepted wherever a tire model is chosen by the user.
TIRE_MODELS = {"linear": TIRE_LINEAR, "nonlinear": TIRE_REPORT_NONLINEAR}


@njit(cache=True)
def linear_tire_force(slip_angle, cornering_stiffness):
    """Fy = C alpha [N]."""
    return cornering_stiffness * slip_angle


@njit(cache=True, inline="always", error_model="numpy")
def report_nonlinear_tire_force(slip_angle, cornering_stiffness, peak_force, shape_factor):
    """Fy = A sin(B atan(C alpha / (A B))) [N], with A = mu Fz the peak force."""
    return peak_force * sincos(
        shape_factor * atan(cornering_stiffness * slip_angle / (peak_force * shape_factor))
    )[0]


@njit(cache=True, inline="always")
def tire_force(model, slip_angle, cornering_stiffness, peak_force, shape_factor):
    """Dispatch on the ``TIRE_*`` model code."""
    if model == TIRE_LINEAR:
        return linear_tire_force(slip_angle, cornering_stiffness)
    return report_nonlinear_tire_force(slip_angle, cornering_stiffness, peak_force, shape_factor)


def tire_model_code(tire: str | int) -> int:
    """The ``TIRE_*`` code of a tire given by name ("linear", "nonlinear") or code."""
    if isinstance(tire, str):
        try:
            return TIRE_MODELS[tire]
        except KeyError:
            raise ValueError(
                f"unknown tire model {tire!r}; expected one of {sorted(TIRE_MODELS)}"
            ) from None
    if tire in (TIRE_LINEAR, TIRE_REPORT_NONLINEAR):
        return int(tire)
    raise ValueError(f"unknown tire model code {tire!r}")


@vectorize(["float64(int64, float64, float64, float64, float64)"], cache=True)
def _tire_force_ufunc(model, slip_angle, cornering_stiffness, peak_force, shape_factor):
    return tire_force(model, slip_angle, cornering_stiffness, peak_force, shape_factor)


def lateral_force(tire, slip_angle, cornering_stiffness, normal_load=1.0, mu=1.0, shape_factor=2.0):
    """Axle lateral force [N] for scalar or array slip angles [rad].

    ``normal_load`` [N] and ``mu`` only matter for the nonlinear tire (A = mu Fz),
    and must then be positive.
    """
    code = tire_model_code(tire)
    if code == TIRE_REPORT_NONLINEAR:
        for name, value in (("normal_load", normal_load), ("mu", mu), ("shape_factor", shape_factor)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return _tire_force_ufunc(
        code,
        np.asarray(slip_angle, dtype=np.float64),
        float(cornering_stiffness),
        float(mu) * float(normal_load),
        float(shape_factor),
    )
