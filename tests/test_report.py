"""The report CLI end to end into a temporary directory."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from readme_text import DOCS, table_after  # noqa: E402

#: The page that quotes the report table, and its line that names the command.
REPORT_PAGE = DOCS / "report.md"
REPORT_TABLE_COMMAND = "as `python -m bicycle_env.studies.report --out runs/report` prints it"

pytest.importorskip("matplotlib")

K_US = 0.0904673  # rad/g, physics.md
FIGURES = ("fig_2_baseline.png", "fig_3_1_tire_curves.png", "fig_3_2_gacc.png", "fig_3_3_kus.png",
           "fig_3_4_states.png", "fig_iso4138.png", "fig_iso7401.png", "fig_sine_with_dwell.png",
           "fig_iso7975.png", "fig_iso3888.png")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_report_cli_writes_figures_and_summary(tmp_path):
    out = subprocess.run([sys.executable, "-m", "bicycle_env.studies.report", "--out", str(tmp_path), "--quiet"],
                         capture_output=True, text=True, timeout=300,
                         env={"MPLBACKEND": "Agg", **__import__("os").environ})
    assert out.returncode == 0, out.stderr
    # docs/report.md quotes the table this command prints, character for character
    printed = [line for line in out.stdout.splitlines() if line.startswith("|")]
    assert printed == table_after(REPORT_TABLE_COMMAND, REPORT_PAGE)
    for name in FIGURES:
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC, name
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["kus_analytic"] == pytest.approx(K_US, abs=1e-7)
    assert summary["kus_steady_state"] == pytest.approx(K_US, rel=0.01)
    assert summary["kus_report_method"] > 1.5 * K_US   # the report's method drifts (physics.md)
    assert summary["gacc_lhs_final"] == pytest.approx(summary["gacc_rhs_final"], rel=0.01)
    for key in ("understeer_gradient", "yaw_rate_gain"):
        assert math.isfinite(summary["iso4138"][key])
    for key in ("yaw_rate_response_time", "yaw_rate_peak_time", "yaw_rate_overshoot", "omega_n", "zeta"):
        assert math.isfinite(summary["iso7401"][key])
    for key in ("yaw_rate_ratio_1_00", "yaw_rate_ratio_1_75", "lateral_displacement"):
        assert math.isfinite(summary["sine_with_dwell"][key])
    assert summary["iso3888"]["completed"]
    braking = summary["iso7975"]
    assert braking["deceleration"] == pytest.approx(braking["target_deceleration"], rel=0.03)
    assert braking["curvature_ratio"] == pytest.approx(
        braking["yaw_rate_ratio"] * braking["speed_initial"] / braking["speed_after"], rel=1e-12)


def test_report_accepts_tire_speed_and_parameter_overrides(tmp_path):
    from bicycle_env.studies.report import generate, parse_args

    args = parse_args(["--out", str(tmp_path), "--tire", "nonlinear", "--speed", "25",
                       "--mass", "2000", "--cornering-stiffness-rear", "120000"])
    assert args.mass == 2000.0 and args.cornering_stiffness_rear == 120000.0
    # every tire model of the table, the Magic Formula ones included
    assert parse_args(["--out", str(tmp_path), "--tire", "magic_formula_combined"]).tire == "magic_formula_combined"
    with pytest.raises(ValueError, match="tire must be one of"):
        generate(tmp_path, None, "square", progress=False)
    from bicycle_env import VehicleParams

    params = VehicleParams(mass=2000.0, cornering_stiffness_rear=120000.0)
    summary = generate(tmp_path, params, "nonlinear", 25.0, progress=False)
    assert summary["tire"] == "nonlinear" and summary["params"]["mass"] == 2000.0
    assert summary["kus_analytic"] == pytest.approx(params.understeer_gradient, rel=1e-12)
    assert summary["iso7401"]["speed"] == pytest.approx(25.0, rel=1e-3)
    assert summary["kus_steady_state"] == pytest.approx(params.understeer_gradient, rel=0.02)


def test_closed_form_lateral_modes_match_the_eigenvalues():
    from bicycle_env import VehicleParams
    from bicycle_env.studies.report import closed_form_lateral_mode

    # physics.md: lateral eigenvalues of the seed vehicle at 20 m/s, -4.462 +- 4.387j
    mode = closed_form_lateral_mode(VehicleParams(), 20.0)
    assert mode["omega_n_closed_form"] == pytest.approx(abs(complex(-4.462, 4.387)), rel=1e-3)
    assert mode["zeta_closed_form"] == pytest.approx(4.462 / abs(complex(-4.462, 4.387)), rel=1e-3)


@pytest.mark.parametrize("argv", [["--speed", "-5"], ["--speed", "0"], ["--speed", "nan"], ["--speed", "200"],
                                  ["--mass", "-1"], ["--mass", "inf"], ["--tire", "square"]])
def test_report_rejects_bad_values(tmp_path, argv, capsys):
    from bicycle_env.studies.report import main

    with pytest.raises(SystemExit) as refused:
        main(["--out", str(tmp_path), "--quiet", *argv])
    assert refused.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].startswith("python -m bicycle_env.studies.report: error: ")
    assert not (tmp_path / "summary.json").exists()
