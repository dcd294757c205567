"""The command line ``occ`` (also ``python -m toolkit``), and nothing else."""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
import warnings
from pathlib import Path

from . import __version__, shutdown
from .errors import DivergenceError, InputError
from .robot.cli_args import add_arguments as add_robot_arguments
from .study.compile_notice import compile_notice

__all__ = ["main", "EXIT_CODES"]

EXIT_CODES = "exit codes: 0 done; 1 a check failed (or an internal error); 2 bad input (the message names it); " \
             "3 a run diverged (the message names the step); 130 interrupted; 141 the output's reader closed the pipe"
SCENARIOS = ("paper", "episodic")
ENGINES = ("auto", "interpreted", "compiled")
INTERPRET_MAX_STEPS = 2000
"""``occ simulate --engine auto`` runs the kernels interpreted up to this many steps: interpreted, a step costs
about 2 ms (the 500 steps of ``paper`` take 1-2 s with their score and certificate), whereas the compiled
driver's first compile takes 1-2 minutes and a later process loads it from Numba's cache in about 3 s; beyond
it the run compiles (about 1 us a step once compiled)."""
ROBOTS = "planar2, double_pendulum or the path of a URDF file"


def _matrix_arg(text: str):
    """A number (``0.2``) or a JSON matrix (``[[1, 0], [0, 2]]``)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError(f"expected a number or a JSON matrix, got {text!r}") from None


def _number(text: str) -> float:
    """A number on the command line, read by the package's one reader (no ``1_0``, no words)."""
    from .validation import parse_number  # lazy: NumPy (0.15 s); --help and --version import none of it

    try:
        return parse_number("value", text)
    except InputError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _sub(sub, name: str, help_: str, description: str) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help_, description=description, epilog=EXIT_CODES,
                          formatter_class=argparse.RawDescriptionHelpFormatter)


class _MethodNames:
    """The registry's method names, read when argparse first checks or lists a ``--method`` value (so
    ``occ --help`` and ``occ --version`` import neither NumPy nor Numba)."""

    def _names(self):
        from .critics.registry import NAMES  # lazy: the critics import Numba (1 s)

        return NAMES

    def __contains__(self, name):
        return name in self._names()

    def __iter__(self):
        return iter(self._names())


class _MethodHelp(str):
    """The help of ``--method``: every registry name with its label, written when argparse formats the
    help (``%`` is where it expands a help string), so building the parser imports no method."""

    def __mod__(self, params):
        from .critics.registry import help_text  # lazy: the critics import Numba (1 s)

        return help_text()


def _parser() -> argparse.ArgumentParser:
    NAMES = _MethodNames()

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
    sim.add_argument("--method", default="critic", choices=NAMES, metavar="METHOD", help=_MethodHelp("the method"))
    sim.add_argument("--S1", type=_matrix_arg, default=None, help="tracking weight of (44), a number or a JSON "
                                                                   "matrix (default 1)")
    sim.add_argument("--R1", type=_matrix_arg, default=None, help="force weight of (44) (default 0.2)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the exploration noise (43) (default 0)")
    sim.add_argument("--steps", type=int, default=None, help="number of steps (default: the scenario's)")
    sim.add_argument("--env-file", default=None, help="the environment (1) from a CSV file: columns Ae,Be (or "
                                                      "Ae_i_j, Be_i_j), one row per step; it sets the steps")
    sim.add_argument("--noise", type=_number, default=None,
                     help="standard deviation of the exploration noise (43) (default: the method's; 0 for lqr "
                          "and time-invariant)")
    sim.add_argument("--forgetting", type=_number, default=None,
                     help="forgetting factor lambda in (0, 1]: of (39) for paper, of the weighted sums for "
                          "lstdq and of the drift estimator of drift, of the RLS for indirect")
    sim.add_argument("--rho0", type=_number, default=None, help="paper: the covariance reset value of (42); "
                                                              "indirect: the initial covariance")
    sim.add_argument("--rho1", type=_number, default=None, help="paper: the covariance reset threshold of (42)")
    sim.add_argument("--warmup", type=int, default=None, help="steps left out of the statistics (default: the "
                                                              "scenario's, at most half the run)")
    sim.add_argument("--x0", type=_matrix_arg, default=None, help="initial position x(0) (default 0.4)")
    sim.add_argument("--p0", type=_matrix_arg, default=None, help="initial reference state p(0) (default 0.4)")
    sim.add_argument("--U", type=_matrix_arg, default=None, help="reference generator U of (46) (default 0.99)")
    sim.add_argument("--G", type=_matrix_arg, default=None, help="reference output G of (46) (default 1)")
    sim.add_argument("--sample-time", type=_number, default=None, help="seconds per step (default 0.1)")
    sim.add_argument("--retrigger", type=int, default=None, help="set p back to p(0) every N steps")
    sim.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="any other parameter of the method (e.g. reg=1e-6, max_gain_step=0.5; not the noise: "
                          "--noise)")
    add_robot_arguments(sim.add_argument_group("robot in the loop (the model: README 'Robot in the loop', toolkit/robot/)"))
    sim.add_argument("--out", required=True, metavar="DIR", help="output directory")
    sim.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    sim.add_argument("--engine", choices=ENGINES, default=None,
                     help=f"auto (default; or the variable OCC_ENGINE): interpreted up to {INTERPRET_MAX_STEPS} steps, "
                          "compiled beyond; interpreted: the kernels as plain Python, no compile (about 2 ms a step; "
                          "the same numbers); compiled: Numba (a first compile of 1-2 min, cached; then about 1 us a "
                          "step)")

    cmp_ = _sub(sub, "compare", "every method on a scenario over seeds: a markdown table",
                "Run every method (or those given) with its defaults over seeds 0..N-1 and print one markdown "
                "table per scenario (the README's results table).")
    cmp_.add_argument("--scenario", action="append", default=None, choices=SCENARIOS,
                      help="repeatable (default: both)")
    cmp_.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 (default 20)")
    cmp_.add_argument("--method", action="append", default=None, choices=NAMES, metavar="METHOD",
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
    ver.add_argument("--method", default=None, choices=NAMES, metavar="METHOD", help="verify this method instead of each case's")
    ver.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default: each case's, 20)")
    ver.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a method parameter")
    ver.add_argument("--workers", type=int, default=None, help="cases run at once, one process each (default: one "
                     "per core; 1 on a machine busy with other work, where the extra processes' start costs more)")

    swp = _sub(sub, "sweep", "a grid of settings x seeds (TOML file): metrics.csv and figures",
               "Run every cell of a sweep file's grid for every seed, in chunks on local processes or a Dask "
               "cluster; write DIR/metrics.csv, DIR/sweep.json and DIR/figures. An interrupted sweep resumes "
               "from DIR (the file's format: README 'Studies at scale').")
    swp.add_argument("--config", required=True, help="the sweep file (TOML)")
    swp.add_argument("--out", required=True, metavar="DIR", help="output directory (an interrupted sweep resumes "
                                                                 "from it)")
    swp.add_argument("--scheduler", default=None, help="address of a Dask scheduler, e.g. tcp://host:8786")
    swp.add_argument("--scheduler-timeout", type=_number, default=10.0, help="seconds to wait for the scheduler (10)")
    swp.add_argument("--workers", type=int, default=None, help="local processes (default: one per core)")
    swp.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    swp.add_argument("--no-figures", action="store_true", help="write the table only")

    tun = _sub(sub, "tune", "tune a learning method by one protocol (Optuna, seeded TPE): trials.csv, pareto.csv, best.json",
               "Search every free parameter of the method (its exploration noise included) with a seeded multi-objective "
               "TPE study (objectives: K1 error, cost ratio; unstable steps and fallbacks penalised) on tuning seeds "
               "disjoint from the evaluation seeds; the study lives in DIR/study.db, so it resumes and several workers "
               "can share it (the protocol: toolkit/study/tune.py, README 'Tuning').")
    tun.add_argument("--method", required=True, choices=NAMES, metavar="METHOD", help="the method to tune")
    tun.add_argument("--scenario", default="paper", choices=SCENARIOS, help="the scenario (default paper)")
    tun.add_argument("--steps", type=int, default=None, help="override the scenario's number of steps")
    tun.add_argument("--trials", type=int, default=100, help="the trial budget (default 100)")
    tun.add_argument("--seeds", default="1000-1009", help="tuning seeds, A-B or a,b,c (default 1000-1009; "
                                                          "disjoint from the evaluation seeds 0-19)")
    tun.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    tun.add_argument("--batch", type=int, default=8, help="trials asked and evaluated together (default 8)")
    tun.add_argument("--range", action="append", default=[], metavar="NAME=LOW:HIGH[:log]",
                     help="override a parameter's search range (repeatable)")
    tun.add_argument("--max-cost-ratio", type=_number, default=float("inf"),
                     help="choose the most accurate Pareto trial with at most this cost ratio (default: no limit)")
    where = tun.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, help="local processes (default 1)")
    where.add_argument("--scheduler", default=None, help="address of a Dask scheduler, e.g. tcp://host:8786")
    tun.add_argument("--out", required=True, metavar="DIR", help="output directory (the study resumes from it)")
    tun.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    cert = _sub(sub, "certify", "certify a gain schedule on an environment: exit 0 certified, 1 not",
                "The stability certificate of the time-varying loop x(k+1) = (Ae(k) - Be(k) K1(k)) x(k) (+ the "
                "reference as a bounded input): the window growth of its transition matrix, a time-varying "
                "Lyapunov bound |Phi(k, j)| <= c r^(k-j), Desoer's slow-variation condition and the frozen check "
                "beside them (docs/topics/certificate.md). It uses the environment given: it verifies, it does not "
                "run on the robot. Exit 0 certified, 1 not certified, 2 bad input.")
    cert.add_argument("--env-file", required=True, help="the environment (1): columns Ae,Be (or Ae_i_j, Be_i_j), one "
                                                        "row per step (a trace.csv is one)")
    cert.add_argument("--gains", required=True, help="the gains: the K columns of trace.csv (K1, K2 or K1_i_j, "
                                                     "K2_i_j), one row per step of the environment")
    cert.add_argument("--U", type=_matrix_arg, default=None, help="reference generator U of (46) (its spectral "
                                                                  "radius is reported: p is a bounded input when <= 1)")
    cert.add_argument("--G", type=_matrix_arg, default=None, help="reference output G of (46) (checked with U)")
    cert.add_argument("--window", type=int, default=None, help="the longest window the verdict may use (default: the "
                                                               "largest power of two at most half the run)")
    cert.add_argument("--period", type=int, default=None, help="the schedule's period: report the monodromy matrix")
    cert.add_argument("--out", default=None, metavar="DIR", help="also write DIR/certificate.json")

    comp = _sub(sub, "compile", "compile the drivers of the methods ahead, in parallel (once per installation)",
                "Compile (or load from Numba's cache) every compiled driver of the methods, the methods split across "
                "worker processes: a first run then starts warm. occ reproduce does this first. Prints one line per "
                "method with its time (a compile: tens of seconds; a load from the cache: about one).")
    comp.add_argument("--method", action="append", default=None, choices=NAMES, metavar="METHOD",
                      help="only these methods (repeatable; default: all)")
    comp.add_argument("--workers", type=int, default=None, help="processes at once (default: the number of cores)")

    bench = _sub(sub, "bench", "benchmarks that print JSON lines: core | longrun | robot | ensemble | dimension; "
                 "generalise: a method over a family of tasks",
                 "Benchmarks that print their figures (µs per step, steps per second, real-time factor, memory) "
                 "as one JSON object per line. generalise runs methods over N tasks of the task family "
                 "(toolkit/model/tasks.py), gates each task and prints the pass fraction with its interval.")
    bench.add_argument("which", choices=["core", "longrun", "robot", "ensemble", "dimension", "generalise"],
                       help="core: µs per step of each method; longrun: a streamed long run; robot: the arm in the "
                            "loop; ensemble: seed-steps per second; dimension: cost against the dimension n; "
                            "generalise: pass fraction over a task family")
    bench.add_argument("--steps", type=int, default=None,
                       help="longrun: number of steps (1000000); ensemble: steps per seed (26000)")
    bench.add_argument("--batch", type=int, default=None, help="ensemble: seeds (default: 1, 10, 100, 1000)")
    bench.add_argument("--robot", default="planar2", help="robot: planar2 (default), double_pendulum or panda")
    bench.add_argument("--method", action="append", default=None, metavar="METHOD",
                       help="ensemble: the method (default critic); generalise: NAME[:KEY=VALUE,...] (noise= sets "
                            "the run's noise), repeatable (default critic)")
    bench.add_argument("--tasks", type=int, default=20, help="generalise: the number of tasks (default 20)")
    bench.add_argument("--family-seed", type=int, default=100, help="generalise: the family seed (default 100; "
                        "0-99 are the tuning family seeds)")
    bench.add_argument("--seeds", type=int, default=1, help="generalise: noise seeds per task (default 1)")
    bench.add_argument("--family-option", action="append", default=[], metavar="NAME=VALUE",
                        help="generalise: a TaskFamily parameter (a JSON value, e.g. two_axis_fraction=1)")
    bench.add_argument("--regret-seeds", type=int, default=50, help="generalise: seeds of the regret figure (50)")
    bench.add_argument("--regret-task", type=int, default=0, help="generalise: the task of the regret figure (0)")
    bench.add_argument("--out", default=None, metavar="DIR", help="generalise: write tasks.csv, summary.json and "
                        "the figures to DIR")
    bench.add_argument("--no-figures", action="store_true", help="generalise: the tables only")
    bench.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return parser




def _command(name: str):
    """The function that runs the subcommand ``name`` (:mod:`toolkit.commands`)."""
    from . import commands  # lazy: the commands import NumPy and Numba (1 s); --help and --version need neither

    return commands.COMMANDS[name]


def main(argv=None) -> int:
    """Run ``occ`` with ``argv`` (default: the command line) and return its exit code: 0 done, 1 a check
    failed or an internal error, 2 bad input (argparse's too), 3 a run diverged, 130 interrupted (Ctrl-C,
    SIGTERM, SIGHUP: :mod:`toolkit.shutdown`, installed before anything else), 141 its output's reader
    closed the pipe (``occ ... | head``); 0 after ``--help``/``--version``."""
    code = _main(argv)
    if argv is None and code == 130:
        # Interrupted on the command line, the cleanup done: end the process here. An interrupt raised while
        # a C extension ran Python code (an import under Numba's first load, measured: 8 of 14 signals at
        # one moment of a run) leaves CPython's "unhandled KeyboardInterrupt" flag set, and the interpreter
        # would then end by killing itself with SIGINT (exit -2) instead of returning 130.
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(130)
    return code


def _main(argv) -> int:
    previous = shutdown.install()
    try:
        if argv is None:
            try:
                _choose_engine(sys.argv[1:])
            except InputError as exc:
                print(f"occ: error: {exc}", file=sys.stderr)
                return 2
        try:
            args = _parser().parse_args(argv)
        except SystemExit as exc:
            return exc.code if isinstance(exc.code, int) else 2
        return _run(args)
    except KeyboardInterrupt as exc:
        print(f"occ: interrupted{f' ({exc})' if str(exc) else ''}", file=sys.stderr)
        return 130
    finally:
        shutdown.restore(previous)


def _run(args) -> int:
    with warnings.catch_warnings(record=True) as caught:  # shown after the run, not before a clean refusal
        warnings.simplefilter("default")
        code = _dispatch(args)
    if code != 2:
        for w in caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return code


def _choose_engine(argv: list[str]) -> None:
    """Run ``occ simulate``'s kernels interpreted (Numba's ``NUMBA_DISABLE_JIT``, set before Numba's first
    import, so before the full parser, whose ``--method`` check imports the critics) where
    ``--engine``/``OCC_ENGINE`` asks for it, or, on ``auto``, for a run of at most
    :data:`INTERPRET_MAX_STEPS` steps. Only for the command line itself (:func:`main` without ``argv``): a
    process that calls :func:`main` with arguments (a test, a notebook) keeps its kernels as it imported them.
    A bad ``OCC_ENGINE`` is refused here, by name; a bad ``--engine`` or ``--steps`` is left to the full
    parser, which names it."""
    if not argv or argv[0] != "simulate" or "numba" in sys.modules:
        return
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    for name in ("--engine", "--steps", "--scenario", "--env-file"):
        pre.add_argument(name)
    known, _ = pre.parse_known_args(argv[1:])
    choice = known.engine or os.environ.get("OCC_ENGINE") or "auto"
    if known.engine is None and choice not in ENGINES:
        raise InputError(f"OCC_ENGINE: expected one of {list(ENGINES)}, got {choice!r}")
    if choice == "auto":
        from .model.scenarios import SCENARIOS as SPECS  # NumPy only: Numba is not imported yet

        try:
            steps = int(known.steps) if known.steps is not None else SPECS[known.scenario or "paper"].steps
        except (KeyError, ValueError):
            return
        choice = "interpreted" if known.env_file is None and steps <= INTERPRET_MAX_STEPS else "compiled"
    if choice == "interpreted":
        os.environ["NUMBA_DISABLE_JIT"] = "1"


def _dispatch(args) -> int:
    try:
        command = _command(args.command)
        shutdown.arm()
        with compile_notice(enabled=not getattr(args, "no_progress", False)):
            return command(args)
    except InputError as exc:
        print(f"occ: error: {exc}", file=sys.stderr)
        return 2
    except DivergenceError as exc:
        print(f"occ: {exc}", file=sys.stderr)
        return 3
    except BrokenPipeError:  # the reader went away (occ ... | head): stop quietly, as a SIGPIPE would
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit's flush must not fail again
        return 141
    except Exception as exc:  # noqa: BLE001 - the user sees a message, not a traceback
        from .study.sweep import ChunkError  # lazy: the sweep imports NumPy and Numba; loaded by now when raised

        if isinstance(exc, ChunkError):
            print(f"occ: {exc}; the finished chunks are saved: run the same command again to resume", file=sys.stderr)
            return 1
        if os.environ.get("OCC_TRACEBACK"):
            traceback.print_exc()
        where = traceback.extract_tb(exc.__traceback__)[-1]
        print(f"occ: internal error: {type(exc).__name__}: {exc} (at {Path(where.filename).name}:{where.lineno}; "
              "set OCC_TRACEBACK=1 for the traceback, and please report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
