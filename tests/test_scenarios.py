"""Scenarios as data, the runner and the ScenarioReplay wrapper.

Expectations come from the schedules' definitions, closed forms (straight-line
acceleration, the steady-state gains of physics.md) and the standards' timing, never
from the package's own output.
"""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env import BicyclePlanarEnv, VehicleParams
from bicycle_env.studies.driver import PathFollower, SpeedHold
from bicycle_env.studies.catalogue import (
    SCENARIOS,
    TIRE_CURVES_3_1,
    Scenario,
    Schedule,
    Trajectory,
    env_limits,
    exact_limit,
    make_scenario,
    run_scenario,
    sine_with_dwell_steer,
)
from bicycle_env.studies.wrappers import ScenarioReplay

G = 9.81
REPORT_VEHICLE = VehicleParams()
K_US = 0.0904673  # rad/g, physics.md
L = 3.02


def _gacc_ss(v):
    return v * v / (G * L + K_US * v * v)


# --- schedules ------------------------------------------------------------------

def test_schedule_step_is_right_continuous_and_holds_beyond_the_ends():
    s = Schedule.step(0.1, at=1.0)
    assert s(0.999999) == 0.0
    assert s(1.0) == 0.1
    assert s(-5.0) == 0.0 and s(50.0) == 0.1


def test_schedule_interpolates_linearly_between_breakpoints():
    s = Schedule((0.0, 2.0, 4.0), (0.0, 1.0, -1.0))
    np.testing.assert_allclose(s(np.array([0.5, 1.0, 3.0, 3.5])), [0.25, 0.5, 0.0, -0.5])
    assert s.peak == 1.0


@pytest.mark.parametrize("times, values", [
    ((0.0, 1.0, 0.5), (0, 0, 0)),          # decreasing
    ((1.0, 1.0, 1.0), (0, 1, 2)),          # three at one instant
    ((0.0, float("nan")), (0, 1)),
    ((0.0, 1.0), (0.0,)),
    ((), ()),
])
def test_schedule_rejects_bad_breakpoints(times, values):
    with pytest.raises(ValueError):
        Schedule(times, values)


def test_sine_with_dwell_steer_follows_fmvss126_timing():
    a, start, f, dwell = 0.1, 0.5, 0.7, 0.5
    s = sine_with_dwell_steer(a, start=start, frequency=f, dwell=dwell)
    period = 1.0 / f
    assert s(start) == pytest.approx(0.0, abs=1e-12)
    assert s(start + 0.25 * period) == pytest.approx(a, rel=1e-4)       # first peak
    assert s(start + 0.5 * period) == pytest.approx(0.0, abs=1e-4)      # sign change
    for t in np.linspace(start + 0.75 * period, start + 0.75 * period + dwell, 7):
        assert s(t) == pytest.approx(-a, rel=1e-4)                     # the dwell
    assert s(start + period + dwell) == pytest.approx(0.0, abs=1e-12)    # completion of steer
    assert s(start + period + dwell + 1.0) == 0.0


# --- scenarios as data ---------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_catalogue_scenarios_are_documented_and_round_trip_through_json(name):
    sc = make_scenario(name)
    assert sc.notes and sc.reference and sc.description
    back = Scenario.from_dict(json.loads(sc.to_json()))
    assert back == sc and hash(back) == hash(sc)
    assert name.split("_")[0] in sc.describe()


def test_understeer_pairs_are_two_vehicles_at_the_reports_inputs():
    for name, torque in (("understeer_pair_1_2", 100.0), ("understeer_pair_3_3", 32.0)):
        sc = make_scenario(name)
        assert sc.n_vehicles == 2
        assert [v["steer"](1.0) for v in sc.inputs] == [0.09, 0.10]
        assert [v["torque_front"](1.0) for v in sc.inputs] == [torque, torque]


def test_steer_sweep_spans_the_reports_range_with_2200_nm():
    sc = make_scenario("steer_sweep")
    steer = sc.inputs[0]["steer"]
    assert steer(0.0) == -0.2 and steer(sc.duration) == 0.2
    assert sc.inputs[0]["torque_front"](3.0) == 2200.0


def test_tire_sweep_curves_match_closed_forms():
    curves = TIRE_CURVES_3_1.evaluate(REPORT_VEHICLE)
    fzf = REPORT_VEHICLE.b * REPORT_VEHICLE.mass * G / L
    alpha = curves["slip"]
    np.testing.assert_allclose(curves["linear_front"], 76666.0 * alpha)
    # B = 2: exactly C alpha / (1 + (C alpha / (2 mu Fz))^2), peak mu Fz (physics.md).
    c = 76666.0 * alpha
    np.testing.assert_allclose(curves["nonlinear_front"], c / (1.0 + (c / (2.0 * fzf)) ** 2), rtol=1e-12)
    assert np.max(curves["nonlinear_front"]) == pytest.approx(fzf, rel=1e-4)


@pytest.mark.parametrize("bad", [
    dict(inputs=({"steering": Schedule.constant(0.1)},)),
    dict(inputs=({"steer": Schedule.constant(1.6)},)),
    dict(inputs=({"steer": Schedule.constant(0.1)},), controllers={"steer": PathFollower()},
         road="double_lane_change"),
    dict(controllers={"steer": PathFollower()}),                  # no road
    dict(controllers={"torque_rear": SpeedHold(20.0)}),
    # a schedule beside a controller that never hands the channel over
    dict(inputs=({"torque_front": Schedule.constant(-500.0)},), controllers={"torque_front": SpeedHold(20.0)}),
    dict(initial_state={"speed": 20.0}),
    dict(duration=-1.0),
    dict(inputs=()),
])
def test_scenario_rejects_bad_definitions(bad):
    kwargs = dict(name="x", description="x", duration=1.0)
    kwargs.update(bad)
    with pytest.raises(ValueError):
        Scenario(**kwargs)


def test_exact_limits_are_powers_of_two_below_pi_over_2():
    assert exact_limit(0.09) == 0.125
    assert exact_limit(2200.0) == 4096.0
    assert exact_limit(0.0) == 1.0
    assert exact_limit(1.2, below=math.pi / 2) == 1.2  # 2 would exceed pi/2
    limits = env_limits(make_scenario("steer_sweep"))
    assert limits["max_steer"] == 0.25 and limits["max_torque"] == 4096.0


# --- the runner ------------------------------------------------------------------

def test_runner_applies_the_schedule_exactly_at_period_midpoints():
    sc = make_scenario("steer_sweep")
    traj = run_scenario(sc)
    k = np.arange(sc.n_steps)
    expected = sc.inputs[0]["steer"](k * sc.dt + 0.5 * sc.dt)  # t_k + dt/2
    # Bit-exact: command = input / 2^k and the env's command * 2^k round-trip exactly.
    assert np.array_equal(traj["steer"][1:], expected)
    assert np.all(traj["torque_front"][1:] == 2200.0)
    assert traj["steer"][0] == 0.0  # row 0 is the reset state, before any input
    assert len(traj) == sc.n_steps + 1
    np.testing.assert_allclose(traj.time, np.arange(sc.n_steps + 1) * sc.dt)


def test_straight_line_acceleration_matches_closed_form():
    # No steer: Vx(t) = V0 + Qf / (Rfe m) t exactly, Vy = r = 0.
    torque, v0 = 500.0, 10.0
    sc = Scenario(name="accel", description="straight", duration=3.0, initial_state={"vx": v0},
                  inputs=({"torque_front": Schedule.constant(torque)},))
    traj = run_scenario(sc)
    np.testing.assert_allclose(traj["vx"], v0 + torque / (0.32 * 3090.0) * traj.time, rtol=1e-12)
    np.testing.assert_allclose(traj["x"], v0 * traj.time + 0.5 * torque / (0.32 * 3090.0) * traj.time**2,
                               rtol=1e-10)
    assert np.all(traj["vy"] == 0.0) and np.all(traj["yaw_rate"] == 0.0)


def test_pair_runs_two_vehicles_in_lockstep():
    t1, t2 = run_scenario(make_scenario("understeer_pair_3_3").replace(duration=1.0))
    assert np.array_equal(t1.time, t2.time)
    assert np.all(t1["steer"][1:] == 0.09) and np.all(t2["steer"][1:] == 0.10)
    assert t2["yaw_rate"][-1] > t1["yaw_rate"][-1] > 0


@pytest.mark.parametrize("v", [10.0, 20.0, 30.0])
def test_steady_state_yaw_rate_gain_matches_closed_form(v):
    # physics.md: r/delta = V / (L + K_us V^2 / g) = 2.537 / 2.981 / 2.650 1/s. A small
    # steer keeps the model's second-order terms (cos delta, Fx sin delta) below 1e-3.
    sc = make_scenario("iso7401_step_steer", speed=v, lateral_acceleration=0.3)
    traj = run_scenario(sc)
    gain = traj["yaw_rate"][-1] / traj["steer"][-1]
    assert gain == pytest.approx(v / (L + K_US * v * v / G), rel=1e-3)
    assert {10.0: 2.537, 20.0: 2.981, 30.0: 2.650}[v] == pytest.approx(gain, abs=2e-3)
    assert traj["vx"][-1] == pytest.approx(v, rel=1e-4)  # the SpeedHold driver holds it


def test_trajectory_to_dict_has_time_and_every_info_quantity():
    traj = run_scenario(make_scenario("lateral_acceleration_gain").replace(duration=0.2))
    d = traj.to_dict()
    for key in ("time", "vx", "vy", "yaw_rate", "yaw", "x", "y", "ay", "alpha_front", "alpha_rear",
                "fy_front", "fy_rear", "steer", "torque_front", "torque_rear", "steer_rear",
                "lateral_error", "heading_error", "curvature", "target_speed", "s", "speed_along_road"):
        assert key in d and d[key].shape == traj.time.shape
    with pytest.raises(KeyError):
        traj["no_such_key"]


# --- closed loop -------------------------------------------------------------------

@pytest.mark.parametrize("tire", ["linear", "nonlinear"])
def test_double_lane_change_follower_completes_the_course(tire):
    sc = make_scenario("iso3888_double_lane_change")
    traj = run_scenario(sc, tire=tire)
    assert traj.termination_reason == ""
    assert traj["x"][-1] > 110.0
    # The course's offset lane: the car must be 3.5 m to the left there.
    offset_lane = (traj["x"] > 50.0) & (traj["x"] < 65.0)
    np.testing.assert_allclose(traj["y"][offset_lane], 3.5, atol=0.2)
    assert np.max(np.abs(traj["lateral_error"])) < 0.3
    np.testing.assert_allclose(traj["vx"], sc.initial_speed, rtol=0.02)


def test_run_stops_when_the_env_terminates():
    # 30 m/s through the course needs over 2 g: the nonlinear vehicle leaves the lane.
    traj = run_scenario(make_scenario("iso3888_double_lane_change", speed=30.0), tire="nonlinear")
    assert traj.termination_reason in ("off_lane", "spin_out")
    assert traj.time[-1] < 110.0 / 30.0 + 1.0


# --- the replay wrapper ------------------------------------------------------------

def test_replay_drives_a_registered_env_and_ignores_the_agent():
    sc = make_scenario("lateral_acceleration_gain").replace(duration=1.0)
    runs = []
    for action in (None, "random"):
        with pytest.warns(UserWarning, match="dt"):  # the registered env steps at 0.05 s
            env = ScenarioReplay(gym.make("BicyclePlanar-v0", road=None), sc)
        env.reset(seed=0)
        done = False
        while not done:
            a = env.action_space.sample() if action == "random" else None
            _, _, term, trunc, _ = env.step(a)
            done = term or trunc
        runs.append(env.trajectory())
        env.close()
    np.testing.assert_array_equal(runs[0]["yaw_rate"], runs[1]["yaw_rate"])
    np.testing.assert_allclose(runs[0]["steer"][1:], 0.09, rtol=1e-15)
    np.testing.assert_allclose(runs[0]["torque_front"][1:], 32.0, rtol=1e-15)
    assert len(runs[0]) == round(sc.duration / 0.05) + 1  # the schedule on the env's own grid


def test_replay_rejects_envs_that_cannot_apply_the_schedule():
    rear = Scenario(name="rear", description="rear steer", duration=1.0,
                    inputs=({"steer_rear": Schedule.constant(0.02)},))
    with pytest.raises(ValueError, match="full_inputs"):
        ScenarioReplay(BicyclePlanarEnv(road=None), rear)
    big = make_scenario("steer_sweep")  # 0.2 rad, 2200 N m
    with pytest.raises(ValueError, match="max_steer"):
        ScenarioReplay(BicyclePlanarEnv(road=None, max_steer=0.1, max_torque=2500.0), big)
    with pytest.raises(ValueError, match="road"):
        ScenarioReplay(BicyclePlanarEnv(road=None), make_scenario("iso3888_double_lane_change"))
    with pytest.raises(RuntimeError):
        ScenarioReplay(BicyclePlanarEnv(road=None, dt=0.01),
                       make_scenario("lateral_acceleration_gain")).step(None)


def test_trajectory_from_infos_keeps_numeric_keys_only():
    infos = [{"vx": 1.0, "termination_reason": ""}, {"vx": 2.0, "termination_reason": "off_lane"}]
    traj = Trajectory.from_infos(infos, dt=0.1)
    assert list(traj.data) == ["vx"] and traj.termination_reason == "off_lane"
    np.testing.assert_allclose(traj.time, [0.0, 0.1])
