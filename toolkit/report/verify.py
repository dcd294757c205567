"""``occ verify``: learned against optimal gains, case by case, against written tolerances.

A case is a scenario, a weight pair, seeds and a method; it passes when every tolerance holds:

* ``K1_median`` 0.01: the median over seeds of each seed's median K1 relative error after the warm-up;
* ``K1_p95`` 0.05: the largest over seeds of each seed's 95th percentile;
* ``subopt_p95`` 0.005: the largest over seeds of the frozen-time suboptimality's 95th percentile;
* ``unstable`` 0: frozen closed-loop unstable steps after the warm-up, all seeds together (the
  warm-up is left out as for every other statistic: it is the learning transient; the table also
  reports ``unstable_all``, the count over every step, which has no tolerance. Measured: one step,
  step 5 of seed 18 in ``paper_S1-1_R1-0.01``);
* ``settle`` 50 (``paper`` cases only): the settle step of the median seed.

These are the targets of issue 2 (Core), applied to every weight case of Section IV.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["Case", "CASES", "TOLERANCES", "load_cases", "verify_case", "verify"]

TOLERANCES = {"K1_median": 0.01, "K1_p95": 0.05, "subopt_p95": 0.005, "unstable": 0, "settle": 50}


@dataclass(frozen=True)
class Case:
    name: str
    scenario: str = "paper"
    S1: float = 1.0
    R1: float = 0.2
    seeds: int = 20
    method: str = "critic"
    params: dict = field(default_factory=dict)
    tolerances: dict = field(default_factory=dict)

    def tolerance(self) -> dict:
        tol = {**TOLERANCES, **self.tolerances}
        if self.scenario != "paper":
            tol.pop("settle")
        return tol


CASES = {c.name: c for c in (
    Case("paper_S1-1_R1-0.2", "paper", 1.0, 0.2),
    Case("paper_S1-1_R1-0.01", "paper", 1.0, 0.01),
    Case("paper_S1-0.5_R1-0.2", "paper", 0.5, 0.2),
    Case("episodic_S1-1_R1-0.2", "episodic", 1.0, 0.2),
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
        bad_tol = set(raw.get("tolerances", {})) - set(TOLERANCES)
        if bad_tol:
            raise InputError(f"--case-file {str(path)!r}, case {raw['name']!r}: unknown tolerances {sorted(bad_tol)}; "
                             f"expected some of {sorted(TOLERANCES)}")
        cases[raw["name"]] = replace(Case(name=raw["name"]), **raw)
    return cases


def verify_case(case: Case) -> dict:
    """Run the case and compare each statistic with its tolerance."""
    from ..metrics import across_seeds
    from ..runner import run
    from ..scenarios import build_scenario
    from ..validation import check_nonnegative_int

    seeds = range(check_nonnegative_int(f"case {case.name}: seeds", case.seeds, minimum=1))
    sc = build_scenario(case.scenario, S1=case.S1, R1=case.R1)
    res = run(sc, case.method, seeds=seeds, params=dict(case.params))
    M = res.metrics
    agg = across_seeds(M)
    stats = {
        "K1_median": agg["K1_relerr_median"],
        "K1_p95": agg["K1_relerr_p95_worst"],
        "subopt_p95": agg["frozen_subopt_p95_worst"],
        "unstable": int(sum(np.sum(~np.isfinite(m["_frozen_subopt"][sc.spec.warmup:])) for m in M)),
        "unstable_all": agg["unstable_steps"],
        "settle": agg["settle_step_median"],
    }
    tol = case.tolerance()
    checks = {k: bool(stats[k] <= tol[k]) for k in tol}
    return {"case": case.name, "method": res.method, "seeds": len(M), "stats": stats, "tolerance": tol,
            "checks": checks, "passed": all(checks.values()), "wall_s": res.wall_s}


def verify(cases) -> list[dict]:
    return [verify_case(c) for c in cases]


def table(rows: list[dict]) -> str:
    keys = ("K1_median", "K1_p95", "subopt_p95", "unstable", "settle")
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
                    else f"{v} ({t})")
            cells.append(text + ("" if r["checks"][k] else " FAIL"))
        lines.append(f"| {r['case']} | {r['method']} | {r['seeds']} | " + " | ".join(cells) +
                     f" | {r['stats']['unstable_all']} | {'pass' if r['passed'] else 'FAIL'} |")
    return "\n".join(lines)
