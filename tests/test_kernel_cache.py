"""The package-wide stamp on numba's kernel cache (bicycle_env.common.kernel_cache): a
kernel that reads another module's constant is compiled afresh when that module
changes, where numba's own per-file stamp would load the stale kernel."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bicycle_env.common import kernel_cache

ROOT = Path(__file__).resolve().parents[1]

#: A two-module package: the kernel in ``kern.py`` inlines a constant of ``consts.py``.
INIT = """
import os
if os.environ.get("STAMP") == "1":
    from bicycle_env.common import kernel_cache
    kernel_cache.install(os.path.dirname(__file__))
"""
KERN = """
from numba import njit
from .consts import OFFSET


@njit(cache=True)
def shifted(x):
    return x + OFFSET
"""
SCRIPT = "from pkg.kern import shifted; print(shifted(1.0))"


def run(tmp_path: Path, stamp: bool) -> str:
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{tmp_path}", "STAMP": "1" if stamp else "0"}
    env.pop("NUMBA_CACHE_DIR", None)  # the cache beside the source, as for an install
    done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def make_package(tmp_path: Path) -> Path:
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text(INIT)
    (package / "kern.py").write_text(KERN)
    (package / "consts.py").write_text("OFFSET = 1.0\n")
    return package


@pytest.mark.parametrize("stamp", [True, False], ids=["package stamp", "numba's per-file stamp"])
def test_a_change_in_another_module_recompiles_the_kernel(tmp_path, stamp):
    package = make_package(tmp_path)
    assert run(tmp_path, stamp) == "2.0"
    assert list((package / "__pycache__").glob("kern.shifted-*.nbi")), "the kernel was cached"
    (package / "consts.py").write_text("OFFSET = 10.0\n")
    # With the package stamp the kernel sees the new constant; numba's per-file stamp
    # (kern.py unchanged) loads the stale kernel: the hazard this module removes.
    assert run(tmp_path, stamp) == ("11.0" if stamp else "2.0")


def test_an_unchanged_package_loads_from_the_cache(tmp_path):
    package = make_package(tmp_path)
    assert run(tmp_path, True) == "2.0"
    data = sorted((package / "__pycache__").glob("kern.shifted-*.nbc"))
    before = [p.stat().st_mtime_ns for p in data]
    assert run(tmp_path, True) == "2.0"
    assert [p.stat().st_mtime_ns for p in sorted((package / "__pycache__").glob("kern.shifted-*.nbc"))] == before


def test_the_stamp_follows_every_source_file(tmp_path):
    package = make_package(tmp_path)
    first = kernel_cache.source_stamp(str(package))
    kernel_cache.source_stamp.cache_clear()
    (package / "consts.py").write_text("OFFSET = 1.0  # a comment\n")
    assert kernel_cache.source_stamp(str(package)) != first
    kernel_cache.source_stamp.cache_clear()


def test_installed_for_the_package():
    from numba.core import caching

    assert kernel_cache.install()  # idempotent: already installed by import bicycle_env
    ours = [c for c in caching.CacheImpl._locator_classes
            if getattr(c, "package_dir", None) == str(kernel_cache.PACKAGE_DIR)]
    assert len(ours) == 3
    assert caching.IndexDataCacheFile.save.locks_cache_folder
    assert kernel_cache.lock_saves(caching.IndexDataCacheFile)  # idempotent: one wrapper
    assert not hasattr(caching.IndexDataCacheFile.save.__wrapped__, "__wrapped__")


#: A process that saves ``N_SAVES`` entries of its own into one numba cache index, from
#: the moment the file ``go`` exists (so that all of them save at once).
SAVER = """
import os, sys, time
import bicycle_env  # locks the saves
from numba.core.caching import IndexDataCacheFile
folder, worker, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
cache = IndexDataCacheFile(folder, "probe", b"stamp")
while not os.path.exists(os.path.join(folder, "go")):
    time.sleep(0.001)
for k in range(n):
    cache.save((worker, k), ("data", worker, k))
"""
N_SAVERS, N_SAVES = 6, 40


@pytest.mark.skipif(kernel_cache.fcntl is None, reason="saves are locked on POSIX only")
def test_processes_saving_into_one_index_keep_every_entry_their_own(tmp_path):
    # numba's own save reads the index, takes the first free data file name and writes
    # both back: processes saving at once took one name for two entries (an entry then
    # loads another's data) or wrote over each other's index (an entry is lost).
    from numba.core.caching import IndexDataCacheFile

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    savers = [subprocess.Popen([sys.executable, "-c", SAVER, str(tmp_path), str(w), str(N_SAVES)], env=env,
                               stderr=subprocess.PIPE, text=True) for w in range(N_SAVERS)]
    time.sleep(0.5)
    (tmp_path / "go").touch()
    for saver in savers:
        _, stderr = saver.communicate(timeout=120)
        assert saver.returncode == 0, stderr
    cache = IndexDataCacheFile(str(tmp_path), "probe", b"stamp")
    loaded = {(w, k): cache.load((w, k)) for w in range(N_SAVERS) for k in range(N_SAVES)}
    assert loaded == {(w, k): ("data", w, k) for w in range(N_SAVERS) for k in range(N_SAVES)}
