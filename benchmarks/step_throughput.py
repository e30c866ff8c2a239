"""Single-env step throughput through ``gymnasium.make``, beside Gymnasium's
``Pendulum-v1`` and ``CartPole-v1`` measured in the same run (and, when installed,
highway-env's ``lane-keeping-v0``).

    python benchmarks/step_throughput.py [--steps 100000] [--repeats 3] [--json out.json]
                                         [--table runs/step_throughput.md]

Each env steps through pre-sampled random actions (so sampling cost is not timed),
resetting on termination or truncation; the envs take turns run by run, and the best
of each env's ``--repeats`` runs is reported,
with its ratio to ``Pendulum-v1`` and to ``CartPole-v1``: the absolute rate follows
the CPU, the ratios much less, so they tell a reader on another CPU what to expect.
The machine (CPU, vector extension, load, versions) is printed first and recorded
in the JSON and in the table file's header line.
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
from bicycle_env.common.cli import HelpFormatter, output_file, positive_int

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import machine  # noqa: E402

PROG = "benchmarks/step_throughput.py"
#: The reference envs every row is divided by, measured in the same run.
REFERENCES = ("Pendulum-v1", "CartPole-v1")
#: Seconds per step (the timed steps and the 200 warm-up steps) used for the run-time
#: estimate: the rates of a loaded 2-core AMD EPYC, rounded down (a faster or idle
#: CPU finishes sooner), plus seconds per env for making it and loading its kernels.
ESTIMATE_S_PER_STEP = {"Pendulum-v1": 1 / 60_000, "CartPole-v1": 1 / 150_000, "lane-keeping-v0": 1 / 4_000}
ESTIMATE_S_PER_STEP_BICYCLE = 1 / 70_000
ESTIMATE_S_PER_ENV = 0.5
WARMUP_STEPS = 200


class TimedEnv:
    """One row's env, made and warmed up (JIT, caches), with its pre-sampled actions."""

    def __init__(self, env_id: str, steps: int, **kwargs):
        self.env = gym.make(env_id, **kwargs)
        self.steps = steps
        rng = np.random.default_rng(0)
        space = self.env.action_space
        if isinstance(space, gym.spaces.Discrete):
            self.actions = rng.integers(0, space.n, size=1024)
        else:
            self.actions = rng.uniform(space.low, space.high, size=(1024,) + space.shape).astype(space.dtype)
        self.env.reset(seed=0)
        for k in range(WARMUP_STEPS):
            _, _, terminated, truncated, _ = self.env.step(self.actions[k % 1024])
            if terminated or truncated:
                self.env.reset()

    def run(self) -> float:
        """Steps/s of one timed run of ``steps`` steps from a seeded reset."""
        env, actions = self.env, self.actions
        env.reset(seed=0)
        start = time.perf_counter()
        for k in range(self.steps):
            _, _, terminated, truncated, _ = env.step(actions[k & 1023])
            if terminated or truncated:
                env.reset()
        return self.steps / (time.perf_counter() - start)


def steps_per_second(env_id: str, steps: int, repeats: int, **kwargs) -> float:
    """The best of ``repeats`` timed runs of one env (for a table of its own rows)."""
    row = TimedEnv(env_id, steps, **kwargs)
    rate = best_rates([row], repeats)[0]
    row.env.close()
    return rate


def best_rates(timed: list[TimedEnv], repeats: int) -> list[float]:
    """The best of ``repeats`` runs of each env, the envs taking turns run by run, so
    that a spell of a slower host weighs on every row alike, not on one."""
    best = [0.0] * len(timed)
    for _ in range(repeats):
        for k, row in enumerate(timed):
            best[k] = max(best[k], row.run())
    return best


def cases(steps: int, highway: bool) -> list[tuple[str, dict, int]]:
    """(id, make kwargs, timed steps) of every row, the references first."""
    out = [(env_id, {}, steps) for env_id in REFERENCES] + [
        ("BicyclePlanar-v0", {}, steps),
        ("BicyclePlanarNonlinear-v0", {}, steps),
        ("BicyclePlanar-v0", {"road": None}, steps),
    ]
    if highway:
        out.append(("lane-keeping-v0", {}, max(steps // 20, 2000)))
    return out


def estimate_seconds(steps: int, repeats: int, highway: bool = False) -> float:
    """A rough run time from the arguments (see ``ESTIMATE_S_PER_STEP``)."""
    return sum(ESTIMATE_S_PER_ENV + (WARMUP_STEPS + n * repeats)
               * ESTIMATE_S_PER_STEP.get(env_id, ESTIMATE_S_PER_STEP_BICYCLE)
               for env_id, _, n in cases(steps, highway))


def label_of(env_id: str, kwargs: dict) -> str:
    return env_id + ("" if not kwargs else " " + ",".join(f"{k}={v}" for k, v in kwargs.items()))


def table_lines(rows: list[dict]) -> list[str]:
    """The Markdown table of the rows (their rates and ratios)."""
    lines = ["| env (`gymnasium.make`) | steps/s | x Pendulum-v1 | x CartPole-v1 |", "|---|---:|---:|---:|"]
    for row in rows:
        lines.append(machine.markdown_row([
            f"`{row['env']}`", f"{row['steps_per_s']:,.0f}", f"{row['x_pendulum']:.2f}", f"{row['x_cartpole']:.2f}"]))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--steps", type=positive_int, default=100_000, help="steps per timed run")
    parser.add_argument("--repeats", type=positive_int, default=3, help="timed runs per env (the best is reported)")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    parser.add_argument("--table", type=output_file, default="runs/step_throughput.md",
                        help="write the Markdown table (with the machine in its header line) to this file")
    args = parser.parse_args()

    try:
        import highway_env

        gym.register_envs(highway_env)
        highway = True
    except ImportError:
        highway = False
    block = machine.start(PROG, estimate_seconds(args.steps, args.repeats, highway))
    if not highway:
        print("highway-env not installed: skipping lane-keeping-v0")

    rows_cases = cases(args.steps, highway)
    timed = [TimedEnv(env_id, steps, **kwargs) for env_id, kwargs, steps in rows_cases]
    rates = best_rates(timed, args.repeats)
    for row in timed:
        row.env.close()
    rows = [{"env": label_of(env_id, kwargs), "steps_per_s": rate}
            for (env_id, kwargs, _), rate in zip(rows_cases, rates)]
    pendulum, cartpole = rows[0]["steps_per_s"], rows[1]["steps_per_s"]
    for row in rows:
        row["x_pendulum"] = row["steps_per_s"] / pendulum
        row["x_cartpole"] = row["steps_per_s"] / cartpole
    machine.finish(block)

    print(f"\n{'env (gymnasium.make)':40s} {'steps/s':>12s} {'x Pendulum':>11s} {'x CartPole':>11s}")
    for row in rows:
        print(f"{row['env']:40s} {row['steps_per_s']:12,.0f} {row['x_pendulum']:11.2f} {row['x_cartpole']:11.2f}")
    print(f"took {block['elapsed_s']:.1f} s, load average at the end {block['load_average_end'][0]:.2f}")
    machine.write_table(args.table, block, table_lines(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": block, "results": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
