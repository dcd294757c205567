"""What every method shares: the gain it applies, and the guard that keeps a learned gain safe."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import kernels
from ..errors import InputError


__all__ = ["Method", "GainGuard", "REJECTION_REASONS"]

REJECTION_REASONS = (
    "",
    "estimated H is not positive definite (Lemma 2)",
    "estimated H_ff is not positive definite: (52) has no minimum",
    "gain is not finite",
    "gain norm exceeds gain_limit",
)


class Method:
    """A policy ``f = -K(k) eta + e`` for a batch of B runs.

    ``gain(k)`` is the gain (B, m, l) applied at step k; ``observe`` receives the transition
    ``eta(k), f(k) -> eta(k+1)`` with its utility ``g(k)`` (51); ``valid`` is False where the
    transition is not one of the system (a reference re-trigger) and must not be learned from.
    """

    name = "method"

    def gain(self, k: int) -> np.ndarray:
        raise NotImplementedError

    def observe(self, k: int, eta: np.ndarray, f: np.ndarray, g: np.ndarray, eta_next: np.ndarray,
                valid: bool) -> None:
        """Model-based methods ignore the data."""

    @staticmethod
    def check_measurement(k: int, eta: np.ndarray, f: np.ndarray, g: np.ndarray, eta_next: np.ndarray) -> None:
        """A learning method refuses a non-finite measurement instead of learning NaN from it."""
        if kernels.all_finite(eta, f, g, eta_next):  # the fast path of every step (0.3 µs; NumPy's is 16)
            return
        for name, value in (("eta(k) = [x; p]", eta), ("f(k)", f), ("g(k)", g), ("eta(k+1) = [x; p]", eta_next)):
            if not np.all(np.isfinite(value)):
                raise InputError(f"measurement {name} at step {k}: expected finite numbers, got {np.asarray(value).tolist()}")

    def diagnostics(self) -> list[dict]:
        """One dict per batch element, for ``summary.json``."""
        return [{} for _ in range(self.batch)]


@dataclass
class GainGuard:
    """The record of the guard that accepts a learned gain only when it is safe (``kernels._improve``);
    otherwise the previous gain stays (the safe policy).

    The checks are model-free: the estimated ``H`` positive definite (Lemma 2), its ``H_ff`` block
    positive definite (so that (52) is a minimiser), the gain finite, its norm below
    ``gain_limit``. An accepted gain is approached by a step of at most ``max_gain_step * max(|K|, 1)``
    (a trust region: the optimal gain of a slowly varying environment does not jump, a badly
    conditioned estimate does); ``clipped`` counts the steps it shortened. The watchdog
    (``kernels._watchdog_one``): once ``|eta|`` exceeds ``watchdog_factor * |eta(0)|`` the run stops
    learning and applies the initial gain ``K0`` (Algorithm 1 starts from a stabilising policy).
    ``first_step``/``first_reason`` record the first rejection of each run.

    The per-run records live in one int64 array ``counters`` (B, 6) that the kernels update (columns
    ``kernels.REJECTED`` ... ``kernels.FELL_BACK``); the named attributes are views of its columns.
    """

    batch: int
    l: int
    gain_limit: float
    max_gain_step: float
    K0: np.ndarray = None
    watchdog_factor: float = 100.0
    counters: np.ndarray = field(init=False)
    limit: np.ndarray = field(init=False)

    def __post_init__(self):
        self.limit = np.zeros(self.batch)
        self.counters = np.zeros((self.batch, 6), dtype=np.int64)
        self.counters[:, kernels.FIRST_STEP] = -1
        self.counters[:, kernels.FELL_BACK] = -1

    rejected = property(lambda self: self.counters[:, kernels.REJECTED])
    clipped = property(lambda self: self.counters[:, kernels.CLIPPED])
    h_not_pd = property(lambda self: self.counters[:, kernels.H_NOT_PD_STEPS])
    first_step = property(lambda self: self.counters[:, kernels.FIRST_STEP])
    first_reason = property(lambda self: self.counters[:, kernels.FIRST_REASON])
    fell_back = property(lambda self: self.counters[:, kernels.FELL_BACK])

    def report(self, b: int) -> dict:
        out = {
            "rejected_updates": int(self.rejected[b]),
            "clipped_updates": int(self.clipped[b]),
            "h_not_pd_steps": int(self.h_not_pd[b]),
            "first_rejection_step": None if self.first_step[b] < 0 else int(self.first_step[b]),
            "first_rejection_reason": REJECTION_REASONS[int(self.first_reason[b])] or None,
            "safe_policy": "keep the last accepted gain; after a watchdog trip, the initial gain K0",
            "watchdog_step": None if self.fell_back[b] < 0 else int(self.fell_back[b]),
            "watchdog_reason": None if self.fell_back[b] < 0 else
            f"|eta| exceeded {self.watchdog_factor:g} x |eta(0)| = {self.limit[b]:.3g}: learning stopped, "
            "the initial gain K0 applied from then on",
        }
        return out
