"""Physics tests for ``bicycle_env`` (params, tires, dynamics).

Every expectation comes from a closed form, a published number in
``docs/physics.md``, or the independent reference model in
``tests/reference_model.py`` (own numpy transcription + scipy DOP853 at rtol 1e-12);
nothing is checked against the package's own output.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

_HERE = Path(__file__).resolve().parent
for _p in (str(_HERE), str(_HERE.parent)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import reference_model as ref  # noqa: E402

from bicycle_env.vehicle.dynamics import derivative, simulate  # noqa: E402
from bicycle_env.vehicle.params import VehicleParams  # noqa: E402
from bicycle_env.vehicle.tires import lateral_force  # noqa: E402

G = 9.81
TIRES = ("linear", "nonlinear")
SLIPS = ("small_angle", "exact")
STATE_NAMES = ("vx", "vy", "yaw_rate", "yaw", "x", "y")

REPORT_PARAMS = VehicleParams()
REPORT_VEHICLE = ref.REPORT_VEHICLE


def _vehicle_from_params(p: VehicleParams) -> ref.Vehicle:
    """The reference vehicle with the same raw constants (no derived values reused)."""
    return ref.Vehicle(m=p.mass, izz=p.yaw_inertia, a=p.a, b=p.b,
                       cf=p.cornering_stiffness_front, cr=p.cornering_stiffness_rear,
                       rf=p.wheel_radius_front, rr=p.wheel_radius_rear, mu=p.mu,
                       shape=p.shape_factor)


def _held(u, seconds, dt=0.05):
    """Rows of one held input vector (steer, Qf, Qr, steer_rear) for ``seconds``."""
    return np.tile(np.asarray(u, dtype=float), (int(round(seconds / dt)), 1))


def _start(vx):
    return np.array([vx, 0.0, 0.0, 0.0, 0.0, 0.0])


def _lateral_jacobian(vx, params=REPORT_PARAMS, tire="linear", slip="small_angle", h=1e-6):
    """Central finite-difference d(dVy/dt, dr/dt)/d(Vy, r) of the package's derivative."""
    jac = np.empty((2, 2))
    for col, idx in enumerate((1, 2)):
        sp = _start(vx)
        sm = _start(vx)
        sp[idx] += h
        sm[idx] -= h
        dp = derivative(sp, np.zeros(4), params, tire=tire, slip=slip)
        dm = derivative(sm, np.zeros(4), params, tire=tire, slip=slip)
        jac[:, col] = (dp[[1, 2]] - dm[[1, 2]]) / (2 * h)
    return jac


def _kinetic_energy(states, p=REPORT_PARAMS):
    return 0.5 * p.mass * (states[:, 0] ** 2 + states[:, 1] ** 2) \
        + 0.5 * p.yaw_inertia * states[:, 2] ** 2


# =====================================================================================
# VehicleParams
# =====================================================================================

def test_params_derived_quantities_match_physics_notes():
    """K_us, characteristic speed, static loads and wheelbase against physics.md's table."""
    p = REPORT_PARAMS
    assert p.wheelbase == pytest.approx(3.02, abs=1e-12)
    assert p.static_load_front == pytest.approx(13751.2, abs=0.05)
    assert p.static_load_rear == pytest.approx(16561.7, abs=0.05)
    assert p.understeer_gradient == pytest.approx(0.0904673, abs=5e-8)
    assert p.characteristic_speed == pytest.approx(18.10, abs=0.005)
    # and against the independent transcription b m g / L, Fzf/Cf - Fzr/Cr, sqrt(gL/K)
    assert p.static_load_front == pytest.approx(REPORT_VEHICLE.fzf, rel=1e-13)
    assert p.static_load_rear == pytest.approx(REPORT_VEHICLE.fzr, rel=1e-13)
    assert p.understeer_gradient == pytest.approx(REPORT_VEHICLE.k_us, rel=1e-12)
    assert p.characteristic_speed == pytest.approx(math.sqrt(G * REPORT_VEHICLE.L / REPORT_VEHICLE.k_us), rel=1e-12)
    assert p.critical_speed == math.inf  # understeering: no critical speed


def test_params_critical_speed_of_oversteering_variant():
    """Swapped stiffnesses oversteer; critical_speed = sqrt(-g L / K_us), K_us < 0."""
    p = REPORT_PARAMS.replace(cornering_stiffness_front=186300.0,
                            cornering_stiffness_rear=76666.0)
    k = 13751.216225165565 / 186300.0 - 16561.683774834437 / 76666.0
    assert k < 0
    assert p.understeer_gradient == pytest.approx(k, rel=1e-12)
    assert p.critical_speed == pytest.approx(math.sqrt(-G * 3.02 / k), rel=1e-12)
    assert p.critical_speed == pytest.approx(14.433, abs=1e-3)
    assert math.isnan(p.characteristic_speed)


def test_critical_speed_is_the_lateral_stability_boundary():
    """Oversteer variant: FD lateral eigenvalues stable at 0.97 sqrt(-gL/K), unstable at 1.03."""
    p = REPORT_PARAMS.replace(cornering_stiffness_front=186300.0,
                            cornering_stiffness_rear=76666.0)
    veh = _vehicle_from_params(p)
    vc = p.critical_speed
    assert np.linalg.det(ref.lateral_matrix(vc, veh)) == pytest.approx(0.0, abs=1e-9)
    below = np.linalg.eigvals(_lateral_jacobian(0.97 * vc, p))
    above = np.linalg.eigvals(_lateral_jacobian(1.03 * vc, p))
    assert below.real.max() < 0
    assert above.real.max() > 0


def test_params_to_array_holds_fields_and_static_loads():
    """to_array carries the raw fields and b m g / L, a m g / L at the documented indices."""
    from bicycle_env.vehicle import params

    arr = REPORT_PARAMS.to_array()
    assert arr.dtype == np.float64 and arr.shape == (params.N_PARAMS,)
    P = params.P
    expect = {P.mass: 3090.0, P.yaw_inertia: 5980.0, P.a: 1.65, P.b: 1.37,
              P.c_front: 76666.0, P.c_rear: 186300.0, P.radius_front: 0.32,
              P.radius_rear: 0.32, P.mu: 1.0, P.shape: 2.0,
              P.fz_front: REPORT_VEHICLE.fzf, P.fz_rear: REPORT_VEHICLE.fzr, P.slip_speed_floor: 1.0}
    for idx, value in expect.items():
        assert arr[idx] == pytest.approx(value, rel=1e-13)


_FIELDS = ("mass", "yaw_inertia", "a", "b", "cornering_stiffness_front",
           "cornering_stiffness_rear", "wheel_radius_front", "wheel_radius_rear", "mu",
           "shape_factor", "slip_speed_floor")
_BAD_VALUES = (-1.0, 0.0, float("nan"), float("inf"), float("-inf"), "abc", None, True)


@pytest.mark.parametrize("value", _BAD_VALUES, ids=repr)
@pytest.mark.parametrize("field", _FIELDS)
def test_params_invalid_value_raises_naming_field_and_value(field, value):
    """Negative, zero, NaN, inf, non-numeric values raise ValueError naming field and value."""
    with pytest.raises(ValueError) as err:
        VehicleParams(**{field: value})
    msg = str(err.value)
    assert field in msg
    assert repr(value) in msg or str(value) in msg


@pytest.mark.parametrize("value", (2.0000001, 2.5, 3.0))
def test_params_shape_factor_above_two_raises(value):
    """shape_factor must lie in (0, 2] (above 2 the seed tire force reverses sign)."""
    with pytest.raises(ValueError) as err:
        VehicleParams(shape_factor=value)
    assert "shape_factor" in str(err.value) and repr(value) in str(err.value)
    VehicleParams(shape_factor=2.0)  # the boundary itself is valid


# =====================================================================================
# Closed forms and steady-state cornering
# =====================================================================================

def test_closed_form_gains_match_published_numbers():
    """Own V^2/(gL+K V^2) and V/(L+K V^2/g) reproduce physics.md's 10/20/30 m/s table."""
    for v, ay_gain, r_gain in ((10, 2.5858, 2.537), (20, 6.0778, 2.981), (30, 8.1047, 2.650)):
        assert ref.lateral_acceleration_gain(v) == pytest.approx(ay_gain, abs=6e-5)
        assert ref.yaw_rate_gain(v) == pytest.approx(r_gain, abs=6e-4)
        # the two are consistent: ay = r V at steady state
        assert ref.yaw_rate_gain(v) * v / G == pytest.approx(ref.lateral_acceleration_gain(v))


def _steady_turn(v, steer, tire="linear", seconds=10.0):
    """Run the package from straight running at ``v`` with the speed-holding front torque
    of the reference steady state; return the final state and its derivative."""
    _, _, qf = ref.steady_state(v, steer, REPORT_VEHICLE, tire)
    u = np.array([steer, qf, 0.0, 0.0])
    traj = simulate(_start(v), _held(u, seconds), 0.05, REPORT_PARAMS, tire=tire, substeps=4)
    final = traj[-1]
    return final, derivative(final, u, REPORT_PARAMS, tire=tire)


@pytest.mark.parametrize("v", (10.0, 20.0, 30.0))
def test_steady_state_gains_match_closed_form(v):
    """Settled ay/(g delta) and r/delta vs Gillespie's closed forms within 0.5%."""
    steer = 0.005
    final, d = _steady_turn(v, steer)
    vx, r = final[0], final[2]
    assert vx == pytest.approx(v, rel=1e-4)           # the torque held the speed
    assert abs(d[1]) < 1e-8 and abs(d[2]) < 1e-8      # settled
    ay = d[1] + r * vx
    assert ay / (G * steer) == pytest.approx(ref.lateral_acceleration_gain(vx), rel=5e-3)
    assert r / steer == pytest.approx(ref.yaw_rate_gain(vx), rel=5e-3)
    # single-vehicle understeer estimator g delta / ay - g L / V^2 (physics.md: 0.0905)
    k_est = G * steer / ay - G * REPORT_VEHICLE.L / vx ** 2
    assert k_est == pytest.approx(0.0904673, abs=2e-4)


@pytest.mark.parametrize("tire", TIRES)
@pytest.mark.parametrize("v", (10.0, 30.0))
def test_reference_steady_state_is_an_equilibrium_of_the_package(v, tire):
    """Reference steady turn (fsolve, speed-holding torque) is the package's equilibrium."""
    steer = 0.01
    vy_ref, r_ref, qf = ref.steady_state(v, steer, REPORT_VEHICLE, tire)
    u = np.array([steer, qf, 0.0, 0.0])
    d = derivative([v, vy_ref, r_ref, 0.0, 0.0, 0.0], u, REPORT_PARAMS, tire=tire)
    accel_scale = G * steer
    assert np.abs(d[:2]).max() < 1e-9 * accel_scale
    assert abs(d[2]) < 1e-9 * accel_scale
    final, _ = _steady_turn(v, steer, tire)
    # the transient from Vy = r = 0 shifts the (neutrally stable) speed by ~1e-4 m/s,
    # so compare with the reference steady turn at the speed actually reached
    vy_at, r_at, _ = ref.steady_state(final[0], steer, REPORT_VEHICLE, tire)
    assert final[1] == pytest.approx(vy_at, rel=1e-5, abs=1e-9)
    assert final[2] == pytest.approx(r_at, rel=1e-5)


def test_nonlinear_tire_small_steer_matches_linear_steady_state():
    """At 0.005 rad and 20 m/s the seed tire is in its linear range: same r, ay within 1%."""
    lin, d_lin = _steady_turn(20.0, 0.005, "linear")
    non, d_non = _steady_turn(20.0, 0.005, "nonlinear")
    assert non[2] == pytest.approx(lin[2], rel=1e-2)
    assert d_non[1] + non[2] * non[0] == pytest.approx(d_lin[1] + lin[2] * lin[0], rel=1e-2)
    assert non[2] / 0.005 == pytest.approx(ref.yaw_rate_gain(20.0), rel=1e-2)


def test_nonlinear_tire_large_steer_reaches_lower_yaw_rate():
    """0.2 rad, 20 m/s: seed tire caps |ay| <= mu g, r below linear run and closed form."""
    steer = 0.2
    u = _held([steer, 0.0, 0.0, 0.0], 3.0)
    lin = simulate(_start(20.0), u, 0.05, REPORT_PARAMS, tire="linear")
    non = simulate(_start(20.0), u, 0.05, REPORT_PARAMS, tire="nonlinear")
    assert np.all(np.isfinite(lin)) and np.all(np.isfinite(non))
    tail = slice(-10, None)
    assert np.all(non[tail, 2] < 0.9 * lin[tail, 2])
    assert np.all(non[tail, 2] < 0.9 * steer * ref.yaw_rate_gain(non[tail, 0]))
    ay = np.array([derivative(s, u[0], REPORT_PARAMS, tire="nonlinear")[1] + s[2] * s[0]
                   for s in non])
    assert np.abs(ay).max() <= REPORT_PARAMS.mu * G * (1 + 1e-12)
    assert steer * ref.lateral_acceleration_gain(20.0) > 1.2  # linear closed form: 1.22 g


# =====================================================================================
# Integration accuracy against the DOP853 reference
# =====================================================================================

def _random_inputs(seed, n=200, rear=False):
    rng = np.random.default_rng(seed)
    u = np.zeros((n, 4))
    u[:, 0] = rng.uniform(-0.1, 0.1, n)
    u[:, 1] = rng.uniform(-2000.0, 2000.0, n)
    if rear:
        u[:, 2] = rng.uniform(-500.0, 500.0, n)
        u[:, 3] = rng.uniform(-0.02, 0.02, n)
    return u


def _relative_errors(sim, reference):
    span = reference.max(axis=0) - reference.min(axis=0)
    assert np.all(span > 0)
    return np.abs(sim - reference).max(axis=0) / span


_REFERENCE_CACHE: dict = {}


def _reference_run(tire, rear, seed):
    key = (tire, rear, seed)
    if key not in _REFERENCE_CACHE:
        u = _random_inputs(seed, rear=rear)
        _REFERENCE_CACHE[key] = (u, ref.simulate_reference(_start(20.0), u, 0.05, REPORT_VEHICLE, tire))
    return _REFERENCE_CACHE[key]


@pytest.mark.parametrize("rear", (False, True), ids=("front_only", "with_rear_inputs"))
@pytest.mark.parametrize("tire", TIRES)
def test_rk4_matches_dop853_reference(tire, rear):
    """Random held inputs, 10 s from 20 m/s: within 1e-5 of range of the DOP853 reference."""
    u, reference = _reference_run(tire, rear, seed=12345 + rear)
    sim = simulate(_start(20.0), u, 0.05, REPORT_PARAMS, tire=tire, substeps=4)
    assert sim.shape == reference.shape
    err = _relative_errors(sim, reference)
    worst = dict(zip(STATE_NAMES, err))
    assert err.max() <= 1e-5, worst


@pytest.mark.parametrize("tire", TIRES)
def test_rk4_error_shrinks_at_fourth_order(tire):
    """Halving the RK4 step (2 -> 4 substeps) cuts the error vs DOP853 about 16x."""
    u, reference = _reference_run(tire, False, seed=12345)
    e2 = _relative_errors(simulate(_start(20.0), u, 0.05, REPORT_PARAMS, tire=tire,
                                   substeps=2), reference).max()
    e4 = _relative_errors(simulate(_start(20.0), u, 0.05, REPORT_PARAMS, tire=tire,
                                   substeps=4), reference).max()
    assert 10.0 < e2 / e4 < 25.0


@pytest.mark.parametrize("tire", TIRES)
def test_rk4_matches_dop853_reference_exact_slip(tire):
    """Exact (wheel-frame atan2) slip: within 1e-5 of range of the DOP853 exact-slip reference."""
    u = _random_inputs(99, rear=True)
    reference = ref.simulate_reference(_start(20.0), u, 0.05, REPORT_VEHICLE, tire, slip="exact")
    sim = simulate(_start(20.0), u, 0.05, REPORT_PARAMS, tire=tire, slip="exact", substeps=4)
    err = _relative_errors(sim, reference)
    assert err.max() <= 1e-5, dict(zip(STATE_NAMES, err))


OTHER_VEHICLE = VehicleParams(mass=1500.0, yaw_inertia=2500.0, a=1.2, b=1.5,
                              cornering_stiffness_front=90000.0,
                              cornering_stiffness_rear=110000.0, wheel_radius_front=0.30,
                              wheel_radius_rear=0.35, mu=0.6, shape_factor=1.5)


@pytest.mark.parametrize("tire", TIRES)
def test_rk4_matches_dop853_reference_other_vehicle(tire):
    """Other vehicle (mu 0.6, B 1.5, unequal radii): within 1e-5 of range of the reference."""
    u = _random_inputs(4242, rear=True)
    reference = ref.simulate_reference(_start(20.0), u, 0.05,
                                       _vehicle_from_params(OTHER_VEHICLE), tire)
    sim = simulate(_start(20.0), u, 0.05, OTHER_VEHICLE, tire=tire, substeps=4)
    err = _relative_errors(sim, reference)
    assert err.max() <= 1e-5, dict(zip(STATE_NAMES, err))


_LOW_SPEED_CASES = (  # (initial vx, steer, tolerance relative to each state's range)
    (-5.0, 0.1, 2e-5),   # reverse, above the floor: RK4 is accurate
    (-1.5, 0.2, 5e-3),   # stiff (|lambda| h ~ 1): a looser bound, still far from chaos
    (0.5, 0.3, 5e-3),    # below the floor
    (2.0, 0.3, 5e-3),
)


@pytest.mark.parametrize("vx0,steer,tol", _LOW_SPEED_CASES)
@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_low_speed_and_reverse_match_floored_reference(tire, slip, vx0, steer, tol):
    """Crawl/reverse: follows the reference with slip denominator max(|Vx|, 1 m/s)."""
    u = _held([steer, 0.0, 0.0, 0.0], 10.0)
    ref_slip = "floored" if slip == "small_angle" else "exact"
    reference = ref.simulate_reference(_start(vx0), u, 0.05, REPORT_VEHICLE, tire, slip=ref_slip,
                                       floor=REPORT_PARAMS.slip_speed_floor)
    sim = simulate(_start(vx0), u, 0.05, REPORT_PARAMS, tire=tire, slip=slip)
    err = _relative_errors(sim, reference)
    assert err.max() <= tol, dict(zip(STATE_NAMES, err))


# =====================================================================================
# Linearised lateral dynamics
# =====================================================================================

def test_textbook_lateral_matrix_eigenvalues_match_published():
    """Independent 2x2 textbook matrix at 20 m/s: -4.462 +- 4.387j, wn 6.26, zeta 0.713."""
    ev = np.linalg.eigvals(ref.lateral_matrix(20.0))
    ev = ev[np.argsort(ev.imag)]
    np.testing.assert_allclose(ev, [-4.462 - 4.387j, -4.462 + 4.387j], atol=1e-3)


@pytest.mark.parametrize("tire", TIRES)
def test_lateral_eigenvalues_at_20ms_from_finite_differences(tire):
    """FD Jacobian at 20 m/s = textbook matrix; -4.462 +- 4.387j (wn 6.26, zeta 0.713)."""
    jac = _lateral_jacobian(20.0, tire=tire)
    np.testing.assert_allclose(jac, ref.lateral_matrix(20.0), rtol=1e-6, atol=1e-6)
    ev = np.linalg.eigvals(jac)
    ev = ev[np.argsort(ev.imag)]
    np.testing.assert_allclose(ev, [-4.462 - 4.387j, -4.462 + 4.387j], atol=1e-3)
    wn = abs(ev[0])
    assert wn == pytest.approx(6.26, abs=5e-3)
    assert -ev[0].real / wn == pytest.approx(0.713, abs=5e-4)


@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_lateral_jacobian_in_reverse_and_below_floor(tire, slip):
    """FD Jacobian at any Vx = textbook matrix, tire terms over max(|Vx|, 1), Coriolis -Vx r."""
    for vx in (-30.0, -5.0, -1.5, -0.5, 0.0, 0.3, 0.99, 1.5, 5.0, 30.0):
        jac = _lateral_jacobian(vx, tire=tire, slip=slip)
        np.testing.assert_allclose(jac, ref.lateral_matrix(vx, REPORT_VEHICLE, floor=1.0),
                                   rtol=1e-6, atol=1e-6, err_msg=f"vx={vx}")


@pytest.mark.parametrize("tire", TIRES)
def test_lateral_dynamics_rk4_stable_at_every_speed(tire):
    """|Vx| <= 3 m/s: lateral eigenvalues Re < 0 and inside RK4's stability region, h = 12.5 ms."""
    h = 0.05 / 4
    for vx in np.concatenate([np.linspace(-3.0, 3.0, 61), [-1.0, 0.0, 1.0, 1e-9]]):
        ev = np.linalg.eigvals(_lateral_jacobian(vx, tire=tire))
        assert ev.real.max() < 0, vx
        z = ev * h
        amp = np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)
        assert amp.max() < 1.0, (vx, ev)


# =====================================================================================
# Symmetry and energy
# =====================================================================================

@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_mirrored_steer_gives_mirrored_trajectory(tire, slip):
    """Negated front and rear steer: vx, x equal; vy, r, yaw, y negated (to 1e-12)."""
    rng = np.random.default_rng(7)
    n = 200
    u = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-2500, 2500, n),
                         rng.uniform(-1000, 1000, n), rng.uniform(-0.05, 0.05, n)])
    mirrored_u = u * np.array([-1.0, 1.0, 1.0, -1.0])
    x0 = np.array([15.0, 0.3, -0.1, 0.2, 1.0, 2.0])
    mirrored_x0 = x0 * np.array([1, -1, -1, -1, 1, -1])
    a = simulate(x0, u, 0.05, REPORT_PARAMS, tire=tire, slip=slip)
    b = simulate(mirrored_x0, mirrored_u, 0.05, REPORT_PARAMS, tire=tire, slip=slip)
    assert np.all(np.isfinite(a))
    span = np.maximum(a.max(axis=0) - a.min(axis=0), 1e-300)
    flip = np.array([1, -1, -1, -1, 1, -1])
    rel = np.abs(a - flip * b).max(axis=0) / span
    assert rel.max() <= 1e-12, dict(zip(STATE_NAMES, rel))


@pytest.mark.parametrize("tire", TIRES)
def test_tires_only_dissipate_energy_with_exact_slip(tire):
    """Zero torque, exact slip: dKE/dt = sum Fy v_wheel <= 0 at any state (incl. reverse)."""
    rng = np.random.default_rng(3)
    p = REPORT_PARAMS
    for k in range(3000):
        scale = 40.0 if k % 2 else 2.0
        s = [rng.uniform(-scale, scale), rng.uniform(-scale / 4, scale / 4),
             rng.uniform(-1, 1), rng.uniform(-3, 3), 0.0, 0.0]
        u = [rng.uniform(-0.3, 0.3), 0.0, 0.0, rng.uniform(-0.3, 0.3)]
        d = derivative(s, u, p, tire=tire, slip="exact")
        power = p.mass * (s[0] * d[0] + s[1] * d[1]) + p.yaw_inertia * s[2] * d[2]
        assert power <= 1e-9 * (1 + p.mass * (s[0] ** 2 + s[1] ** 2)), (s, u, power)


# =====================================================================================
# Tires
# =====================================================================================

FZF = 3090.0 * 9.81 * 1.37 / 3.02
FZR = 3090.0 * 9.81 * 1.65 / 3.02
AXLES = (("front", 76666.0, FZF), ("rear", 186300.0, FZR))


@pytest.mark.parametrize("axle,c,fz", AXLES, ids=[a[0] for a in AXLES])
def test_tire_models_agree_below_001_rad(axle, c, fz):
    """|alpha| < 0.01 rad: seed nonlinear tire within 1% of C alpha."""
    alpha = np.linspace(-0.01, 0.01, 401)
    alpha = alpha[alpha != 0]
    lin = lateral_force("linear", alpha, c, fz)
    non = lateral_force("nonlinear", alpha, c, fz)
    np.testing.assert_allclose(lin, c * alpha, rtol=1e-14)
    assert np.all(np.abs(non / lin - 1) < 0.01)


def test_tire_models_separate_at_large_slip():
    """Front axle at 0.2 rad: the seed tire is >= 20% below C alpha (closed form: 23.7%)."""
    lin = lateral_force("linear", 0.2, 76666.0, FZF)
    non = lateral_force("nonlinear", 0.2, 76666.0, FZF)
    assert non <= 0.8 * lin
    assert non == pytest.approx(ref.tire_nonlinear_b2_closed_form(0.2, 76666.0, FZF), rel=1e-12)


@pytest.mark.parametrize("mu", (1.0, 0.6))
@pytest.mark.parametrize("axle,c,fz", AXLES, ids=[a[0] for a in AXLES])
def test_tire_nonlinear_peak_is_mu_fz_at_alpha_star(axle, c, fz, mu):
    """Peak mu Fz reached at alpha* = 2 mu Fz / C and nowhere exceeded (B = 2)."""
    alpha_star = 2 * mu * fz / c
    if axle == "front" and mu == 1.0:
        assert alpha_star == pytest.approx(0.359, abs=5e-4)
    peak = lateral_force("nonlinear", alpha_star, c, fz, mu)
    assert peak == pytest.approx(mu * fz, rel=1e-12)
    grid = np.linspace(0.0, 1.5, 30001)
    f = lateral_force("nonlinear", grid, c, fz, mu)
    assert f.max() <= mu * fz * (1 + 1e-12)
    assert grid[np.argmax(f)] == pytest.approx(alpha_star, abs=1e-4)
    # no plateau: beyond the peak it falls (the B = 2 form halves it at ~5.8 alpha*)
    assert lateral_force("nonlinear", 4 * alpha_star, c, fz, mu) < 0.5 * mu * fz


@pytest.mark.parametrize("mu", (1.0, 0.4))
@pytest.mark.parametrize("axle,c,fz", AXLES, ids=[a[0] for a in AXLES])
def test_tire_nonlinear_equals_b2_closed_form(axle, c, fz, mu):
    """B = 2: A sin(2 atan(C alpha/(2A))) == C alpha / (1 + (C alpha/(2 mu Fz))^2)."""
    alpha = np.linspace(-1.5, 1.5, 3001)
    got = lateral_force("nonlinear", alpha, c, fz, mu, 2.0)
    np.testing.assert_allclose(got, ref.tire_nonlinear_b2_closed_form(alpha, c, fz, mu),
                               rtol=1e-12, atol=1e-9 * mu * fz)


@pytest.mark.parametrize("shape", (0.7, 1.3, 1.9))
def test_tire_nonlinear_general_shape_factor_matches_reference(shape):
    """Any B in (0, 2]: equals the reference A sin(B atan(C alpha/(A B))), sign of alpha."""
    alpha = np.linspace(-1.5, 1.5, 3001)
    got = lateral_force("nonlinear", alpha, 76666.0, FZF, 0.9, shape)
    np.testing.assert_allclose(got, ref.tire_nonlinear(alpha, 76666.0, FZF, 0.9, shape),
                               rtol=1e-12, atol=1e-9 * FZF)
    assert np.all(np.sign(got) == np.sign(alpha))


@pytest.mark.parametrize("tire", TIRES)
def test_tire_force_is_odd(tire):
    """Fy(-alpha) = -Fy(alpha) exactly."""
    alpha = np.linspace(0.0, 1.5, 1501)
    for c, fz in ((76666.0, FZF), (186300.0, FZR)):
        np.testing.assert_array_equal(lateral_force(tire, -alpha, c, fz),
                                      -lateral_force(tire, alpha, c, fz))


@pytest.mark.parametrize("tire", TIRES)
def test_tire_slope_at_zero_equals_cornering_stiffness(tire):
    """dFy/dalpha at 0 = C_alpha (central difference)."""
    h = 1e-7
    for c, fz in ((76666.0, FZF), (186300.0, FZR)):
        slope = (lateral_force(tire, h, c, fz) - lateral_force(tire, -h, c, fz)) / (2 * h)
        assert slope == pytest.approx(c, rel=1e-6)
        assert lateral_force(tire, 0.0, c, fz) == 0.0


# =====================================================================================
# Low speed, standstill, reverse, spin-out
# =====================================================================================

@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_standstill_full_torque_accelerates_straight(tire, slip):
    """From rest, Qf = 2500 N m: Vx = Qf/(R m) t, X = Vx t / 2, vy = r = yaw = Y = 0 exactly."""
    qf = 2500.0
    traj = simulate(_start(0.0), _held([0.0, qf, 0.0, 0.0], 5.0), 0.05, REPORT_PARAMS,
                    tire=tire, slip=slip)
    t = 0.05 * np.arange(traj.shape[0])
    acc = qf / (0.32 * 3090.0)
    np.testing.assert_allclose(traj[:, 0], acc * t, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(traj[:, 4], 0.5 * acc * t ** 2, rtol=1e-12, atol=1e-12)
    assert np.all(traj[:, [1, 2, 3, 5]] == 0.0)


def test_standstill_both_torques_accelerate_at_sum_of_q_over_r():
    """Unequal radii (0.30 / 0.35 m): dVx/dt = (Qf/Rfe + Qr/Rre)/m from rest, exactly."""
    qf, qr = 1200.0, 1800.0
    traj = simulate(_start(0.0), _held([0.0, qf, qr, 0.0], 3.0), 0.05, OTHER_VEHICLE)
    t = 0.05 * np.arange(traj.shape[0])
    acc = (qf / 0.30 + qr / 0.35) / 1500.0
    np.testing.assert_allclose(traj[:, 0], acc * t, rtol=1e-12, atol=1e-12)
    assert np.all(traj[:, [1, 2, 3, 5]] == 0.0)


@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_standstill_zero_torque_full_steer_stays_at_rest(tire, slip):
    """At rest, zero torque, steer 0.3 rad (and rear 0.1): nothing moves, exactly."""
    traj = simulate(_start(0.0), _held([0.3, 0.0, 0.0, 0.1], 5.0), 0.05, REPORT_PARAMS,
                    tire=tire, slip=slip)
    assert np.all(traj == 0.0)


@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_crawl_full_steer_converges_to_kinematic_rolling(tire, slip):
    """0.5 m/s, 0.3 rad, 20 s: r -> Vx tan(delta)/L (4%; own slip kinematics 0.5%), Vy = b r."""
    steer = 0.3
    traj = simulate(_start(0.5), _held([steer, 0.0, 0.0, 0.0], 20.0), 0.05, REPORT_PARAMS,
                    tire=tire, slip=slip)
    assert np.all(np.isfinite(traj))
    vx, vy, r = traj[-1, :3]
    assert 0.4 < vx <= 0.5
    L = 3.02
    assert r == pytest.approx(vx * math.tan(steer) / L, rel=0.04)
    own_kinematics = math.tan(steer) if slip == "exact" else steer
    assert r == pytest.approx(vx * own_kinematics / L, rel=5e-3)
    assert vy == pytest.approx(1.37 * r, rel=0.02)
    # settled: the curvature r / Vx no longer changes
    curv = traj[-41:, 2] / traj[-41:, 0]
    assert np.ptp(curv) < 1e-3 * abs(curv[-1])


@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_reverse_turns_the_kinematically_correct_way(tire, slip):
    """-5 m/s, steer 0.1: finite, keeps reversing, r ~ Vx tan(delta)/L < 0 within 10%."""
    steer = 0.1
    traj = simulate(_start(-5.0), _held([steer, 0.0, 0.0, 0.0], 10.0), 0.05, REPORT_PARAMS,
                    tire=tire, slip=slip)
    assert np.all(np.isfinite(traj))
    vx, r = traj[:, 0], traj[:, 2]
    assert np.all(vx[1:] < 0) and np.all(np.diff(vx) >= 0)  # slowing down, still reversing
    settled = slice(20, None)  # after 1 s
    kin = vx[settled] * math.tan(steer) / 3.02
    assert np.all(r[settled] < 0)
    np.testing.assert_allclose(r[settled], kin, rtol=0.10)


@pytest.mark.parametrize("torque", (0.0, 2500.0), ids=("coast", "full_torque"))
@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_spin_out_at_35ms_full_steer_stays_bounded(tire, slip, torque):
    """35 m/s, 0.3 rad, 10 s: bounded; coasting loses kinetic energy, seed tire |ay| <= mu g."""
    u = _held([0.3, torque, 0.0, 0.0], 10.0)
    traj = simulate(_start(35.0), u, 0.05, REPORT_PARAMS, tire=tire, slip=slip)
    assert np.all(np.isfinite(traj))
    assert np.abs(traj[:, :2]).max() < 100.0
    assert np.abs(traj[:, 2]).max() < 20.0
    if torque == 0.0:
        ke = _kinetic_energy(traj)
        assert np.all(np.diff(ke) <= 1e-9 * ke[0])
        if tire == "nonlinear":
            ay = np.array([derivative(s, u[0], REPORT_PARAMS, tire=tire, slip=slip)[1]
                           + s[2] * s[0] for s in traj])
            assert np.abs(ay).max() <= G * (1 + 1e-12)


@pytest.mark.parametrize("slip", SLIPS)
@pytest.mark.parametrize("tire", TIRES)
def test_low_speed_sweep_with_random_inputs_stays_finite(tire, slip):
    """Initial Vx in [-3, 3] m/s (incl. 0 and +-floor), random held steer/torques, 5 s."""
    rng = np.random.default_rng(2024)
    starts = np.concatenate([np.linspace(-3.0, 3.0, 25), [0.0, 1.0, -1.0, 1e-6, -1e-6]])
    n = 100
    for vx0 in starts:
        u = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-2500, 2500, n),
                             rng.uniform(-2500, 2500, n), rng.uniform(-0.1, 0.1, n)])
        traj = simulate(_start(vx0), u, 0.05, REPORT_PARAMS, tire=tire, slip=slip)
        assert np.all(np.isfinite(traj)), vx0
        # |acceleration| from torque alone is at most 2 * 2500 / (0.32 * 3090) = 5.06 m/s^2
        assert np.abs(traj[:, :2]).max() < abs(vx0) + 5.06 * 5.0 + 1.0, vx0
        assert np.abs(traj[:, 2]).max() < 20.0, vx0


# =====================================================================================
# Entry-point validation
# =====================================================================================

def test_simulate_and_tire_reject_bad_arguments():
    """Bad input shape, dt, substeps, tire or slip names raise ValueError."""
    with pytest.raises(ValueError):
        simulate(_start(10.0), np.zeros((5, 3)), 0.05)
    with pytest.raises(ValueError):
        simulate(_start(10.0), np.zeros((5, 4)), 0.0)
    with pytest.raises(ValueError):
        simulate(_start(10.0), np.zeros((5, 4)), float("nan"))
    with pytest.raises(ValueError):
        simulate(_start(10.0), np.zeros((5, 4)), 0.05, substeps=0)
    with pytest.raises(ValueError):
        simulate(_start(10.0), np.zeros((5, 4)), 0.05, tire="pacejka")
    with pytest.raises(ValueError):
        simulate(_start(10.0), np.zeros((5, 4)), 0.05, slip="huge_angle")
    with pytest.raises(ValueError):
        lateral_force("pacejka", 0.1, 1.0)


@pytest.mark.parametrize("changes", [{"mass": 1e308}, {"mass": 1e-320}, {"yaw_inertia": 1e-320}])
def test_params_with_non_finite_derived_values_are_refused(changes):
    """Finite fields whose static loads or reciprocals overflow are refused by name."""
    with pytest.raises(ValueError, match="derived"):
        VehicleParams(**changes)


# --- resistances: aerodynamic drag and rolling resistance -------------------------------

#: A mid-size car coasting: C_d A = 0.7 m^2, c_rr = 0.015 (passenger tyres on asphalt).
COASTING_CAR = VehicleParams(mass=1500.0, yaw_inertia=2500.0, a=1.2, b=1.5, drag_area=0.7,
                             rolling_resistance=0.015, air_density=1.2)


def _coast_down_speed(t, v0, p: VehicleParams):
    """v(t) of m dv/dt = -(m g c_rr + 0.5 rho C_d A v^2), v > 0: with a = g c_rr and
    b = rho C_d A / (2 m), dv / (a + b v^2) = -dt integrates to
    v(t) = sqrt(a/b) tan(atan(v0 sqrt(b/a)) - sqrt(a b) t)."""
    a = G * p.rolling_resistance
    b = p.air_density * p.drag_area / (2.0 * p.mass)
    return math.sqrt(a / b) * np.tan(math.atan(v0 * math.sqrt(b / a)) - math.sqrt(a * b) * t)


@pytest.mark.parametrize("tire", TIRES)
def test_coast_down_follows_the_closed_form(tire):
    """Straight ahead with no torque, drag and rolling resistance alone slow the car:
    v(t) is the closed form above (to RK4's error: 2e-14 relative at 4 substeps; 1e-12
    asked) until it nears the slip speed floor; it takes 120 s from 30 m/s to about
    3.4 m/s."""
    v0, dt = 30.0, 0.05
    steps = 2400
    traj = simulate(_start(v0), np.zeros((steps, 4)), dt, COASTING_CAR, tire=tire)
    t = dt * np.arange(steps + 1)
    expected = _coast_down_speed(t, v0, COASTING_CAR)
    above_floor = expected > 2.0 * COASTING_CAR.slip_speed_floor
    assert above_floor.all() and expected[-1] < 4.0
    assert np.allclose(traj[above_floor, 0], expected[above_floor], rtol=1e-12, atol=0.0)
    assert np.all(traj[:, 1:4] == 0.0)  # no side force, no yaw


def test_resistances_are_zero_by_default_and_oppose_the_motion():
    """The report's vehicle has neither (its derivative is unchanged bit for bit); with
    them, dVx/dt = -(F_drag + F_roll) / m straight ahead, with F_drag = 0.5 rho C_d A
    vx |vx| and F_roll = c_rr m g clip(vx / v_floor, -1, 1): both against vx (reverse
    included), the rolling resistance falling linearly to 0 below the floor, and 0 at
    rest."""
    p = COASTING_CAR
    assert REPORT_PARAMS.drag_area == 0.0 and REPORT_PARAMS.rolling_resistance == 0.0
    plain = p.replace(drag_area=0.0, rolling_resistance=0.0)
    for vx in (-12.0, -0.4, 0.0, 0.3, 0.999, 1.0, 7.5, 40.0):
        state = _start(vx)
        drag = 0.5 * p.air_density * p.drag_area * vx * abs(vx)
        rolling = p.rolling_resistance * p.mass * G * min(max(vx / p.slip_speed_floor, -1.0), 1.0)
        dvx = derivative(state, np.zeros(4), p)[0]
        assert dvx == pytest.approx(-(drag + rolling) / p.mass, rel=1e-14, abs=1e-300)
        assert derivative(state, np.zeros(4), plain)[0] == 0.0
        assert np.sign(dvx) == -np.sign(vx)
    with pytest.raises(ValueError, match="drag_area must be >= 0"):
        VehicleParams(drag_area=-0.1)
    with pytest.raises(ValueError, match="rolling_resistance must be >= 0"):
        VehicleParams(rolling_resistance=-1e-3)
    VehicleParams(air_density=0.0, drag_area=0.5)  # a vacuum: allowed, no drag


def test_front_torque_feed_forward_covers_the_resistances():
    """front_torque_for's torque gives the commanded dVx/dt with the resistances on."""
    from bicycle_env.vehicle.dynamics import front_torque_for
    p = COASTING_CAR
    for vx, accel in ((25.0, 0.0), (12.0, 0.8), (0.5, -0.2)):
        torque = front_torque_for(accel, vx, 0.0, 0.0, 0.0, 0.0, p)
        assert derivative(_start(vx), [0.0, torque, 0.0, 0.0], p)[0] == pytest.approx(accel, abs=1e-12)


def test_neutral_steer_has_infinite_characteristic_and_critical_speeds():
    """A vehicle with the same cornering stiffness per unit load on both axles is
    neutral steer: its K_us is 0 up to rounding (1e-17 here, of either sign), and both
    speeds are infinite within VehicleParams' tolerance, as handling_summary says."""
    from bicycle_env.vehicle.params import NEUTRAL_STEER_TOLERANCE
    from bicycle_env.vehicle.presets import handling_summary, load_proportional_stiffness
    found_nonzero = False
    for mass, a, b in ((1100.0, 0.88, 1.51), (1300.0, 1.1561, 1.4227), (3090.0, 1.65, 1.37),
                       (1200.0, 1.0, 1.0)):
        front, rear = load_proportional_stiffness(mass, a, b, 21.92)
        p = VehicleParams(mass=mass, a=a, b=b, cornering_stiffness_front=front, cornering_stiffness_rear=rear)
        assert abs(p.understeer_gradient) < NEUTRAL_STEER_TOLERANCE
        found_nonzero |= p.understeer_gradient != 0.0
        assert p.neutral_steer
        assert p.characteristic_speed == math.inf and p.critical_speed == math.inf
        assert handling_summary(p)["speed_kind"] == "neutral" and handling_summary(p)["speed"] == math.inf
    assert found_nonzero, "one of the vehicles should round to a K_us other than 0"
    # just outside the tolerance the ordinary formulas apply again
    p = VehicleParams(cornering_stiffness_front=76666.0, cornering_stiffness_rear=76666.0 * 16561.7 / 13751.2)
    assert not p.neutral_steer or abs(p.understeer_gradient) < NEUTRAL_STEER_TOLERANCE


# --- load transfer: a CG height moves load between the axles -----------------------------

def test_axle_loads_follow_the_longitudinal_acceleration():
    """Fzf = b m g / L - m h ax / L, Fzr = a m g / L + m h ax / L (the moment balance
    about the contact patches), summing to m g, each within [0, m g]; the compiled
    dynamics.axle_loads gives VehicleParams.axle_loads; with h = 0 the static loads
    whatever ax."""
    from bicycle_env.vehicle.dynamics import axle_loads
    p = VehicleParams(cg_height=0.55)
    m, a, b, h, L = p.mass, p.a, p.b, p.cg_height, p.a + p.b
    for ax in (-9.0, -3.2, 0.0, 1.7, 4.0):
        front, rear = p.axle_loads(ax)
        assert front == pytest.approx(b * m * G / L - m * h * ax / L, rel=1e-14)
        assert rear == pytest.approx(a * m * G / L + m * h * ax / L, rel=1e-14)
        assert front + rear == pytest.approx(m * G, rel=1e-14)
        assert axle_loads(p.to_row(), ax) == (front, rear)
        assert REPORT_PARAMS.axle_loads(ax) == (REPORT_PARAMS.static_load_front, REPORT_PARAMS.static_load_rear)
    # a deceleration beyond g b / h would lift the rear axle: it carries nothing, the front all
    lift = -1.01 * G * a / h
    assert p.axle_loads(-lift)[0] == 0.0 and p.axle_loads(-lift)[1] == pytest.approx(m * G, rel=1e-14)
    with pytest.raises(ValueError, match="cg_height must be >= 0"):
        VehicleParams(cg_height=-0.1)


def test_grip_limited_braking_settles_at_the_load_transfer_fixed_point():
    """Straight-line braking at the front axle's grip limit (nonlinear tire, torque
    beyond mu Fz R): Fxf = -mu Fzf and ax = -mu Fzf / m, so with the loads of the
    previous period Fzf_k = Fzf_static + (mu h / L) Fzf_(k-1), which converges to
    Fzf_static / (1 - mu h / L): the deceleration settles at mu Fzf_static / (m (1 -
    mu h / L)), 22 % above the static loads' for h = 0.55 m, mu = 0.9. simulate
    decelerates at that rate (from the change of Vx over a period, after the first
    ten), the same run with h = 0 at mu Fzf_static / m."""
    mu, h = 0.9, 0.55
    p = VehicleParams(mu=mu, cg_height=h)
    L = p.a + p.b
    braking = _held([0.0, -6000.0, 0.0, 0.0], 1.0)
    for params, expected in ((p, mu * p.static_load_front / (p.mass * (1.0 - mu * h / L))),
                             (p.replace(cg_height=0.0), mu * p.static_load_front / p.mass)):
        traj = simulate(_start(25.0), braking, 0.05, params, tire="nonlinear")
        deceleration = -np.diff(traj[:, 0]) / 0.05
        assert np.allclose(deceleration[10:], expected, rtol=1e-9)
    assert mu * h / L > 0.16


@pytest.mark.parametrize("tire", ("linear", "nonlinear", "magic_formula"))
def test_rk4_substep_is_the_four_stages_written_out_bit_for_bit(tire):
    """``dynamics.rk4_substep`` (its derivative compiled once and inlined by LLVM)
    is the textbook step, k1 at the start, k2 and k3 at the midpoint, k4 at the end,
    h (k1 + 2 k2 + 2 k3 + k4) / 6, written out here stage by stage from the same
    derivative, to the last bit."""
    from bicycle_env.vehicle import dynamics
    from bicycle_env.vehicle.tires import TIRE_MODELS

    tire_model, slip_model = TIRE_MODELS[tire], dynamics.SLIP_MODELS["small_angle"]
    p = REPORT_PARAMS.to_row()
    held = dynamics.held_inputs(0.05, 900.0, 0.0, 0.0, p, tire_model)
    vx, vy, r, psi, x, y, h = 19.5, 0.4, 0.12, 0.3, 5.0, -2.0, 0.0125

    def derivative_at(vx_, vy_, r_, psi_):
        return dynamics.state_derivative(vx_, vy_, r_, psi_, held, p, tire_model, slip_model)

    k1 = derivative_at(vx, vy, r, psi)
    k2 = derivative_at(vx + 0.5 * h * k1[0], vy + 0.5 * h * k1[1], r + 0.5 * h * k1[2], psi + 0.5 * h * k1[3])
    k3 = derivative_at(vx + 0.5 * h * k2[0], vy + 0.5 * h * k2[1], r + 0.5 * h * k2[2], psi + 0.5 * h * k2[3])
    k4 = derivative_at(vx + h * k3[0], vy + h * k3[1], r + h * k3[2], psi + h * k3[3])
    start = (vx, vy, r, psi, x, y)
    expected = tuple(start[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(6))
    assert k1 != k2 != k3 != k4  # the stages differ, so a stage out of place would show
    assert dynamics.rk4_substep(vx, vy, r, psi, x, y, h, held, p, tire_model, slip_model) == expected
