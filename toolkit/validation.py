"""Input checks, done once where values enter the package (the errors name the argument)."""

from __future__ import annotations

import os
import re

import numpy as np

from .errors import InputError

__all__ = [
    "as_matrix",
    "as_vector",
    "check_finite",
    "check_symmetric_psd",
    "check_symmetric_pd",
    "check_in_open_closed",
    "check_positive",
    "check_nonnegative",
    "check_nonnegative_int",
    "check_observable",
    "parse_number",
    "check_number",
    "check_method_params",
    "available_memory",
    "check_memory",
    "check_range",
    "check_flag",
]


def _tol(M: np.ndarray) -> float:
    """A tolerance that scales with the matrix (STYLE lesson 4): relative to its own norm, so that a weight
    of 2e-16 is as positive definite as one of 1 (only the ratio of the weights matters)."""
    return float(np.spacing(np.linalg.norm(M)) * 100)


# ---------------------------------------------------------------------------------------------------
# the one reader of numbers: text (a CSV cell, a command-line value) and values (JSON, TOML, Python)

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:inf|infinity|nan)", re.IGNORECASE)
"""A decimal literal: no digit separators (``0_96``, which Python's ``float`` reads as 96), no hex, no words."""


def parse_number(name: str, text) -> float:
    """The number written in ``text`` (surrounding blanks allowed), or an :class:`InputError` naming
    ``name``: a decimal literal only (``0.96``, ``-1e-3``, ``inf``), never ``0_96`` or ``true``."""
    if not isinstance(text, str) or not _NUMBER.fullmatch(text.strip()):
        raise InputError(f"{name}: expected a number, got {text!r}")
    return float(text)


def check_number(name: str, value) -> float:
    """``value`` as a float when it is a real number (int, float, NumPy number), never a boolean or a string
    (``true`` is not 1, ``"1e-6"`` is not a float)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name}: expected a number, got {_short(value)}")
    return float(value)


def check_method_params(method: str, params: dict, defaults: dict) -> dict:
    """Each method parameter of the kind of its default: a flag (``true``/``false``) where the default is one,
    a number (never a boolean or a string) where it is a number. Names and ranges are the method's to check
    (:func:`toolkit.critics.registry.check_params`); ``defaults`` are the method's
    (:func:`toolkit.critics.registry.defaults`)."""
    for name, value in params.items():
        default = defaults.get(name)
        if isinstance(default, bool):
            if not isinstance(value, (bool, np.bool_)):
                raise InputError(f"{name}: expected true or false (a flag of {method!r}), got {_short(value)}")
        elif isinstance(default, (int, float)):
            check_number(name, value)
        elif value is not None and _has_bool_or_text(value):
            raise InputError(f"{name}: expected numbers, got {_short(value)}")
    return params


def as_matrix(name: str, value, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array; scalars become 1x1.

    ``shape`` entries that are ``None`` are free.
    """
    M = _real_array(name, value, "a real matrix")
    if M.ndim == 0:
        M = M.reshape(1, 1)
    elif M.ndim == 1:
        M = M.reshape(-1, 1) if shape is None or shape[1] in (None, 1) else M.reshape(1, -1)
    if M.ndim != 2:
        raise InputError(f"{name}: expected a 2-D matrix, got an array of shape {M.shape}")
    if M.size == 0:
        raise InputError(f"{name}: expected a non-empty matrix, got shape {M.shape}")
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and M.shape[axis] != want:
                raise InputError(
                    f"{name}: expected shape {tuple('any' if s is None else s for s in shape)}, "
                    f"got {M.shape}"
                )
    check_finite(name, M)
    return M


def _has_bool_or_text(value) -> bool:
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_has_bool_or_text(v) for v in value)
    return False


def _real_array(name: str, value, what: str) -> np.ndarray:
    """``value`` as a new float array (a copy: the caller's array is never kept or changed); booleans,
    strings, dicts and ragged lists are refused by name."""
    if value is None or isinstance(value, dict) or _has_bool_or_text(value) or \
            (isinstance(value, np.ndarray) and value.dtype.kind not in "iuf"):
        raise InputError(f"{name}: expected {what}, got {_short(value)}")
    try:
        with np.errstate(over="ignore"):
            return np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"{name}: expected {what}, got {_short(value)}") from exc


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def as_vector(name: str, value) -> np.ndarray:
    """``value`` (a number, a list or an array of any shape) as a new finite 1-D float array."""
    v = _real_array(name, value, "a number or a list of numbers").reshape(-1)
    if v.size == 0:
        raise InputError(f"{name}: expected at least one number, got {_short(value)}")
    check_finite(name, v)
    return v


def check_finite(name: str, values) -> None:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{name}: expected finite numbers, got {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}")


def _check_symmetric(name: str, M: np.ndarray) -> None:
    if M.shape[0] != M.shape[1]:
        raise InputError(f"{name}: expected a square matrix, got shape {M.shape}")
    if np.max(np.abs(M - M.T), initial=0.0) > _tol(M):
        raise InputError(f"{name}: expected a symmetric matrix, got {M.tolist()}")


def check_symmetric_psd(name: str, M: np.ndarray) -> np.ndarray:
    """``M = M' >= 0`` (the tracking weight S1 of (44))."""
    _check_symmetric(name, M)
    eig = np.linalg.eigvalsh(M)
    if eig.min() < -_tol(M):
        raise InputError(f"{name}: expected a positive semidefinite matrix, got eigenvalues {eig.tolist()}")
    return 0.5 * (M + M.T)


def check_symmetric_pd(name: str, M: np.ndarray) -> np.ndarray:
    """``M = M' > 0`` (the force weight R1 of (44))."""
    _check_symmetric(name, M)
    eig = np.linalg.eigvalsh(M)
    if eig.min() <= _tol(M):
        raise InputError(f"{name}: expected a positive definite matrix, got eigenvalues {eig.tolist()}")
    return 0.5 * (M + M.T)


def check_in_open_closed(name: str, value, low: float, high: float) -> float:
    """``low < value <= high`` (the forgetting factor lies in (0, 1])."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a number in ({low}, {high}], got {value!r}") from exc
    if not (np.isfinite(v) and low < v <= high):
        raise InputError(f"{name}: expected a number in ({low}, {high}], got {value!r}")
    return v


def check_positive(name: str, value, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a positive number, got {value!r}") from exc
    if not ((np.isfinite(v) or (allow_inf and v == np.inf)) and v > 0):
        raise InputError(f"{name}: expected a positive number{' (inf allowed)' if allow_inf else ''}, got {value!r}")
    return v


def check_nonnegative(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a non-negative number, got {value!r}") from exc
    if not (np.isfinite(v) and v >= 0):
        raise InputError(f"{name}: expected a non-negative number, got {value!r}")
    return v


def check_nonnegative_int(name: str, value, minimum: int = 0) -> int:
    message = f"{name}: expected an integer >= {minimum}, got {value!r}"
    if isinstance(value, bool):
        raise InputError(message)
    try:
        v = int(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(message) from exc
    if v != value or v < minimum:
        raise InputError(message)
    return v


def check_observable(U: np.ndarray, G: np.ndarray) -> None:
    """(46) requires ``(U, G)`` observable: the observability matrix has full column rank."""
    q = U.shape[0]
    O = np.vstack([G @ np.linalg.matrix_power(U, i) for i in range(q)])
    rank = np.linalg.matrix_rank(O)
    if rank < q:
        raise InputError(
            f"(U, G): expected an observable pair (observability matrix of rank {q}), got rank {rank}"
        )


# ---------------------------------------------------------------------------------------------------
# the one resource check: before any allocation sized by input


def available_memory() -> int:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``; else the free physical pages)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def check_memory(name: str, value, nbytes: float) -> None:
    """Refuse ``value`` of the argument ``name`` when what it sizes, about ``nbytes``, exceeds the memory
    available, before anything is allocated (never a MemoryError half-way through)."""
    free = available_memory()
    if not nbytes <= free:
        raise InputError(f"{name}: {value} needs about {nbytes / 2**30:.3g} GiB of memory, more than the "
                         f"{free / 2**30:.3g} GiB available; expected a smaller value")


def check_range(name, value, low, high, integer=False):
    """``low <= value <= high`` (an integer where ``integer``), or an InputError naming the setting."""
    if integer:
        v = check_nonnegative_int(name, value, minimum=low)
        if v > high:
            raise InputError(f"{name}: expected an integer in [{low}, {high}], got {value!r}")
        return v
    v = check_nonnegative(name, value) if low >= 0 else float(value)
    if not (low <= v <= high):
        raise InputError(f"{name}: expected a number in [{low:g}, {high:g}], got {value!r}")
    return v


def check_flag(name, value):
    """A boolean setting: true/false or 1/0, or an InputError naming it."""
    if value in (0, 1, True, False) and not isinstance(value, float):
        return bool(value)
    raise InputError(f"{name}: expected true/false (or 1/0), got {value!r}")
