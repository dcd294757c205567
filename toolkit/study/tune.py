"""``occ tune``: one tuning protocol for every learning method (Optuna, a seeded multi-objective TPE).

The protocol, the same for every method:

* the search space is every free parameter of the method (:data:`toolkit.critics.registry.MethodSpec.search`,
  the exploration noise (43) included), each a range with a linear or a log scale;
* every trial runs the method on the tuning seeds (default 1000-1009, disjoint from the evaluation
  seeds 0-19 of ``verify``, ``compare`` and ``reproduce``) and scores it by two objectives, both
  minimised (:func:`objectives`):

  1. ``K1``: the median over seeds of the per-seed median K1 relative error after the warm-up,
     plus a penalty of 10 x the fraction of unstable frozen closed loops after the warm-up and of 1 per
     seed whose watchdog fell back to the initial gain;
  2. ``cost_ratio``: the median over seeds of the realised cost (44) over the noise-free optimum
     ``cost_opt``: what learning costs the user.

  A trial with a diverged seed scores :data:`DIVERGED` on both.
* the same budget of trials for each method (``--trials``, default 100); the sampler is TPE
  (``optuna.samplers.TPESampler``, multivariate, its first trials random), seeded;
* trials are asked in batches of ``--batch`` (default 8) and evaluated in parallel (``--workers``
  local processes or a Dask scheduler), then told in trial order. Trial ``i`` belongs to batch
  ``i // batch``; its parameters are asked by a sampler seeded by ``(seed, i)`` from the trials told
  before its batch only, in a study held in memory, and a trial is written to ``DIR/study.db`` (SQLite)
  in one write, parameters, objectives and attributes together. So the study is a function of its
  settings only: the same command gives the same trials with any number of workers, and a study
  interrupted at any point (a trial is whole or absent) resumes to the uninterrupted result.
* the chosen trial (``best.json``): among the Pareto-optimal trials, the one with the smallest
  ``K1`` objective whose ``cost_ratio`` is at most ``--max-cost-ratio`` (default: no limit). The
  method's defaults in the registry come from these records (``benchmarks/tuning/``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..critics import registry
from ..errors import InputError
from ..model.scenarios import SCENARIOS, build_scenario
from ..validation import parse_number
from ..shutdown import worker_start
from .figures import tuning_pareto
from .output import atomic_write_text, prepare_out_dir
from .pareto import DIVERGED, dominated, nondominated, nondominated_mask, valid
from .run import run

__all__ = ["TuneConfig", "DIVERGED", "UNSTABLE_PENALTY", "FALLBACK_PENALTY", "objectives", "evaluate", "tune",
           "valid", "dominated", "nondominated_mask", "nondominated", "pareto_front", "choose"]

UNSTABLE_PENALTY = 10.0
"""Added to the K1 objective per unit fraction of unstable frozen closed loops after the warm-up."""

FALLBACK_PENALTY = 1.0
"""Added to the K1 objective per unit fraction of seeds whose watchdog fell back to the initial gain."""

OBJECTIVES = ("K1", "cost_ratio")

BYTES_PER_SEED = 4096
"""An upper estimate of what one tuning seed holds in a trial: its metrics and diagnostics records and its
entry in the study's stored settings."""

STUDY_FILES = ("study.db", "study.db-journal", "study.db-wal", "study.db-shm", "trials.csv", "pareto.csv",
               "best.json", "pareto.png")
"""What ``occ tune`` writes into its folder (its ownership marker lists them)."""


@dataclass(frozen=True)
class TuneConfig:
    """The settings of one tuning study (stored in the study; a resumed study must have the same).

    Build it with ``toolkit.study.tune.make_config``, which checks every field.

    Parameters
    ----------
    method : str
        The method tuned (one that learns).
    scenario : str
        The scenario it is tuned on.
    trials : int
        The number of trials of the study.
    seeds : tuple of int
        The tuning seeds, disjoint from the evaluation seeds 0-19.
    seed : int
        The sampler's seed.
    batch : int
        Trials asked of the sampler at once (evaluated in parallel).
    space : dict
        ``name -> (low, high, log)``: the search space (every free parameter, the noise included).
    steps : int or None, optional
        A shorter run than the scenario's (None: its own).

    Examples
    --------
    >>> from toolkit.study.tune import make_config
    >>> config = make_config("lstdq", "paper", trials=2, seeds=(1000, 1001), batch=2, steps=50)
    >>> config.name, "forgetting" in config.space
    ('lstdq@paper', True)
    """

    method: str
    scenario: str
    trials: int
    seeds: tuple
    seed: int
    batch: int
    space: dict
    steps: int | None = None

    @property
    def name(self) -> str:
        return f"{self.method}@{self.scenario}"


def _check_space(method: str, space: dict) -> dict:
    spec = registry.spec(method)
    if not spec.learns:
        raise InputError(f"method: {method!r} learns nothing to tune; expected one of "
                         f"{[n for n, s in registry.METHODS.items() if s.learns]}")
    if not space:
        raise InputError(f"method {method!r}: no search space is declared (registry.METHODS[...].search)")
    out = {}
    for name, rng in space.items():
        if name != "noise" and name not in spec.parameters:
            raise InputError(f"range {name}: not a parameter of the method {method!r}; expected some of "
                             f"{sorted(spec.parameters | {'noise'})}")
        try:
            low, high, log = float(rng[0]), float(rng[1]), bool(rng[2])
        except (TypeError, ValueError, IndexError):
            raise InputError(f"range {name}: expected (low, high, log), got {rng!r}") from None
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise InputError(f"range {name}: expected finite low < high, got [{low}, {high}]")
        if log and low <= 0:
            raise InputError(f"range {name}: a log scale needs low > 0, got {low}")
        domain = spec.domains.get(name)
        if domain is not None and not (domain[0] <= low and high <= domain[1]):
            raise InputError(f"range {name}: [{low}, {high}] is outside the parameter's domain "
                             f"[{domain[0]}, {domain[1]}]")
        out[name] = (low, high, log)
    return out


def parse_range(text: str) -> tuple[str, tuple]:
    """``NAME=LOW:HIGH[:log]`` (``--range``) as ``(name, (low, high, log))``."""
    name, sep, rest = text.partition("=")
    parts = rest.split(":")
    if not sep or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] not in ("log", "lin")):
        raise InputError(f"--range: expected NAME=LOW:HIGH[:log|lin], got {text!r}")
    low, high = (parse_number(f"--range {name}: LOW:HIGH", v) for v in parts[:2])
    return name.strip(), (low, high, len(parts) == 3 and parts[2] == "log")


def make_config(method: str, scenario: str, trials: int = 100, seeds=range(1000, 1010), seed: int = 0,
                batch: int = 8, ranges: dict | None = None, steps: int | None = None) -> TuneConfig:
    """A checked :class:`TuneConfig` (``ranges`` override the method's declared search space)."""
    method = registry.resolve(method)
    if scenario not in SCENARIOS:
        raise InputError(f"scenario: expected one of {list(SCENARIOS)}, got {scenario!r}")
    if not (isinstance(trials, int) and trials >= 1):
        raise InputError(f"trials: expected an integer >= 1, got {trials!r}")
    if not (isinstance(batch, int) and batch >= 1):
        raise InputError(f"batch: expected an integer >= 1, got {batch!r}")
    seeds = tuple(int(s) for s in seeds)
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise InputError(f"seeds: expected distinct non-negative seeds, got {list(seeds)}")
    if set(seeds) & set(range(20)):
        raise InputError(f"seeds: the tuning seeds must be disjoint from the evaluation seeds 0-19, got "
                         f"{sorted(set(seeds) & set(range(20)))}")
    space = dict(registry.spec(method).search)
    space.update(ranges or {})
    build_scenario(scenario, steps=steps)  # bad steps fail here
    return TuneConfig(method=method, scenario=scenario, trials=trials, seeds=seeds, seed=int(seed), batch=batch,
                      space=_check_space(method, space), steps=steps)


def objectives(metrics: list[dict], diagnostics: list[dict], steps_after: int) -> tuple[tuple[float, float], dict]:
    """The two objectives of one trial from its per-seed metrics and diagnostics, and what they came from."""
    if any(m["diverged_step"] is not None for m in metrics):
        return (DIVERGED, DIVERGED), {"diverged_seeds": sum(m["diverged_step"] is not None for m in metrics)}
    k1 = float(np.median([m["K1_relerr_median"] for m in metrics]))
    cost = float(np.median([m["cost_ratio"] for m in metrics]))
    unstable = sum(m["unstable_steps_after_warmup"] for m in metrics) / max(1, steps_after * len(metrics))
    fell_back = sum(d.get("watchdog_step") is not None for d in diagnostics) / len(metrics)
    if not (math.isfinite(k1) and math.isfinite(cost)):
        return (DIVERGED, DIVERGED), {"non_finite": True}
    value = k1 + UNSTABLE_PENALTY * unstable + FALLBACK_PENALTY * fell_back
    return (value, cost), {"K1_relerr_median": k1, "cost_ratio_median": cost, "unstable_fraction": unstable,
                           "fallback_fraction": fell_back,
                           "K1_relerr_p95_worst": float(max(m["K1_relerr_p95"] for m in metrics))}


def _split(params: dict) -> tuple[dict, float | None]:
    params = dict(params)
    return params, params.pop("noise", None)


def evaluate(config: dict, params: dict) -> tuple[tuple[float, float], dict]:
    """One trial (picklable: a worker process or a Dask worker runs it): the method with ``params`` on
    the tuning seeds, one thread."""
    cfg = TuneConfig(**{**config, "seeds": tuple(config["seeds"])})
    sc = build_scenario(cfg.scenario, steps=cfg.steps)
    method_params, noise = _split(params)
    res = run(sc, cfg.method, seeds=cfg.seeds, params=method_params, noise=noise, traces=False, threads=1)
    steps_after = max(0, sc.steps - sc.spec.warmup)
    return objectives(res.metrics, res.diagnostics, steps_after)


def _optuna():
    import optuna  # lazy: 0.7 s to import, and only `occ tune` needs it

    return optuna


def _distributions(space: dict):
    FloatDistribution = _optuna().distributions.FloatDistribution
    return {name: FloatDistribution(low, high, log=log) for name, (low, high, log) in space.items()}


def _storage(out: Path) -> str:
    return f"sqlite:///{out / 'study.db'}"


def _open_study(config: TuneConfig, out: Path, sampler=None):
    optuna = _optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=config.name, storage=_storage(out), directions=["minimize", "minimize"],
                                sampler=sampler, load_if_exists=True)
    stored = study.user_attrs.get("config")
    mine = json.loads(json.dumps(asdict(config)))
    if stored is None:
        study.set_user_attr("config", mine)
    elif {k: v for k, v in stored.items() if k != "trials"} != {k: v for k, v in mine.items() if k != "trials"}:
        diff = sorted(k for k in mine if stored.get(k) != mine[k] and k != "trials")
        raise InputError(f"--out: {out} holds a study of {config.name} with other settings ({', '.join(diff)}); "
                         "use another folder or the same settings")
    return study


def _sampler(config: TuneConfig, number: int):
    """The sampler that asks trial ``number``: seeded by the study's seed and the number, so what it asks
    depends on the finished trials only (TPE ignores running ones), not on when the process started."""
    return _optuna().samplers.TPESampler(seed=config.seed * 1_000_003 + number, multivariate=True,
                                      n_startup_trials=min(10, config.trials))


def _complete(study) -> list:
    """The study's complete trials in the order they were told (trials left running by an older version
    of this loop are not part of the history)."""
    complete = _optuna().trial.TrialState.COMPLETE
    trials = sorted((t for t in study.get_trials(deepcopy=True) if t.state == complete),
                    key=lambda t: t.number)
    for i, t in enumerate(trials):  # numbered in the order told, whatever a left-over trial took
        t.number = i
    return trials


def _ask_batch(config: TuneConfig, dists: dict, history: list, first: int, size: int) -> list[dict]:
    """The parameters of trials ``first .. first+size-1`` (one batch): each asked by the sampler seeded by
    its number, from the trials told before the batch (``history``), in a study held in memory. They are a
    function of the settings and of the history only, so a batch interrupted at any point is asked again
    to the same parameters."""
    memory = _optuna().create_study(directions=["minimize", "minimize"])
    memory.add_trials(history)
    params = []
    for number in range(first, first + size):
        memory.sampler = _sampler(config, number)
        params.append(memory.ask(dists).params)
    return params


def _runner(workers: int | None, scheduler: str | None):
    """A function mapping a list of parameter dicts to their results, in order, and a closer."""
    if scheduler is not None:
        from distributed import Client  # lazy: Dask is an optional dependency (the `dask` extra)

        client = Client(scheduler, timeout=10)
        return (lambda cfg, ps: client.gather([client.submit(evaluate, cfg, p, pure=False) for p in ps])), client.close
    if workers is None or workers <= 1:
        return (lambda cfg, ps: [evaluate(cfg, p) for p in ps]), (lambda: None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=worker_start,
                               initargs=(os.getpid(),))  # the workers end with this process, even by SIGKILL
    return (lambda cfg, ps: list(pool.map(evaluate, [cfg] * len(ps), ps))), (lambda: pool.shutdown(cancel_futures=True))


def tune(config: TuneConfig, out, workers: int | None = None, scheduler: str | None = None,
         max_cost_ratio: float = math.inf, progress=None) -> dict:
    """Run (or resume) the study of ``config`` into ``out``.

    Writes ``trials.csv``, ``pareto.csv``, ``best.json`` and ``pareto.png``. Every trial runs the
    method on the tuning seeds and is scored on two objectives (the K1 error and the cost ratio);
    the chosen trial is the Pareto trial with the smallest K1 objective whose cost ratio is at most
    ``max_cost_ratio``.

    Parameters
    ----------
    config : TuneConfig
        The study's settings.
    out : str or Path
        The study's directory (a resumed study reads its trials from there).
    workers : int, optional
        Local processes evaluating trials (default: one per core).
    scheduler : str, optional
        The address of a Dask scheduler to evaluate on instead.
    max_cost_ratio : float, optional
        The largest cost ratio a chosen trial may have (no limit by default).
    progress : Progress, optional
        A progress bar advanced per trial.

    Returns
    -------
    dict
        The record of ``best.json``: the study, its config, the rule, the chosen trial (``best``), the
        number of trials and of Pareto trials, and the wall time.

    Raises
    ------
    InputError
        If ``max_cost_ratio`` is not positive, ``out`` may not be written, or the stored study has
        other settings.

    Examples
    --------
    >>> import tempfile
    >>> from toolkit import tune
    >>> from toolkit.study.tune import make_config
    >>> config = make_config("lstdq", "paper", trials=2, seeds=(1000, 1001), batch=2, steps=50)
    >>> record = tune(config, tempfile.mkdtemp(), workers=1)
    >>> record["trials_complete"], sorted(record["best"]["params"]) == sorted(config.space)
    (2, True)
    """
    optuna = _optuna()
    if not (max_cost_ratio > 0):
        raise InputError(f"--max-cost-ratio: expected a number > 0, got {max_cost_ratio}")
    out = prepare_out_dir(out, "tune", STUDY_FILES)
    start = time.perf_counter()
    cfg = json.loads(json.dumps(asdict(config)))
    dists = _distributions(config.space)
    evaluate_all, close = _runner(workers, scheduler)
    evaluated = 0
    try:
        study = _open_study(config, out)
        while True:
            done = _complete(study)
            if len(done) >= config.trials:
                break
            first = len(done) // config.batch * config.batch  # the batch of the next trial
            params = _ask_batch(config, dists, done[:first], first, min(config.batch, config.trials - first))
            todo = params[len(done) - first:]  # those of the batch not yet told (all, unless interrupted)
            for p, (values, attrs) in zip(todo, evaluate_all(cfg, todo)):
                # one write per trial (its parameters, objectives and attributes together): an interruption
                # leaves a trial whole or absent, never with part of its parameters
                study.add_trial(optuna.trial.create_trial(params=p, distributions=dists, values=list(values),
                                                          user_attrs=attrs))
            evaluated += len(todo)
            if progress is not None:
                progress.advance(len(todo))
    finally:
        close()
    trials = _complete(study)
    front = pareto_front(trials)
    best = choose(front, max_cost_ratio)
    wall = time.perf_counter() - start
    _write_trials(out / "trials.csv", trials, config)
    _write_trials(out / "pareto.csv", front, config)
    record = {"study": config.name, "config": cfg, "objectives": list(OBJECTIVES),
              "rule": "the Pareto trial with the smallest K1 objective whose cost_ratio <= max_cost_ratio",
              "max_cost_ratio": None if math.isinf(max_cost_ratio) else max_cost_ratio,
              "best": None if best is None else {"number": best.number, "params": best.params,
                                                 "values": list(best.values), **best.user_attrs},
              "trials_complete": len(trials), "pareto_size": len(front), "evaluated_now": evaluated,
              "wall_s": round(wall, 2), "optuna": optuna.__version__}
    atomic_write_text(out / "best.json", json.dumps(record, indent=2) + "\n")
    try:
        tuning_pareto({config.method: ([t.values for t in trials], [t.values for t in front])}, out / "pareto.png",
                      title=f"{config.name}: {len(trials)} trials")
    except ImportError:  # pragma: no cover - matplotlib is a dependency
        pass
    return record


def pareto_front(trials) -> list:
    """The trials no other trial dominates (both objectives no worse, one better), in trial order."""
    mask = nondominated_mask([t.values for t in trials])
    return [t for t, keep in zip(trials, mask) if keep]


def choose(front: list, max_cost_ratio: float = math.inf):
    """The chosen trial: the smallest K1 objective among the front's trials with ``cost_ratio <= max_cost_ratio``."""
    ok = [t for t in front if t.values[1] <= max_cost_ratio]
    return min(ok, key=lambda t: (t.values[0], t.values[1], t.number)) if ok else None


def _write_trials(path: Path, trials, config: TuneConfig) -> None:
    names = list(config.space)
    extra = ["K1_relerr_median", "cost_ratio_median", "K1_relerr_p95_worst", "unstable_fraction", "fallback_fraction"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["number", *OBJECTIVES, *names, *extra])
        for t in trials:
            w.writerow([t.number, *(repr(float(v)) for v in t.values), *(repr(float(t.params[n])) for n in names),
                        *(repr(t.user_attrs[k]) if k in t.user_attrs else "" for k in extra)])


def read_records(folder) -> dict:
    """``{method@scenario: (trials, front, best)}`` from the tuning folders under ``folder`` (a path or an
    ``importlib.resources`` folder; each study with a ``best.json``, ``trials.csv`` and ``pareto.csv``),
    the tables as lists of dict rows, in the order of the folders' names."""
    folder = Path(folder) if isinstance(folder, str) else folder
    out = {}
    for sub in sorted(folder.iterdir(), key=lambda entry: entry.name):
        if not (sub / "best.json").is_file():
            continue
        rec = json.loads((sub / "best.json").read_text())
        rows = [list(csv.DictReader(io.StringIO((sub / f).read_text()))) for f in ("trials.csv", "pareto.csv")]
        out[rec["config"]["method"] + "@" + rec["config"]["scenario"]] = (*rows, rec)
    return out
