"""Inner kernels (bicycle_env.common.kernels, ``kernel(inner=True)``): compiled for other
kernels to call, their code optimised and emitted only in the entry points that call
them. They compute what an ordinary kernel computes, from a fresh compile and from
numba's cache, refuse a call from Python with a clear error, and never read the
function environment that only an emitted module defines."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from bicycle_env.common.kernels import kernel

ROOT = Path(__file__).resolve().parents[1]


@kernel(inner=True)
def _scaled_sum(values, scale):
    total = 0.0
    for v in values:
        total += v * scale
    return total


@kernel(inner=True)
def _shifted_scaled_sum(values, scale, shift):
    # An inner kernel calling another: its module links the callee's, unoptimised.
    return _scaled_sum(values, scale) + shift


@kernel()
def _entry(values):
    return _shifted_scaled_sum(values, 0.5, 1.0) * 2.0


@njit
def _plain(values):
    total = 0.0
    for v in values:
        total += v * 0.5
    return (total + 1.0) * 2.0


def test_an_entry_point_runs_its_inner_kernels():
    values = np.linspace(-3.0, 7.0, 41)
    assert _entry(values) == _plain(values)
    assert _entry(values) == (0.5 * values.sum() + 1.0) * 2.0


def test_a_call_from_python_is_refused():
    with pytest.raises(TypeError, match="_scaled_sum is an inner kernel.*call it from a numba.njit function"):
        _scaled_sum(np.ones(3), 2.0)


def test_an_inner_kernel_takes_no_inline_option():
    with pytest.raises(ValueError, match="takes no inline option"):
        kernel(inner=True, inline="always")


@kernel(inner=True)
def _printed(x):
    print("x is", x)  # numba's print boxes x through the function environment
    return x


@kernel()
def _entry_of_printed(x):
    return _printed(x) + 1.0


def test_environment_readers_finds_an_inner_kernel_that_reads_its_environment():
    # The positive control of the single env's check below: compiled, not run (it
    # would raise numba's "missing Environment").
    from numba import types

    from bicycle_env.common.kernels import environment_readers

    _entry_of_printed.compile((types.float64,))
    _, readers = environment_readers()
    assert any("_printed" in name for name in readers), readers


#: A package whose inner kernel two entry points call, in two processes: the second
#: compiles its entry point against the inner kernel loaded from numba's cache.
KERN = """
from bicycle_env.common.kernels import kernel


@kernel(inner=True)
def doubled(x):
    return 2.0 * x


@kernel()
def first(x):
    return doubled(x) + 1.0


@kernel()
def second(x):
    return doubled(x) - 1.0
"""


def test_a_new_entry_point_links_an_inner_kernel_from_the_cache(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "kern.py").write_text(KERN)
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{tmp_path}", "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def run(script):
        done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        return done.stdout.split()

    assert run("from pkg.kern import first; print(first(3.0))") == ["7.0"]
    cached = sorted(p.name for p in (tmp_path / "cache").rglob("kern.doubled-*.nbc"))
    assert cached, "the inner kernel was cached"
    # The second process loads doubled (numba's cache hits are counted per dispatcher)
    # and compiles only the new entry point against it.
    assert run("from pkg.kern import doubled, second; print(second(3.0), sum(doubled.stats.cache_hits.values()),"
               " sum(doubled.stats.cache_misses.values()))") == ["5.0", "1", "0"]


#: The first single env from an empty cache, then every inner kernel's module that it
#: compiled: the names of the functions in it that read a function environment.
ENVIRONMENT_SCRIPT = """
import gymnasium as gym
import bicycle_env  # noqa: F401
from bicycle_env.common.kernels import environment_readers
env = gym.make("BicyclePlanar-v0")
env.reset(seed=0)
env.step(env.action_space.sample())
n_libraries, readers = environment_readers()
print(n_libraries, len(readers))
print(readers[:5])
"""


def test_no_inner_kernel_of_the_single_env_reads_its_environment(tmp_path):
    # numba sets a function's environment pointer (a global of its module) once the
    # module is emitted; an inner kernel's is emitted only inside its entry point's,
    # after numba set it, so the code would read null. Only the Python wrapper reads
    # it, and inner kernels have none.
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", ENVIRONMENT_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    counts, readers = done.stdout.splitlines()[-2:]
    n_libraries, n_readers = map(int, counts.split())
    assert n_libraries > 20, "the single env's block kernels and stages are inner kernels"
    assert n_readers == 0, readers
