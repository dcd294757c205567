"""Writing a run to disk: ``trace.csv`` (one row per step) and ``summary.json`` (settings and metrics)."""

from __future__ import annotations

import ctypes
import glob
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.scenarios import Scenario
from ..truth.stability import spectral_radius
from .certify import run_summary_certificate
from .ownership import MARKER, check_out, claim, read_marker, write_marker
from .run import RunResult

__all__ = ["SUMMARY_KEYS", "summary", "write_trace", "write_summary", "prepare_out_dir", "atomic_write_text",
           "write_inner_log", "ResultSet", "SIMULATE_FILES"]

SIMULATE_FILES = ("trace.csv", "summary.json", "inner.csv")
"""The files of an ``occ simulate`` result set."""

SUMMARY_KEYS = ("status", "method", "scenario", "seed", "steps", "warmup", "K1_relerr_median", "K1_relerr_p95",
                "K2_relerr_median_excited", "K2_relerr_p95_excited", "settle_step", "frozen_subopt_median",
                "frozen_subopt_p95", "unstable_steps", "cost", "cost_lqr", "cost_opt", "cost_ratio", "K2_relerr_median",
                "K2_relerr_p95", "K1_relerr_median_frozen", "K1_relerr_median_forward", "wall_s", "certificate")
"""Top-level keys of ``summary.json`` that scripts can rely on. ``certificate``: the stability certificate
of the applied gain schedule on the scenario's environment (:meth:`toolkit.truth.certificate.Certificate.as_dict`:
``certified``, ``constant``, ``rate``, ``worst_window``, ...); ``unstable_steps`` stays the frozen count."""


def prepare_out_dir(path, kind: str = "sweep", entries=("cells", "figures", "metrics.csv", "sweep.json")) -> Path:
    """Create ``path`` (a folder that is written file by file, as a sweep's resume store) after the
    ownership rule of :mod:`toolkit.study.ownership` (a folder holding anything else is refused), or raise
    an :class:`InputError` naming ``--out``."""
    return claim(path, kind, entries)


def _umask() -> int:
    """The process's umask, read without changing it where Linux allows (``/proc/self/status``)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _apply_umask(path: Path) -> None:
    """``mkstemp``/``mkdtemp`` create 0600/0700; give the files and folders the user's umask instead."""
    mask = _umask()
    if path.is_dir():
        for root, dirs, files in os.walk(path):
            os.chmod(root, 0o777 & ~mask)
            for f in files:
                os.chmod(os.path.join(root, f), 0o666 & ~mask)
    else:
        os.chmod(path, 0o666 & ~mask)


def atomic_write_text(path: Path, text: str) -> None:
    """Write to a temporary name in the same directory, then rename: never a half-written file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        _apply_umask(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ---------------------------------------------------------------------------------------------------
# a result set: one folder, swapped in whole

_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where
    the system has no such call (the caller falls back to two renames)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    AT_FDCWD = -100
    if renameat2(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (38, 22, 95):  # ENOSYS, EINVAL, EOPNOTSUPP: not supported here
        return False
    raise OSError(err, os.strerror(err), str(a))


def _swap_in(new: Path, out: Path) -> None:
    """Make the folder ``new`` the folder ``out`` (its old content removed). With ``renameat2`` the swap
    is one step; without, ``out`` is missing for the instant between two renames (never mixed)."""
    if out.exists() and _exchange(new, out):
        shutil.rmtree(new, ignore_errors=True)  # new now holds the old set
        return
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{os.getpid()}-", dir=out.parent))
        write_marker(old, "temporary", ["set"])
        os.rename(out, old / "set")
        os.rename(new, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(new, out)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_temporaries(out: Path) -> None:
    """Remove the temporary folders of earlier runs into ``out`` whose process is gone (a SIGKILL runs
    no code, so its temporary folder can only be removed by the next run): only folders that hold the
    toolkit's ``temporary`` marker (:mod:`toolkit.study.ownership`), never one guessed from its name."""
    for entry in out.parent.glob(f".{glob_escape(out.name)}.*"):
        parts = entry.name[len(out.name) + 2:].split("-")
        if entry.is_dir() and len(parts) >= 2 and parts[0] in ("tmp", "old") and parts[1].isdigit():
            record = read_marker(entry)
            if record is None or record["kind"] != "temporary":
                continue
            if int(parts[1]) != os.getpid() and not _pid_alive(int(parts[1])):
                shutil.rmtree(entry, ignore_errors=True)


def glob_escape(name: str) -> str:
    return glob.escape(name)


class ResultSet:
    """The files of one run (``occ simulate``, ``occ reproduce``) as one unit.

    :meth:`begin` checks ``out`` by the ownership rule (:func:`toolkit.study.ownership.check_out`: empty,
    or an earlier set of the same ``kind`` proven by its marker), replaces that set by one whose status file says ``"status": "running"`` (so an
    interrupted run never leaves the earlier set looking current), and returns a fresh temporary folder
    beside ``out`` (``.NAME.tmp-PID-XXXX``). :meth:`commit` swaps that folder in whole;
    :meth:`fail` swaps in a set holding only the status file with the status and the reason (a
    diverged run: the step and the state's size). Every exit path that runs code removes the
    temporary folder; a SIGKILL leaves it, and the next run into ``out`` removes it.
    """

    def __init__(self, out, status_file: str, kind: str):
        self.out = Path(out)
        self.status_file = status_file
        self.kind = kind
        self.tmp: Path | None = None

    def _fresh(self) -> Path:
        try:
            folder = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-{os.getpid()}-", dir=self.out.parent))
            write_marker(folder, "temporary", [])
            return folder
        except OSError as exc:
            raise InputError(f"--out: cannot write beside {str(self.out)!r} ({exc.strerror})") from None

    def _mark(self, folder: Path) -> None:
        """The folder becomes a set of this kind: its marker lists what it holds."""
        write_marker(folder, self.kind, [e.name for e in folder.iterdir() if e.name != MARKER])
        _apply_umask(folder)

    def _swap_status(self, data: dict) -> None:
        folder = self._fresh()
        try:
            (folder / self.status_file).write_text(json.dumps(_json_safe(data), indent=2, allow_nan=False) + "\n")
            self._mark(folder)
            _swap_in(folder, self.out)
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    def begin(self, info: dict | None = None) -> Path:
        out = check_out(self.out, self.kind, whole=True)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out: cannot create the directory {str(out.parent)!r} ({exc.strerror})") from None
        if not os.access(out.parent, os.W_OK):
            raise InputError(f"--out: the directory {str(out.parent)!r} is not writable")
        _remove_stale_temporaries(out)
        self._swap_status({"status": "running", "pid": os.getpid(), **(info or {})})
        self.tmp = self._fresh()
        return self.tmp

    def commit(self) -> None:
        self._mark(self.tmp)
        _swap_in(self.tmp, self.out)
        self.tmp = None

    def fail(self, status: str, **info) -> None:
        self.discard()
        self._swap_status({"status": status, **info})

    def discard(self) -> None:
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None


def _names(prefix: str, shape: tuple) -> list[str]:
    if all(s == 1 for s in shape):
        return [prefix]
    idx = np.ndindex(*shape)
    return [prefix + "_" + "_".join(str(i + 1) for i in ix) for ix in idx]


def _json_safe(value):
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    if isinstance(value, (np.integer,)):
        return int(value)
    return value


def summary(result: RunResult, scenario: Scenario, b: int = 0) -> dict:
    """The summary of run b of a batch: the keys of :data:`SUMMARY_KEYS` first, then settings and diagnostics."""
    spec = scenario.spec
    metrics = result.metrics[b]
    out = {
        "status": "complete",
        "method": result.method,
        "scenario": spec.name,
        "seed": result.seeds[b],
        "steps": scenario.steps,
        "warmup": spec.warmup,
        **metrics,
        "wall_s": result.wall_s,
        "certificate": run_summary_certificate(scenario.problem, result.trace.K[:, b]),
        "peak_abs_x": float(np.max(np.abs(result.trace.x[:, b]))),
        "peak_abs_f": float(np.max(np.abs(result.trace.f[:, b]))),
        **({} if result.robot is None else {
            "tracking_rms_m": result.robot.tracking_rms_m,
            "tracking_max_m": result.robot.tracking_max_m,
            "torque_peak_Nm": result.robot.torque_peak_Nm,
            "torque_limited_inner_steps": result.robot.torque_limited_steps,
            "torque_peak_per_joint_Nm": result.robot.torque_peak_per_joint_Nm,
            "torque_peak_ratio": result.robot.torque_peak_ratio,
            "inner_loop": result.robot.inner_loop,
            "param_error_initial": result.robot.param_error_initial,
            "param_error_final": result.robot.param_error_final,
            "base_param_error_initial": result.robot.base_param_error_initial,
            "base_param_error_final": result.robot.base_param_error_final,
            "lyapunov_margin_min": result.robot.lyapunov_margin_min,
            "K1_relerr_median_loop": result.robot.K1_relerr_median_loop,
            "loop_lqr_apart_median": result.robot.loop_lqr_apart_median,
            "loop_memory_rel_median": result.robot.loop_memory_rel_median,
            "loop_full_Ks_apart_median": result.robot.loop_full_Ks_apart_median,
            "loop_full_Kf_median": result.robot.loop_full_Kf_median,
            "robot_settings": result.robot_settings,
        }),
        "noise_sigma": result.noise_sigma,
        "method_params": result.params,
        "diagnostics": result.diagnostics[b],
        "settings": {
            "sample_time_s": spec.sample_time,
            "S1": scenario.weights.S1, "R1": scenario.weights.R1,
            "U": scenario.ref.U, "G": scenario.ref.G, "p0": scenario.ref.p0, "x0": scenario.x0,
            "retrigger": spec.retrigger, "env": scenario.env.name if spec.env_file is None else spec.env_file,
        },
    }
    return _json_safe(out)


def write_inner_log(path: Path, result: RunResult) -> None:
    """``inner.csv``: the robot at the inner rate (``t,x_ee,y_ee,x_r,f,f_target,tau1,tau2``)."""
    inner = result.robot.inner
    cols = list(inner)
    data = np.column_stack([inner[c] for c in cols])
    lines = [",".join(cols)] + [",".join(map(repr, row)) for row in data.tolist()]
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_summary(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def write_trace(path: Path, result: RunResult, scenario: Scenario, b: int = 0) -> None:
    """``trace.csv``: ``k,t,x,p,xd,f,K1,K2,K1_opt,K2_opt,Ae,Be`` then ``e,rho_cl,frozen_subopt``.

    ``K1,K2`` are the gains the method applied at step k (``f = -K1 x - K2 p + e``, (50)),
    ``K1_opt,K2_opt`` the backward-Riccati gains (9), ``rho_cl`` the frozen closed-loop spectral
    radius of the applied gain. Vector quantities get one column per entry (``x_1``, ``K1_1_2``...).
    Numbers are written with ``repr`` (shortest round-trip), so equal runs give equal bytes.
    """
    tr, pb, env = result.trace, scenario.problem, scenario.env
    n = pb.n
    N = tr.steps
    K = tr.K[:, b]
    K_opt = result.truth.K_opt
    t = np.arange(N) * scenario.spec.sample_time
    rho = spectral_radius(pb.A - pb.B @ K)
    sub = result.scores[b].frozen_subopt
    blocks = [
        (["k"], np.arange(N)[:, None]),
        (["t"], t[:, None]),
        (_names("x", (n,)), tr.x[:, b]),
        (_names("p", tr.p.shape[1:]), tr.p),
        (_names("xd", (n,)), tr.xd),
        (_names("f", tr.f.shape[2:]), tr.f[:, b]),
        (_names("K1", K[:, :, :n].shape[1:]), K[:, :, :n].reshape(N, -1)),
        (_names("K2", K[:, :, n:].shape[1:]), K[:, :, n:].reshape(N, -1)),
        (_names("K1_opt", K_opt[:, :, :n].shape[1:]), K_opt[:, :, :n].reshape(N, -1)),
        (_names("K2_opt", K_opt[:, :, n:].shape[1:]), K_opt[:, :, n:].reshape(N, -1)),
        (_names("Ae", env.Ae.shape[1:]), env.Ae.reshape(N, -1)),
        (_names("Be", env.Be.shape[1:]), env.Be.reshape(N, -1)),
        (_names("e", tr.e.shape[2:]), tr.e[:, b]),
        (["rho_cl"], rho[:, None]),
        (["frozen_subopt"], sub[:, None]),
    ]
    if result.robot is not None:  # the robot at the start of each step (outer rate)
        rt = result.robot
        nv = rt.q.shape[1]
        blocks += [([f"q{j + 1}" for j in range(nv)], rt.q), ([f"dq{j + 1}" for j in range(nv)], rt.dq),
                   ([f"tau{j + 1}" for j in range(nv)], rt.tau), (["x_ee", "y_ee", "z_ee"][:rt.x_ee.shape[1]], rt.x_ee)]
    header = [h for names, _ in blocks for h in names]
    data = np.concatenate([np.asarray(v, dtype=float) for _, v in blocks], axis=1)
    lines = [",".join(header)]
    for k, row in enumerate(data.tolist()):
        row[0] = k
        lines.append(",".join(map(repr, row)))
    atomic_write_text(path, "\n".join(lines) + "\n")
