"""Handling metrics against closed forms and independent calculations.

The closed forms are physics.md's (Gillespie's steady state, the linear 2-DOF lateral
model); the independent step responses are computed here from the textbook state
matrices with a matrix exponential, not from the package's integrator.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

from bicycle_env import VehicleParams
from bicycle_env.studies import metrics
from bicycle_env.studies.catalogue import Trajectory, make_scenario, run_scenario
from bicycle_env.studies.wrappers import HandlingMonitor, ScenarioReplay

G = 9.81
M_, IZ, A, B, CF, CR = 3090.0, 5980.0, 1.65, 1.37, 76666.0, 186300.0
L = A + B
K_US = 0.0904673  # rad/g, physics.md


def lateral_model(v):
    """Textbook linear 2-DOF model at constant speed v: x = (vy, r), u = delta_f."""
    a_mat = np.array([
        [-(CF + CR) / (M_ * v), -(A * CF - B * CR) / (M_ * v) - v],
        [-(A * CF - B * CR) / (IZ * v), -(A * A * CF + B * B * CR) / (IZ * v)],
    ])
    return a_mat, np.array([CF / M_, A * CF / IZ])


def fake_trajectory(time, **data):
    data = {k: np.asarray(v, dtype=np.float64) for k, v in data.items()}
    return Trajectory(time=np.asarray(time, dtype=np.float64), data=data, dt=float(time[1] - time[0]))


# --- K_us and Gacc ------------------------------------------------------------------

def test_kus_analytic_is_the_closed_form():
    fzf, fzr = B * M_ * G / L, A * M_ * G / L
    assert metrics.kus_analytic(VehicleParams()) == pytest.approx(fzf / CF - fzr / CR, rel=1e-12)
    assert metrics.kus_analytic() == pytest.approx(K_US, abs=1e-7)


def test_gacc_sides_on_a_constructed_steady_state():
    # Exact steady state at speeds v: ay = g delta Gacc(v). LHS and RHS must both equal Gacc.
    v = np.array([10.0, 20.0, 30.0])
    gacc = v**2 / (G * L + K_US * v**2)
    np.testing.assert_allclose(gacc, [2.5858, 6.0778, 8.1047], atol=1e-4)  # physics.md
    traj = fake_trajectory([0.0, 1.0, 2.0], vx=v, steer=[0.02] * 3, ay=G * 0.02 * gacc)
    np.testing.assert_allclose(metrics.gacc_lhs(traj), gacc, rtol=1e-12)
    np.testing.assert_allclose(metrics.gacc_rhs(traj, kus=K_US), gacc, rtol=1e-12)
    assert np.isnan(metrics.gacc_lhs(fake_trajectory([0.0, 1.0], vx=[1, 1], steer=[0, 0], ay=[0, 0]))).all()


@pytest.mark.parametrize("scenario", ["lateral_acceleration_gain", "iso7401_step_steer"])
def test_gacc_lhs_within_1_percent_of_rhs_at_the_end_of_the_step_steer_run(scenario):
    traj = run_scenario(make_scenario(scenario))
    lhs, rhs = metrics.gacc_lhs(traj)[-1], metrics.gacc_rhs(traj)[-1]
    assert lhs == pytest.approx(rhs, rel=0.01)
    # ... and RHS is the closed form at the end speed.
    v = traj["vx"][-1]
    assert rhs == pytest.approx(v * v / (G * L + K_US * v * v), rel=1e-5)


def test_report_method_is_exact_on_an_ideal_pair():
    # Two vehicles in exact steady state at one speed: the formula returns K exactly.
    v, k = 20.0, 0.07
    steer1, steer2 = 0.09, 0.10
    ay = [G * d / (G * L / v**2 + k) for d in (steer1, steer2)]
    t1 = fake_trajectory([0.0, 1.0], steer=[steer1] * 2, ay=[ay[0]] * 2, vx=[v, v], vy=[0, 0])
    t2 = fake_trajectory([0.0, 1.0], steer=[steer2] * 2, ay=[ay[1]] * 2, vx=[v, v], vy=[0, 0])
    np.testing.assert_allclose(metrics.kus_report_method(t1, t2), k, rtol=1e-12)


def test_report_method_reproduces_its_known_upward_drift():
    # physics.md: from 20 m/s with Qf = 100 N m it reads 0.099 / 0.104 / 0.130 / 0.198 at
    # 0.5 / 2 / 5 / 10 s, because the two vehicles slow down at different rates.
    t1, t2 = run_scenario(make_scenario("understeer_pair_1_2"))
    kus = metrics.kus_report_method(t1, t2)
    for when, expected in ((0.5, 0.099), (2.0, 0.104), (5.0, 0.130), (10.0, 0.198)):
        assert np.interp(when, t1.time, kus) == pytest.approx(expected, rel=0.05)
    settled = t1.time >= 1.0
    assert np.all(np.diff(kus[settled]) > 0)           # it drifts upward, monotonically
    assert kus[-1] > 2.0 * metrics.kus_analytic()            # ... far from the vehicle's value
    assert t1.speed[-1] - t2.speed[-1] > 0.5           # ... because the speeds part


def test_kus_fit_recovers_known_coefficients():
    x = np.linspace(-0.6, 0.6, 200)
    fit = metrics.KusFit()
    fit.add(x, 0.003 + 0.08 * x - 0.02 * x**3)
    np.testing.assert_allclose(fit.coefficients(), [0.003, 0.08, -0.02], atol=1e-12)
    assert fit.kus("regression") == pytest.approx(0.08, rel=1e-12)
    assert fit.gradient_at(0.5) == pytest.approx(0.08 - 3 * 0.02 * 0.25, rel=1e-12)
    one_point = metrics.KusFit()
    one_point.add([0.5] * 20, [0.5 * 0.085] * 20)
    assert one_point.kus() == pytest.approx(0.085, rel=1e-12)   # auto -> ratio
    with pytest.raises(ValueError):
        fit.kus("mean")
    assert math.isnan(metrics.KusFit().kus())


@pytest.mark.parametrize("tire", ["linear", "nonlinear"])
def test_steady_state_kus_within_1_percent_of_analytic(tire):
    # ISO 4138 ramp at constant speed; small-slip K_us is the same for both tires.
    traj = run_scenario(make_scenario("iso4138_constant_speed"), tire=tire)
    assert metrics.kus_steady_state(traj) == pytest.approx(K_US, rel=0.01)
    iso = metrics.iso4138_metrics(traj)
    assert iso["understeer_gradient"] == pytest.approx(K_US, rel=0.01)
    assert iso["understeer_gradient_deg"] == pytest.approx(5.18, abs=0.05)
    assert iso["characteristic_speed"] == pytest.approx(18.10, rel=0.01)
    v = 20.0
    assert iso["yaw_rate_gain"] == pytest.approx(v / (L + K_US * v * v / G), rel=0.01)
    if tire == "nonlinear":  # the saturating tire understeers more at 0.5 g
        assert iso["understeer_gradient_at_0_5g"] > 1.1 * K_US
    # at the steering wheel: i_s K, and the constant-speed gradient i_s (K + g L / V^2)
    ratio = VehicleParams().steering_ratio
    assert iso["understeer_gradient_steering_wheel_deg"] == pytest.approx(ratio * math.degrees(K_US), rel=0.01)
    assert iso["steering_wheel_angle_gradient_deg"] == pytest.approx(
        ratio * math.degrees(K_US + G * L / iso["speed"] ** 2), rel=0.01)


def test_steering_wheel_metrics_scale_with_the_steering_ratio_only():
    slow, quick = VehicleParams(steering_ratio=24.0), VehicleParams(steering_ratio=12.0)
    runs = {p.steering_ratio: metrics.iso4138_metrics(run_scenario(make_scenario("iso4138_constant_speed"), params=p),
                                                params=p) for p in (slow, quick)}
    for key in ("understeer_gradient", "yaw_rate_gain", "speed"):
        assert runs[24.0][key] == runs[12.0][key]
    for key in ("understeer_gradient_steering_wheel_deg", "steering_wheel_angle_gradient_deg"):
        assert runs[24.0][key] == pytest.approx(2.0 * runs[12.0][key], rel=1e-14)


def test_steady_state_kus_of_a_single_step_steer_vehicle():
    traj = run_scenario(make_scenario("lateral_acceleration_gain"))
    assert metrics.kus_steady_state(traj) == pytest.approx(K_US, rel=0.01)
    mask = metrics.quasi_steady_mask(traj)
    assert not mask[traj.time < 0.5].any()     # the transient is ignored
    assert mask[traj.time > 3.0].all()         # the settled turn is used
    # Without the quasi-steady selection the transient biases the estimate badly.
    everything = traj["steer"] != 0
    assert abs(metrics.kus_steady_state(traj, mask=everything) / K_US - 1.0) > 0.02


def test_quasi_steady_rejects_bad_thresholds():
    with pytest.raises(ValueError):
        metrics.QuasiSteady(max_ay_rate=-1.0)
    with pytest.raises(ValueError):
        metrics.QuasiSteady(min_speed=float("nan"))


# --- ISO 7401 --------------------------------------------------------------------

def test_step_response_metrics_of_a_second_order_system():
    wn, zeta = 6.26, 0.4
    wd = wn * math.sqrt(1 - zeta**2)
    t = np.arange(0.0, 6.0, 0.005)
    t0 = 1.0

    def y(tt):
        tau = np.maximum(np.asarray(tt) - t0, 0.0)
        return 1.0 - np.exp(-zeta * wn * tau) * (np.cos(wd * tau) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tau))

    res = metrics.step_response(t, y(t), t0)
    assert res["peak_time"] == pytest.approx(math.pi / wd, abs=1e-4)
    assert res["overshoot"] == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=1e-4)
    t90 = brentq(lambda tt: y(tt) - 0.9, t0 + 1e-6, t0 + math.pi / wd)
    assert res["response_time"] == pytest.approx(t90 - t0, abs=1e-4)
    assert res["steady"] == pytest.approx(1.0, abs=1e-6)


def test_lateral_eigenvalues_closed_form_at_20_mps():
    lam = np.linalg.eigvals(lateral_model(20.0)[0])
    wn = abs(lam[0])
    assert wn == pytest.approx(6.26, abs=0.01)
    assert -lam[0].real / wn == pytest.approx(0.713, abs=0.001)
    np.testing.assert_allclose(sorted(lam.imag), [-4.387, 4.387], atol=1e-3)


def test_iso7401_metrics_match_the_linear_model_and_its_modes():
    v = 20.0
    sc = make_scenario("iso7401_step_steer", speed=v, lateral_acceleration=0.5, ramp_time=0.0)
    traj = run_scenario(sc)
    res = metrics.step_steer_metrics(traj)
    t_step = sc.inputs[0]["steer"].times[0]
    assert res["t_reference"] == pytest.approx(t_step, abs=1e-9)
    # Independent: the linear model's exact step response r(t) = C A^-1 (e^At - I) B delta.
    a_mat, b_vec = lateral_model(v)
    delta = res["steer"]
    a_inv = np.linalg.inv(a_mat)

    def yaw_rate(tau):
        return float((a_inv @ (expm(a_mat * tau) - np.eye(2)) @ b_vec)[1] * delta)

    def yaw_accel(tau):
        return float((expm(a_mat * tau) @ b_vec)[1] * delta)

    r_ss = float(-(a_inv @ b_vec)[1] * delta)
    assert r_ss / delta == pytest.approx(v / (L + K_US * v * v / G), rel=1e-6)
    t_peak = brentq(yaw_accel, 0.2, 0.8)
    t_90 = brentq(lambda tau: yaw_rate(tau) - 0.9 * r_ss, 1e-4, t_peak)
    assert res["yaw_rate_steady"] == pytest.approx(r_ss, rel=1e-3)
    assert res["yaw_rate_peak_time"] == pytest.approx(t_peak, abs=1e-3)
    assert res["yaw_rate_response_time"] == pytest.approx(t_90, abs=1e-3)
    assert res["yaw_rate_overshoot"] == pytest.approx(yaw_rate(t_peak) / r_ss - 1.0, abs=1e-3)
    # The lateral modes fitted to the simulated response: physics.md's wn and zeta.
    mode = metrics.lateral_mode(traj, t_step + sc.dt, t_step + 1.5)
    assert mode["omega_n"] == pytest.approx(6.26, rel=2e-3)
    assert mode["zeta"] == pytest.approx(0.713, rel=2e-3)


# --- ISO 4138 is above; FMVSS 126 ----------------------------------------------------

def test_sine_with_dwell_metrics_on_a_constructed_run():
    dt = 0.01
    t = np.arange(0.0, 6.0, dt)
    start, end = 0.5, 2.5
    steer = np.where((t - 0.5 * dt > start) & (t - 0.5 * dt < end),
                     np.sin(2 * np.pi * (t - 0.5 * dt - start) / (end - start)) * 0.1, 0.0)
    r = -0.8 * np.exp(-((t - 2.0) / 0.4) ** 2)          # one negative peak of -0.8 rad/s at 2 s
    traj = fake_trajectory(t, steer=steer, yaw_rate=r, yaw=np.zeros_like(t), x=20.0 * t,
                           y=np.where(t > start, 2.0 * (t - start), 0.0))
    res = metrics.sine_with_dwell_metrics(traj, steer_start=start, steer_end=end)
    assert res["peak_yaw_rate"] == pytest.approx(-0.8, rel=1e-4)
    assert res["yaw_rate_ratio_1_00"] == pytest.approx(np.exp(-((end + 1.0 - 2.0) / 0.4) ** 2), rel=1e-3)
    assert res["yaw_rate_ratio_1_75"] == pytest.approx(np.exp(-((end + 1.75 - 2.0) / 0.4) ** 2), rel=1e-2)
    assert res["lateral_displacement"] == pytest.approx(2.0 * 1.07, rel=1e-9)
    assert res["passes_ratio_1_00"] and res["passes_displacement"]


@pytest.mark.parametrize("tire", ["linear", "nonlinear"])
def test_sine_with_dwell_run(tire):
    sc = make_scenario("sine_with_dwell")
    res = metrics.sine_with_dwell_metrics(run_scenario(sc, tire=tire))
    steer_end = 0.5 + 1 / 0.7 + 0.5
    assert res["steer_start"] == pytest.approx(0.5, abs=1e-9)
    assert res["steer_end"] == pytest.approx(steer_end, abs=sc.dt)
    assert res["peak_yaw_rate"] < 0          # the second lobe steers right
    if tire == "linear":
        # A linear vehicle with its lateral modes at zeta 0.7 settles well inside the limits.
        assert res["passes_ratio_1_00"] and res["passes_ratio_1_75"] and res["passes_displacement"]
        assert abs(res["yaw_rate_ratio_1_75"]) < 0.01
    else:
        # 6.5 x the 0.3 g steer saturates the rear tire: the report's vehicle spins.
        assert not res["passes_ratio_1_00"]


# --- ISO 3888-1 ------------------------------------------------------------------------

def test_double_lane_change_metrics_judge_cones_from_the_lateral_error():
    x = np.linspace(0.0, 120.0, 241)
    ok = dict(x=x, lateral_error=np.zeros_like(x), ay=np.zeros_like(x), yaw_rate=np.zeros_like(x),
              steer=np.zeros_like(x), vx=np.full_like(x, 16.0), vy=np.zeros_like(x))
    res = metrics.double_lane_change_metrics(fake_trajectory(np.arange(241) * 0.05, **ok))
    assert res["cleared_cones"] and res["completed"]
    # (1.2 w + 0.25 - w) / 2 with w = 1.9 m: 0.315 m in the offset lane.
    assert res["allowed_offset"] == pytest.approx(0.315, abs=1e-12)
    bad = dict(ok, lateral_error=np.where((x > 50) & (x < 60), 0.4, 0.0))
    res = metrics.double_lane_change_metrics(fake_trajectory(np.arange(241) * 0.05, **bad))
    assert not res["cleared_cones"] and res["max_lateral_error_offset"] == pytest.approx(0.4)


# --- online / Gymnasium-side ------------------------------------------------------------

def test_handling_from_recorded_infos_and_the_monitor_wrapper():
    from bicycle_env.studies.catalogue import make_scenario_env

    sc = make_scenario("lateral_acceleration_gain")
    env = HandlingMonitor(ScenarioReplay(make_scenario_env(sc), sc))
    _, info = env.reset()
    infos = [info]
    done = False
    while not done:
        _, _, term, trunc, info = env.step(None)
        infos.append(info)
        done = term or trunc
    summary = metrics.handling_from_infos(infos, dt=sc.dt, params=VehicleParams())
    assert summary["kus"] == pytest.approx(K_US, rel=0.01)
    assert summary["gacc"] == pytest.approx(summary["gacc_rhs"], rel=0.01)
    assert 0.5 < summary["quasi_steady_fraction"] < 1.0
    # The wrapper carried the same running estimates in info.
    assert info["kus"] == pytest.approx(summary["kus"], rel=1e-12)
    assert math.isfinite(info["gacc"]) and math.isfinite(info["gacc_rhs"])
    # Two episodes: no rate is taken across the boundary.
    twice = metrics.handling_from_infos([infos, infos], dt=sc.dt, params=VehicleParams())
    assert twice["kus_samples"] == 2 * summary["kus_samples"]
