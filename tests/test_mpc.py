"""The MPC lane keeper: the LQR where no constraint binds, its limits, lane keeping
on generated and real roads; the road-speed controller; the real-roads evaluation."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("osqp")

from agents.controllers import BaselineDriver, LQRLaneKeeper, SpeedController, lqr_gain
from agents.evaluate import run_episode
from agents.mpc import DEFAULT_WEIGHTS, MPCLaneKeeper
from agents.real_roads import SPEED_LIMITS, drive
from agents.road_speed import ProfileSpeedController, RoadSpeed
from bicycle_env import TERMINATION_REASONS, BicyclePlanarEnv, Road, VehicleParams

DATA = Path(__file__).resolve().parents[1] / "bicycle_env" / "data"
PARAMS = VehicleParams()
DT = 0.05


def straight_info(vx, x, steer=0.0):
    """An info dict on a straight with error state x = [e1, e1', e2, e2'] (vy from e1')."""
    e1, e1_dot, e2, e2_dot = x
    # On a straight e1' = vx sin e2 + vy cos e2 and e2' = r.
    vy = (e1_dot - vx * math.sin(e2)) / math.cos(e2)
    return {"vx": vx, "vy": vy, "yaw_rate": e2_dot, "lateral_error": e1, "heading_error": e2,
            "curvature": 0.0, "s": 50.0, "steer": steer}


@pytest.mark.parametrize("vx", [8.0, 20.0, 31.0])
def test_without_active_constraints_the_first_move_is_the_lqr(vx):
    # The terminal cost is the Riccati solution, so the unconstrained finite-horizon
    # optimum's first move is the infinite-horizon LQR's: delta = -K x.
    road = Road.straight(2000.0)
    keeper = MPCLaneKeeper(PARAMS, DT, 0.3, lambda: road, max_steer_rate=100.0)
    gain = lqr_gain(PARAMS, vx, DT, DEFAULT_WEIGHTS)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.normal(0.0, [0.1, 0.05, 0.01, 0.02])
        steer = keeper.steer_angle(None, straight_info(vx, x))
        assert abs(steer) < 0.3
        assert steer == pytest.approx(-gain @ x, abs=2e-6)


def test_on_a_straight_with_an_offset_it_drives_as_the_lqr():
    # Closed loop in the env, 20 m/s held, 0.3 m offset: the same weights give the
    # same trajectory (the LQR interpolates its gains between 1 m/s grid speeds, the
    # MPC takes the nearest band: both are at 20 m/s here).
    errors = {}
    for name in ("mpc", "lqr"):
        env = BicyclePlanarEnv(road="straight")
        lateral = (MPCLaneKeeper.from_env(env, max_steer_rate=100.0) if name == "mpc"
                   else LQRLaneKeeper.from_env(env, weights=DEFAULT_WEIGHTS))
        driver = BaselineDriver(lateral, SpeedController.from_env(env))
        obs, info = env.reset(seed=0, options={"state": {"vx": 20.0, "y": 0.3}})
        trace = [info["lateral_error"]]
        for _ in range(100):
            obs, _, terminated, _, info = env.step(driver.act(obs, info))
            trace.append(info["lateral_error"])
            assert not terminated
        errors[name] = np.array(trace)
    assert errors["lqr"][0] == pytest.approx(0.3)
    assert abs(errors["lqr"][-1]) < 0.01           # it settled
    np.testing.assert_allclose(errors["mpc"], errors["lqr"], atol=1e-4)


def test_steer_and_steer_rate_limits_hold_and_bind():
    # A curvature step (the circle starts on its arc) from straight ahead, with a
    # 1 m offset, asks for more steer and steer rate than allowed.
    max_steer, max_rate = 0.12, 0.4
    env = BicyclePlanarEnv(road=Road.circle(40.0, 600.0, lane_width=6.0), max_steer=max_steer,
                           target_speed=12.0)
    keeper = MPCLaneKeeper.from_env(env, max_steer_rate=max_rate)
    driver = BaselineDriver(keeper, SpeedController.from_env(env))
    obs, info = env.reset(seed=0, options={"state": {"vx": 12.0, "y": -1.0}})
    steers = [info["steer"]]
    for _ in range(300):
        obs, _, terminated, truncated, info = env.step(driver.act(obs, info))
        steers.append(info["steer"])
        if terminated or truncated:
            break
    steers = np.array(steers)
    rates = np.abs(np.diff(steers)) / DT
    # The env's action is float32: a command is rounded to max_steer * 2^-24.
    rounding = max_steer * float(np.finfo(np.float32).eps)
    assert np.max(np.abs(steers)) <= max_steer + rounding
    assert np.max(rates) <= max_rate + 2 * rounding / DT
    assert np.sum(rates > 0.99 * max_rate) >= 3           # the rate limit bound
    assert np.sum(np.abs(steers) > 0.999 * max_steer) >= 1  # and so did the steer limit
    assert keeper.solve_failures == 0 and keeper.solves == len(steers) - 1


def test_it_keeps_the_lane_on_a_generated_road():
    env = BicyclePlanarEnv()   # a random road at 20 m/s, seeded
    driver = BaselineDriver(MPCLaneKeeper.from_env(env), SpeedController.from_env(env))
    episode = run_episode(env, driver, 10_000, keep_trajectory=True)
    settled = np.abs(episode["trajectory"]["lateral_error"][100:])
    assert episode["steps"] >= 1000 or episode["termination_reason"] == "road_end"
    assert settled.max() < 0.03


def test_it_keeps_the_lane_on_an_opendrive_map_at_the_road_speed():
    road = Road.from_opendrive(DATA / "opendrive" / "curves.xodr", 1, -1)
    env = BicyclePlanarEnv(road=road, target_speed=20.0)
    road_speed = RoadSpeed.from_env(env, SPEED_LIMITS)
    keeper = MPCLaneKeeper.from_env(env, road_speed=road_speed)
    driver = BaselineDriver(keeper, ProfileSpeedController.from_env(env, SPEED_LIMITS))
    obs, info = env.reset(seed=0)
    lateral, speed_error = [], []
    terminated = False
    while not terminated:
        obs, _, terminated, _, info = env.step(driver.act(obs, info))
        lateral.append(info["lateral_error"])
        speed_error.append(info["vx"] - float(road_speed.speed_at(info["s"])))
    assert TERMINATION_REASONS[info["termination_code"]] == "road_end"
    lateral = np.abs(np.array(lateral[100:]))
    assert lateral.max() < 0.02
    # The road's bends (100 m radius) slow it to 17 m/s: the speed controller follows.
    profile = road_speed.profile()
    assert profile.speed.min() == pytest.approx(math.sqrt(0.3 * 9.81 / 0.010156), rel=1e-3)
    assert np.max(np.abs(speed_error[100:])) < 1.5


def test_road_speed_recomputes_per_road_and_leads_the_vehicle():
    env = BicyclePlanarEnv()
    road_speed = RoadSpeed.from_env(env, SPEED_LIMITS)
    env.reset(seed=1)
    first = road_speed.profile()
    assert road_speed.profile() is first
    env.reset(seed=2)
    assert road_speed.profile() is not first
    controller = ProfileSpeedController(SpeedController.from_env(env), road_speed, lead_time=0.5)
    info = {"s": 100.0, "vx": 10.0}
    assert controller.target_speed(info) == pytest.approx(float(road_speed.speed_at(105.0)))


def test_the_horizon_looks_across_the_start_line_at_the_road_speed():
    # A closed road: a 100 m arc, then 100 m straight back to the start (a flag only:
    # the preview's wrapping is what is tested).
    road = Road(np.array([0.0, 100.0, 100.0, 200.0]), np.array([0.02, 0.02, 0.0, 0.0]), closed=True)
    road_speed = RoadSpeed(lambda: road, SPEED_LIMITS)
    keeper = MPCLaneKeeper(PARAMS, DT, 0.3, lambda: road, road_speed=road_speed, horizon=30)
    v, kappa = keeper.road_ahead({"s": 185.0, "vx": 18.0})
    stations = 185.0 + DT * np.concatenate(([0.0], np.cumsum(v[:-1])))
    assert v[0] == 18.0
    # Each step advances at the planned speed, which is the profile's at each station.
    np.testing.assert_allclose(v[1:], road_speed.speed_at(stations[1:]), rtol=1e-9)
    # Braking for the arc past the start line, on the profile's ramp down to its speed.
    assert v[-1] == pytest.approx(math.sqrt(0.3 * 9.81 / 0.02)) and v[1] > v[-1] + 1.0
    middle = stations + 0.5 * DT * v
    assert middle[-1] > 200.0
    np.testing.assert_allclose(kappa, np.where(np.mod(middle, 200.0) < 100.0, 0.02, 0.0))


def test_bad_arguments():
    road = Road.straight(100.0)
    with pytest.raises(ValueError, match="horizon"):
        MPCLaneKeeper(PARAMS, DT, 0.3, lambda: road, horizon=0)
    with pytest.raises(ValueError, match="max_steer_rate"):
        MPCLaneKeeper(PARAMS, DT, 0.3, lambda: road, max_steer_rate=-1.0)
    with pytest.raises(ValueError, match="road must be a callable"):
        MPCLaneKeeper(PARAMS, DT, 0.3, road)
    with pytest.raises(ValueError, match="road_speed"):
        MPCLaneKeeper(PARAMS, DT, 0.3, lambda: road, road_speed=SPEED_LIMITS)
    with pytest.raises(ValueError, match="speeds"):
        MPCLaneKeeper(PARAMS, DT, 0.3, lambda: road, speeds=(10.0, 5.0))
    keeper = MPCLaneKeeper(PARAMS, DT, 0.3, lambda: road)
    with pytest.raises(ValueError, match="info keys"):
        keeper.steer_angle(None, {"vx": 10.0})
    with pytest.raises(ValueError, match="lead_time"):
        ProfileSpeedController(SpeedController(PARAMS, DT, 2500.0, 20.0),
                               RoadSpeed(lambda: road, SPEED_LIMITS), lead_time=-1.0)


def test_the_evaluation_drives_a_closed_map_one_lap():
    road = Road.from_opendrive(DATA / "opendrive" / "circle_300m.xodr", 1, -1)
    row = drive("mpc", [0], "linear", {"road": road, "target_speed": 12.0, "max_episode_steps": 2000})
    assert row["completed"] == 1.0 and not row["failures"]
    # One lap of 310 m at the profile's 12 m/s (0.3 g on a 49 m radius).
    assert row["mean_speed"] == pytest.approx(math.sqrt(0.3 * 9.81 / 0.0203), rel=0.03)
    assert row["rms_lateral_error"] < 0.05 and row["ms_per_step"] > 0.0


def test_the_real_roads_command_prints_a_row_per_road_and_agent(monkeypatch, capsys):
    import agents.real_roads as real_roads

    road = Road.from_opendrive(DATA / "opendrive" / "circle_300m.xodr", 1, -1)
    monkeypatch.setattr(real_roads, "real_roads", lambda: [("circle", road)])
    assert real_roads.main(["--held-out", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    table = [line for line in out if line.startswith("| ") and "---" not in line]
    assert table[0].startswith("| road | agent | completed")
    assert [row.split(" | ")[:3] for row in table[1:]] == (
        [["| circle", agent, "100%"] for agent in real_roads.AGENTS]
        + [["| generated, seeds 10000-10000", agent, "100%"] for agent in real_roads.AGENTS])


def test_the_speed_lead_time_reaches_every_classical_agent(monkeypatch, tmp_path):
    """--speed-lead-time sets how far ahead the classical agents' speed controller reads
    the profile (1 s by default): on a road whose profile brakes and accelerates, each
    agent's run changes with it, and the JSON records it."""
    import agents.real_roads as real_roads

    road = Road.from_opendrive(DATA / "opendrive" / "curves.xodr", 1, -1)
    monkeypatch.setattr(real_roads, "real_roads", lambda: [("curves", road)])
    runs = {}
    for lead in ("0", "1", None):
        out = tmp_path / f"lead_{lead}.json"
        given = [] if lead is None else ["--speed-lead-time", lead]
        assert real_roads.main(["--held-out", "0", "--json", str(out), *given]) == 0
        report = json.loads(out.read_text())
        assert report["speed_lead_time"] == (1.0 if lead is None else float(lead))
        runs[lead] = {r["agent"]: r for r in report["rows"]}
    for agent in real_roads.AGENTS:
        assert runs[None][agent] == runs["1"][agent] | {"ms_per_step": runs[None][agent]["ms_per_step"]}
        assert runs["0"][agent]["mean_speed"] != runs["1"][agent]["mean_speed"], agent
    # the roads task's path (drive_roads) takes it too
    from_task = {lead: real_roads.drive_roads("lqr", [road], "linear", "lanes", None, speed_lead_time=lead)
                 for lead in (0.0, 1.0)}
    assert from_task[1.0]["mean_speed"] == runs["1"]["lqr"]["mean_speed"]
    assert from_task[0.0]["mean_speed"] == runs["0"]["lqr"]["mean_speed"]

