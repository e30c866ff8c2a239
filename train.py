"""Train a PPO lane-keeping agent on BicyclePlanar-v0 and judge it against the
classical baselines on held-out roads.

    python train.py                      # the default run (2-5 minutes on 2 cores)
    python train.py --tire nonlinear --timesteps 500000 --out runs/nonlinear

It writes to ``--out`` (default ``runs/ppo_<tire>``):

* ``model.zip`` (stable-baselines3 PPO) and ``vecnormalize.pkl`` (observation
  statistics): the policy acts on ``gymnasium.make("BicyclePlanar-v0")``
  observations normalised with them (``agents.evaluate.PPOPolicy.load`` does it);
* ``config.json``: every setting of the run;
* ``eval.json``: the agent and the LQR and pure-pursuit baselines on the same 20
  held-out roads (seeds 10000-10019) on the tire model it trained on, and the agent
  on the other tire model, untrained there; the table is also printed;
* ``lap.png``: road, PPO and LQR paths and lateral error over distance of one lap;
* ``tb/``: TensorBoard logs (reward, losses, periodic evaluation, and the vehicle
  metrics ``vehicle/gacc`` and ``vehicle/kus`` when available).

Re-evaluate a saved agent, on either tire model, with a frame strip or video::

    python -m agents.evaluate runs/ppo_linear --tire nonlinear --video
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from agents.evaluate import TIRE_ENV_IDS as ENV_IDS

OTHER_TIRE = {"linear": "nonlinear", "nonlinear": "linear"}
#: Seed offset of the periodic-evaluation env: its roads never meet the held-out ones.
PERIODIC_EVAL_SEED_OFFSET = 20_000


@dataclass
class PPOSettings:
    """PPO hyperparameters (stable-baselines3 names). Tuning notes are in the README."""

    n_steps: int = 512             # per env; 8 envs -> 4096 transitions per update
    batch_size: int = 512
    n_epochs: int = 5
    learning_rate: float = 3e-4    # at the start; decays linearly to 0 by the end
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    log_std_init: float = -1.0     # initial action std 0.37: early episodes survive longer


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=1_000_000, help="environment steps to train for")
    parser.add_argument("--tire", choices=sorted(ENV_IDS), default="linear", help="tire model to train on")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=8, help="parallel training envs")
    parser.add_argument("--vector", choices=["dummy", "subproc", "native"], default="dummy",
                        help="how the training envs are vectorised (native: the batched "
                             "BicyclePlanarVectorEnv through bicycle_env.sb3)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default runs/ppo_<tire>)")
    parser.add_argument("--eval-every", type=int, default=100_000, help="steps between periodic evaluations")
    parser.add_argument("--eval-episodes", type=int, default=20, help="held-out roads in the final evaluation")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (1 leaves the other core to the envs and evaluation)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.timesteps < 1 or args.n_envs < 1 or args.eval_episodes < 1:
        parser.error("--timesteps, --n-envs and --eval-episodes must be positive")
    if args.out is None:
        args.out = Path("runs") / f"ppo_{args.tire}"
    return args


def make_training_env(env_id: str, n_envs: int, seed: int, vector: str):
    from bicycle_env.sb3 import make_sb3_vec_env

    return make_sb3_vec_env(env_id, n_envs, seed, vector=vector)


def vehicle_metric_callbacks() -> list:
    """The online Gacc and K_us callback (logs ``vehicle/gacc``, ``vehicle/kus``)."""
    from bicycle_env.callbacks import HandlingMetricsCallback

    return [HandlingMetricsCallback()]


def train(args: argparse.Namespace, settings: PPOSettings | None = None) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.vec_env import VecNormalize

    import bicycle_env  # noqa: F401  (registers the ids)

    torch.set_num_threads(args.threads)
    env_id = ENV_IDS[args.tire]
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    settings = settings or PPOSettings()
    config = {"env_id": env_id, "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
              "ppo": asdict(settings), "normalize_observations": True, "normalize_rewards": True,
              "bicycle_env_version": bicycle_env.__version__, "machine": platform.machine(),
              "python": platform.python_version(), "torch": torch.__version__}
    (out / "config.json").write_text(json.dumps(config, indent=2))

    venv = VecNormalize(make_training_env(env_id, args.n_envs, args.seed, args.vector),
                        norm_obs=True, norm_reward=True, gamma=settings.gamma)
    # Periodic evaluation on seeds clear of the held-out roads (10000-10019).
    eval_venv = VecNormalize(make_training_env(env_id, 1, args.seed + PERIODIC_EVAL_SEED_OFFSET, "dummy"),
                             norm_obs=True, norm_reward=False, training=False)
    ppo_kwargs = asdict(settings)
    policy_kwargs = {"net_arch": ppo_kwargs.pop("net_arch"), "log_std_init": ppo_kwargs.pop("log_std_init")}
    initial_lr = ppo_kwargs.pop("learning_rate")
    model = PPO("MlpPolicy", venv, policy_kwargs=policy_kwargs, seed=args.seed, device="cpu",
                tensorboard_log=str(out / "tb"), verbose=0,
                learning_rate=lambda remaining: initial_lr * remaining, **ppo_kwargs)
    callbacks = [EvalCallback(eval_venv, n_eval_episodes=3, eval_freq=max(args.eval_every // args.n_envs, 1),
                              deterministic=True, best_model_save_path=None, verbose=0)]
    callbacks += vehicle_metric_callbacks()
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=CallbackList(callbacks),
                progress_bar=not args.no_progress, tb_log_name="ppo")
    train_seconds = time.perf_counter() - start
    model.save(out / "model.zip")
    venv.save(str(out / "vecnormalize.pkl"))
    venv.close()
    eval_venv.close()
    return {"train_seconds": train_seconds, "steps_per_second": args.timesteps / train_seconds}


def evaluate_run(args: argparse.Namespace, timing: dict) -> dict:
    from agents.evaluate import (
        HELD_OUT_SEED_START,
        PPOPolicy,
        compare,
        evaluate,
        format_table,
        plot_first_lap,
        to_json_dict,
    )

    env_id = ENV_IDS[args.tire]
    seeds = range(HELD_OUT_SEED_START, HELD_OUT_SEED_START + args.eval_episodes)
    policy = PPOPolicy.load(args.out, env_id)
    start = time.perf_counter()
    results = compare({"ppo": policy, "lqr": "lqr", "pure_pursuit": "pure_pursuit"}, env_id=env_id,
                      seeds=seeds, keep_trajectories=True)
    other = OTHER_TIRE[args.tire]
    untrained = evaluate(policy, env_id=ENV_IDS[other], seeds=seeds, name=f"ppo on {other} (untrained)")
    lqr_other = evaluate("lqr", env_id=ENV_IDS[other], seeds=seeds, name=f"lqr on {other}")
    eval_seconds = time.perf_counter() - start
    table = {**results, untrained["name"]: untrained, lqr_other["name"]: lqr_other}
    print(f"\n{env_id}: {args.eval_episodes} held-out roads (seeds {seeds[0]}-{seeds[-1]})")
    print(format_table(table))
    plot_first_lap(results, args.out / "lap.png", agents=["ppo", "lqr"])
    report = to_json_dict(table, env_id=env_id, tire=args.tire, **timing, eval_seconds=eval_seconds)
    (args.out / "eval.json").write_text(json.dumps(report, indent=2, sort_keys=True))
    ratio = results["ppo"]["summary"]["rms_lateral_error"] / results["lqr"]["summary"]["rms_lateral_error"]
    print(f"\nPPO / LQR RMS lateral error: {ratio:.2f}   training {timing['train_seconds']:.0f} s "
          f"({timing['steps_per_second']:.0f} steps/s), evaluation {eval_seconds:.0f} s")
    print(f"wrote {args.out}/model.zip, vecnormalize.pkl, config.json, eval.json, lap.png")
    return report


def main(argv=None) -> int:
    # Keep numpy/BLAS from oversubscribing the two cores PPO and the envs share.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    args = parse_args(argv)
    timing = train(args)
    evaluate_run(args, timing)
    return 0


if __name__ == "__main__":  # the guard SubprocVecEnv needs
    raise SystemExit(main())
