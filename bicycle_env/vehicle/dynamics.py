"""Planar single-track (bicycle) dynamics and their fixed-step integration.

This module is the one source of truth for the equations of motion: the single
env, the vector env, the scenarios and the metrics all call these kernels.

Frames and signs: body frame, x forward, y left, yaw rate r counter-clockwise
positive; world frame X, Y with yaw psi from the X axis. Forces are per axle.

Equations (the report's, with its sign typo in eq. 6/7 corrected, and the
standard rear-steer terms added; see ``docs/physics.md``)::

    Fxf = Qf / Rfe,  Fxr = Qr / Rre   (limited to +-mu Fz with the nonlinear tire)
    alpha_f = delta_f - (Vy + a r) / Vx,  alpha_r = delta_r - (Vy - b r) / Vx
    m (dVx/dt - r Vy) = Fxf cos df - Fyf sin df + Fxr cos dr - Fyr sin dr - F_drag - F_roll
    m (dVy/dt + r Vx) = Fxf sin df + Fyf cos df + Fxr sin dr + Fyr cos dr
    Izz dr/dt         = a (Fxf sin df + Fyf cos df) - b (Fxr sin dr + Fyr cos dr)
    dpsi/dt = r,  dX/dt = Vx cos psi - Vy sin psi,  dY/dt = Vx sin psi + Vy cos psi

Low speed, standstill and reverse
---------------------------------
The slip angle ``delta - V_lat / Vx`` is singular at Vx = 0, and the lateral
dynamics are stiff at low speed (eigenvalues grow like 1/Vx: -59 and -119 1/s at
1 m/s for the report's vehicle, docs/physics.md), which breaks any fixed-step integrator. We write the
slip angle in its velocity form and bound the denominator::

    alpha = (Vx delta - V_lat) / max(|Vx|, v_floor)        (small-angle, default)
    alpha = atan2(-v_w, max(|u_w|, v_floor))                (exact, wheel frame)

with V_lat = Vy + a r (front) or Vy - b r (rear), (u_w, v_w) the axle velocity in
the wheel frame, and ``v_floor = VehicleParams.slip_speed_floor`` (1 m/s). Above
the floor this is the textbook slip angle (for Vx > 0 exactly the report's form; in
reverse it keeps the force opposing the lateral sliding, which the report's form
does not). Below it each axle is a lateral damper of constant rate C / v_floor:
the stiffness stays bounded at every speed (so RK4 with the default 12.5 ms step
is stable with a margin of about 1.9 on the worst eigenvalue), the model is
continuous, and its steady state is kinematic rolling (the axle's lateral
velocity goes to Vx delta, so r -> Vx (df - dr) / L with small-angle slip and
Vx (tan df - tan dr) / L with exact slip), which is what a real car does when it
crawls. There is no switch between models and nothing to tune but the floor.

Resistances
-----------
Aerodynamic drag and rolling resistance act along the body x axis, against Vx
(``resistance_forces``; both 0 for the report's vehicle, whose equations are then
unchanged bit for bit)::

    F_drag = 0.5 rho C_d A Vx |Vx|
    F_roll = c_rr m g clip(Vx / v_floor, -1, 1)

Drag along body x only, as the single-track models of the literature write it (the
body sideslip is small where drag matters). The rolling resistance falls linearly
to zero below the slip speed floor instead of switching sign at Vx = 0: the force is
continuous (a fixed-step integrator does not chatter about standstill), a car at rest
stays at rest, and its rate c_rr g / v_floor (0.15 1/s at c_rr = 0.015) is far too
slow to matter to the RK4 step.

Load transfer
-------------
With a CG height h > 0 the axle loads follow the body longitudinal acceleration
ax = (sum of the body-x forces) / m = dVx/dt - r Vy (``axle_loads``)::

    Fzf = b m g / L - m h ax / L,   Fzr = a m g / L + m h ax / L    (each in [0, m g])

the quasi-static moment balance about the contact patches of a rigid car without
pitch dynamics (Gillespie, Fundamentals of Vehicle Dynamics, 1992, ch. 2). The loads
enter the grip limit mu Fz of the nonlinear tires and the drive force's, and the
stiffness of the Magic Formula and ``linear_load`` tires (B C mu Fz); the linear
tire reads neither, so its forces do not change. The loads are held over each
control period with its inputs (``period_axle_loads``): ax at the period's start
under its new inputs, with the loads of ax at the end of the previous period (the
envs' observation; ``simulate`` the same). ax depends on the forces, which depend on
the loads, so an exact form is an algebraic loop; that is one step of its fixed-point
iteration, whose contraction factor is at most mu h / L (about 0.25), and the step
makes a change of the inputs (a brake onset) move the loads in the same period.
Taking the previous period's ax alone, one period (50 ms) late, put the yaw rate
of a braking-in-a-turn manoeuvre 6 to 15 % off CommonRoad's single-track model
(docs/physics.md). Within the period the loads are held: the pitch response that a
quasi-static model leaves out (1 to 2 Hz) is slower. With h = 0 the equations are
the report's, bit for bit.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import literally, types
from numba.extending import overload

from ..common.kernels import kernel
from ..common.layout import index_of
from .params import VehicleParams, VehicleRow
from .tires import GRIP_LIMITED, AxleTire, tire_force, tire_model_code
from ..common.trig import atan, sincos

#: The vehicle state [SI]: longitudinal and lateral body velocity [m/s], yaw rate
#: [rad/s], yaw [rad], world position [m].
STATE_NAMES = ("vx", "vy", "yaw_rate", "yaw", "x", "y")
N_STATE = len(STATE_NAMES)
#: Road (Frenet) coordinates appended when following a road: arc length [m] and
#: lateral error [m, + left of the centreline].
ROAD_COORDINATE_NAMES = ("s", "lateral_error")
#: Index of each entry of a state vector (on a road: with the road coordinates): ``S.vx``.
S = index_of(STATE_NAMES + ROAD_COORDINATE_NAMES, "StateIndex")

#: The inputs: front steer [rad], front wheel torque [N m], rear wheel torque [N m],
#: rear steer [rad]. The same order as the env's full action.
INPUT_NAMES = ("steer", "torque_front", "torque_rear", "steer_rear")
N_INPUT = len(INPUT_NAMES)
#: Index of each input in an input vector: ``U.steer``.
U = index_of(INPUT_NAMES, "InputIndex")

#: What the equations need of a held input (``held_inputs``): the steer angles [rad]
#: with their sines and cosines, and the axle drive forces Fx [N].
HELD_INPUT_NAMES = ("steer", "sin_steer", "cos_steer", "steer_rear", "sin_steer_rear",
                    "cos_steer_rear", "fx_front", "fx_rear")
HeldInputs = namedtuple("HeldInputs", HELD_INPUT_NAMES)

SLIP_SMALL_ANGLE = 0
SLIP_EXACT = 1
SLIP_MODELS = {"small_angle": SLIP_SMALL_ANGLE, "exact": SLIP_EXACT}


#: Classic RK4 is stable for a decaying mode of rate lambda [1/s] while the step h
#: keeps lambda h below this (the real root of z^3 - 4 z^2 + 12 z - 24, 2.7853).
RK4_REAL_STABILITY_LIMIT = 2.785


def low_speed_lateral_rate(params: VehicleParams) -> float:
    """The fastest decay rate [1/s] of the lateral (Vy, r) dynamics below the slip
    speed floor, where each axle is a damper of rate C / v_floor (module docstring).

    It is the largest eigenvalue of M^-1 K / v_floor, with M = diag(m, Izz) and
    K = [[Cf + Cr, a Cf - b Cr], [a Cf - b Cr, a^2 Cf + b^2 Cr]]: the straight-ahead
    linearisation at Vx = 0, which bounds every speed (above the floor the rates fall
    like 1 / |Vx|) and both tire models (the nonlinear tire is stiffest at zero slip);
    steer and the Vx coupling add about 3 %. 119.5 1/s for the report's vehicle.
    A fixed-step RK4 integration needs ``rate * h < RK4_REAL_STABILITY_LIMIT``.
    """
    cf, cr = params.cornering_stiffness_front, params.cornering_stiffness_rear
    a, b = params.a, params.b
    # The 2x2 eigenproblem in closed form; its eigenvalues are real and positive
    # (K is symmetric positive definite, M diagonal positive).
    m11 = (cf + cr) / params.mass
    m22 = (a * a * cf + b * b * cr) / params.yaw_inertia
    coupling = (a * cf - b * cr) ** 2 / (params.mass * params.yaw_inertia)
    half_trace = 0.5 * (m11 + m22)
    det = m11 * m22 - coupling
    return (half_trace + math.sqrt(max(half_trace * half_trace - det, 0.0))) / params.slip_speed_floor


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


def axle_slip_angle(vx, lateral_velocity, steer, sin_steer, cos_steer, speed_floor, slip_model):
    """Slip angle [rad] of an axle whose contact point moves at (vx, lateral_velocity)
    [m/s] in the body frame, steered by ``steer`` [rad] (its sine and cosine given
    too, as they are computed once per held input), by the ``SLIP_*`` model
    ``slip_model``. See the module docstring. Compiled code only."""
    raise TypeError("axle_slip_angle is for compiled code; call derivative or simulate")


# An overload inlined while its caller is typed, as tires.tire_force is (see there):
# a constant slip_model selects one of the two forms, and only that one is compiled.
@overload(axle_slip_angle, inline="always", prefer_literal=True, jit_options={"error_model": "numpy"})
def _axle_slip_angle(vx, lateral_velocity, steer, sin_steer, cos_steer, speed_floor, slip_model):
    def small_angle(vx, lateral_velocity, steer, sin_steer, cos_steer, speed_floor, slip_model):
        return (vx * steer - lateral_velocity) / max(abs(vx), speed_floor)

    def exact(vx, lateral_velocity, steer, sin_steer, cos_steer, speed_floor, slip_model):
        u_wheel = vx * cos_steer + lateral_velocity * sin_steer
        v_wheel = -vx * sin_steer + lateral_velocity * cos_steer
        # atan2(-v_w, d) with d = max(|u_w|, v_floor) > 0 is atan(-v_w / d); trig.atan
        # keeps the block loops vectorised, as libm's atan2 would not.
        return atan(-v_wheel / max(abs(u_wheel), speed_floor))

    if isinstance(slip_model, types.IntegerLiteral):
        if slip_model.literal_value == SLIP_SMALL_ANGLE:
            return small_angle
        if slip_model.literal_value == SLIP_EXACT:
            return exact
        raise TypeError(f"unknown slip-angle model code {slip_model.literal_value}")
    if not isinstance(slip_model, types.Integer):
        return None

    def dispatch(vx, lateral_velocity, steer, sin_steer, cos_steer, speed_floor, slip_model):
        if slip_model == SLIP_SMALL_ANGLE:
            return axle_slip_angle(vx, lateral_velocity, steer, sin_steer, cos_steer, speed_floor,
                                   SLIP_SMALL_ANGLE)
        return axle_slip_angle(vx, lateral_velocity, steer, sin_steer, cos_steer, speed_floor, SLIP_EXACT)
    return dispatch


@kernel()
def drive_force(torque, radius, peak_force, tire_model):
    """Longitudinal axle force [N] of a wheel torque [N m]: Fx = Q / R_e (report eq. 1/2).

    With a grip-limited tire (TireModel.grip_limited: the nonlinear ones), the force is
    also limited to +-mu Fz: more torque spins the wheel. Without the limit a light car
    on low friction held at full steer and full torque spins up without bound (its
    tire side force falls off with slip while the drive force keeps turning it). The
    linear tires have no grip limit by construction, so they keep the report's Q / R_e."""
    force = torque / radius
    if GRIP_LIMITED[tire_model]:
        return min(max(force, -peak_force), peak_force)
    return force


@kernel(inline="always")
def held_inputs(steer, torque_f, torque_r, steer_rear, p, tire_model):
    """The ``HeldInputs`` of a held input: steer angles with their sines and cosines,
    and Fx from ``drive_force``. ``p`` is a ``VehicleRow``."""
    sin_f, cos_f = sincos(steer)
    sin_r, cos_r = sincos(steer_rear)
    return HeldInputs(steer=steer, sin_steer=sin_f, cos_steer=cos_f, steer_rear=steer_rear,
                      sin_steer_rear=sin_r, cos_steer_rear=cos_r,
                      fx_front=drive_force(torque_f, p.radius_front, p.mu * p.fz_front, tire_model),
                      fx_rear=drive_force(torque_r, p.radius_rear, p.mu * p.fz_rear, tire_model))


@kernel(inline="always")
def held_inputs_of(inputs, p, tire_model):
    """``held_inputs`` of an input vector (steer, torque_front, torque_rear, steer_rear)."""
    return held_inputs(inputs[U.steer], inputs[U.torque_front], inputs[U.torque_rear],
                       inputs[U.steer_rear], p, tire_model)


@kernel(forceinline=True)  # compiled once, inlined by LLVM: see state_derivative
def axle_lateral_forces(vx, vy, yaw_rate, held, p, tire_model, slip_model):
    """(alpha_f, alpha_r, Fyf, Fyr): slip angles [rad] and lateral axle forces [N]
    under the ``HeldInputs`` ``held`` of the vehicle ``p`` (a ``VehicleRow``)."""
    literally(tire_model)
    literally(slip_model)
    floor = p.slip_speed_floor
    alpha_f = axle_slip_angle(vx, vy + p.a * yaw_rate, held.steer, held.sin_steer, held.cos_steer,
                              floor, slip_model)
    alpha_r = axle_slip_angle(vx, vy - p.b * yaw_rate, held.steer_rear, held.sin_steer_rear,
                              held.cos_steer_rear, floor, slip_model)
    front = AxleTire(cornering_stiffness=p.c_front, peak_force=p.mu * p.fz_front, shape_factor=p.shape,
                     mf_b=p.mf_b_front, mf_c=p.mf_c_front, mf_e=p.mf_e_front, drive_force=held.fx_front)
    rear = AxleTire(cornering_stiffness=p.c_rear, peak_force=p.mu * p.fz_rear, shape_factor=p.shape,
                    mf_b=p.mf_b_rear, mf_c=p.mf_c_rear, mf_e=p.mf_e_rear, drive_force=held.fx_rear)
    return alpha_f, alpha_r, tire_force(tire_model, alpha_f, front), tire_force(tire_model, alpha_r, rear)


@kernel(inline="always", error_model="numpy")
def resistance_forces(vx, p):
    """(F_drag, F_roll) [N]: the aerodynamic drag 0.5 rho C_d A Vx |Vx| and the rolling
    resistance c_rr m g clip(Vx / v_floor, -1, 1) of the vehicle ``p`` (a
    ``VehicleRow``), each along body x against Vx (module docstring). Both are 0 for
    a vehicle without them."""
    drag = p.drag_factor * (vx * abs(vx))
    rolling = min(max(p.rolling_slope * vx, -p.rolling_force), p.rolling_force)
    return drag, rolling


@kernel(inline="always")
def axle_loads(p, ax):
    """(Fzf, Fzr) [N]: the axle loads of the vehicle ``p`` (a ``VehicleRow``, whose
    fz_front and fz_rear are the static loads) at the body longitudinal acceleration
    ``ax`` [m/s^2], quasi-static (module docstring): the static loads less and plus
    m h ax / L, each kept within [0, m g]. The static loads themselves when h = 0."""
    transfer = p.load_transfer * ax
    total = p.fz_front + p.fz_rear
    return (min(max(p.fz_front - transfer, 0.0), total), min(max(p.fz_rear + transfer, 0.0), total))


@kernel(inline="always")
def with_axle_loads(p, fz_front, fz_rear):
    """The ``VehicleRow`` ``p`` with the axle loads fz_front, fz_rear [N] in place of
    its static ones. Every field by name, so that a field added to PARAM_NAMES and
    not here fails to compile."""
    return VehicleRow(
        mass=p.mass, yaw_inertia=p.yaw_inertia, a=p.a, b=p.b, c_front=p.c_front, c_rear=p.c_rear,
        radius_front=p.radius_front, radius_rear=p.radius_rear, mu=p.mu, shape=p.shape,
        fz_front=fz_front, fz_rear=fz_rear, slip_speed_floor=p.slip_speed_floor, inv_mass=p.inv_mass,
        inv_yaw_inertia=p.inv_yaw_inertia, drag_factor=p.drag_factor, rolling_force=p.rolling_force,
        rolling_slope=p.rolling_slope, load_transfer=p.load_transfer, mf_b_front=p.mf_b_front,
        mf_c_front=p.mf_c_front, mf_e_front=p.mf_e_front, mf_b_rear=p.mf_b_rear, mf_c_rear=p.mf_c_rear,
        mf_e_rear=p.mf_e_rear)


@kernel(inline="always", error_model="numpy")
def body_sideslip(vx, vy):
    """The body sideslip angle atan2(Vy, Vx) [rad] of the CG's velocity, in [-pi, pi]
    (0 at rest), written with ``trig.atan`` and selects so that a block loop that
    computes it still vectorises."""
    ratio = vy / vx if vx != 0.0 else 0.0
    angle = atan(ratio)
    angle = angle + math.copysign(math.pi, vy) if vx < 0.0 else angle
    return math.copysign(0.5 * math.pi, vy) if vx == 0.0 and vy != 0.0 else angle


@kernel(inline="always")
def body_accelerations(vx, vy, yaw_rate, held, p, tire_model, slip_model):
    """(dVx/dt, dVy/dt, dr/dt, ay, ax): body-frame accelerations [m/s^2, rad/s^2] and
    the CG's lateral and longitudinal accelerations ay = dVy/dt + r Vx and
    ax = dVx/dt - r Vy [m/s^2] under the ``HeldInputs`` ``held``."""
    _, _, fy_f, fy_r = axle_lateral_forces(vx, vy, yaw_rate, held, p, tire_model, slip_model)
    sin_f, cos_f, sin_r, cos_r = held.sin_steer, held.cos_steer, held.sin_steer_rear, held.cos_steer_rear
    front_lateral = held.fx_front * sin_f + fy_f * cos_f  # body-y force of the front axle
    rear_lateral = held.fx_rear * sin_r + fy_r * cos_r
    drag, rolling = resistance_forces(vx, p)
    force_x = (held.fx_front * cos_f - fy_f * sin_f + held.fx_rear * cos_r - fy_r * sin_r) - (drag + rolling)
    force_y = front_lateral + rear_lateral
    yaw_moment = p.a * front_lateral - p.b * rear_lateral
    # Multiplying by stored reciprocals keeps divisions off the RK4 stages' critical path.
    ax = force_x * p.inv_mass
    ay = force_y * p.inv_mass
    return ax + yaw_rate * vy, ay - yaw_rate * vx, yaw_moment * p.inv_yaw_inertia, ay, ax


@kernel(inline="always")
def period_axle_loads(vx, vy, yaw_rate, steer, torque_f, torque_r, steer_rear, p, ax, tire_model, slip_model):
    """(Fzf, Fzr) [N] held over a control period of the vehicle ``p`` (a ``VehicleRow``
    with its static loads) from the state (vx, vy, yaw_rate) at its start under its
    inputs (steer [rad], torques [N m], rear steer [rad]): ``axle_loads`` at the ax
    [m/s^2] those inputs give at the start, the loads of that ax taken from ``ax``, the
    previous period's end (one fixed-point step of the algebraic loop; module
    docstring)."""
    fz_front, fz_rear = axle_loads(p, ax)
    loaded = with_axle_loads(p, fz_front, fz_rear)
    held = held_inputs(steer, torque_f, torque_r, steer_rear, loaded, tire_model)
    return axle_loads(p, body_accelerations(vx, vy, yaw_rate, held, loaded, tire_model, slip_model)[4])


@kernel(inline="always")
def _planar_rates(vx, vy, yaw_rate, sin_yaw, cos_yaw, held, params, tire_model, slip_model):
    dvx, dvy, dr, _, _ = body_accelerations(vx, vy, yaw_rate, held, params, tire_model, slip_model)
    return dvx, dvy, dr, yaw_rate, vx * cos_yaw - vy * sin_yaw, vx * sin_yaw + vy * cos_yaw


# Compiled by numba once, as a function of its own, and inlined by LLVM where it is
# called (forceinline: LLVM's alwaysinline). numba's own inlining (inline="always")
# copies a callee's IR to each call site and types and lowers every copy: RK4's four
# calls made four copies of the derivative and its tire model in every kernel that
# advances a vehicle. LLVM then optimises the same code as before, and the loop over a
# block's vehicles still vectorises (docs/performance.md, Cold compile).
@kernel(forceinline=True)
def state_derivative(vx, vy, yaw_rate, yaw, held, params, tire_model, slip_model):
    """Time derivative of the vehicle state (vx, vy, yaw_rate, yaw, x, y) under the
    ``held_inputs`` ``held``. The model codes are compile-time constants (literally)."""
    literally(tire_model)
    literally(slip_model)
    sin_yaw, cos_yaw = sincos(yaw)
    return _planar_rates(vx, vy, yaw_rate, sin_yaw, cos_yaw, held, params, tire_model, slip_model)


@kernel(inline="always")
def rk4_substep(vx, vy, r, psi, x, y, h, held, params, tire_model, slip_model):
    """One classic RK4 step of ``h`` [s] of the state (vx, vy, r, psi, x, y): k1 at
    the start, k2 and k3 at the midpoint (from k1, then k2), k4 at the end (from k3),
    the step h (k1 + 2 k2 + 2 k3 + k4) / 6, summed in that order."""
    half = 0.5 * h
    k1 = state_derivative(vx, vy, r, psi, held, params, tire_model, slip_model)
    k2 = state_derivative(vx + half * k1[0], vy + half * k1[1], r + half * k1[2],
                          psi + half * k1[3], held, params, tire_model, slip_model)
    k3 = state_derivative(vx + half * k2[0], vy + half * k2[1], r + half * k2[2],
                          psi + half * k2[3], held, params, tire_model, slip_model)
    k4 = state_derivative(vx + h * k3[0], vy + h * k3[1], r + h * k3[2], psi + h * k3[3],
                          held, params, tire_model, slip_model)
    w = h / 6.0
    return (vx + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            vy + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            r + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            psi + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            x + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            y + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]))


@kernel()
def rk4_advance(state, held, params, tire_model, slip_model, dt, substeps):
    """Advance the vehicle ``state`` (float64[6+]: vx, vy, yaw_rate, yaw, x, y first)
    in place by ``dt`` [s] under the inputs ``held`` (zero-order hold; see
    ``held_inputs``): ``substeps`` classic RK4 steps of dt / substeps. One vehicle, for
    ``simulate``; the envs advance blocks of vehicles with block.advance_vehicle_block,
    which takes the same RK4 substeps."""
    h = dt / substeps
    vehicle = (state[S.vx], state[S.vy], state[S.yaw_rate], state[S.yaw], state[S.x], state[S.y])
    for _ in range(substeps):
        vehicle = rk4_substep(vehicle[0], vehicle[1], vehicle[2], vehicle[3], vehicle[4],
                               vehicle[5], h, held, params, tire_model, slip_model)
    for j in range(N_STATE):
        state[j] = vehicle[j]


def front_torque_for(acceleration, vx, vy, yaw_rate, steer, fy_front, params: VehicleParams) -> float:
    """Front wheel torque [N m] that gives the body a longitudinal acceleration
    dVx/dt = ``acceleration`` [m/s^2], from the Vx equation with no rear force:
    Qf = Rfe (m (dVx/dt - r Vy) + Fyf sin df + F_drag + F_roll) / cos df. Speed
    controllers use it as feed-forward for the tire's drag (-Fyf sin df), the
    resistances (``resistance_forces``) and the r Vy coupling."""
    force = params.mass * (acceleration - yaw_rate * vy) + fy_front * math.sin(steer)
    if params.drag_area > 0.0 or params.rolling_resistance > 0.0:
        drag, rolling = resistance_forces(float(vx), params.to_row())
        force += drag + rolling
    return params.wheel_radius_front * force / math.cos(steer)


# ---------------------------------------------------------------------------
# Thin Python entry points (tests, scenarios, metrics, notebooks).
# ---------------------------------------------------------------------------

def derivative(state, inputs, params: VehicleParams | None = None, tire="linear",
               slip="small_angle") -> np.ndarray:
    """d(state)/dt as a float64[6] array, for one state and input vector."""
    p = (params or VehicleParams()).to_row()
    s = np.asarray(state, dtype=np.float64)
    u = np.asarray(inputs, dtype=np.float64)
    return np.array(state_derivative(s[S.vx], s[S.vy], s[S.yaw_rate], s[S.yaw],
                                     held_inputs_of(u, p, tire_model_code(tire)), p,
                                     tire_model_code(tire), slip_model_code(slip)))


def simulate(initial_state, inputs, dt: float, params: VehicleParams | None = None,
             tire="linear", slip="small_angle", substeps: int = 4) -> np.ndarray:
    """Integrate from ``initial_state`` through a sequence of held inputs.

    Args:
        initial_state: (vx, vy, yaw_rate, yaw, x, y) [SI].
        inputs: array (n, 4) of (steer, torque_front, torque_rear, steer_rear), each
            row held for ``dt`` seconds.
        dt: hold period [s]; ``substeps`` RK4 steps are taken per period.

    With ``cg_height`` > 0 the axle loads of each period follow ax at the end of the
    previous one (module docstring), as in the envs; ``derivative`` takes the static
    loads.

    Returns:
        float64 array (n + 1, 6): the state at t = 0, dt, ..., n dt.
    """
    p = (params or VehicleParams()).to_row()
    u = np.ascontiguousarray(inputs, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != N_INPUT:
        raise ValueError(f"inputs must have shape (n, {N_INPUT}), got {u.shape}")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    if int(substeps) < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps!r}")
    return _simulate(np.array(initial_state, dtype=np.float64), u, p, tire_model_code(tire),
                     slip_model_code(slip), float(dt), int(substeps))


@kernel()
def _simulate(state, inputs, params, tire_model, slip_model, dt, substeps):
    out = np.empty((inputs.shape[0] + 1, N_STATE))
    out[0] = state
    if params.load_transfer == 0.0:
        for i in range(inputs.shape[0]):
            rk4_advance(state, held_inputs_of(inputs[i], params, tire_model), params, tire_model, slip_model, dt,
                        substeps)
            out[i + 1] = state
        return out
    # Load transfer as the envs take it: the loads of each period from ax under its
    # inputs at its start, one fixed-point step from ax at the end of the previous one
    # (at the start, under no inputs, as an env's reset observes it).
    held = held_inputs(0.0, 0.0, 0.0, 0.0, params, tire_model)
    ax = body_accelerations(state[S.vx], state[S.vy], state[S.yaw_rate], held, params, tire_model, slip_model)[4]
    for i in range(inputs.shape[0]):
        u = inputs[i]
        fz_front, fz_rear = period_axle_loads(state[S.vx], state[S.vy], state[S.yaw_rate], u[U.steer],
                                              u[U.torque_front], u[U.torque_rear], u[U.steer_rear], params, ax,
                                              tire_model, slip_model)
        loaded = with_axle_loads(params, fz_front, fz_rear)
        held = held_inputs_of(inputs[i], loaded, tire_model)
        rk4_advance(state, held, loaded, tire_model, slip_model, dt, substeps)
        ax = body_accelerations(state[S.vx], state[S.vy], state[S.yaw_rate], held, loaded, tire_model,
                                slip_model)[4]
        out[i + 1] = state
    return out
