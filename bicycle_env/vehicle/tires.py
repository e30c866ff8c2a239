"""Lateral tire models: axle force Fy [N] from slip angle alpha [rad].

Each model is one small function of the slip angle and the axle's :data:`AxleTire`
(a named tuple of floats) for compiled code (the nonlinear ones numba overloads), so
the dynamics kernel, the vector env, the scenarios and the metrics all evaluate the
same expression. From
Python, :func:`lateral_force` evaluates them on floats or numpy arrays, which is what
the tire-curve figures use.

Models (the report's section 1.1):

* ``TIRE_LINEAR``: Fy = C_alpha * alpha (report eq. 3 and 4).
* ``TIRE_REPORT_NONLINEAR``: Fy = A sin(B atan(C_alpha alpha / (A B))), A = mu Fz
  (report eq. 3a and 3b). Its slope at alpha = 0 is C_alpha; with B = 2 it is exactly
  C alpha / (1 + (C alpha / (2 mu Fz))^2), peaking at mu Fz when
  alpha = 2 mu Fz / C_alpha and falling towards 0 beyond (no plateau).
* ``TIRE_MAGIC_FORMULA``: Fy = D sin(C atan(B alpha - E (B alpha - atan(B alpha)))),
  D = mu Fz (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., 2012, ch. 4, the Magic
  Formula without its shifts), with B, C, E per axle (``VehicleParams.mf_*``). With
  E = 0, C = the report's B and B = C_alpha / (mu Fz C) it is the report's tire.
* ``TIRE_LINEAR_LOAD``: Fy = B C D alpha, the Magic Formula's slope at zero slip: a
  linear tire whose stiffness is proportional to the axle load (and mu), C_alpha at
  the static load with the default B and C. CommonRoad's single-track model's tire
  (its C_S mu Fz, B C = C_S).
* each grip-limited model ``name`` also as ``name_combined``: combined slip by the
  friction circle, Fy = Fy_pure sqrt(1 - (Fx / (mu Fz))^2) with the axle's drive
  force Fx (:func:`friction_circle`).

B = 2 (the report's vehicle, and every vehicle scaled from it) is evaluated in that
closed form, since sin(2 atan u) = 2 u / (1 + u^2): one division instead of two
divisions, an arctangent and a sine, and closer to the exact value. Every caller
gets the same bits for the same vehicle, because the choice is made inside
:func:`report_nonlinear_tire_force` on the vehicle's B. The block kernels
additionally have a copy of their loops for blocks whose vehicles all have B = 2
(``TIRE_REPORT_NONLINEAR_SHAPE_TWO``, an internal code): in a vectorised loop the
choice on B is a select that computes both forms, and that copy computes one.

The nonlinear tire takes its arctangent and sine from :mod:`bicycle_env.common.trig`
(each within an ulp or so of libm's: see its docstring), not from ``math``: the block
kernels evaluate it 8 times per vehicle and RK4 substep (two axles, four stages: 32
times a control period at the default 4 substeps), and libm's calls would leave those loops
four scalar calls per SIMD lane group. The tire functions are inlined into their
callers for the same reason (a call the vectoriser cannot see through keeps the whole
loop scalar), as numba overloads that are inlined once their caller is typed: see the
comment above ``_report_nonlinear_tire_force``.
"""

from __future__ import annotations

import functools
import math
from collections import namedtuple
from typing import Any, NamedTuple

import numpy as np
from numba import njit, types, vectorize
from numba.extending import overload

from ..common.kernels import kernel
from ..common.trig import atan, sincos

TIRE_LINEAR = 0
TIRE_REPORT_NONLINEAR = 1
#: The kernels' code for the nonlinear tire on vehicles that all have B = 2 (module
#: docstring). Not a user's choice: it is never in a task array.
TIRE_REPORT_NONLINEAR_SHAPE_TWO = 2
TIRE_MAGIC_FORMULA = 3
TIRE_LINEAR_LOAD = 4
#: The shape factor B at which the nonlinear tire has its closed form.
CLOSED_FORM_SHAPE_FACTOR = 2.0

#: What a tire model reads of its axle: the cornering stiffness C_alpha [N/rad], the
#: peak force mu Fz [N], the report's shape factor B [-], the Magic Formula's B
#: [1/rad], C and E [-], and the axle's drive force Fx [N] (for combined slip).
AXLE_TIRE_NAMES = ("cornering_stiffness", "peak_force", "shape_factor", "mf_b", "mf_c", "mf_e", "drive_force")
AxleTire = namedtuple("AxleTire", AXLE_TIRE_NAMES)


@kernel()
def linear_tire_force(slip_angle, cornering_stiffness):
    """Fy = C alpha [N]."""
    return cornering_stiffness * slip_angle


@kernel(error_model="numpy")
def report_nonlinear_tire_force_shape_two(slip_angle, cornering_stiffness, peak_force):
    """The report's tire at B = 2 [N]: A sin(2 atan u) = 2 A u / (1 + u^2) with
    u = C alpha / (2 A), that is C alpha (2 A)^2 / ((2 A)^2 + (C alpha)^2), written
    with one division. An infinite slip angle gives NaN (the trigonometric form gave
    about 0), and |C alpha| beyond about 1e154 gives 0: only a state that has already
    diverged gets there."""
    lateral = cornering_stiffness * slip_angle
    two_peak = 2.0 * peak_force
    two_peak_squared = two_peak * two_peak
    return lateral * two_peak_squared / (two_peak_squared + lateral * lateral)


def report_nonlinear_tire_force(slip_angle, axle):
    """Fy = A sin(B atan(C alpha / (A B))) [N], with A = mu Fz the peak force; at
    B = 2 in its closed form (module docstring). Compiled code only."""
    raise TypeError("report_nonlinear_tire_force is for compiled code; call lateral_force")


def magic_formula_force(slip_angle, axle):
    """Fy = D sin(C atan(B alpha - E (B alpha - atan(B alpha)))) [N], D = mu Fz the
    axle's peak force, B, C, E its Magic Formula factors. Compiled code only."""
    raise TypeError("magic_formula_force is for compiled code; call lateral_force")


# The nonlinear tires and the dispatch below are numba overloads inlined while their
# caller is typed (inline="always" on an overload), not njit functions inlined before
# it: a plain call would keep the block loops scalar (LLVM does not inline a function
# this large), and numba's untyped inlining copies every branch of the dispatch into
# every caller before it knows the model (its compile time: see docs/performance.md).

@overload(report_nonlinear_tire_force, inline="always", jit_options={"error_model": "numpy"})
def _report_nonlinear_tire_force(slip_angle, axle):
    def force(slip_angle, axle):
        shape_factor = axle.shape_factor
        peak_force = axle.peak_force
        if shape_factor == CLOSED_FORM_SHAPE_FACTOR:
            return report_nonlinear_tire_force_shape_two(slip_angle, axle.cornering_stiffness, peak_force)
        return peak_force * sincos(
            shape_factor * atan(axle.cornering_stiffness * slip_angle / (peak_force * shape_factor))
        )[0]
    return force


@overload(magic_formula_force, inline="always", jit_options={"error_model": "numpy"})
def _magic_formula_force(slip_angle, axle):
    def force(slip_angle, axle):
        stiff_slip = axle.mf_b * slip_angle
        curved = stiff_slip - axle.mf_e * (stiff_slip - atan(stiff_slip))
        return axle.peak_force * sincos(axle.mf_c * atan(curved))[0]
    return force


@kernel(inline="always")
def _linear_force(slip_angle, axle):
    return linear_tire_force(slip_angle, axle.cornering_stiffness)


@kernel(inline="always", error_model="numpy")
def _shape_two_force(slip_angle, axle):
    return report_nonlinear_tire_force_shape_two(slip_angle, axle.cornering_stiffness, axle.peak_force)


@kernel(inline="always")
def _linear_load_force(slip_angle, axle):
    return axle.mf_b * axle.mf_c * axle.peak_force * slip_angle


def friction_circle(pure_force):
    """The combined-slip form of the compiled tire ``pure_force``: its side force times
    sqrt(1 - (Fx / (mu Fz))^2), Fx the axle's drive force (already within +-mu Fz:
    ``dynamics.drive_force``), so that the resultant sqrt(Fx^2 + Fy^2) never exceeds
    mu Fz. A circle, not an ellipse, because the model has one mu for both directions;
    the drive force keeps its priority (the torque sets it), the side force takes what
    grip is left. With Fx = 0 the factor is 1.0 and the force the pure one, bit for bit."""
    @njit(inline="always", error_model="numpy")
    def combined(slip_angle, axle):
        used = axle.drive_force / axle.peak_force
        return pure_force(slip_angle, axle) * math.sqrt(max(1.0 - used * used, 0.0))
    return combined


class TireModel(NamedTuple):
    """One row of :data:`TIRE_TABLE`: a lateral tire model as everything that chooses,
    checks, dispatches or documents tires reads it.

    ``name`` is what users pass (``tire="..."``; empty for a model the kernels pick
    themselves); ``code`` its ``TIRE_*`` code, its index in the table; ``force`` the
    compiled (slip angle [rad], AxleTire) -> Fy [N];
    ``grip_limited`` whether its force is bounded by mu Fz (so that mu, a friction
    profile and the drive-force limit matter); ``closed_form`` the code of the loops a
    block takes when all its vehicles have B = CLOSED_FORM_SHAPE_FACTOR (None: none);
    ``description`` a one-line summary of the model; ``reads_peak_force`` whether a
    model that is not grip-limited still reads the peak force mu Fz (so that its load
    and mu must be positive), as a grip-limited one always does."""

    name: str
    code: int
    force: Any
    grip_limited: bool
    closed_form: int | None
    description: str
    reads_peak_force: bool = False


#: The pure-slip models. The table below adds a combined-slip row for each grip-limited one.
_PURE_SLIP_TIRES = (
    TireModel("linear", TIRE_LINEAR, _linear_force, False, None, "Fy = C_alpha alpha (report eq. 3 and 4)"),
    TireModel("nonlinear", TIRE_REPORT_NONLINEAR, report_nonlinear_tire_force, True, TIRE_REPORT_NONLINEAR_SHAPE_TWO,
              "Fy = mu Fz sin(B atan(C_alpha alpha / (mu Fz B))) (report eq. 3a and 3b)"),
    TireModel("", TIRE_REPORT_NONLINEAR_SHAPE_TWO, _shape_two_force, True, None,
              "the nonlinear tire at B = 2 in closed form, for blocks whose vehicles all have B = 2"),
    TireModel("magic_formula", TIRE_MAGIC_FORMULA, magic_formula_force, True, None,
              "Fy = D sin(C atan(B alpha - E (B alpha - atan(B alpha)))), D = mu Fz (Pacejka)"),
    TireModel("linear_load", TIRE_LINEAR_LOAD, _linear_load_force, False, None,
              "Fy = B C D alpha, D = mu Fz: linear, its stiffness proportional to the axle load",
              reads_peak_force=True),
)


def _with_combined_slip(rows):
    # Each grip-limited row again, as its friction_circle form, under the next codes,
    # its closed form mapped to the closed form's combined row.
    limited = [row for row in rows if row.grip_limited]
    combined_code = {row.code: len(rows) + k for k, row in enumerate(limited)}
    return rows + tuple(
        TireModel(f"{row.name}_combined" if row.name else "", combined_code[row.code],
                  friction_circle(row.force), True,
                  None if row.closed_form is None else combined_code[row.closed_form],
                  f"{row.description}, combined slip by the friction circle")
        for row in limited)


#: Every lateral tire model, indexed by code. The compiled dispatch (``tire_force``),
#: the block kernels' choice of loops, the validation and the names users pass all
#: come from here: a new model is its force function and a row (of _PURE_SLIP_TIRES).
TIRE_TABLE = _with_combined_slip(_PURE_SLIP_TIRES)
if any(row.code != k for k, row in enumerate(TIRE_TABLE)):
    raise ImportError("TIRE_TABLE's rows must be in code order")

#: Names accepted wherever a tire model is chosen by the user.
TIRE_MODELS = {row.name: row.code for row in TIRE_TABLE if row.name}
#: TireModel.grip_limited by code, for compiled code (``dynamics.drive_force``).
GRIP_LIMITED = np.array([row.grip_limited for row in TIRE_TABLE])


def tire_force(model, slip_angle, axle):
    """Fy [N] of the ``TIRE_*`` model code ``model`` at the slip angle [rad] of the
    axle ``axle`` (an AxleTire; ``TIRE_REPORT_NONLINEAR_SHAPE_TWO`` only for vehicles
    with B = 2). Compiled code only (see ``_tire_force_for``); Python callers use
    :func:`lateral_force`."""
    raise TypeError("tire_force is for compiled code; call lateral_force")


@overload(tire_force, inline="always", prefer_literal=True, jit_options={"error_model": "numpy"})
def _tire_force_for(model, slip_angle, axle):
    # A model code that is a compile-time constant (the block kernels') selects its one
    # implementation, so that the models not taken are never compiled into the caller.
    if isinstance(model, types.IntegerLiteral):
        force = TIRE_TABLE[model.literal_value].force

        def one_model(model, slip_angle, axle):
            return force(slip_angle, axle)
        return one_model
    if not isinstance(model, types.Integer):
        return None

    return _dispatch_from(0)


def _dispatch_from(k: int):
    # The runtime choice among TIRE_TABLE's rows k, k + 1, ...: a test of each row's
    # code in turn (the last row the default), each branch the row's literal model.
    code = TIRE_TABLE[k].code
    if k == len(TIRE_TABLE) - 1:
        def last(model, slip_angle, axle):
            return tire_force(code, slip_angle, axle)
        return last
    rest = njit(_dispatch_from(k + 1))

    def test_code(model, slip_angle, axle):
        if model == code:
            return tire_force(code, slip_angle, axle)
        return rest(model, slip_angle, axle)
    return test_code


def tire_model_code(tire: str | int) -> int:
    """The ``TIRE_*`` code of a tire given by name (a key of ``TIRE_MODELS``) or code."""
    if isinstance(tire, str):
        try:
            return TIRE_MODELS[tire]
        except KeyError:
            raise ValueError(
                f"unknown tire model {tire!r}; expected one of {sorted(TIRE_MODELS)}"
            ) from None
    if tire in TIRE_MODELS.values():
        return int(tire)
    raise ValueError(f"unknown tire model code {tire!r}")


def is_grip_limited(tire: str | int) -> bool:
    """Whether the tire (a name or code) is bounded by mu Fz (TireModel.grip_limited)."""
    return TIRE_TABLE[tire_model_code(tire)].grip_limited


@functools.cache
def _tire_force_ufunc():
    # Made on the first lateral_force call, not at import: a vectorize with a
    # signature compiles (or loads) when it is made.
    @vectorize(["float64(int64, float64, float64, float64, float64, float64, float64, float64, float64)"],
               cache=True)
    def tire_force_ufunc(model, slip_angle, cornering_stiffness, peak_force, shape_factor, mf_b, mf_c, mf_e,
                         drive_force):
        return tire_force(model, slip_angle, AxleTire(cornering_stiffness, peak_force, shape_factor, mf_b,
                                                      mf_c, mf_e, drive_force))
    return tire_force_ufunc


def lateral_force(tire, slip_angle, cornering_stiffness, normal_load=1.0, mu=1.0, shape_factor=2.0, *,
                  mf_b=0.0, mf_c=0.0, mf_e=0.0, drive_force=0.0):
    """Axle lateral force [N] for scalar or array slip angles [rad].

    ``normal_load`` [N] and ``mu`` only matter for the tires that read mu Fz, and must
    then be positive. The Magic Formula's ``mf_b`` [1/rad], ``mf_c`` and ``mf_e`` as
    ``VehicleParams``' (0 for B or C: derived as there, from ``cornering_stiffness``,
    this load and ``shape_factor``); ``drive_force`` [N] is the axle's Fx, which only
    the combined-slip models read (it must then lie within +-mu Fz).
    """
    code = tire_model_code(tire)
    model = TIRE_TABLE[code]
    peak_force = float(mu) * float(normal_load)
    if model.grip_limited or model.reads_peak_force:
        for name, value in (("normal_load", normal_load), ("mu", mu), ("shape_factor", shape_factor)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not abs(drive_force) <= peak_force:
            raise ValueError(f"drive_force must lie within +-mu normal_load = {peak_force!r}, got {drive_force!r}")
    mf_c = float(mf_c) if mf_c > 0.0 else float(shape_factor)
    mf_b = float(mf_b) if mf_b > 0.0 else float(cornering_stiffness) / (peak_force * mf_c)
    return _tire_force_ufunc()(
        code,
        np.asarray(slip_angle, dtype=np.float64),
        float(cornering_stiffness),
        peak_force,
        float(shape_factor),
        mf_b,
        mf_c,
        float(mf_e),
        float(drive_force),
    )
