"""The package-wide stamp on numba's kernel cache (bicycle_env.common.kernel_cache): a
kernel that reads another module's constant is compiled afresh when that module
changes, where numba's own per-file stamp would load the stale kernel."""

from __future__ import annotations

import os
import subprocess
import sys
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
