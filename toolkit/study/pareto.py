"""Pareto fronts of two objectives, both minimised (the tuning protocol's ``K1`` and ``cost_ratio``):
which points ran, which dominate, the front."""

from __future__ import annotations

import numpy as np

__all__ = ["DIVERGED", "valid", "dominated", "nondominated_mask", "nondominated"]

DIVERGED = 1e3
"""Both objectives of a tuning trial in which a seed diverged (such a point is not :func:`valid`)."""


def valid(points) -> np.ndarray:
    """Which rows of ``points`` (T, 2) are trials that ran: finite, first objective below :data:`DIVERGED`."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.all(np.isfinite(pts), axis=1) & (pts[:, 0] < DIVERGED)


def dominated(points, q) -> bool:
    """Whether a row of ``points`` (T, 2) dominates ``q``: no worse in both objectives (both minimised),
    better in one."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return bool(np.any(np.all(pts <= q, axis=1) & np.any(pts < q, axis=1)))


def nondominated_mask(points) -> np.ndarray:
    """Which rows of ``points`` (T, 2) are on the Pareto front: valid (:func:`valid`) and dominated by no
    other valid row."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    ok = valid(pts)
    mask = np.zeros(len(pts), dtype=bool)
    mask[ok] = [not dominated(pts[ok], q) for q in pts[ok]]
    return mask


def nondominated(points) -> np.ndarray:
    """The Pareto front of ``points`` (T, 2) (:func:`nondominated_mask`), sorted by the first objective."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    front = pts[nondominated_mask(pts)]
    return front[np.argsort(front[:, 0], kind="stable")]
