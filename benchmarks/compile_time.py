"""Cold compile: the CPU seconds each env id costs from an empty numba cache, and
what compiles.

    python benchmarks/compile_time.py [--ids ID ...] [--top 12] [--json runs/compile_time.json]
                                      [--table runs/compile_time.md]

For each id, in a fresh process with an empty NUMBA_CACHE_DIR (a temporary folder,
removed afterwards): the CPU seconds of importing numba, Gymnasium and
``bicycle_env``, of the first
``gym.make(ID)`` with its reset and 100 steps, and of the first
``gym.make_vec(ID, 64, vectorization_mode="vector_entry_point")`` with its reset and
10 steps after that; then the same process again with the cache it filled (the
warm start every later run has). numba's compile events give the functions that
took longest (their own seconds, nested compiles excluded), so the table says what
is compiling. CPU seconds, not wall: the figure holds on a loaded machine.

The child uses the public API only (gym.make, gym.make_vec) and imports the
``bicycle_env`` of the working directory, so the same script measures an older
commit's tree when run from that tree's root (``cd WORKTREE && python
/path/to/benchmarks/compile_time.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine  # noqa: E402

PROG = "benchmarks/compile_time.py"
DEFAULT_IDS = ("BicyclePlanar-v0", "BicyclePlanarNonlinear-v0")
#: For the run-time estimate: CPU seconds of one id's cold and warm processes on the
#: project's 2-core machine.
ESTIMATE_S_PER_ID = 70.0

_CHILD = r"""
import json, sys, time
t0 = time.process_time()
from numba.core import event

own = {}
class Timer(event.Listener):
    def __init__(self):
        self.stack = []
    def on_start(self, ev):
        self.stack.append([time.process_time(), 0.0])
    def on_end(self, ev):
        start, nested = self.stack.pop()
        spent = time.process_time() - start
        name = ev.data["dispatcher"].py_func.__qualname__
        own[name] = own.get(name, 0.0) + spent - nested
        if self.stack:
            self.stack[-1][1] += spent
event.register("numba:compile", Timer())

import gymnasium as gym
import bicycle_env
t_import = time.process_time()
env = gym.make(sys.argv[1])
env.reset(seed=0)
for _ in range(100):
    env.step(env.action_space.sample())
t_single = time.process_time()
vec = gym.make_vec(sys.argv[1], 64, vectorization_mode="vector_entry_point")
vec.reset(seed=0)
for _ in range(10):
    vec.step(vec.action_space.sample())
t_vector = time.process_time()
print(json.dumps({"import_cpu_s": t_import - t0, "single_cpu_s": t_single - t_import,
                  "vector_cpu_s": t_vector - t_single, "compiles": own}))
"""


def measure(env_id: str) -> dict:
    """The cold and the warm process of ``env_id`` (see the module docstring)."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("empty cache", "filled cache"):
            done = subprocess.run([sys.executable, "-c", _CHILD, env_id], env=env, capture_output=True,
                                  text=True)
            if done.returncode != 0:
                raise SystemExit(f"{PROG}: the {label} run of {env_id} failed:\n{done.stderr}")
            out[label] = json.loads(done.stdout.splitlines()[-1])
    return out


def table_lines(results: dict, top: int) -> list[str]:
    lines = ["| id | cache | import [CPU s] | first make, reset, 100 steps [CPU s] | "
             "then first make_vec, reset, 10 steps [CPU s] |", "|---|---|---|---|---|"]
    for env_id, runs in results.items():
        for label, run in runs.items():
            lines.append(machine.markdown_row([f"`{env_id}`", label, f"{run['import_cpu_s']:.1f}",
                                               f"{run['single_cpu_s']:.1f}", f"{run['vector_cpu_s']:.1f}"]))
    for env_id, runs in results.items():
        compiles = sorted(runs["empty cache"]["compiles"].items(), key=lambda item: -item[1])[:top]
        lines += ["", f"What compiles for `{env_id}` (own CPU seconds, nested compiles excluded):", "",
                  "| function | CPU s |", "|---|---|"]
        lines += [machine.markdown_row([f"`{name}`", f"{seconds:.2f}"]) for name, seconds in compiles]
    return lines


def build_parser() -> argparse.ArgumentParser:
    from bicycle_env.common.cli import HelpFormatter, output_file, positive_int

    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    parser.add_argument("--ids", nargs="+", default=list(DEFAULT_IDS), help="env ids to measure")
    parser.add_argument("--top", type=positive_int, default=12, help="functions listed per id")
    parser.add_argument("--json", type=output_file, default=None, help="write the results here")
    parser.add_argument("--table", type=output_file, default=Path("runs/compile_time.md"),
                        help="write the Markdown table here")
    return parser


def main(argv=None) -> None:
    args = build_parser().parse_args(argv)
    block = machine.start(PROG, ESTIMATE_S_PER_ID * len(args.ids), argv)
    results = {env_id: measure(env_id) for env_id in args.ids}
    machine.finish(block)
    lines = table_lines(results, args.top)
    print("\n".join(lines))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": block, "results": results}, indent=2) + "\n")
    machine.write_table(args.table, block, lines)


if __name__ == "__main__":
    main()
