"""The native vector env on a machine it shares: env-steps/s with and without a
competing busy process, under OpenMP's wait policies.

    python benchmarks/shared_machine.py [--num-envs 256 4096] [--rounds 3] [--json out.json]
                                        [--table runs/shared_machine.md]

numba's OpenMP threads spin at the end of each parallel region before they sleep.
When another process holds a core, a spinning thread takes CPU time from the very
thread it waits for, and a step can take ten times longer. libgomp reads its wait
policy from the environment when it loads, so every configuration runs in a child
process of its own:

* ``default``: libgomp's default (spin for a while, then sleep);
* ``OMP_WAIT_POLICY=passive``: sleep at once;
* ``GOMP_SPINCOUNT=10000``: spin briefly, then sleep.

Each is measured with the machine as it is (``idle``) and with one busy-looping
process started beside it (``one core busy``). Rounds interleave the configurations;
the table gives the median over rounds of each child's best of 5 runs. The machine
(CPU, vector extension, load, versions) and the estimated run time are printed first
and kept in the JSON and in the header line of the Markdown table (``--table``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

POLICIES = {
    "default": {},
    "OMP_WAIT_POLICY=passive": {"OMP_WAIT_POLICY": "passive"},
    "GOMP_SPINCOUNT=10000": {"GOMP_SPINCOUNT": "10000"},
}
LOADS = ("idle", "one core busy")
PROG = "benchmarks/shared_machine.py"
#: Seconds of one child process (its imports, warm-up and 2M env-steps) on a loaded
#: 2-core AMD EPYC, for the run-time estimate (7 children in 49 s at load 4.9).
ESTIMATE_CHILD_S = 7.0


def estimate_seconds(num_envs: list[int], rounds: int) -> float:
    """A rough run time: the cache-filling child, then every row of every round."""
    return ESTIMATE_CHILD_S * (1 + rounds * len(num_envs) * len(POLICIES) * len(LOADS))


def table_lines(rates: dict[tuple[str, str, int], list[float]], num_envs: list[int]) -> list[str]:
    """The Markdown table: the median env-steps/s of each wait policy, size and load."""
    lines = ["| wait policy | N | " + " | ".join(LOADS) + " |", "|---|---:|" + "---:|" * len(LOADS)]
    for n in num_envs:
        for policy in POLICIES:
            name = policy if policy == "default" else f"`{policy}`"
            lines.append(f"| {name} | {n:,} | " + " | ".join(
                f"{statistics.median(rates[(policy, load, n)]):,.0f}" for load in LOADS) + " |")
    return lines


def child(num_envs: int) -> float:
    import gymnasium as gym
    import numpy as np

    import bicycle_env  # noqa: F401  (registers the ids)

    env = gym.make_vec("BicyclePlanar-v0", num_envs, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    bank = np.random.default_rng(0).uniform(-1.0, 1.0, (64, num_envs, 2)).astype(np.float32)
    calls = max(20, 400_000 // num_envs)
    for k in range(20):
        env.step(bank[k % 64])
    best = 0.0
    for _ in range(5):
        start = time.perf_counter()
        for k in range(calls):
            env.step(bank[k % 64])
        best = max(best, calls * num_envs / (time.perf_counter() - start))
    env.close()
    return best


def measure(policy: str, load: str, num_envs: int) -> float:
    env = {key: value for key, value in os.environ.items() if key not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(POLICIES[policy])
    busy = None
    if load == "one core busy":
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        out = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", str(num_envs)], env=env,
                             check=True, capture_output=True, text=True).stdout
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    return float(out.strip().splitlines()[-1])


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        print(child(int(sys.argv[2])))
        return
    from bicycle_env.common.cli import HelpFormatter, output_file, positive_int

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import machine

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--num-envs", nargs="+", type=positive_int, default=[256, 4096], help="vector env sizes")
    parser.add_argument("--rounds", type=positive_int, default=3, help="interleaved rounds over all rows")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    parser.add_argument("--table", type=output_file, default="runs/shared_machine.md",
                        help="write the Markdown table (with the machine in its header line) to this file")
    args = parser.parse_args()
    block = machine.start(PROG, estimate_seconds(args.num_envs, args.rounds))

    measure("default", "idle", args.num_envs[0])  # fill numba's cache before anything is timed
    rates: dict[tuple[str, str, int], list[float]] = {}
    for r in range(args.rounds):
        for num_envs in args.num_envs:
            for load in LOADS:
                for policy in POLICIES:
                    rate = measure(policy, load, num_envs)
                    rates.setdefault((policy, load, num_envs), []).append(rate)
        print(f"round {r + 1}/{args.rounds} done", flush=True)

    print(f"\nnative BicyclePlanar-v0, random actions, env-steps/s (median of {args.rounds} rounds), "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f} at the end")
    header = f"{'wait policy':26s} {'N':>6s}" + "".join(f" {load:>14s}" for load in LOADS)
    print(header)
    for num_envs in args.num_envs:
        for policy in POLICIES:
            cells = "".join(f" {statistics.median(rates[(policy, load, num_envs)]):14,.0f}" for load in LOADS)
            print(f"{policy:26s} {num_envs:6d}{cells}")
    machine.finish(block)
    print(f"took {machine.format_seconds(block['elapsed_s'])}")
    machine.write_table(args.table, block, table_lines(rates, args.num_envs))
    if args.json:
        rows = [{"policy": p, "load": load, "num_envs": n, "rates": v} for (p, load, n), v in rates.items()]
        with open(args.json, "w") as fh:
            json.dump({"machine": block, "date": block["date"], "rows": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
