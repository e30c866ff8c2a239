"""agents.robustness: the grid is what it claims, its evaluations give the numbers
agents.evaluate computes on its own, and the command runs end to end."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import robustness as rb  # noqa: E402
from agents.evaluate import HELD_OUT_SEED_START, evaluate, run_episode, summarise  # noqa: E402
from bicycle_env.vehicle.params import GRAVITY, VehicleParams  # noqa: E402
from bicycle_env.vehicle.presets import PRESETS  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from readme_text import DOCS, table_after  # noqa: E402

#: The page that quotes the study.
ROBUSTNESS_PAGE = DOCS / "robustness.md"

ROOT = Path(__file__).resolve().parents[1]

METRICS = ("completed", "termination_reason", "steps", "return", "rms_lateral_error", "max_lateral_error",
           "rms_heading_error", "rms_speed_error", "rms_steer_change", "rms_steer_rate")


def test_the_grid_is_every_preset_mu_actuator_and_road():
    cells = rb.held_out_grid(10)
    assert len(cells) == len(set(cells)) == len(PRESETS) * 3 * 2 * 10 == 300
    assert len(PRESETS) >= 4
    assert {c.preset for c in cells} == set(PRESETS)
    assert {c.mu for c in cells} == {1.0, 0.6, 0.3}
    assert {c.actuators for c in cells} == {"ideal", "lagged"}
    assert {c.seed for c in cells} == set(range(HELD_OUT_SEED_START, HELD_OUT_SEED_START + 10))
    lagged = rb.GRID_ACTUATORS["lagged"]
    assert rb.GRID_ACTUATORS["ideal"].ideal
    assert lagged.steer_lag > 0 and math.isfinite(lagged.steer_rate_limit)
    # Each cell's vehicle is its preset at its mu, otherwise unchanged.
    cell = cells[-1]
    assert cell.params == PRESETS[cell.preset].replace(mu=cell.mu)
    # The groups of the table partition the grid by each field.
    groups = rb.groups(cells)
    assert groups["all"] == list(range(300))
    for kind, count in (("preset=", 60), ("mu=", 100), ("actuators=", 150)):
        members = [index for label, index in groups.items() if label.startswith(kind)]
        assert all(len(m) == count for m in members)
        assert sorted(k for m in members for k in m) == list(range(300))


def test_held_out_seeds_are_not_training_seeds():
    for seed in (0, 5, 123):
        assert not set(rb.road_seeds(10)) & rb.training_reset_seeds(seed)
    assert rb.training_reset_seeds(0) >= set(range(rb.N_TRAINING_ENVS))
    with pytest.raises(ValueError, match="n_roads"):
        rb.road_seeds(0)
    with pytest.raises(ValueError, match="unknown vehicle preset"):
        rb.held_out_grid(1, presets=("tank",))
    with pytest.raises(ValueError, match="unknown actuator"):
        rb.held_out_grid(1, actuators=("hydraulic",))


def test_the_roads_are_the_default_geometry_and_low_grip_bites():
    env = gym.make(rb.ENV_ID, **rb.Cell("report", 1.0, "ideal", HELD_OUT_SEED_START).env_kwargs)
    default = gym.make(rb.ENV_ID)
    try:
        kappa = env.unwrapped.task.random_road_max_curvature
        assert kappa == pytest.approx(default.unwrapped.task.random_road_max_curvature)
        env.reset(seed=HELD_OUT_SEED_START)
        default.reset(seed=HELD_OUT_SEED_START)
        s = np.linspace(0.0, 2000.0, 401)
        np.testing.assert_allclose(env.unwrapped.road.curvature_at(s), default.unwrapped.road.curvature_at(s))
        # The tightest bends ask for more than mu 0.3 gives, less than mu 0.6.
        assert 0.3 * GRAVITY < rb.TARGET_SPEED**2 * kappa < 0.6 * GRAVITY
    finally:
        env.close()
        default.close()


def _steer_on_errors(obs):
    """A fixed policy of the observation alone (lateral and heading error, curvature
    preview, speed error), for single and batched observations alike."""
    obs = np.atleast_2d(obs)
    steer = -0.5 * obs[:, 3] - 0.8 * obs[:, 4] + 0.3 * obs[:, 8]
    torque = -0.5 * obs[:, 5]
    return np.stack([steer, torque], axis=1)


def test_batched_evaluation_equals_single_episodes():
    cells = rb.held_out_grid(2, presets=("report", "bmw_320i"), mus=(1.0, 0.3))
    batched = rb.evaluate_batched(_steer_on_errors, cells)
    assert len(batched) == len(cells)
    for cell, got in zip(cells, batched):
        env = gym.make(rb.ENV_ID, **cell.env_kwargs)
        try:
            want = run_episode(env, lambda obs, info: _steer_on_errors(obs)[0], cell.seed)
        finally:
            env.close()
        assert got["seed"] == cell.seed
        for key in METRICS:
            expected = want[key] if isinstance(want[key], str) else pytest.approx(want[key], rel=1e-12, abs=1e-15)
            assert got[key] == expected, (cell, key)
    # Both outcomes occur, so the mask of finished episodes is exercised.
    assert {e["completed"] for e in batched} == {True, False}


def test_driver_evaluation_equals_agents_evaluate():
    cells = rb.held_out_grid(2, presets=("report", "bus_front_unit"), mus=(0.6, 0.3))
    episodes = {"lqr_true": rb.evaluate_driver(rb.true_lqr, cells),
                "lqr_nominal": rb.evaluate_driver(rb.nominal_lqr, cells)}
    summaries = rb.group_summaries(cells, episodes)
    for label in ("preset=bus_front_unit", "mu=0.3", "actuators=lagged"):
        index = rb.groups(cells)[label]
        kept = [cells[k] for k in index]
        for agent, make in (("lqr_true", rb.true_lqr), ("lqr_nominal", rb.nominal_lqr)):
            runs = []
            for config in dict.fromkeys((c.preset, c.mu, c.actuators) for c in kept):
                same = [c for c in kept if (c.preset, c.mu, c.actuators) == config]
                runs += evaluate(make_policy=make, env_id=rb.ENV_ID, seeds=[c.seed for c in same],
                                 env_kwargs=same[0].env_kwargs)["episodes"]
            want = summarise(runs)
            for key in ("completion_rate", "rms_lateral_error", "episodes"):
                assert summaries[label][agent][key] == pytest.approx(want[key], rel=1e-12), (label, agent, key)


def test_the_nominal_lqr_is_the_true_lqr_on_the_nominal_vehicle():
    assert rb.NOMINAL_VEHICLE == VehicleParams() == PRESETS["report"].replace(mu=1.0)
    cells = rb.held_out_grid(1, presets=("report",), mus=(1.0,))
    assert rb.evaluate_driver(rb.nominal_lqr, cells) == rb.evaluate_driver(rb.true_lqr, cells)
    # ... and not on another vehicle.
    cells = rb.held_out_grid(1, presets=("bus_front_unit",), mus=(1.0,), actuators=("ideal",))
    nominal, true = rb.evaluate_driver(rb.nominal_lqr, cells), rb.evaluate_driver(rb.true_lqr, cells)
    assert nominal[0]["rms_lateral_error"] != true[0]["rms_lateral_error"]


def _episode(completed, rms=0.1):
    return {"completed": completed, "steps": 10, "return": 1.0, "rms_lateral_error": rms,
            "max_lateral_error": rms, "rms_heading_error": 0.0, "rms_speed_error": 0.0,
            "rms_steer_change": 0.0, "rms_steer_rate": 0.0}


def test_goal_counts_cells_the_true_lqr_completes():
    cells = rb.held_out_grid(1, presets=("report", "bmw_320i"), mus=(1.0, 0.3))  # 8 cells
    lqr = [True, True, True, True, True, False, True, False]
    ppo = [True, True, False, True, True, True, True, False]  # misses one of lqr's 6
    episodes = {"lqr_true": [_episode(c) for c in lqr], "lqr_nominal": [_episode(c) for c in lqr],
                "ppo_distribution": [_episode(c, 0.1) for c in ppo],
                "ppo_nominal": [_episode(True, 0.2) for _ in ppo]}
    # the informed agent completes exactly the LQR's cells, closer to the centreline: all
    # it should, but at mu 0.3 (cells 2, 3, 6, 7) 3 of 4 against nominal PPO's 4 of 4
    episodes["ppo_context"] = [_episode(c, 0.05) for c in lqr]
    summaries = rb.group_summaries(cells, episodes)
    result = rb.goal(cells, episodes, summaries)
    blind = result["ppo_distribution"]
    assert blind["lqr_true_completed"] == 6 and blind["completed_of_those"] == 5
    assert blind["share"] == pytest.approx(5 / 6) and not blind["share_met"] and not blind["met"]
    # mu 0.3 cells (indices 2, 3, 6, 7): ppo_distribution completes 2 of 4, nominal all.
    assert not blind["beats_nominal_low_grip"]
    # lagged cells (1, 3, 5, 7): 3 of 4 against 4 of 4.
    assert not blind["beats_nominal_lagged"]
    informed = result["ppo_context"]
    assert informed["share"] == 1.0 and informed["share_met"]
    # mu 0.3: 3 of 4 (the LQR's) against nominal's 4 of 4: not beaten
    assert not informed["beats_nominal_low_grip"] and not informed["met"] and not result["met"]
    episodes["ppo_context"] = [_episode(True, 0.05) for _ in lqr]
    summaries = rb.group_summaries(cells, episodes)
    result = rb.goal(cells, episodes, summaries)
    assert result["ppo_context"]["met"] and result["met"] and not result["ppo_distribution"]["met"]
    assert rb.beats({"completion_rate": 0.5, "rms_lateral_error": 0.1},
                    {"completion_rate": 0.5, "rms_lateral_error": 0.2})
    assert not rb.beats({"completion_rate": 0.5, "rms_lateral_error": 0.1},
                        {"completion_rate": 0.6, "rms_lateral_error": 0.2})
    table = rb.format_table(summaries).splitlines()
    assert table[2] == "| all | 8 | 100% / 0.200 | 75% / 0.100 | 100% / 0.050 | 75% / 0.100 | 75% / 0.100 |"
    lines = rb.format_goal(result, summaries).splitlines()
    assert lines[0].startswith("goal: ppo_distribution completes 5 of the 6") and lines[0].endswith("NO")
    assert lines[3].startswith("goal: ppo_context completes 6 of the 6") and lines[3].endswith("yes")
    assert lines[-1] == "goal met: yes"


def test_distribution_training_envs_split_the_actuators():
    assert rb.split_envs(8, 4) == [2, 2, 2, 2] and rb.split_envs(1, 4) == [1] and rb.split_envs(5, 2) == [3, 2]
    setups = rb.training_setups()
    assert setups["context"][:2] == setups["distribution"][:2] and setups["context"][2]
    assert not setups["distribution"][2] and not setups["nominal"][2]
    params, actuators, _ = setups["distribution"]
    venv = rb.training_env_factory(params, actuators)(8, 0, "native")
    try:
        assert venv.num_envs == 8 and [p.num_envs for p in venv.parts] == [2, 2, 2, 2]
        assert [p.venv.unwrapped.task.actuators for p in venv.parts] == list(actuators)
        assert venv.get_attr("target_speed") == [rb.TARGET_SPEED] * 8
        obs = venv.reset()
        assert obs.shape == (8,) + venv.observation_space.shape
    finally:
        venv.close()


def test_the_command_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    json_path, plot_path = tmp_path / "docs" / "r.json", tmp_path / "docs" / "r.png"
    argv = ["--timesteps", "2000", "--roads", "1", "--out", str(out), "--json", str(json_path),
            "--plot", str(plot_path)]
    assert rb.main(argv) == 0
    printed = capsys.readouterr().out
    report = json.loads(json_path.read_text())
    assert plot_path.stat().st_size > 10_000 and plot_path.read_bytes()[:4] == b"\x89PNG"
    assert len(report["cells"]) == len(PRESETS) * 3 * 2
    assert report["table"] in printed and "goal met: " in printed and rb.timing_line(report) in printed
    assert set(report["groups"]["all"]) == set(rb.AGENTS)
    assert report["training"]["timings"]["distribution"]["num_timesteps"] >= 2000
    assert all((out / run / "model.zip").is_file() for run in ("nominal", "distribution", "context"))
    assert json.loads((out / "context" / "config.json").read_text())["env"]["context_obs"] is True
    config = json.loads((out / "distribution" / "config.json").read_text())
    assert "VehicleDistribution" in config["env"]["params"] and len(config["env"]["actuators"]) == 4
    # The table and the goal follow from the cells written beside them.
    cells = [rb.Cell(c["preset"], c["mu"], c["actuators"], c["seed"]) for c in report["cells"]]
    episodes = {agent: [c[agent] for c in report["cells"]] for agent in rb.AGENTS}
    summaries = rb.group_summaries(cells, episodes)
    assert rb.format_table(summaries) == report["table"]
    assert rb.goal(cells, episodes, summaries) == report["goal"]
    # A second run into the same folder is refused without --force.
    with pytest.raises(SystemExit) as refused:
        rb.parse_args(["--out", str(out)])
    assert refused.value.code == 2 and "--force" in capsys.readouterr().err


def test_the_page_quotes_the_study_that_docs_holds():
    report = json.loads((ROOT / "docs" / "robustness.json").read_text())
    page = ROBUSTNESS_PAGE.read_text()
    assert table_after("Printed by `python -m agents.robustness`", ROBUSTNESS_PAGE) == report["table"].splitlines()
    cells = [rb.Cell(c["preset"], c["mu"], c["actuators"], c["seed"]) for c in report["cells"]]
    assert cells == rb.held_out_grid(10)
    episodes = {agent: [c[agent] for c in report["cells"]] for agent in rb.AGENTS}
    summaries = rb.group_summaries(cells, episodes)
    assert rb.format_table(summaries) == report["table"]
    lines = page.splitlines()
    for line in rb.format_goal(report["goal"], summaries).splitlines() + [rb.timing_line(report)]:
        assert f"    {line}" in lines, line
    assert report["training"]["timesteps"] == rb.DEFAULT_TIMESTEPS
    assert "![" in page and "](robustness.png)" in page and (DOCS / "robustness.png").is_file()


@pytest.mark.parametrize("seed", [1, 2])
def test_the_page_quotes_the_other_seeds_that_docs_holds(seed):
    report = json.loads((ROOT / "docs" / f"robustness_seed{seed}.json").read_text())
    assert report["training"]["seed"] == seed and report["training"]["timesteps"] == rb.DEFAULT_TIMESTEPS
    cells = [rb.Cell(c["preset"], c["mu"], c["actuators"], c["seed"]) for c in report["cells"]]
    assert cells == rb.held_out_grid(10)
    episodes = {agent: [c[agent] for c in report["cells"]] for agent in rb.AGENTS}
    summaries = rb.group_summaries(cells, episodes)
    assert rb.goal(cells, episodes, summaries) == report["goal"]
    lines = ROBUSTNESS_PAGE.read_text().splitlines()
    quoted = [line for line in rb.format_goal(report["goal"], summaries).splitlines() if "completes" in line]
    assert len(quoted) == 2 and all(f"    {line}" in lines for line in quoted)
    text = " ".join(ROBUSTNESS_PAGE.read_text().split())
    quoted_times = text[text.index("--seed 1 --out"):].split(") gave:")[0]
    assert f"{report['wall_seconds']:.0f} s" in quoted_times


def test_the_timing_line_lists_the_runs_in_training_order_whatever_the_json_order():
    # json.dumps(sort_keys=True) puts "context" before "nominal"; the line must not follow it
    timings = {name: {"train_seconds": seconds} for name, seconds in
               sorted({"nominal": 99.4, "distribution": 135.0, "context": 125.2}.items())}
    report = {"training": {"timings": timings, "timesteps": 1_000_000}, "wall_seconds": 378.0, "eval_seconds": 18.0}
    assert rb.timing_line(report) == ("wall time 378 s: training 99 s + 135 s + 125 s (1,000,000 steps each), "
                                      "evaluation 18 s")
