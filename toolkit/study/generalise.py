"""``occ bench generalise``: a method over N tasks of a :class:`toolkit.model.tasks.TaskFamily`, gated per
task, with the pass fraction's binomial interval, each metric's distribution, and the figures of
:mod:`toolkit.study.generalise_figures`.

A task passes when, over its noise seeds (``seeds``, from the task's own noise seed), every gate of
:data:`TASK_GATES` holds: the K1 error median <= 1 % and the worst seed's K1 p95 <= 5 % (the gates of
:data:`toolkit.study.checks.TOLERANCES`), no frozen closed loop unstable after the warm-up, no seed
diverged, and the median cost ratio (44) over the noise-free optimum <= 1.2. The statistics are
:func:`toolkit.study.checks.case_statistics`, the ones ``occ verify`` gates.

Family seeds are kept apart by rule (:data:`TUNING_FAMILY_SEEDS`): a calibration or tuning of a
method on the family uses family seeds 0-99 only, a gate or a study that judges a method uses
family seeds >= 100 only; :func:`check_family_seed` refuses an overlap either way.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..critics import registry
from ..errors import InputError
from ..model.tasks import TaskFamily, draw_tasks, with_options
from ..progress import Progress
from ..validation import check_nonnegative_int
from . import generalise_figures as gf
from .checks import TOLERANCES, case_statistics, within_tolerance
from .output import prepare_out_dir
from .run import run

__all__ = ["TASK_GATES", "FAMILY_COST_RATIO", "TUNING_FAMILY_SEEDS", "MethodChoice", "TaskOutcome", "check_family_seed",
           "parse_method", "wilson_interval", "run_family", "summarise", "report_lines", "write_outputs",
           "generalise", "parse_family_options", "command"]

FAMILY_COST_RATIO = 1.2
"""The cost gate of a task: learning may cost at most 20 % over the noise-free optimum."""

TASK_GATES = {"K1_median": TOLERANCES["K1_median"], "K1_p95": TOLERANCES["K1_p95"], "unstable": TOLERANCES["unstable"],
              "diverged": TOLERANCES["diverged"], "cost_ratio": FAMILY_COST_RATIO}
"""The gates of one task: :data:`toolkit.study.checks.TOLERANCES`'s gain and stability gates (not its
settle step and frozen suboptimality: a task's own transient is not judged), and the cost gate."""

TUNING_FAMILY_SEEDS = range(0, 100)
"""The family seeds a calibration or tuning may use; every other family seed is for judging only."""

WILSON_Z = 1.959963984540054
"""The standard normal's 97.5 % quantile: a two-sided 95 % interval."""


def check_family_seed(family_seed, purpose: str) -> int:
    """``family_seed`` for ``purpose`` (``"evaluate"`` or ``"tune"``), refused when it is on the other
    side of :data:`TUNING_FAMILY_SEEDS` (the way ``occ tune`` refuses the evaluation seeds 0-19)."""
    seed = check_nonnegative_int("family_seed", family_seed)
    tuning = seed in TUNING_FAMILY_SEEDS
    if purpose == "evaluate" and tuning:
        raise InputError(f"family_seed: a gate or study judges a method on family seeds >= {TUNING_FAMILY_SEEDS.stop}; "
                         f"{seed} is among the tuning family seeds {TUNING_FAMILY_SEEDS.start}-"
                         f"{TUNING_FAMILY_SEEDS.stop - 1}, which a calibration may have used")
    if purpose == "tune" and not tuning:
        raise InputError(f"family_seed: a calibration or tuning uses the family seeds {TUNING_FAMILY_SEEDS.start}-"
                         f"{TUNING_FAMILY_SEEDS.stop - 1}; {seed} is kept for judging")
    if purpose not in ("evaluate", "tune"):
        raise InputError(f"purpose: expected 'evaluate' or 'tune', got {purpose!r}")
    return seed


@dataclass(frozen=True)
class MethodChoice:
    """A method as the command names it: ``NAME[:KEY=VALUE,...]``; the key ``noise`` sets the run's
    exploration noise (43), the others the method's parameters."""

    label: str
    method: str
    params: dict = field(default_factory=dict)
    noise: float | None = None


def parse_method(text: str) -> MethodChoice:

    name, _, rest = str(text).partition(":")
    registry.resolve(name.strip())
    params, noise = {}, None
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        try:
            number = json.loads(value)
        except json.JSONDecodeError:
            number = None
        if not eq or not isinstance(number, (int, float)) or (key.strip() == "noise" and isinstance(number, bool)):
            raise InputError(f"--method {text!r}: expected NAME[:KEY=NUMBER|true|false,...], got the item {item!r}")
        if key.strip() == "noise":
            noise = float(number)
        else:
            params[key.strip()] = number
    return MethodChoice(label=str(text), method=name.strip(), params=params, noise=noise)


def wilson_interval(passed: int, total: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson's score interval for a binomial proportion (95 % with the default ``z``):

    .. math:: \\frac{\\hat p + z^2/2n \\pm z \\sqrt{\\hat p (1 - \\hat p)/n + z^2/4n^2}}{1 + z^2/n}

    It stays inside [0, 1] and keeps its coverage near 95 % for small n and for ``p`` near 0 or 1,
    where the normal approximation does not (Brown, Cai, DasGupta, Statist. Sci. 16 (2001) 101)."""
    total = check_nonnegative_int("total", total, minimum=1)
    passed = check_nonnegative_int("passed", passed)
    if passed > total:
        raise InputError(f"passed: expected at most total = {total}, got {passed}")
    p, n = passed / total, total
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    low = 0.0 if passed == 0 else max(0.0, centre - half)  # the ends exactly where the formula gives them
    return low, 1.0 if passed == total else min(1.0, centre + half)


@dataclass(frozen=True)
class TaskOutcome:
    """One method on one task: the task's parameters, the statistics of :func:`case_statistics`, the
    gates that failed (empty: the task passes) and the run's wall time."""

    method: str
    task: str
    index: int
    parameters: dict
    stats: dict
    failed: tuple
    wall_s: float

    @property
    def passed(self) -> bool:
        return not self.failed

    def row(self) -> dict:
        return {"method": self.method, "task": self.task, "index": self.index, "passed": self.passed,
                "failed": "+".join(self.failed), **self.parameters,
                **{k: self.stats[k] for k in ("K1_median", "K1_p95", "cost_ratio", "unstable", "unstable_all",
                                               "diverged", "subopt_p95", "settle")}, "wall_s": self.wall_s}


def run_family(tasks, choices, seeds: int = 1, progress=None) -> dict:
    """Every method of ``choices`` (:class:`MethodChoice`) on every task, ``seeds`` noise seeds each
    (``task.noise_seed + j``), in the fused ensemble without traces. Returns ``{label: [TaskOutcome]}``."""

    seeds = check_nonnegative_int("seeds", seeds, minimum=1)
    out = {c.label: [] for c in choices}
    for task in tasks:
        sc = task.scenario()  # one ground truth per task, shared by the methods (cached_ground_truth)
        for c in choices:
            res = run(sc, c.method, seeds=[task.noise_seed + j for j in range(seeds)], params=c.params, noise=c.noise,
                      traces=False, progress=progress)
            stats = case_statistics(res)
            checks = within_tolerance(stats, TASK_GATES)
            out[c.label].append(TaskOutcome(method=c.label, task=task.name, index=task.index,
                                            parameters=task.parameters(), stats=stats,
                                            failed=tuple(k for k, ok in checks.items() if not ok), wall_s=res.wall_s))
    return out


METRICS = ("K1_median", "K1_p95", "cost_ratio", "unstable_all")


def summarise(outcomes: list[TaskOutcome]) -> dict:
    """The pass fraction with its Wilson interval, each metric's median, 90th percentile and worst task,
    the failure classes (the gates that failed, counted per task) and the worst task by cost ratio."""
    total = len(outcomes)
    passed = sum(o.passed for o in outcomes)
    low, high = wilson_interval(passed, total)
    dist = {}
    for key in METRICS:
        values = np.array([o.stats[key] for o in outcomes], dtype=float)
        worst = int(np.argmax(values))
        dist[key] = {"median": float(np.median(values)), "p90": float(np.percentile(values, 90)),
                     "worst": float(values[worst]), "worst_task": outcomes[worst].task}
    classes: dict = {}
    for o in outcomes:
        for gate in o.failed:
            classes[gate] = classes.get(gate, 0) + 1
        if o.failed:
            kind = "+".join(o.failed)
            classes.setdefault("combinations", {})[kind] = classes.get("combinations", {}).get(kind, 0) + 1
    by_n = {}
    for n in sorted({o.parameters["n"] for o in outcomes}):
        sub = [o for o in outcomes if o.parameters["n"] == n]
        k = sum(o.passed for o in sub)
        by_n[f"n={n}"] = {"tasks": len(sub), "passed": k, "interval95": wilson_interval(k, len(sub)),
                          "cost_ratio_median": float(np.median([o.stats["cost_ratio"] for o in sub]))}
    worst = max(outcomes, key=lambda o: (o.stats["cost_ratio"] if np.isfinite(o.stats["cost_ratio"]) else np.inf))
    return {"tasks": total, "passed": passed, "pass_fraction": passed / total, "interval95": (low, high),
            "interval_method": "Wilson score", "metrics": dist, "failures": classes, "by_n": by_n,
            "worst_task": {"task": worst.task, "failed": list(worst.failed), "parameters": worst.parameters,
                           **{k: worst.stats[k] for k in METRICS}},
            "wall_s": float(sum(o.wall_s for o in outcomes))}


def _pct(v: float) -> str:
    return f"{100 * v:.3g} %"


def report_lines(label: str, s: dict) -> list[str]:
    """The summary of one method as the command prints it."""
    low, high = s["interval95"]
    lines = [f"{label}: {s['passed']} / {s['tasks']} tasks pass ({_pct(s['pass_fraction'])}; 95 % Wilson interval "
             f"{_pct(low)}-{_pct(high)}); median cost ratio {s['metrics']['cost_ratio']['median']:.4g}"]
    for key, part in s["by_n"].items():
        lo, hi = part["interval95"]
        lines.append(f"  {key}: {part['passed']} / {part['tasks']} ({_pct(lo)}-{_pct(hi)}), median cost ratio "
                     f"{part['cost_ratio_median']:.4g}")
    for key, d in s["metrics"].items():
        fmt = _pct if key.startswith("K1") else (lambda v: f"{v:.4g}")
        lines.append(f"  {key:<13} median {fmt(d['median'])}, p90 {fmt(d['p90'])}, worst {fmt(d['worst'])} "
                     f"({d['worst_task']})")
    fails = {k: v for k, v in s["failures"].items() if k != "combinations"}
    lines.append("  failures by gate: " + (", ".join(f"{k} {v}" for k, v in sorted(fails.items())) or "none"))
    w = s["worst_task"]
    lines.append(f"  worst task {w['task']}: cost ratio {w['cost_ratio']:.4g}, K1 median {_pct(w['K1_median'])}, "
                 f"K1 p95 {_pct(w['K1_p95'])}, unstable steps {w['unstable_all']}, failed {w['failed'] or 'none'}")
    return lines


def write_outputs(out, outcomes: dict, summaries: dict, settings: dict) -> list:
    """``tasks.csv`` (one row per method and task) and ``summary.json``; returns their paths."""

    rows = [o.row() for label in outcomes for o in outcomes[label]]
    path_csv = out / "tasks.csv"
    with path_csv.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    path_json = out / "summary.json"
    path_json.write_text(json.dumps({"settings": settings, "gates": TASK_GATES, "methods": summaries}, indent=2,
                                    default=_jsonable))
    return [path_csv, path_json]


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, range):
        return [v.start, v.stop]
    return str(v)


def generalise(tasks: int, family_seed: int, methods, seeds: int = 1, out=None, family=None, figures: bool = True,
               regret_seeds: int = 50, regret_task: int = 0, show_progress: bool = True, stream=None) -> dict:
    """The command: draw the tasks, run every method, print the summaries, write the outputs and the figures."""


    stream = sys.stdout if stream is None else stream
    family = TaskFamily() if family is None else family
    family_seed = check_nonnegative_int("--family-seed", family_seed)
    tasks = check_nonnegative_int("--tasks", tasks, minimum=1)
    seeds = check_nonnegative_int("--seeds", seeds, minimum=1)
    choices = [m if isinstance(m, MethodChoice) else parse_method(m) for m in (methods or ["critic"])]
    if len({c.label for c in choices}) != len(choices):
        raise InputError(f"--method: expected each method once, got {[c.label for c in choices]}")
    start = time.perf_counter()
    drawn = draw_tasks(family, family_seed, tasks)
    bar = Progress(tasks * len(choices) * seeds * family.steps, label=f"generalise {tasks} tasks",
                   enabled=show_progress)
    try:
        outcomes = run_family(drawn, choices, seeds=seeds, progress=bar)
    finally:
        bar.close()
    summaries = {label: summarise(o) for label, o in outcomes.items()}
    for label, s in summaries.items():
        for line in report_lines(label, s):
            print(line, file=stream)
    written = []
    if out is not None:

        out = prepare_out_dir(out)
        settings = {"tasks": tasks, "family_seed": family_seed, "seeds": seeds, "methods": [c.label for c in choices],
                    "family": family}
        written += write_outputs(out, outcomes, summaries, settings)
        if figures:
            written.append(gf.pass_fail(outcomes, out / "pass_fail.png"))
            written.append(gf.cost_ratio_cdf(outcomes, out / "cost_ratio_cdf.png", FAMILY_COST_RATIO))
            task = drawn[min(check_nonnegative_int("--regret-task", regret_task), tasks - 1)]
            curves = gf.regret_curves(task, choices, check_nonnegative_int("--regret-seeds", regret_seeds, minimum=1),
                                      show_progress=show_progress)
            written.append(gf.regret(curves, task.name, out / "regret.png"))
    wall = time.perf_counter() - start
    print(f"{tasks} tasks x {len(choices)} methods x {seeds} seeds in {wall:.1f} s"
          + (f"; wrote {', '.join(p.name for p in written)} to {out}" if written else ""), file=stream)
    return {"summaries": summaries, "outcomes": outcomes, "written": written, "wall_s": wall}


def parse_family_options(items) -> dict:
    """``NAME=VALUE`` items (JSON values) as :class:`toolkit.model.tasks.TaskFamily` parameters."""
    options = {}
    for item in items:
        name, eq, text = str(item).partition("=")
        if not eq:
            raise InputError(f"--family-option: expected NAME=VALUE, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            raise InputError(f"--family-option {name}: expected a JSON value, got {text!r}") from None
        options[name.strip()] = tuple(value) if isinstance(value, list) else value
    return options


def command(args) -> dict:
    """``occ bench generalise`` from its parsed arguments."""

    return generalise(args.tasks, args.family_seed, args.method, seeds=args.seeds, out=args.out,
                      family=with_options(**parse_family_options(args.family_option)), figures=not args.no_figures,
                      regret_seeds=args.regret_seeds, regret_task=args.regret_task, show_progress=not args.no_progress)
