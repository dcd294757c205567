"""The cold compile, kernel by kernel: seconds of each outermost Numba compile that making the methods
ready runs (:func:`toolkit.study.precompile.warm_method`), in a fresh, empty cache, one process, one core.

    python benchmarks/compile_cost.py                       # every method
    python benchmarks/compile_cost.py --method drift --method lstdq

Prints one JSON line per compile (``method``, ``kernel``, ``seconds``, the nested compiles included) and a last
line with the total per method and overall. The cache is a temporary folder (``NUMBA_CACHE_DIR``), removed
after, so the package's own cache is neither read nor changed. The machine's speed drifts between runs (up to
40 % within an hour here): compare two versions side by side, not against an old figure.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", action="append", help="a method name (repeatable; default: all)")
    ap.add_argument("--no-per-step", action="store_true", help="leave out the per-step entry (the robot loop's)")
    args = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="occ-compile-cost-")
    os.environ["NUMBA_CACHE_DIR"] = cache  # before Numba is imported
    try:
        from numba.core import event

        from toolkit.critics import registry
        from toolkit.study.compile_notice import _method_of
        from toolkit.study.precompile import warm_method

        records: list[dict] = []

        class Timer(event.Listener):
            depth, started, what = 0, 0.0, ("", "")

            def on_start(self, ev):
                self.depth += 1
                if self.depth == 1:
                    data = ev.data or {}
                    func = getattr(data.get("dispatcher"), "py_func", None)
                    name = f"{func.__module__.removeprefix('toolkit.')}.{func.__name__}" if func else "?"
                    self.what = (_method_of(data.get("args")), name)
                    self.started = time.perf_counter()

            def on_end(self, ev):
                self.depth -= 1
                if self.depth == 0:
                    records.append({"method": self.what[0], "kernel": self.what[1],
                                    "seconds": round(time.perf_counter() - self.started, 2)})

        names = [registry.resolve(m) for m in (args.method or registry.names())]
        totals = {}
        with event.install_listener("numba:compile", Timer()):
            for name in names:
                start = len(records)
                t0 = time.perf_counter()
                warm_method(name, per_step=not args.no_per_step)
                totals[name] = round(time.perf_counter() - t0, 1)
                for r in records[start:]:
                    print(json.dumps({"warming": name, **r}), flush=True)
        load = os.getloadavg()[0]
        print(json.dumps({"total_s": round(sum(totals.values()), 1), "per_method_s": totals, "load": load,
                          "python": sys.version.split()[0]}), flush=True)
    finally:
        shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
