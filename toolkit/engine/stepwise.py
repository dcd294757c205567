"""The per-step driver of Algorithm 2, keeping the trace: the loop that joins a plant (the environment (1),
or the robot in the loop), the reference (46) and a method, for a batch of runs.

A compiled method on the environment (1) runs the ensemble's compiled loop
(:func:`toolkit.engine.fused.run_range`) with trace arrays; any other pair runs :func:`run_plant`, the same
steps from Python around the plant's :meth:`~toolkit.engine.plant.Plant.step`, calling the method's one
compiled step (:func:`toolkit.engine.protocol.observe`) where it has one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DivergenceError, InputError
from ..model.augmented import AugmentedProblem, augment
from ..model.environment import Environment
from ..model.reference import Reference
from ..progress import Progress
from .fused import contiguous, Block, LoopInputs, TraceArrays, new_outputs, no_reference, no_scoring, no_truth, run_for
from .loop import command_batch, utility_batch
from .plant import IdealPlant, Plant
from .noise import NoiseStream
from .protocol import is_registered

__all__ = ["Trace", "simulate", "run_plant", "simulate_chunks"]


@dataclass(frozen=True)
class Trace:
    """What a batch of B runs did over N steps.

    ``x`` (N, B, n) and ``f`` (N, B, m) the position and force at step k, ``K`` (N, B, m, l) the gain
    applied at step k (``f = -K eta + e``, (50)), ``e`` (N, B, m) the exploration noise (43), and the
    reference ``p`` (N, q), ``xd`` (N, n) shared by the batch. ``e`` is the noise applied: the drawn
    noise times the method's exploration factor where it has one.
    """

    x: np.ndarray
    p: np.ndarray
    xd: np.ndarray
    f: np.ndarray
    K: np.ndarray
    e: np.ndarray
    x_last: np.ndarray | None = None
    p_last: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return self.x.shape[0]


def simulate(problem: AugmentedProblem, env: Environment, ref: Reference, method, x0: np.ndarray,
             noise: np.ndarray, divergence_bound: float = 1e100, progress: Progress | None = None,
             start: int = 0, p_start: np.ndarray | None = None) -> Trace:
    """Run ``method`` (a :class:`toolkit.critics.base.Method`) on the environment for ``noise.shape[0]``
    steps, for a batch of ``noise.shape[1]`` runs (``noise``: the exploration (43), (N, B, m)).

    Each step k: the method's gain ``K(k)``; the impedance law (50)/(52) ``f = -K eta + e``; the
    environment (1); the utility (51) ``g = eta' S eta + f' R f``; the method observes the
    transition (the critic learns only from ``eta``, ``f``, ``g`` and ``eta(k+1)``). A method with an
    exploration schedule (:meth:`toolkit.critics.base.Method.exploration_scale`) multiplies ``e`` by its
    factor; the trace's ``e`` is then the noise applied.

    Raises
    ------
    DivergenceError
        Where the state becomes non-finite or exceeds ``divergence_bound`` (checked every 256 steps,
        reported at the first offending step).
    """
    N, B, m = noise.shape
    n = env.n
    p, valid = ref.states(N, start=start, p_start=p_start)
    if is_registered(getattr(method, "state", None)):
        return _simulate_compiled(problem, env, ref, method, x0, noise, divergence_bound, progress, start, p, valid)
    x0 = np.asarray(x0, dtype=float)
    x = np.ascontiguousarray(x0 if x0.ndim == 2 else np.broadcast_to(x0.reshape(n), (B, n)))  # (B, n) continues a run
    return run_plant(IdealPlant(env), method, problem.S, problem.R, ref, p, valid, x, noise, start=start,
                     bound=divergence_bound, progress=progress)


def run_plant(plant: Plant, method, S: np.ndarray, R: np.ndarray, ref: Reference, p: np.ndarray,
              valid: np.ndarray, x0: np.ndarray, noise: np.ndarray, *, start: int = 0, bound: float = 1e100,
              progress: Progress | None = None, check_every: int = 256) -> Trace:
    """Algorithm 2 on any plant (:mod:`toolkit.engine.plant`), stepped from Python: the one loop of the
    ideal environment's per-step path (for a method that is not compiled) and of the robot in the loop.

    Each step k: the method's gain ``K(k)`` and exploration factor; the command (50)/(43)
    ``f* = -K eta + e`` with ``eta = [x; p]`` (45); the plant's step, which returns the force ``f(k)``
    the learner measures and the position ``x(k+1)``; the utility (51) ``g = eta' S eta + f' R f`` of
    the measured transition; the method observes it where ``valid[k]`` (not across a re-trigger of
    the reference). ``p`` (N+1, q) the reference's states from step ``start``, ``x0`` (B, n).

    Raises
    ------
    DivergenceError
        Where the position becomes non-finite or exceeds ``bound`` (checked every ``check_every``
        steps, reported at the first offending step), or a measurement is not finite.
    """
    N, B, m = noise.shape
    n = plant.n
    l = S.shape[0]
    Up = p[:N] @ ref.U.T  # the successor U p(k) of (46), also across a re-trigger
    X, F, Ks = np.empty((N, B, n)), np.empty((N, B, m)), np.empty((N, B, m, l))
    eta, eta_next = np.empty((B, l)), np.empty((B, l))
    f_star, g = np.empty((B, m)), np.empty(B)
    applied = noise if method.exploration_scale() is None else np.empty_like(noise)
    P = np.ascontiguousarray(p, dtype=float)
    x = np.ascontiguousarray(plant.start(x0), dtype=float)
    for k in range(N):
        K = np.ascontiguousarray(method.gain(k), dtype=float)
        scale = method.exploration_scale()
        if scale is not None:  # the method decides its excitation: (43) times its factor
            applied[k] = scale[:, None] * noise[k]
        command_batch(x, P, k, K, applied[k], eta, f_star)  # (45), (43), (50): the compiled loop's own
        X[k] = x
        Ks[k] = K if K.shape[0] == B else np.broadcast_to(K, (B, *K.shape[1:]))
        f, x = plant.step(k, f_star)
        f, x = np.ascontiguousarray(f, dtype=float), np.ascontiguousarray(x, dtype=float)
        F[k] = f
        eta_next[:, :n] = x
        eta_next[:, n:] = Up[k]  # (46) p(k+1) = U p(k)
        utility_batch(eta, f, S, R, g)  # (51), from the measurements
        observe(method, start + k, eta, f, g, eta_next, bool(valid[k]))  # a non-finite measurement: diverged
        if (k + 1) % check_every == 0 or k == N - 1:
            _check_divergence(X, k, check_every, bound, start)
            if progress is not None:
                progress.advance(min(check_every, (k % check_every) + 1))
    xd = p[:N] @ ref.G.T
    return Trace(x=X, p=p[:N], xd=xd, f=F, K=Ks, e=applied, x_last=np.array(x), p_last=p[N])


def _simulate_compiled(problem, env, ref, method, x0, noise, bound, progress, start, p, valid) -> Trace:
    """:func:`simulate` for a compiled method: the loop of the fused ensemble,
    :func:`toolkit.engine.fused.run_range`, once per run, keeping the trace."""
    N, B, m = noise.shape
    n, l = env.n, problem.l
    c = contiguous  # writable too: a read-only array (the environment's) would be another compiled variant
    x0 = np.asarray(x0, dtype=float)
    x = c(x0 if x0.ndim == 2 else np.broadcast_to(x0.reshape(n), (B, n)), dtype=float)  # (B, n) continues a run
    inputs = LoopInputs(x0=x, P=c(p[:N]), UP=c(p[:N] @ ref.U.T), valid=c(valid), Ae=c(env.Ae, dtype=float),
                        Be=c(env.Be, dtype=float), S=c(problem.S), R=c(problem.R), xd=c(p[:N] @ ref.G.T),
                        S1=np.zeros((n, n)), R1=np.zeros((m, m)))  # (44) is not kept: zero weights
    block = Block(noise=c(np.asarray(noise, dtype=float).transpose(1, 0, 2)), bound=float(bound), start=int(start))
    trace = TraceArrays(X=np.empty((N, B, n)), F=np.empty((N, B, m)), Ks=np.empty((N, B, m, l)),
                        E=np.empty((N, B, m)), x_last=np.empty((B, n)))
    outputs = new_outputs(B)
    one = run_for(method.state)
    q = p.shape[1]
    none, scoring, reference = no_truth(n, q, m), no_scoring(), no_reference(m, l)  # scored after, from the trace
    for b in range(B):
        one((b, b + 1), method.state, method.settings, inputs, block, none, scoring, reference, outputs, trace)
        if progress is not None:
            progress.advance(N * (b + 1) // B - N * b // B)
    stopped = outputs.diverged
    if np.any(stopped >= 0):
        b = int(np.argmin(np.where(stopped >= 0, stopped, N + 1)))
        value = trace.x_last[b]
        with np.errstate(over="ignore", invalid="ignore"):
            size = float(np.max(np.abs(value)))
        raise DivergenceError(start + int(stopped[b]), f"the position x = {value.tolist()} is non-finite or beyond "
                                                       f"{bound:g}; the applied gains destabilise the environment", size)
    return Trace(x=trace.X, p=p[:N], xd=inputs.xd, f=trace.F, K=trace.Ks, e=trace.E, x_last=trace.x_last, p_last=p[N])


def simulate_chunks(make_env, ref: Reference, weights, method, x0: np.ndarray, steps: int, seeds,
                    sigma: float, chunk: int = 10000):
    """Yield ``(start, env_chunk, problem_chunk, trace_chunk)`` of one long run, ``chunk`` steps at a time.

    ``make_env(start, n)`` returns the environment of steps ``start .. start+n-1``. Memory stays
    that of one chunk whatever ``steps`` is; the noise streams from one generator per seed.
    """
    noise = NoiseStream(seeds, sigma)
    x, p_start = np.asarray(x0, dtype=float), None
    for start in range(0, steps, chunk):
        n = min(chunk, steps - start)
        env = make_env(start, n)
        problem = augment(env, ref, weights)
        e = noise.next(n, env.m)
        tr = simulate(problem, env, ref, method, x, e, start=start, p_start=p_start)
        x, p_start = tr.x_last, tr.p_last
        yield start, env, problem, tr


def observe(method, k: int, eta, f, g, eta_next, valid: bool) -> None:
    """``method.observe`` for a transition of the closed loop. A learning method refuses a non-finite
    measurement with an :class:`InputError`; here the measurements come from the loop itself, so a
    non-finite one means the run diverged: a :class:`DivergenceError` naming the step and the size of
    the state (exit 3), not bad input. (Checked only when the method refuses: no cost per step.)"""
    try:
        method.observe(k, eta, f, g, eta_next, valid)
    except InputError as exc:
        named = (("eta(k) = [x; p]", eta), ("f(k)", f), ("g(k)", g), ("eta(k+1)", eta_next))
        bad = [(name, v) for name, v in named if not np.all(np.isfinite(v))]
        if not bad:
            raise
        name, value = bad[0]
        raise DivergenceError(k, f"the measurement {name} = {np.asarray(value).ravel()[:4].tolist()} is not finite: "
                                 "the state grew beyond floating point; the closed loop is unstable",
                              float(np.max(np.abs(eta)))) from exc


def _check_divergence(X: np.ndarray, k: int, window: int, bound: float, offset: int = 0) -> None:
    first = max(0, k + 1 - window)
    chunk = np.abs(X[first:k + 1])
    bad = ~np.isfinite(chunk) | (chunk > bound)
    if np.any(bad):
        step = first + int(np.argwhere(bad)[0][0])
        value = X[step].ravel()
        with np.errstate(over="ignore", invalid="ignore"):
            size = float(np.max(np.abs(value)))
        raise DivergenceError(offset + step, f"the position x = {value.tolist()} is non-finite or beyond {bound:g}; "
                                             "the applied gains destabilise the environment", size)
