"""Every pass/fail check of the toolkit in one place: the tolerances of ``occ verify`` and the paper's
expected results that ``occ reproduce`` checks. Each check returns ``{"check", "passed", "numbers"}``.

The tolerances (:data:`TOLERANCES`), applied to every case of Section IV of the recommended critic
``critic`` (``drift``) and of ``lstdq``; a case may set its own (:data:`toolkit.study.verify.CASES`: the
critic's cases at S1 = 1, R1 = 0.2 carry tighter gates of their own):

* ``K1_median``: the median over seeds of each seed's median K1 relative error after the warm-up;
* ``K1_p95``: the largest over seeds of each seed's 95th percentile;
* ``subopt_p95``: the largest over seeds of the frozen-time suboptimality's 95th percentile;
* ``unstable`` 0: frozen closed-loop unstable steps after the warm-up, all seeds together (the
  warm-up is left out as for every other statistic: it is the learning transient; ``unstable_all``,
  the count over every step, is reported beside it without a tolerance);
* ``settle``: the settle step of the median seed;
* ``cost_ratio``: the median over seeds of the cost (44) over that of the noise-free time-varying
  LQR from the same x0 and reference (what the robot pays for learning, exploration included);
* ``diverged`` 0: seeds whose state blew up (their other statistics are left out, so a divergence
  must fail the case on its own).
"""

from __future__ import annotations

import numpy as np

__all__ = ["TOLERANCES", "ROBOT_TRACKING_RMS_M", "case_statistics", "within_tolerance", "weights_effect",
           "time_invariant_loses_optimality", "critic_converges", "critic_stable", "paper_converges", "robot_tracks",
           "robot_torque_plausible", "panda_tracks"]

TOLERANCES = {"K1_median": 0.01, "K1_p95": 0.05, "subopt_p95": 0.005, "unstable": 0, "settle": 50, "diverged": 0}

TIME_INVARIANT_SUBOPT = 0.01
"""The time-invariant gains have lost optimality when a frozen loop is unstable or their worst-seed
suboptimality p95 exceeds 1 % (the critic's is below 0.5 %)."""

ROBOT_TRACKING_RMS_M = 1e-4  # the check's text below says 1e-4 m
"""With the exact model the arm tracks the virtual trajectory to 0.1 mm RMS (the ideal inner loop
x(k) = x_r(k) of §II, to within a tenth of a millimetre)."""


def case_statistics(result, cost_opt: float = float("nan")) -> dict:
    """The statistics ``verify`` compares with :data:`TOLERANCES`, from a :class:`toolkit.study.run.RunResult`
    and the noise-free optimum's cost ``cost_opt`` (for ``cost_ratio``)."""
    agg = result.across_seeds()
    ok = [m["cost"] for m in result.metrics if m["diverged_step"] is None]
    cost_ratio = float(np.median(ok) / cost_opt) if ok else np.inf
    if "K1_relerr_median" not in agg:  # every seed diverged
        agg.update(K1_relerr_median=np.inf, K1_relerr_p95_worst=np.inf, frozen_subopt_p95_worst=np.inf,
                   unstable_steps_after_warmup=0, unstable_steps=0, settle_step_median=np.inf)
    return {
        "K1_median": agg["K1_relerr_median"],
        "K1_p95": agg["K1_relerr_p95_worst"],
        "subopt_p95": agg["frozen_subopt_p95_worst"],
        "unstable": agg["unstable_steps_after_warmup"],
        "unstable_all": agg["unstable_steps"],
        "settle": agg["settle_step_median"],
        "diverged": agg["diverged_seeds"],
        "cost_ratio": agg.get("cost_ratio_median", cost_ratio),  # the same number: cost_opt is the seeds' common
        "K2_median": agg.get("K2_relerr_median", np.inf),
    }


def within_tolerance(stats: dict, tolerance: dict) -> dict:
    """Each tolerance: does the statistic stay at or below it?"""
    return {k: bool(stats[k] <= tolerance[k]) for k in tolerance}


def _rms(a) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _performance(res) -> tuple:
    """RMS tracking error and force of the LQR and of the method (its impedance force: noise removed)."""
    lqr, tr = res.lqr_trace, res.trace
    return (_rms(lqr.x[:, :, 0] - lqr.xd[:, None, 0]), _rms(lqr.f), _rms(tr.x[:, :, 0] - tr.xd[:, None, 0]),
            _rms(tr.f - tr.e))


def weights_effect(base, other, stiffer: bool, label: str) -> dict:
    """§IV-A: a larger ``S1/R1`` gives a smaller tracking error and a larger force (``stiffer``), a
    smaller one the opposite, for the LQR and for the learned impedance alike."""
    b, o = _performance(base), _performance(other)
    sign = 1 if stiffer else -1
    passed = all(sign * (b[i] - o[i]) > 0 for i in (0, 2)) and all(sign * (o[i] - b[i]) > 0 for i in (1, 3))
    what = ("a larger S1/R1 ({}) gives a smaller tracking error and a larger force" if stiffer else
            "a smaller S1/R1 ({}) gives a larger tracking error and a smaller force").format(label)
    return {"check": what, "passed": bool(passed),
            "numbers": {"lqr_rms_error_m": [b[0], o[0]], "lqr_rms_force_N": [b[1], o[1]],
                        "method_rms_error_m": [b[2], o[2]], "method_rms_impedance_force_N": [b[3], o[3]]}}


def time_invariant_loses_optimality(ti: dict, critic: dict, first_unstable) -> dict:
    """§IV-B: fixed gains lose optimality as the environment changes (``ti``, ``critic``: rows of
    :func:`toolkit.study.metrics.across_seeds` on ``episodic``)."""
    return {"check": "the time-invariant gains lose optimality as the environment changes (episodic)",
            "passed": bool(ti["unstable_steps"] > 0 or ti["frozen_subopt_p95_worst"] > TIME_INVARIANT_SUBOPT),
            "numbers": {"time_invariant_unstable_steps": ti["unstable_steps"], "first_unstable_step": first_unstable,
                        "time_invariant_subopt_p95_worst": ti["frozen_subopt_p95_worst"],
                        "critic_subopt_p95_worst": critic["frozen_subopt_p95_worst"]}}


def critic_converges(rows: list[dict]) -> dict:
    """§IV-A: the learned gains converge to the LQR gains: verify's ``K1_median`` in every case."""
    tol = TOLERANCES["K1_median"]
    return {"check": f"the critic converges to the LQR gains (K1 median error <= {100 * tol:g} %) in every case",
            "passed": all(r["K1_relerr_median"] <= tol for r in rows),
            "numbers": {r["case"]: r["K1_relerr_median"] for r in rows}}


PAPER_K1_MEDIAN = 0.05
"""The paper's critic at its tuned defaults converges on ``paper``: K1 median error at most 5 % (an
untuned forgetting factor, lambda = 0.99, gives 65.6 %: the check tells a tuned critic from an untuned one)."""


def paper_converges(rows: list[dict]) -> dict:
    """The paper's own algorithm (its tuned defaults) learns the LQR gains on ``paper`` in the weight case it
    was tuned for (S1 = 1, R1 = 0.2); the other cases are reported beside it, not checked (with the same
    settings it reaches 9.5 % at R1 = 0.01, 2.3 % at S1 = 0.5: its settings do not carry across weights)."""
    tuned = [r for r in rows if r["case"] == "paper_S1-1_R1-0.2"]
    return {"check": f"the paper's critic (tuned defaults) converges on the case it was tuned for: K1 median error "
                     f"<= {100 * PAPER_K1_MEDIAN:g} % (S1 = 1, R1 = 0.2)",
            "passed": bool(tuned) and all(r["K1_relerr_median"] <= PAPER_K1_MEDIAN for r in tuned),
            "numbers": {r["case"]: r["K1_relerr_median"] for r in rows}}


def critic_stable(rows: list[dict]) -> dict:
    """Lemma 2 and the guard: no frozen closed loop of the learned gains is unstable, at any step."""
    return {"check": "stability: the critic's gains keep every frozen closed loop stable (all cases, all seeds)",
            "passed": all(r["unstable_steps"] == 0 for r in rows),
            "numbers": {r["case"]: r["unstable_steps"] for r in rows}}


def robot_tracks(tracking_rms_m: float, torque_peak_Nm: float) -> dict:
    return {"check": "robot in the loop: Cartesian tracking error below 1e-4 m RMS with the exact model",
            "passed": bool(tracking_rms_m < ROBOT_TRACKING_RMS_M),
            "numbers": {"tracking_rms_m": tracking_rms_m, "torque_peak_Nm": torque_peak_Nm}}


ROBOT_TORQUE_PEAK_NM = 30.0
"""The planar arm's plausible torque with the default options (a 0.4 m, 2 kg arm whose gravity needs about
9 N m: the bound leaves room for the admittance's accelerations, not for a fault)."""

PANDA_K1_RELERR_MEDIAN = 0.01
"""The Panda in the loop: the bound on the critic's K1 error median."""


def robot_torque_plausible(torque_peak_Nm: float) -> dict:
    return {"check": f"robot in the loop: peak torque within {ROBOT_TORQUE_PEAK_NM:g} N m with the default options",
            "passed": bool(torque_peak_Nm <= ROBOT_TORQUE_PEAK_NM), "numbers": {"torque_peak_Nm": torque_peak_Nm}}


def panda_tracks(tracking_rms_m: float, K1_relerr_median: float, torque_peak_ratio: float) -> dict:
    return {"check": "Panda in the loop: tracking below 1e-4 m RMS, K1 error median below 1 %, torques within limits",
            "passed": bool(tracking_rms_m < ROBOT_TRACKING_RMS_M and K1_relerr_median < PANDA_K1_RELERR_MEDIAN
                           and torque_peak_ratio < 1.0),
            "numbers": {"tracking_rms_m": tracking_rms_m, "K1_relerr_median": K1_relerr_median,
                        "torque_peak_ratio": torque_peak_ratio}}
