"""Baseline controllers and the evaluation in ``agents/``: lane holding on both tire
models, the LQR design (stability, feed-forward), the speed loop, deterministic
evaluation, and a tiny saved PPO agent evaluated end to end."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import bicycle_env  # noqa: F401  (registers the ids)
from agents import evaluate as ev
from agents.controllers import (
    BaselineDriver,
    LQRLaneKeeper,
    LQRWeights,
    PurePursuit,
    SpeedController,
    discretise_zoh,
    lateral_error_model,
    lqr_gain,
    steady_state_cornering,
)
from agents.plotting import plot_lap
from bicycle_env import VehicleParams

TIRES = ("linear", "nonlinear")
TRAIN_SEEDS = (0, 1, 2, 3, 4)
#: Bounds on a full 1000-step episode at 20 m/s. Measured per episode on seeds 0-4
#: and the held-out 10000-10019, both tires: RMS lateral error at most 0.029 m (LQR)
#: and 0.042 m (pure pursuit), most of it the recovery from the random start offset
#: (up to 0.3 m); 0.075 m leaves ~1.8x margin on the worst road. The max cannot be
#: below the start offset; tracking adds at most ~0.03 m (pure pursuit's overshoot),
#: so 0.4 m (a ninth of the 1.8 m half lane) flags any real departure.
MAX_RMS_LATERAL_ERROR = 0.075
MAX_ABS_LATERAL_ERROR = 0.4
#: After the first 5 s (start transient gone), max |lateral error| [m]: measured
#: at most 0.010 (LQR) and 0.034 (pure pursuit) on those roads; about 2x margin.
SETTLE_STEPS = 100
MAX_SETTLED_LATERAL_ERROR = {"lqr": 0.02, "pure_pursuit": 0.06}
#: Heading error bound [rad]: measured at most 0.011 RMS per episode.
MAX_RMS_HEADING_ERROR = 0.02
EPISODE_STEPS = bicycle_env.MAX_EPISODE_STEPS


@pytest.fixture(scope="module")
def params():
    return VehicleParams()


# --- lane holding ---------------------------------------------------------------

@pytest.mark.parametrize("tire", TIRES)
@pytest.mark.parametrize("lateral", ev.BASELINES)
def test_baselines_hold_the_lane_on_both_tire_models(tire, lateral):
    result = ev.evaluate(lateral, seeds=TRAIN_SEEDS, tire=tire, keep_trajectories=True)
    assert result["tire"] == tire
    for episode in result["episodes"]:
        settled = episode["trajectory"]["lateral_error"][SETTLE_STEPS + 1:]
        assert np.max(np.abs(settled)) < MAX_SETTLED_LATERAL_ERROR[lateral], episode["seed"]
        assert episode["completed"], episode
        assert episode["termination_reason"] == ev.TIME_LIMIT
        assert episode["steps"] == EPISODE_STEPS
        assert episode["rms_lateral_error"] < MAX_RMS_LATERAL_ERROR, episode
        assert episode["max_lateral_error"] < MAX_ABS_LATERAL_ERROR, episode
        assert episode["rms_heading_error"] < MAX_RMS_HEADING_ERROR, episode
    assert result["summary"]["completion_rate"] == 1.0


def test_actions_are_float32_in_the_box():
    env = gym.make("BicyclePlanarNonlinear-v0")
    drivers = [BaselineDriver.from_env(env, name) for name in ev.BASELINES]
    drivers += [LQRLaneKeeper.from_env(env), PurePursuit.from_env(env), SpeedController.from_env(env)]
    # A start far off the centreline and slow saturates both channels.
    obs, info = env.reset(seed=3, options={"state": {"vx": 5.0, "y": 1.5, "yaw": 0.3}})
    for driver in drivers:
        driver.reset()
        action = driver.act(obs, info)
        assert action.dtype == np.float32 and action.shape == (2,)
        assert np.all(np.abs(action) <= 1.0)
        assert np.array_equal(driver(obs, info), action)


# --- LQR design -------------------------------------------------------------------

def test_lqr_closed_loop_is_stable_from_5_to_35_m_per_s(params):
    keeper = LQRLaneKeeper(params, dt=0.05, max_steer=0.3)
    # Grid speeds and speeds between them (the scheduled gain is interpolated).
    for vx in np.arange(5.0, 35.01, 0.5) + 0.25:
        A, B, _ = lateral_error_model(params, vx)
        Ad, Bd = discretise_zoh(A, B, 0.05)
        for K in (lqr_gain(params, vx, 0.05), keeper.gain(vx)):
            radius = np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K[None, :])))
            assert radius < 1.0, (vx, radius)
        # The interpolated gain is close to the exact one (a 1 m/s grid suffices).
        assert np.allclose(keeper.gain(vx), lqr_gain(params, vx, 0.05), rtol=0.02)


def test_lqr_gain_signs_steer_back_toward_the_centreline(params):
    # Left of the centreline or pointing left must steer right (delta = -K x < 0).
    K = lqr_gain(params, 20.0, 0.05)
    assert K[0] > 0 and K[2] > 0


def test_zoh_discretisation_matches_scipy(params):
    from scipy.signal import cont2discrete

    A, B, _ = lateral_error_model(params, 20.0)
    Ad, Bd = discretise_zoh(A, B, 0.05)
    ref_A, ref_B, *_ = cont2discrete((A, B[:, None], np.eye(4), np.zeros((4, 1))), 0.05, method="zoh")
    assert np.allclose(Ad, ref_A, rtol=1e-10, atol=1e-12)
    assert np.allclose(Bd, ref_B, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("vx", [5.0, 20.0, 35.0])
def test_steady_state_feedforward_solves_the_error_model(params, vx):
    kappa = 1.0 / 150.0
    steer, heading = steady_state_cornering(params, vx, kappa)
    A, B, E = lateral_error_model(params, vx)
    x = np.array([0.0, 0.0, heading, 0.0])
    assert np.allclose(A @ x + B * steer + E * vx * kappa, 0.0, atol=1e-12)
    # Gillespie: delta = L / R + K_us a_y / g.
    expected = params.wheelbase * kappa + params.understeer_gradient * vx**2 * kappa / bicycle_env.GRAVITY
    assert steer == pytest.approx(expected, rel=1e-12)


def _settled_circle_error(feedforward: str) -> np.ndarray:
    env = gym.make("BicyclePlanar-v0", road="circle", circle_radius=150.0)
    driver = BaselineDriver(LQRLaneKeeper.from_env(env, feedforward=feedforward),
                            SpeedController.from_env(env))
    obs, info = env.reset(seed=0)
    driver.reset()
    errors = []
    for _ in range(600):
        obs, _, terminated, truncated, info = env.step(driver.act(obs, info))
        assert not terminated
        errors.append(info["lateral_error"])
    return np.array(errors[300:])    # after 15 s: settled


def test_feedforward_holds_a_circle_with_near_zero_lateral_error():
    # Measured: 0.65 mm (linear tires, 20 m/s, R = 150 m); the rest is the Frenet and
    # trigonometric terms the linear model leaves out.
    assert np.max(np.abs(_settled_circle_error("full"))) < 0.005
    # Without eq. 3.12's k3 e2_ss term the feedback holds an offset of k3 e2_ss / k1
    # (about 8 cm outside the bend at 20 m/s), which shows the term is the right one.
    offset = _settled_circle_error("steer")
    assert 0.05 < -np.mean(offset) < 0.12


def test_speed_controller_reaches_the_target_without_windup():
    env = gym.make("BicyclePlanar-v0", road="straight")
    driver = BaselineDriver.from_env(env)
    for start in (15.0, 25.0):
        obs, info = env.reset(seed=0, options={"state": {"vx": start}})
        driver.reset()
        speeds = []
        for _ in range(400):
            obs, _, _, _, info = env.step(driver.act(obs, info))
            speeds.append(info["vx"])
        speeds = np.array(speeds)
        # Measured: 0.2 m/s overshoot after the 5 m/s step (torque saturated for
        # ~2 s), settled to < 0.01 m/s after 10 s.
        assert np.max(np.abs(speeds - 20.0)[200:]) < 0.05
        overshoot = np.max(speeds) - 20.0 if start < 20.0 else 20.0 - np.min(speeds)
        assert overshoot < 0.5


# --- input validation --------------------------------------------------------------

def test_bad_inputs_raise_value_error(params):
    with pytest.raises(ValueError, match="steer"):
        LQRWeights(steer=0.0)
    with pytest.raises(ValueError, match="feedforward"):
        LQRLaneKeeper(params, 0.05, 0.3, feedforward="maybe")
    with pytest.raises(ValueError, match="preview_time"):
        LQRLaneKeeper(params, 0.05, 0.3, preview_time=0.2)        # needs a road
    with pytest.raises(ValueError, match="dt"):
        SpeedController(params, -0.05, 2500.0, 20.0)
    with pytest.raises(ValueError, match="info keys"):
        LQRLaneKeeper(params, 0.05, 0.3).act(None, {"vx": 20.0})
    with pytest.raises(ValueError, match="lateral"):
        BaselineDriver.from_env(gym.make("BicyclePlanar-v0"), lateral="stanley")
    with pytest.raises(ValueError, match="tire"):
        ev.evaluate("lqr", seeds=[0], tire="soft")
    with pytest.raises(ValueError, match="seeds"):
        ev.evaluate("lqr", seeds=[])
    with pytest.raises(ValueError, match="baseline"):
        ev.evaluate("pid", seeds=[0])
    with pytest.raises(ValueError, match="exactly one"):
        ev.evaluate(seeds=[0])
    with pytest.raises(ValueError, match="shape"):
        ev.evaluate(lambda obs, info: np.zeros(3), seeds=[0])


# --- evaluation --------------------------------------------------------------------

def test_evaluation_is_deterministic_under_a_seed(tmp_path):
    seeds = ev.HELD_OUT_SEEDS[:2]
    documents = []
    for run in range(2):
        results = ev.compare({"lqr": "lqr", "pure_pursuit": "pure_pursuit"}, seeds=seeds,
                             tire="nonlinear")
        path = ev.write_json(results, tmp_path / f"run{run}.json", seeds=list(seeds))
        documents.append(path.read_bytes())
    assert documents[0] == documents[1]
    loaded = json.loads(documents[0])
    assert set(loaded["agents"]) == {"lqr", "pure_pursuit"}
    assert [e["seed"] for e in loaded["agents"]["lqr"]["episodes"]] == list(seeds)


def test_metrics_of_a_known_policy():
    # Wheels straight, no torque, on the straight road: no steering change at all,
    # and the speed error is the start offset (no drag on a straight).
    result = ev.evaluate(lambda obs, info: np.zeros(2, np.float32), seeds=[5],
                         env_kwargs={"road": "straight"})
    episode = result["episodes"][0]
    assert episode["rms_steer_change"] == 0.0 and episode["rms_steer_rate"] == 0.0
    env = gym.make("BicyclePlanar-v0", road="straight")
    _, info = env.reset(seed=5)
    assert episode["rms_speed_error"] == pytest.approx(abs(info["vx"] - 20.0), rel=1e-6)
    summary = result["summary"]
    assert summary["rms_lateral_error"] == pytest.approx(episode["rms_lateral_error"])
    assert "lqr" not in ev.format_table({"agent": result})
    assert ev.format_table({"agent": result}, markdown=True).startswith("| agent |")


def test_plot_lap_writes_a_figure(tmp_path):
    results = ev.compare({"lqr": "lqr", "pp": "pure_pursuit"}, seeds=[7], keep_trajectories=True)
    episode = results["lqr"]["episodes"][0]
    path = plot_lap(episode["road"], {"lqr": episode["trajectory"]}, tmp_path / "lap.png")
    assert path.stat().st_size > 0
    assert ev.plot_first_lap(results, tmp_path / "both.png").stat().st_size > 0
    with pytest.raises(ValueError, match="keep_trajectories"):
        ev.plot_first_lap(ev.compare({"lqr": "lqr"}, seeds=[7]), tmp_path / "none.png")
    with pytest.raises(ValueError, match="lacks"):
        plot_lap(episode["road"], {"bad": {"x": [0.0]}}, tmp_path / "bad.png")


def test_lines_along_s_break_at_a_closed_roads_lap_line(tmp_path):
    """A lap that starts just before the line and crosses it: the panels along s get
    a gap where s falls back to 0, not a line across the whole lap."""
    from agents.plotting import _broken_at_wraps
    from bicycle_env import Road

    s = np.array([5.0, 6.0, 7.0, 0.5, 1.5, 2.5])
    broken_s, broken_e = _broken_at_wraps(s, np.arange(6.0))
    assert np.isnan(broken_s[3]) and np.isnan(broken_e[3]) and len(broken_s) == 7
    np.testing.assert_array_equal(broken_s[~np.isnan(broken_s)], s)
    assert all(len(c) == len(s) for c in _broken_at_wraps(np.arange(6.0), np.arange(6.0)))
    road = Road.circle(100.0, 2 * np.pi * 100.0, closed=True)
    along = np.mod(np.linspace(road.length - 20.0, road.length + 20.0, 41), road.length)
    poses = np.array([road.from_frenet(float(at), 0.0, 0.0) for at in along])
    trajectory = {"s": along, "lateral_error": np.zeros(41), "vx": np.full(41, 20.0),
                  "x": poses[:, 0], "y": poses[:, 1]}
    assert plot_lap(road, {"lqr": trajectory}, tmp_path / "wrap.png", speed=True).stat().st_size > 0


def test_tiny_ppo_agent_is_saved_loaded_and_evaluated_end_to_end(tmp_path):
    torch = pytest.importorskip("torch")
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("BicyclePlanar-v0")]), norm_reward=False)
    model = sb3.PPO("MlpPolicy", venv, n_steps=256, batch_size=64, seed=0, device="cpu")
    # A logger of its own: SB3's default makes an empty SB3-<date> folder in the temp folder.
    model.set_logger(configure(str(tmp_path / "sb3-log"), []))
    model.learn(2048)
    model.save(tmp_path / ev.MODEL_FILE)
    venv.save(str(tmp_path / ev.VECNORMALIZE_FILE))

    # The loaded policy sees the env's observation normalised by the saved statistics.
    policy = ev.PPOPolicy.load(tmp_path, "BicyclePlanar-v0")
    obs, info = gym.make("BicyclePlanar-v0").reset(seed=1)
    expected = np.clip((obs - venv.obs_rms.mean) / np.sqrt(venv.obs_rms.var + venv.epsilon),
                       -venv.clip_obs, venv.clip_obs)
    assert np.allclose(policy.normalise(obs), expected, atol=1e-6)
    action, _ = model.predict(expected.astype(np.float32), deterministic=True)
    assert np.allclose(policy(obs, info), np.clip(action, -1.0, 1.0), atol=1e-6)

    assert ev.main([str(tmp_path), "--tire", "nonlinear", "--episodes", "2"]) == 0
    document = json.loads((tmp_path / "eval_nonlinear.json").read_text())
    assert set(document["agents"]) == {ev.PPO_NAME, *ev.BASELINES}
    assert document["tire"] == "nonlinear"
    ppo = document["agents"][ev.PPO_NAME]
    assert ppo["env_id"] == "BicyclePlanarNonlinear-v0" and len(ppo["episodes"]) == 2
    for key in ("completion_rate", "rms_lateral_error", "max_lateral_error", "rms_heading_error",
                "rms_speed_error", "rms_steer_change", "mean_return"):
        assert math.isfinite(ppo["summary"][key])
    for image in ("frames_nonlinear.png", "lap_nonlinear.png"):
        assert (tmp_path / image).stat().st_size > 0
