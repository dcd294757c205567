"""Compile ahead: every compiled driver of the package's methods, in parallel across cores, once.

Numba compiles a driver the first time it runs for a method and caches it next to the sources; a later
process loads it from the cache in about a second. :func:`precompile` runs, for each method, the two
calls that compile all it needs (the loop :func:`toolkit.engine.fused.run_range`, which the ensemble, with its
scoring and ``lqr`` reference, and the traced path share; a method with lanes, its tile loop
:func:`toolkit.engine.soa.run_tiles` too),
on a short scenario, the methods split across ``workers`` processes (a compile is single-threaded, so
two workers halve the wait on two cores). Beside them, when every method is compiled, two short jobs compile
what no driver holds and a run would otherwise compile alone, in the middle of it (:data:`EXTRA_JOBS`: the
Panda's inner loop, the time-varying loop's certificate). ``occ compile``, ``occ reproduce`` and the test
suite's warm-up call it.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from .. import shutdown
from ..critics import registry
from ..engine.protocol import _KERNELS
from ..errors import InputError
from ..model.scenarios import build_scenario
from ..truth.ground_truth import cached_ground_truth
from . import certify
from .run import run

__all__ = ["WARM_STEPS", "ROBOT_KERNELS", "CERTIFICATE_KERNELS", "EXTRA_JOBS", "Compiled", "precompile", "warm_method",
           "warm_robot_kernels", "warm_certificate_kernels"]

WARM_STEPS = 40
"""Steps of the short run that compiles a method's drivers (any length compiles the same code)."""


@dataclass(frozen=True)
class Compiled:
    """One method made ready: ``wall_s`` the seconds it took (a compile: tens of seconds; a load from
    the cache: about one)."""

    method: str
    wall_s: float


def warm_method(name: str, per_step: bool = True, lanes: bool = True) -> Compiled:
    """Compile (or load from the cache) the drivers ``name`` runs: the ensemble and the traced path on a
    :data:`WARM_STEPS`-step ``paper`` scenario and the episodic profile's re-triggered reference (one
    compiled variant of the loop serves them all, and a method with lanes runs its tile loop in the ensemble,
    unless ``lanes`` is False: the ensemble in the per-run loop); with ``per_step``, the per-step entry a
    Python loop calls (the robot's: :func:`toolkit.engine.protocol.observe`) on one transition."""
    start = time.perf_counter()
    seeds = _lanes_batch(name) if lanes else 0
    for scenario in ("paper", "episodic"):
        sc = build_scenario(scenario, steps=WARM_STEPS)
        run(sc, name, seeds=(0,), traces=False, lanes=lanes)
        if seeds > 1:  # a small ensemble runs in the per-run loop: the tile loop wants its min_batch seeds
            run(sc, name, seeds=range(seeds), traces=False)
        run(sc, name, seeds=(0,), traces=True)
    if per_step:
        method = registry.make(name, sc, cached_ground_truth(sc.problem), 1, {})
        l, m = sc.problem.l, sc.problem.m
        eta = np.full((1, l), 0.4)
        method.observe(0, eta, np.zeros((1, m)), np.zeros(1), 0.99 * eta, True)
    return Compiled(name, time.perf_counter() - start)


def _lanes_batch(name: str) -> int:
    """The fewest seeds of an ensemble of ``name`` on the warm-up's scenarios (l = 2, m = 1) its tile loop runs
    for (``LaneKernel.min_batch``; 0: no tile loop)."""
    for kernel in _KERNELS.values():
        if kernel.name == name and kernel.soa is not None:
            return kernel.soa.min_batch(2, 1)
    return 0


ROBOT_KERNELS = "robot kernels"
"""The job (and the progress line's name) that compiles the Panda's inner-loop kernels
(:func:`toolkit.robot.panda.warm_kernels`)."""
CERTIFICATE_KERNELS = "certificate kernels"
"""The job that compiles the kernels of the time-varying loop's certificate (:mod:`toolkit.study.certify`:
the Lyapunov and transition-growth kernels of :mod:`toolkit.truth`), which ``occ reproduce`` computes for every
row of its report."""


def warm_robot_kernels() -> Compiled:
    """Compile (or load from the cache) the arm's own kernels, which no method's driver holds."""
    start = time.perf_counter()
    from ..robot.panda import warm_kernels  # deferred: Pinocchio is imported by the robot's modules only

    warm_kernels()
    return Compiled(ROBOT_KERNELS, time.perf_counter() - start)


def warm_certificate_kernels() -> Compiled:
    """Compile (or load) the certificate's kernels: the certificate of a short ``lqr`` run on each scenario."""
    start = time.perf_counter()
    for scenario in ("paper", "episodic"):
        sc = build_scenario(scenario, steps=WARM_STEPS)
        certify.trace_certificates(run(sc, registry.OPTIMUM, seeds=(0,), noise=0.0), sc.problem)
    return Compiled(CERTIFICATE_KERNELS, time.perf_counter() - start)


EXTRA_JOBS = {ROBOT_KERNELS: warm_robot_kernels, CERTIFICATE_KERNELS: warm_certificate_kernels}
"""The jobs beside the methods' drivers: what ``occ reproduce`` and the suite would otherwise compile in the
middle of a run, one process alone."""


def _warm(job: tuple) -> Compiled:
    return EXTRA_JOBS[job[0]]() if job[0] in EXTRA_JOBS else warm_method(*job)


def precompile(methods=None, workers: int = 2, stream=None, per_step=None, lanes: bool = True,
               extras: bool | None = None) -> list[Compiled]:
    """Compile the drivers of ``methods`` (default: every registered method), ``workers`` processes at
    once, printing one line per method as it is ready on ``stream`` (default stderr; ``False``: silent).

    Parameters
    ----------
    methods : iterable of str, optional
        Method names of :mod:`toolkit.critics.registry` (aliases allowed); default all.
    workers : int
        Processes compiling at once (1: in this process).
    stream : file, None or False
        Where the progress lines go (None: stderr; False: nowhere).
    per_step : iterable of str, optional
        The methods whose per-step entry (the robot loop's) is compiled too (default: all of ``methods``;
        ``occ reproduce`` runs the arm with the recommended critic only).
    lanes : bool, optional
        Compile the tile loops (:func:`toolkit.engine.soa.run_tiles`) of the methods that have one (True).
        False for a caller that runs its few ensembles in the per-run loop (``run(..., lanes=False)``): the
        same numbers, and a tile loop's cold compile (about a minute) is more than its small ensembles
        would save (``occ reproduce``: 5 seeds). A tile loop not compiled ahead compiles on first use.
    extras : bool, optional
        Compile the Panda's inner-loop kernels and the certificate's too, two more jobs
        (:data:`EXTRA_JOBS`; default: when ``methods`` is not given, so ``occ compile`` and ``occ reproduce``,
        which runs the Panda in the loop and certifies every row, have them ready instead of compiling them
        in the middle of a run).

    Returns
    -------
    list of Compiled
        One per method (and one per extra job), in the order they became ready.

    Examples
    --------
    >>> from toolkit.study.precompile import precompile
    >>> [c.method for c in precompile(["lqr"], workers=1, stream=False)]
    ['lqr']

    Raises
    ------
    InputError
        An unknown method name, or ``workers`` below 1.
    """
    names = list(dict.fromkeys(registry.resolve(m) for m in (methods or registry.names())))
    stepping = set(names) if per_step is None else {registry.resolve(m) for m in per_step}
    two_loops = {name for name in names if lanes and _lanes_batch(name) > 0}
    # the methods whose tile loop is warmed first: they compile two loops (the tiles' and the traced one), the longest
    # jobs, so that the last job to start is a short one (`occ compile --workers 2`, every method: 183 s instead
    # of 230 s at 0726f09 with the paper critic called)
    jobs = sorted(((name, name in stepping, lanes) for name in names), key=lambda job: job[0] not in two_loops)
    with_extras = methods is None if extras is None else bool(extras)
    if with_extras:
        jobs += [(name,) for name in EXTRA_JOBS]  # short jobs (6-12 s each, cold, in the pool): last
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: expected an integer >= 1, got {workers!r}")
    out = sys.stderr if stream is None else stream
    start = time.perf_counter()
    done: list[Compiled] = []

    def report(item: Compiled) -> None:
        done.append(item)
        if out is not False:
            print(f"compile: {item.method} ready in {item.wall_s:.1f} s ({len(done)}/{len(jobs)}, "
                  f"{time.perf_counter() - start:.1f} s elapsed)", file=out, flush=True)

    if out is not False:
        what = ", ".join(names) + (", the Panda's inner loop and the certificate" if with_extras else "")
        print(f"compile: the drivers of {what} ({min(workers, len(jobs))} at once; once per "
              "installation, cached after)", file=out, flush=True)
    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            report(_warm(job))
        return done
    # A pool whose exit terminates its workers: an interrupt (Ctrl-C, SIGTERM of occ reproduce) ends the
    # compiles at once instead of waiting minutes for them; a worker also ends if this process is killed.
    with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs)), initializer=shutdown.worker_start,
                                                   initargs=(os.getpid(),)) as pool:
        for item in pool.imap_unordered(_warm, jobs):
            report(item)
    return done
