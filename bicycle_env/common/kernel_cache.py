"""numba's on-disk kernel cache, made to follow the whole package's source.

numba keys a cached kernel on its own source file alone. The kernels here inline
functions and read constants (layouts, tire codes) from other modules, so after a
change elsewhere (an upgrade, a checkout, an edit) numba would load a stale kernel
built from the old code of those other modules, without a word. :func:`install`
puts a cache locator in front of numba's own for the files of one package: it keeps
the cache where numba's locators would (the module's ``__pycache__``, or the user-wide
cache when that is not writable), and stamps each entry with a hash of every ``.py``
file of the package, so that any change to any of them makes every cached kernel of
the package stale, and it is compiled afresh.

It also makes numba's cache saves one at a time per cache folder. numba saves an
entry by reading the folder's index, taking the first free data file name and writing
both back, with no lock, so two processes saving different kernels of one index at
once (two closures of a kernel factory, for other tire models or features: the
workers of a parallel test run, or runs of two tasks started together from a cold
cache) could take the same name, and the index would then give one of them the
other's machine code, or write over each other's index and lose entries.
:func:`install` wraps the save in an exclusive ``flock`` of the cache folder (POSIX;
elsewhere saves stay as numba makes them).

It uses numba's cache-locator classes and its cache file class
(``numba.core.caching``); with a numba that has them under other names it installs
nothing and numba's per-file stamps and saves apply.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: numba's saves stay unlocked
    fcntl = None

PACKAGE_DIR = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=None)
def source_stamp(package_dir: str | os.PathLike = PACKAGE_DIR) -> bytes:
    """A hash of the names and contents of every ``.py`` file under ``package_dir``,
    taken once per process: the source the process imported, which is what its
    kernels are compiled from."""
    package_dir = os.fspath(package_dir)
    digest = hashlib.sha256()
    for root, dirs, files in os.walk(package_dir):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(root, name)
                digest.update(os.path.relpath(path, package_dir).encode() + b"\0")
                with open(path, "rb") as fh:
                    digest.update(hashlib.sha256(fh.read()).digest())
    return digest.digest()


def _locator_for(base, package_dir: str):
    class PackageStampLocator(base):
        """numba's ``base`` locator for the files under ``package_dir``, stamped with
        the package's :func:`source_stamp`."""

        @classmethod
        def from_function(cls, py_func, py_file):
            inside = os.path.abspath(py_file).startswith(package_dir + os.sep)
            return super().from_function(py_func, py_file) if inside else None

        def get_source_stamp(self):
            return source_stamp(package_dir)

    PackageStampLocator.__name__ = f"PackageStamp{base.__name__}"
    return PackageStampLocator


def numba_locator_bases() -> tuple[type, ...]:
    """numba's cache locators in the order it tries them: a user-chosen
    NUMBA_CACHE_DIR, the module's ``__pycache__``, the user-wide cache."""
    from numba.core import caching

    return (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator)


def install(package_dir: str | os.PathLike = PACKAGE_DIR) -> bool:
    """Stamp the cached kernels of the package in ``package_dir`` with its whole
    source; before the package's first cached kernel is decorated (numba picks a kernel's
    locator when it is decorated). Idempotent; returns whether it is installed."""
    try:
        from numba.core import caching

        impl = caching.CacheImpl
        bases = numba_locator_bases()  # each of them stamped here
        cache_file = caching.IndexDataCacheFile
    except (ImportError, AttributeError):
        return False
    lock_saves(cache_file)
    package_dir = os.path.abspath(os.fspath(package_dir))
    classes = impl._locator_classes
    if any(getattr(c, "package_dir", None) == package_dir for c in classes):
        return True
    locators = [_locator_for(base, package_dir) for base in bases]
    for locator in locators:
        locator.package_dir = package_dir
    impl._locator_classes = locators + list(classes)
    return True


def lock_saves(cache_file: type) -> bool:
    """Make ``cache_file.save`` (numba's ``IndexDataCacheFile``: read the index, name
    the entry's data file, write both) hold an exclusive ``flock`` of the entry's cache
    folder, so that processes saving into one index do it one after the other. Every
    numba cache of the process takes it (a lock changes nothing but the order of the
    saves). Idempotent; returns whether saves are locked (not without ``fcntl``)."""
    save = getattr(cache_file, "save", None)
    if getattr(save, "locks_cache_folder", False):
        return True
    if fcntl is None or save is None:
        return False

    @functools.wraps(save)
    def locked_save(self, key, data):
        try:
            folder = os.open(self._cache_path, os.O_RDONLY)
        except (AttributeError, OSError):  # no folder to lock: numba's own save says what is wrong
            return save(self, key, data)
        try:
            fcntl.flock(folder, fcntl.LOCK_EX)
            return save(self, key, data)
        finally:
            os.close(folder)  # and with it the lock

    locked_save.locks_cache_folder = True
    cache_file.save = locked_save
    return True
