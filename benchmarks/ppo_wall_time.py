"""Does the native vector env shorten PPO's wall time? stable-baselines3 PPO for the
same number of env steps on SB3's ``DummyVecEnv`` of single envs and on the native
vector env through :class:`bicycle_env.envs.sb3.SB3VecEnvAdapter`.

    python benchmarks/ppo_wall_time.py [--timesteps 50000] [--n-envs 16] [--n-steps 512] [--json out.json]
    python benchmarks/ppo_wall_time.py --sweep 8,16,32,64,128,256,512,1024 [--table runs/ppo_sweep.md]

The two VecEnvs give identical observations, rewards, dones and infos for the same
seed (tests/test_sb3.py), and PPO is seeded alike and runs single-threaded
(``torch.set_num_threads(1)``), so both runs should learn the same policy and
differ only in time. The wall time is split into rollout collection (env steps plus
the policy's forward passes) and the gradient updates; the final policy is scored
by ``evaluate_policy`` (deterministic) on the same held-out seeds for both. The
machine (CPU, vector extension, load, versions) and the estimated run time are
printed first and kept in the JSON.

``--sweep`` measures PPO's training steps per second on the native vector env for
each sub-env count given, at one rollout size (``--rollout``, transitions per PPO
update: n_steps = rollout / n_envs) and train.py's other PPO settings, with SB3's
``DummyVecEnv`` of 8 single envs (train.py's former default) as the reference row.
It scores no policy (``python train.py`` does that); the table goes to ``--table``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict

import numpy as np

from bicycle_env.common.cli import HelpFormatter, nonnegative_int, output_file, positive_int, require_extras

PROG = "benchmarks/ppo_wall_time.py"
COMMAND_EXTRAS = {"stable_baselines3": "train", "torch": "train"}
if __name__ == "__main__":  # before the imports below, which need them
    require_extras(PROG, COMMAND_EXTRAS)

import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

from bicycle_env.envs.sb3 import make_sb3_vec_env  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(1, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # agents/, from any folder
import machine  # noqa: E402

ENV_ID = "BicyclePlanar-v0"
#: train.py's PPO settings (512 steps per env per update, 5 epochs of 512-sample
#: minibatches, a 64x64 MLP); 16 envs make 8,192 transitions per update.
PPO_KWARGS = {"n_steps": 512, "batch_size": 512, "n_epochs": 5, "learning_rate": 3e-4,
              "policy_kwargs": {"net_arch": [64, 64]}}
EVAL_SEED = 10_000
EVAL_ENVS = 8
#: For the run-time estimate (a loaded 2-core AMD EPYC, rounded down): PPO's training
#: steps per second on one torch thread, evaluation steps per second, and the seconds
#: of each run's set-up (envs, warm-up, the policy).
ESTIMATE_TRAIN_RATE = 6_000
ESTIMATE_EVAL_RATE = 4_000
ESTIMATE_SETUP_S = 5.0
#: An evaluation episode's steps (the env's 1000-step limit, which the agents reach).
EPISODE_STEPS = 1000
#: --sweep: transitions per PPO update (train.py's default: 64 envs x 64 steps), the
#: reference VecEnv's size, and its estimate of the native env's training rate (steps/s).
SWEEP_ROLLOUT = 4096
SWEEP_REFERENCE_ENVS = 8
SWEEP_ESTIMATE_RATE = 18_000


def env_counts(text: str) -> list[int]:
    """``8,16,32``: sub-env counts, each a positive integer."""
    try:
        counts = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"sub-env counts must be >= 1, got {text!r}")
    return counts


def estimate_seconds(timesteps: int, eval_episodes: int) -> float:
    """A rough run time of both runs from the arguments."""
    return 2 * (ESTIMATE_SETUP_S + timesteps / ESTIMATE_TRAIN_RATE
                + eval_episodes * EPISODE_STEPS / ESTIMATE_EVAL_RATE)


class RolloutTimer(BaseCallback):
    """Wall time spent collecting rollouts (the rest of ``learn`` is the updates)."""

    def __init__(self):
        super().__init__()
        self.rollout_s = 0.0
        self._start = 0.0

    def _on_rollout_start(self) -> None:
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.rollout_s += time.perf_counter() - self._start

    def _on_step(self) -> bool:
        return True


def warm_up(vector: str, n_envs: int, make_env=make_sb3_vec_env) -> None:
    """Load (or compile) the numba kernels outside the timed run, on a throwaway env
    (a reset of the timed env would use up the seeds PPO's first reset needs)."""
    env = make_env(ENV_ID, n_envs, seed=0, vector=vector)
    env.reset()
    env.step(np.zeros((n_envs,) + env.action_space.shape, np.float32))
    env.close()


def timed_learn(vector: str, n_envs: int, n_steps: int, timesteps: int, seed: int, ppo_kwargs: dict,
                make_env=make_sb3_vec_env):
    """PPO for ``timesteps`` on ``n_envs`` envs built by ``make_env``: the model, its wall
    time and rollout time."""
    warm_up(vector, n_envs, make_env)
    env = make_env(ENV_ID, n_envs, seed=seed, vector=vector)
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **{**ppo_kwargs, "n_steps": n_steps})
    timer = RolloutTimer()
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=timer)
    wall = time.perf_counter() - start
    env.close()
    return model, wall, timer.rollout_s


def run(vector: str, n_envs: int, n_steps: int, timesteps: int, seed: int, eval_episodes: int) -> dict:
    model, wall, rollout_s = timed_learn(vector, n_envs, n_steps, timesteps, seed, PPO_KWARGS)
    eval_env = make_sb3_vec_env(ENV_ID, EVAL_ENVS, seed=EVAL_SEED, vector="native")
    returns, lengths = evaluate_policy(model, eval_env, n_eval_episodes=eval_episodes, deterministic=True,
                                       return_episode_rewards=True)
    return {"vector": vector, "n_envs": n_envs, "timesteps": int(model.num_timesteps), "wall_s": wall,
            "rollout_s": rollout_s, "update_s": wall - rollout_s,
            "steps_per_s": model.num_timesteps / wall,
            "eval_return_mean": float(np.mean(returns)), "eval_return_std": float(np.std(returns)),
            "eval_length_mean": float(np.mean(lengths)),
            "first_params": float(next(model.policy.parameters()).detach().flatten()[0])}


def sweep(counts: list[int], rollout: int, timesteps: int, seed: int) -> list[dict]:
    """Training steps/s per sub-env count (native), after the DummyVecEnv reference, on
    the envs train.py builds (the native env serial, its info dicts trimmed)."""
    from agents.training import PPOSettings, make_training_env

    settings = asdict(PPOSettings())
    policy_kwargs = {"net_arch": settings.pop("net_arch"), "log_std_init": settings.pop("log_std_init")}
    ppo_kwargs = {**settings, "policy_kwargs": policy_kwargs, "batch_size": min(settings["batch_size"], rollout)}
    rows = []
    for vector, n_envs in [("dummy", SWEEP_REFERENCE_ENVS)] + [("native", n) for n in counts]:
        n_steps = max(rollout // n_envs, 1)
        model, wall, rollout_s = timed_learn(vector, n_envs, n_steps, timesteps, seed, ppo_kwargs,
                                             make_training_env)
        row = {"vector": vector, "n_envs": n_envs, "n_steps": n_steps, "timesteps": int(model.num_timesteps),
               "wall_s": wall, "rollout_s": rollout_s, "update_s": wall - rollout_s,
               "steps_per_s": model.num_timesteps / wall,
               "rollout_steps_per_s": model.num_timesteps / rollout_s if rollout_s > 0 else float("nan")}
        rows.append(row)
        print(f"{vector:7s} {n_envs:5d} envs x {n_steps:4d} steps  wall {wall:6.1f} s (rollouts {rollout_s:5.1f}, "
              f"updates {wall - rollout_s:5.1f})  {row['steps_per_s']:8,.0f} steps/s", flush=True)
    return rows


def sweep_table(rows: list[dict]) -> list[str]:
    reference = rows[0]["steps_per_s"]
    lines = [("| VecEnv | sub-envs | steps per env per update | training steps/s | x DummyVecEnv (8) | "
              "rollout s | update s |"), "|---|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        name = "SB3 `DummyVecEnv`" if row["vector"] == "dummy" else "native (`SB3VecEnvAdapter`)"
        lines.append(machine.markdown_row([name, row["n_envs"], row["n_steps"], f"{row['steps_per_s']:,.0f}",
                                           f"{row['steps_per_s'] / reference:.2f}", f"{row['rollout_s']:.1f}",
                                           f"{row['update_s']:.1f}"]))
    return lines


def main() -> None:
    require_extras(PROG, COMMAND_EXTRAS)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--timesteps", type=positive_int, default=50_000, help="PPO steps per run")
    parser.add_argument("--n-envs", type=positive_int, default=16, help="training envs")
    parser.add_argument("--n-steps", type=positive_int, default=PPO_KWARGS["n_steps"],
                        help="PPO steps per env per update (keep n_envs * n_steps for the same update size)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of envs and PPO")
    parser.add_argument("--eval-episodes", type=positive_int, default=16, help="evaluation episodes per run")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    parser.add_argument("--sweep", type=env_counts, default=None, metavar="N1,N2,...",
                        help="measure training steps/s on the native env at each of these sub-env counts")
    parser.add_argument("--rollout", type=positive_int, default=SWEEP_ROLLOUT,
                        help="--sweep: transitions per PPO update (n_envs x n_steps)")
    parser.add_argument("--table", type=output_file, default="runs/ppo_sweep.md",
                        help="--sweep: the Markdown table file to write")
    args = parser.parse_args()
    # One thread: steady timings when the other core is busy, and deterministic updates.
    torch.set_num_threads(1)
    if args.sweep is not None:
        block = machine.start(PROG, len(args.sweep) * (ESTIMATE_SETUP_S + args.timesteps / SWEEP_ESTIMATE_RATE)
                              + ESTIMATE_SETUP_S + args.timesteps / ESTIMATE_TRAIN_RATE)
        rows = sweep(args.sweep, args.rollout, args.timesteps, args.seed)
        machine.finish(block)
        print(f"\nload average {block['load_average_start']} -> {block['load_average_end']}; torch threads 1; "
              f"{block['cpu']}; took {machine.format_seconds(block['elapsed_s'])}")
        machine.write_table(args.table, block, sweep_table(rows),
                            note=f"{rows[0]['timesteps']:,} PPO steps per row, {args.rollout:,} transitions per "
                                 "update, train.py's other PPO settings, one torch thread.")
        if args.json:
            with open(args.json, "w") as fh:
                json.dump({"machine": block, "rollout": args.rollout, "results": rows}, fh, indent=2)
        return
    block = machine.start(PROG, estimate_seconds(args.timesteps, args.eval_episodes))
    rows = []
    for vector in ("dummy", "native"):
        row = run(vector, args.n_envs, args.n_steps, args.timesteps, args.seed, args.eval_episodes)
        rows.append(row)
        print(f"{vector:7s} wall {row['wall_s']:7.1f} s (rollouts {row['rollout_s']:6.1f}, updates "
              f"{row['update_s']:6.1f})  {row['steps_per_s']:7.0f} steps/s  eval return "
              f"{row['eval_return_mean']:8.2f} +- {row['eval_return_std']:.2f}", flush=True)
    dummy, native = rows
    same = dummy["first_params"] == native["first_params"] and \
        dummy["eval_return_mean"] == native["eval_return_mean"]
    machine.finish(block)
    print(f"\nload average {block['load_average_start']} -> {block['load_average_end']}; torch threads 1; "
          f"{block['cpu']}; took {machine.format_seconds(block['elapsed_s'])}")
    print(f"native / dummy wall time: {native['wall_s'] / dummy['wall_s']:.3f}; rollout time: "
          f"{native['rollout_s'] / dummy['rollout_s']:.3f}; same trained policy: {same}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": block, "ppo_kwargs": {**PPO_KWARGS, "n_steps": args.n_steps}, "results": rows,
                       "same_policy": same}, fh, indent=2)


if __name__ == "__main__":
    main()
