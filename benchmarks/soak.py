"""Soak run: memory stays flat over a million steps and ten thousand frames.

    python benchmarks/soak.py [--steps 1000000] [--frames 10000] [--json out.json]
                              [--max-growth-mb 20]

Three parts, each in this one process:

(a) ``gymnasium.make("BicyclePlanar-v0")`` steps ``--steps`` random actions (uniform
    in the action box), resetting whenever an episode terminates or is truncated,
    rendering off; the resident set size (RSS) is sampled every 100,000 steps.
(b) the same id with ``render_mode="rgb_array"`` renders ``--frames`` frames (a step
    between frames, with autoresets), sampling RSS every 1,000 frames, and checks
    that no pygame display was ever opened.
(c) ``close()`` is called twice on both envs.

A table per part gives steps (or frames), RSS [MB] and the rate over the interval.
Growth is measured from the first sample, taken after a warm-up (compiled kernels
loaded, allocator pools and caches filled), to the last. The exit status is 1 if
either part grows by more than ``--max-growth-mb`` or a display was opened.
RSS is read from /proc/self/status (VmRSS); where that does not exist the peak RSS
from ``resource.getrusage`` stands in, which can only show growth, never a fall.
The machine (CPU, vector extension, load, versions) and the estimated run time are
printed first and kept in the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import bicycle_env  # noqa: E402,F401  (registers the ids)
from bicycle_env.common.cli import (
    HelpFormatter,
    nonnegative_int,
    output_file,
    positive_float,
    positive_int,
    require_extras,
)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import machine  # noqa: E402

ENV_ID = "BicyclePlanar-v0"
PROG = "benchmarks/soak.py"
#: For the run-time estimate (a loaded 2-core AMD EPYC, rounded down): steps and
#: rgb_array frames per second, and the seconds of making the envs.
ESTIMATE_STEPS_PER_S = 70_000
ESTIMATE_FRAMES_PER_S = 300
ESTIMATE_SETUP_S = 5.0
STEP_SAMPLE_EVERY = 100_000
FRAME_SAMPLE_EVERY = 1_000
#: Steps (and frames) before the first sample, so that one-off allocations are not
#: counted as growth.
STEP_WARMUP = 10_000
FRAME_WARMUP = 200
#: Random actions are drawn this many at a time (redrawn per block, so the sequence
#: does not repeat and drawing does not dominate the step time).
ACTION_BLOCK = 65_536
BYTES_PER_MB = 1024.0 * 1024.0


def rss_mb() -> float:
    """Current resident set size [MB] (peak RSS where /proc is unavailable)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024 / BYTES_PER_MB
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux, bytes on macOS
    return peak / (BYTES_PER_MB if sys.platform == "darwin" else 1024.0)


class ActionStream:
    """Uniform random actions in ``space``, drawn a block at a time."""

    def __init__(self, space, seed: int):
        self._rng = np.random.default_rng(seed)
        self._low, self._high, self._dtype = space.low, space.high, space.dtype
        self._shape = space.shape
        self._refill()

    def _refill(self) -> None:
        self._block = self._rng.uniform(self._low, self._high,
                                        size=(ACTION_BLOCK,) + self._shape).astype(self._dtype)
        self._next = 0

    def __call__(self) -> np.ndarray:
        if self._next == ACTION_BLOCK:
            self._refill()
        action = self._block[self._next]
        self._next += 1
        return action


def drive(env, actions: ActionStream, count: int, render: bool, counters: dict) -> None:
    """``count`` steps (each followed by a frame if ``render``), autoresetting."""
    for _ in range(count):
        _, _, terminated, truncated, _ = env.step(actions())
        if render:
            frame = env.render()
            if frame is None or frame.ndim != 3:
                raise RuntimeError(f"render() returned {type(frame).__name__}, not a frame")
        if terminated or truncated:
            counters["episodes"] += 1
            env.reset()


def soak(env, total: int, every: int, warmup: int, render: bool, seed: int) -> dict:
    """Run one part; returns its samples and summary."""
    actions = ActionStream(env.action_space, seed)
    counters = {"episodes": 0}
    env.reset(seed=seed)
    drive(env, actions, warmup, render, counters)
    samples = [{"count": 0, "rss_mb": rss_mb(), "seconds": 0.0, "rate": None}]
    done = 0
    while done < total:
        chunk = min(every, total - done)
        start = time.perf_counter()
        drive(env, actions, chunk, render, counters)
        elapsed = time.perf_counter() - start
        done += chunk
        samples.append({"count": done, "rss_mb": rss_mb(), "seconds": elapsed,
                        "rate": chunk / elapsed})
    rates = [s["rate"] for s in samples[1:]]
    return {
        "samples": samples,
        "rss_start_mb": samples[0]["rss_mb"],
        "rss_end_mb": samples[-1]["rss_mb"],
        "rss_max_mb": max(s["rss_mb"] for s in samples),
        "growth_mb": samples[-1]["rss_mb"] - samples[0]["rss_mb"],
        "mean_rate": total / sum(s["seconds"] for s in samples),
        "min_rate": min(rates),
        "episodes": counters["episodes"],
    }


def print_table(title: str, unit: str, part: dict) -> None:
    print(f"\n{title}")
    print(f"{unit:>10}  {'RSS [MB]':>9}  {unit + '/s':>10}")
    for s in part["samples"]:
        rate = "(warm-up)" if s["rate"] is None else f"{s['rate']:,.0f}"
        print(f"{s['count']:>10,}  {s['rss_mb']:>9.1f}  {rate:>10}")
    print(f"RSS {part['rss_start_mb']:.1f} -> {part['rss_end_mb']:.1f} MB "
          f"(growth {part['growth_mb']:+.1f} MB, max {part['rss_max_mb']:.1f}); "
          f"mean {part['mean_rate']:,.0f} {unit}/s; {part['episodes']} episodes ended")


def display_opened() -> bool:
    """Whether pygame has a display initialised or a display surface (a window)."""
    pygame = sys.modules.get("pygame")
    if pygame is None:
        return False
    return bool(pygame.display.get_init()) or pygame.display.get_surface() is not None


def main() -> int:
    require_extras("benchmarks/soak.py", {"pygame": "render"})  # part (b) renders frames
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=HelpFormatter)
    parser.add_argument("--steps", type=positive_int, default=1_000_000, help="steps of part (a)")
    parser.add_argument("--frames", type=positive_int, default=10_000, help="rgb_array frames of part (b)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="env seed")
    parser.add_argument("--max-growth-mb", type=positive_float, default=20.0,
                        help="RSS growth above which a part fails")
    parser.add_argument("--json", type=output_file, default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    block = machine.start(PROG, ESTIMATE_SETUP_S + (args.steps + STEP_WARMUP) / ESTIMATE_STEPS_PER_S
                          + (args.frames + FRAME_WARMUP) / ESTIMATE_FRAMES_PER_S)

    results = {"machine": block, "env_id": ENV_ID, "rss_at_import_mb": rss_mb()}
    failures = []

    env = gym.make(ENV_ID)
    steps = soak(env, args.steps, STEP_SAMPLE_EVERY, STEP_WARMUP, render=False, seed=args.seed)
    print_table(f"(a) {args.steps:,} steps of {ENV_ID}, random actions, autoreset, no rendering",
                "steps", steps)
    results["steps"] = steps
    if steps["growth_mb"] > args.max_growth_mb:
        failures.append(f"stepping grew RSS by {steps['growth_mb']:.1f} MB")

    render_env = gym.make(ENV_ID, render_mode="rgb_array")
    frames = soak(render_env, args.frames, FRAME_SAMPLE_EVERY, FRAME_WARMUP, render=True,
                  seed=args.seed + 1)
    print_table(f"(b) {args.frames:,} rgb_array frames (a step before each, autoreset)",
                "frames", frames)
    frames["display_opened"] = display_opened()
    print(f"pygame display opened: {frames['display_opened']}")
    results["frames"] = frames
    if frames["growth_mb"] > args.max_growth_mb:
        failures.append(f"rendering grew RSS by {frames['growth_mb']:.1f} MB")
    if frames["display_opened"]:
        failures.append("rgb_array rendering opened a pygame display")

    for e in (env, render_env):
        e.close()
        e.close()  # (c) idempotent: a second close must not raise
    results["close_twice"] = "ok"
    print("\n(c) close() twice on both envs: ok")

    results["failures"] = failures
    machine.finish(block)
    print("\nverdict:", "flat" if not failures else "; ".join(failures))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
