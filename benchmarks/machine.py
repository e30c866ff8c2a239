"""The machine a benchmark ran on, printed at its start, kept in its JSON and named
in the header line of its Markdown table.

A timing is only meaningful beside the CPU that gave it: machines of one kind are
not alike (an Intel Xeon with AVX-512 and an AMD EPYC with AVX2 gave the single env
172,000 and 114,000 steps/s), the kernels' SIMD width follows the CPU's vector
flags, and a busy machine takes time from every row. So every benchmark calls
:func:`start` first and records what it returns::

    block = machine.start("benchmarks/step_throughput.py", estimate_s=40.0)
    ...
    machine.finish(block)            # the load at the end, the time it took
    json.dump({"machine": block, ...})
    machine.write_table(path, block, lines)

``block`` holds the date (UTC, no time of day: that belongs in the JSON's
``started_utc`` only), the CPU model, its widest vector extension (``AVX-512`` when
the CPU has ``avx512f``, else ``AVX2``, ``AVX`` or ``no AVX``), the core count, the
load averages at the start, numba's thread count, the Python, numpy, numba and
Gymnasium versions, the command line and the benchmark's own estimate of its run
time (each benchmark computes it from its arguments).
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
import time
from pathlib import Path

import gymnasium
import numba
import numpy as np

REPO = Path(__file__).resolve().parent.parent
#: The vector extensions that decide the kernels' SIMD width, widest first, as
#: (the /proc/cpuinfo flag, the name printed).
VECTOR_FLAGS = (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"))


def _cpuinfo() -> tuple[str | None, set[str]]:
    """The first ``model name`` and ``flags`` of /proc/cpuinfo (None and no flags
    where there is no such file)."""
    model, flags = None, set()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and model is None:
                    model = value.strip()
                elif key == "flags" and not flags:
                    flags = set(value.split())
                if model is not None and flags:
                    break
    except OSError:
        pass
    return model, flags


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo, else ``platform.processor()``, else the
    machine type)."""
    model, _ = _cpuinfo()
    return model or platform.processor() or platform.machine() or "unknown CPU"


def vector_extension(flags: set[str] | None = None) -> str:
    """``AVX-512``, ``AVX2``, ``AVX`` or ``no AVX`` from the CPU flags (``unknown``
    where the flags cannot be read)."""
    if flags is None:
        _, flags = _cpuinfo()
    if not flags:
        return "unknown"
    return next((name for flag, name in VECTOR_FLAGS if flag in flags), "no AVX")


def command_line(argv: list[str] | None = None) -> str:
    """The command as a reader types it from the repository root:
    ``python benchmarks/x.py ARGS``."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0])
    try:
        script = script.resolve().relative_to(REPO)
    except ValueError:
        pass
    return shlex.join(["python", script.as_posix(), *argv[1:]])


def format_seconds(seconds: float) -> str:
    """``40 s``, ``3 min`` or ``1 h 10 min``: the rough size of a run time."""
    if seconds < 90:
        return f"{max(1, round(seconds))} s"
    minutes = round(seconds / 60)
    return f"{minutes} min" if minutes < 60 else f"{minutes // 60} h {minutes % 60} min"


def machine_block(prog: str, estimate_s: float | None = None, argv: list[str] | None = None) -> dict:
    """The machine, the software and the command, as a JSON-ready dict. ``argv``: the
    command's arguments as its ``main(argv)`` got them (without the program), or None
    for ``sys.argv``."""
    model, flags = _cpuinfo()
    return {
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "benchmark": prog,
        "command": command_line(None if argv is None else [prog, *argv]),
        "cpu": model or platform.processor() or platform.machine() or "unknown CPU",
        "vector_extension": vector_extension(flags),
        "avx512": "avx512f" in flags,
        "avx2": "avx2" in flags,
        "cores": os.cpu_count(),
        "load_average_start": [round(x, 2) for x in os.getloadavg()],
        "numba_threads": numba.get_num_threads(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "gymnasium": gymnasium.__version__,
        "estimate_s": None if estimate_s is None else round(float(estimate_s), 1),
        "_started": time.perf_counter(),
    }


def header_lines(block: dict) -> list[str]:
    """What :func:`start` prints: three lines a reader can compare with their own."""
    load = ", ".join(f"{x:.2f}" for x in block["load_average_start"])
    estimate = "" if block["estimate_s"] is None else \
        f"; expected to take about {format_seconds(block['estimate_s'])} (from its arguments, " \
        "plus up to a minute of compiling when numba's cache is empty)"
    return [f"machine: {block['cpu']} ({block['vector_extension']}), {block['cores']} cores, "
            f"numba threads {block['numba_threads']}, load average {load} (1, 5, 15 min)",
            f"software: Python {block['python']}, numpy {block['numpy']}, numba {block['numba']}, "
            f"gymnasium {block['gymnasium']}",
            f"{block['date']}: {block['command']}{estimate}"]


def start(prog: str, estimate_s: float | None = None, argv: list[str] | None = None) -> dict:
    """Print the machine header and return its block (to record in the JSON);
    ``argv`` as for :func:`machine_block`."""
    block = machine_block(prog, estimate_s, argv)
    for line in header_lines(block):
        print(line, flush=True)
    return block


def finish(block: dict) -> dict:
    """Add the load at the end and the seconds the benchmark took; ``block`` is then
    ready for ``json.dump`` (its private start time removed)."""
    started = block.pop("_started", None)
    block["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    if started is not None:
        block["elapsed_s"] = round(time.perf_counter() - started, 1)
    return block


def table_header(block: dict) -> str:
    """The line above a measured table: date, CPU, load and command, e.g.
    ``Measured 2026-12-23 on AMD EPYC (AVX2), 2 cores, load 0.52 at the start, by
    `python benchmarks/step_throughput.py`:``"""
    load = block.get("load_average_start")
    load = "load not recorded" if not load else f"load {load[0]:.2f} at the start"
    cores = f", {block['cores']} cores" if block.get("cores") else ""
    return (f"Measured {block['date']} on {block['cpu']} ({block['vector_extension']}){cores}, "
            f"{load}, by `{block['command']}`:")


def write_table(path: str | os.PathLike, block: dict, lines: list[str], note: str | None = None) -> Path:
    """Write a Markdown table file: the header line (:func:`table_header`), an
    optional note, a blank line and the table's ``lines``. The docs include such
    files (``--8<--``) instead of typing measured tables into prose."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = [table_header(block)] + ([note] if note else []) + [""] + list(lines)
    path.write_text("\n".join(text) + "\n")
    print(f"table written to {path}", flush=True)
    return path


def markdown_row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"
