"""train.py end to end: a few thousand PPO steps train, save, reload, evaluate and
write the JSON and the lap plot; Ctrl-C, checkpoints, --resume and --force on real
runs (subprocesses where a signal is involved)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

pytest.importorskip("stable_baselines3")

from agents import training  # noqa: E402

#: Two envs of PPOSettings.n_steps: one PPO update per 2 n_steps steps.
N_ENVS = 2
UPDATE_STEPS = N_ENVS * training.PPOSettings().n_steps
#: How long a subprocess may take to reach its first checkpoint [s] (imports, env
#: compile from cold on a loaded machine included): a bound on the wait, not a timing.
START_WAIT_S = 300


def short_run_args(out: Path, timesteps: int, *extra: str) -> list[str]:
    return ["--timesteps", str(timesteps), "--n-envs", str(N_ENVS), "--eval-episodes", "1",
            "--eval-every", "1000000", "--out", str(out), *extra]


def start_training(out: Path, timesteps: int, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    # A session of its own, like a terminal's: Ctrl-C goes to its whole process group.
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *short_run_args(out, timesteps, *extra)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def wait_for_checkpoint(process: subprocess.Popen, out: Path, min_steps: int) -> dict:
    """Poll config.json until a checkpoint of at least ``min_steps`` is saved."""
    deadline = time.monotonic() + START_WAIT_S
    while time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()
        try:
            config = json.loads((out / "config.json").read_text())
        except (OSError, ValueError):
            config = {}
        if config.get("num_timesteps", 0) >= min_steps:
            return config
        time.sleep(0.05)
    process.kill()
    pytest.fail(f"no checkpoint of {min_steps} steps within {START_WAIT_S} s")


def learning_rates(out: Path) -> dict[int, float]:
    """step -> train/learning_rate from every TensorBoard run folder under out/tb."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    rates = {}
    for run in sorted((out / "tb").iterdir()):
        events = EventAccumulator(str(run))
        events.Reload()
        if "train/learning_rate" in events.Tags()["scalars"]:
            rates.update({e.step: e.value for e in events.Scalars("train/learning_rate")})
    return rates


def test_short_training_run_end_to_end(tmp_path, capsys):
    import train

    out = tmp_path / "run"
    # 10 steps asked, but PPO collects whole rollouts: the timing names the steps run.
    assert train.main(short_run_args(out, 10, "--no-progress")) == 0
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "eval.json", "lap.png"):
        assert (out / name).is_file(), name
    config = json.loads((out / "config.json").read_text())
    assert config["env_id"] == "BicyclePlanar-v0" and config["args"]["timesteps"] == 10
    assert config["status"] == "complete" and config["num_timesteps"] == UPDATE_STEPS
    report = json.loads((out / "eval.json").read_text())
    assert report["steps_run"] == UPDATE_STEPS
    agents = report["agents"]
    assert {"ppo", "lqr", "pure_pursuit", "ppo on nonlinear (untrained)"} <= set(agents)
    for name, result in agents.items():
        assert len(result["episodes"]) == 1, name
        summary = result["summary"]
        assert 0.0 <= summary["completion_rate"] <= 1.0
        assert summary["rms_lateral_error"] >= 0.0
    assert agents["lqr"]["summary"]["completion_rate"] == 1.0
    printed = capsys.readouterr().out
    assert "PPO / LQR RMS lateral error" in printed and f"({UPDATE_STEPS:,} steps, " in printed

    # the saved policy acts on plain gymnasium.make observations plus the statistics
    from agents.evaluate import PPOPolicy, evaluate

    policy = PPOPolicy.load(out, "BicyclePlanar-v0")
    again = evaluate(policy, env_id="BicyclePlanar-v0", seeds=[10_000], name="ppo")
    assert again["summary"] == agents["ppo"]["summary"]

    # a second run into the same folder is refused, and --force replaces it
    with pytest.raises(SystemExit) as refused:
        training.parse_args(short_run_args(out, 10))
    assert refused.value.code == 2
    assert "--force" in capsys.readouterr().err
    assert training.parse_args(short_run_args(out, 10, "--force")).force


@pytest.mark.parametrize("vector", ["dummy", "subproc"])
def test_ctrl_c_saves_a_usable_model_and_exits_130(tmp_path, vector):
    out = tmp_path / "run"
    process = start_training(out, 1_000_000, "--checkpoint-every", "1", "--vector", vector)  # progress bar on
    wait_for_checkpoint(process, out, UPDATE_STEPS)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"interrupted: saved {out}/model.zip"), stderr
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "interrupted"
    assert config["num_timesteps"] >= UPDATE_STEPS and config["num_timesteps"] % UPDATE_STEPS == 0
    assert not list(out.glob("*.tmp"))

    from agents.evaluate import PPOPolicy, evaluate
    from stable_baselines3 import PPO

    assert PPO.load(out / "model.zip").num_timesteps == config["num_timesteps"]
    result = evaluate(PPOPolicy.load(out, "BicyclePlanar-v0"), env_id="BicyclePlanar-v0", seeds=[10_000])
    assert result["summary"]["rms_lateral_error"] >= 0.0


def bar_states(printed: str) -> list[str]:
    """Each state the progress bar drew (tqdm redraws a line after a carriage return)."""
    return [part.strip() for part in re.split(r"[\r\n]", printed) if part.strip().startswith("training:")]


def test_progress_bar_counts_the_steps_run_at_their_average_rate(tmp_path, capsys):
    import tqdm

    import train

    out = tmp_path / "run"
    # 10 steps asked: PPO runs one whole rollout of 2 envs x n_steps, and the bar says so.
    assert train.main(short_run_args(out, 10)) == 0
    printed = capsys.readouterr().out
    states = bar_states(printed)
    assert states[0].startswith("training:   0%") and f" 0/{UPDATE_STEPS} " in states[0]
    last = states[-1]
    report = json.loads((out / "eval.json").read_text())
    assert report["steps_run"] == UPDATE_STEPS and f" {UPDATE_STEPS}/{UPDATE_STEPS} " in last, last
    # elapsed: the training time eval.json and the closing line give; rate: steps run over it
    seconds = report["train_seconds"]
    assert f"[{tqdm.tqdm.format_interval(seconds)}<" in last, (last, seconds)
    assert f", {UPDATE_STEPS / seconds:.2f}step/s]" in last, (last, seconds)
    assert f"training {seconds:.0f} s ({UPDATE_STEPS:,} steps, " in printed


def test_final_step_rounds_up_to_whole_rollouts():
    assert training.final_step(0, 10, UPDATE_STEPS) == UPDATE_STEPS
    assert training.final_step(0, 1_000_000, 8 * 512) == 245 * 4096 == 1_003_520
    assert training.final_step(0, 2 * UPDATE_STEPS, UPDATE_STEPS) == 2 * UPDATE_STEPS
    assert training.final_step(2 * UPDATE_STEPS, 2 * UPDATE_STEPS + 1, UPDATE_STEPS) == 3 * UPDATE_STEPS
    assert training.final_step(5000, 4096, UPDATE_STEPS) == 5000


def stopping_after(steps: int):
    """A stand-in for training.run_callbacks whose callback asks the run to stop, as
    Ctrl-C does, once more than ``steps`` steps are done."""
    original = training.run_callbacks

    def run_callbacks(state):
        callback = original(state)
        on_step = callback._on_step

        def step() -> bool:
            if state.model.num_timesteps > steps:
                state.stop_requested = True
            return on_step()

        callback._on_step = step
        return callback

    return run_callbacks


def test_interrupted_and_resumed_run_continues_step_count_and_schedule(tmp_path, monkeypatch, capsys):
    timesteps, stop_at = 4 * UPDATE_STEPS, 2 * UPDATE_STEPS
    straight = tmp_path / "straight"
    training.train(training.parse_args(short_run_args(straight, timesteps, "--no-progress")))

    original = training.run_callbacks
    monkeypatch.setattr(training, "run_callbacks", stopping_after(stop_at))
    resumed = tmp_path / "resumed"
    first = training.train(training.parse_args(short_run_args(resumed, timesteps, "--no-progress")))
    assert first["status"] == "interrupted" and first["num_timesteps"] == stop_at
    monkeypatch.setattr(training, "run_callbacks", original)

    capsys.readouterr()
    args = training.parse_args(["--resume", str(resumed)])  # progress bar on
    assert args.timesteps == timesteps and args.resumed_steps == stop_at
    second = training.train(args)
    assert second["status"] == "complete" and second["num_timesteps"] == timesteps
    assert second["steps_run"] == timesteps - stop_at
    # One line says where the run resumes, and the bar starts there.
    printed = capsys.readouterr().out
    assert printed.splitlines()[0] == f"resuming from step {stop_at:,} of {timesteps:,}"
    states = bar_states(printed)
    assert states[0].startswith("training:  50%") and f" {stop_at}/{timesteps} " in states[0], states[0]
    assert f" {timesteps}/{timesteps} " in states[-1]
    config = json.loads((resumed / "config.json").read_text())
    assert config["status"] == "complete" and config["resumed_at"] == [stop_at]

    from stable_baselines3 import PPO

    for run in (straight, resumed):
        model = PPO.load(run / "model.zip")
        assert model.num_timesteps == timesteps
        # the schedule reached its end: the last update used learning rate 0
        assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)
    # one TensorBoard curve, and at every step both runs logged the same learning rate
    assert [p.name for p in (resumed / "tb").iterdir()] == ["ppo_1"]
    straight_rates, resumed_rates = learning_rates(straight), learning_rates(resumed)
    assert max(resumed_rates) == timesteps
    for step, rate in resumed_rates.items():
        assert rate == pytest.approx(straight_rates[step], rel=1e-6), step


def test_killed_run_resumes_from_its_last_checkpoint(tmp_path):
    out = tmp_path / "run"
    timesteps = 512 * UPDATE_STEPS
    process = start_training(out, timesteps, "--checkpoint-every", str(UPDATE_STEPS), "--no-progress")
    checkpoint = wait_for_checkpoint(process, out, UPDATE_STEPS)
    process.kill()
    process.communicate()
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "running" and config["num_timesteps"] >= checkpoint["num_timesteps"]
    saved = config["num_timesteps"]

    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, str(ROOT / "train.py"), "--resume", str(out), "--no-progress"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "complete" and config["num_timesteps"] == timesteps
    assert config["resumed_at"] == [saved]
    report = json.loads((out / "eval.json").read_text())
    assert report["steps_run"] == timesteps - saved


@pytest.mark.parametrize("argv", [
    ["--timesteps", "0"], ["--timesteps", "ten"], ["--tire", "square"], ["--eval-every", "0"],
    ["--threads", "0"], ["--n-envs", "0"], ["--eval-episodes", "0"], ["--checkpoint-every", "0"],
    ["--seed", "-1"], ["--out", "/dev/null/x"], ["--resume", "/nonexistent/run"],
])
def test_bad_arguments_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as refused:
        training.parse_args(argv)
    assert refused.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("train.py: error: ")


def test_resume_refuses_settings_of_its_own(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text(json.dumps({"status": "interrupted"}))
    with pytest.raises(SystemExit):
        training.parse_args(["--resume", str(out), "--tire", "nonlinear"])
    assert "drop --tire" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        training.parse_args(["--resume", str(out)])
    assert "no saved model.zip" in capsys.readouterr().err


def test_training_without_tqdm_runs_without_the_bar(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # an import of tqdm fails
    result = training.train(training.parse_args(short_run_args(tmp_path / "run", 10)))  # progress bar asked for
    assert result["status"] == "complete"
    captured = capsys.readouterr()
    assert 'no progress bar: it needs tqdm (pip install "bicycle-env[train]")' in captured.err
    assert bar_states(captured.out) == []


def test_roads_task_trains_and_its_agent_drives_with_the_tasks_observation(tmp_path, monkeypatch):
    """A few updates of --task roads (BicycleRoads-v0 through the native env): the run
    records its task, and the real-roads evaluation drives the agent on a road it
    never trained on with the roads task's observation (road speed, signed-sqrt
    curvature), which a lanes-task env would not fit."""
    import gymnasium as gym

    from agents import real_roads
    from bicycle_env import Road
    from bicycle_env.envs.roads_task import ROADS_OBSERVATION_KWARGS

    out = tmp_path / "roads"
    args = training.parse_args(["--task", "roads", "--timesteps", "10", "--n-envs", "4", "--eval-every", "1000000",
                                "--checkpoint-every", "1000000", "--out", str(out), "--no-progress",
                                "--teacher-steps", "200"])
    timing = training.train(args)
    assert timing["status"] == "complete" and timing["steps_run"] == 4 * training.PPOSettings().n_steps
    config = json.loads((out / "config.json").read_text())
    assert config["env_id"] == "BicycleRoads-v0" and config["args"]["task"] == "roads"
    # the MPC teacher by default: its data saved beside the model, the clone recorded
    assert config["args"]["teacher"] == "mpc" and config["args"]["teacher_steps"] == 200
    assert config["imitation"]["samples"] == 200 and (out / "teacher_data.npz").is_file()
    assert config["imitation"]["settings"]["regularization_weight"] > 0
    assert config["imitation"]["clone_losses"][-1] < config["imitation"]["clone_losses"][0]
    assert config["env_kwargs"] == training.ROADS_TRAINING_KWARGS
    assert config["ppo"]["net_arch"] == [128, 128] and training.PPOSettings().net_arch == [64, 64]
    assert training.run_task(out) == "roads" and training.run_task(tmp_path) == "lanes"
    assert training.run_observation_kwargs(out) == {"lateral_error_scaling": "asinh"}
    assert training.run_observation_kwargs(tmp_path) == {} and training.run_observation_kwargs(None) == {}
    from agents import evaluate
    with pytest.raises(SystemExit) as refused:  # the lanes evaluation's roads have no speed profile
        evaluate.main([str(out), "--episodes", "1", "--no-frames"])
    assert refused.value.code == 2
    road = Road.circle(120.0, 600.0)
    kwargs = real_roads.road_kwargs("ppo", road, "roads", observation=training.run_observation_kwargs(out))
    assert {k: kwargs[k] for k in ROADS_OBSERVATION_KWARGS} == ROADS_OBSERVATION_KWARGS
    assert kwargs["lateral_error_scaling"] == "asinh" and "reward_weights" not in kwargs
    # a run that recorded no observation arguments (one from before them) keeps the task's
    assert "lateral_error_scaling" not in real_roads.road_kwargs("ppo", road, "roads")
    assert "lateral_error_scaling" not in real_roads.road_kwargs("mpc", road, "roads",
                                                                 observation={"lateral_error_scaling": "asinh"})
    row = real_roads.drive("ppo", [0], "linear", kwargs, out)
    assert row["steps"] > 0 and 0.0 <= row["completed"] <= 1.0
    with pytest.raises(ValueError):  # the lanes observation is another shape
        real_roads.drive("ppo", [0], "linear", real_roads.road_kwargs("ppo", road, "lanes"), out)
    # the report table's generated held-out row drives a roads agent on fixed generated roads
    monkeypatch.setattr(real_roads, "real_roads", lambda: [])
    (name, agent, held_out), = real_roads.rows(["ppo"], "linear", out, held_out_seeds=[10_000, 10_001])
    assert name == "generated, seeds 10000-10001" and agent == "ppo" and held_out["episodes"] == 2
    # the rows driven in two processes (spawned, so the monkeypatch above does not
    # reach them: the parent lists the roads) are the serial ones, but for the wall time
    serial = list(real_roads.rows(["lqr", "ppo"], "linear", out, held_out_seeds=[10_000, 10_001]))
    parallel = list(real_roads.rows(["lqr", "ppo"], "linear", out, held_out_seeds=[10_000, 10_001], workers=2))
    assert [(n, a) for n, a, _ in parallel] == [(n, a) for n, a, _ in serial] and len(serial) == 2

    def without_wall_time(row):  # repr: a NaN (no settled steps) equals itself
        return repr({k: v for k, v in row.items() if k != "ms_per_step"})
    assert [without_wall_time(r) for *_, r in parallel] == [without_wall_time(r) for *_, r in serial]
    assert without_wall_time(serial[1][2]) == without_wall_time(held_out)
    with pytest.raises(ValueError, match="workers"):
        next(real_roads.rows(["lqr"], "linear", out, workers=0))
    assert gym.spec("BicycleRoads-v0").max_episode_steps > 1000


def test_a_roads_run_with_other_preview_distances_is_evaluated_with_them(tmp_path, monkeypatch):
    """A roads run whose recorded env arguments change the observation's shape (other
    preview distances): its agent loads and drives with them, where the task's own
    observation would not fit its saved statistics."""
    from agents import real_roads
    from bicycle_env import Road

    distances = [0.0, 10.0, 50.0]
    monkeypatch.setattr(training, "ROADS_TRAINING_KWARGS",
                        {**training.ROADS_TRAINING_KWARGS, "preview_distances": distances})
    out = tmp_path / "roads"
    args = training.parse_args(["--task", "roads", "--timesteps", "10", "--n-envs", "2", "--eval-every", "1000000",
                                "--checkpoint-every", "1000000", "--out", str(out), "--no-progress",
                                "--teacher", "none"])
    assert training.train(args)["status"] == "complete"
    assert "imitation" not in json.loads((out / "config.json").read_text())
    observation = training.run_observation_kwargs(out)
    assert observation["preview_distances"] == distances
    road = Road.circle(120.0, 600.0)
    row = real_roads.drive("ppo", [0], "linear", real_roads.road_kwargs("ppo", road, "roads", observation=observation),
                           out)
    assert row["steps"] > 0
    with pytest.raises(ValueError):  # the task's own preview is another shape
        real_roads.drive("ppo", [0], "linear", real_roads.road_kwargs("ppo", road, "roads"), out)


def test_roads_task_on_a_vehicle_distribution_records_it_and_scores_per_mu(tmp_path, monkeypatch):
    """--vehicles distribution: the training envs draw the four cars at mu in the
    range, config.json records the distribution by name and parts (it is JSON), and
    the per-mu table drives each car at each mu, the LQR in the true vehicle."""
    import gymnasium as gym

    from agents import real_roads
    from bicycle_env import Road, preset

    env_id, kwargs = training.task_env("roads", "nonlinear", "distribution")
    env = gym.make(env_id, **kwargs)
    drawn = set()
    for seed in range(40):
        env.reset(seed=seed)
        vehicle = env.unwrapped.params
        drawn.add(vehicle.mass)
        assert training.DISTRIBUTION_MU[0] <= vehicle.mu <= training.DISTRIBUTION_MU[1]
    assert drawn == {preset(name).mass for name in training.DISTRIBUTION_PRESETS}
    env.close()

    out = tmp_path / "distribution"
    args = training.parse_args(["--task", "roads", "--tire", "nonlinear", "--vehicles", "distribution",
                                "--timesteps", "10", "--n-envs", "4", "--eval-every", "1000000",
                                "--checkpoint-every", "1000000", "--out", str(out), "--no-progress"])
    assert training.train(args)["status"] == "complete"
    config = json.loads((out / "config.json").read_text())
    assert config["args"]["vehicles"] == "distribution" and "imitation" not in config
    assert config["env_kwargs"] == {"tire": "nonlinear", **training.ROADS_TRAINING_KWARGS, "params": {
        "vehicles": "distribution", "presets": list(training.DISTRIBUTION_PRESETS),
        "mu": list(training.DISTRIBUTION_MU)}}

    road = Road.circle(120.0, 600.0)
    monkeypatch.setattr(real_roads.sets, "held_out_circuits", lambda: (road,))
    presets = ("report", "ford_escort")
    table = list(real_roads.friction_rows(["lqr", "ppo"], "nonlinear", out, presets, mus=(1.0, 0.6)))
    assert [(mu, agent) for mu, agent, _ in table] == [(1.0, "lqr"), (1.0, "ppo"), (0.6, "lqr"), (0.6, "ppo")]
    for mu, agent, row in table:
        assert row["episodes"] == len(presets)
        assert row["profile_speed"] == pytest.approx(road.length / real_roads.lap_time(road))
        if agent == "lqr":  # built from the env: the true car and mu
            assert row["completed"] == 1.0 and row["rms_lateral_error"] < 0.05
    kwargs = real_roads.road_kwargs("lqr", road, "roads", preset("bmw_320i").replace(mu=0.6))
    assert kwargs["params"].mu == 0.6 and kwargs["params"].mass == preset("bmw_320i").mass
    assert "| 0.6 | lqr | 2 | 100% |" in real_roads.format_friction_row(*table[2])


def test_the_teacher_is_the_roads_tasks_default_and_refused_where_it_cannot_drive(tmp_path, capsys):
    roads = training.parse_args(["--task", "roads", "--out", str(tmp_path / "a")])
    assert (roads.teacher, roads.teacher_steps) == ("mpc", training.ImitationSettings().steps)
    distribution = training.parse_args(["--task", "roads", "--tire", "nonlinear", "--vehicles", "distribution",
                                        "--out", str(tmp_path / "d")])
    assert distribution.teacher == "none"  # the cars' actions differ where the policy cannot tell them apart
    lanes = training.parse_args(["--out", str(tmp_path / "b")])
    assert (lanes.teacher, lanes.teacher_steps) == ("none", None)
    assert training.run_imitation_settings(lanes) is None
    assert training.run_imitation_settings(roads) == training.ImitationSettings()
    for argv, message in ((["--teacher", "mpc"], "only --task roads has"),
                          (["--task", "roads", "--teacher", "none", "--teacher-steps", "10"], "needs a teacher"),
                          (["--task", "roads", "--tire", "nonlinear", "--vehicles", "distribution", "--teacher-steps",
                            "10"], "the default of --vehicles distribution"),
                          (["--task", "roads", "--teacher-steps", "0"], "must be a positive integer")):
        with pytest.raises(SystemExit) as refused:
            training.parse_args([*argv, "--out", str(tmp_path / "c")])
        assert refused.value.code == 2 and message in capsys.readouterr().err


def test_vehicle_distribution_is_refused_for_the_lanes_task_and_the_linear_tire(capsys):
    with pytest.raises(SystemExit) as refused:
        training.parse_args(["--vehicles", "distribution"])
    assert refused.value.code == 2
    assert "--vehicles distribution is for --task roads" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        training.parse_args(["--task", "roads", "--vehicles", "distribution"])
    assert "the linear tire ignores" in capsys.readouterr().err


def _roads_row(road, agent, completed=1.0, rms=0.01, mean_speed=16.0, profile_speed=16.0):
    return {"road": road, "agent": agent, "completed": completed, "episodes": 1, "steps": 100, "distance": 160.0,
            "failures": [] if completed == 1.0 else [["off_lane", 812.0]], "rms_lateral_error": rms,
            "max_lateral_error": 3 * rms, "settled_max_lateral_error": 2 * rms, "mean_speed": mean_speed,
            "ms_per_step": 0.2, "profile_speed": profile_speed}


def test_roads_goals_and_markdown_follow_the_rows():
    """Each goal of a roads run is judged from its rows (a miss names the road, a ratio
    names the worst one), and real_roads.md renders every row, the goals and the
    closing line; it survives the JSON round trip the docs' copy takes."""
    import train

    good = [_roads_row("Monza (closed)", "mpc", rms=0.010), _roads_row("Monza (closed)", "ppo", rms=0.015),
            _roads_row("Silverstone (closed, held out)", "mpc", rms=0.010),
            _roads_row("Silverstone (closed, held out)", "ppo", rms=0.019, mean_speed=15.5),
            _roads_row("generated roads, seeds 10000-10019", "mpc"),
            _roads_row("generated roads, seeds 10000-10019", "ppo", rms=0.5)]
    goals = train.roads_goals(good)
    assert [met for met, _ in goals.values()] == [True, True, True, True]
    assert "worst Silverstone (closed, held out): 1.90x" in list(goals.values())[2][1]  # generated: not real
    bad = [dict(r) for r in good]
    bad[1].update(completed=0.0, failures=[["off_lane", 812.0]])
    bad[3].update(completed=0.5, mean_speed=14.0)
    goals = train.roads_goals(bad)
    assert [met for met, _ in goals.values()] == [False, False, True, False]
    assert "missed: Monza (closed)" in list(goals.values())[0][1]
    assert "50%" in list(goals.values())[1][1]

    report = json.loads(json.dumps({"rows": bad, "friction_rows": [{**good[0], "mu": 0.6, "agent": "lqr"}],
                                    "goals": goals, "train_seconds": 368.2, "steps_run": 12_001_280,
                                    "steps_per_second": 32_609.0, "eval_seconds": 133.0}))
    markdown = train.roads_markdown(report)
    assert markdown.count("\n| Monza (closed) |") == 2 and "| off_lane at s=812 m |" in markdown
    assert "| 0.6 | lqr | 1 | 100% | 0.010 |" in markdown
    assert "    PPO completes >= 95% of laps on held-out circuits: NOT met (50%)" in markdown
    assert markdown.rstrip().endswith("training 368 s (12,001,280 steps, 32,609 steps/s), evaluation 133 s")
    assert not any(line != line.rstrip() for line in markdown.splitlines())


def test_a_roads_run_resumes_with_its_task_tire_and_vehicles(tmp_path, monkeypatch):
    """Ctrl-C and --resume work for the roads task as for the lanes task: the resumed
    run takes its task, tire and vehicle distribution from config.json (an
    observation of another shape, or other vehicles, would not continue it), and a run
    saved with another network than the task's (the 64 x 64 of before) goes on with it."""
    update = 4 * training.PPOSettings().n_steps
    out = tmp_path / "roads"
    original = training.run_callbacks
    monkeypatch.setattr(training, "run_callbacks", stopping_after(update))
    argv = ["--task", "roads", "--tire", "nonlinear", "--vehicles", "distribution", "--timesteps", str(2 * update),
            "--n-envs", "4", "--eval-every", "1000000", "--checkpoint-every", "1000000", "--out", str(out),
            "--no-progress", "--teacher", "mpc", "--teacher-steps", "300"]
    regularizers = []

    class CountedRegularizer(training.TeacherRegularizer):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            regularizers.append(self)

    monkeypatch.setattr(training, "TeacherRegularizer", CountedRegularizer)
    first = training.train(training.parse_args(argv), settings=training.PPOSettings())
    assert first["status"] == "interrupted" and first["num_timesteps"] == update
    monkeypatch.setattr(training, "run_callbacks", original)
    args = training.parse_args(["--resume", str(out), "--no-progress"])
    assert (args.task, args.tire, args.vehicles, args.resumed_steps) == ("roads", "nonlinear", "distribution", update)
    assert (args.teacher, args.teacher_steps) == ("mpc", 300)

    def not_again(*args, **kwargs):
        raise AssertionError("a resumed run records and clones no teacher")

    monkeypatch.setattr(training, "collect_teacher_data", not_again)
    monkeypatch.setattr(training, "behaviour_clone", not_again)
    second = training.train(args)
    assert second["status"] == "complete" and second["num_timesteps"] == 2 * update
    # the teacher was recorded once, in the distribution's cars, and pulls the resumed run too
    assert len(regularizers) == 2 and all(r.steps > 0 for r in regularizers)
    assert len(regularizers[1].data) == 300
    np.testing.assert_array_equal(regularizers[1].data.actions, regularizers[0].data.actions)
    # without its data a pulled run does not resume
    config = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**config, "status": "interrupted"}))
    (out / "teacher_data.npz").unlink()
    with pytest.raises(SystemExit) as refused:
        training.parse_args(["--resume", str(out)])
    assert refused.value.code == 2
    config = json.loads((out / "config.json").read_text())
    assert config["env_id"] == "BicycleRoads-v0" and config["resumed_at"] == [update]
    from stable_baselines3 import PPO

    layers = [m.out_features for m in PPO.load(out / "model.zip").policy.mlp_extractor.policy_net
              if hasattr(m, "out_features")]
    assert layers == [64, 64] and config["ppo"]["net_arch"] == [64, 64]
    assert set(training.TASK_PPO_SETTINGS) == set(training.TASKS)


def test_resume_refuses_a_run_whose_env_kwargs_this_version_would_change(tmp_path, capsys, monkeypatch):
    """A resumed run rebuilds its envs from its settings: where config.json's env
    kwargs differ from what those settings now give (the distribution's range moved),
    or the run trained on envs of its own (config.json's env), --resume refuses."""
    out = tmp_path / "run"
    args = training.parse_args(["--task", "roads", "--tire", "nonlinear", "--vehicles", "distribution",
                                "--timesteps", "10", "--n-envs", "4", "--eval-every", "1000000",
                                "--checkpoint-every", "1000000",
                                "--out", str(out), "--no-progress"])
    training.train(args)
    config = json.loads((out / "config.json").read_text())
    config["status"] = "interrupted"
    (out / "config.json").write_text(json.dumps(config))
    assert training.parse_args(["--resume", str(out)]).vehicles == "distribution"  # unchanged: accepted
    monkeypatch.setattr(training, "DISTRIBUTION_MU", (0.3, 1.05))
    with pytest.raises(SystemExit):
        training.parse_args(["--resume", str(out)])
    assert "trained with env kwargs" in capsys.readouterr().err
    monkeypatch.undo()
    (out / "config.json").write_text(json.dumps({**config, "env": {"made by": "agents.robustness"}}))
    with pytest.raises(SystemExit):
        training.parse_args(["--resume", str(out)])
    assert "envs of its own" in capsys.readouterr().err
