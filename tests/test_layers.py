"""The package's import structure (issue 19, item 4): no import circles, no import up the layers, and
imports inside functions only where a slow package is put off until it is needed.

The layers, lowest first (a module imports only from its own package or a lower layer):

    base     errors, validation, progress, version  (toolkit/*.py)
    model    the environment (1), the reference, the augmented problem (47), the scenarios
    truth    the exact ground truth: Riccati (9), stability, the CasADi QP
    engine   the compiled Algorithm 2: closed loop, noise (43), score, the drivers
    critics  the methods that choose the gains (they plug into engine/)
    robot    the arm in the loop (it runs a method through engine/, never names a critic)
    study    runs, metrics, figures, sweeps, tuning, reproduce, verify
    cli      toolkit/cli.py, toolkit/__main__.py and the package's __init__

critics and robot share a rank: neither imports the other. The imports are read from the source with
``ast`` (both module-level and inside functions), so a circle held together by an import inside a
function is a circle here too.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "toolkit"

RANK = {"base": 0, "model": 1, "truth": 2, "engine": 3, "critics": 4, "robot": 4, "study": 5, "cli": 6}

LAZY = {
    "control": "python-control takes 1.4 s to import",
    "example_robot_data": "its loaders import Pinocchio and take 0.5 s",
    "matplotlib": "matplotlib takes 1.5 s (2 s with pyplot)",
    "optuna": "optuna takes 0.7 s",
    "casadi": "CasADi serves only the independent QP check",
    "scipy": "scipy.linalg takes 0.8 s",
    "numba": "numba takes 1 s",
    "numpy": "NumPy takes 0.15 s: occ --help and --version import none of it",
    "distributed": "Dask is an optional dependency",
    "pinocchio": "Pinocchio takes 0.1 s (with coal): a run without a robot needs none of it",
}
"""The packages an import inside a function may put off, and why (measured on the 2-core machine)."""


def _module_name(path: Path) -> str:
    parts = ("toolkit", *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1]) if parts[-1] == "__init__" else ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _layer(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] in ("cli", "commands", "__main__"):
        return "cli"
    if parts[1] in RANK:
        return parts[1]
    assert len(parts) == 2, f"{module}: a package that has no layer yet (add it to RANK)"
    return "base"


@functools.cache
def _imports(module: str) -> tuple:
    """``(target, lineno, in_function)`` for every import in ``module``; a toolkit target is resolved to
    the module it names (``from . import x`` to ``pkg.x`` where x is a module)."""
    return tuple(_read_imports(module))


def _read_imports(module: str):
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    in_function = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            in_function.update(id(sub) for sub in ast.walk(node) if sub is not node)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno, id(node) in in_function
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module
            for alias in node.names:
                sub = f"{origin}.{alias.name}"
                yield (sub if sub in MODULES else origin), node.lineno, id(node) in in_function


def _toolkit_target(name: str) -> str | None:
    if name.split(".")[0] != "toolkit":
        return None
    while name not in MODULES:
        name = name.rsplit(".", 1)[0]
    return name


def _graph() -> dict:
    edges = {m: set() for m in MODULES}
    for m in MODULES:
        for name, _, _ in _imports(m):
            t = _toolkit_target(name)
            if t is not None and t != m:
                edges[m].add(t)
    return edges


def _cycles(edges: dict) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    assert _cycles(_graph()) == []


def test_no_import_up_the_layers():
    upward = []
    for m in MODULES:
        for name, line, _ in _imports(m):
            t = _toolkit_target(name)
            if t is None or _layer(t) == _layer(m):
                continue
            if RANK[_layer(t)] >= RANK[_layer(m)]:
                upward.append(f"{MODULES[m].relative_to(ROOT)}:{line} ({_layer(m)}) imports {t} ({_layer(t)})")
    assert upward == []


@functools.cache
def _module_level_externals() -> dict:
    """Per toolkit module, the top-level names of the outside packages it imports at module level,
    directly or through the toolkit modules (and their packages) it imports at module level."""
    direct, inner = {}, {}
    for m in MODULES:
        direct[m], inner[m] = set(), set()
        for name, _, in_function in _imports(m):
            if in_function:
                continue
            t = _toolkit_target(name)
            if t is None:
                direct[m].add(name.split(".")[0])
            elif t != m:
                parts = t.split(".")
                inner[m].update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    closed = {}

    def close(m, seen):
        if m in closed:
            return closed[m]
        out = set(direct[m])
        for t in inner[m] - seen:
            out |= close(t, seen | {t})
        closed[m] = out
        return out

    return {m: close(m, {m}) for m in MODULES}


def _inner_imports(relative: str) -> list[str]:
    """The imports inside functions of one file that put off no slow package, or that carry no reason
    (a comment on the line or the line above)."""
    module = _module_name(ROOT / relative)
    lines = (ROOT / relative).read_text().splitlines()
    externals = _module_level_externals()
    bad = []
    for name, line, in_function in _imports(module):
        if not in_function:
            continue
        t = _toolkit_target(name)
        slow = {name.split(".")[0]} if t is None else externals[t]
        put_off = (slow & set(LAZY)) - externals[module]
        if not put_off:
            bad.append(f"{relative}:{line}: {name} (puts off no slow package)")
        elif "#" not in lines[line - 1] and not lines[line - 2].strip().startswith("#"):
            bad.append(f"{relative}:{line}: {name} (no reason given beside it)")
    return bad


FILES = sorted(str(p.relative_to(ROOT)) for p in MODULES.values())


@pytest.mark.parametrize("relative", FILES)
def test_imports_inside_functions_only_put_off_slow_packages(relative):
    assert _inner_imports(relative) == []
