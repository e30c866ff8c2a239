"""Regenerate the report's figures and the handling tests' figures.

    python -m bicycle_env.studies.report --out DIR [--tire MODEL] [--speed V]
                                 [--vehicle PRESET] [--mass 3090 --a 1.65 ... any VehicleParams field]
    python -m bicycle_env.studies.report --list-vehicles

writes into DIR:

* ``fig_2_baseline.png``: section 2, the baseline run's inputs and outputs;
* ``fig_3_1_tire_curves.png``: section 3.1, Fy against slip angle, linear and
  nonlinear, front and rear, with the operating points of the section 3.4 runs;
* ``fig_3_2_gacc.png``: section 3.2, Gacc LHS (ay/g)/delta_f and RHS
  Vx^2/(g L + Vx^2 K_us) against time for Linear Vehicle 1;
* ``fig_3_3_kus.png``: sections 1.2/3.3, the report's two-vehicle K_us against time
  (32 and 100 N m), beside the steady-state and analytic values;
* ``fig_3_4_states.png``: section 3.4, Vx, Vy, r and psi, linear against nonlinear;
* ``fig_iso4138.png``, ``fig_iso7401.png``, ``fig_sine_with_dwell.png``, ``fig_iso7975.png``,
  ``fig_iso3888.png``: one per handling test;
* ``summary.json``: K_us three ways, Gacc LHS/RHS at the end of the section 3.2 run,
  every ISO figure, and the settings used.

``--tire`` picks the tire of every run except section 3.4 (which compares both);
``--speed`` [m/s] replaces every scenario's own initial / test speed; ``--vehicle``
starts from a preset of ``bicycle_env.vehicle.presets`` (``--list-vehicles`` lists
them), and the field options change its fields. matplotlib
(Agg backend) is imported only here, and only when figures are drawn.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import catalogue as scenarios, metrics
from ..vehicle.params import GRAVITY, NEUTRAL_STEER_TOLERANCE, VehicleParams
from ..vehicle.presets import PRESET_SOURCES, PRESETS, handling_summary, preset
from ..vehicle.tires import TIRE_MODELS
from ..common.cli import HelpFormatter, float_in, output_dir, require_extras
from ..roads.road import Road

#: Figure size [inch] and resolution [dpi] of the PNGs.
FIGURE_SIZE = (10.0, 7.0)
FIGURE_DPI = 110
#: Operating points of the section 3.4 runs overlaid on the tire curves: every n-th.
TIRE_POINT_STRIDE = 10
#: Half-width [m] drawn for the lane in the ISO 3888 figure's course plot beyond the
#: cone sections (only for orientation).
COURSE_PLOT_MARGIN = 10.0
#: Range of ``--speed`` [m/s]: below it the steer the ISO scenarios need for their
#: lateral-acceleration targets passes pi/2 (refused at 5 m/s); above it the vehicle is
#: far past the speeds its parameters describe (the envs' observation scale is 40 m/s).
SPEED_RANGE = (8.0, 60.0)
#: Times [s] at which the table quotes the report's two-vehicle K_us.
KUS_REPORT_TIMES = (0.5, 2.0, 5.0, 10.0)
#: Every n-th sample of the ISO 4138 ramp drawn as a marker.
ISO4138_MARKER_STRIDE = 40


# ---------------------------------------------------------------------------
# Running everything
# ---------------------------------------------------------------------------

def build_scenarios(params: VehicleParams, speed: float | None = None) -> dict[str, scenarios.Scenario]:
    """The report's and the handling tests' scenarios for ``params``, all at ``speed``
    [m/s] if given (else each at its own documented speed)."""
    kw = {} if speed is None else {"speed": float(speed)}
    return {
        "baseline": scenarios.baseline_validation(**kw),
        "gacc": scenarios.lateral_acceleration_gain(**kw),
        "pair_1_2": scenarios.understeer_pair(torque=scenarios.UNDERSTEER_PAIR_TORQUE_1_2, **kw),
        "pair_3_3": scenarios.understeer_pair(torque=scenarios.UNDERSTEER_PAIR_TORQUE_3_3, **kw),
        "sweep": scenarios.steer_sweep(**kw),
        "iso4138": scenarios.iso4138_constant_speed(params=params, **kw),
        "iso7401": scenarios.iso7401_step_steer(params=params, **kw),
        "swd": scenarios.sine_with_dwell(params=params, **kw),
        "iso7975": scenarios.iso7975_braking_in_turn(params=params, **kw),
        "dlc": scenarios.iso3888_double_lane_change(**kw),
    }


def run_all(catalogue: dict[str, scenarios.Scenario], params: VehicleParams, tire: str,
            progress: Callable[[str], None] = lambda label: None) -> dict[str, Any]:
    """Run every scenario (the section 3.4 sweep with both tires); ``progress`` is
    called after each."""
    runs: dict[str, Any] = {}
    for key, scenario in catalogue.items():
        if key == "sweep":
            runs["sweep_linear"] = scenarios.run_scenario(scenario, params, "linear")
            runs["sweep_nonlinear"] = scenarios.run_scenario(scenario, params, "nonlinear")
        else:
            runs[key] = scenarios.run_scenario(scenario, params, tire)
        progress(f"simulated {scenario.name}")
    return runs


def _final(values: np.ndarray) -> float:
    finite = np.asarray(values)[np.isfinite(values)]
    return float(finite[-1]) if finite.size else math.nan


def compute_summary(runs: dict[str, Any], catalogue: dict[str, scenarios.Scenario],
                    params: VehicleParams, tire: str) -> dict[str, Any]:
    """Every number the figures show, as plain JSON data."""
    gacc = runs["gacc"]
    pair = runs["pair_3_3"]
    pair_1_2 = runs["pair_1_2"]
    kus_report = metrics.kus_report_method(*pair)
    kus_report_1_2 = metrics.kus_report_method(*pair_1_2)
    iso4138 = metrics.iso4138_metrics(runs["iso4138"])
    step = metrics.step_steer_metrics(runs["iso7401"])
    steer_schedule = catalogue["iso7401"].inputs[0]["steer"]
    mode = metrics.lateral_mode(runs["iso7401"], steer_schedule.times[-1] + catalogue["iso7401"].dt)
    swd = metrics.sine_with_dwell_metrics(runs["swd"])
    braking = metrics.braking_in_turn_metrics(runs["iso7975"], scenarios.ISO7975_BRAKE_AT)
    dlc = metrics.double_lane_change_metrics(runs["dlc"])
    t = pair[0].time

    def at(series, when):
        return float(np.interp(when, t, series)) if when <= t[-1] else math.nan

    return {
        "tire": tire,
        "params": dataclasses.asdict(params),
        "kus_analytic": metrics.kus_analytic(params),
        "kus_steady_state": metrics.kus_steady_state(runs["iso4138"]),
        "kus_steady_state_source": "quasi-steady samples of the ISO 4138 constant-speed steer ramp "
                                   "(metrics.kus_steady_state, odd-cubic regression, gradient at ay = 0)",
        "kus_quasi_steady_gacc_run": metrics.kus_steady_state(gacc),
        "kus_report_method": _final(kus_report),
        "kus_report_method_source": f"{catalogue['pair_3_3'].name} ({scenarios.UNDERSTEER_PAIR_TORQUE_3_3:g} N m), "
                                    f"at t = {t[-1]:g} s",
        "kus_report_method_series_3_3": {f"t_{w:g}s": at(kus_report, w) for w in KUS_REPORT_TIMES},
        "kus_report_method_series_1_2": {f"t_{w:g}s": at(kus_report_1_2, w) for w in KUS_REPORT_TIMES},
        "gacc_lhs_final": _final(metrics.gacc_lhs(gacc)),
        "gacc_rhs_final": _final(metrics.gacc_rhs(gacc)),
        "iso4138": iso4138,
        "iso7401": {**step, "omega_n": mode["omega_n"], "zeta": mode["zeta"],
                    **closed_form_lateral_mode(params, step["speed"])},
        "sine_with_dwell": swd,
        "iso7975": {**braking, "target_deceleration": scenarios.ISO7975_DECELERATION},
        "iso3888": {**dlc, "termination_reason": runs["dlc"].termination_reason},
        "scenarios": {key: sc.to_dict() for key, sc in catalogue.items()},
    }


def closed_form_lateral_mode(params: VehicleParams, speed: float) -> dict[str, float]:
    """Natural frequency [rad/s] and damping ratio of the linear single-track model's
    lateral (Vy, r) modes at ``speed`` [m/s], from its 2x2 state matrix:
    m dVy/dt = -(Cf + Cr)/V Vy + ((b Cr - a Cf)/V - m V) r,
    Izz dr/dt = (b Cr - a Cf)/V Vy - (a^2 Cf + b^2 Cr)/V r."""
    cf, cr = params.cornering_stiffness_front, params.cornering_stiffness_rear
    m, izz, a, b = params.mass, params.yaw_inertia, params.a, params.b
    matrix = np.array([[-(cf + cr) / (m * speed), (b * cr - a * cf) / (m * speed) - speed],
                       [(b * cr - a * cf) / (izz * speed), -(a * a * cf + b * b * cr) / (izz * speed)]])
    omega_n = math.sqrt(np.linalg.det(matrix))
    return {"omega_n_closed_form": omega_n, "zeta_closed_form": float(-np.trace(matrix) / (2.0 * omega_n))}


def summary_table(summary: dict[str, Any]) -> str:
    """The headline numbers of ``summary`` as the Markdown table the CLI prints (and
    docs/report.md quotes)."""
    kus = summary["kus_analytic"]
    steady = summary["kus_steady_state"]
    step = summary["iso7401"]
    braking = summary["iso7975"]

    def series(key):
        return " / ".join(f"{summary[key][f't_{w:g}s']:.3f}" for w in KUS_REPORT_TIMES)

    times = " / ".join(f"{w:g}" for w in KUS_REPORT_TIMES)
    rows = [
        ("K_us analytic, Fzf/Caf - Fzr/Car", f"{kus:.5f} rad/g"),
        (f"K_us steady state (ISO 4138 constant-speed steer ramp at {summary['iso4138']['speed']:.1f} m/s, "
         "gradient at 0 g)", f"{steady:.5f} rad/g ("
         # a neutral-steer vehicle's analytic K_us is 0 up to rounding: no ratio to it
         + (f"{steady - kus:+.1e} rad/g from neutral" if abs(kus) < NEUTRAL_STEER_TOLERANCE
            else f"{100 * (steady / kus - 1):+.2f}%") + ")"),
        (f"K_us by the report's two-vehicle formula, {scenarios.UNDERSTEER_PAIR_TORQUE_3_3:g} N m (section 3.3), "
         f"at {times} s", series("kus_report_method_series_3_3")),
        (f"K_us by the report's two-vehicle formula, {scenarios.UNDERSTEER_PAIR_TORQUE_1_2:g} N m (section 1.2), "
         f"at {times} s", series("kus_report_method_series_1_2")),
        ("Gacc at the end of the 3.2 run, LHS (ay/g)/delta / RHS V^2/(gL + K_us V^2)",
         f"{summary['gacc_lhs_final']:.4f} / {summary['gacc_rhs_final']:.4f}"),
        (f"ISO 7401 step steer, {step['speed']:.1f} m/s: 90% response time, peak time, overshoot",
         f"{step['yaw_rate_response_time']:.3f} s, {step['yaw_rate_peak_time']:.3f} s, "
         f"{100 * step['yaw_rate_overshoot']:.1f}%"),
        ("lateral modes from the step response: wn, zeta",
         f"{step['omega_n']:.3f} rad/s, {step['zeta']:.3f} (linear closed form "
         f"{step['omega_n_closed_form']:.3f}, {step['zeta_closed_form']:.3f})"),
        (f"ISO 7975 braking in a turn, {braking['lateral_acceleration_initial']:.2f} m/s^2 at "
         f"{braking['speed_initial']:.1f} m/s, then {braking['target_deceleration']:g} m/s^2: yaw-rate, "
         "ay and path-curvature ratios 1 s after the onset",
         f"{braking['yaw_rate_ratio']:.3f}, {braking['lateral_acceleration_ratio']:.3f}, "
         f"{braking['curvature_ratio']:.3f}"),
    ]
    lines = ["| quantity | value |", "|---|---|"] + [f"| {q} | {v} |" for q, v in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------

def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path, name: str) -> Path:
    path = out / name
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI)
    fig.clf()
    return path


def fig_baseline(plt, runs, out: Path, tire: str) -> Path:
    traj = runs["baseline"]
    fig, axes = plt.subplots(4, 2, figsize=FIGURE_SIZE, sharex=True)
    t_in = traj.input_time[1:]
    inputs = (("steer", "Front steer $\\delta_f$ [rad]"), ("steer_rear", "Rear steer $\\delta_r$ [rad]"),
              ("torque_front", "Front torque $Q_f$ [N m]"), ("torque_rear", "Rear torque $Q_r$ [N m]"))
    outputs = (("vx", "$V_x$ [m/s]"), ("vy", "$V_y$ [m/s]"), ("yaw_rate", "Yaw rate $r$ [rad/s]"),
               ("yaw", "Yaw angle $\\psi$ [rad]"))
    for ax, (key, label) in zip(axes[:, 0], inputs):
        ax.step(t_in, traj[key][1:], where="mid", color="tab:blue", label=key)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax, (key, label) in zip(axes[:, 1], outputs):
        ax.plot(traj.time, traj[key], color="tab:red", label=key)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title("2.1 Inputs")
    axes[0, 1].set_title(f"2.2 Outputs ({tire} tires)")
    for ax in axes[-1]:
        ax.set_xlabel("Time [s]")
    fig.suptitle("Section 2: validation of the baseline model")
    return _save(fig, out, "fig_2_baseline.png")


def fig_tire_curves(plt, runs, out: Path, params: VehicleParams) -> Path:
    curves = scenarios.TIRE_CURVES_3_1.evaluate(params)
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_SIZE[0], FIGURE_SIZE[1] * 0.6))
    for ax, axle, alpha_key, fy_key in ((axes[0], "front", "alpha_front", "fy_front"),
                                        (axes[1], "rear", "alpha_rear", "fy_rear")):
        ax.plot(curves["slip"], curves[f"linear_{axle}"] / 1e3, label="linear $F_y = C_\\alpha \\alpha$")
        ax.plot(curves["slip"], curves[f"nonlinear_{axle}"] / 1e3,
                label="nonlinear $A \\sin(B \\tan^{-1}(C_\\alpha \\alpha / AB))$")
        for tire, marker in (("linear", "."), ("nonlinear", "x")):
            run = runs[f"sweep_{tire}"]
            ax.plot(run[alpha_key][::TIRE_POINT_STRIDE], run[fy_key][::TIRE_POINT_STRIDE] / 1e3,
                    marker, ms=3, alpha=0.6, label=f"3.4 run, {tire} vehicle")
        ax.set_xlabel(f"Slip angle $\\alpha_{axle[0]}$ [rad]")
        ax.set_ylabel(f"Lateral force $F_{{y{axle[0]}}}$ [kN]")
        ax.set_title(f"{axle.capitalize()} axle")
        limit = 1.6 * np.max(np.abs(curves[f"nonlinear_{axle}"])) / 1e3
        ax.set_ylim(-limit, limit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("3.1 Variation of lateral tire force with side slip angle")
    return _save(fig, out, "fig_3_1_tire_curves.png")


def fig_gacc(plt, runs, out: Path, tire: str) -> Path:
    traj = runs["gacc"]
    fig, (ax, ax_in) = plt.subplots(2, 1, figsize=FIGURE_SIZE, sharex=True,
                                    gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(traj.time, metrics.gacc_rhs(traj), color="tab:blue", lw=2,
            label="RHS $V_x^2 / (g L + V_x^2 K_{US})$, $K_{US}$ analytic")
    ax.plot(traj.time, metrics.gacc_lhs(traj), color="tab:orange", ls="--", lw=2,
            label="LHS $(a_y / g) / \\delta_f$")
    ax.set_ylabel("Lateral acceleration gain $G_{acc}$ [-]")
    ax.set_title(f"3.2 Lateral acceleration gain vs time, Linear Vehicle 1 ({tire} tires)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax_in.step(traj.input_time[1:], traj["steer"][1:], where="mid", color="tab:green")
    ax_in.set_ylabel("$\\delta_f$ [rad]", color="tab:green")
    ax_t = ax_in.twinx()
    ax_t.step(traj.input_time[1:], traj["torque_front"][1:], where="mid", color="tab:purple", ls="--")
    ax_t.set_ylabel("$Q_f$ [N m]", color="tab:purple")
    ax_in.set_xlabel("Time [s]")
    ax_in.set_title("3.2.2 Inputs: front steer and front torque ($Q_r = 0$, $\\delta_r = 0$)", fontsize=9)
    ax_in.grid(alpha=0.3)
    return _save(fig, out, "fig_3_2_gacc.png")


def fig_kus(plt, runs, out: Path, summary: dict[str, Any], tire: str) -> Path:
    fig, (ax, ax_v) = plt.subplots(2, 1, figsize=FIGURE_SIZE, sharex=True,
                                   gridspec_kw={"height_ratios": [3, 1.3]})
    for key, torque, colour in (("pair_3_3", scenarios.UNDERSTEER_PAIR_TORQUE_3_3, "tab:blue"),
                                ("pair_1_2", scenarios.UNDERSTEER_PAIR_TORQUE_1_2, "tab:cyan")):
        t1, t2 = runs[key]
        ax.plot(t1.time, metrics.kus_report_method(t1, t2), color=colour,
                label=f"report's two-vehicle formula, $Q_f$ = {torque:g} N m")
        ax_v.plot(t1.time, t1.speed - t2.speed, color=colour, label=f"$Q_f$ = {torque:g} N m")
    ax.axhline(summary["kus_analytic"], color="k", ls="--",
               label=f"analytic $F_{{zf}}/C_{{\\alpha f}} - F_{{zr}}/C_{{\\alpha r}}$ = {summary['kus_analytic']:.5f}")
    ax.axhline(summary["kus_steady_state"], color="tab:red", ls=":", lw=2,
               label=f"steady-state estimate (ISO 4138 run) = {summary['kus_steady_state']:.5f}")
    ax.set_ylabel("Understeer coefficient $K_{US}$ [rad/g]")
    ax.set_title(f"3.3 Understeer coefficient vs time: $\\delta_f$ = 0.09 / 0.10 rad ({tire} tires)")
    finite = metrics.kus_report_method(*runs["pair_3_3"])
    finite = finite[np.isfinite(finite)]
    ax.set_ylim(0.0, max(0.25, 1.1 * float(np.max(finite))) if finite.size else 0.25)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax_v.set_ylabel("$V_1 - V_2$ [m/s]")
    ax_v.set_xlabel("Time [s]")
    ax_v.set_title("Why it drifts: the two vehicles' speeds part (the formula assumes one V)", fontsize=9)
    ax_v.grid(alpha=0.3)
    ax_v.legend(fontsize=8)
    return _save(fig, out, "fig_3_3_kus.png")


def fig_states(plt, runs, out: Path) -> Path:
    lin, non = runs["sweep_linear"], runs["sweep_nonlinear"]
    fig, axes = plt.subplots(2, 2, figsize=FIGURE_SIZE, sharex=True)
    panels = (("vx", "3.4.1 Velocity in x, $V_x$ [m/s]"), ("vy", "3.4.2 Velocity in y, $V_y$ [m/s]"),
              ("yaw_rate", "3.4.3 Yaw rate $r$ [rad/s]"), ("yaw", "3.4.4 Yaw angle $\\psi$ [rad]"))
    for ax, (key, title) in zip(axes.flat, panels):
        ax.plot(lin.time, lin[key], label="Linear Vehicle 2")
        ax.plot(non.time, non[key], ls="--", label="Non-Linear Vehicle")
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(title.split(", ")[-1] if ", " in title else title.split(" ", 1)[1])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("Time [s]")
    fig.suptitle("3.4 Dynamic states, linear vs nonlinear: $\\delta_f$ -0.2 → 0.2 rad, $Q_f$ = 2200 N m")
    return _save(fig, out, "fig_3_4_states.png")


def fig_iso4138(plt, runs, out: Path, summary: dict[str, Any], params: VehicleParams, tire: str) -> Path:
    traj = runs["iso4138"]
    res = summary["iso4138"]
    x = traj["ay"] / GRAVITY
    vx = res["speed"]
    fig = plt.figure(figsize=FIGURE_SIZE)
    grid = fig.add_gridspec(2, 2, height_ratios=[2, 1])
    ax = fig.add_subplot(grid[0, 0])
    ax_r = fig.add_subplot(grid[1, 0], sharex=ax)
    ax_k = fig.add_subplot(grid[:, 1])
    xs = np.linspace(0.0, float(np.max(x)), 50)
    ackermann = params.wheelbase * xs * GRAVITY / vx**2
    ax.plot(xs, ackermann, "k:", label="neutral steer $L a_y / V^2$")
    ax.plot(xs, ackermann + summary["kus_analytic"] * xs, "k--", lw=1,
            label=f"linear theory, $K_{{US}}$ = {summary['kus_analytic']:.4f} rad/g")
    # Markers, every n-th sample: the simulation lies on the theory line and would hide it.
    ax.plot(x[1::ISO4138_MARKER_STRIDE], traj["steer"][1::ISO4138_MARKER_STRIDE], "o", ms=3, mfc="none",
            color="tab:blue", label=f"simulated ({tire} tires)")
    ax.set_ylabel("Front steer $\\delta_f$ [rad]")
    ax.set_title(f"Steer vs lateral acceleration at {vx:.1f} m/s")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    theory = params.wheelbase * traj["ay"] / vx**2 + summary["kus_analytic"] * x
    ax_r.plot(x[1:], 1e3 * (traj["steer"][1:] - theory[1:]), color="tab:blue")
    ax_r.axhline(0.0, color="k", lw=0.8)
    ax_r.set_xlabel("Lateral acceleration $a_y$ [g]")
    ax_r.set_ylabel("simulated - theory [mrad]")
    ax_r.set_title("Residual: simulated steer minus linear theory", fontsize=9)
    ax_r.grid(alpha=0.3)
    mask = metrics.quasi_steady_mask(traj)
    with np.errstate(divide="ignore", invalid="ignore"):
        # Secant with the fit's intercept (the response's lag behind the ramp) removed.
        secant = GRAVITY * (traj["steer"] - res["fit_intercept"]
                            - params.wheelbase * traj["ay"] / traj["vx"] ** 2) / traj["ay"]
    ax_k.plot(x[mask], secant[mask], ".", ms=2,
              label="secant $g(\\delta - c_0)/a_y - gL/V^2$ (quasi-steady, lag $c_0$ removed)")
    ax_k.plot(xs, res["understeer_gradient"] + 3.0 * res["fit_cubic"] * xs**2, color="tab:orange",
              label="local gradient of the fit $K + 3 c_3 (a_y/g)^2$")
    ax_k.axhline(res["understeer_gradient"], color="tab:red",
                 label=f"ISO 4138 gradient at 0 g = {res['understeer_gradient']:.5f} rad/g")
    ax_k.axhline(summary["kus_analytic"], color="k", ls="--", label="analytic")
    ax_k.set_xlabel("Lateral acceleration $a_y$ [g]")
    ax_k.set_ylabel("Understeer gradient [rad/g]")
    ax_k.set_title("Understeer gradient")
    ax_k.grid(alpha=0.3)
    ax_k.legend(fontsize=8)
    fig.suptitle("ISO 4138 steady-state circular driving, constant-speed steer ramp")
    return _save(fig, out, "fig_iso4138.png")


def fig_iso7401(plt, runs, out: Path, summary: dict[str, Any], tire: str) -> Path:
    traj = runs["iso7401"]
    res = summary["iso7401"]
    t_ref = res["t_reference"]
    fig, axes = plt.subplots(3, 1, figsize=FIGURE_SIZE, sharex=True)
    axes[0].step(traj.input_time[1:] - t_ref, traj["steer"][1:], where="mid")
    axes[0].set_ylabel("$\\delta_f$ [rad]")
    axes[0].set_title(f"ISO 7401 step steer at {res['speed']:.1f} m/s ({tire} tires); "
                      f"t = 0 at 50 % steer")
    for ax, key, name, unit in ((axes[1], "yaw_rate", "yaw_rate", "Yaw rate $r$ [rad/s]"),
                                (axes[2], "ay", "lateral_acceleration", "$a_y$ [m/s$^2$]")):
        ax.plot(traj.time - t_ref, traj[key], label=key)
        steady = res[f"{name}_steady"]
        ax.axhline(steady, color="k", ls=":", lw=1, label="steady state")
        ax.axhline(metrics.RESPONSE_FRACTION * steady, color="grey", ls=":", lw=1, label="90 %")
        rt = res[f"{name}_response_time"]
        ax.axvline(rt, color="tab:green", ls="--", label=f"response time {rt * 1e3:.0f} ms")
        pt = res[f"{name}_peak_time"]
        if math.isfinite(pt):
            ax.axvline(pt, color="tab:red", ls="--",
                       label=f"peak time {pt * 1e3:.0f} ms, overshoot {100 * res[f'{name}_overshoot']:.1f} %")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[1].set_title(f"lateral modes: $\\omega_n$ = {res['omega_n']:.2f} rad/s, "
                      f"$\\zeta$ = {res['zeta']:.3f}", fontsize=9)
    axes[0].grid(alpha=0.3)
    axes[-1].set_xlabel("Time from 50 % steer [s]")
    return _save(fig, out, "fig_iso7401.png")


def fig_iso7975(plt, runs, out: Path, summary: dict[str, Any], tire: str) -> Path:
    """Yaw rate beside the yaw rate that would keep the initial path at the falling
    speed (r0 vx / vx0: above it the car turns in), lateral acceleration and speed,
    and the axle loads (which move only with a CG height), around the brake onset."""
    traj = runs["iso7975"]
    res = summary["iso7975"]
    t = traj.time - res["brake_at"]
    shown = t >= -1.0
    path_held = res["yaw_rate_initial"] * np.asarray(traj["vx"]) / res["speed_initial"]
    fig, axes = plt.subplots(4, 1, figsize=(FIGURE_SIZE[0], FIGURE_SIZE[1] * 1.2), sharex=True)
    axes[0].plot(t[shown], traj["yaw_rate"][shown], label="yaw rate")
    axes[0].plot(t[shown], path_held[shown], "k:", label="the initial path at this speed, $r_0 V_x / V_{x0}$")
    axes[0].set_ylabel("$r$ [rad/s]")
    axes[0].set_title(f"ISO 7975 braking in a turn ({tire} tires, CG height "
                      f"{summary['params']['cg_height']:g} m): {res['target_deceleration']:g} m/s$^2$ from "
                      f"{res['lateral_acceleration_initial']:.2f} m/s$^2$ at {res['speed_initial']:.1f} m/s; "
                      f"path curvature x{res['curvature_ratio']:.3f} at 1 s", fontsize=9)
    axes[1].plot(t[shown], traj["ay"][shown])
    axes[1].set_ylabel("$a_y$ [m/s$^2$]")
    axes[2].plot(t[shown], traj["vx"][shown])
    axes[2].set_ylabel("$V_x$ [m/s]")
    axes[3].plot(t[shown], traj["fz_front"][shown], label="front")
    axes[3].plot(t[shown], traj["fz_rear"][shown], label="rear")
    axes[3].set_ylabel("axle load [N]")
    for ax in axes:
        ax.axvline(res["after"], color="grey", ls="--", lw=1)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[3].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("Time from the brake onset [s] (dashed: the standard's 1 s)")
    return _save(fig, out, "fig_iso7975.png")


def fig_swd(plt, runs, out: Path, summary: dict[str, Any], tire: str) -> Path:
    traj = runs["swd"]
    res = summary["sine_with_dwell"]
    fig, (ax_s, ax_r) = plt.subplots(2, 1, figsize=FIGURE_SIZE, sharex=True)
    ax_s.plot(traj.input_time[1:], traj["steer"][1:])
    ax_s.set_ylabel("Front steer $\\delta_f$ [rad]")
    ax_s.set_title(f"Sine with dwell (FMVSS 126), 0.7 Hz, 500 ms dwell ({tire} tires)")
    ax_s.grid(alpha=0.3)
    ax_r.plot(traj.time, traj["yaw_rate"], label="yaw rate")
    ax_r.axhline(res["peak_yaw_rate"], color="grey", ls=":", label="peak after steer reversal")
    for dt_after, limit in zip(metrics.SWD_RATIO_TIMES, metrics.SWD_RATIO_LIMITS):
        key = f"{dt_after:.2f}".replace(".", "_")
        ratio = res[f"yaw_rate_ratio_{key}"]
        ax_r.axvline(res["steer_end"] + dt_after, ls="--", color="tab:red" if ratio > limit else "tab:green",
                     label=f"COS + {dt_after:g} s: ratio {100 * ratio:.1f} % (limit {100 * limit:.0f} %)")
    for ax in (ax_s, ax_r):
        ax.axvline(res["steer_end"], color="k", lw=0.8)
    ax_r.set_ylabel("Yaw rate $r$ [rad/s]")
    ax_r.set_xlabel("Time [s]")
    ax_r.set_title(f"lateral displacement at 1.07 s: {res['lateral_displacement']:.2f} m "
                   f"(limit {metrics.SWD_MIN_DISPLACEMENT} m)", fontsize=9)
    ax_r.grid(alpha=0.3)
    ax_r.legend(fontsize=8)
    return _save(fig, out, "fig_sine_with_dwell.png")


def fig_dlc(plt, runs, out: Path, summary: dict[str, Any], tire: str) -> Path:
    traj = runs["dlc"]
    res = summary["iso3888"]
    road = Road.double_lane_change(metrics.DLC_CONE_SECTIONS[-1][2] + scenarios.DLC_RUN_OUT)
    fig, (ax, ax_e) = plt.subplots(2, 1, figsize=FIGURE_SIZE, sharex=True)
    ax.plot(road.x, road.y, "k--", lw=1, label="course centreline")
    for name, x0, x1, factor, allowance in metrics.DLC_CONE_SECTIONS:
        half = 0.5 * (factor * metrics.DLC_VEHICLE_WIDTH + allowance)
        xs = np.linspace(x0, x1, 20)
        yc = np.interp(xs, road.x, road.y)
        for side in (-1.0, 1.0):
            ax.plot(xs, yc + side * half, color="tab:orange", lw=3, alpha=0.8,
                    label="cone lane" if (name == "entry" and side < 0) else None)
    ax.plot(traj["x"], traj["y"], color="tab:blue", label=f"CG path ({tire} tires)")
    ax.set_ylabel("Y [m]")
    status = "cleared" if res["cleared_cones"] else "hit cones"
    ax.set_title(f"ISO 3888-1 double lane change at {res['mean_speed'] * 3.6:.0f} km/h "
                 f"(path follower): {status}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax_e.plot(traj["x"], traj["lateral_error"], label="lateral error [m]")
    ax_e.plot(traj["x"], traj["steer"] * 10.0, label="front steer x 10 [rad]")
    ax_e.plot(traj["x"], traj["ay"] / GRAVITY, label="$a_y$ [g]")
    ax_e.set_xlabel("X [m]")
    ax_e.set_ylabel("lateral error [m], $\\delta_f$ x 10 [rad], $a_y$ [g]")
    ax_e.grid(alpha=0.3)
    ax_e.legend(fontsize=8)
    ax_e.set_xlim(-1.0, metrics.DLC_CONE_SECTIONS[-1][2] + COURSE_PLOT_MARGIN)
    return _save(fig, out, "fig_iso3888.png")


# ---------------------------------------------------------------------------
# Entry points
# ---------------------------------------------------------------------------

def _progress_bar(total: int, enabled: bool):
    """A callable(label) that advances a progress display (tqdm if installed)."""
    if not enabled:
        return lambda label: None, lambda: None
    try:
        from tqdm import tqdm
    except ImportError:
        count = [0]

        def plain(label: str) -> None:
            count[0] += 1
            print(f"[{count[0]}/{total}] {label}", file=sys.stderr, flush=True)

        return plain, lambda: None
    bar = tqdm(total=total, desc="report", unit="step", file=sys.stderr)

    def advance(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    return advance, bar.close


def generate(out_dir, params: VehicleParams | None = None, tire: str = "linear",
             speed: float | None = None, progress: bool = True) -> dict[str, Any]:
    """Run everything, write the figures and ``summary.json`` into ``out_dir``;
    returns the summary (with ``figures``, the PNG paths, and ``elapsed_s``)."""
    start = time.perf_counter()
    params = params or VehicleParams()
    if tire not in TIRE_MODELS:
        raise ValueError(f"tire must be one of {sorted(TIRE_MODELS)}, got {tire!r}")
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive finite number of m/s, got {speed!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    catalogue = build_scenarios(params, speed)
    figures = ("baseline", "tire curves", "Gacc", "K_us", "states", "ISO 4138", "ISO 7401",
               "sine with dwell", "ISO 7975", "ISO 3888")
    advance, close = _progress_bar(len(catalogue) + len(figures) + 1, progress)
    try:
        runs = run_all(catalogue, params, tire, advance)
        summary = compute_summary(runs, catalogue, params, tire)
        advance("computed metrics")
        plt = _pyplot()
        paths = []
        for label, draw in zip(figures, (
                lambda: fig_baseline(plt, runs, out, tire),
                lambda: fig_tire_curves(plt, runs, out, params),
                lambda: fig_gacc(plt, runs, out, tire),
                lambda: fig_kus(plt, runs, out, summary, tire),
                lambda: fig_states(plt, runs, out),
                lambda: fig_iso4138(plt, runs, out, summary, params, tire),
                lambda: fig_iso7401(plt, runs, out, summary, tire),
                lambda: fig_swd(plt, runs, out, summary, tire),
                lambda: fig_iso7975(plt, runs, out, summary, tire),
                lambda: fig_dlc(plt, runs, out, summary, tire))):
            paths.append(str(draw()))
            plt.close("all")
            advance(f"drew {label}")
    finally:
        close()
    summary["figures"] = paths
    summary["elapsed_s"] = time.perf_counter() - start
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2, allow_nan=True))
    return summary


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _field_help() -> dict[str, str]:
    """Each VehicleParams field's description, from its docstring's Attributes."""
    doc = VehicleParams.__doc__ or ""
    out = {}
    for field in dataclasses.fields(VehicleParams):
        match = re.search(rf"^\s*{field.name}: (.+?)(?=^\s*\w+: |\Z)", doc, re.M | re.S)
        text = " ".join(match.group(1).split()) if match else field.name
        out[field.name] = f"{text} (default: the preset's; the report's is {field.default:g})"
    return out


def preset_name(text: str) -> str:
    """A name of ``bicycle_env.vehicle.presets.PRESETS`` (the ``--vehicle`` type)."""
    if text not in PRESETS:
        raise argparse.ArgumentTypeError(f"unknown vehicle preset {text!r}; expected one of {sorted(PRESETS)} "
                                         "(see --list-vehicles)")
    return text


def vehicle_list() -> str:
    """What ``--list-vehicles`` prints: each preset's name, handling and source."""
    lines = []
    for name, params in PRESETS.items():
        h = handling_summary(params)
        speed = "neutral steer" if h["speed_kind"] == "neutral" else f"{h['speed_kind']} speed {h['speed']:.1f} m/s"
        k_deg = 0.0 if h["speed_kind"] == "neutral" else h["kus_deg_per_g"]
        lines.append(f"{name}: m {params.mass:,.0f} kg, K_us {k_deg:.3f} deg/g, {speed}; "
                     f"{PRESET_SOURCES[name]}")
    return "\n".join(lines)


class _ListVehicles(argparse.Action):
    # Prints the presets and exits while parsing, as --version does, so that the
    # required --out need not be given.
    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(vehicle_list())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m bicycle_env.studies.report", formatter_class=HelpFormatter,
        description="Regenerate the seed report's figures (sections 3.1-3.4) and the ISO "
                    "handling tests' figures as PNG, with summary.json; print the headline numbers.")
    parser.add_argument("--out", type=output_dir, required=True, help="output directory (created if missing)")
    parser.add_argument("--tire", choices=sorted(TIRE_MODELS), default="linear",
                        help="tire model of every run but section 3.4, which runs the report's two "
                             "(bicycle_env.vehicle.tires.TIRE_MODELS; a vehicle without Magic Formula "
                             "coefficients gets those of its cornering stiffness and shape factor)")
    low, high = SPEED_RANGE
    parser.add_argument("--speed", type=float_in(low, high, low_open=False, unit="m/s"), default=None,
                        help=f"initial / test speed of every scenario [m/s], {low:g}-{high:g} (default: each "
                             "scenario's own: the report's 20 m/s, ISO 7401 and sine with dwell at 80 km/h, "
                             "ISO 3888 at 60 km/h; see bicycle_env.studies.catalogue)")
    parser.add_argument("--quiet", action="store_true", help="no progress display")
    parser.add_argument("--vehicle", type=preset_name, default="report", metavar="PRESET",
                        help="the preset vehicle to start from (bicycle_env.vehicle.presets); the field "
                             "options below change its fields")
    parser.add_argument("--list-vehicles", action=_ListVehicles, help="list the presets and exit")
    group = parser.add_argument_group("vehicle parameters (VehicleParams fields, SI; default: the preset's)")
    for name, text in _field_help().items():
        group.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float_in(-math.inf, math.inf),
                           default=None, help=text)
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    """The command line; a vehicle VehicleParams refuses is an argparse error too."""
    parser = build_parser()
    args = parser.parse_args(argv)
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(VehicleParams)
                 if getattr(args, f.name) is not None}
    try:
        args.params = preset(args.vehicle).replace(**overrides)
    except ValueError as err:
        parser.error(str(err))
    return args


def main(argv=None) -> int:
    # The figures need matplotlib: say so before the first scenario runs.
    require_extras("python -m bicycle_env.studies.report", {"matplotlib": "plot"})
    args = parse_args(argv)
    summary = generate(args.out, args.params, args.tire, args.speed, progress=not args.quiet)
    print(f"wrote {len(summary['figures'])} figures and summary.json to {args.out} "
          f"in {summary['elapsed_s']:.1f} s ({summary['tire']} tires)\n")
    print(summary_table(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
