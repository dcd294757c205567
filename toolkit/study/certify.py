"""``occ certify``: the certificate of any gain schedule on any environment, from two CSV files.

``GAINS.csv`` has the K columns of ``trace.csv`` (``K1``, ``K2``, or ``K1_i_j``, ``K2_i_j`` with i, j
from 1 for matrices), one row per step of the environment; other columns are ignored, so a
``trace.csv`` is a gains file (and, through its ``Ae``/``Be`` columns, an environment file).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import DivergenceError, InputError
from ..model.environment import from_csv
from ..truth.certificate import Certificate, certify_gains
from ..validation import as_matrix, check_observable
from .run import run

__all__ = ["read_gains", "certify_files", "run_summary_certificate", "seed_certificates",
           "trace_certificates", "across_seeds", "flat_certificate", "CERTIFICATE_COLUMNS"]


def _columns(prefix: str, rows: int, cols: int) -> list[str]:
    if rows == 1 and cols == 1:
        return [prefix]
    return [f"{prefix}_{i}_{j}" for i in range(1, rows + 1) for j in range(1, cols + 1)]


def read_gains(path, steps: int, n: int, m: int, r: int | None = None) -> np.ndarray:
    """The schedule ``K = [K1 K2]`` (steps, m, n + r) of a gains file, for an environment of ``steps``
    steps, position dimension n and force dimension m; ``r``: the reference dimension (None: read it
    from the ``K2`` columns, 0 when there are none)."""
    path = Path(path)
    name = f"--gains {path}"
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip() for h in (reader.fieldnames or []) if h is not None]
            rows = list(reader)
    except OSError as exc:
        raise InputError(f"{name}: cannot read the file ({exc.strerror})") from None
    except (csv.Error, UnicodeDecodeError) as exc:
        raise InputError(f"{name}: not a readable CSV file ({exc})") from None
    k1 = _columns("K1", m, n)
    missing = [c for c in k1 if c not in header]
    if missing:
        raise InputError(f"{name}: expected the K1 columns {k1} for an environment with n = {n}, m = {m}, "
                         f"missing {missing} (got {header[:12]}{' ...' if len(header) > 12 else ''})")
    if r is None:
        if "K2" in header:
            r = 1
        else:
            js = [int(h.split("_")[2]) for h in header if h.startswith("K2_") and len(h.split("_")) == 3
                  and h.split("_")[2].isdigit()]
            r = max(js, default=0)
    k2 = _columns("K2", m, r) if r else []
    missing = [c for c in k2 if c not in header]
    if missing:
        raise InputError(f"{name}: expected the K2 columns {k2} (r = {r}), missing {missing}")
    if len(rows) != steps:
        raise InputError(f"{name}: expected one row per step of the environment ({steps} rows), got {len(rows)}")
    values = np.empty((steps, len(k1) + len(k2)))
    for i, row in enumerate(rows):
        row = {(k or "").strip(): v for k, v in row.items()}
        for c, col in enumerate(k1 + k2):
            text = row.get(col)
            try:
                values[i, c] = float(text)
            except (TypeError, ValueError):
                raise InputError(f"{name}: row {i + 2}, column {col}: expected a number, got {text!r}") from None
            if not np.isfinite(values[i, c]):
                raise InputError(f"{name}: row {i + 2}, column {col}: expected a finite number, got {text!r}")
    K1 = values[:, : m * n].reshape(steps, m, n)
    K2 = values[:, m * n:].reshape(steps, m, r)
    return np.concatenate([K1, K2], axis=2)


def certify_files(env_file, gains_file, U=None, G=None, window: int | None = None,
                  period: int | None = None) -> Certificate:
    """Read the environment (:func:`toolkit.model.environment.from_csv`) and the gains, check ``U``, ``G``
    (46) as ``occ simulate`` does, and certify."""
    env = from_csv(env_file)
    Um = None if U is None else as_matrix("--U", U)
    if Um is not None and Um.shape[0] != Um.shape[1]:
        raise InputError(f"--U: expected a square matrix, got shape {Um.shape}")
    if G is not None:
        Gm = as_matrix("--G", G, (env.n, None if Um is None else Um.shape[0]))
        if Um is not None:
            check_observable(Um, Gm)
    K = read_gains(gains_file, env.steps, env.n, env.m, r=None if Um is None else Um.shape[0])
    if Um is not None and K.shape[2] == env.n:
        Um = None  # no K2 in the file: the reference does not enter this schedule
    return certify_gains(env.Ae, env.Be, K, U=Um, max_window=window, period=period)


def run_summary_certificate(problem, K: np.ndarray) -> dict:
    """The ``certificate`` of a run's applied gains ``K`` (N, m, n + r) on its augmented problem (47):
    the environment is ``A[:, :n, :n]``, ``B[:, :n]``, the reference generator ``A[0, n:, n:]``."""
    n = problem.n
    U = problem.A[0, n:, n:]
    return certify_gains(problem.A[:, :n, :n], problem.B[:, :n], K, U=U).as_dict()


CERTIFICATE_COLUMNS = ("certified", "certificate_constant", "certificate_rate",
                       "certificate_worst_window_contraction", "certificate_worst_window_length",
                       "certificate_transition_contracts", "certificate_transition_rate", "certificate_agrees",
                       "frozen_unstable_steps_all")
"""The certificate's columns of a sweep's ``metrics.csv`` (beside ``unstable_steps``, the frozen count
after the scoring's own rules)."""


def flat_certificate(cert: dict | None) -> dict:
    """A certificate dict as the flat :data:`CERTIFICATE_COLUMNS` (None when there is none: a diverged seed)."""
    if cert is None:
        return {c: None for c in CERTIFICATE_COLUMNS}
    w = cert["worst_window"]
    return dict(zip(CERTIFICATE_COLUMNS, (cert["certified"], cert["constant"], cert["rate"], w["contraction"],
                                          w["length"], cert["transition_contracts"], cert["transition_rate"],
                                          cert["agrees"], cert["frozen_unstable_steps"])))


def trace_certificates(result, problem) -> list[dict]:
    """The certificate of every seed's applied gains in a traced :class:`toolkit.study.run.RunResult`."""
    return [run_summary_certificate(problem, result.trace.K[:, b]) for b in range(result.trace.K.shape[1])]


def seed_certificates(scenario, method: str, seeds, params: dict | None = None, noise: float | None = None) -> list:
    """The certificate of each seed's applied gains: the seeds rerun on the per-step path (which keeps the
    gains the fused ensemble does not; the same gains to 1e-12, tests/test_ensemble.py). A seed that
    diverges gets None."""
    seeds = tuple(seeds)
    try:
        return trace_certificates(run(scenario, method, seeds=seeds, params=params, noise=noise), scenario.problem)
    except DivergenceError:
        if len(seeds) == 1:
            return [None]
    return [c for s in seeds for c in seed_certificates(scenario, method, (s,), params, noise)]


def across_seeds(certs: list) -> dict:
    """Seeds' certificates summarised: how many certified, how many whose exact window contraction says
    the same (agreeing), the worst constant and rates, the slowest seed's worst window, and the frozen
    count of all seeds."""
    ok = [(i, c) for i, c in enumerate(certs) if c is not None]
    if not ok:
        return {"seeds": len(certs), "certified_seeds": 0, "diverged_seeds": len(certs)}
    worst_i, worst = max(ok, key=lambda ic: (not ic[1]["certified"], ic[1]["rate"]))  # the slowest
    return {
        "seeds": len(certs),
        "certified_seeds": sum(c["certified"] for _, c in ok),
        "agreeing_seeds": sum(c["agrees"] for _, c in ok),
        "diverged_seeds": len(certs) - len(ok),
        "certified": all(c["certified"] for _, c in ok) and len(ok) == len(certs),
        "worst_seed_index": worst_i,
        "transition_contracts_seeds": sum(c["transition_contracts"] for _, c in ok),
        "constant_worst": max(c["constant"] for _, c in ok),
        "rate_worst": max(c["rate"] for _, c in ok),
        "transition_rate_worst": max(c["transition_rate"] for _, c in ok),
        "worst_window": {**worst["worst_window"], "seed_index": worst_i},
        "frozen_unstable_steps": sum(c["frozen_unstable_steps"] for _, c in ok),
    }
