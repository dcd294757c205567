"""The certificate of a gain schedule on a known environment: is the time-varying loop stable, not
only each frozen step?

Under (50), ``f = -K1(k) x - K2(k) p + e``, the environment (1) becomes

.. math::

    x(k+1) = A_{cl}(k) x(k) - B_e(k) K_2(k) p(k) + B_e(k) e(k), \\qquad A_{cl}(k) = A_e(k) - B_e(k) K_1(k)

and the reference (46) ``p(k+1) = U p(k)`` does not depend on x: the augmented loop (48) is block
triangular, ``[[A_cl, -Be K2], [0, U]]``. When U is stable or marginally stable (``rho(U) <= 1``, p
bounded; ``episodic`` re-triggers p), ``-Be K2 p`` is a bounded input and x is bounded for every
bounded input exactly when ``A_cl(k)`` is uniformly exponentially stable (a finite run's K2 is bounded):
K2 sets where x goes, K1 whether it gets there. So the certificate is of ``A_cl(k)``; K2 enters only
through ``rho(U)``, reported beside it.

It combines the window growth of the transition matrix (:mod:`toolkit.truth.transition`, exact), the
time-varying Lyapunov certificate (:mod:`toolkit.truth.lyapunov`, a proof with a stated constant and
rate), Desoer's slow-variation condition (:mod:`toolkit.truth.slow_variation`: when the frozen check of
:mod:`toolkit.truth.stability` suffices), the frozen count itself and, for a periodic schedule, the
monodromy matrix. The certificate uses the true environment: it verifies a schedule, it does not run
on the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import _real_array, check_finite
from .lyapunov import LyapunovCertificate, lyapunov_certificate
from .slow_variation import SlowVariation, slow_variation
from .transition import (Monodromy, TransitionGrowth, check_schedule, closed_loop_schedule, monodromy, spectral_radii,
                         transition_growth)

__all__ = ["Certificate", "certify_schedule", "certify_gains"]


@dataclass(frozen=True)
class Certificate:
    """The certificate of one closed-loop schedule.

    ``certified``: the time-varying Lyapunov certificate (:mod:`toolkit.truth.lyapunov`) proves
    ``|Phi(k, j)| <= constant rate^(k-j)`` for every pair of the run with ``rate < 1``: every window of
    its length (``lyapunov.window``, at most the window ``lyapunov.max_window``) contracts by a bound
    computed from ``P(k)`` alone. The exact window contraction (``transition.contracts``, from the
    products of the closed-loop matrices, with its own bound ``transition_constant``,
    ``transition_rate``) is the check it is compared with: the proof bounds every window, so
    ``certified`` implies ``transition.contracts``; ``agrees``: the two verdicts are the same (for
    n = 1 the Lyapunov bound is exact, so they differ only by rounding). ``frozen_unstable_steps`` and
    ``frozen_max_radius``: the frozen-time check of the same schedule, under its own name;
    ``reference_radius``: ``rho(U)`` (the reference is a bounded input when at most 1), None when not given.

    Attributes
    ----------
    steps, n : int
        The schedule's length N and the dimension of its state.
    transition : TransitionGrowth
        The exact window growth of the transition matrices ``Phi(k, j)``.
    lyapunov : LyapunovCertificate
        The time-varying Lyapunov certificate.
    slow : SlowVariation
        The slow-variation check of the schedule.
    frozen_unstable_steps : int
        The frozen-time check of the same schedule, under its own name: steps whose frozen closed
        loop has a spectral radius of at least 1.
    frozen_first_unstable_step : int or None
        The first of them.
    frozen_max_radius : float
        The largest frozen spectral radius.
    reference_radius : float or None, optional
        ``rho(U)`` (the reference is a bounded input when at most 1), None when not given.
    monodromy : Monodromy or None, optional
        The monodromy of the first period, when a period was given.

    Examples
    --------
    >>> from toolkit import build_scenario, certify_gains, ground_truth
    >>> scenario = build_scenario("paper", steps=50)
    >>> certificate = certify_gains(scenario.env.Ae, scenario.env.Be, ground_truth(scenario.problem).K_opt,
    ...                             scenario.ref.U)
    >>> certificate.certified, certificate.agrees, certificate.frozen_unstable_steps
    (True, True, 0)
    """

    steps: int
    n: int
    transition: TransitionGrowth
    lyapunov: LyapunovCertificate
    slow: SlowVariation
    frozen_unstable_steps: int
    frozen_first_unstable_step: int | None
    frozen_max_radius: float
    reference_radius: float | None = None
    monodromy: Monodromy | None = None

    @property
    def certified(self) -> bool:
        return self.lyapunov.certified

    @property
    def constant(self) -> float:
        return self.lyapunov.constant

    @property
    def rate(self) -> float:
        return self.lyapunov.rate

    @property
    def agrees(self) -> bool:
        return self.lyapunov.certified == self.transition.contracts

    @property
    def reference_bounded(self) -> bool | None:
        return None if self.reference_radius is None else bool(self.reference_radius <= 1.0 + 1e-12)

    def as_dict(self) -> dict:
        """The certificate as the ``certificate`` key of ``summary.json`` (plain numbers; inf as is)."""
        t, ly, sv = self.transition, self.lyapunov, self.slow
        out = {
            "certified": self.certified,
            "constant": self.constant,
            "rate": self.rate,
            "worst_window": {"start": t.worst_start, "length": t.window, "contraction": t.contraction},
            "max_window": t.max_window,
            "decay_steps": ly.decay_steps,
            "lyapunov_window": {"start": ly.worst_start, "length": ly.window, "contraction": ly.contraction},
            "uniform_constant": ly.uniform_constant, "uniform_rate": ly.uniform_rate,
            "c1": ly.c1, "c2": ly.c2, "c2_step": ly.worst_step, "overflow_step": ly.overflow_step,
            "transition_contracts": t.contracts,
            "transition_constant": t.constant,
            "transition_rate": t.rate,
            "peak_growth": t.peak,
            "peak_length": t.peak_length,
            "run_growth_log": t.final_growth,
            "agrees": self.agrees,
            "slow_variation": {"holds": sv.holds, "delta": sv.delta, "variation": sv.variation},
            "frozen_unstable_steps": self.frozen_unstable_steps,
            "frozen_first_unstable_step": self.frozen_first_unstable_step,
            "frozen_max_spectral_radius": self.frozen_max_radius,
            "reference_spectral_radius": self.reference_radius,
            "reference_bounded": self.reference_bounded,
        }
        if self.monodromy is not None:
            m = self.monodromy
            out["monodromy"] = {"period": m.period, "spectral_radius": m.spectral_radius, "rate": m.rate,
                                "stable": m.stable, "periodic": m.periodic}
        return out

    def summary_line(self) -> str:
        ly, t = self.lyapunov, self.transition
        verdict = "certified" if self.certified else "NOT certified"
        exact = (f"every {t.window}-step window contracts, |Phi| <= {t.contraction:.4g} (from step {t.worst_start}), "
                 f"|Phi(k, j)| <= {t.constant:.4g} * {t.rate:.6g}^(k-j)") if t.contracts else \
            f"no window up to {t.max_window} steps contracts (|Phi| = {t.contraction:.4g} from step {t.worst_start})"
        return (f"{verdict}: |Phi(k, j)| <= {ly.constant:.4g} * {ly.rate:.6g}^(k-j) (Lyapunov, every {ly.window}-step "
                f"window's bound <= {ly.contraction:.4g} from step {ly.worst_start}, window {ly.max_window}; "
                f"c1 = {ly.c1:.4g}, c2 = {ly.c2:.4g}); exact: {exact}; "
                f"peak |Phi| over windows up to {t.peak_length} steps {t.peak:.4g}; slow variation "
                f"{'holds' if self.slow.holds else 'does not hold'} (delta = {self.slow.delta:.3g}); frozen check: "
                f"{self.frozen_unstable_steps} unstable steps, max radius {self.frozen_max_radius:.4g}")


def certify_schedule(A, *, max_window: int | None = None, q: float = 1.0, period: int | None = None,
                     reference_radius: float | None = None) -> Certificate:
    """The :class:`Certificate` of a closed-loop schedule ``A`` (N, n, n)."""
    A = check_schedule(A, "A_cl")
    rho = np.empty(A.shape[0])
    spectral_radii(A, rho)  # the frozen check
    unstable = np.flatnonzero(rho >= 1.0)
    return Certificate(
        steps=A.shape[0], n=A.shape[1],
        transition=transition_growth(A, max_window=max_window),
        lyapunov=lyapunov_certificate(A, q=q, max_window=max_window),
        slow=slow_variation(A, radius=rho),
        frozen_unstable_steps=int(unstable.size),
        frozen_first_unstable_step=int(unstable[0]) if unstable.size else None,
        frozen_max_radius=float(rho.max()),
        reference_radius=reference_radius,
        monodromy=None if period is None else monodromy(A, period))


def certify_gains(Ae, Be, K, U=None, *, max_window: int | None = None, q: float = 1.0,
                  period: int | None = None) -> Certificate:
    """The certificate of the gains ``K`` on the environment ``Ae``, ``Be``.

    The closed loop of (1) under ``f = -K1 x`` (the part of the gains (50) that acts on x) is
    certified as a time-varying system; ``K2 p`` enters as a bounded input when ``rho(U) <= 1``.

    Parameters
    ----------
    Ae : (N, n, n) array_like
        The environment's state matrices (1).
    Be : (N, n, m) array_like
        The environment's input matrices (1).
    K : (N, m, n) or (N, m, n + r) array_like
        The gains: K1 alone, or ``[K1 K2]`` of (50), as the critics apply them.
    U : (r, r) array_like, optional
        The reference generator (46), for ``reference_radius``.
    max_window : int, optional
        The longest window of the certificate (default: the largest power of two at most N/2).
    q : float, optional
        The Lyapunov weight ``Q = q I`` (1).
    period : int, optional
        The period of a periodic schedule, for its monodromy.

    Returns
    -------
    Certificate
        The Lyapunov certificate, the exact window growth and the frozen-time check.

    Raises
    ------
    InputError
        If ``K`` or ``U`` has the wrong shape or ``K`` is not finite.

    References
    ----------
    The impedance law (50) of the paper on the environment (1), with the reference generator (46).

    Examples
    --------
    >>> from toolkit import build_scenario, certify_gains, ground_truth
    >>> scenario = build_scenario("paper", steps=50)
    >>> K = ground_truth(scenario.problem).K_opt
    >>> certificate = certify_gains(scenario.env.Ae, scenario.env.Be, K, scenario.ref.U)
    >>> certificate.certified, certificate.reference_radius, certificate.reference_bounded
    (True, 0.99, True)
    """
    Ae = np.asarray(Ae, dtype=float) if isinstance(Ae, np.ndarray) else Ae
    K = _real_array("K", K, "an array of shape (N, m, n) or (N, m, n + r)")
    n = np.shape(Ae)[-1] if np.ndim(Ae) == 3 else None
    if K.ndim != 3 or n is None or K.shape[2] < n:
        raise InputError(f"K: expected shape (N, m, n) or (N, m, n + r) with n = {n} (the environment's), "
                         f"got {K.shape}")
    check_finite("K", K)
    A = closed_loop_schedule(Ae, Be, K[:, :, :n])
    radius = None
    if U is not None:
        U = np.atleast_2d(np.asarray(U, dtype=float))
        if U.shape != (K.shape[2] - n,) * 2 and K.shape[2] > n:
            raise InputError(f"U: expected shape {(K.shape[2] - n,) * 2} (K2 has {K.shape[2] - n} columns), got {U.shape}")
        radius = float(np.max(np.abs(np.linalg.eigvals(U))))
    return certify_schedule(A, max_window=max_window, q=q, period=period, reference_radius=radius)
