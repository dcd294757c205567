"""Compile flags of every Numba kernel of the package, and the cache stamp they share.

``JIT``: cached to disk (next to the sources), NumPy's error model (a division by zero gives
``inf``/``nan`` as in NumPy and skips Python's per-division zero check). ``INLINE``: the same,
inlined at the Numba IR level where a driver calls it in its inner loop (the array arguments of a
call cost reference counting; inlined, Numba drops it). ``PARALLEL``: a driver whose ``prange``
loop Numba splits across its threads.

The cache stamp. Numba keys a cached function on *its own* source file only, so a kernel that
calls a critic's step from another file would keep running the old step after that file changed.
:class:`_PackageCacheLocator` gives every kernel under ``engine/`` and ``critics/`` one stamp: the
hash of all the ``.py`` files of those two folders, so a change to any of them recompiles what
depends on it. It plugs into Numba's cache machinery (``numba.core.caching``, stable since 0.49);
where that is not available the per-file stamp of Numba stays (correct for unchanged sources).
A critic defined outside the package (a test's) keeps the per-file stamp.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["JIT", "INLINE", "PARALLEL"]

JIT = dict(cache=True, error_model="numpy")
INLINE = dict(error_model="numpy", inline="always")
PARALLEL = dict(cache=True, error_model="numpy", parallel=True)

_KERNEL_DIRS = tuple(Path(__file__).resolve().parents[1] / d for d in ("engine", "critics"))


def _package_stamp() -> bytes:
    digest = hashlib.sha256()
    for folder in _KERNEL_DIRS:
        for file in sorted(folder.glob("*.py")):
            digest.update(file.name.encode())
            digest.update(file.read_bytes())
    return digest.digest()


def _install_locator() -> None:
    try:
        from numba.core import caching
        bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator)
        classes = caching._CacheImpl._locator_classes
    except (ImportError, AttributeError):  # another Numba: the per-file stamps stay
        return
    if any(getattr(c, "_occ_package_stamp", False) for c in classes):
        return
    stamp = _package_stamp()
    for base in bases:  # NUMBA_CACHE_DIR first, as Numba does, then the folder beside the sources

        class _PackageCacheLocator(base):
            """Numba's locator, with one source stamp for the package's kernel folders."""

            _occ_package_stamp = True

            def get_source_stamp(self):
                return stamp

            @classmethod
            def from_function(cls, py_func, py_file):
                if Path(py_file).resolve().parent not in _KERNEL_DIRS:
                    return None
                return super().from_function(py_func, py_file)

        classes.insert(classes.index(base), _PackageCacheLocator)


_install_locator()
