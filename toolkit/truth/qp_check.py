"""An independent check of Section III-A: the finite-horizon tracking problem solved directly as a QP (CasADi).

.. math::
    \\min_{f(0..N-1)} \\sum_{k=0}^{N-1} \\eta(k)^T \\bar S \\eta(k) + f(k)^T \\bar R f(k) + \\eta(N)^T P_N \\eta(N)
    \\quad \\text{s.t.} \\quad \\eta(k+1) = \\bar A(k) \\eta(k) + \\bar B(k) f(k),\\; \\eta(0) \\text{ given}

Its optimum equals the closed loop of the backward Riccati recursion (9) with the same terminal
weight: cost ``eta(0)' P(0) eta(0)``, the same trajectory and forces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.augmented import AugmentedProblem
from .riccati import RiccatiSolution

__all__ = ["LQTrajectory", "riccati_rollout", "solve_tracking_qp"]


@dataclass(frozen=True)
class LQTrajectory:
    """A finite-horizon solution of the LQ problem (48)-(49): states, inputs and cost.

    Attributes
    ----------
    eta : (N+1, l) ndarray
        The states ``eta(0..N)``.
    f : (N, m) ndarray
        The inputs ``f(0..N-1)``.
    cost : float
        ``sum eta'S eta + f'R f`` over the N steps plus the terminal term ``eta(N)' P(N) eta(N)``.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import LQTrajectory
    >>> LQTrajectory(eta=np.zeros((3, 2)), f=np.zeros((2, 1)), cost=0.0).eta.shape
    (3, 2)
    """

    eta: np.ndarray
    f: np.ndarray
    cost: float


def riccati_rollout(problem: AugmentedProblem, riccati: RiccatiSolution, eta0: np.ndarray) -> LQTrajectory:
    """The closed loop ``f = -K(k) eta`` of a Riccati solution, with its cost (terminal term ``P(N)``).

    Parameters
    ----------
    problem : AugmentedProblem
        The problem (48)-(49).
    riccati : RiccatiSolution
        The gains ``K`` and the terminal value ``P(N)``.
    eta0 : (l,) array_like
        The initial state.

    Returns
    -------
    LQTrajectory
        The closed-loop states, inputs and cost. For the backward recursion (9) the cost is
        ``eta0' P(0) eta0``.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import backward_riccati, build_scenario, riccati_rollout
    >>> problem = build_scenario("paper", steps=50).problem
    >>> riccati = backward_riccati(problem)
    >>> eta0 = np.array([0.4, 0.4])
    >>> bool(np.isclose(riccati_rollout(problem, riccati, eta0).cost, eta0 @ riccati.P[0] @ eta0))
    True
    """
    N, l = problem.steps, problem.l
    eta = np.empty((N + 1, l))
    f = np.empty((N, problem.m))
    eta[0] = eta0
    cost = 0.0
    for k in range(N):
        f[k] = -riccati.K[k] @ eta[k]
        cost += eta[k] @ problem.S @ eta[k] + f[k] @ problem.R @ f[k]
        eta[k + 1] = problem.A[k] @ eta[k] + problem.B[k] @ f[k]
    cost += eta[N] @ riccati.P[N] @ eta[N]
    return LQTrajectory(eta=eta, f=f, cost=float(cost))


def solve_tracking_qp(problem: AugmentedProblem, eta0: np.ndarray, P_terminal: np.ndarray,
                      solver: str = "ipopt", tol: float = 1e-12) -> LQTrajectory:
    """Solve the LQ problem (48)-(49) as one sparse QP with CasADi: the independent check of (9).

    Decision vector ``w = [eta(0..N), f(0..N-1)]``; the dynamics and ``eta(0)`` are equality
    constraints; the cost has the terminal term ``eta(N)' P_terminal eta(N)``.

    Parameters
    ----------
    problem : AugmentedProblem
        The problem (48)-(49).
    eta0 : (l,) array_like
        The initial state.
    P_terminal : (l, l) array_like
        The terminal weight.
    solver : str, optional
        ``"ipopt"`` (default), ``"osqp"`` or ``"qrqp"``.
    tol : float, optional
        The solver's tolerance (1e-12).

    Returns
    -------
    LQTrajectory
        The optimal states, inputs and cost.

    Examples
    --------
    The QP and the backward recursion (9) find the same optimum:

    >>> import numpy as np
    >>> from toolkit import backward_riccati, build_scenario, riccati_rollout, solve_tracking_qp
    >>> problem = build_scenario("paper", steps=20).problem
    >>> riccati = backward_riccati(problem)
    >>> eta0 = np.array([0.4, 0.4])
    >>> qp = solve_tracking_qp(problem, eta0, riccati.P[-1])
    >>> bool(np.isclose(qp.cost, riccati_rollout(problem, riccati, eta0).cost, rtol=1e-8))
    True
    """
    import casadi as ca  # lazy: CasADi (0.3 s to import) serves only this independent check

    N, l, m = problem.steps, problem.l, problem.m
    ne, nf = (N + 1) * l, N * m
    nw = ne + nf
    # Hessian of the cost 1/2 w' Hq w (block diagonal)
    rows, cols, vals = [], [], []

    def block(r0, c0, M):
        r, c = np.nonzero(M)
        rows.extend((r0 + r).tolist())
        cols.extend((c0 + c).tolist())
        vals.extend(M[r, c].tolist())

    for k in range(N):
        block(k * l, k * l, 2 * problem.S)
        block(ne + k * m, ne + k * m, 2 * problem.R)
    block(N * l, N * l, 2 * np.asarray(P_terminal))
    Hq = ca.DM.triplet(rows, cols, ca.DM(vals), nw, nw)
    # constraints: eta(0) = eta0; eta(k+1) - A eta(k) - B f(k) = 0
    rows, cols, vals = [], [], []
    block(0, 0, np.eye(l))
    for k in range(N):
        r0 = (k + 1) * l
        block(r0, (k + 1) * l, np.eye(l))
        block(r0, k * l, -problem.A[k])
        block(r0, ne + k * m, -problem.B[k])
    Aq = ca.DM.triplet(rows, cols, ca.DM(vals), ne, nw)
    b = np.zeros(ne)
    b[:l] = eta0
    if solver == "ipopt":
        w = ca.SX.sym("w", nw)
        nlp = {"x": w, "f": 0.5 * ca.dot(w, ca.mtimes(Hq, w)), "g": ca.mtimes(Aq, w)}
        opts = {"ipopt.tol": tol, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.hessian_constant": "yes", "ipopt.jac_c_constant": "yes"}
        sol = ca.nlpsol("lq", "ipopt", nlp, opts)(lbg=b, ubg=b)
    else:
        opts = {"print_time": False}
        if solver == "osqp":
            opts["osqp"] = {"eps_abs": tol, "eps_rel": tol, "polish": True, "verbose": False, "max_iter": 200000}
        qp = ca.conic("lq", solver, {"h": Hq.sparsity(), "a": Aq.sparsity()}, opts)
        sol = qp(h=Hq, a=Aq, lba=b, uba=b, g=ca.DM.zeros(nw))
    x = np.asarray(sol["x"]).ravel()
    eta = x[:ne].reshape(N + 1, l)
    f = x[ne:].reshape(N, m)
    cost = float(np.einsum("ki,ij,kj->", eta[:N], problem.S, eta[:N]) + np.einsum("ki,ij,kj->", f, problem.R, f)
                 + eta[N] @ P_terminal @ eta[N])
    return LQTrajectory(eta=eta, f=f, cost=cost)
