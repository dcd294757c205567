"""The unknown time-varying environment (1): ``x(k+1) = Ae(k) x(k) + Be(k) f(k)``, with the paper's profile (53)."""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import InputError
from ..validation import _real_array, available_memory, check_finite, check_memory, check_nonnegative_int, check_positive, parse_number

__all__ = ["Environment", "paper_profile", "abrupt_profile", "constant_environment", "from_callables", "from_csv",
           "bytes_per_step"]


@dataclass(frozen=True)
class Environment:
    """The unknown environment (1): ``x(k+1) = Ae(k) x(k) + Be(k) f(k)`` at steps 0..N-1.

    Invariant: both matrices finite, with the same number of steps N >= 1. The arrays are the
    environment's own (copies of what was given, read-only); the caller's arrays are neither kept nor
    changed.

    Parameters
    ----------
    Ae : (N, n, n) or (N,) array_like
        The state matrices of (1), one per step (a 1-D array: a scalar environment, n = 1).
    Be : (N, n, m) or (N,) array_like
        The input matrices of (1), one per step.
    name : str, optional
        A label of the environment (``"custom"``).

    Attributes
    ----------
    Ae : (N, n, n) ndarray
        Read-only copy of ``Ae``.
    Be : (N, n, m) ndarray
        Read-only copy of ``Be``.
    name : str
        The label.

    Raises
    ------
    InputError
        If a shape does not match, the steps differ, there is no step or an entry is not finite.

    References
    ----------
    The environment model (1) of the paper (Wang, Li, Ge, Lee, Section II).

    Examples
    --------
    >>> from toolkit import Environment
    >>> env = Environment([0.9, 0.8], [-0.1, -0.2])
    >>> env.Ae.shape, env.Be.shape, env.steps
    ((2, 1, 1), (2, 1, 1), 2)
    """

    Ae: np.ndarray
    Be: np.ndarray
    name: str = "custom"

    def __post_init__(self):
        Ae = _real_array("Ae", self.Ae, "an array of shape (N, n, n) or (N,)")  # a copy, never a view
        Be = _real_array("Be", self.Be, "an array of shape (N, n, m) or (N,)")
        if not isinstance(self.name, str):
            raise InputError(f"name: expected a string, got {self.name!r}")
        if Ae.ndim == 1:
            Ae = Ae[:, None, None]
        if Be.ndim == 1:
            Be = Be[:, None, None]
        if Ae.ndim != 3 or Ae.shape[1] != Ae.shape[2]:
            raise InputError(f"Ae: expected shape (N, n, n), got {Ae.shape}")
        if Be.ndim != 3 or Be.shape[0] != Ae.shape[0] or Be.shape[1] != Ae.shape[1]:
            raise InputError(f"Be: expected shape ({Ae.shape[0]}, {Ae.shape[1]}, m) to match Ae {Ae.shape}, got {Be.shape}")
        if Ae.shape[0] < 1:
            raise InputError("Ae: expected at least one step, got 0")
        check_finite("Ae", Ae)
        check_finite("Be", Be)
        Ae.setflags(write=False)
        Be.setflags(write=False)
        object.__setattr__(self, "Ae", Ae)
        object.__setattr__(self, "Be", Be)

    @property
    def steps(self) -> int:
        return self.Ae.shape[0]

    @property
    def n(self) -> int:
        """Dimension of the position x."""
        return self.Ae.shape[1]

    @property
    def m(self) -> int:
        """Dimension of the force f."""
        return self.Be.shape[2]

    def window(self, start: int, stop: int) -> "Environment":
        return Environment(self.Ae[start:stop], self.Be[start:stop], self.name)


def paper_profile(steps: int, start: int = 0) -> Environment:
    """The simulation values (53) of the paper, steps ``start .. start+steps-1``::

        Ae(k) = 1 - 0.004 / (0.1 [sin(5e-4 k) + 1.1])
        Be(k) = -0.01 / (0.1 [sin(5e-4 k) + 1.1])

    The response to force is strongest at ``sin = -1`` (k ~ 9425): ``Ae = 0.6``, ``Be = -1.0``.

    Parameters
    ----------
    steps : int
        Number of steps N (at least 1).
    start : int, optional
        The first step k (0).

    Returns
    -------
    Environment
        The scalar environment (n = m = 1) named ``"paper"``.

    Raises
    ------
    InputError
        If ``steps`` is not an integer of at least 1.

    References
    ----------
    The simulation profile (53) of the paper (Section IV).

    Examples
    --------
    >>> from toolkit import paper_profile
    >>> env = paper_profile(10000)
    >>> round(float(env.Ae[9425, 0, 0]), 3), round(float(env.Be[9425, 0, 0]), 3)
    (0.6, -1.0)
    """
    steps = check_nonnegative_int("steps", steps, minimum=1)
    k = np.arange(start, start + steps, dtype=float)
    s = 0.1 * (np.sin(5e-4 * k) + 1.1)  # (53)
    return Environment(1.0 - 0.004 / s, -0.01 / s, name="paper")


ABRUPT_CHANGES = ((2000, 0.25), (4000, 1.0))
"""The damping steps of :func:`abrupt_profile`: from step 2000 a quarter of (53)'s, from 4000 (53)'s again."""


def abrupt_profile(steps: int = 6000, changes=ABRUPT_CHANGES) -> Environment:
    """Profile (53) with abrupt steps in the damping, to see whether a method re-learns after a change::

        d(k) = 0.1 [sin(5e-4 k) + 1.1] c(k),   Ae(k) = 1 - 0.004 / d(k),   Be(k) = -0.01 / d(k)

    with ``c(k)`` the factor of the last ``(start, factor)`` of ``changes`` at or before k (1 before
    the first). By default the damping drops to a quarter on steps [2000, 4000) and is restored at
    4000: the optimal K1 jumps by about 17 % at each change, K2 by about 9 %. ``envs/abrupt.csv`` is
    this profile written with :func:`repr` of each value (run it as
    ``occ simulate --scenario episodic --env-file envs/abrupt.csv``: 6000 steps, re-trigger every 300).

    Parameters
    ----------
    steps : int, optional
        Number of steps N (6000).
    changes : sequence of (int, float), optional
        The ``(start, factor)`` pairs of the damping, in order of ``start``
        (``ABRUPT_CHANGES``); each factor positive.

    Returns
    -------
    Environment
        The scalar environment named ``"abrupt"``.

    Raises
    ------
    InputError
        If ``steps`` is not an integer of at least 1 or a factor is not positive.

    References
    ----------
    The simulation profile (53) of the paper (Section IV), with the damping scaled by ``c(k)``.

    Examples
    --------
    >>> from toolkit import abrupt_profile, paper_profile
    >>> env, smooth = abrupt_profile(), paper_profile(6000)
    >>> bool(env.Be[1999, 0, 0] == smooth.Be[1999, 0, 0]), bool(env.Be[2000, 0, 0] == 4 * smooth.Be[2000, 0, 0])
    (True, True)
    """
    steps = check_nonnegative_int("steps", steps, minimum=1)
    k = np.arange(steps, dtype=float)
    factor = np.ones(steps)
    for start, value in changes:
        factor[int(start):] = check_positive("changes: damping factor", value)
    d = 0.1 * (np.sin(5e-4 * k) + 1.1) * factor  # (53) with the steps
    return Environment(1.0 - 0.004 / d, -0.01 / d, name="abrupt")


def constant_environment(Ae, Be, steps: int) -> Environment:
    """A time-invariant environment: the same ``Ae``, ``Be`` at every step.

    Parameters
    ----------
    Ae : (n, n) array_like or float
        The state matrix of (1).
    Be : (n, m) array_like or float
        The input matrix of (1) (a vector of n entries: m = 1).
    steps : int
        Number of steps N (at least 1).

    Returns
    -------
    Environment
        The environment named ``"constant"``.

    Raises
    ------
    InputError
        If ``steps`` is not an integer of at least 1, or the matrices do not fit (1).

    Examples
    --------
    >>> from toolkit import constant_environment
    >>> env = constant_environment([[0.9, 0.1], [0.0, 0.8]], [-0.1, -0.2], steps=5)
    >>> env.Ae.shape, env.Be.shape
    ((5, 2, 2), (5, 2, 1))
    """
    steps = check_nonnegative_int("steps", steps, minimum=1)
    Ae = np.atleast_2d(np.asarray(Ae, dtype=float))
    Be = np.asarray(Be, dtype=float)
    Be = Be.reshape(Ae.shape[0], -1) if Be.ndim < 2 else Be
    return Environment(np.broadcast_to(Ae, (steps,) + Ae.shape).copy(),
                       np.broadcast_to(Be, (steps,) + Be.shape).copy(), name="constant")


def from_callables(Ae: Callable[[int], object], Be: Callable[[int], object], steps: int) -> Environment:
    """An environment whose ``Ae(k)`` and ``Be(k)`` are functions of the step k (scalars or matrices).

    Parameters
    ----------
    Ae : callable
        ``Ae(k)``: the state matrix of (1) at step k, a scalar or an (n, n) array.
    Be : callable
        ``Be(k)``: the input matrix at step k, a scalar or an (n, m) array.
    steps : int
        Number of steps N (at least 1).

    Returns
    -------
    Environment
        The environment named ``"callable"``.

    Raises
    ------
    InputError
        If ``steps`` is not an integer of at least 1, or a value is not finite or does not fit (1).

    Examples
    --------
    >>> from toolkit import from_callables
    >>> env = from_callables(lambda k: 1 - 0.01 * k, lambda k: -0.1, steps=3)
    >>> env.Ae[:, 0, 0]
    array([1.  , 0.99, 0.98])
    """
    steps = check_nonnegative_int("steps", steps, minimum=1)
    A = np.array([np.atleast_2d(np.asarray(Ae(k), dtype=float)) for k in range(steps)])
    B = [np.asarray(Be(k), dtype=float) for k in range(steps)]
    B = np.array([b.reshape(A.shape[1], -1) for b in B])
    return Environment(A, B, name="callable")


def from_csv(path: str | Path) -> Environment:
    r"""Read an environment file: one row per step.

    Scalar environments use the columns ``Ae,Be``; matrix ones ``Ae_i_j`` (n x n) and ``Be_i_j``
    (n x m), indices from 1. Extra columns are ignored. The number of rows sets the number of steps.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    Environment
        The environment, named after the path.

    Raises
    ------
    InputError
        If the file cannot be read, a column is missing or repeated, a cell is not a finite number,
        or there is no row; the message names the file, the row and the column.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from toolkit import from_csv
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "env.csv"
    >>> _ = path.write_text("Ae,Be\n0.9,-0.1\n0.8,-0.2\n")
    >>> from_csv(path).Be[:, 0, 0]
    array([-0.1, -0.2])
    """
    path = Path(path)
    name = f"env-file {path}"
    try:
        text = _bounded_text(path, name)
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = reader.fieldnames or []
        rows = list(reader)
    except OSError as exc:
        raise InputError(f"{name}: cannot read the file ({exc.strerror})") from exc
    except (csv.Error, UnicodeDecodeError) as exc:
        raise InputError(f"{name}: not a readable CSV file ({exc})") from exc
    header = [h.strip() for h in header if h is not None]
    duplicated = sorted({h for h in header if header.count(h) > 1 and h})
    if duplicated:
        raise InputError(f"{name}: expected each column once, got {duplicated} more than once")
    if "Ae" in header and "Be" in header:
        a_cols, b_cols, n, m = ["Ae"], ["Be"], 1, 1
    else:
        a_idx = [_index(h) for h in header if h.startswith("Ae_")]
        b_idx = [_index(h) for h in header if h.startswith("Be_")]
        if not a_idx or not b_idx or None in a_idx or None in b_idx or min(min(ix) for ix in a_idx + b_idx) < 1:
            raise InputError(f"{name}: expected the columns 'Ae,Be' (or Ae_i_j, Be_i_j with i, j from 1), "
                             f"got {header}")
        n = max(i for i, _ in a_idx)
        m = max(j for _, j in b_idx)
        a_cols = [f"Ae_{i}_{j}" for i in range(1, n + 1) for j in range(1, n + 1)]
        b_cols = [f"Be_{i}_{j}" for i in range(1, n + 1) for j in range(1, m + 1)]
        missing = [c for c in a_cols + b_cols if c not in header]
        if missing:
            raise InputError(f"{name}: missing the columns {missing}")
    if not rows:
        raise InputError(f"{name}: expected at least one row of data, got none")
    values = np.empty((len(rows), len(a_cols) + len(b_cols)))
    for r, row in enumerate(rows):
        if None in row:  # csv.DictReader's key for cells beyond the header
            raise InputError(f"{name}: row {r + 2}: expected {len(header)} cells like the header, got more")
        row = {(k or "").strip(): v for k, v in row.items()}
        for c, col in enumerate(a_cols + b_cols):
            text = row.get(col)
            values[r, c] = parse_number(f"{name}: row {r + 2}, column {col}", text)
            if not np.isfinite(values[r, c]):
                raise InputError(f"{name}: row {r + 2}, column {col}: expected a finite number, got {text!r}")
    A = values[:, : n * n].reshape(-1, n, n)
    B = values[:, n * n :].reshape(-1, n, m)
    return Environment(A, B, name=str(path))


def bytes_per_step(n: int, q: int, m: int) -> int:
    """An upper estimate of the memory one step of a traced run holds (l = n + q): the environment and the
    augmented problem (48), the ground truth's Riccati solutions and gains (9) and the trace (state, force,
    noise, applied gains) with their scores: about 16 matrices of l x l, l x m or l, in doubles."""
    l = n + q
    return 8 * (6 * l * l + 8 * l * m + 8 * l + 16)


CSV_BYTES_PER_STEP = 4
"""The shortest row of an environment file, ``1,1`` and its newline: the most steps a byte can make."""


def _bounded_text(path: Path, name: str) -> str:
    """The file's text, read only when the run it sizes fits in memory (one step per row, at least
    :data:`CSV_BYTES_PER_STEP` bytes a row): a regular file is judged by its size before it is read; a
    stream (a pipe, ``/dev/zero``) is read up to that bound and refused beyond it."""
    per_byte = bytes_per_step(1, 1, 1) / CSV_BYTES_PER_STEP
    with path.open("rb") as fh:
        size = os.fstat(fh.fileno()).st_size if path.is_file() else None
        if size is not None:
            check_memory("--env-file", f"{str(path)!r} ({size} bytes)", size * per_byte)
            data = fh.read()
        else:
            limit = int(available_memory() / per_byte)
            data = fh.read(limit + 1)
            if len(data) > limit:
                check_memory("--env-file", f"{str(path)!r} (a stream of more than {limit} bytes)",
                             (limit + 1) * per_byte * 2)
                raise InputError(f"{name}: more than {limit} bytes, more than fits in memory")
    return data.decode()


def _index(column: str):
    parts = column.split("_")
    if len(parts) != 3 or not parts[1].isdigit() or not parts[2].isdigit():
        return None
    return int(parts[1]), int(parts[2])
