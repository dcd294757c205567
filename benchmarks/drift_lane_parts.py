"""Where the drift critic's tile step spends its time: µs per call (per tile of 64 lanes) and ns per seed-step of
each part of :func:`toolkit.critics.drift_lanes.step_lanes`, timed in a compiled loop on a tile loaded from the
state after ``--steps`` steps of ``episodic`` (the per-run driver, 64 seeds): ``T(K)`` (23), the window aged,
one sample added, policy evaluation (21) of the drift model (its 12-unknown system built and solved by the
pivoted elimination), the improvement (22)/(52) and the change detector. One thread; best of 5.

    python benchmarks/drift_lane_parts.py [--steps 3000] [--reps 3000]

A step runs ``T(K)`` twice, evaluation and improvement once per sweep (up to 2), the ageing once, the sums twice
(the drift estimator's and the fast one's).
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np
from numba import njit

from toolkit.critics import drift_estimator_lanes as de
from toolkit.critics import drift_lanes as dl
from toolkit.critics import registry
from toolkit.critics.lstdq_lanes import policy_map_lanes
from toolkit.engine import fused
from toolkit.engine.lanes import TILE
from toolkit.engine.noise import exploration_noise
from toolkit.model.scenarios import build_scenario
from toolkit.study.run import engine_inputs
from toolkit.truth.ground_truth import cached_ground_truth

J = dict(error_model="numpy")


@njit(**J)
def _policy(w, reps):
    for _ in range(reps):
        policy_map_lanes(w)


@njit(**J)
def _age(w, on, drift, reps):
    for _ in range(reps):
        de.age_lanes(w, on, 1.0, drift, 1.0)  # lambda = 1: the sums stay as they are


@njit(**J)
def _add(w, on, g, reps):
    for _ in range(reps):
        de.add_lanes(w.mom, w.cmom, w.gmom, on, w, g)


@njit(**J)
def _evaluate(w, theta0, P, delta, mu0, mu1, on, reps):
    for _ in range(reps):
        w.theta[:] = theta0
        de.evaluate_lanes(w.mom, w.cmom, w.gmom, w.theta, P, delta, mu0, mu1, on, w)


@njit(**J)
def _improve(w, tau, on, l, se, reps):
    for _ in range(reps):
        de.improve_at_lanes(3000, w.theta, tau, on, l, se, w)


@njit(**J)
def _detect(w, se, reps):
    for _ in range(reps):
        dl.detect_lanes(w, se)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--reps", type=int, default=3000)
    args = ap.parse_args()
    numba.set_num_threads(1)
    sc = build_scenario("episodic", steps=args.steps)
    truth = cached_ground_truth(sc.problem)
    inputs, (_, scoring) = engine_inputs(sc, truth)
    pb = sc.problem
    noise = exploration_noise(range(TILE), args.steps, pb.m, registry.spec("drift").default_noise)
    inputs = inputs._replace(x0=np.ascontiguousarray(np.broadcast_to(inputs.x0[0], (TILE, pb.n))))
    runner = registry.make("drift", sc, truth, TILE, {})
    fused.run_block(runner.state, runner.settings, inputs, fused.Block(noise, 1e100, 0),
                    fused.no_truth(pb.n, pb.l - pb.n, pb.m), scoring, fused.no_reference(pb.m, pb.l), fused.new_outputs(TILE))
    se = runner.settings
    w = dl.lanes_workspace(pb.l, pb.m)
    dl.load_lanes(runner.state, 0, TILE, w)
    on = np.ones(TILE, np.int64)
    w.learn[:] = 1
    w.hold[:] = pb.l
    p = w.thf.shape[0]
    P, delta = 2 * p, 1.0 - se.forgetting
    g = np.abs(np.random.default_rng(0).standard_normal(TILE))
    mu = np.full(TILE, 1e-6)
    policy_map_lanes(w)
    theta0 = w.theta.copy()
    parts = {
        "T(K) (23)": lambda r: _policy(w, r),
        "window aged (39)": lambda r: _age(w, on, se.drift, r),
        "one sample added": lambda r: _add(w, on, g, r),
        "evaluation (21), 2p unknowns": lambda r: _evaluate(w, theta0, P, delta, mu, mu, on, r),
        "improvement (22)/(52)": lambda r: _improve(w, delta, on, pb.l, se, r),
        "change detector": lambda r: _detect(w, se, r),
    }
    for name, fn in parts.items():
        fn(1)
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            fn(args.reps)
            best = min(best, (time.perf_counter() - t0) / args.reps)
        print(f"{name:32s} {best * 1e6:8.2f} µs per tile   {best * 1e9 / TILE:7.1f} ns per seed-step", flush=True)


if __name__ == "__main__":
    main()
