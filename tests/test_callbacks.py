"""stable-baselines3 callbacks: real, finite Gacc and K_us in the logger of a short
PPO run, and a core package that imports without SB3."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.logger import KVWriter, Logger  # noqa: E402

from bicycle_env import BicyclePlanarEnv  # noqa: E402
from bicycle_env.studies.callbacks import HandlingMetricsCallback  # noqa: E402

K_US = 0.0904673  # rad/g, physics.md
HOLD_STEPS = 40      # the agent's command is held 2 s (at 0.05 s), long enough to settle
EPISODE_STEPS = 200


class HoldAction(gym.Wrapper):
    """Applies the agent's action only every ``hold`` steps and holds it in between, so
    a random policy drives steady corners as well as transients."""

    def __init__(self, env, hold):
        super().__init__(env)
        self.hold = hold
        self._k = 0
        self._action = None

    def reset(self, **kwargs):
        self._k = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        if self._k % self.hold == 0:
            self._action = np.asarray(action, dtype=np.float64)
        self._k += 1
        return self.env.step(self._action)


class Capture(KVWriter):
    """A logger output that keeps every dump."""

    def __init__(self):
        self.dumps = []

    def write(self, key_values, key_excluded, step=0):
        self.dumps.append(dict(key_values))

    def close(self):
        pass


def test_ppo_run_logs_finite_gacc_and_kus():
    torch.set_num_threads(1)
    env = gym.wrappers.TimeLimit(
        HoldAction(BicyclePlanarEnv(road=None, max_steer=0.05, max_torque=200.0), HOLD_STEPS),
        EPISODE_STEPS)
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    capture = Capture()
    model.set_logger(Logger(folder=None, output_formats=[capture]))
    callback = HandlingMetricsCallback()
    model.learn(total_timesteps=384, callback=callback)
    logged = [d for d in capture.dumps if "vehicle/kus" in d]
    assert len(logged) == 3  # one per rollout
    last = logged[-1]
    for key in ("vehicle/gacc", "vehicle/gacc_rhs", "vehicle/kus", "vehicle/kus_analytic",
                "vehicle/kus_samples", "vehicle/quasi_steady_fraction"):
        assert math.isfinite(last[key]), key
    assert last["vehicle/kus_analytic"] == pytest.approx(K_US, abs=1e-7)
    # The online estimate measures the vehicle: within 5 % of analytic from random driving.
    assert last["vehicle/kus"] == pytest.approx(K_US, rel=0.05)
    # Gacc at 20 m/s with small steer is near 6.08 (physics.md); LHS and RHS agree.
    assert last["vehicle/gacc"] == pytest.approx(last["vehicle/gacc_rhs"], rel=0.05)
    assert 4.0 < last["vehicle/gacc"] < 8.0
    assert 0.0 < last["vehicle/quasi_steady_fraction"] < 1.0
    assert callback.last_values["kus"] == last["vehicle/kus"]


def test_online_kus_ignores_transients():
    # Feed the callback's estimator a run whose steer changes every step (all transient):
    # it must not produce an estimate at all rather than a biased one.
    from bicycle_env.studies.metrics import HandlingEstimator

    env = BicyclePlanarEnv(road=None, max_steer=0.05)
    _, info = env.reset(seed=0)
    est = HandlingEstimator(env.dt, env.params)
    est.update(info)
    rng = np.random.default_rng(0)
    for _ in range(400):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, 2))
        est.update(info)
    assert est.fit.n < 10 and math.isnan(est.kus())


def test_core_package_imports_without_sb3_or_matplotlib():
    code = ("import sys, bicycle_env, bicycle_env.studies.catalogue, bicycle_env.studies.metrics, bicycle_env.studies.wrappers\n"
            "print('stable_baselines3' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]
