"""The cache stamp shared by the compiled kernels of ``engine/``, ``critics/`` and ``robot/``; their
compile flags (``JIT``, ``INLINE``) are ``toolkit.jit``'s, re-exported here.

The cache stamp. Numba keys a cached function on *its own* source file only, so a kernel that
calls a critic's step from another file would keep running the old step after that file changed.
:class:`_PackageCacheLocator` gives every kernel under ``engine/``, ``critics/`` and ``robot/`` one stamp:
the hash of all the ``.py`` files of those folders and of the flags, so a change to any of them recompiles what
depends on it. It plugs into Numba's cache machinery (``numba.core.caching``: ``CacheImpl._locator_classes``, named
``_CacheImpl`` in numba 0.60); where that is not available the import fails with the reason, because the
per-file stamp of Numba would let the fused driver run a critic's old step after the critic changed
(tests/test_protocol.py checks that the stamp is installed).
A critic defined outside the package (a test's) keeps the per-file stamp.
"""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

import numba
from numba.core import caching

from ..jit import INLINE, JIT

__all__ = ["JIT", "INLINE"]

_PACKAGE = Path(__file__).resolve().parents[1]
_KERNEL_DIRS = tuple(_PACKAGE / d for d in ("engine", "critics", "robot"))  # robot/'s kernels call engine.linalg
_FLAGS = _PACKAGE / "jit.py"  # the compile flags: a change recompiles every kernel


def _package_stamp() -> bytes:
    digest = hashlib.sha256(_FLAGS.read_bytes())
    for folder in _KERNEL_DIRS:
        for file in sorted(folder.glob("*.py")):
            digest.update(file.name.encode())
            digest.update(file.read_bytes())
    return digest.digest()


def _locator_classes():
    """Numba's list of cache locator classes (``CacheImpl._locator_classes``; ``_CacheImpl`` in 0.60)."""
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list):
        raise ImportError(f"numba {numba.__version__}: its cache has no list of locator classes (numba.core.caching."
                          "CacheImpl._locator_classes); without it a kernel calling another file's kernel would run "
                          "stale machine code after that file changed. Install a numba that has it (0.60 and 0.68.1 "
                          "do)")
    return caching, classes


def installed() -> bool:
    """Whether the package's cache stamp is in Numba's locator list (the tests check it)."""
    _, classes = _locator_classes()
    return any(getattr(c, "_occ_package_stamp", False) for c in classes)


def _install_locator() -> None:
    if installed():
        return
    caching, classes = _locator_classes()  # raises where Numba has no locator list: no silent fallback
    bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator)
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


def _tolerate_stale_index() -> None:
    """A cache index that names a class or module the sources no longer have is no index: recompile.

    Numba keeps each kernel's compiled signatures in an index (``*.nbi``), pickled together with the source
    stamp, and unpickles it before it compares the stamp. A signature names the classes of its arguments
    (a ``NamedTuple`` of arrays: ``toolkit.engine.scratch.TileScratch``), so after a class moved to another
    module, or a module was renamed, loading the old index raised ``AttributeError`` at the first call, in a
    checkout updated over its old cache, instead of compiling anew. The same index with the same stamp loads
    as before; what cannot be unpickled is treated as stale, as Numba treats an index of another stamp
    (tests/test_protocol.py). Where Numba has no ``IndexDataCacheFile._load_index`` nothing is changed."""
    cache_file = getattr(caching, "IndexDataCacheFile", None)
    load = getattr(cache_file, "_load_index", None)
    if load is None or getattr(load, "_occ_tolerant", False):
        return

    def _load_index(self):
        try:
            return load(self)
        except (AttributeError, ImportError, pickle.UnpicklingError, EOFError):
            return {}  # as an index of another stamp: compiled again, and the index written anew

    _load_index._occ_tolerant = True
    cache_file._load_index = _load_index


def tolerates_stale_index() -> bool:
    """Whether a stale cache index is recompiled rather than raised (:func:`_tolerate_stale_index`)."""
    return getattr(getattr(caching.IndexDataCacheFile, "_load_index", None), "_occ_tolerant", False)


_install_locator()
_tolerate_stale_index()
