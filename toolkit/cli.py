"""The command line ``occ`` (also ``python -m toolkit``), and nothing else."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from . import __version__
from .errors import DivergenceError, InputError

__all__ = ["main", "EXIT_CODES"]

EXIT_CODES = "exit codes: 0 done; 1 a check failed (or an internal error); 2 bad input (the message names it); " \
             "3 a run diverged (the message names the step); 130 interrupted; 141 the output's reader closed the pipe"
SCENARIOS = ("paper", "episodic")
ROBOTS = "planar2, double_pendulum or the path of a URDF file"


def _matrix_arg(text: str):
    """A number (``0.2``) or a JSON matrix (``[[1, 0], [0, 2]]``)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError(f"expected a number or a JSON matrix, got {text!r}") from None


def _sub(sub, name: str, help_: str, description: str) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help_, description=description, epilog=EXIT_CODES,
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def _parser() -> argparse.ArgumentParser:
    from .critics.registry import NAMES, help_text  # cheap: no python-control

    parser = argparse.ArgumentParser(
        prog="occ", epilog=EXIT_CODES,
        description="Optimal critic learning for robot interaction control (Wang, Li, Ge, Lee): learn the optimal "
                    "impedance online without a model of the environment, and check it against the exact "
                    "model-based optimum.")
    parser.add_argument("--version", action="version", version=f"occ {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = _sub(sub, "simulate", "run one method on a scenario: trace.csv and summary.json",
               "Run one method on a scenario for one seed and write DIR/trace.csv (one row per step: state, "
               "reference, force, the gains used and the optimal gains) and DIR/summary.json (settings, "
               "metrics against the ground truth, diagnostics, wall time).")
    sim.add_argument("--scenario", default="paper", choices=SCENARIOS,
                     help="paper: the 50 s of Figs. 2-12 (500 steps); episodic: a full period of (53) with the "
                          "reference re-triggered every 300 steps (26000 steps)")
    sim.add_argument("--method", default="critic", choices=NAMES, help=help_text())
    sim.add_argument("--S1", type=_matrix_arg, default=None, help="tracking weight of (44), a number or a JSON "
                                                                   "matrix (default 1)")
    sim.add_argument("--R1", type=_matrix_arg, default=None, help="force weight of (44) (default 0.2)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the exploration noise (43) (default 0)")
    sim.add_argument("--steps", type=int, default=None, help="number of steps (default: the scenario's)")
    sim.add_argument("--env-file", default=None, help="the environment (1) from a CSV file: columns Ae,Be (or "
                                                      "Ae_i_j, Be_i_j), one row per step; it sets the steps")
    sim.add_argument("--noise", type=float, default=None,
                     help="standard deviation of the exploration noise (43) (default: the method's; 0 for lqr "
                          "and time-invariant)")
    sim.add_argument("--forgetting", type=float, default=None,
                     help="forgetting factor lambda in (0, 1]: of (39) for paper, of the weighted sums for "
                          "lstdq and of the drift estimator of drift, of the RLS for indirect")
    sim.add_argument("--rho0", type=float, default=None, help="paper: the covariance reset value of (42); "
                                                              "indirect: the initial covariance")
    sim.add_argument("--rho1", type=float, default=None, help="paper: the covariance reset threshold of (42)")
    sim.add_argument("--warmup", type=int, default=None, help="steps left out of the statistics (default: the "
                                                              "scenario's, at most half the run)")
    sim.add_argument("--x0", type=_matrix_arg, default=None, help="initial position x(0) (default 0.4)")
    sim.add_argument("--p0", type=_matrix_arg, default=None, help="initial reference state p(0) (default 0.4)")
    sim.add_argument("--U", type=_matrix_arg, default=None, help="reference generator U of (46) (default 0.99)")
    sim.add_argument("--G", type=_matrix_arg, default=None, help="reference output G of (46) (default 1)")
    sim.add_argument("--sample-time", type=float, default=None, help="seconds per step (default 0.1)")
    sim.add_argument("--retrigger", type=int, default=None, help="set p back to p(0) every N steps")
    sim.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="any other parameter of the method (e.g. reg=1e-6, max_gain_step=0.5; not the noise: "
                          "--noise)")
    from .robot.cli_args import add_arguments as add_robot_arguments  # cheap: no Pinocchio

    add_robot_arguments(sim.add_argument_group("robot in the loop (the model: README 'Robot in the loop', toolkit/robot/)"))
    sim.add_argument("--out", required=True, metavar="DIR", help="output directory")
    sim.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    cmp_ = _sub(sub, "compare", "every method on a scenario over seeds: a markdown table",
                "Run every method (or those given) with its defaults over seeds 0..N-1 and print one markdown "
                "table per scenario (the README's results table).")
    cmp_.add_argument("--scenario", action="append", default=None, choices=SCENARIOS,
                      help="repeatable (default: both)")
    cmp_.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 (default 20)")
    cmp_.add_argument("--method", action="append", default=None, choices=NAMES,
                      help="restrict to these methods (repeatable)")

    rep = _sub(sub, "reproduce", "the simulation study of Section IV: figures, report.md, report.json",
               "Reproduce Section IV: both scenarios, the three weight cases, every method, the ideal inner loop "
               "and the Table I arm in the loop; figures named after the paper's, report.md and report.json with "
               "the paper's expected results checked (exit 1 when one fails).")
    rep.add_argument("--out", required=True, metavar="DIR", help="output directory")
    rep.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    ver = _sub(sub, "verify", "learned against optimal gains per case; exit 1 when a tolerance fails",
               "The gate for a change to a critic: each case (scenario, weights, method, seeds) is run and its "
               "statistics compared with written tolerances (toolkit/study/checks.py).")
    ver.add_argument("--case", action="append", default=None, help="a case name, or all (default: all)")
    ver.add_argument("--case-file", default=None, help="a TOML file of [[case]] tables (the fields of "
                                                       "toolkit.study.verify.Case)")
    ver.add_argument("--method", default=None, choices=NAMES, help="verify this method instead of each case's")
    ver.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default: each case's, 20)")
    ver.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a method parameter")

    swp = _sub(sub, "sweep", "a grid of settings x seeds (TOML file): metrics.csv and figures",
               "Run every cell of a sweep file's grid for every seed, in chunks on local processes or a Dask "
               "cluster; write DIR/metrics.csv, DIR/sweep.json and DIR/figures. An interrupted sweep resumes "
               "from DIR (the file's format: README 'Studies at scale').")
    swp.add_argument("--config", required=True, help="the sweep file (TOML)")
    swp.add_argument("--out", required=True, metavar="DIR", help="output directory (an interrupted sweep resumes "
                                                                 "from it)")
    swp.add_argument("--scheduler", default=None, help="address of a Dask scheduler, e.g. tcp://host:8786")
    swp.add_argument("--scheduler-timeout", type=float, default=10.0, help="seconds to wait for the scheduler (10)")
    swp.add_argument("--workers", type=int, default=None, help="local processes (default: one per core)")
    swp.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    swp.add_argument("--no-figures", action="store_true", help="write the table only")

    tun = _sub(sub, "tune", "tune a learning method by one protocol (Optuna, seeded TPE): trials.csv, pareto.csv, best.json",
               "Search every free parameter of the method (its exploration noise included) with a seeded multi-objective "
               "TPE study (objectives: K1 error, cost ratio; unstable steps and fallbacks penalised) on tuning seeds "
               "disjoint from the evaluation seeds; the study lives in DIR/study.db, so it resumes and several workers "
               "can share it (the protocol: toolkit/study/tune.py, README 'Tuning').")
    tun.add_argument("--method", required=True, choices=NAMES, help="the method to tune")
    tun.add_argument("--scenario", default="paper", choices=SCENARIOS, help="the scenario (default paper)")
    tun.add_argument("--steps", type=int, default=None, help="override the scenario's number of steps")
    tun.add_argument("--trials", type=int, default=100, help="the trial budget (default 100)")
    tun.add_argument("--seeds", default="1000-1009", help="tuning seeds, A-B or a,b,c (default 1000-1009; "
                                                          "disjoint from the evaluation seeds 0-19)")
    tun.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    tun.add_argument("--batch", type=int, default=8, help="trials asked and evaluated together (default 8)")
    tun.add_argument("--range", action="append", default=[], metavar="NAME=LOW:HIGH[:log]",
                     help="override a parameter's search range (repeatable)")
    tun.add_argument("--max-cost-ratio", type=float, default=float("inf"),
                     help="choose the most accurate Pareto trial with at most this cost ratio (default: no limit)")
    where = tun.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, help="local processes (default 1)")
    where.add_argument("--scheduler", default=None, help="address of a Dask scheduler, e.g. tcp://host:8786")
    tun.add_argument("--out", required=True, metavar="DIR", help="output directory (the study resumes from it)")
    tun.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    bench = _sub(sub, "bench", "benchmarks that print JSON lines: core | longrun | robot | ensemble | dimension",
                 "Benchmarks that print their figures (µs per step, steps per second, real-time factor, memory) "
                 "as one JSON object per line.")
    bench.add_argument("which", choices=["core", "longrun", "robot", "ensemble", "dimension"],
                       help="core: µs per step of each method; longrun: a streamed long run; robot: the arm in the "
                            "loop; ensemble: seed-steps per second; dimension: cost against the dimension n")
    bench.add_argument("--steps", type=int, default=None,
                       help="longrun: number of steps (1000000); ensemble: steps per seed (26000)")
    bench.add_argument("--batch", type=int, default=None, help="ensemble: seeds (default: 1, 10, 100, 1000)")
    bench.add_argument("--robot", default="planar2", help="robot: planar2 (default), double_pendulum or panda")
    bench.add_argument("--method", default="critic", choices=NAMES, help="ensemble: the method (default critic)")
    return parser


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
            params[name.strip()] = json.loads(text)
        except json.JSONDecodeError:
            raise InputError(f"--param {name}: expected a number, true/false or a JSON matrix, got {text!r}") from None
    return params


def _simulate(args) -> int:
    from .critics import registry
    from .model.scenarios import build_scenario
    from .progress import Progress
    from .study.output import SIMULATE_FILES, ResultSet, summary, write_inner_log, write_summary, write_trace
    from .study.run import run
    from .validation import check_nonnegative_int

    method = registry.resolve(args.method)
    check_nonnegative_int("--seed", args.seed)
    robot, options, x0, p0 = None, None, args.x0, args.p0
    if args.robot is not None:
        from .robot.cli_args import from_args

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
    result_set = ResultSet(out, "summary.json", lambda name: name in SIMULATE_FILES)
    about = {"method": method, "scenario": scenario.spec.name, "seed": args.seed, "steps": scenario.steps}
    tmp = result_set.begin(about)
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
    print(f"wrote {out / 'trace.csv'} and {out / 'summary.json'}")
    return 0


def _compare(args) -> int:
    from .critics import registry
    from .study.compare import compare, markdown_table
    from .validation import check_nonnegative_int

    seeds = range(check_nonnegative_int("--seeds", args.seeds, minimum=1))
    methods = None if args.method is None else [registry.resolve(m) for m in args.method]
    for scenario in args.scenario or list(SCENARIOS):
        print(f"\n{scenario} scenario, seeds 0-{len(seeds) - 1}, S1 = 1, R1 = 0.2, each method's defaults\n")
        print(markdown_table(compare(scenario, seeds, methods)), flush=True)
    return 0


def _reproduce(args) -> int:
    from .study.reproduce import reproduce

    report = reproduce(args.out, show_progress=not args.no_progress)
    for c in report["checks"]:
        print(f"{'PASS' if c['passed'] else 'FAIL' if c.get('gating', True) else 'FAIL (reported, not gating)'}: "
              f"{c['check']}")
    print(f"wrote {len(report['figures'])} figures, report.md and report.json to {args.out} "
          f"in {report['wall_s']:.1f} s")
    return 0 if all(c["passed"] or not c.get("gating", True) for c in report["checks"]) else 1


def _verify(args) -> int:
    from dataclasses import replace

    from .study.verify import CASES, load_cases, table, verify

    cases = load_cases(args.case_file) if args.case_file else dict(CASES)
    names = args.case or ["all"]
    if "all" in names:
        chosen = list(cases.values())
    else:
        unknown = [n for n in names if n not in cases]
        if unknown:
            raise InputError(f"--case: unknown cases {unknown}; expected all or some of {sorted(cases)}")
        chosen = [cases[n] for n in names]
    from .validation import check_nonnegative_int

    params = _method_params(args)
    seeds = None if args.seeds is None else check_nonnegative_int("--seeds", args.seeds, minimum=1)
    chosen = [replace(c, method=args.method or c.method, seeds=c.seeds if seeds is None else seeds,
                      params={**c.params, **params}) for c in chosen]
    rows = verify(chosen)
    print(table(rows))
    failed = [r["case"] for r in rows if not r["passed"]]
    print(f"{len(rows) - len(failed)} of {len(rows)} cases within tolerance" + (f"; failed: {failed}" if failed else ""))
    return 1 if failed else 0


def _sweep(args) -> int:
    from .study.output import prepare_out_dir
    from .study.sweep import connect, run_sweep
    from .study.sweep_config import load_config
    from .validation import check_nonnegative_int, check_positive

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
            return list(range(a, b + 1))
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--seeds: expected A-B (A <= B) or a,b,c of integers, got {text!r}") from None


def _tune(args) -> int:
    from .progress import Progress
    from .study.tune import make_config, parse_range, tune
    from .validation import check_nonnegative_int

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
    from .study import bench
    from .validation import check_nonnegative_int

    steps = None if args.steps is None else check_nonnegative_int("--steps", args.steps, minimum=1)
    if args.which == "core":
        bench.bench_core()
    elif args.which == "robot":
        bench.bench_robot(robot=args.robot)
    elif args.which == "ensemble":
        batch = None if args.batch is None else check_nonnegative_int("--batch", args.batch, minimum=1)
        bench.bench_ensemble(batch=batch, steps=steps or 26000, method=args.method)
    elif args.which == "dimension":
        bench.bench_dimension(steps=steps)
    else:
        bench.bench_longrun(steps=steps or 1_000_000)
    return 0


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


COMMANDS = {"simulate": _simulate, "compare": _compare, "reproduce": _reproduce, "verify": _verify,
            "sweep": _sweep, "tune": _tune, "bench": _bench}


def _terminate(signum, frame):
    """SIGTERM and SIGHUP end the run like Ctrl-C does: the ``finally`` blocks remove temporary files and
    the result set is marked as interrupted (SIGKILL runs no code: the next run cleans up)."""
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def main(argv=None) -> int:
    """Run ``occ`` with ``argv`` (default: the command line) and return its exit code: 0 done, 1 a check
    failed or an internal error, 2 bad input (argparse's too), 3 a run diverged, 130 interrupted, 141 its output's
    reader closed the pipe (``occ ... | head``); 0 after ``--help``/``--version``."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 2
    previous = {}
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            try:
                previous[sig] = signal.signal(sig, _terminate)
            except ValueError:  # not the main thread (a test calling main from a thread)
                pass
    try:
        return COMMANDS[args.command](args)
    except InputError as exc:
        print(f"occ: error: {exc}", file=sys.stderr)
        return 2
    except DivergenceError as exc:
        print(f"occ: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as exc:
        print(f"occ: interrupted{f' ({exc})' if str(exc) else ''}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (occ ... | head): stop quietly, as a SIGPIPE would
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit's flush must not fail again
        return 141
    except Exception as exc:  # noqa: BLE001 - the user sees a message, not a traceback
        from .study.sweep import ChunkError

        if isinstance(exc, ChunkError):
            print(f"occ: {exc}; the finished chunks are saved: run the same command again to resume", file=sys.stderr)
            return 1
        import os
        import traceback

        if os.environ.get("OCC_TRACEBACK"):
            traceback.print_exc()
        where = traceback.extract_tb(exc.__traceback__)[-1]
        print(f"occ: internal error: {type(exc).__name__}: {exc} (at {Path(where.filename).name}:{where.lineno}; "
              "set OCC_TRACEBACK=1 for the traceback, and please report it)", file=sys.stderr)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
