"""``occ verify``: learned against optimal gains, case by case, against the written tolerances of
:mod:`toolkit.study.checks` (a case: a scenario, a weight pair, seeds and a method)."""

from __future__ import annotations

import multiprocessing
import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numba
import numpy as np

from ..critics import registry
from ..errors import InputError
from ..model.scenarios import build_scenario
from ..model.tasks import TaskFamily, draw_tasks
from ..shutdown import local_cores, worker_start
from ..validation import check_nonnegative_int
from .checks import TOLERANCES, case_statistics, within_tolerance
from .certify import across_seeds as certificates_across_seeds
from .certify import seed_certificates
from .generalise import MethodChoice, check_family_seed, run_family, summarise
from .run import run

__all__ = ["Case", "CASES", "load_cases", "verify_case", "verify", "table"]


@dataclass(frozen=True)
class Case:
    """One verification case: a method on a scenario for a number of seeds, with its tolerances.

    Parameters
    ----------
    name : str
        The case's name (a key of :data:`CASES`).
    scenario : str, optional
        ``"paper"``, ``"episodic"`` or ``"family"`` (tasks of :class:`toolkit.model.tasks.TaskFamily`).
    S1, R1 : float, optional
        The weights of (44) (1 and 0.2).
    seeds : int, optional
        Seeds 0 .. seeds-1 (20); per task for a family case.
    method : str, optional
        The method (the recommended critic by default).
    params : dict, optional
        The method's parameters to replace.
    tolerances : dict, optional
        Tolerances replacing the default ones of the statistics (:data:`TOLERANCES`).
    family_seed : int or None, optional
        The family of a ``"family"`` case.
    tasks : int, optional
        The number of tasks of a ``"family"`` case.

    Examples
    --------
    >>> from toolkit import Case
    >>> case = Case("lqr-check", method="lqr", seeds=2, tolerances={"K1_median": 1e-12})
    >>> case.tolerance()["K1_median"]
    1e-12
    """
    name: str
    scenario: str = "paper"
    S1: float = 1.0
    R1: float = 0.2
    seeds: int = 20
    method: str = registry.RECOMMENDED
    params: dict = field(default_factory=dict)
    tolerances: dict = field(default_factory=dict)
    family_seed: int | None = None  # scenario "family": tasks of toolkit.model.tasks.TaskFamily(), seeds per task
    tasks: int = 0

    def tolerance(self) -> dict:
        if self.scenario == "family":  # a family case is gated only on what it states
            return dict(self.tolerances)
        tol = {**TOLERANCES, **self.tolerances}
        if self.scenario != "paper" and "settle" not in self.tolerances:
            tol.pop("settle")  # the strict settle step of a long run measures its latest spike, not its learning
        return tol


CRITIC_PAPER = {
    "K1_median": 0.005,  # 0.5 %; self-tuning measures 0.19 % (seeds 0-19; drift, the default before it, 0.357 %)
    "settle": 25,  # the median seed's settle step; self-tuning settles at 9 (drift 12)
    "cost_ratio": 2.0,  # the transient from K = 0 included; self-tuning measures 1.404 (drift 1.937)
}
CRITIC_EPISODIC = {
    "K1_median": 0.005,  # 0.5 %; self-tuning measures 0.0358 % (drift 0.106 %)
    "K1_p95": 0.02,  # 2 % for every seed; self-tuning's worst seed 0.204 % (drift 1.07 %)
    "settle": 300,  # the median seed, no 5 % spike after the first episode; self-tuning settles at 9
    "cost_ratio": 1.05,  # what learning may cost over the optimum; self-tuning 1.004 (drift 1.035, lstdq 2.13)
    "K2_median": 0.01,  # all scored steps; self-tuning measures 0.0286 % (drift 0.082 %)
}
"""The recommended critic's own gates at S1 = 1, R1 = 0.2, with what ``self-tuning`` measured (seeds 0-19,
``occ verify``; docs/studies/self-tuning.md, section 15) and what ``drift``, the recommended critic before it,
measured (``python benchmarks/issue11.py``); the other statistics keep :data:`toolkit.study.checks.TOLERANCES`,
and so do the other weights. The cost ratios are the targets the issues set for the critic, not fitted to
a measurement."""

FAMILY_CRITIC = {
    "fail_fraction": 0.2,  # the family's target is <= 5 %, not met: self-tuning fails 3 of these 20 tasks (15 %;
                           # drift, the default before it, 9); one task of slack (4 of 20) for a task on a gate's
                           # edge on another CPU, so any real loss fails
    "cost_ratio": 1.05,  # the family's target (median over tasks); self-tuning measures 1.010 (drift 1.030)
    "K1_median": 0.01,  # the task gate (median over tasks of each task's K1 median); self-tuning 0.202 % (drift 0.70 %)
    "unstable_task_worst": 20,  # the family's target (no task unstable for more than 20 steps); self-tuning's worst 12
}
"""The family case of the recommended critic: 20 tasks of :class:`toolkit.model.tasks.TaskFamily` on the
family seed 101 (a judging seed, :data:`toolkit.study.generalise.TUNING_FAMILY_SEEDS`), one noise seed
per task, each task gated by :data:`toolkit.study.generalise.TASK_GATES`; measured with
``occ bench generalise --tasks 20 --family-seed 101 --method critic`` (docs/studies/generalise.md)."""

GATED = set(TOLERANCES) | {"cost_ratio", "K2_median", "fail_fraction", "unstable_task_worst"}
"""The statistics a case may set a tolerance on."""

CASES = {c.name: c for c in (
    Case("paper_S1-1_R1-0.2", "paper", 1.0, 0.2, tolerances=CRITIC_PAPER),
    Case("paper_S1-1_R1-0.01", "paper", 1.0, 0.01),
    Case("paper_S1-0.5_R1-0.2", "paper", 0.5, 0.2),
    Case("episodic_S1-1_R1-0.2", "episodic", 1.0, 0.2, tolerances=CRITIC_EPISODIC),
    # lstdq is held to the general gates (TOLERANCES) at every weight
    Case("lstdq_paper_S1-1_R1-0.2", "paper", 1.0, 0.2, method="lstdq"),
    Case("lstdq_paper_S1-1_R1-0.01", "paper", 1.0, 0.01, method="lstdq"),
    Case("lstdq_paper_S1-0.5_R1-0.2", "paper", 0.5, 0.2, method="lstdq"),
    Case("lstdq_episodic_S1-1_R1-0.2", "episodic", 1.0, 0.2, method="lstdq"),
    # The paper's own algorithm at its tuned defaults (benchmarks/tuning/paper_paper), on the case it was
    # tuned for. Measured over seeds 0-19 (`occ verify --case paper-method_S1-1_R1-0.2`): K1 median 1.48 %,
    # worst p95 386 % (the transient from K = 0 lasts past the warm-up: median settle step 192), 61 unstable
    # frozen loops after the warm-up over the 20 seeds (a few seeds' transients), subopt p95 inf (the same
    # steps). The tolerances are about 2x those figures, so that a change that breaks the paper's
    # algorithm fails the gate while its known weaknesses (reported, not hidden) do not.
    Case("paper-method_S1-1_R1-0.2", "paper", 1.0, 0.2, method="paper",
         tolerances={"K1_median": 0.03, "K1_p95": 8.0, "subopt_p95": float("inf"), "unstable": 200, "settle": 400}),
    Case("family_critic", "family", seeds=1, family_seed=101, tasks=20, tolerances=FAMILY_CRITIC),
)}


def load_cases(path) -> dict:
    """Cases from a TOML file: ``[[case]]`` tables with the fields of :class:`Case`."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise InputError(f"--case-file: cannot read {str(path)!r} ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"--case-file {str(path)!r}: not valid TOML ({exc})") from None
    extra = set(data) - {"case"}
    if extra or not isinstance(data.get("case"), list) or not data["case"]:
        raise InputError(f"--case-file {str(path)!r}: expected one or more [[case]] tables and nothing else"
                         + (f", got the keys {sorted(extra)}" if extra else ""))
    known = {f.name for f in fields(Case)}
    cases = {}
    for i, raw in enumerate(data["case"]):
        unknown = set(raw) - known
        if unknown:
            raise InputError(f"--case-file {str(path)!r}, case {i + 1}: unknown fields {sorted(unknown)}; "
                             f"expected some of {sorted(known)}")
        if "name" not in raw:
            raise InputError(f"--case-file {str(path)!r}, case {i + 1}: the field 'name' is required")
        for key, kind, what in (("name", str, "a string"), ("scenario", str, "a string"), ("method", str, "a string"),
                                ("params", dict, "a table"), ("tolerances", dict, "a table")):
            if key in raw and not isinstance(raw[key], kind):
                raise InputError(f"--case-file {str(path)!r}, case {i + 1}: {key}: expected {what}, got {raw[key]!r}")
        if raw["name"] in cases:
            raise InputError(f"--case-file {str(path)!r}, case {i + 1}: name: expected each name once, got "
                             f"{raw['name']!r} twice")
        bad_tol = set(raw.get("tolerances", {})) - GATED
        if bad_tol:
            raise InputError(f"--case-file {str(path)!r}, case {raw['name']!r}: unknown tolerances {sorted(bad_tol)}; "
                             f"expected some of {sorted(GATED)}")
        for key, value in raw.get("tolerances", {}).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise InputError(f"--case-file {str(path)!r}, case {raw['name']!r}: tolerances.{key}: expected a "
                                 f"number >= 0, got {value!r}")
        cases[raw["name"]] = replace(Case(name=raw["name"]), **raw)
        if cases[raw["name"]].scenario == "family":
            _check_family_case(cases[raw["name"]], f"--case-file {str(path)!r}, case {raw['name']!r}: ")
    return cases


def _check_family_case(case: Case, where: str = "") -> None:
    """A family case judges: its family seed must not be one a calibration or tuning may use."""
    try:
        check_family_seed(case.family_seed, "evaluate")
        check_nonnegative_int("tasks", case.tasks, minimum=1)
    except InputError as exc:
        raise InputError(f"{where}{exc}") from None


def verify_case(case: Case) -> dict:
    """Run the case (without traces) and compare each statistic with its tolerance."""
    if case.scenario == "family":
        return _verify_family(case)
    seeds = range(check_nonnegative_int(f"case {case.name}: seeds", case.seeds, minimum=1))
    sc = build_scenario(case.scenario, S1=case.S1, R1=case.R1)
    res = run(sc, case.method, seeds=seeds, params=dict(case.params), traces=False)
    cost_opt = run(sc, registry.OPTIMUM, seeds=(0,), noise=0.0, traces=False).metrics[0]["cost"]  # noise-free: any seed
    stats = case_statistics(res, cost_opt)
    tol = case.tolerance()
    checks = within_tolerance(stats, tol)
    # the certificate of every seed's applied gains (reported beside the frozen count, not gated)
    certs = seed_certificates(sc, case.method, seeds, params=dict(case.params))
    return {"case": case.name, "method": res.method, "seeds": len(res.metrics), "stats": stats, "tolerance": tol,
            "checks": checks, "passed": all(checks.values()), "wall_s": res.wall_s,
            "certificate": certificates_across_seeds(certs), "certificates": certs}


def _verify_family(case: Case) -> dict:
    """The family case: ``case.tasks`` tasks of the family ``case.family_seed``, each gated by
    :data:`toolkit.study.generalise.TASK_GATES`; the case's tolerances bound the fraction that fails,
    the median cost ratio and K1 median over tasks, and the worst task's unstable steps."""

    _check_family_case(case, f"case {case.name}: ")
    tasks = draw_tasks(TaskFamily(), case.family_seed, case.tasks)
    choice = MethodChoice(label=case.method, method=case.method, params=dict(case.params))
    rows = run_family(tasks, [choice], seeds=check_nonnegative_int(f"case {case.name}: seeds", case.seeds, minimum=1))
    rows = rows[case.method]
    summary = summarise(rows)
    stats = {"fail_fraction": 1.0 - summary["pass_fraction"], "cost_ratio": summary["metrics"]["cost_ratio"]["median"],
             "K1_median": float(np.median([r.stats["K1_median"] for r in rows])),
             "K1_p95": float(np.median([r.stats["K1_p95"] for r in rows])),
             "unstable_task_worst": max(r.stats["unstable_all"] for r in rows),
             "unstable_all": sum(r.stats["unstable_all"] for r in rows),
             "diverged": sum(r.stats["diverged"] for r in rows), "passed_tasks": summary["passed"],
             "interval95": summary["interval95"]}
    tol = case.tolerance()
    checks = within_tolerance(stats, tol)
    return {"case": case.name, "method": case.method, "seeds": f"{case.tasks} tasks x {case.seeds}", "stats": stats,
            "tolerance": tol, "checks": checks, "passed": all(checks.values()),
            "wall_s": float(sum(r.wall_s for r in rows))}


def verify(cases, workers: int = 1) -> list[dict]:
    """Run each case (without traces) and compare its statistics with their tolerances.

    Parameters
    ----------
    cases : iterable of Case
        The cases (:data:`CASES` holds the gated ones).
    workers : int, optional
        Processes running cases at once (1: in this process; ``occ verify`` takes one per core). The
        largest case starts first; each worker's ensembles get an equal share of the cores' threads. The
        rows are the same, in the order of ``cases``.

    Returns
    -------
    list of dict
        Per case: ``case``, ``method``, ``seeds``, ``stats``, ``tolerance``, ``checks`` (statistic ->
        passed), ``passed``, ``wall_s`` and the stability certificates of every seed's applied gains.

    Raises
    ------
    InputError
        If a case names an unknown scenario or method, or its seeds are not a positive integer.

    Examples
    --------
    >>> from toolkit import Case, verify
    >>> [result] = verify([Case("lqr-check", method="lqr", seeds=2)])
    >>> result["passed"], result["stats"]["K1_median"]
    (True, 0.0)
    """
    cases = list(cases)
    workers = check_nonnegative_int("workers", workers, minimum=1)
    if workers == 1 or len(cases) < 2:
        return [verify_case(c) for c in cases]
    workers = min(workers, len(cases))
    order = sorted(range(len(cases)), key=lambda i: -_case_steps(cases[i]))
    rows: list = [None] * len(cases)
    # A pool whose exit terminates its workers: an interrupt ends the cases at once; a worker ends with its
    # parent even if that is killed (shutdown.worker_start).
    with multiprocessing.get_context("spawn").Pool(workers, initializer=_worker_start,
                                                   initargs=(os.getpid(), max(1, local_cores() // workers))) as pool:
        for i, row in pool.imap_unordered(_indexed_case, [(i, cases[i]) for i in order]):
            rows[i] = row
    return rows


def _case_steps(case: Case) -> int:
    """The seed-steps of a case (what it costs, roughly): the largest runs first."""
    if case.scenario == "family":
        return case.tasks * case.seeds * TaskFamily().steps
    return case.seeds * build_scenario(case.scenario).steps


def _indexed_case(item: tuple) -> tuple:
    i, case = item
    return i, verify_case(case)


def _worker_start(parent: int, threads: int) -> None:
    worker_start(parent)
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))


def table(rows: list[dict]) -> str:
    keys = ("K1_median", "K1_p95", "subopt_p95", "unstable", "settle", "cost_ratio", "diverged", "fail_fraction",
            "unstable_task_worst")
    head = ("| case | method | seeds | " + " | ".join(f"{k} (tol)" for k in keys) +
            " | unstable_all | certified (agree) | result |")
    lines = [head, "|" + "---|" * (len(keys) + 6)]
    for r in rows:
        cells = []
        for k in keys:
            if k not in r["tolerance"]:
                cells.append("–")
                continue
            v, t = r["stats"][k], r["tolerance"][k]
            text = (f"{100 * v:.3g} % ({100 * t:.3g} %)" if k in ("K1_median", "K1_p95", "subopt_p95", "fail_fraction")
                    else f"{v:.4g} ({t:g})" if k == "cost_ratio" else f"{v} ({t})")
            cells.append(text + ("" if r["checks"][k] else " FAIL"))
        lines.append(f"| {r['case']} | {r['method']} | {r['seeds']} | " + " | ".join(cells) +
                     f" | {r['stats']['unstable_all']} | {_certified_cell(r.get('certificate'))} | "
                     f"{'pass' if r['passed'] else 'FAIL'} |")
    return "\n".join(lines)


def _certified_cell(cert) -> str:
    """``certified seeds / seeds (agreeing with the exact window contraction)``, and the worst rate."""
    if not cert:
        return "–"
    if "agreeing_seeds" not in cert:
        return f"0/{cert['seeds']} (diverged)"
    return (f"{cert['certified_seeds']}/{cert['seeds']} ({cert['agreeing_seeds']}), rate <= "
            f"{cert['rate_worst']:.4g}")
