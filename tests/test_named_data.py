"""Named data. Compiled functions: no Numba kernel of ``toolkit/`` has more than
:data:`MAX_POSITIONAL` positional arguments (a kernel that needs more takes a named tuple of its
workspace, its inputs or its ground truth), read from the sources with ``ast``, so the check is fast
and compiles nothing. Statistics: one name each from the score kernel to ``summary.json``; the
order statistics by name, not by position.

A compiled function is one decorated with ``njit``/``jit``/``overload``/``vectorize``/... (any
``numba`` decorator, called or not), a function compiled by a call such as ``score = njit(**JIT)(_score)``,
and the implementation an ``overload`` returns (a function defined inside one).
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

MAX_POSITIONAL = 10
TOOLKIT = Path(__file__).resolve().parents[1] / "toolkit"
COMPILERS = {"njit", "jit", "overload", "overload_method", "generated_jit", "vectorize", "guvectorize", "stencil",
             "cfunc"}


def _name(node) -> str | None:
    """The last part of a decorator's or a callee's name: ``njit`` for ``numba.njit(**JIT)``."""
    while isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, ast.Attribute):
        return node.attr
    if isinstance(node, ast.Name):
        return node.id
    return None


def _positional(fn) -> int:
    return len(fn.args.posonlyargs) + len(fn.args.args)


def compiled_functions(source: str) -> list[tuple[str, int, int]]:
    """``(name, line, positional arguments)`` of every compiled function of one module's source."""
    tree = ast.parse(source)
    defs = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    found = {}
    for fn in defs.values():
        if any(_name(d) in COMPILERS for d in fn.decorator_list):
            found[fn.name, fn.lineno] = _positional(fn)
            if any(_name(d) in ("overload", "overload_method") for d in fn.decorator_list):
                for inner in ast.walk(fn):
                    if isinstance(inner, ast.FunctionDef) and inner is not fn:
                        found[inner.name, inner.lineno] = _positional(inner)
    for node in ast.walk(tree):  # f = njit(**JIT)(_f)
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Call) and _name(node.func) in COMPILERS
                and node.args and isinstance(node.args[0], ast.Name) and node.args[0].id in defs):
            fn = defs[node.args[0].id]
            found[fn.name, fn.lineno] = _positional(fn)
    return [(name, line, count) for (name, line), count in sorted(found.items(), key=lambda kv: kv[0][1])]


def toolkit_kernels() -> list[tuple[str, str, int, int]]:
    """``(file, name, line, positional arguments)`` of every compiled function of ``toolkit/``."""
    out = []
    for path in sorted(TOOLKIT.rglob("*.py")):
        for name, line, count in compiled_functions(path.read_text()):
            out.append((str(path.relative_to(TOOLKIT.parent)), name, line, count))
    return out


def test_the_finder_sees_every_way_a_kernel_is_compiled():
    source = '''
@njit(**JIT)
def a(x, y, *, z): pass
@numba.njit
def b(x): pass
def _c(p, q, r): pass
c = njit(**INLINE)(_c)
@overload(d, inline="always")
def _d(u, v):
    def impl(u, v): pass
    return impl
def plain(x, y, z, w): pass
'''
    assert compiled_functions(source) == [("a", 3, 2), ("b", 5, 1), ("_c", 6, 3), ("_d", 9, 2), ("impl", 10, 2)]


def test_the_finder_finds_the_kernels_of_the_package():
    names = {name for _, name, _, _ in toolkit_kernels()}
    assert {"run_range", "run_tiles", "impedance_force", "improve_held", "task_step", "evaluate"} <= names


def test_no_compiled_function_takes_more_than_ten_positional_arguments():
    long = [f"{file}:{line} {name} ({count})" for file, name, line, count in toolkit_kernels() if count > MAX_POSITIONAL]
    assert not long, f"compiled functions with more than {MAX_POSITIONAL} positional arguments: {long}"


def test_each_statistic_has_one_name_from_the_kernel_to_the_summary():
    from toolkit.engine.score import SUMMARY
    from toolkit.study.metrics import METRIC_KEYS, RUN_METRICS, summary_rows

    record = np.zeros(1, dtype=SUMMARY)
    assert list(summary_rows(record)[0]) == list(SUMMARY.names)  # summary.json's keys are the kernel's fields
    assert set(METRIC_KEYS) <= set(SUMMARY.names) | set(RUN_METRICS)
    assert not set(SUMMARY.names) & set(RUN_METRICS)


def test_the_order_statistics_are_named():
    from toolkit.engine import score
    from toolkit.study.metrics import quantile_ranks

    after = np.arange(10) >= 2  # 8 steps counted; 3 of them excited
    excited = np.isin(np.arange(10), (3, 5, 7))
    ranks = quantile_ranks(after, excited)
    median, p95 = np.percentile(np.arange(8), (50, 95), method="inverted_cdf").astype(int)
    median_x, p95_x = np.percentile(np.arange(3), (50, 95), method="inverted_cdf").astype(int)
    assert (ranks[score.RANK_MEDIAN], ranks[score.RANK_P95]) == (median, p95)
    assert (ranks[score.RANK_MEDIAN_EXCITED], ranks[score.RANK_P95_EXCITED]) == (median_x, p95_x)
    assert quantile_ranks(after, np.zeros(10, bool))[score.RANK_MEDIAN_EXCITED] == -1  # none excited


if __name__ == "__main__":  # the list, longest first: .venv/bin/python tests/test_named_data.py
    for file, name, line, count in sorted(toolkit_kernels(), key=lambda r: -r[3]):
        print(f"{count:3d}  {file}:{line}  {name}")
    pytest.main([__file__, "-q"])
