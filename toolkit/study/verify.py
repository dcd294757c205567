"""``occ verify``: learned against optimal gains, case by case, against the written tolerances of
:mod:`toolkit.study.checks` (a case: a scenario, a weight pair, seeds and a method)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from ..critics import registry
from ..errors import InputError
from .checks import TOLERANCES, case_statistics, within_tolerance

__all__ = ["Case", "CASES", "load_cases", "verify_case", "verify", "table"]


@dataclass(frozen=True)
class Case:
    name: str
    scenario: str = "paper"
    S1: float = 1.0
    R1: float = 0.2
    seeds: int = 20
    method: str = registry.RECOMMENDED
    params: dict = field(default_factory=dict)
    tolerances: dict = field(default_factory=dict)

    def tolerance(self) -> dict:
        tol = {**TOLERANCES, **self.tolerances}
        if self.scenario != "paper" and "settle" not in self.tolerances:
            tol.pop("settle")  # the strict settle step of a long run measures its latest spike, not its learning
        return tol


CRITIC_PAPER = {
    "K1_median": 0.005,  # issue 11 target 0.5 %; drift measures 0.357 % (seeds 0-19)
    "settle": 25,  # issue 11 target (the median seed); drift settles at 12
    "cost_ratio": 2.0,  # issue 11 target (the transient from K = 0 included); drift measures 1.937
}
CRITIC_EPISODIC = {
    "K1_median": 0.005,  # issue 11 target 0.5 %; drift measures 0.106 %
    "K1_p95": 0.02,  # issue 11 target 2 % for every seed; drift's worst seed 1.07 %
    "settle": 300,  # issue 11 target (the median seed; no 5 % spike after the first episode); drift settles at 12
    "cost_ratio": 1.05,  # issue 11 target; drift measures 1.035 (lstdq 2.13)
    "K2_median": 0.01,  # issue 11 target (all scored steps); drift measures 0.082 %
}
"""What issue 11 added for the recommended critic at S1 = 1, R1 = 0.2, with what ``drift`` measured
(seeds 0-19, ``python benchmarks/issue11.py``); the other statistics keep
:data:`toolkit.study.checks.TOLERANCES`, and so do the other weights. The cost ratios are the issue's
limits: drift's calibration (``benchmarks/calibration/drift_gates``) traded its margin there (1.937
against 2 on ``paper``) for the accuracy gates at S1 = 0.5 and R1 = 0.01, so no tighter bound holds."""

GATED = set(TOLERANCES) | {"cost_ratio", "K2_median"}
"""The statistics a case may set a tolerance on."""

CASES = {c.name: c for c in (
    Case("paper_S1-1_R1-0.2", "paper", 1.0, 0.2, tolerances=CRITIC_PAPER),
    Case("paper_S1-1_R1-0.01", "paper", 1.0, 0.01),
    Case("paper_S1-0.5_R1-0.2", "paper", 0.5, 0.2),
    Case("episodic_S1-1_R1-0.2", "episodic", 1.0, 0.2, tolerances=CRITIC_EPISODIC),
    # lstdq, the recommended critic before drift, keeps the gates of issue 2 at every weight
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
    return cases


def verify_case(case: Case) -> dict:
    """Run the case (without traces) and compare each statistic with its tolerance."""
    from ..model.scenarios import build_scenario
    from ..validation import check_nonnegative_int
    from .run import run

    seeds = range(check_nonnegative_int(f"case {case.name}: seeds", case.seeds, minimum=1))
    sc = build_scenario(case.scenario, S1=case.S1, R1=case.R1)
    res = run(sc, case.method, seeds=seeds, params=dict(case.params), traces=False)
    cost_opt = run(sc, registry.OPTIMUM, seeds=(0,), noise=0.0, traces=False).metrics[0]["cost"]  # noise-free: any seed
    stats = case_statistics(res, cost_opt)
    tol = case.tolerance()
    checks = within_tolerance(stats, tol)
    return {"case": case.name, "method": res.method, "seeds": len(res.metrics), "stats": stats, "tolerance": tol,
            "checks": checks, "passed": all(checks.values()), "wall_s": res.wall_s}


def verify(cases) -> list[dict]:
    return [verify_case(c) for c in cases]


def table(rows: list[dict]) -> str:
    keys = ("K1_median", "K1_p95", "subopt_p95", "unstable", "settle", "cost_ratio", "diverged")
    head = "| case | method | seeds | " + " | ".join(f"{k} (tol)" for k in keys) + " | unstable_all | result |"
    lines = [head, "|" + "---|" * (len(keys) + 5)]
    for r in rows:
        cells = []
        for k in keys:
            if k not in r["tolerance"]:
                cells.append("–")
                continue
            v, t = r["stats"][k], r["tolerance"][k]
            text = (f"{100 * v:.3g} % ({100 * t:.3g} %)" if k in ("K1_median", "K1_p95", "subopt_p95")
                    else f"{v:.4g} ({t:g})" if k == "cost_ratio" else f"{v} ({t})")
            cells.append(text + ("" if r["checks"][k] else " FAIL"))
        lines.append(f"| {r['case']} | {r['method']} | {r['seeds']} | " + " | ".join(cells) +
                     f" | {r['stats']['unstable_all']} | {'pass' if r['passed'] else 'FAIL'} |")
    return "\n".join(lines)
