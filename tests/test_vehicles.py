"""Vehicle presets against their published sources, the steering ratio as a
presentation-only field, and the preset table of docs/vehicles.md against the command."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from bicycle_env.vehicle.dynamics import derivative
from bicycle_env.vehicle.params import GRAVITY, VehicleParams
from bicycle_env.vehicle.presets import (
    PRESET_SOURCES,
    PRESETS,
    handling_summary,
    preset,
    preset_table,
)

#: The page that quotes the presets' table.
VEHICLES_PAGE = pathlib.Path(__file__).resolve().parents[1] / "docs" / "vehicles.md"

# CommonRoad "Vehicle Models" 2019b, Table "Vehicle Parameters for the single-track model"
# (rounded there to three decimals): m [1e3 kg], I_z [1e3 kg m^2], l_f, l_r [m],
# C_S,f = C_S,r [1/rad], mu.
COMMONROAD_ST_TABLE = {
    "ford_escort": (1.225, 1.538, 0.883, 1.508),
    "bmw_320i": (1.093, 1.791, 1.156, 1.422),
    "vw_vanagon": (1.478, 2.473, 1.150, 1.321),
}
COMMONROAD_C_S = 20.89
COMMONROAD_MU = 1.048


@pytest.mark.parametrize("name", sorted(COMMONROAD_ST_TABLE))
def test_commonroad_presets_match_the_published_single_track_table(name):
    p = preset(name)
    m, iz, lf, lr = COMMONROAD_ST_TABLE[name]
    # the table truncates to three decimals
    assert 0.0 <= p.mass / 1e3 - m < 1e-3
    assert 0.0 <= p.yaw_inertia / 1e3 - iz < 1e-3
    assert 0.0 <= p.a - lf < 1e-3 and 0.0 <= p.b - lr < 1e-3
    assert 0.0 <= p.mu - COMMONROAD_MU < 1e-3
    assert p.wheel_radius_front == p.wheel_radius_rear == 0.344
    # C_i = mu C_S Fz_i with the static axle loads
    for stiffness, load in ((p.cornering_stiffness_front, p.static_load_front),
                            (p.cornering_stiffness_rear, p.static_load_rear)):
        assert stiffness / (p.mu * load) == pytest.approx(COMMONROAD_C_S, abs=0.01)
    assert load == pytest.approx(p.a * p.mass * GRAVITY / p.wheelbase, rel=1e-15)
    # equal stiffness per unit load: neutral steer, as the conversion says
    assert abs(p.understeer_gradient) < 1e-15
    assert handling_summary(p)["speed_kind"] == "neutral"


def test_report_preset_is_the_default_vehicle_with_its_closed_form_kus():
    assert preset("report") == VehicleParams()
    summary = handling_summary(preset("report"))
    assert summary["kus_rad_per_g"] == pytest.approx(0.0904673, abs=5e-8)  # docs/physics.md
    assert summary["speed_kind"] == "characteristic"
    assert summary["speed"] == pytest.approx(math.sqrt(GRAVITY * 3.02 / 0.0904673), rel=1e-6)
    assert summary["kus_steering_wheel_deg_per_g"] == pytest.approx(16.0 * math.degrees(0.0904673), rel=1e-6)


def test_bus_preset_is_understeering_with_its_published_numbers():
    p = preset("bus_front_unit")
    assert (p.mass, p.yaw_inertia, p.a, p.b) == (15873.0, 136000.0, 2.22, 3.68)
    k = p.understeer_gradient
    expected = (15873.0 * GRAVITY / 5.9) * (3.68 / 166000.0 - 2.22 / 120000.0)
    assert k == pytest.approx(expected, rel=1e-14) and k > 0


def test_every_preset_validates_and_has_a_source():
    assert set(PRESETS) == set(PRESET_SOURCES)
    for name, p in PRESETS.items():
        assert isinstance(p, VehicleParams)
        assert p.replace() == p  # revalidated
        assert PRESET_SOURCES[name]


def test_unknown_preset_is_refused_by_name():
    with pytest.raises(ValueError, match="'lorry'"):
        preset("lorry")


def test_steering_ratio_is_validated_and_changes_no_dynamics():
    for bad in (0.0, -16.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="steering_ratio"):
            VehicleParams(steering_ratio=bad)
    slow, quick = VehicleParams(steering_ratio=24.0), VehicleParams(steering_ratio=12.0)
    assert np.array_equal(slow.to_array(), quick.to_array())
    state, inputs = [20.0, 0.3, 0.1, 0.2, 0.0, 0.0], [0.05, 200.0, 0.0, 0.0]
    for tire in ("linear", "nonlinear"):
        assert np.array_equal(derivative(state, inputs, slow, tire=tire),
                              derivative(state, inputs, quick, tire=tire))
    assert "steering_ratio" in {f.name for f in dataclasses.fields(VehicleParams)}


def test_the_vehicles_page_quotes_the_table_exactly_as_the_command_prints_it():
    printed = subprocess.run([sys.executable, "-m", "bicycle_env.vehicle"], capture_output=True,
                             text=True, check=True).stdout
    table = preset_table()
    assert printed.startswith(table + "\n")
    page = VEHICLES_PAGE.read_text()
    assert "python -m bicycle_env.vehicle" in page
    assert "\n" + table + "\n" in page


# --- the package's exports, the vehicle command, the report's --vehicle ---------------

def test_configuration_classes_and_presets_are_importable_from_the_package():
    """Everything a user configures an env with comes from ``bicycle_env`` itself, and
    is the floor module's own object."""
    import bicycle_env
    from bicycle_env.envs import wrappers
    from bicycle_env.roads import speed_profile
    from bicycle_env.vehicle import actuators, distributions, friction, presets
    expected = {
        "VehicleDistribution": distributions.VehicleDistribution, "PointLoad": distributions.PointLoad,
        "ParameterRange": distributions.ParameterRange, "Actuators": actuators.Actuators,
        "ObservationNoise": actuators.ObservationNoise, "FrictionProfile": friction.FrictionProfile,
        "FrictionPatch": friction.FrictionPatch, "SpeedLimits": speed_profile.SpeedLimits,
        "PRESETS": presets.PRESETS, "preset": presets.preset, "PhysicalActions": wrappers.PhysicalActions,
        "HoldSpeed": wrappers.HoldSpeed,
    }
    for name, value in expected.items():
        assert getattr(bicycle_env, name) is value, name
        assert name in bicycle_env.__all__, name
    assert set(bicycle_env.__all__) <= set(dir(bicycle_env))
    # an env configured from the package's names alone
    env = bicycle_env.BicyclePlanarEnv(
        tire="nonlinear", road="straight",
        params=bicycle_env.VehicleDistribution(("report", "bus_front_unit"),
                                               load=bicycle_env.PointLoad((0.0, 500.0), (-0.5, 0.5))),
        actuators=bicycle_env.Actuators(steer_lag=0.05), observation_noise=bicycle_env.ObservationNoise(vx=0.1),
        friction_profile=bicycle_env.FrictionProfile([(100.0, 200.0, 0.4)]))
    env.reset(seed=0)


def test_the_vehicle_command_prints_no_runpy_warning():
    """``python -m bicycle_env.vehicle`` runs the package's __main__, so runpy finds no
    module already imported under the name it runs: stderr stays empty even with
    RuntimeWarnings made errors."""
    done = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "bicycle_env.vehicle"],
                          capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert done.stdout.startswith(preset_table())


def test_report_command_starts_from_a_preset_and_lists_them(capsys):
    """``--vehicle NAME`` takes the preset (the field options change its fields),
    ``--list-vehicles`` prints every preset with its source and exits 0 without
    ``--out``; an unknown name is an argparse error naming the presets."""
    from bicycle_env.studies import report
    args = report.parse_args(["--out", "/tmp/report-x", "--vehicle", "ford_escort"])
    assert args.params == preset("ford_escort")
    args = report.parse_args(["--out", "/tmp/report-x", "--vehicle", "bmw_320i", "--mass", "1500",
                              "--drag-area", "0.6"])
    assert args.params == preset("bmw_320i").replace(mass=1500.0, drag_area=0.6)
    assert report.parse_args(["--out", "/tmp/report-x"]).params == VehicleParams()
    with pytest.raises(SystemExit) as done:
        report.parse_args(["--list-vehicles"])
    assert done.value.code == 0
    listed = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in listed] == list(PRESETS)
    for line, (name, source) in zip(listed, PRESET_SOURCES.items()):
        assert line.endswith(source)
    assert "ford_escort: m 1,226 kg, K_us 0.000 deg/g, neutral steer" in listed[1]
    with pytest.raises(SystemExit) as done:
        report.parse_args(["--out", "/tmp/report-x", "--vehicle", "nosuch"])
    assert done.value.code == 2
    assert "unknown vehicle preset 'nosuch'; expected one of" in capsys.readouterr().err


def test_a_preset_is_one_catalogue_entry_with_its_source():
    """PRESETS and PRESET_SOURCES are read from CATALOGUE, in its order: a new vehicle is
    one entry there."""
    from bicycle_env.vehicle.presets import CATALOGUE, Preset
    assert list(PRESETS) == list(PRESET_SOURCES) == list(CATALOGUE)
    for name, entry in CATALOGUE.items():
        assert isinstance(entry, Preset)
        assert PRESETS[name] is entry.params and PRESET_SOURCES[name] is entry.source
