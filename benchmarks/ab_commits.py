"""A/B of two commits on this machine: the single env through ``gymnasium.make`` and
the native vector env at 4,096 envs, old and new alternating round by round.

    python benchmarks/ab_commits.py OLD [NEW] [--rounds 10] [--env-id ID] [--json out.json]
                                    [--table runs/ab_commits.md]

Each commit is checked out into a temporary git worktree (NEW defaults to the
working tree itself, uncommitted changes included) and measured by this same
script in a child process, so both sides run the same harness against their own
package through its public API. The first round of each side fills its numba
cache and is not counted. Alternating rounds puts both sides under the same load
drift; the table gives every round, the medians, and the median of the per-round
ratios (new / old), which is the number to quote on a noisy machine.

Rows:

* ``single``: env-steps/s of ``gym.make(ID)`` under uniformly
  random actions, resetting on termination (as benchmarks/step_throughput.py);
* ``native-4096``: env-steps/s of ``gym.make_vec(ID, 4096,
  vectorization_mode="vector_entry_point")`` under random actions (the vehicles
  crash within a few dozen steps, so resets happen inside most steps).

``ID`` is ``--env-id``, ``BicyclePlanar-v0`` by default. The machine (CPU, vector
extension, load, versions) and the estimated run time are printed first and kept in
the JSON and in the header line of the Markdown table (``--table``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROWS = ("single", "native-4096")
REPO = Path(__file__).resolve().parent.parent
PROG = "benchmarks/ab_commits.py"
#: For the run-time estimate (a loaded 2-core AMD EPYC): seconds of one child (its
#: imports, 90,000 single-env steps and 2.3M env-steps at 4,096), and of the first
#: round of a checked-out commit, whose numba cache starts empty.
ESTIMATE_CHILD_S = 10.0
ESTIMATE_COLD_CHILD_S = 120.0


def estimate_seconds(rounds: int, new_is_tree: bool) -> float:
    """A rough run time: each side's cache-filling round, then ``rounds`` of both."""
    cold = ESTIMATE_COLD_CHILD_S + (ESTIMATE_CHILD_S if new_is_tree else ESTIMATE_COLD_CHILD_S)
    return cold + 2 * rounds * ESTIMATE_CHILD_S


def measure(env_id: str) -> dict[str, float]:
    """The child: both rows, best of a few timed runs each (so one preempted run
    does not decide a round). Self-contained on purpose (the loop repeats
    step_throughput's): the child imports the other commit's package, which may
    lack what the other benchmarks import."""
    import gymnasium as gym
    import numpy as np

    import bicycle_env  # noqa: F401  (registers the ids)

    rng = np.random.default_rng(0)
    env = gym.make(env_id)
    actions = rng.uniform(-1.0, 1.0, size=(1024, 2)).astype(np.float32)
    single = 0.0
    steps = 30_000
    for _ in range(3):
        env.reset(seed=0)
        start = time.perf_counter()
        for k in range(steps):
            _, _, terminated, truncated, _ = env.step(actions[k & 1023])
            if terminated or truncated:
                env.reset()
        single = max(single, steps / (time.perf_counter() - start))
    env.close()

    n = 4096
    vec = gym.make_vec(env_id, n, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    batch = rng.uniform(-1.0, 1.0, size=(64, n, 2)).astype(np.float32)
    for k in range(50):
        vec.step(batch[k % 64])
    native = 0.0
    for _ in range(5):
        start = time.perf_counter()
        for k in range(100):
            vec.step(batch[k % 64])
        native = max(native, 100 * n / (time.perf_counter() - start))
    vec.close()
    return {"single": single, "native-4096": native}


def run_side(tree: Path, env_id: str) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", env_id], cwd=tree, env=env,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    if sys.argv[1:2] == ["--child"]:
        # The child runs against the other commit's package, which may predate cli.py.
        print(json.dumps(measure(sys.argv[2])))
        return
    from bicycle_env.common.cli import HelpFormatter, output_file, positive_int
    from bicycle_env.envs.registration import native_env_id

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import machine

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("old", nargs="?", default=None, help="the baseline commit (any git revision)")
    parser.add_argument("new", nargs="?", default=None,
                        help="the commit to compare (default: this working tree as it is)")
    parser.add_argument("--rounds", type=positive_int, default=10, help="counted rounds per side")
    parser.add_argument("--env-id", type=native_env_id, default="BicyclePlanar-v0",
                        help="the registered id both rows make")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    parser.add_argument("--table", type=output_file, default="runs/ab_commits.md",
                        help="write the Markdown table (with the machine in its header line) to this file")
    args = parser.parse_args()
    if args.old is None:
        parser.error("give the baseline commit OLD")

    with tempfile.TemporaryDirectory(prefix="bicycle-ab-") as scratch:
        trees = {}
        for side, rev in (("old", args.old), ("new", args.new)):
            if rev is None:
                trees[side] = REPO
                continue
            tree = Path(scratch) / side
            done = subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), rev],
                                  capture_output=True, text=True)
            if done.returncode != 0:
                parser.error(f"cannot check out {rev!r}: {done.stderr.strip()}")
            trees[side] = tree
        block = machine.start(PROG, estimate_seconds(args.rounds, args.new is None))
        try:
            results: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
            for side in ("old", "new"):  # fill each side's numba cache
                run_side(trees[side], args.env_id)
            for r in range(args.rounds):
                for side in ("old", "new"):
                    results[side].append(run_side(trees[side], args.env_id))
                print(f"round {r + 1}/{args.rounds}: " + ", ".join(
                    f"{side} {row} {results[side][-1][row]:,.0f}" for side in ("old", "new") for row in ROWS),
                    flush=True)
        finally:
            for side, rev in (("old", args.old), ("new", args.new)):
                if rev is not None:
                    subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(trees[side])],
                                   capture_output=True)

    print(f"\n{args.env_id}: old = {args.old}, new = {args.new or 'working tree'}, {args.rounds} alternating rounds, "
          f"load {os.getloadavg()[0]:.2f}")
    print(f"{'row':14s} {'old median':>12s} {'new median':>12s} {'new/old':>8s} {'median of ratios':>17s}")
    summary = {}
    lines = ["| row | old median | new median | new/old | median of ratios |", "|---|---:|---:|---:|---:|"]
    for row in ROWS:
        old = [x[row] for x in results["old"]]
        new = [x[row] for x in results["new"]]
        ratios = [b / a for a, b in zip(old, new)]
        summary[row] = {"old": old, "new": new, "median_ratio": statistics.median(ratios)}
        print(f"{row:14s} {statistics.median(old):12,.0f} {statistics.median(new):12,.0f} "
              f"{statistics.median(new) / statistics.median(old):8.3f} {statistics.median(ratios):17.3f}")
        lines.append(machine.markdown_row([row, f"{statistics.median(old):,.0f}", f"{statistics.median(new):,.0f}",
                                           f"{statistics.median(new) / statistics.median(old):.3f}",
                                           f"{statistics.median(ratios):.3f}"]))
    machine.finish(block)
    machine.write_table(args.table, block, lines)
    if args.json:
        meta = {"old": args.old, "new": args.new or "working tree", "rounds": args.rounds, "env_id": args.env_id}
        Path(args.json).write_text(json.dumps({"machine": block, "meta": meta, "rows": summary}, indent=2) + "\n")


if __name__ == "__main__":
    main()
