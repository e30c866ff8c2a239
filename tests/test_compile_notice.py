"""The one line before a cold numba compile: printed once when a kernel's cache index
is missing or older than its source, never when the cache is warm."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env.common import compile_notice
from bicycle_env.envs import single_env

ROOT = Path(__file__).resolve().parents[1]

COLD_CACHE_SCRIPT = """
import os, sys
from bicycle_env.common import compile_notice as notice
from bicycle_env.envs.single_env import single_env_kernels
lk = single_env_kernels(0, 0, 0)
index = notice.cache_index_path(lk.run_record)
assert str(index).startswith(os.environ["NUMBA_CACHE_DIR"]), index
print(notice.announce_cold_compile("single env", lk.run_record))
print(notice.announce_cold_compile("single env", lk.run_record))
index.parent.mkdir(parents=True, exist_ok=True)
index.write_bytes(b"")
os.utime(index, (0, 0))                     # older than the source: an edit since
print(notice.is_cold(lk.run_record))
source_mtime = os.stat(lk.run_record.py_func.__code__.co_filename).st_mtime
os.utime(index, (source_mtime + 10, source_mtime + 10))
print(notice.is_cold(lk.run_record))
"""

#: A factory's closures share one cache index file (as the envs' per-model kernels do):
#: once one closure is compiled, another with other values is still cold.
FACTORY_MODULE = """
from numba import njit


def make(code):
    @njit(cache=True)
    def kernel(x):
        return x + code
    return kernel
"""

FACTORY_SCRIPT = """
import factory
from bicycle_env.common import compile_notice as notice
one, two = factory.make(1), factory.make(2)
print(notice.is_cold(one), notice.is_cold(two))
one(1.0)
print(notice.is_cold(one), notice.is_cold(two))
"""


def test_cold_cache_prints_one_line_once(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", COLD_CACHE_SCRIPT], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "False", "True", "False"]
    lines = [line for line in done.stderr.splitlines() if line.startswith("bicycle_env: compiling")]
    assert lines == ["bicycle_env: compiling the single env's kernels once (10-45 s); "
                     "later runs load them from numba's cache"]


def test_a_factorys_other_closure_is_cold_until_compiled(tmp_path):
    (tmp_path / "factory.py").write_text(FACTORY_MODULE)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONPATH": f"{ROOT}{os.pathsep}{tmp_path}"}
    done = subprocess.run([sys.executable, "-c", FACTORY_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "True", "False", "True"]


def test_warm_cache_is_silent(capsys):
    env = gym.make("BicyclePlanar-v0")
    env.reset(seed=0)
    env.step(env.action_space.sample())  # compiled or loaded: the index is written
    env.close()
    task = env.unwrapped.task
    kernels = single_env.single_env_kernels(task.tire_model, task.slip_model, task.kernel_features)
    assert not compile_notice.is_cold(kernels.run_record)
    capsys.readouterr()
    gym.make("BicyclePlanar-v0").close()
    assert "compiling" not in capsys.readouterr().err
