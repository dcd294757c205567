"""The subcommands of ``occ``: each reads its parsed arguments, runs the study and prints or writes what it
found. Imported by :mod:`toolkit.cli` when a command runs (not for ``--help``/``--version``: NumPy and Numba
take 1 s)."""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace
from pathlib import Path

from .critics import registry
from .critics.registry import NAMES
from .errors import DivergenceError, InputError
from .jit import interpreted
from .model.scenarios import SCENARIOS, build_scenario
from .progress import Progress
from .robot.cli_args import from_args
from .study.certify import certify_files
from .study.compare import compare, markdown_table
from .study.generalise import command as generalise
from .study.precompile import precompile
from .study.output import ResultSet, _json_safe, prepare_out_dir, summary, write_inner_log, write_summary, write_trace
from .study.run import run
from .study.sweep import connect, run_sweep
from .study.sweep_config import load_config
from .study.tune import BYTES_PER_SEED, make_config, parse_range, tune
from .study.verify import CASES, load_cases, table, verify
from .validation import check_memory, check_nonnegative_int, check_positive

__all__ = ["COMMANDS"]


def _method_params(args) -> dict:
    """``--forgetting``, ``--rho0``, ``--rho1`` and each ``--param NAME=VALUE`` (a JSON value)."""
    params = {}
    for name in ("forgetting", "rho0", "rho1"):
        value = getattr(args, name, None)
        if value is not None:
            params[name] = value
    for item in args.param:
        if "=" not in item:
            raise InputError(f"--param: expected NAME=VALUE, got {item!r}")
        name, text = item.split("=", 1)
        if name.strip() == "noise":
            raise InputError("--param noise: the exploration noise (43) is a setting of the run: use --noise")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            raise InputError(f"--param {name}: expected a number, true/false or a JSON matrix, got {text!r}") from None
        if isinstance(value, (str, dict)) or value is None:
            raise InputError(f"--param {name}: expected a number, true/false or a JSON matrix, got {text!r}")
        params[name.strip()] = value
    return params


def _simulate(args) -> int:
    method = registry.resolve(args.method)
    check_nonnegative_int("--seed", args.seed)
    robot, options, x0, p0 = None, None, args.x0, args.p0
    if args.robot is not None:
        robot, options, x0, p0 = from_args(args)
    scenario = build_scenario(args.scenario, steps=args.steps, env_file=args.env_file, S1=args.S1, R1=args.R1,
                              warmup=args.warmup, x0=x0, p0=p0, U=args.U, G=args.G,
                              sample_time=args.sample_time, retrigger=args.retrigger)
    if options is not None:
        options.validated(scenario.spec.sample_time, robot)  # bad robot options fail before any work
    params = _method_params(args)
    if {"rho0", "rho1"} & set(params) - registry.spec(method).parameters:
        raise InputError(f"--rho0/--rho1: not parameters of the method {method!r}")
    out = Path(args.out)
    result_set = ResultSet(out, "summary.json", "simulate")
    about = {"method": method, "scenario": scenario.spec.name, "seed": args.seed, "steps": scenario.steps}
    tmp = result_set.begin(about)
    if interpreted() and not args.no_progress:
        print(f"occ: {scenario.steps} steps, the kernels interpreted (no compile; --engine compiled compiles them)",
              file=sys.stderr)
    try:
        bar = Progress(2 * scenario.steps, label=f"{method} on {scenario.spec.name}" +
                       (f" with {robot.name}" if robot else ""), enabled=not args.no_progress)
        try:
            result = run(scenario, method, seeds=(args.seed,), params=params, noise=args.noise, progress=bar,
                         robot=robot, robot_options=options)
        finally:
            bar.close()
        data = summary(result, scenario)
        write_trace(tmp / "trace.csv", result, scenario)
        if options is not None and options.inner_log:
            write_inner_log(tmp / "inner.csv", result)
        write_summary(tmp / "summary.json", data)
        result_set.commit()
    except DivergenceError as exc:
        result_set.fail("diverged", **about, diverged_step=exc.step, state_size=exc.state_size, reason=exc.reason)
        raise
    except InputError as exc:
        result_set.fail("failed", **about, reason=str(exc))
        raise
    except BaseException as exc:  # an internal error or an interrupt (Ctrl-C, SIGTERM): never the old set
        result_set.fail("interrupted" if isinstance(exc, (KeyboardInterrupt, SystemExit)) else "failed", **about,
                        reason=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        result_set.discard()
    keys = ("K1_relerr_median", "K1_relerr_p95", "settle_step", "frozen_subopt_p95", "unstable_steps", "cost",
            "cost_opt", "cost_ratio", "wall_s") + (("tracking_rms_m", "tracking_max_m", "torque_peak_Nm") if robot else ())
    print(f"{method} on {scenario.spec.name}, seed {args.seed}: " +
          ", ".join(f"{k}={_fmt(data[k])}" for k in keys))
    cert = data["certificate"]
    print(f"certificate of the applied gains: {'certified' if cert['certified'] else 'NOT certified'}, "
          f"|Phi(k, j)| <= {_fmt(cert['constant'])} * {_fmt(cert['rate'])}^(k-j); frozen check: "
          f"{cert['frozen_unstable_steps']} unstable steps")
    print(f"wrote {out / 'trace.csv'} and {out / 'summary.json'}")
    return 0


def _compare(args) -> int:
    seeds = range(check_nonnegative_int("--seeds", args.seeds, minimum=1))
    methods = None if args.method is None else [registry.resolve(m) for m in args.method]
    for scenario in args.scenario or list(SCENARIOS):
        print(f"\n{scenario} scenario, seeds 0-{len(seeds) - 1}, S1 = 1, R1 = 0.2, each method's defaults\n")
        print(markdown_table(compare(scenario, seeds, methods)), flush=True)
    return 0


def _reproduce(args) -> int:
    from .study.reproduce import reproduce  # Pinocchio: only the robot's part of the report needs it

    report = reproduce(args.out, show_progress=not args.no_progress)
    for c in report["checks"]:
        print(f"{'PASS' if c['passed'] else 'FAIL' if c.get('gating', True) else 'FAIL (reported, not gating)'}: "
              f"{c['check']}")
    print(f"wrote {len(report['figures'])} figures, report.md and report.json to {args.out} "
          f"in {report['wall_s']:.1f} s")
    return 0 if all(c["passed"] or not c.get("gating", True) for c in report["checks"]) else 1


def _verify(args) -> int:
    cases = load_cases(args.case_file) if args.case_file else dict(CASES)
    names = args.case or ["all"]
    if "all" in names:
        chosen = list(cases.values())
    else:
        unknown = [n for n in names if n not in cases]
        if unknown:
            raise InputError(f"--case: unknown cases {unknown}; expected all or some of {sorted(cases)}")
        chosen = [cases[n] for n in names]
    params = _method_params(args)
    seeds = None if args.seeds is None else check_nonnegative_int("--seeds", args.seeds, minimum=1)
    chosen = [replace(c, method=args.method or c.method, seeds=c.seeds if seeds is None else seeds,
                      params={**c.params, **params}) for c in chosen]
    workers = (os.cpu_count() or 1) if args.workers is None else check_nonnegative_int("--workers", args.workers, minimum=1)
    rows = verify(chosen, workers=workers)
    print(table(rows))
    failed = [r["case"] for r in rows if not r["passed"]]
    print(f"{len(rows) - len(failed)} of {len(rows)} cases within tolerance" + (f"; failed: {failed}" if failed else ""))
    return 1 if failed else 0


def _sweep(args) -> int:
    config = load_config(args.config)  # every cell checked before any work
    workers = None if args.workers is None else check_nonnegative_int("--workers", args.workers, minimum=1)
    check_positive("--scheduler-timeout", args.scheduler_timeout)
    client = connect(args.scheduler, timeout=args.scheduler_timeout) if args.scheduler is not None else None
    out = prepare_out_dir(args.out)
    try:
        info = run_sweep(config, out, workers=workers, show_progress=not args.no_progress,
                         figures=not args.no_figures, client=client)
    finally:
        if client is not None:
            client.close()
    print(f"{info['cells']} cells x {info['seeds']} seeds: {info['rows']} rows ({info['rows_reused']} reused, "
          f"{info['chunks_run']} chunks run on {info['where']}) in {info['wall_s']:.1f} s")
    for note in info["notes"]:
        print(f"occ: note: {note}", file=sys.stderr)
    print(f"wrote {out / 'metrics.csv'}, {out / 'sweep.json'} and {len(info['figures'])} figures in {out / 'figures'}")
    if info["diverged"]:
        first = info["diverged"][0]
        print(f"occ: {len(info['diverged'])} seeds diverged (their state became non-finite or exceeded 1e100; "
              f"metrics empty, diverged_step gives the step), e.g. cell {first['cell']} seed {first['seed']} at step "
              f"{first['step']}", file=sys.stderr)
    return 0


def _seed_list(text: str) -> list[int]:
    try:
        if "-" in text:
            a, b = (int(v) for v in text.split("-", 1))
            if b < a:
                raise ValueError
        else:
            seeds = [int(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--seeds: expected A-B (A <= B) or a,b,c of integers, got {text!r}") from None
    if "-" not in text:
        return seeds
    check_memory("--seeds", f"{text} ({b - a + 1} seeds)", (b - a + 1) * BYTES_PER_SEED)
    return list(range(a, b + 1))


def _tune(args) -> int:
    ranges = dict(parse_range(r) for r in args.range)
    config = make_config(args.method, args.scenario, trials=args.trials, seeds=_seed_list(args.seeds), seed=args.seed,
                         batch=args.batch, ranges=ranges, steps=args.steps)
    workers = None if args.workers is None else check_nonnegative_int("--workers", args.workers, minimum=1)
    bar = Progress(config.trials, label=f"tune {config.name}", enabled=not args.no_progress)
    try:
        rec = tune(config, args.out, workers=workers, scheduler=args.scheduler, max_cost_ratio=args.max_cost_ratio,
                   progress=bar)
    finally:
        bar.close()
    best = rec["best"]
    print(f"{config.name}: {rec['trials_complete']} trials ({rec['evaluated_now']} run now) in {rec['wall_s']:.1f} s; "
          f"Pareto front {rec['pareto_size']} trials")
    if best is None:
        print("occ: no Pareto trial meets --max-cost-ratio", file=sys.stderr)
        return 1
    print(f"best trial {best['number']}: K1 objective {best['values'][0]:.4g}, cost ratio {best['values'][1]:.4g}, "
          "params " + ", ".join(f"{k}={v:.4g}" for k, v in best["params"].items()))
    print(f"wrote {args.out}/trials.csv, pareto.csv, best.json, pareto.png (study: {args.out}/study.db)")
    return 0


def _bench(args) -> int:
    from .study import bench  # Pinocchio: the robot benchmark's

    steps = None if args.steps is None else check_nonnegative_int("--steps", args.steps, minimum=1)
    if args.which == "core":
        bench.bench_core()
    elif args.which == "robot":
        bench.bench_robot(robot=args.robot)
    elif args.which == "ensemble":
        batch = None if args.batch is None else check_nonnegative_int("--batch", args.batch, minimum=1)
        if args.method and len(args.method) > 1:
            raise InputError(f"--method: ensemble measures one method, got {args.method}")
        method = args.method[0] if args.method else "critic"
        if method not in NAMES:
            raise InputError(f"--method: expected one of {list(NAMES)}, got {method!r}")
        bench.bench_ensemble(batch=batch, steps=steps or 26000, method=method)
    elif args.which == "generalise":
        generalise(args)
    elif args.which == "dimension":
        bench.bench_dimension(steps=steps)
    else:
        bench.bench_longrun(steps=steps or 1_000_000)
    return 0


def _certify(args) -> int:
    """``occ certify``: print the certificate (and write ``DIR/certificate.json``); 0 certified, 1 not."""
    window = None if args.window is None else check_nonnegative_int("--window", args.window, minimum=1)
    period = None if args.period is None else check_nonnegative_int("--period", args.period, minimum=1)
    cert = certify_files(args.env_file, args.gains, U=args.U, G=args.G, window=window, period=period)
    print(f"{cert.steps} steps, n = {cert.n}: {cert.summary_line()}")
    if cert.monodromy is not None:
        m = cert.monodromy
        print(f"monodromy over {m.period} steps: spectral radius {m.spectral_radius:.6g} (rate {m.rate:.6g} per step)"
              + ("" if m.periodic else "; the schedule does not repeat with this period: first period only"))
    if args.out is not None:
        out = prepare_out_dir(args.out)
        write_summary(out / "certificate.json", _json_safe(cert.as_dict()))
        print(f"wrote {out / 'certificate.json'}")
    return 0 if cert.certified else 1


def _compile(args) -> int:
    """``occ compile``: every driver of the methods, ``--workers`` processes at once (default: the cores)."""
    workers = (os.cpu_count() or 1) if args.workers is None else check_nonnegative_int("--workers", args.workers, minimum=1)
    precompile(args.method, workers=workers)
    return 0


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


COMMANDS = {"simulate": _simulate, "compare": _compare, "reproduce": _reproduce, "verify": _verify,
            "sweep": _sweep, "tune": _tune, "bench": _bench, "certify": _certify,
            "compile": _compile}
