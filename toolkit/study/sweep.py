"""Parameter sweeps: a grid of settings x seeds, run in chunks on local processes or a Dask cluster.

The sweep file (TOML) and its grid columns: :mod:`toolkit.study.sweep_config`, which reads and checks it.

Each chunk (one cell, up to ``block`` seeds) is one :func:`toolkit.study.run.run` call without traces. Its
rows are saved in ``DIR/cells/<cell>/`` as soon as it finishes, so an interrupted sweep resumes where
it stopped; ``DIR/metrics.csv`` (one row per cell and seed: the grid columns, ``seed``, and the metrics
of ``summary.json`` under the same names) and the figures are written at the end.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import lru_cache
from pathlib import Path

from ..errors import InputError
from ..model.scenarios import build_scenario
from ..progress import Progress
from ..shutdown import local_cores, worker_start
from ..validation import check_nonnegative_int
from .figures import sweep_heatmap, sweep_lines
from .certify import CERTIFICATE_COLUMNS, flat_certificate, seed_certificates
from .metrics import METRIC_KEYS
from .output import _json_safe, atomic_write_text, prepare_out_dir
from .run import run
from .sweep_config import Cell, SweepConfig, file_digest

__all__ = ["ChunkError", "plan", "run_sweep", "run_chunk", "write_metrics", "read_metrics", "connect"]


class ChunkError(RuntimeError):
    """A chunk failed where it ran (a worker without this package, a bug): names the cell and seeds.
    The chunks finished before it are saved; running the sweep again resumes from them."""

    def __init__(self, chunk: dict, exc: BaseException):
        super().__init__(f"the chunk of cell {chunk['values']} (seeds {chunk['seeds'][0]}..{chunk['seeds'][-1]}) "
                         f"failed: {type(exc).__name__}: {exc}")


def done_seeds(config: SweepConfig, out: Path, notes: list | None = None) -> dict:
    """For each cell (by key) the seeds whose rows are already in ``out/cells/<cell>/`` and pass both
    checks of :func:`_cell_rows`; ``notes`` (a list) receives one line per chunk that did not."""
    return {cell.key: {row["seed"] for row in _cell_rows(out, cell, notes)} for cell in config.cells}


def plan(config: SweepConfig, out: Path, done: dict | None = None) -> list[dict]:
    """The chunks still to run: each cell's seeds not yet done (:func:`done_seeds`), ``block`` at a time."""
    done = done_seeds(config, out) if done is None else done
    chunks = []
    for cell in config.cells:
        todo = [s for s in config.seeds if s not in done[cell.key]]
        for i in range(0, len(todo), config.block):
            chunks.append({"scenario": config.scenario, "overrides": cell.scenario_overrides, "method": cell.method,
                           "params": cell.params, "noise": cell.noise, "seeds": todo[i:i + config.block],
                           "cell": cell.key, "values": cell.values, "inputs": cell.inputs, "threads": None})
    return chunks


@lru_cache(maxsize=4)
def _scenario(name: str, overrides_json: str, files_json: str = "{}"):
    """The chunk's scenario, cached by its settings and by the content hash of its files (``files_json``):
    an env file edited in place is a new scenario, not the cached one of the same path."""
    return build_scenario(name, **json.loads(overrides_json))


def _scenario_of(chunk: dict):
    files = json.dumps(chunk.get("inputs", {}).get("files_sha256", {}), sort_keys=True)
    return _scenario(chunk["scenario"], json.dumps(chunk["overrides"], sort_keys=True), files)


def run_chunk(chunk: dict) -> dict:
    """Run one chunk (a cell and some seeds) and return its rows; the unit of work of local
    processes and Dask workers alike (plain data in, plain data out)."""
    threads = chunk.get("threads")
    if threads is None:
        threads = _dask_worker_threads()
    env_file = chunk["overrides"].get("env_file")
    expected = chunk.get("inputs", {}).get("files_sha256", {}).get("env")
    if env_file is not None and expected is not None:
        if file_digest(env_file) != expected:  # the rows must be those of the file the inputs name
            raise InputError(f"grid.env: the environment file {env_file!r} changed while the sweep ran")
    scenario = _scenario_of(chunk)
    result = run(scenario, chunk["method"], chunk["seeds"], params=chunk["params"], noise=chunk["noise"],
                 traces=False, block=len(chunk["seeds"]), threads=threads)
    # the certificate of each seed's applied gains (the per-step path keeps them; beside the frozen count)
    certs = seed_certificates(scenario, chunk["method"], result.seeds, params=chunk["params"], noise=chunk["noise"])
    rows = [{"seed": s, **m, **flat_certificate(c)} for s, m, c in zip(result.seeds, result.metrics, certs)]
    return {"cell": chunk["cell"], "values": chunk["values"], "inputs": chunk.get("inputs", {}), "rows": rows,
            "wall_s": result.wall_s, "seed_steps": len(result.seeds) * scenario.steps}


def _dask_worker_threads():
    """1 inside a Dask worker (its own threads run several chunks at once), else None (one per core)."""
    try:
        from distributed import get_worker  # lazy: Dask is optional (the `dask` extra), 1.4 s to import

        get_worker()
    except (ImportError, ValueError):
        return None
    return 1


def _cell_dir(out: Path, key: str) -> Path:
    return out / "cells" / key


def _checksum(content: dict) -> str:
    """SHA-256 of a chunk's content (its values, inputs and rows) in a canonical JSON form."""
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _cell_rows(out: Path, cell: Cell, notes: list | None = None) -> list[dict]:
    """The rows of the cell's saved chunks that pass two checks: the chunk's ``inputs`` equal the cell's
    (settings, input files' content, package version) and its ``checksum`` matches its content. A chunk
    that fails either is removed (its seeds run again) and ``notes`` says which and why."""
    rows = []
    folder = _cell_dir(out, cell.key)
    if not folder.is_dir():
        return rows
    for file in sorted(folder.glob("*.json")):
        why = None
        try:
            data = json.loads(file.read_text())
            content = {k: data[k] for k in ("values", "inputs", "rows")}
            if data.get("checksum") != _checksum(content):
                why = "its checksum does not match its content (edited or damaged)"
            elif content["inputs"] != cell.inputs:
                why = "its inputs differ from this sweep's (a setting, an input file or the package version)"
            else:
                chunk_rows = [{k: _from_json(v) for k, v in row.items()} for row in content["rows"]]
                if not all(isinstance(r.get("seed"), int) for r in chunk_rows):
                    why = "its rows have no seed"
        except (OSError, ValueError, KeyError, AttributeError, TypeError):
            why = "it is not a readable chunk file"
        if why is None:
            rows.extend(chunk_rows)
            continue
        if notes is not None:
            notes.append(f"rerun: chunk {file.relative_to(out)} of cell {cell.values}: {why}")
        try:
            file.unlink()
        except OSError:
            pass
    return rows


def _from_json(v):
    """Undo :func:`toolkit.output._json_safe` for the non-finite floats it writes as strings."""
    return float(v) if v in ("inf", "-inf", "nan") else v


def _save_chunk(out: Path, result: dict) -> None:
    folder = _cell_dir(out, result["cell"])
    folder.mkdir(parents=True, exist_ok=True)
    seeds = [r["seed"] for r in result["rows"]]
    name = hashlib.sha1(json.dumps(seeds).encode()).hexdigest()[:12] + ".json"
    content = json.loads(json.dumps(_json_safe({"values": result["values"], "inputs": result["inputs"],
                                                "rows": result["rows"]}), allow_nan=False))
    atomic_write_text(folder / name, json.dumps({**content, "checksum": _checksum(content)}))


def _foreign_cells(config: SweepConfig, out: Path) -> list[str]:
    """Folders of ``out/cells`` that belong to no cell of this sweep (their inputs changed)."""
    keys = {c.key for c in config.cells}
    folder = out / "cells"
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name not in keys) if folder.is_dir() else []


def connect(address: str, timeout: float = 10.0):
    """A ``distributed.Client`` for the scheduler at ``address``, or an :class:`InputError` saying why not."""
    try:
        from distributed import Client  # lazy: Dask is optional (the `dask` extra)
    except ImportError:
        raise InputError("--scheduler: Dask is not installed (pip install 'dask[distributed]')") from None
    if not isinstance(address, str) or not address.strip():
        raise InputError(f"--scheduler: expected an address such as tcp://host:8786, got {address!r}")
    try:
        client = Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler: cannot reach a Dask scheduler at {address!r} within {timeout:g} s ({exc})") from None
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        client.close()
        raise InputError(f"--scheduler: the scheduler at {address!r} has no workers ({exc})") from None
    return client


def run_sweep(config: SweepConfig, out, scheduler: str | None = None, workers: int | None = None,
              show_progress: bool = True, figures: bool = True, client=None) -> dict:
    r"""Run what is left of the sweep, then write ``metrics.csv``, ``sweep.json`` and the figures.

    Rows already in ``out`` for the same code and settings are reused; each chunk runs a block of
    seeds of one cell.

    Parameters
    ----------
    config : SweepConfig
        The sweep (:func:`load_config`).
    out : str or Path
        The output directory.
    scheduler : str, optional
        The address of a Dask cluster to run the chunks on.
    workers : int, optional
        Local processes (default: one per core; 1 runs in this process).
    show_progress : bool, optional
        Show a progress bar (True).
    figures : bool, optional
        Draw the figures (True).
    client : dask.distributed.Client, optional
        An existing Dask client instead of ``scheduler``.

    Returns
    -------
    dict
        A small summary: ``cells``, ``seeds``, ``rows``, ``chunks_run``, ``rows_reused``, ``diverged``,
        ``notes``, ``wall_s``, ``figures`` and ``where`` it ran.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from toolkit import load_config, run_sweep
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "sweep.toml").write_text('scenario = "paper"\nmethod = "lqr"\nsteps = 50\nseeds = 2\n'
    ...                                        '[grid]\nnoise = [0.0, 0.1]\n')
    >>> summary = run_sweep(load_config(folder / "sweep.toml"), folder / "out", workers=1, show_progress=False,
    ...                     figures=False)
    >>> summary["rows"], summary["diverged"], (folder / "out" / "metrics.csv").exists()
    (4, [], True)
    """
    out = prepare_out_dir(out)
    cores = local_cores()
    workers = cores if workers is None else check_nonnegative_int("--workers", workers, minimum=1)
    own_client = None
    if scheduler is not None and client is None:
        client = own_client = connect(scheduler)
    notes = []
    done = done_seeds(config, out, notes)
    foreign = _foreign_cells(config, out)
    if foreign:
        notes.append(f"not reused: {len(foreign)} folders of {out / 'cells'} hold chunks whose inputs match no cell "
                     "of this sweep (a setting, an input file's content or the package version changed)")
    chunks = plan(config, out, done)
    _write_status(config, out, {"status": "running", "pid": os.getpid()})
    (out / "metrics.csv").unlink(missing_ok=True)  # never a table of an earlier run beside a running one
    done_before = sum(len(seeds) for seeds in done.values())
    total_steps = sum(len(c["seeds"]) * _steps_of(config, c) for c in chunks)
    bar = Progress(total_steps, label=f"sweep {config.path.name}", enabled=show_progress)
    start = time.perf_counter()
    try:
        if client is not None:
            results = _on_dask(client, chunks)
        elif workers == 1 or len(chunks) <= 1:
            results = (run_chunk(dict(c, threads=None if workers == 1 else cores)) for c in chunks)  # errors as they are
        else:
            results = _on_processes(chunks, workers, max(1, cores // workers))
        for result in results:
            _save_chunk(out, result)
            bar.advance(result["seed_steps"])
    except BaseException as exc:
        _stopped(config, out, exc)
        raise
    finally:
        bar.close()
        if own_client is not None:
            own_client.close()
    try:
        rows = write_metrics(config, out)
        written = write_figures(config, rows, out / "figures") if figures else []
    except BaseException as exc:
        _stopped(config, out, exc)
        raise
    diverged = [r for r in rows if r.get("diverged_step") is not None]
    info = {"cells": len(config.cells), "seeds": len(config.seeds), "rows": len(rows), "chunks_run": len(chunks),
            "diverged": [{"cell": r["cell"], "seed": r["seed"], "step": r["diverged_step"]} for r in diverged],
            "rows_reused": done_before, "notes": notes, "wall_s": time.perf_counter() - start, "figures": written,
            "where": "dask " + str(scheduler or client) if client is not None else f"{workers} local processes"
            if workers > 1 and len(chunks) > 1 else "this process"}
    _write_status(config, out, {"status": "complete", "run": {k: v for k, v in info.items() if k != "figures"}})
    return info


def _stopped(config: SweepConfig, out: Path, exc: BaseException) -> None:
    """The sweep stopped (an interrupt, an error, a full disk): ``sweep.json`` says so; when even that
    cannot be written, it is removed with ``metrics.csv``, so that nothing claims to be running or current."""
    try:
        _write_status(config, out, {"status": "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed",
                                    "reason": f"{type(exc).__name__}: {exc}"})
    except BaseException:
        for name in ("sweep.json", "metrics.csv"):
            try:
                (out / name).unlink(missing_ok=True)
            except OSError:
                pass


def _write_status(config: SweepConfig, out: Path, status: dict) -> None:
    """``sweep.json``: the sweep's settings and cells with its ``status`` (running, failed, interrupted or
    complete); ``metrics.csv`` is current only beside ``"status": "complete"``."""
    atomic_write_text(out / "sweep.json", json.dumps(_json_safe({
        "status": status["status"], "config": str(config.path.resolve()), "scenario": config.scenario,
        "seeds": list(config.seeds), "grid": config.grid,
        "cells": [{"index": c.index, "key": c.key, "values": c.values, "method": c.method, "inputs": c.inputs}
                  for c in config.cells],
        **{k: v for k, v in status.items() if k != "status"}}), indent=2))


def _steps_of(config: SweepConfig, chunk: dict) -> int:
    return _scenario_of(chunk).steps


def _on_processes(chunks: list[dict], workers: int, threads: int):
    ctx = multiprocessing.get_context("spawn")  # a clean interpreter: no inherited threads or BLAS state
    with ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=ctx, initializer=worker_start,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(run_chunk, dict(c, threads=threads)): c for c in chunks}
        try:
            for fut in as_completed(futures):
                try:
                    yield fut.result()
                except Exception as exc:
                    raise ChunkError(futures[fut], exc) from exc
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


def _on_dask(client, chunks: list[dict]):
    from distributed import as_completed as finished  # lazy: Dask is optional (the `dask` extra)

    futures = {client.submit(run_chunk, c, pure=False): c for c in chunks}
    try:
        for fut in finished(list(futures)):
            try:
                yield fut.result()
            except Exception as exc:
                raise ChunkError(futures[fut], exc) from exc
    except BaseException:
        client.cancel(list(futures))
        raise


# ---------------------------------------------------------------------------------------------------
# the table


def _metric_keys() -> tuple:
    return METRIC_KEYS + CERTIFICATE_COLUMNS


def write_metrics(config: SweepConfig, out: Path) -> list[dict]:
    """``out/metrics.csv``: for each cell in grid order and each seed in the file's order, the grid
    columns, ``seed`` and the metrics. Returns the rows (values as Python objects)."""
    order = {s: i for i, s in enumerate(config.seeds)}
    rows = []
    for cell in config.cells:
        by_seed = {r["seed"]: r for r in _cell_rows(out, cell)}
        for seed in sorted(by_seed, key=lambda s: order.get(s, len(order) + s)):
            if seed in order:
                rows.append({"cell": cell.index, "method": cell.method, **cell.values, **by_seed[seed]})
    columns = ["cell"] + config.columns + ([] if "method" in config.grid else ["method"]) + ["seed"] + list(_metric_keys())
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_csv_value(row.get(c)) for c in columns])
    atomic_write_text(out / "metrics.csv", buf.getvalue())
    return rows


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    if isinstance(v, str):
        return v
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def read_metrics(path) -> list[dict]:
    """``metrics.csv`` back as dicts: numbers as int or float, empty as ``None``, JSON matrices as lists."""
    def parse(text: str):
        if text == "":
            return None
        for kind in (int, float):
            try:
                return kind(text)
            except ValueError:
                pass
        if text[:1] in "[{":
            try:
                return json.loads(text)
            except ValueError:
                return text
        return text

    with open(path, newline="") as fh:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(fh)]


# ---------------------------------------------------------------------------------------------------
# figures

PLOTTED = (("K1_relerr_median", "K1 relative error, median over steps"),
           ("frozen_subopt_p95", "frozen-time suboptimality, p95 over steps"),
           ("cost_ratio", "cost (44) / noise-free optimum cost_opt"))


def write_figures(config: SweepConfig, rows: list[dict], folder: Path) -> list[str]:
    """Metric against each grid column (median across seeds, 95 % bootstrap band of the median), and a
    heatmap of the median over each pair of columns. Returns the files written."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    varied = [name for name in config.columns if len(config.grid[name]) > 1]
    for name in varied:
        file = folder / f"vs_{name}.png"
        sweep_lines(rows, name, [o for o in varied if o != name], config.grid, PLOTTED, file,
                    title=f"{config.path.stem}: metrics against {name} ({len(config.seeds)} seeds)")
        written.append(str(file))
    for a, b in itertools.combinations(varied, 2):
        file = folder / f"heatmap_{a}_{b}.png"
        sweep_heatmap(rows, a, b, config.grid, PLOTTED[:2], file,
                      title=f"{config.path.stem}: median over seeds and other columns")
        written.append(str(file))
    return written
