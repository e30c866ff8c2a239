"""Every benchmark says which machine it ran on (issue 25, "numbers true on any
machine"): it prints the CPU model, its vector extension, the cores, the load, numba's
thread count, the versions and an estimate of its run time, records the same block in
its JSON, and names the date, CPU, load and command in its table file's header line.

Nothing here depends on the CPU's speed: the rates are only checked against each
other (the ratio columns), never against a number."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium
import numba
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
import machine  # noqa: E402

MACHINE_KEYS = {"date", "started_utc", "benchmark", "command", "cpu", "vector_extension", "avx512", "avx2",
                "cores", "load_average_start", "load_average_end", "numba_threads", "python", "numpy", "numba",
                "gymnasium", "estimate_s", "elapsed_s"}
EXTENSIONS = ("AVX-512", "AVX2", "AVX", "no AVX", "unknown")
HEADER = re.compile(r"^Measured (\d{4}-\d\d-\d\d) on (.+) \((AVX-512|AVX2|AVX|no AVX|unknown)\), (\d+) cores, "
                    r"load (\d+\.\d\d) at the start, by `(python benchmarks/[\w.]+\.py[^`]*)`:$")
#: A header line of a committed table, which may come from a run that did not record its load.
ANY_HEADER = re.compile(r"^Measured (\d{4}-\d\d-\d\d) on (.+) \((AVX-512|AVX2|AVX|no AVX|unknown)\), \d+ cores, "
                        r"(?:load \d+\.\d\d at the start|load not recorded), by `python benchmarks/[\w.]+\.py[^`]*`:$")


def cpuinfo_flags() -> set[str]:
    """The first ``flags`` line of /proc/cpuinfo, read here independently of machine.py."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    found = re.search(r"^flags\s*:(.*)$", text, re.M)
    return set(found.group(1).split()) if found else set()


@pytest.mark.parametrize("flags, expected", [
    ({"sse2", "avx", "avx2", "avx512f", "avx512bw"}, "AVX-512"),
    ({"sse2", "avx", "avx2", "fma"}, "AVX2"),
    ({"sse2", "avx"}, "AVX"),
    ({"sse2", "neon"}, "no AVX"),
    (set(), "unknown"),
])
def test_the_vector_extension_is_the_widest_flag(flags, expected):
    assert machine.vector_extension(flags) == expected


@pytest.mark.parametrize("seconds, text", [(0.2, "1 s"), (40.4, "40 s"), (89, "89 s"), (150, "2 min"),
                                           (3599, "1 h 0 min"), (4200, "1 h 10 min")])
def test_run_times_are_written_in_their_unit(seconds, text):
    assert machine.format_seconds(seconds) == text


def test_the_command_is_written_from_the_repository_root():
    assert machine.command_line([str(BENCHMARKS / "x.py"), "--table", "a b.md"]) == \
        "python benchmarks/x.py --table 'a b.md'"


def test_a_table_header_names_date_cpu_load_and_command(tmp_path):
    block = {"date": "2026-12-17", "cpu": "Intel(R) Xeon(R) Processor", "vector_extension": "AVX-512", "cores": 2,
             "load_average_start": [0.49, 0.81, 0.83], "command": "python benchmarks/vector_throughput.py"}
    path = machine.write_table(tmp_path / "sub" / "t.md", block, ["| a |", "|---|", "| 1 |"], note="(a note)")
    lines = path.read_text().splitlines()
    assert HEADER.match(lines[0]).groups() == ("2026-12-17", "Intel(R) Xeon(R) Processor", "AVX-512", "2", "0.49",
                                               "python benchmarks/vector_throughput.py")
    assert lines[1:] == ["(a note)", "", "| a |", "|---|", "| 1 |"]


def test_step_throughput_prints_and_records_its_machine(tmp_path):
    """The smallest run of benchmarks/step_throughput.py, with numba held to one thread
    (so the recorded thread count is known): its printed header, its JSON's machine
    block and its table file's header line agree with this machine."""
    table, out = tmp_path / "results" / "step.md", tmp_path / "step.json"
    argv = [str(BENCHMARKS / "step_throughput.py"), "--steps", "200", "--repeats", "1",
            "--table", str(table), "--json", str(out)]
    done = subprocess.run([sys.executable, *argv], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr
    block = json.loads(out.read_text())["machine"]
    assert set(block) == MACHINE_KEYS
    # the CPU and its flags, as /proc/cpuinfo gives them
    flags = cpuinfo_flags()
    assert block["avx512"] == ("avx512f" in flags) and block["avx2"] == ("avx2" in flags)
    assert block["vector_extension"] in EXTENSIONS
    assert block["vector_extension"] == ("AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags
                                         else block["vector_extension"])
    assert block["cpu"] == machine.cpu_model() and block["cpu"]
    assert block["cores"] == os.cpu_count() and block["numba_threads"] == 1
    assert len(block["load_average_start"]) == 3 and all(x >= 0 for x in block["load_average_start"])
    assert (block["python"], block["numpy"], block["numba"], block["gymnasium"]) == (
        ".".join(map(str, sys.version_info[:3])), np.__version__, numba.__version__, gymnasium.__version__)
    assert block["benchmark"] == "benchmarks/step_throughput.py"
    assert block["command"] == machine.command_line(argv)
    assert block["estimate_s"] > 0 and block["elapsed_s"] >= 0
    # printed first: the machine, the software, the command and the estimate
    printed = done.stdout.splitlines()
    assert printed[0].startswith(f"machine: {block['cpu']} ({block['vector_extension']}), "
                                 f"{block['cores']} cores, numba threads 1, load average ")
    assert printed[1] == (f"software: Python {block['python']}, numpy {block['numpy']}, numba {block['numba']}, "
                          f"gymnasium {block['gymnasium']}")
    assert printed[2].startswith(f"{block['date']}: {block['command']}; expected to take about "
                                 f"{machine.format_seconds(block['estimate_s'])}")
    # the table file: its header line, then one row per env, each with its two ratios
    lines = table.read_text().splitlines()
    assert HEADER.match(lines[0]).groups() == (
        block["date"], block["cpu"], block["vector_extension"], str(block["cores"]),
        f"{block['load_average_start'][0]:.2f}", block["command"])
    results = json.loads(out.read_text())["results"]
    rows = [line for line in lines if line.startswith("| `")]
    assert [re.match(r"\| `([^`]+)`", row).group(1) for row in rows] == [r["env"] for r in results]
    assert results[0]["env"] == "Pendulum-v1" and results[1]["env"] == "CartPole-v1"
    for row, result in zip(rows, results):
        rate, x_pendulum, x_cartpole = (float(cell.replace(",", "")) for cell in row.strip("|").split("|")[1:])
        assert rate == round(result["steps_per_s"])
        assert x_pendulum == round(result["steps_per_s"] / results[0]["steps_per_s"], 2)
        assert x_cartpole == round(result["steps_per_s"] / results[1]["steps_per_s"], 2)


MAIN_GUARD = re.compile(r"""^if __name__ == ["']__main__["']:""", re.MULTILINE)


@pytest.mark.parametrize("script", sorted(p.name for p in BENCHMARKS.glob("*.py") if MAIN_GUARD.search(p.read_text())))
def test_every_benchmark_starts_with_the_machine(script):
    """Each benchmark command calls machine.start (the header and its JSON block) and
    gives it an estimate of its run time."""
    text = (BENCHMARKS / script).read_text()
    assert re.search(r"machine\.start\(PROG, \w", text), f"{script} does not print the machine first"
    assert f'PROG = "benchmarks/{script}"' in text


def test_the_docs_include_results_files_with_their_machine():
    """Each ``--8<--`` include of the pages names a table file in docs/results/ whose
    first line names the date, the CPU, the load (or that it was not recorded) and the
    command, or one a training run wrote (docs/training_runs/, which tests/test_docs.py
    checks against the run's JSON); and each results file is included somewhere."""
    included = set()
    for page in (ROOT / "docs").glob("*.md"):
        included |= set(re.findall(r'^ *--8<-- "([^"]+)"$', page.read_text(), re.M))
    runs = {name for name in included if name.startswith("docs/training_runs/")}
    assert runs == {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs" / "training_runs").glob("*.md")}
    included -= runs
    files = {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs" / "results").glob("*.md")}
    assert included and included == files
    for name in sorted(files):
        first = (ROOT / name).read_text().splitlines()[0]
        assert ANY_HEADER.match(first), f"{name}: {first}"


def test_the_readme_quotes_the_single_env_table():
    """The README's single-env figure, its ratio to Pendulum-v1 and its CPU are those
    of docs/results/step_throughput.md (file against file: no timing is taken)."""
    lines = (ROOT / "docs" / "results" / "step_throughput.md").read_text().splitlines()
    cpu, extension = ANY_HEADER.match(lines[0]).group(2, 3)
    row = next(line for line in lines if line.startswith("| `BicyclePlanar-v0` |"))
    rate, x_pendulum = (cell.strip() for cell in row.strip("|").split("|")[1:3])
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"{rate} steps/s, {x_pendulum}x `Pendulum-v1`" in readme
    assert f"{cpu} ({extension})" in readme


# --- what is the same on every CPU ---------------------------------------------------
#: The training page's reference runs (docs/eval_*.json, from `python train.py`): the
#: classical agents' episodes in them are the same on every CPU, PPO's are not (torch's
#: numerics differ by CPU), so only the former are run again here; PPO's rows are only
#: compared with the committed file (tests/test_docs.py).
CLASSICAL = [("docs/eval_linear.json", "lqr", "lqr", "BicyclePlanar-v0"),
             ("docs/eval_linear.json", "pure_pursuit", "pure_pursuit", "BicyclePlanar-v0"),
             ("docs/eval_linear.json", "lqr on nonlinear", "lqr", "BicyclePlanarNonlinear-v0"),
             ("docs/eval_nonlinear.json", "lqr on linear", "lqr", "BicyclePlanar-v0")]
#: Relative difference allowed between CPUs: the linear id's episodes were bit for bit
#: those of the reference file on an AMD EPYC (AVX2) against the Intel Xeon (AVX-512)
#: that wrote it, the nonlinear id's within 1e-13.
SAME_ON_EVERY_CPU_REL = 1e-9


@pytest.mark.parametrize("eval_json, row, baseline, env_id", CLASSICAL, ids=[c[1] for c in CLASSICAL])
def test_the_classical_agents_episodes_are_those_of_the_docs_on_this_cpu(eval_json, row, baseline, env_id):
    pytest.importorskip("scipy")  # the LQR's Riccati solution
    import agents.evaluate as ev

    reference = {e["seed"]: e for e in json.loads((ROOT / eval_json).read_text())["agents"][row]["episodes"]}
    seeds = sorted(reference)[::7]  # three of the 20 held-out roads
    for episode in ev.evaluate(baseline, env_id, seeds=seeds)["episodes"]:
        expected = reference[episode["seed"]]
        assert (episode["steps"], episode["termination_reason"]) == (expected["steps"], expected["termination_reason"])
        for key, value in episode.items():
            if isinstance(value, float):
                assert value == pytest.approx(expected[key], rel=SAME_ON_EVERY_CPU_REL, abs=1e-15), (key, episode["seed"])


def test_a_main_called_with_arguments_records_them_as_the_command():
    block = machine.machine_block("benchmarks/x.py", 1.0, ["--steps", "10"])
    assert block["command"] == "python benchmarks/x.py --steps 10"


def test_the_compile_count_table_gives_millions_of_calls_and_megabytes_of_ir():
    import compile_time

    lines = compile_time.count_table_lines({"BicyclePlanar-v0": {
        "python_calls": 89_370_000, "llvm_ir_chars": 14_420_000, "compiles": 63, "fixed_addresses": True}})
    assert lines[-1] == "| `BicyclePlanar-v0` | 89.37 | 14.42 | 63 | yes |"
    assert compile_time.build_parser().parse_args(["--count"]).count
    # The child's IR counter wraps what numba parses and optimises: these must exist,
    # or the child stops saying so.
    import llvmlite.binding
    from numba.core import codegen
    assert hasattr(codegen.CPUCodeLibrary, "_optimize_final_module") and codegen.ll is llvmlite.binding


def test_the_profile_names_numbas_functions_and_counts_samples_by_the_start_below_them():
    import native_profile
    from numba import njit

    @njit
    def a_kernel_of_this_test(x):
        return 2.0 * x

    a_kernel_of_this_test(1.0)
    starts = native_profile.compiled_function_starts()  # numba's JIT engine, the real one
    mine = {address: name for address, name in starts.items() if "a_kernel_of_this_test" in name}
    names = {native_profile.short_name(name) for name in mine.values()}
    this_test = "test_the_profile_names_numbas_functions_and_counts_samples_by_the_start_below_them"
    assert f"test_benchmarks.{this_test}.<locals>.a_kernel_of_this_test" in names, names
    assert any(name.endswith(" (Python wrapper)") for name in names)
    start = min(address for address, name in mine.items() if "wrapper" not in native_profile.short_name(name))
    # perf's lines for JIT code, a library and a kernel sample outside any start
    samples = [(start + 4, "[unknown] ([unknown])"), (start + 1, "[unknown] (/tmp/perf-123.map)"),
               (start + 9, "__ieee754_exp_fma (/usr/lib/x86_64-linux-gnu/libm.so.6)"),
               (start + 2, "[unknown] (/usr/lib/x86_64-linux-gnu/libgomp.so.1.0.0)")]
    counts = native_profile.attribute(samples, {start: starts[start]})
    assert counts == {native_profile.short_name(starts[start]): 2, "__ieee754_exp_fma (libm.so.6)": 1,
                      "[unknown] (libgomp.so.1.0.0)": 1}
    assert native_profile.attribute([(start - 1, "[unknown] ([unknown])")], {start: starts[start]}) == \
        {"[unknown] ([unknown])": 1}
