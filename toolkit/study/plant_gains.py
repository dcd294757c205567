"""The robot run's learned gains against the two optima it can be held to: the LQR of the ideal loop
``(Ae, Be)`` of the paper, and the LQR of the plant the critic really sees through the admittance and
the inner loop (:mod:`toolkit.robot.plant`). ``run`` adds these to the robot's trace (``plant_report``)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model.augmented import augment
from ..robot.contact import spring_damper
from ..robot.plant import loop_lqr, outer_plant_profile, seen_environment
from ..truth.ground_truth import cached_ground_truth, ground_truth
from .metrics import gain_metrics

__all__ = ["LoopGains", "loop_gains", "plant_report"]


class LoopGains(NamedTuple):
    """A run's learned gains against the two optima, per the metric of :func:`toolkit.study.metrics.gain_metrics` (median
    over the scored steps of ``|K1 - K1*| / |K1*|``):

    * ``K1_relerr_median_ideal``: against the LQR of ``(Ae, Be)`` (the paper's ideal inner loop);
    * ``K1_relerr_median_loop``: against the LQR of the plant in the loop on the critic's coordinates,
      ``(a_seen, b_seen)`` (backward Riccati (9) on it, as for ``(Ae, Be)``);
    * ``lqr_apart_median``: how far apart the two optima are, ``|K1_loop - K1_ideal| / |K1_ideal|``;
    * ``memory_rel_median``: ``|memory| / |Be|``, what the critic's first-order model cannot hold;
    * ``full_Ks_apart_median``, ``full_Kf_median``: the full-state LQR of
      :func:`toolkit.robot.plant.loop_lqr` (it also feeds back ``f*(k-1)``): its ``K_s`` against ``K1_ideal``, and its gain on ``f*(k-1)``.
    """

    K1_relerr_median_ideal: float
    K1_relerr_median_loop: float
    lqr_apart_median: float
    memory_rel_median: float
    full_Ks_apart_median: float
    full_Kf_median: float


def loop_gains(scenario, contact, admittance_mass: float, kp: float, kd: float, dt: float, n_inner: int,
               ramp_s: float, K: np.ndarray, every: int = 0) -> LoopGains:
    """:class:`LoopGains` of the gains ``K`` (N, 1, l) a run applied; the full-state LQR (SciPy, one DARE
    per step) at every ``every``-th scored step (0: about 50 of them), all steps for the rest."""
    spec, env, ref = scenario.spec, scenario.env, scenario.ref
    N = env.steps
    plants = outer_plant_profile(contact, admittance_mass, kp, kd, dt, n_inner, ramp_s)
    seen = seen_environment(plants)
    pb = augment(seen, ref, scenario.weights)
    truth = ground_truth(pb)
    p, _ = ref.states(N)
    ideal = gain_metrics(scenario.problem, _truth(scenario), K, p[:N], ref.p0, spec.warmup)
    loop = gain_metrics(pb, truth, K, p[:N], ref.p0, spec.warmup)
    w = min(spec.warmup, N - 1)
    K1_ideal = _truth(scenario).K_opt[:, 0, 0]
    K1_loop = truth.K_opt[:, 0, 0]
    Be = env.Be[:, 0, 0]
    memory = np.array([pl.memory for pl in plants])
    S1, R1 = scenario.weights.S1, scenario.weights.R1
    idx = np.arange(w, N, max(1, every if every else (N - w) // 50))
    full = np.array([[r.K_s, r.K_f] for r in (loop_lqr(plants[k], ref.U, ref.G, S1, R1) for k in idx)])
    K1_frozen = _truth(scenario).frozen.K[idx, 0, 0]
    return LoopGains(
        K1_relerr_median_ideal=float(ideal["K1_relerr_median"]),
        K1_relerr_median_loop=float(loop["K1_relerr_median"]),
        lqr_apart_median=float(np.median(np.abs(K1_loop[w:] - K1_ideal[w:]) / np.abs(K1_ideal[w:]))),
        memory_rel_median=float(np.median(np.abs(memory[w:]) / np.abs(Be[w:]))),
        full_Ks_apart_median=float(np.median(np.abs(full[:, 0] - K1_frozen) / np.abs(K1_frozen))),
        full_Kf_median=float(np.median(full[:, 1])))


def _truth(scenario):
    return cached_ground_truth(scenario.problem)


def plant_report(scenario, robot, options, K: np.ndarray) -> dict:
    """The ``loop_*`` fields of :class:`toolkit.robot.RobotTrace` for the gains ``K`` (N, m, l) a run with
    ``robot`` and ``options`` (a :class:`toolkit.robot.RobotOptions`) applied."""
    T = scenario.spec.sample_time
    options, n_inner = options.for_robot(robot).validated(T, robot)
    contact = spring_damper(scenario.env, T)
    g = loop_gains(scenario, contact, options.admittance_mass, options.kp, options.kd, 1.0 / options.inner_rate_hz,
                   n_inner, options.force_ramp_s, K)
    return {"K1_relerr_median_loop": g.K1_relerr_median_loop, "loop_lqr_apart_median": g.lqr_apart_median,
            "loop_memory_rel_median": g.memory_rel_median, "loop_full_Ks_apart_median": g.full_Ks_apart_median,
            "loop_full_Kf_median": g.full_Kf_median}
