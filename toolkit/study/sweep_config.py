"""The sweep file: a grid of settings x seeds, read and checked before any work (:func:`load_config`).

The sweep file (TOML)::

    scenario = "episodic"          # paper | episodic
    method = "critic"              # any method of occ simulate (or a grid column)
    steps = 2600                   # optional: the scenario's own length by default
    seeds = [0, 1, 2, 3]           # a list, or a count N meaning 0 .. N-1
    block = 128                    # optional: seeds per chunk (one kernel call)
    [params]                       # optional: method parameters fixed for the whole sweep
    reg = 1e-6
    [grid]                         # every combination of these values is a cell
    forgetting = [0.95, 0.98]
    noise = [0.1, 0.3]

Grid columns (:data:`GRID_NAMES`): ``method``; ``noise`` (the standard deviation of (43)); ``env``
(``"paper"`` for the profile (53), or the path of an environment CSV, relative to the sweep file);
the scenario fields ``S1``, ``R1`` (numbers or matrices), ``x0``, ``p0``, ``U``, ``retrigger``, ``warmup``,
``steps``; and every parameter of the grid's methods (``forgetting``, ``reg``, ``rho0``, ``rho1``,
``max_gain_step``, ... as ``occ simulate --param`` takes them). Every cell is checked (the scenario
built, the method constructed) before any work starts; an error names the key and the value.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..critics import registry
from ..errors import InputError
from ..model.scenarios import SCENARIOS, build_scenario
from ..validation import check_method_params, check_nonnegative, check_nonnegative_int
from ..version import __version__
from .identity import code_identity
from .run import DEFAULT_BLOCK

__all__ = ["GRID_NAMES", "SCENARIO_GRID_NAMES", "SweepConfig", "Cell", "load_config"]

SCENARIO_GRID_NAMES = ("S1", "R1", "x0", "p0", "U", "retrigger", "warmup", "steps")
"""Fields of :class:`toolkit.scenarios.ScenarioSpec` a grid may vary."""

GRID_NAMES = ("method", "noise", "env") + SCENARIO_GRID_NAMES
"""Grid columns besides the methods' own parameters."""

TOP_LEVEL = ("scenario", "method", "steps", "seeds", "block", "params", "grid")


@dataclass(frozen=True)
class Cell:
    """One setting of the grid: its values by column, and what a chunk needs to run it."""

    index: int
    values: dict
    method: str
    noise: float | None
    scenario_overrides: dict
    params: dict
    key: str
    inputs: dict = field(default_factory=dict)
    """What the cell's rows depend on, by content: the resolved settings (the scenario's and the method's,
    defaults included), the SHA-256 of each input file's bytes (not its path), the package version and the
    SHA-256 of the package's sources (:func:`toolkit.study.identity.code_identity`). ``key`` is its hash; a saved chunk is reused
    only when its own copy of ``inputs`` equals this one."""


@dataclass(frozen=True)
class SweepConfig:
    r"""A checked sweep file: the grid of settings x seeds (read by :func:`load_config`).

    Attributes
    ----------
    path : Path
        The sweep file.
    scenario : str
        The scenario of every cell.
    seeds : tuple of int
        The seeds of every cell.
    block : int
        Seeds per chunk (one kernel call).
    grid : dict
        ``column -> values``: every combination is a cell.
    cells : tuple
        The cells, each built once when the file was read.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from toolkit import load_config
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "sweep.toml"
    >>> _ = path.write_text('scenario = "paper"\nmethod = "lqr"\nsteps = 50\nseeds = 2\n[grid]\nnoise = [0.0, 0.1]\n')
    >>> config = load_config(path)
    >>> config.columns, config.seeds, len(config.cells)
    (['noise'], (0, 1), 2)
    """
    path: Path
    scenario: str
    seeds: tuple
    block: int
    grid: dict
    cells: tuple = field(default_factory=tuple)

    @property
    def columns(self) -> list[str]:
        return list(self.grid)


def load_config(path) -> SweepConfig:
    r"""Read and check a sweep file (TOML; the module docstring gives its keys).

    Every cell is built once (scenario and method) so that a bad value fails here, before any work.

    Parameters
    ----------
    path : str or Path
        The sweep file.

    Returns
    -------
    SweepConfig
        The grid, the seeds and the cells.

    Raises
    ------
    InputError
        If the file cannot be read, a key is unknown, or a value is malformed; the message names the
        key and the value.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from toolkit import load_config
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "sweep.toml"
    >>> _ = path.write_text('scenario = "paper"\nmethod = "lqr"\nsteps = 50\nseeds = 2\n[grid]\nnoise = [0.0, 0.1]\n')
    >>> [cell.values for cell in load_config(path).cells]
    [{'noise': 0.0}, {'noise': 0.1}]
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"--config: cannot read {str(path)!r} ({exc.strerror})") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"--config {path}: not a valid TOML file ({exc})") from exc
    unknown = set(raw) - set(TOP_LEVEL)
    if unknown:
        raise InputError(f"{path}: unknown keys {sorted(unknown)}; expected some of {list(TOP_LEVEL)}")
    scenario = raw.get("scenario", "episodic")
    if scenario not in SCENARIOS:
        raise InputError(f"{path}: scenario: expected one of {sorted(SCENARIOS)}, got {scenario!r}")
    seeds = raw.get("seeds", 10)
    if isinstance(seeds, bool) or not isinstance(seeds, (int, list)):
        raise InputError(f"{path}: seeds: expected a list of seeds or a count, got {seeds!r}")
    if isinstance(seeds, int):
        seeds = list(range(check_nonnegative_int("seeds", seeds, minimum=1)))
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise InputError(f"{path}: seeds: expected non-negative integers, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise InputError(f"{path}: seeds: expected each seed once, got {seeds!r}")
    block = check_nonnegative_int("block", raw.get("block", DEFAULT_BLOCK), minimum=1)
    params = raw.get("params", {})
    grid = raw.get("grid", {})
    for name, table in (("params", params), ("grid", grid)):
        if not isinstance(table, dict):
            raise InputError(f"{path}: [{name}]: expected a table, got {table!r}")
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise InputError(f"{path}: grid.{name}: expected a non-empty list of values, got {values!r}")
        if len({json.dumps(v, sort_keys=True, default=str) for v in values}) != len(values):
            raise InputError(f"{path}: grid.{name}: expected each value once, got {values!r}")
        if name in ("method", "env") and not all(isinstance(v, str) for v in values):
            raise InputError(f"{path}: grid.{name}: expected names (strings), got {values!r}")
    base = {"method": raw.get("method", "critic")}
    if not isinstance(base["method"], str):
        raise InputError(f"{path}: method: expected a method name (a string), got {base['method']!r}")
    if "steps" in raw:
        base["steps"] = check_nonnegative_int(f"{path}: steps", raw["steps"], minimum=1)
    if "env" in grid and ("steps" in raw or "steps" in grid):
        raise InputError(f"{path}: steps: an environment file sets the number of steps (its rows); expected no "
                         f"steps beside grid.env, got steps = {raw.get('steps', grid.get('steps'))!r}")
    methods = [registry.resolve(m) for m in grid.get("method", [base["method"]])]
    method_names = set().union(*(_method_param_names(m) for m in methods))
    allowed = set(GRID_NAMES) | method_names
    bad = [name for name in grid if name not in allowed]
    if bad:
        raise InputError(f"{path}: grid: unknown parameters {bad}; expected some of {sorted(allowed)}")
    for name in params:
        if name in grid:
            raise InputError(f"{path}: {name!r} is both in [params] and in [grid]")
    cells = []
    names = list(grid)
    built = {}
    for index, combo in enumerate(itertools.product(*(grid[n] for n in names))):
        values = dict(zip(names, combo))
        merged = {**base, **values}
        method = registry.resolve(merged["method"])
        noise = merged.get("noise")
        if noise is not None:
            if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not noise >= 0:
                raise InputError(f"{path}: noise: expected a number >= 0, got {noise!r}")
            noise = check_nonnegative("noise", noise)
        overrides = {k: merged[k] for k in SCENARIO_GRID_NAMES if k in merged}
        env = merged.get("env", "paper")
        files = {}
        if env != "paper":
            file = Path(env) if Path(env).is_absolute() else (path.resolve().parent / env)
            overrides["env_file"] = str(file.resolve())
            files["env"] = _file_digest(path, env, file)
        cell_params = {**params, **{k: v for k, v in values.items() if k not in GRID_NAMES}}
        foreign = sorted(set(cell_params) - _method_param_names(method))
        if foreign:
            raise InputError(f"{path}: method {method!r} has no parameters {foreign} (cell {values})")
        skey = json.dumps(overrides, sort_keys=True)
        try:
            if skey not in built:
                built[skey] = build_scenario(scenario, **overrides)
            check_method_params(method, cell_params, registry.defaults(method))
            registry.check_params(method, built[skey], cell_params)
        except InputError as exc:
            raise InputError(f"{path}: cell {values}: {exc}") from None
        resolved = {k: v for k, v in asdict(built[skey].spec).items() if k not in ("env_file", "name")}
        inputs = json.loads(json.dumps({  # the settings as resolved (defaults included) and the code's identity
            "scenario": scenario, "method": method,
            "noise": registry.spec(method).default_noise if noise is None else noise,
            "settings": resolved, "params": {**registry.defaults(method), **cell_params},
            "files_sha256": files, "version": __version__, "code_sha256": code_identity()},
            sort_keys=True, default=str))
        key = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]
        cells.append(Cell(index=index, values=values, method=method, noise=noise, scenario_overrides=overrides,
                          params=cell_params, key=key, inputs=inputs))
    return SweepConfig(path=path, scenario=scenario, seeds=tuple(seeds), block=block, grid=grid, cells=tuple(cells))


def _file_digest(path: Path, written: str, file: Path) -> str:
    """The SHA-256 of an input file's bytes: a chunk is reused by what the file holds, not where it is."""
    try:
        return hashlib.sha256(file.read_bytes()).hexdigest()
    except OSError as exc:
        raise InputError(f"{path}: grid.env: cannot read the environment file {written!r} ({exc.strerror})") from None


def file_digest(file) -> str:
    return hashlib.sha256(Path(file).read_bytes()).hexdigest()


def _method_param_names(method: str) -> set:
    return set(registry.defaults(method))
