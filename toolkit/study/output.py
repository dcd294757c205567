"""Writing a run to disk: ``trace.csv`` (one row per step) and ``summary.json`` (settings and metrics)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.scenarios import Scenario
from ..truth.stability import spectral_radius
from .run import RunResult

__all__ = ["SUMMARY_KEYS", "summary", "write_trace", "write_summary", "prepare_out_dir", "atomic_write_text",
           "write_inner_log"]

SUMMARY_KEYS = ("method", "scenario", "seed", "steps", "warmup", "K1_relerr_median", "K1_relerr_p95",
                "K2_relerr_median_excited", "K2_relerr_p95_excited", "settle_step", "frozen_subopt_median",
                "frozen_subopt_p95", "unstable_steps", "cost", "cost_lqr", "cost_opt", "cost_ratio", "K2_relerr_median",
                "K2_relerr_p95", "K1_relerr_median_frozen", "K1_relerr_median_forward", "wall_s")
"""Top-level keys of ``summary.json`` that scripts can rely on."""


def prepare_out_dir(path) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out: cannot create the directory {str(out)!r} ({exc.strerror})") from exc
    if not os.access(out, os.W_OK):
        raise InputError(f"--out: the directory {str(out)!r} is not writable")
    return out


def atomic_write_text(path: Path, text: str) -> None:
    """Write to a temporary name in the same directory, then rename: never a half-written file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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
        "method": result.method,
        "scenario": spec.name,
        "seed": result.seeds[b],
        "steps": scenario.steps,
        "warmup": spec.warmup,
        **metrics,
        "wall_s": result.wall_s,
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
