"""bicycle-env against CommonRoad's single-track model (``vehicle_dynamics_st`` of
commonroad-vehicle-models 3.0.2), an independent reference, on its three cars with
load transfer (issue #24's validation; docs/physics.md section 10).

The mapping. CommonRoad's ST model has the state (x, y, delta, v, psi, r, beta) and
the inputs steering rate and longitudinal acceleration; this project has the state
(vx, vy, r, psi, x, y) and the held inputs steer, wheel torques. Here:

* the steer is held: CommonRoad's delta is set in its state at each input change and
  its steering-rate input is 0 (its rate limit of 0.4 rad/s never acts);
* CommonRoad's speed v is this project's |V| = sqrt(vx^2 + vy^2): CommonRoad's v is
  not integrated, it is the speed of a transcription of this project's equations
  (below, with the loads solved exactly) integrated beside it;
* its acceleration input, which with v given only sets its axle loads
  (m (g l_r - u h) / L and m (g l_f + u h) / L), is this project's body-x acceleration
  ax = dvx/dt - r vy, which sets this project's (CommonRoad takes its input
  acceleration along the path, d|V|/dt; the two differ by ay sin(beta), a 0.5 %
  yaw-rate difference at 25 m/s and ay = 4 m/s^2 for these neutral-steer cars);
* its beta equation is derived for constant speed: it lacks the term
  -(dv/dt / v) beta of d(v sin beta)/dt, which is added here (without it beta is 3 to
  6 % off in braking at 3 m/s^2);
* braking is by the rear axle (no rear steer), because CommonRoad's lateral equations
  have no drive force term (Fx sin delta), and the steady turns are at
  ay = 2.5 m/s^2, because CommonRoad's takes cos(delta) = 1 (0.3 % in beta at 15 m/s
  and ay = 4 m/s^2);
* this project's tire is ``linear_load``: Fy = B C mu Fz alpha with B C mu = |p_Ky1|,
  CommonRoad's mu C_S Fz alpha (C_S = p_Ky1 / p_Dy1); its CG height is CommonRoad's
  h_s, the one ``vehicle_dynamics_st`` uses;
* the speeds (15 and 25 m/s) keep clear of CommonRoad's kinematic switch (|v| < 0.1 m/s)
  and of its acceleration limits (asserted).

CommonRoad's (r, beta) is integrated by scipy's DOP853 at rtol = atol = 1e-11,
restarted at each 0.05 s input change; the project's by ``bicycle_env.simulate`` at
its default 4 RK4 substeps. Every sample of 3 s must lie within 0.2 % of the
steady-state value (the turn's before the braking, the step's after it)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from bicycle_env import VehicleParams, preset, simulate

vehiclemodels = pytest.importorskip("vehiclemodels")
from vehiclemodels.parameters_vehicle1 import parameters_vehicle1
from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
from vehiclemodels.parameters_vehicle3 import parameters_vehicle3
from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

G = 9.81
DT = 0.05
PERIODS = 60  # 3 s
TOLERANCE = 2e-3
LATERAL_ACCELERATION = 2.5  # m/s^2 of the steady turns
DECELERATION = 3.0  # m/s^2 of the braking in a turn
CARS = {"vehicle1": parameters_vehicle1, "vehicle2": parameters_vehicle2, "vehicle3": parameters_vehicle3}


def project_vehicle(cr) -> VehicleParams:
    """CommonRoad's car with its own numbers: C_alpha = |p_Ky1| Fz_static (mu C_S Fz),
    mu = p_Dy1, and B, C left to be derived (B C mu = C_alpha / Fz_static)."""
    m, a, b = cr.m, cr.a, cr.b
    stiffness = -cr.tire.p_ky1
    return VehicleParams(mass=m, yaw_inertia=cr.I_z, a=a, b=b,
                         cornering_stiffness_front=stiffness * b * m * G / (a + b),
                         cornering_stiffness_rear=stiffness * a * m * G / (a + b),
                         wheel_radius_front=cr.R_w, wheel_radius_rear=cr.R_w, mu=cr.tire.p_dy1,
                         shape_factor=cr.tire.p_cy1, cg_height=cr.h_s)


def transcription(state, inputs, cr):
    """This project's equations (docs/physics.md section 2) for the speed and ax, with
    the linear_load tire and the axle loads of ax solved to convergence: returns
    ((dvx, dvy, dr), ax)."""
    vx, vy, r = state
    steer, torque_rear = inputs
    m, a, b, h = cr.m, cr.a, cr.b, cr.h_s
    wheelbase = a + b
    stiffness = -cr.tire.p_ky1
    alpha_f = steer - (vy + a * r) / vx
    alpha_r = -(vy - b * r) / vx
    fx_rear = torque_rear / cr.R_w
    ax = 0.0
    for _ in range(60):
        fz_front = b * m * G / wheelbase - m * h * ax / wheelbase
        fz_rear = a * m * G / wheelbase + m * h * ax / wheelbase
        fy_front = stiffness * fz_front * alpha_f
        fy_rear = stiffness * fz_rear * alpha_r
        ax_new = (fx_rear - fy_front * math.sin(steer)) / m
        if ax_new == ax:
            break
        ax = ax_new
    lateral_front = fy_front * math.cos(steer)
    return (ax + r * vy, (lateral_front + fy_rear) / m - r * vx,
            (a * lateral_front - b * fy_rear) / cr.I_z), ax


def commonroad_run(cr, start, inputs):
    """CommonRoad's (r, beta) at the period ends, with the mapping of the module docstring."""
    vx, vy, r = start
    y = np.array([vx, vy, r, r, math.atan2(vy, vx)])
    out = [y[3:].copy()]
    for steer, torque in inputs:
        def rates(_t, y, steer=steer, torque=torque):
            derivative, ax = transcription(y[:3], (steer, torque), cr)
            speed = math.hypot(y[0], y[1])
            speed_rate = (y[0] * derivative[0] + y[1] * derivative[1]) / speed
            assert speed > 0.1 and -cr.longitudinal.a_max < ax < cr.longitudinal.a_max * cr.longitudinal.v_switch / speed
            f = vehicle_dynamics_st([0.0, 0.0, steer, speed, 0.0, y[3], y[4]], [0.0, ax], cr)
            return [*derivative, f[5], f[6] - speed_rate / speed * y[4]]
        solution = solve_ivp(rates, (0.0, DT), y, method="DOP853", rtol=1e-11, atol=1e-11)
        assert solution.success
        y = solution.y[:, -1]
        out.append(y[3:].copy())
    return np.array(out)


def steady_turn(cr, speed, steer):
    """(vy, r, rear torque) of the transcription's steady turn at ``speed``."""
    def residual(z):
        derivative, _ = transcription((speed, z[0], z[1]), (steer, z[2]), cr)
        return derivative
    return fsolve(residual, [0.0, speed * steer / (cr.a + cr.b), 0.0], xtol=1e-13)


def manoeuvre(cr, name, speed):
    """(start (vx, vy, r), [(steer, rear torque)] per period, index of the steady state)."""
    steer = (cr.a + cr.b) * LATERAL_ACCELERATION / (speed * speed)  # L / R of a neutral-steer car
    vy, r, torque = steady_turn(cr, speed, steer)
    if name == "constant_radius":
        return (speed, vy, r), [(steer, torque)] * PERIODS, 0
    if name == "step_steer":
        return (speed, 0.0, 0.0), [(0.0 if k < 10 else steer, 0.0) for k in range(PERIODS)], -1
    brake = -cr.m * DECELERATION * cr.R_w
    return (speed, vy, r), [(steer, torque if k < 10 else brake) for k in range(PERIODS)], 0


def project_run(cr, start, inputs):
    u = np.array([(steer, 0.0, torque, 0.0) for steer, torque in inputs])
    states = simulate([start[0], start[1], start[2], 0.0, 0.0, 0.0], u, DT, project_vehicle(cr), tire="linear_load")
    return np.stack([states[:, 2], np.arctan2(states[:, 1], states[:, 0])], axis=1)


@pytest.mark.parametrize("speed", [15.0, 25.0])
@pytest.mark.parametrize("name", ["constant_radius", "step_steer", "braking_in_a_turn"])
@pytest.mark.parametrize("car", sorted(CARS))
def test_yaw_rate_and_sideslip_match_commonroad(car, name, speed):
    cr = CARS[car]()
    start, inputs, steady = manoeuvre(cr, name, speed)
    reference = commonroad_run(cr, start, inputs)
    ours = project_run(cr, start, inputs)
    error = np.abs(ours - reference).max(axis=0) / np.abs(reference[steady])
    assert error[0] < TOLERANCE, f"yaw rate {100 * error[0]:.3f} % off"
    assert error[1] < TOLERANCE, f"sideslip {100 * error[1]:.3f} % off"
    if name == "braking_in_a_turn":  # the load transfer acts: the yaw rate rises by several %
        assert reference[:, 0].max() > 1.05 * reference[0, 0]


@pytest.mark.parametrize("car, name", [("vehicle1", "ford_escort"), ("vehicle2", "bmw_320i"),
                                       ("vehicle3", "vw_vanagon")])
def test_the_presets_carry_commonroads_numbers(car, name):
    """The presets against the reference's own parameter objects: mass, yaw inertia, axle
    distances, wheel radius, friction, CG height (h_s), and the stiffness per unit load
    (|p_Ky1| on both axles); nothing the source lacks (drag, rolling resistance) is set."""
    cr, p = CARS[car](), preset(name)
    assert (p.mass, p.yaw_inertia, p.a, p.b, p.cg_height) == pytest.approx(
        (cr.m, cr.I_z, cr.a, cr.b, cr.h_s), rel=1e-12)
    assert (p.wheel_radius_front, p.wheel_radius_rear, p.mu) == pytest.approx((cr.R_w, cr.R_w, cr.tire.p_dy1),
                                                                             rel=1e-12)
    assert p.cornering_stiffness_front / p.static_load_front == pytest.approx(-cr.tire.p_ky1, rel=1e-12)
    assert p.cornering_stiffness_rear / p.static_load_rear == pytest.approx(-cr.tire.p_ky1, rel=1e-12)
    assert p.drag_area == 0.0 and p.rolling_resistance == 0.0
    assert p.replace(cg_height=0.0).cg_height == 0.0 and VehicleParams().cg_height == 0.0
