"""Train PPO on the native vector env with Ray RLlib, on this machine or a Ray cluster.

Every env runner builds its envs with
``gym.make_vec("bicycle_env:BicyclePlanar-v0", num_envs=E, vectorization_mode="vector_entry_point")``:
one :class:`~bicycle_env.BicyclePlanarVectorEnv` that steps its E vehicles in one
compiled call, so a runner's CPU goes to the policy rather than to a Python loop over
envs. Scale out with more runners (one per CPU, across the cluster's nodes) and more
vehicles per runner.

Install (on every node of a cluster, or pass ``--ship-package``)::

    pip install "bicycle-env[rllib]"      # from a checkout: pip install -e ".[rllib]"

Run::

    # this machine: a local Ray instance, 2 runners of 64 vehicles each
    python examples/rllib_cluster.py --num-env-runners 2 --envs-per-runner 64 --iterations 20

    # a cluster started with `ray start --head` / `ray start --address=HEAD:6379`
    python examples/rllib_cluster.py --address auto --num-env-runners 32 --envs-per-runner 256 \\
        --iterations 200 --checkpoint-dir /shared/ckpt/bicycle_ppo

Each iteration prints the sampled env steps, the mean episode return and the
throughput; the policy is checkpointed every ``--checkpoint-every`` iterations and at
the end (restore with ``ray.rllib.algorithms.algorithm.Algorithm.from_checkpoint``).

Episodes end when the vehicle leaves the lane, spins or reaches the road's end, and
are truncated after ``--max-episode-steps`` control periods of 0.05 s (1000 = 50 s).
"""

from __future__ import annotations

import argparse
import os
import time

from bicycle_env.common.cli import (
    HelpFormatter,
    nonnegative_int,
    output_dir,
    positive_float,
    positive_int,
)

#: Registered ids with a native vector env.
ENV_IDS = ("BicyclePlanar-v0", "BicyclePlanarNonlinear-v0")


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--address", default=None,
                        help='Ray cluster address ("auto" to join the running cluster); default: '
                             "start a local Ray instance")
    parser.add_argument("--env-id", default=ENV_IDS[0], choices=ENV_IDS, help="env id (both have a native vector env)")
    parser.add_argument("--num-env-runners", type=nonnegative_int, default=2,
                        help="remote env runners (0: sample in the driver process)")
    parser.add_argument("--envs-per-runner", type=positive_int, default=64,
                        help="vehicles per env runner, stepped as one batch")
    parser.add_argument("--num-learners", type=nonnegative_int, default=0,
                        help="remote learners (0: learn in the driver process)")
    parser.add_argument("--iterations", type=positive_int, default=20, help="training iterations")
    parser.add_argument("--train-batch", type=positive_int, default=16_384, help="env steps per iteration")
    parser.add_argument("--minibatch", type=positive_int, default=1024, help="env steps per SGD minibatch")
    parser.add_argument("--epochs", type=positive_int, default=8, help="passes over each iteration's batch")
    parser.add_argument("--lr", type=positive_float, default=3e-4, help="learning rate")
    parser.add_argument("--max-episode-steps", type=positive_int, default=1000, help="truncation [steps of 0.05 s]")
    parser.add_argument("--road", default="random",
                        choices=("random", "straight", "circle", "double_lane_change"), help="road of every episode")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="RLlib seed")
    parser.add_argument("--checkpoint-dir", type=output_dir, default=None,
                        help="where to save checkpoints (a path every node can reach on a cluster)")
    parser.add_argument("--checkpoint-every", type=positive_int, default=10, help="iterations between checkpoints")
    parser.add_argument("--ship-package", action="store_true",
                        help="upload this checkout's bicycle_env to the workers (runtime_env "
                             "py_modules) instead of installing it on every node")
    args = parser.parse_args(argv)
    if args.minibatch > args.train_batch:
        parser.error(f"--minibatch {args.minibatch} is larger than --train-batch {args.train_batch}")
    return args


def build_config(args: argparse.Namespace):
    """The PPOConfig of the run (new API stack)."""
    from ray.rllib.algorithms.ppo import PPOConfig

    return (
        PPOConfig()
        # "module:ID" makes every runner import bicycle_env (which registers the ids)
        # before gym.make_vec looks the id up.
        .environment(f"bicycle_env:{args.env_id}",
                     env_config={"road": args.road, "max_episode_steps": args.max_episode_steps})
        .env_runners(num_env_runners=args.num_env_runners,
                     num_envs_per_env_runner=args.envs_per_runner,
                     gym_env_vectorize_mode="vector_entry_point")
        .learners(num_learners=args.num_learners)
        .training(train_batch_size_per_learner=args.train_batch, minibatch_size=args.minibatch,
                  num_epochs=args.epochs, lr=args.lr)
        .debugging(seed=args.seed)
    )


def main(argv=None) -> None:
    args = parse_args(argv)
    try:
        import ray
        import ray.rllib  # noqa: F401
    except ModuleNotFoundError as err:
        raise SystemExit(f"{__file__}: needs Ray RLlib ({err}); install it with: pip install -e \".[rllib]\"") from None

    runtime_env = None
    if args.ship_package:
        import bicycle_env

        runtime_env = {"py_modules": [bicycle_env]}
    ray.init(address=args.address, runtime_env=runtime_env, include_dashboard=False)
    algo = build_config(args).build_algo()
    checkpoint_dir = os.path.abspath(args.checkpoint_dir) if args.checkpoint_dir else None
    try:
        print(f"{'iter':>5s} {'env steps':>11s} {'return':>9s} {'ep len':>7s} {'steps/s':>9s}")
        for iteration in range(1, args.iterations + 1):
            start = time.perf_counter()
            result = algo.train()
            runners = result.get("env_runners", {})
            steps = runners.get("num_env_steps_sampled", 0)
            print(f"{iteration:5d} {int(runners.get('num_env_steps_sampled_lifetime', 0)):11d} "
                  f"{runners.get('episode_return_mean', float('nan')):9.2f} "
                  f"{runners.get('episode_len_mean', float('nan')):7.1f} "
                  f"{steps / (time.perf_counter() - start):9.0f}", flush=True)
            if checkpoint_dir and (iteration % args.checkpoint_every == 0 or iteration == args.iterations):
                path = algo.save_to_path(os.path.join(checkpoint_dir, f"iter_{iteration:05d}"))
                print(f"checkpoint: {path}", flush=True)
    finally:
        algo.stop()
        ray.shutdown()


if __name__ == "__main__":
    main()
