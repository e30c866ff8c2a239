"""Single-env step throughput through ``gymnasium.make``, beside Gymnasium's
``Pendulum-v1`` and (when installed) highway-env's ``lane-keeping-v0``.

    python benchmarks/step_throughput.py [--steps 100000] [--repeats 3] [--json out.json]

Each env steps through pre-sampled random actions (so sampling cost is not timed),
resetting on termination or truncation; the best of ``--repeats`` runs is reported.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env.common.cli import HelpFormatter, output_file, positive_int


def steps_per_second(env_id: str, steps: int, repeats: int, **kwargs) -> float:
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(1024,) + env.action_space.shape).astype(env.action_space.dtype)
    env.reset(seed=0)
    for k in range(200):  # warm-up: JIT, caches
        _, _, terminated, truncated, _ = env.step(actions[k % 1024])
        if terminated or truncated:
            env.reset()
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=0)
        start = time.perf_counter()
        for k in range(steps):
            _, _, terminated, truncated, _ = env.step(actions[k & 1023])
            if terminated or truncated:
                env.reset()
        best = max(best, steps / (time.perf_counter() - start))
    env.close()
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--steps", type=positive_int, default=100_000, help="steps per timed run")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed runs per env (the best is reported)")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    args = parser.parse_args()

    rows = []
    cases = [
        ("Pendulum-v1", {}, args.steps),
        ("BicyclePlanar-v0", {}, args.steps),
        ("BicyclePlanarNonlinear-v0", {}, args.steps),
        ("BicyclePlanar-v0", {"road": None}, args.steps),
    ]
    try:
        import highway_env  # noqa: F401

        gym.register_envs(highway_env)
        cases.append(("lane-keeping-v0", {}, max(args.steps // 20, 2000)))
    except ImportError:
        print("highway-env not installed: skipping lane-keeping-v0")
    for env_id, kwargs, steps in cases:
        rate = steps_per_second(env_id, steps, args.repeats, **kwargs)
        label = env_id + ("" if not kwargs else " " + ",".join(f"{k}={v}" for k, v in kwargs.items()))
        rows.append({"env": label, "steps_per_s": rate})

    pendulum = rows[0]["steps_per_s"]
    highway = next((r["steps_per_s"] for r in rows if r["env"] == "lane-keeping-v0"), None)
    print(f"\n{'env (gymnasium.make)':40s} {'steps/s':>12s} {'x Pendulum':>11s} {'x highway':>10s}")
    for row in rows:
        rel_h = f"{row['steps_per_s'] / highway:10.1f}" if highway else f"{'-':>10s}"
        print(f"{row['env']:40s} {row['steps_per_s']:12,.0f} {row['steps_per_s'] / pendulum:11.2f} {rel_h}")
    if args.json:
        meta = {"date": time.strftime("%Y-%m-%d"), "machine": platform.machine(),
                "processor": platform.processor(), "python": platform.python_version()}
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "results": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
