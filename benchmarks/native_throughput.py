"""Env-steps per second of the native vector env for chosen ids and sizes only: the
``native`` rows of benchmarks/vector_throughput.py (same measurement, same policies),
without the rest of that script's table.

    python benchmarks/native_throughput.py [--ids BicyclePlanarNonlinear-v0 ...]
                                           [--num-envs 4096 ...] [--rounds 3] [--repeats 3]

``--rounds`` repeats the whole sweep, interleaving the ids, so that ids compared on a
shared, noisy machine see the same background load; every round's rate is printed,
then the best per row.

``--cpu-time`` also reports env-steps per second of this process's CPU time (all its
threads together), random actions: on a machine whose other processes take the cores
away, wall-clock rates mostly measure them; the CPU-time rate measures the work per
env-step (run with NUMBA_NUM_THREADS=1 to compare it with a single core's wall rate).

The machine (CPU, vector extension, load, versions) and the estimated run time are
printed first.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env.common.cli import HelpFormatter, positive_int
from bicycle_env.envs.registration import native_env_id

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import machine  # noqa: E402
from vector_throughput import TARGET_ENV_STEPS, calls_for, vector_steps_per_second  # noqa: E402


def cpu_steps_per_second(env: gym.vector.VectorEnv, calls: int, repeats: int) -> float:
    """Best-of-``repeats`` env-steps per CPU-second of ``env.step`` under random actions
    (autoreset rows, which are not simulated, are not counted)."""
    n = env.num_envs
    bank = np.random.default_rng(0).uniform(-1.0, 1.0, (8, n, env.single_action_space.shape[0]))
    bank = bank.astype(np.float32)
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=0)
        pending = np.zeros(n, dtype=bool)
        simulated = 0
        start = time.process_time()
        for k in range(calls):
            _, _, terminated, truncated, _ = env.step(bank[k % len(bank)])
            simulated += n - int(np.count_nonzero(pending))
            pending = terminated | truncated
        best = max(best, simulated / (time.process_time() - start))
    return best


PROG = "benchmarks/native_throughput.py"
#: For the run-time estimate: env-steps/s of a loaded 2-core AMD EPYC, rounded down,
#: and seconds per env made.
ESTIMATE_RATE = 2_500_000
ESTIMATE_S_PER_ENV = 1.0


def estimate_seconds(ids: list[str], sizes: list[int], policies: list[str], rounds: int, repeats: int,
                     cpu_time: bool) -> float:
    """A rough run time from the arguments."""
    timed = len(policies) + (1 if cpu_time else 0)
    steps = sum(calls_for(n, TARGET_ENV_STEPS) * n for n in sizes) * len(ids) * timed * repeats * rounds
    return steps / ESTIMATE_RATE + ESTIMATE_S_PER_ENV * len(ids) * len(sizes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--ids", nargs="+", type=native_env_id,
                        default=["BicyclePlanar-v0", "BicyclePlanarNonlinear-v0"], help="env ids to measure")
    parser.add_argument("--num-envs", nargs="+", type=positive_int, default=[4096], help="vector env sizes")
    parser.add_argument("--policies", nargs="+", default=["random", "lane-keeper"],
                        choices=["random", "lane-keeper"], help="action sources")
    parser.add_argument("--rounds", type=positive_int, default=3, help="sweeps over all rows")
    parser.add_argument("--repeats", type=positive_int, default=3, help="best of this many runs per round")
    parser.add_argument("--cpu-time", action="store_true", help="also env-steps per CPU-second")
    args = parser.parse_args()
    block = machine.start(PROG, estimate_seconds(args.ids, args.num_envs, args.policies, args.rounds,
                                                 args.repeats, args.cpu_time))
    best: dict[tuple, float] = {}
    envs = {(i, n): gym.make_vec(i, n, vectorization_mode="vector_entry_point")
            for i in args.ids for n in args.num_envs}
    for round_ in range(args.rounds):
        for (env_id, n), env in envs.items():
            for policy in args.policies:
                rate = vector_steps_per_second(env, policy, calls_for(n, TARGET_ENV_STEPS),
                                               args.repeats)["steps_per_s"]
                key = (env_id, n, policy)
                best[key] = max(best.get(key, 0.0), rate)
                print(f"round {round_ + 1}  {env_id:28s} N={n:<6d} {policy:12s} {rate:14,.0f} steps/s",
                      flush=True)
            if args.cpu_time:
                rate = cpu_steps_per_second(env, calls_for(n, TARGET_ENV_STEPS), args.repeats)
                key = (env_id, n, "random, per CPU-s")
                best[key] = max(best.get(key, 0.0), rate)
                print(f"round {round_ + 1}  {env_id:28s} N={n:<6d} {'random':12s} {rate:14,.0f} steps "
                      "per CPU-second", flush=True)
    for env in envs.values():
        env.close()
    machine.finish(block)
    print(f"load average at end: {block['load_average_end']}; took {machine.format_seconds(block['elapsed_s'])}")
    print(f"\n{'id':28s} {'N':>6s} {'policy':18s} {'best env-steps/s':>17s}")
    for (env_id, n, policy), rate in best.items():
        print(f"{env_id:28s} {n:6d} {policy:18s} {rate:17,.0f}")


if __name__ == "__main__":
    main()
