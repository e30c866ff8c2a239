"""ISO 7975 braking in a turn: the scenario (steady approach, SpeedHold handing the
torque to the brake schedule), its metrics against a trajectory of known form, and
the one thing the test exists for, load transfer: with the same inputs a CG height
changes nothing on the linear tire, which reads no loads, and turns the car into the
bend on the load-sensitive tires."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bicycle_env import VehicleParams, preset
from bicycle_env.studies import metrics
from bicycle_env.studies.catalogue import (
    ISO7975_BRAKE_AT,
    ISO7975_DECELERATION,
    ISO7975_LATERAL_ACCELERATION,
    ISO7975_RADIUS,
    Scenario,
    brake_torques,
    iso7975_braking_in_turn,
    run_scenario,
)
from bicycle_env.studies.driver import SpeedHold

G = 9.81


def _run(params, tire, scenario_params=None):
    scenario = iso7975_braking_in_turn(params=scenario_params or params)
    traj = run_scenario(scenario, params, tire)
    return traj, metrics.braking_in_turn_metrics(traj, ISO7975_BRAKE_AT)


def test_the_brake_torques_share_the_deceleration_by_the_axle_loads():
    """The torques give m a of braking force, front share = (static front load + m h
    a / L) / (m g): both axles at the same fraction of their load."""
    p = VehicleParams(cg_height=0.6)
    front, rear = brake_torques(p, 4.0)
    force_front, force_rear = -front / p.wheel_radius_front, -rear / p.wheel_radius_rear
    assert force_front + force_rear == pytest.approx(p.mass * 4.0, rel=1e-12)
    load_front = p.b * p.mass * G / p.wheelbase + p.mass * 0.6 * 4.0 / p.wheelbase
    load_rear = p.mass * G - load_front
    assert force_front / load_front == pytest.approx(force_rear / load_rear, rel=1e-12)
    assert brake_torques(VehicleParams(), 4.0)[0] > front  # less front braking without transfer


def test_the_approach_is_the_standards_steady_turn_and_the_brakes_decelerate_at_the_target():
    """Linear tire: the held speed is sqrt(ay R) to the bit before the onset, the steer
    from linear theory gives the standard's 5 m/s^2, and after the onset the speed
    falls at the target deceleration (the SpeedHold has let go of the torque)."""
    traj, m = _run(VehicleParams(), "linear")
    speed = math.sqrt(ISO7975_LATERAL_ACCELERATION * ISO7975_RADIUS)
    assert m["speed_initial"] == pytest.approx(speed, abs=0.01)
    assert m["lateral_acceleration_initial"] == pytest.approx(ISO7975_LATERAL_ACCELERATION, rel=0.02)
    assert m["deceleration"] == pytest.approx(ISO7975_DECELERATION, rel=0.03)
    t, vx = np.asarray(traj["time"]), np.asarray(traj["vx"])
    assert np.all(np.abs(vx[(t > 2.0) & (t <= ISO7975_BRAKE_AT)] - speed) < 0.01)
    assert np.all(np.asarray(traj["torque_front"])[t > ISO7975_BRAKE_AT + 0.2] < 0)
    assert np.all(np.asarray(traj["torque_rear"])[t > ISO7975_BRAKE_AT + 0.2] < 0)


def test_load_transfer_alone_turns_the_car_in_on_load_sensitive_tires():
    """The same inputs (built for the vehicle without a CG height), run with and
    without one: the linear tire gives the same yaw rate (it reads no loads), the
    linear_load tire at the static loads gives the linear tire's run, and with the
    CG height the front gains stiffness and the rear loses it, so the car turns into
    the bend (the path curvature ratio rises, the sideslip turns outward)."""
    flat, tall = VehicleParams(), VehicleParams(cg_height=0.6)
    linear_flat = _run(flat, "linear")[0]
    linear_tall = _run(tall, "linear", scenario_params=flat)[0]
    np.testing.assert_allclose(linear_tall["yaw_rate"], linear_flat["yaw_rate"], rtol=0, atol=1e-12)
    assert not np.allclose(linear_tall["fz_front"], linear_flat["fz_front"])  # the loads did move
    _, load_flat = _run(flat, "linear_load")
    _, load_tall = _run(tall, "linear_load", scenario_params=flat)
    _, linear_m = _run(flat, "linear")
    assert load_flat["curvature_ratio"] == pytest.approx(linear_m["curvature_ratio"], rel=1e-9)
    assert load_tall["curvature_ratio"] > load_flat["curvature_ratio"] + 0.2
    assert load_tall["sideslip_change"] < load_flat["sideslip_change"]


def test_a_car_with_its_magic_formula_and_cg_height_tucks_in():
    """CommonRoad's BMW 320i (its Magic Formula, its sprung-mass CG height 0.614 m):
    without the CG height its near-neutral path holds (curvature ratio about 1),
    with it the car turns in hard under 4 m/s^2 of braking."""
    bmw = preset("bmw_320i")
    assert bmw.cg_height == pytest.approx(0.61373004, rel=1e-12)  # the preset carries h_s
    _, flat = _run(bmw.replace(cg_height=0.0), "magic_formula")
    _, tall = _run(bmw, "magic_formula")
    assert flat["curvature_ratio"] == pytest.approx(1.0, abs=0.05)
    assert tall["curvature_ratio"] > 1.5 and tall["yaw_rate_ratio"] > 1.0


def test_metrics_of_a_trajectory_of_known_form():
    """A made-up run: steady r0, ay0, V0 before the onset, then V falls at 3 m/s^2 and
    r and ay follow known lines: every figure is its closed form."""
    t = np.arange(0.0, 8.0 + 1e-9, 0.05)
    after = np.clip(t - 5.0, 0.0, None)
    vx = 20.0 - 3.0 * after
    yaw_rate = 0.25 + 0.02 * after
    ay = 5.0 - 1.0 * after
    sideslip = -0.01 - 0.004 * after
    data = {"time": t, "vx": vx, "yaw_rate": yaw_rate, "ay": ay, "sideslip": sideslip}
    traj = _Trajectory(data)
    m = metrics.braking_in_turn_metrics(traj, 5.0)
    assert m["speed_initial"] == pytest.approx(20.0) and m["speed_after"] == pytest.approx(17.0)
    assert m["deceleration"] == pytest.approx(3.0)
    assert m["yaw_rate_ratio"] == pytest.approx(0.27 / 0.25)
    assert m["lateral_acceleration_ratio"] == pytest.approx(4.0 / 5.0)
    assert m["curvature_ratio"] == pytest.approx((0.27 / 17.0) / (0.25 / 20.0))
    assert m["sideslip_change"] == pytest.approx(-0.004)
    with pytest.raises(ValueError, match="must cover"):
        metrics.braking_in_turn_metrics(traj, 7.5)


class _Trajectory:
    def __init__(self, data):
        self._data = data

    def __getitem__(self, key):
        return self._data[key]


def test_speed_hold_hands_over_only_with_until():
    """until: the controller drives its channel before that time and not after, is
    validated, and survives the scenario's JSON round trip."""
    hold = SpeedHold(20.0, until=3.0)
    assert hold.active(2.95) and not hold.active(3.0)
    assert SpeedHold(20.0).active(1e9)
    with pytest.raises(ValueError, match="until"):
        SpeedHold(20.0, until=-1.0)
    scenario = iso7975_braking_in_turn()
    assert Scenario.from_dict(scenario.to_dict()) == scenario
    assert scenario.input_peak("torque_front") >= abs(scenario.inputs[0]["torque_front"].peak)
