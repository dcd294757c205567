"""The identity of the code that computed a result: a SHA-256 of the package's own sources.

A saved result (a sweep's chunk) is reused only by the code that made it: the package version stays
the same across many commits, while any change of a default, a kernel or a metric changes this digest.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

__all__ = ["code_identity"]


@lru_cache(maxsize=1)
def code_identity() -> str:
    """SHA-256 over the package's ``.py`` files (their paths inside the package and their bytes, in path order)."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for file in sorted(root.rglob("*.py")):
        rel = file.relative_to(root).as_posix()
        if "__pycache__" in rel:
            continue
        digest.update(rel.encode() + b"\0" + file.read_bytes() + b"\0")
    return digest.hexdigest()
