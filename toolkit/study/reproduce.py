"""``occ reproduce``: the simulation study of Section IV on ``paper`` and ``episodic``, with the ideal
inner loop and with the robot in the loop: figures, ``report.md`` and ``report.json``.

Everything is written into a temporary directory beside ``DIR`` and swapped in whole at the end
(:class:`toolkit.study.output.ResultSet`): while it runs, and after a failure, ``DIR`` holds only a
``report.json`` whose ``status`` says so, never an earlier report beside newer figures.
"""

from __future__ import annotations

import json
import os
import time
from importlib.resources import files

import numpy as np

from ..critics import registry
from ..model.scenarios import build_scenario
from ..progress import Progress
from ..robot.catalog import load_robot
from ..robot.loop import RobotOptions
from ..truth.ground_truth import cached_ground_truth
from ..truth.stability import spectral_radius
from . import certify, checks, figures
from .precompile import precompile
from .metrics import across_seeds
from .output import ResultSet, _json_safe
from .pareto import dominated, nondominated
from .robot_figures import panda_configuration_and_torques
from .run import run
from .tune import read_records

__all__ = ["WEIGHT_CASES", "reproduce"]

WEIGHT_CASES = (  # (S1, R1, the paper's figure numbers for trajectories, forces, gains)
    (1.0, 0.2, (2, 3, 4)),
    (1.0, 0.01, (5, 6, 7)),
    (0.5, 0.2, (8, 9, 10)),
)
SEEDS = range(5)  # the report's statistics; the figures show seed 0
PROPOSED = registry.PROPOSED
"""Figs. 2-10 draw the paper's own method as "proposed" (the improved critic as an extra line)."""
BASELINES = tuple(n for n in registry.names() if registry.spec(n).kind != "critic" and n != registry.OPTIMUM)
"""The methods the critics are compared with, the optimum aside (the fixed gain of Section IV-B, the indirect one)."""
EPISODIC = (registry.RECOMMENDED, PROPOSED) + BASELINES
EXPLORATION_FIGURE = registry.names("critic")  # episodic_exploration_cost.png: every model-free critic
WINDOW = (8900, 9900)
"""Figs. 11-12: the steps of ``episodic`` around the dip of (53) to Ae = 0.6 at step 9425, where the
time-invariant gains destabilise the loop (``paper``'s 500 steps move Ae by 0.7 %: no method differs there)."""
TUNING = files("toolkit") / "data" / "tuning"
"""The committed tuning records (``occ tune``), package data: ``benchmarks/tuning/``, which
``toolkit/data/tuning`` links to and a build copies into the wheel (its ``best.json``, ``trials.csv``,
``pareto.csv``). reproduce reads them, it never reruns the tuning."""


def comparison_noise() -> float:
    """The one exploration level of every comparison figure: the paper's method's tuned default."""
    return registry.spec(PROPOSED).default_noise


def tuning_records(folder=TUNING) -> dict:
    """``{scenario: {method: {"K1": points, "K1_p95": points}}}`` of the committed tuning records, the
    points ``(K1 objective, cost_ratio)`` and ``(worst seed's K1 p95, cost_ratio)`` of every trial."""
    if not folder.is_dir():
        return {}
    out = {}
    for name, (trials, _, _) in read_records(folder).items():
        method, scenario = name.split("@")
        out.setdefault(scenario, {})[method] = {
            "K1": [(float(r["K1"]), float(r["cost_ratio"])) for r in trials],
            "K1_p95": [(float(r.get("K1_relerr_p95_worst") or "inf"), float(r["cost_ratio"])) for r in trials]}
    return out


def front_dominance(records: dict, new: str = "drift", old: str = "lstdq") -> dict:
    """Per scenario and plane: how many points of ``old``'s Pareto front a point of ``new``'s front
    dominates (at least as good in both objectives, better in one)."""
    out = {}
    for sc, recs in records.items():
        if new not in recs or old not in recs:
            continue
        for key in ("K1", "K1_p95"):
            a, b = nondominated(recs[new][key]), nondominated(recs[old][key])
            out[f"{sc}:{key}"] = {"dominated": sum(dominated(a, q) for q in b), "front": len(b)}
    return out


def _label(S1, R1) -> str:
    return f"S1-{S1:g}_R1-{R1:g}"


def _row(case: str, res, scenario) -> dict:
    """A report row, with the certificate of every seed's applied gains on ``scenario``'s environment
    beside the frozen count ``unstable_steps`` (a run without traces is rerun on the per-step path for it)."""
    if res.trace is not None:
        certs = certify.trace_certificates(res, scenario.problem)
    else:
        certs = certify.seed_certificates(scenario, res.method, res.seeds, params=res.params, noise=res.noise_sigma)
    return {"case": case, "method": res.method, "seeds": len(res.metrics), **across_seeds(res.metrics),
            "wall_s": res.wall_s, "certificate": certify.across_seeds(certs)}


def _fmt(key, v) -> str:
    if isinstance(v, float) and not np.isfinite(v):
        return "inf" if "settle" not in key else "never"
    if key.startswith(("K1", "K2", "frozen")):
        return f"{100 * v:.3g} %"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def reproduce(out, show_progress: bool = True) -> dict:
    """The simulation study of Section IV into ``out``: figures, ``report.md`` and ``report.json``.

    The three weight cases of the ``paper`` scenario (Figs. 2-10) for the paper's critic and the
    improved critic, the other methods on the table, the ``episodic`` scenario (a full period of
    (53)) and the robot in the loop. Everything is written into a temporary directory beside ``out``
    and swapped in whole at the end: while it runs, and after a failure, ``out`` holds only a
    ``report.json`` whose ``status`` says so.

    Parameters
    ----------
    out : str or Path
        The output directory (replaced whole).
    show_progress : bool, optional
        Show a progress bar on stderr (True).

    Returns
    -------
    dict
        The report (what ``report.json`` holds): the rows of every method and scenario, the expected
        qualitative results of Section IV-A and their checks, the figures' files.

    Raises
    ------
    InputError
        If ``out`` is not a directory this command may replace.

    Examples
    --------
    The whole study takes minutes (``occ reproduce DIR`` runs it):

    >>> from toolkit import reproduce
    >>> report = reproduce("results/reproduce", show_progress=False)  # doctest: +SKIP
    >>> sorted(report)[:2]  # doctest: +SKIP
    """
    result_set = ResultSet(out, "report.json", "reproduce")
    tmp = result_set.begin({"command": "reproduce"})
    t_start = time.perf_counter()
    tasks = len(WEIGHT_CASES) * 2 + 2 + len(EPISODIC) + 2 + 2
    bar = Progress(tasks, label="reproduce Section IV", enabled=show_progress)
    rows, files = [], []
    try:  # from the status "running" on, whatever ends the run (the compile's minutes included) marks it
        precompile(workers=os.cpu_count() or 1, stream=None if show_progress else False,  # the drivers, cores at once
                   per_step=(registry.RECOMMENDED,), lanes=False)  # what the study runs, no more
        # --- paper scenario, the three weight cases (Figs. 2-10) ---------------------------------
        dt = build_scenario("paper").spec.sample_time
        by_case = {}
        for S1, R1, (ft, ff, fg) in WEIGHT_CASES:
            sc = build_scenario("paper", S1=S1, R1=R1)
            prop = run(sc, PROPOSED, seeds=SEEDS)
            crit = run(sc, registry.RECOMMENDED, seeds=SEEDS)
            desired = run(sc, registry.OPTIMUM, seeds=(0,), noise=0.0)
            bar.advance()
            lab = _label(S1, R1)
            title = f"paper scenario, S1 = {S1:g}, R1 = {R1:g}"
            lines = {"proposed (the paper's critic)": prop, f"improved critic ({crit.method})": crit}
            files += [figures.trajectories(lines, desired, dt, title, tmp / f"fig{ft:02d}_trajectories_{lab}.png"),
                      figures.forces(lines, desired, dt, title, tmp / f"fig{ff:02d}_forces_{lab}.png"),
                      figures.gains(lines, dt, title, tmp / f"fig{fg:02d}_gains_{lab}.png")]
            bar.advance()
            rows += [_row(f"paper_{lab}", prop, sc), _row(f"paper_{lab}", crit, sc)]
            by_case[(S1, R1)] = (prop, crit)
        # the expected qualitative results of §IV-A, for the paper's method and the improved critic
        expected = []
        for i, who in enumerate(("the paper's critic", "the improved critic")):
            base, stiff, soft = (by_case[w][i] for w in ((1.0, 0.2), (1.0, 0.01), (0.5, 0.2)))
            found = [checks.weights_effect(base, stiff, True, f"1/0.01 against 1/0.2, {who}"),
                     checks.weights_effect(base, soft, False, f"0.5/0.2 against 1/0.2, {who}")]
            if i == 0:  # reported, not gating: the paper's settings are tuned for S1 = 1, R1 = 0.2 only
                for c in found:
                    c.update(gating=False, note="the paper's critic runs with the settings tuned for S1 = 1, R1 = 0.2; "
                                                "its learning transient at other weights can hide the effect")
            expected += found
        # --- the other methods on paper, S1 = 1, R1 = 0.2 (the table) ----------------------------
        sc = build_scenario("paper")
        for name in BASELINES:
            rows.append(_row("paper_S1-1_R1-0.2", run(sc, name, seeds=SEEDS), sc))
            bar.advance()
        # --- episodic: a full period of (53) ------------------------------------------------------
        sc = build_scenario("episodic")
        dte = sc.spec.sample_time
        epi = {}
        for name in EPISODIC:
            epi[name] = run(sc, name, seeds=SEEDS, traces=False, lanes=False)  # 5 seeds: no tile loop to compile
            bar.advance()
            rows.append(_row("episodic_S1-1_R1-0.2", epi[name], sc))
        # the comparison figures: every method at one noise level, seed 0 (Figs. 11, 12 and the episodic ones)
        sigma = comparison_noise()
        same = {name: run(sc, name, seeds=(0,), noise=sigma)
                for name in (PROPOSED, registry.RECOMMENDED, registry.FROZEN, registry.OPTIMUM)}
        desired = run(sc, registry.OPTIMUM, seeds=(0,), noise=0.0)
        bar.advance()
        window_title = (f"episodic, steps {WINDOW[0]}-{WINDOW[1]} (Ae dips to 0.6 at step 9425); every method at "
                        f"σ = {sigma:g}")
        shown = {"LQR (9) under the same noise": same[registry.OPTIMUM], "time-invariant": same[registry.FROZEN],
                 "proposed (the paper's critic)": same[PROPOSED]}  # drawn in this order: proposed on top
        files += [figures.methods_window(shown, desired, dte, WINDOW, "trajectory", tmp / "fig11_trajectories_methods.png",
                                         "Fig. 11: " + window_title),
                  figures.methods_window(shown, desired, dte, WINDOW, "force", tmp / "fig12_forces_methods.png",
                                         "Fig. 12: " + window_title)]
        pb = sc.problem
        rho = {name: spectral_radius(pb.A - pb.B @ r.trace.K[:, 0]) for name, r in same.items() if name != registry.OPTIMUM}
        files.append(figures.episodic_gains(desired.truth.K_opt,
                                            {n: r.trace.K[:, 0] for n, r in same.items() if n != registry.OPTIMUM}, rho, dte,
                                            tmp / "episodic_gains_methods.png"))
        title = "episodic scenario, S1 = 1, R1 = 0.2"
        improved = same[registry.RECOMMENDED]
        lines = {"proposed (the paper's critic)": same[PROPOSED], f"improved critic ({improved.method})": improved}
        files += [figures.trajectories(lines, desired, dte, title + f", σ = {sigma:g}",
                                       tmp / "episodic_trajectories_S1-1_R1-0.2.png"),
                  figures.forces(lines, desired, dte, title, tmp / "episodic_forces_S1-1_R1-0.2.png"),
                  figures.gains(lines, dte, title + f", σ = {sigma:g}", tmp / "episodic_gains_S1-1_R1-0.2.png"),
                  figures.methods_comparison({**{n: r for n, r in same.items() if n != registry.OPTIMUM},
                                              registry.OPTIMUM: same[registry.OPTIMUM]},
                                             dte, "error", tmp / "episodic_errors_methods.png", symlog=True)]
        own = {f"{name} (σ = {registry.spec(name).default_noise:g})": run(sc, name, seeds=(0,))
               for name in EXPLORATION_FIGURE}  # each method at its own noise: what a user of it pays
        files.append(figures.exploration_and_cost(own, desired, sc.weights, dte, tmp / "episodic_exploration_cost.png"))
        bar.advance()
        critic_name = registry.resolve(registry.RECOMMENDED)
        ti = next(r for r in rows if r["case"].startswith("episodic") and r["method"] == registry.FROZEN)
        cr = next(r for r in rows if r["case"].startswith("episodic") and r["method"] == critic_name)
        first = min((m["first_unstable_step"] for m in epi[registry.FROZEN].metrics
                     if m["first_unstable_step"] is not None), default=None)
        expected.append(checks.time_invariant_loses_optimality(ti, cr, first))
        crit = [r for r in rows if r["method"] == critic_name]
        expected += [checks.critic_converges(crit), checks.critic_stable(crit)]
        paper_rows = [r for r in rows if r["method"] == PROPOSED and r["case"].startswith("paper")]
        expected.append(checks.paper_converges(paper_rows))
        # --- the tuning records: cost ratio against K1 error of every method (benchmarks/tuning) -----
        records = tuning_records()
        dominance = front_dominance(records)
        if records:
            files.append(figures.tuning_fronts(records, tmp / "tuning_pareto.png"))
        # --- the robot in the loop ---------------------------------------------------------------
        robot = load_robot("planar2")
        sc = build_scenario("paper")
        rres = run(sc, registry.RECOMMENDED, seeds=(0,), robot=robot, robot_options=RobotOptions(inner_log=True).for_robot(robot))
        bar.advance()
        row = _row("paper_S1-1_R1-0.2_robot-planar2", rres, sc)
        row.update(tracking_rms_m=rres.robot.tracking_rms_m, tracking_max_m=rres.robot.tracking_max_m,
                   torque_peak_Nm=rres.robot.torque_peak_Nm)
        rows.append(row)
        files += [figures.robot_joints(rres, dt, tmp / "robot_joints_torques_tracking.png"),
                  figures.robot_arm(rres, robot, (0, 20, 60, 150, 499), dt, tmp / "robot_arm_in_the_plane.png")]
        bar.advance()
        expected += [checks.robot_tracks(rres.robot.tracking_rms_m, rres.robot.torque_peak_Nm),
                     checks.robot_torque_plausible(rres.robot.torque_peak_Nm)]
        panda = load_robot("panda")
        pres = run(sc, registry.RECOMMENDED, seeds=(0,), robot=panda, robot_options=RobotOptions(inner_log=True).for_robot(panda))
        prow = _row("paper_S1-1_R1-0.2_robot-panda", pres, sc)
        prow.update(tracking_rms_m=pres.robot.tracking_rms_m, tracking_max_m=pres.robot.tracking_max_m,
                    torque_peak_Nm=pres.robot.torque_peak_Nm)
        rows.append(prow)
        files.append(panda_configuration_and_torques(pres, panda, (0, 20, 60, 150, 499), dt,
                                                     tmp / "robot_panda_configuration_torques.png"))
        expected.append(checks.panda_tracks(pres.robot.tracking_rms_m, pres.metrics[0]["K1_relerr_median"],
                                            pres.robot.torque_peak_ratio))
        wall = time.perf_counter() - t_start
        report = {"rows": rows, "checks": expected, "figures": [f.name for f in files], "wall_s": wall,
                  "front_dominance": dominance,
                  "seeds": list(SEEDS), "truth_spread": {name: truth_spread(build_scenario(name))
                                                         for name in ("paper", "episodic")}}
        (tmp / "report.json").write_text(json.dumps(_json_safe({"status": "complete", **report}), indent=2) + "\n")
        (tmp / "report.md").write_text(_markdown(report))
        result_set.commit()  # the whole folder in one swap: never new figures beside an old report
    except BaseException as exc:
        result_set.fail("interrupted" if isinstance(exc, (KeyboardInterrupt, SystemExit)) else "failed",
                        command="reproduce", reason=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        bar.close()
        result_set.discard()
    return report


def truth_spread(scenario) -> dict:
    """How far apart the three LQRs a reader may mean are, after the warm-up: the median relative K1
    difference of the forward recursion (7) and of the frozen DARE from the backward recursion (9)."""
    truth = cached_ground_truth(scenario.problem)
    n, w = scenario.problem.n, scenario.spec.warmup
    ref = truth.K_opt[w:, :, :n]
    rel = lambda K: float(np.median(np.linalg.norm(K[w:, :, :n] - ref, axis=(1, 2))  # noqa: E731
                                    / np.linalg.norm(ref, axis=(1, 2))))
    return {"forward_vs_backward_K1_median": rel(truth.forward.K), "frozen_vs_backward_K1_median": rel(truth.frozen.K)}


def _markdown(report: dict) -> str:
    keys = ("K1_relerr_median", "K1_relerr_p95_worst", "K1_relerr_median_frozen", "K1_relerr_median_forward",
            "K2_relerr_median_excited", "K2_relerr_median", "settle_step_median", "frozen_subopt_p95_worst",
            "unstable_steps", "cost_median", "cost_opt", "cost_ratio_median", "wall_s")
    lines = ["# Section IV reproduced", "",
             f"`occ reproduce`, seeds {report['seeds'][0]}-{report['seeds'][-1]} (figures: seed 0), "
             f"{report['wall_s']:.1f} s. Gain errors are relative to the backward-Riccati gains (9) after the "
             "warm-up; 'worst' is the largest over seeds; the robot row is seed 0.", "",
             "The three LQRs a reader may mean, apart (median relative K1 difference from the backward recursion "
             "(9) after the warm-up; the `_frozen` and `_forward` columns below score the gains against them): "
             + "; ".join(f"{name}: forward (7) {100 * d['forward_vs_backward_K1_median']:.3g} %, frozen DARE "
                         f"{100 * d['frozen_vs_backward_K1_median']:.3g} %"
                         for name, d in report.get("truth_spread", {}).items()) + ".", "",
             "## Expected results of the paper", ""]
    for c in report["checks"]:
        nums = json.dumps(_json_safe(c["numbers"]))
        tag = "PASS" if c["passed"] else ("FAIL" if c.get("gating", True) else "FAIL (reported, not gating)")
        lines.append(f"- **{tag}**: {c['check']}. `{nums}`" + (f" {c['note']}." if c.get("note") else ""))
    lines += ["", "## Metrics", "", "`unstable_steps` counts the frozen loops with spectral radius >= 1; `certified` the "
              "seeds whose time-varying loop the Lyapunov certificate proves stable (docs/topics/certificate.md), "
              "with the worst rate per step.", "",
              "| case | method | " + " | ".join(keys) + " | certified | rate_worst |", "|" + "---|" * (len(keys) + 4)]
    for r in report["rows"]:
        cert = r.get("certificate") or {}
        lines.append(f"| {r['case']} | {r['method']} | " + " | ".join(_fmt(k, r[k]) for k in keys) +
                     f" | {cert.get('certified_seeds', 0)}/{cert.get('seeds', 0)} | {_fmt('rate', cert.get('rate_worst'))} |")
    robot = [r for r in report["rows"] if "tracking_rms_m" in r]
    if robot:
        r = robot[0]
        lines += ["", f"Robot (planar2, exact model): tracking RMS {r['tracking_rms_m']:.3g} m, max "
                      f"{r['tracking_max_m']:.3g} m, peak torque {r['torque_peak_Nm']:.4g} N m."]
    dom = report.get("front_dominance") or {}
    if dom:
        lines += ["", "## Tuning fronts (`tuning_pareto.png`)", "",
                  "Points of lstdq's Pareto front dominated by a point of drift's (cost ratio against the K1 "
                  "objective, and against the worst tuning seed's K1 p95; each method tuned by `occ tune`, 100 "
                  "trials, seeds 1000-1009): "
                  + "; ".join(f"{k}: {v['dominated']} of {v['front']}" for k, v in dom.items()) + "."]
    lines += ["", "## Figures", ""] + [f"- `{f}`" for f in report["figures"]]
    return "\n".join(lines) + "\n"
