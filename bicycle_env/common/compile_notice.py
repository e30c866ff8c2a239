"""One line on stderr before numba compiles the env's kernels from cold.

The kernels are compiled on their first call and cached on disk (``cache=True``);
later processes load them in under a second. The first call in a fresh environment
(or after an edit) compiles for a while with nothing on screen, so the envs call
:func:`announce_cold_compile` with their entry kernels when they are built: if a
kernel's cache index is missing, or holds no entry for it that is fresh (numba's
check of the source stamp, which :mod:`.kernel_cache` makes the whole package's),
it prints once per process::

    bicycle_env: compiling the single env's kernels once (10-45 s); later runs load them from numba's cache

The check reads the index file only (numba's own cache locators say where it lives),
not the cached code. It is a forecast: an index with an entry for other argument
types still compiles without the line.
"""

from __future__ import annotations

import inspect
import os
import sys
from pathlib import Path

from .kernel_cache import numba_locator_bases

#: The range [s] the notice gives for each kind of env's first compile from an empty
#: cache: it covers the project's 2-core machines at their quick and slow hours and
#: under load (measured by ``benchmarks/compile_time.py``; see
#: docs/performance.md#cold-compile). A vector env made after a single env of its id
#: compiles only its own entry points (the low end); made first, the block kernels too.
COLD_COMPILE_SECONDS = {"single env": (10, 45), "vector env": (3, 45)}

_announced: set[str] = set()


def cache_index_path(kernel) -> Path | None:
    """Where numba keeps the cache index of the cached numba ``kernel``
    (None when no cache location applies)."""
    py_func = kernel.py_func
    source = inspect.getfile(py_func)
    for locator_class in numba_locator_bases():
        locator = locator_class.from_function(py_func, source)
        if locator is not None:
            module = py_func.__module__.split(".")[-1]
            # numba writes a closure's "<locals>" as "locals"
            qualname = py_func.__qualname__.replace("<locals>", "locals")
            name = (f"{module}.{qualname}-{py_func.__code__.co_firstlineno}"
                    f".py{sys.version_info[0]}{sys.version_info[1]}{sys.abiflags}.nbi")
            return Path(locator.get_cache_path()) / name
    return None


def is_cold(kernel) -> bool:
    """True when ``kernel`` has no cache index, or its index (read as numba reads it:
    empty when its source stamp is stale) has no entry for the kernel's code, and for
    a kernel made by a factory, as the envs' per-model kernels are, its closure's
    values."""
    index = cache_index_path(kernel)
    if index is None or not index.exists():
        return True
    return not _index_has_entry(kernel)


def _index_has_entry(kernel) -> bool:
    # The entries are keyed by (signature, target, (code hash, closure values hash)):
    # numba's own key, less the signature, says whether this code has any. Read through
    # numba's cache object.
    try:
        cache = kernel._cache
        wanted = cache._index_key(None, kernel.targetctx.codegen())[1:]
        return any(tuple(key[1:]) == wanted for key in cache._cache_file._load_index())
    except Exception:  # another numba's internals: the index's age decides
        try:
            return cache_index_path(kernel).stat().st_mtime >= os.stat(inspect.getfile(kernel.py_func)).st_mtime
        except OSError:
            return False


def announce_cold_compile(what: str, *kernels, stream=None) -> bool:
    """Print the one-line notice for ``what`` (a key of :data:`COLD_COMPILE_SECONDS`)
    if any of ``kernels`` will compile from cold and it has not been printed in this
    process; returns whether it printed."""
    if what not in COLD_COMPILE_SECONDS:
        raise ValueError(f"what must be one of {sorted(COLD_COMPILE_SECONDS)}, got {what!r}")
    if what in _announced or not any(is_cold(k) for k in kernels):
        return False
    _announced.add(what)
    low, high = COLD_COMPILE_SECONDS[what]
    print(f"bicycle_env: compiling the {what}'s kernels once ({low}-{high} s); "
          "later runs load them from numba's cache", file=stream or sys.stderr, flush=True)
    return True
