"""Cold compile: the CPU seconds each env id costs from an empty numba cache, and
what compiles.

    python benchmarks/compile_time.py [--ids ID ...] [--top 12] [--count] [--json runs/compile_time.json]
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

``--count`` counts the compile's work instead of timing it. The CPU seconds swing by
up to 60% from one hour of a shared host to the next, more than most changes to the
kernels move them; these counts do not depend on the host's speed. For the same code
and the same numba and Python on one host, they come out the same on every run, so
one run of each side is an A/B. For each id, in a fresh process with an empty numba
cache, a fixed PYTHONHASHSEED and, where ``setarch -R`` runs (Linux), fixed
addresses (without them the calls differ by up to 3% between runs), the first
``gym.make(ID)``, its reset and 3 steps run under cProfile:

* **Python calls**: the function calls cProfile counts, nearly all of them numba's
  typing, inlining and lowering (its Python side);
* **LLVM IR [MB]**: the text of the LLVM modules numba hands to LLVM, each
  function's own module as lowered (the text numba parses) plus each library's
  linked module before its final optimisation (LLVM's side grows with it);
* **kernels compiled**: numba's compilations (one per function and signature).

The IR count wraps llvmlite's ``parse_assembly`` and a method of numba's
``CPUCodeLibrary`` (numba has no public hook for the IR it compiles), neither adding
a Python call to the count; the child says so and stops if numba lacks them.
``--count`` writes its table to runs/compile_work.md unless ``--table`` is given.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import shutil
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

_COUNT_CHILD = r"""
import cProfile, io, json, pstats, sys
import llvmlite.binding as llvm
from numba.core import codegen, event

library = codegen.CPUCodeLibrary
if not hasattr(library, "_optimize_final_module") or codegen.ll is not llvm:
    sys.exit(f"numba {__import__('numba').__version__} lacks CPUCodeLibrary._optimize_final_module or "
             "llvmlite.binding as codegen.ll: the IR count needs them")
ir_chars = [0]
parse_assembly = llvm.parse_assembly
optimize_final_module = library._optimize_final_module

def counted_parse_assembly(text, *args, **kwargs):
    # The text numba already made: its length adds no Python call.
    ir_chars[0] += len(text)
    return parse_assembly(text, *args, **kwargs)

def counted_optimize_final_module(self):
    # str() of an LLVM module is LLVM's printer, one call.
    ir_chars[0] += len(str(self._final_module))
    return optimize_final_module(self)

llvm.parse_assembly = counted_parse_assembly
library._optimize_final_module = counted_optimize_final_module
compiles = [0]
class Count(event.Listener):
    def on_start(self, ev):
        compiles[0] += 1
    def on_end(self, ev):
        pass
event.register("numba:compile", Count())

import gymnasium as gym
import bicycle_env
profile = cProfile.Profile()
profile.enable()
env = gym.make(sys.argv[1])
env.reset(seed=0)
for _ in range(3):
    env.step(env.action_space.sample())
profile.disable()
calls = pstats.Stats(profile, stream=io.StringIO()).total_calls
print(json.dumps({"python_calls": calls, "llvm_ir_chars": ir_chars[0], "compiles": compiles[0],
                  "package": bicycle_env.__file__}))
"""


def _run_child(script: str, env_id: str, cache: str, label: str, extra_env: dict | None = None,
               prefix: tuple[str, ...] = ()) -> dict:
    # One child process of ``script`` for ``env_id`` with numba's cache in ``cache``
    # (run under ``prefix``, a launcher such as setarch): its last line of stdout, as JSON.
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, **(extra_env or {})}
    done = subprocess.run([*prefix, sys.executable, "-c", script, env_id], env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{PROG}: the {label} run of {env_id} failed:\n{done.stderr}")
    return json.loads(done.stdout.splitlines()[-1])


def measure(env_id: str) -> dict:
    """The cold and the warm process of ``env_id`` (see the module docstring)."""
    with tempfile.TemporaryDirectory() as cache:
        return {label: _run_child(_CHILD, env_id, cache, label) for label in ("empty cache", "filled cache")}


@functools.cache
def fixed_address_launcher() -> tuple[str, ...]:
    """``setarch ARCH -R`` where it runs (Linux), else nothing: the child's addresses are
    then the same from run to run. numba orders some of its work by objects' ids, so
    with randomised addresses the calls differ by a few percent between runs. Probed
    once per process."""
    launcher = ("setarch", platform.machine(), "-R")
    if shutil.which("setarch") is None:
        return ()
    done = subprocess.run([*launcher, sys.executable, "-c", "pass"], capture_output=True)
    return launcher if done.returncode == 0 else ()


def count(env_id: str) -> dict:
    """The counts of ``env_id``'s cold first single env (``--count``)."""
    launcher = fixed_address_launcher()
    with tempfile.TemporaryDirectory() as cache:
        # A fixed hash seed and fixed addresses: set and dict orders inside numba then
        # repeat, and so do the counts.
        run = _run_child(_COUNT_CHILD, env_id, cache, "counted", {"PYTHONHASHSEED": "0"}, launcher)
    return {**run, "fixed_addresses": bool(launcher)}


def count_table_lines(results: dict) -> list[str]:
    lines = ["| id | Python calls [millions] | LLVM IR [MB] | kernels compiled | fixed addresses |",
             "|---|---:|---:|---:|---|"]
    for env_id, run in results.items():
        lines.append(machine.markdown_row([f"`{env_id}`", f"{run['python_calls'] / 1e6:.2f}",
                                           f"{run['llvm_ir_chars'] / 1e6:.2f}", str(run["compiles"]),
                                           "yes" if run.get("fixed_addresses") else "no"]))
    return lines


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
    parser.add_argument("--count", action="store_true",
                        help="count the first single env's Python calls and LLVM IR instead of timing it")
    parser.add_argument("--json", type=output_file, default=None, help="write the results here")
    parser.add_argument("--table", type=output_file, default=None,
                        help="write the Markdown table here (default: runs/compile_time.md, with --count "
                             "runs/compile_work.md)")
    return parser


def main(argv=None) -> None:
    args = build_parser().parse_args(argv)
    # One profiled process per id takes about as long as the cold and warm ones.
    block = machine.start(PROG, ESTIMATE_S_PER_ID * len(args.ids), argv)
    results = {env_id: (count if args.count else measure)(env_id) for env_id in args.ids}
    machine.finish(block)
    lines = count_table_lines(results) if args.count else table_lines(results, args.top)
    print("\n".join(lines))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": block, "results": results}, indent=2) + "\n")
    table = args.table or Path("runs/compile_work.md" if args.count else "runs/compile_time.md")
    machine.write_table(table, block, lines)


if __name__ == "__main__":
    main()
