"""train.py end to end: a few thousand PPO steps train, save, reload, evaluate and
write the JSON and the lap plot."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

pytest.importorskip("stable_baselines3")


def test_short_training_run_end_to_end(tmp_path, capsys):
    import train

    out = tmp_path / "run"
    assert train.main(["--timesteps", "2048", "--n-envs", "2", "--eval-episodes", "2",
                       "--eval-every", "1024", "--out", str(out), "--no-progress"]) == 0
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "eval.json", "lap.png"):
        assert (out / name).is_file(), name
    config = json.loads((out / "config.json").read_text())
    assert config["env_id"] == "BicyclePlanar-v0" and config["args"]["timesteps"] == 2048
    report = json.loads((out / "eval.json").read_text())
    agents = report["agents"]
    assert {"ppo", "lqr", "pure_pursuit", "ppo on nonlinear (untrained)"} <= set(agents)
    for name, result in agents.items():
        assert len(result["episodes"]) == 2, name
        summary = result["summary"]
        assert 0.0 <= summary["completion_rate"] <= 1.0
        assert summary["rms_lateral_error"] >= 0.0
    # the baselines hold the lane; the table is printed
    assert agents["lqr"]["summary"]["completion_rate"] == 1.0
    assert "PPO / LQR RMS lateral error" in capsys.readouterr().out

    # the saved policy acts on plain gymnasium.make observations plus the statistics
    from agents.evaluate import PPOPolicy, evaluate

    policy = PPOPolicy.load(out, "BicyclePlanar-v0")
    again = evaluate(policy, env_id="BicyclePlanar-v0", seeds=[10_000, 10_001], name="ppo")
    assert again["summary"] == agents["ppo"]["summary"]


def test_bad_arguments_are_refused():
    import train

    with pytest.raises(SystemExit):
        train.parse_args(["--timesteps", "0"])
    with pytest.raises(SystemExit):
        train.parse_args(["--tire", "square"])
