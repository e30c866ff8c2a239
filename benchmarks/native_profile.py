"""Where the native vector env's step spends its time: Linux perf's samples of a run of
steps, each counted for the compiled function that holds it.

    python benchmarks/native_profile.py [--env-id BicyclePlanar-v0] [--num-envs 4096]
                                        [--steps 2000] [--frequency 2999] [--top 25]
                                        [--table runs/native_profile.md]

It makes the vector env (loading its kernels from numba's cache, or compiling them),
steps it 50 times under uniformly random actions, then records ``--steps`` more steps
with ``perf record -p`` on this process (user-space samples of all its threads), and
counts each sample for the numba function whose code holds its instruction address:
the last function start at or below it, among every symbol numba's JIT engine has
defined (numba keeps that set in a private attribute, ``JitEngine._defined_symbols``,
kernels loaded from its cache included; the script stops with a message if it is
missing). A sample outside numba's code
keeps perf's own symbol (libm, libgomp, Python, numpy).

How to read the shares:

* they are shares of all the process's samples, its threads together. Numba's worker
  threads wait in libgomp between and at the end of parallel regions, so the libgomp
  row is mostly waiting, not work;
* a function that LLVM inlined counts in its caller, and where numba linked a copy of
  a callee into its caller's code, that copy may count as the function placed before
  it;
* a few hundred samples per row are a few percent of noise: compare rows within one
  run, or runs of the same code, before comparing trees.

Needs ``perf`` on the PATH and a ``kernel.perf_event_paranoid`` of 2 or less (user
space only); it says so before any work when either is missing. The machine (CPU,
vector extension, load, versions) and the estimated run time are printed first; the
table goes to ``--table`` (runs/native_profile.md by default).
"""

from __future__ import annotations

import argparse
import bisect
import collections
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env.common.cli import HelpFormatter, positive_int
from bicycle_env.envs.registration import native_env_id

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import machine  # noqa: E402

PROG = "benchmarks/native_profile.py"
WARM_UP_STEPS = 50
#: For the run-time estimate: seconds to make the env from numba's cache, and
#: seconds per 4,096-env step on a loaded 2-core AMD EPYC, rounded up.
ESTIMATE_MAKE_S = 5.0
ESTIMATE_S_PER_4096_STEP = 0.002
#: Prefixes of the data symbols numba defines (its environment objects and their
#: messages), which are not code.
_DATA_SYMBOLS = ("_ZN08NumbaEnv", ".const.")


def perf_problem() -> str | None:
    """Why perf cannot sample this process's user-space code here, or None."""
    if shutil.which("perf") is None:
        return "perf is not installed (Debian and Ubuntu: apt install linux-perf, or linux-tools-generic)"
    try:
        paranoid = int(Path("/proc/sys/kernel/perf_event_paranoid").read_text())
    except (OSError, ValueError):
        return "cannot read /proc/sys/kernel/perf_event_paranoid (not Linux?)"
    if paranoid > 2:
        return (f"kernel.perf_event_paranoid is {paranoid}; perf needs 2 or less to sample user space "
                f"(sudo sysctl kernel.perf_event_paranoid=2)")
    return None


def compiled_function_starts() -> dict[int, str]:
    """Start address -> mangled name of every function numba's JIT engine defines."""
    from numba.core.registry import cpu_target

    # numba's JIT engine and its set of defined symbols are private (numba 0.68): read
    # both here alone, and say so if a numba keeps them elsewhere.
    engine = getattr(cpu_target.target_context.codegen(), "_engine", None)
    symbols = getattr(engine, "_defined_symbols", None)
    if symbols is None:
        raise SystemExit(f"{PROG}: this numba keeps no JIT engine with _defined_symbols; "
                         "the profile cannot name its functions")
    starts = {}
    for name in symbols:
        if name.startswith(_DATA_SYMBOLS):
            continue
        address = engine.get_function_address(name)
        if address:
            starts[address] = name
    return starts


def short_name(mangled: str) -> str:
    """``module.function`` of a numba-mangled name (``_ZN11bicycle_env4core5block...``),
    the name itself if it is not one; numba's wrappers say so."""
    wrapper = ""
    if mangled.startswith("cfunc."):
        mangled, wrapper = mangled[len("cfunc."):], " (C wrapper)"
    if not mangled.startswith("_ZN"):
        return mangled + wrapper
    parts = []
    rest = mangled[3:]
    while rest and rest[0].isdigit():
        digits = re.match(r"\d+", rest).group()
        length = int(digits)
        parts.append(rest[len(digits):len(digits) + length])
        rest = rest[len(digits) + length:]
    if parts[:1] == ["cpython"]:
        parts, wrapper = parts[1:], " (Python wrapper)"
    return ".".join(parts).replace("_3c", "<").replace("_3e", ">") + wrapper


def sample_addresses(perf_data: Path) -> list[tuple[int, str]]:
    """(instruction address, perf's symbol and object) of each sample in ``perf_data``."""
    out = subprocess.run(["perf", "script", "-i", str(perf_data), "-F", "ip,sym,dso"], capture_output=True,
                         text=True, check=True).stdout
    samples = []
    for line in out.splitlines():
        parts = line.split(None, 1)
        try:
            samples.append((int(parts[0], 16), parts[1].strip() if len(parts) > 1 else ""))
        except (IndexError, ValueError):
            continue
    return samples


def attribute(samples: list[tuple[int, str]], starts: dict[int, str]) -> collections.Counter:
    """Samples per function: those in JIT code (no symbol for perf, and no object or
    the /tmp/perf-PID.map it looks for) by the last numba function start at or below
    the address, the others by perf's symbol and the file name of its object."""
    ordered = sorted(starts)
    counts: collections.Counter = collections.Counter()
    for address, perf_symbol in samples:
        k = bisect.bisect_right(ordered, address) - 1
        symbol, _, dso = perf_symbol.partition(" (")
        dso = dso.rstrip(")")
        jit_code = dso in ("[unknown]", "//anon", "") or re.fullmatch(r"perf-\d+\.map", os.path.basename(dso))
        if symbol == "[unknown]" and jit_code and k >= 0:
            counts[short_name(starts[ordered[k]])] += 1
        else:
            counts[f"{symbol} ({os.path.basename(dso)})"] += 1
    return counts


def record_steps(env: gym.vector.VectorEnv, steps: int, frequency: int, folder: Path) -> tuple[Path, float]:
    """perf's record of ``steps`` steps of ``env`` under random actions, and their
    env-steps per second."""
    n = env.num_envs
    bank = np.random.default_rng(0).uniform(-1.0, 1.0, (8, n, env.single_action_space.shape[0]))
    bank = bank.astype(np.float32)
    env.reset(seed=0)
    for k in range(WARM_UP_STEPS):
        env.step(bank[k % len(bank)])
    perf_data = folder / "perf.data"
    recorder = subprocess.Popen(["perf", "record", "-F", str(frequency), "-o", str(perf_data), "-p",
                                 str(os.getpid())], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(1.0)  # perf attaches to every thread before the steps start
    if recorder.poll() is not None:
        raise SystemExit(f"{PROG}: perf record stopped: {recorder.stderr.read().decode().strip()}")
    start = time.perf_counter()
    for k in range(steps):
        env.step(bank[k % len(bank)])
    elapsed = time.perf_counter() - start
    recorder.send_signal(signal.SIGINT)
    recorder.wait()
    return perf_data, steps * n / elapsed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--env-id", type=native_env_id, default="BicyclePlanar-v0", help="env id")
    parser.add_argument("--num-envs", type=positive_int, default=4096, help="vector env size")
    parser.add_argument("--steps", type=positive_int, default=2000, help="steps recorded")
    parser.add_argument("--frequency", type=positive_int, default=2999, help="perf's samples per second")
    parser.add_argument("--top", type=positive_int, default=25, help="rows of the table")
    parser.add_argument("--table", default="runs/native_profile.md", help="Markdown table file")
    args = parser.parse_args(argv)
    problem = perf_problem()
    if problem is not None:
        raise SystemExit(f"{PROG}: {problem}")
    estimate = ESTIMATE_MAKE_S + ESTIMATE_S_PER_4096_STEP * args.num_envs / 4096 * (args.steps + WARM_UP_STEPS)
    block = machine.start(PROG, estimate, argv)
    env = gym.make_vec(args.env_id, args.num_envs, vectorization_mode="vector_entry_point")
    with tempfile.TemporaryDirectory(prefix="native-profile-") as folder:
        perf_data, rate = record_steps(env, args.steps, args.frequency, Path(folder))
        samples = sample_addresses(perf_data)
    env.close()
    counts = attribute(samples, compiled_function_starts())
    total = sum(counts.values())
    machine.finish(block)
    print(f"{args.env_id}, {args.num_envs} envs: {args.steps} steps at {rate:,.0f} env-steps/s, "
          f"{total:,} samples; took {machine.format_seconds(block['elapsed_s'])}")
    lines = [machine.markdown_row(["function", "samples", "share"]), "|---|---:|---:|"]
    for name, count in counts.most_common(args.top):
        lines.append(machine.markdown_row([f"`{name}`", f"{count:,}", f"{100.0 * count / total:.1f}%"]))
        print(f"{100.0 * count / total:6.1f}%  {count:7,}  {name}")
    note = (f"{args.env_id}, {args.num_envs} envs, {args.steps} steps of random actions at {rate:,.0f} "
            f"env-steps/s; {total:,} samples of all threads (libgomp: mostly threads waiting)")
    machine.write_table(args.table, block, lines, note)


if __name__ == "__main__":
    main()
