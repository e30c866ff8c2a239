"""Frames per second of ``render_mode="rgb_array"``: the single env, Gymnasium's
SyncVectorEnv of single envs, and the native vector env, which draws one frame per
sub-env with one shared renderer (the layout Gymnasium's vector wrappers need).

    python benchmarks/render_throughput.py [--num-envs 16] [--renders 50] [--repeats 3] [--json out.json]
                                           [--table runs/render_throughput.md]

Each row steps its env once (random actions) and renders, ``--renders`` times; the
best of ``--repeats`` runs is reported as sub-env frames per second and as vector
renders (one frame for every sub-env) per second. The machine (CPU, vector
extension, load, versions) and the estimated run time are printed first and kept in
the JSON and in the header line of the Markdown table (``--table``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env.common.cli import HelpFormatter, output_file, positive_int, require_extras

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import machine  # noqa: E402

ENV_ID = "BicyclePlanar-v0"
PROG = "benchmarks/render_throughput.py"
#: For the run-time estimate (a loaded 2-core AMD EPYC, rounded down): frames per
#: second of one renderer, and seconds per env made (pygame, fonts, roads).
ESTIMATE_FRAMES_PER_S = 250
ESTIMATE_S_PER_ENV = 2.0


def estimate_seconds(num_envs: int, renders: int, repeats: int) -> float:
    """A rough run time: the single env's frames and both vector envs' sub-env frames."""
    frames = (renders * repeats + 1) * (1 + 2 * num_envs)
    return frames / ESTIMATE_FRAMES_PER_S + 3 * ESTIMATE_S_PER_ENV


def renders_per_second(make, num_envs: int, renders: int, repeats: int) -> float:
    """Best rate of step-then-render cycles of the env ``make()`` builds."""
    env = make()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.2, 0.2, (renders,) + env.action_space.shape).astype(np.float32)
    env.reset(seed=0)
    env.render()  # warm-up: pygame, fonts, the compiled kernels
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=0)
        start = time.perf_counter()
        for k in range(renders):
            env.step(actions[k])
            frames = env.render()
        best = max(best, renders / (time.perf_counter() - start))
    count = len(frames) if isinstance(frames, (tuple, list)) else 1
    assert count == num_envs, (count, num_envs)
    env.close()
    return best


def main(argv=None) -> None:
    require_extras("benchmarks/render_throughput.py", {"pygame": "render"})
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--num-envs", type=positive_int, default=16, help="sub-envs of the vector envs")
    parser.add_argument("--renders", type=positive_int, default=50, help="step-and-render cycles per timed run")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed runs per row (the best is reported)")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    parser.add_argument("--table", type=output_file, default="runs/render_throughput.md",
                        help="write the Markdown table (with the machine in its header line) to this file")
    args = parser.parse_args(argv)
    block = machine.start(PROG, estimate_seconds(args.num_envs, args.renders, args.repeats),
                          argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    n = args.num_envs
    rows = [
        ("single env, gym.make", 1,
         lambda: gym.make(ENV_ID, render_mode="rgb_array")),
        (f"SyncVectorEnv, {n} envs", n,
         lambda: gym.make_vec(ENV_ID, n, vectorization_mode="sync", render_mode="rgb_array")),
        (f"native vector env, {n} envs", n,
         lambda: gym.make_vec(ENV_ID, n, vectorization_mode="vector_entry_point", render_mode="rgb_array")),
    ]
    results = []
    lines = ["| env | renders/s | sub-env frames/s |", "|---|---:|---:|"]
    print("\n".join(lines))
    for name, count, make in rows:
        rate = renders_per_second(make, count, args.renders, args.repeats)
        results.append({"env": name, "num_envs": count, "renders_per_s": rate, "frames_per_s": rate * count})
        lines.append(f"| {name} | {rate:,.1f} | {rate * count:,.0f} |")
        print(lines[-1])
    machine.finish(block)
    print(f"took {machine.format_seconds(block['elapsed_s'])}")
    machine.write_table(args.table, block, lines)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": block, "rows": results, "renders": args.renders, "repeats": args.repeats},
                      f, indent=1)


if __name__ == "__main__":
    main()
