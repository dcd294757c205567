"""The targets of issue 11 for a method, measured: cost ratio, K1/K2 errors, settle step, unstable
steps, K2 late in ``paper --steps 2600``, re-learning after the abrupt changes of ``envs/abrupt.csv``.

    python benchmarks/issue11.py [--method critic] [--seeds 20] [--case episodic ...] [--noise S] [--param NAME=VALUE]

Conventions (those of ``toolkit.study.metrics``): K errors are relative Frobenius errors against the
backward-Riccati gains; per seed the median / 95th percentile (``inverted_cdf``) over the steps after
the warm-up, K2 over *all* those steps (not only the excited ones); ``cost_ratio`` = (44) of the run /
(44) of the noise-free time-varying LQR from the same x0 and reference (``occ simulate --method lqr
--noise 0``); settle step: the first step after which K1 error stays below 5 %; unstable: steps after
the warm-up whose frozen closed loop is unstable; re-learning: steps after a change until K1 error
stays below 5 % for the 1000 steps after it. Across seeds: medians, the worst seed's p95, the median
seed's settle step.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from toolkit.model.scenarios import build_scenario
from toolkit.study.run import run

ENV_ABRUPT = str(Path(__file__).resolve().parents[1] / "envs" / "abrupt.csv")
CASES = {
    "paper": dict(name="paper"),
    "paper2600": dict(name="paper", steps=2600),
    "episodic": dict(name="episodic"),
    "abrupt": dict(name="episodic", env_file=ENV_ABRUPT),
}
LATE = {"paper2600": (1500, 2599)}
CHANGES = {"abrupt": (2000, 4000)}
RELEARN_WINDOW = 1000


def _q(v, pct):
    return float(np.percentile(v, pct, method="inverted_cdf"))


def _settle(e1):
    bad = np.nonzero(~(e1 < 0.05))[0]
    return 0 if bad.size == 0 else (None if bad[-1] == e1.size - 1 else int(bad[-1] + 1))


def measure(case: str, method: str, seeds, noise=None, params=None) -> dict:
    sc = build_scenario(**CASES[case])
    cost_opt = run(sc, "lqr", seeds=(0,), noise=0.0).metrics[0]["cost"]
    res = run(sc, method, seeds=seeds, noise=noise, params=params)
    after = np.arange(sc.steps) >= sc.spec.warmup
    rows = []
    for b, (s, m) in enumerate(zip(res.scores, res.metrics)):
        e1, e2, sub = (np.asarray(a) for a in s[:3])  # the K1 errors against the frozen and forward gains follow
        row = dict(cost_ratio=m["cost"] / cost_opt, K1_med=_q(e1[after], 50), K1_p95=_q(e1[after], 95),
                   K2_med=_q(e2[after], 50), settle=_settle(e1), unstable=int(np.sum(~np.isfinite(sub[after]))),
                   sigma_rms=float(np.sqrt(np.mean(res.trace.e[:, b] ** 2) / max(res.noise_sigma ** 2, 1e-300)))
                   * res.noise_sigma)
        if case in LATE:
            a, z = LATE[case]
            row["K2_late"] = _q(e2[a:z + 1], 50)
        if case in CHANGES:
            rel = []
            for ch in CHANGES[case]:
                st = _settle(e1[ch:ch + RELEARN_WINDOW])
                rel.append(np.inf if st is None else st)
            row["relearn"] = max(rel)
        rows.append(row)
    settles = sorted(np.inf if r["settle"] is None else r["settle"] for r in rows)
    out = dict(case=case, method=res.method, seeds=len(rows), noise=res.noise_sigma, cost_opt=cost_opt,
               cost_ratio=float(np.median([r["cost_ratio"] for r in rows])),
               K1_med=float(np.median([r["K1_med"] for r in rows])), K1_med_worst=max(r["K1_med"] for r in rows),
               K1_p95_worst=max(r["K1_p95"] for r in rows), K2_med=float(np.median([r["K2_med"] for r in rows])),
               settle_median=settles[(len(settles) - 1) // 2], settle_worst=settles[-1],
               unstable=sum(r["unstable"] for r in rows),
               sigma_rms=float(np.median([r["sigma_rms"] for r in rows])), wall_s=round(res.wall_s, 2))
    if case in LATE:
        out["K2_late_median"] = float(np.median([r["K2_late"] for r in rows]))
        out["K2_late_worst"] = max(r["K2_late"] for r in rows)
    if case in CHANGES:
        rl = sorted(r["relearn"] for r in rows)
        out["relearn_median"], out["relearn_worst"] = rl[(len(rl) - 1) // 2], rl[-1]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", default="critic")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--case", action="append", choices=sorted(CASES), default=None)
    ap.add_argument("--noise", type=float, default=None)
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    params = {k: json.loads(v) for k, v in (p.split("=", 1) for p in args.param)}
    for case in args.case or list(CASES):
        out = measure(case, args.method, range(args.seeds), args.noise, params)
        print(json.dumps({k: (round(v, 5) if isinstance(v, float) and np.isfinite(v) else
                              (str(v) if isinstance(v, float) else v)) for k, v in out.items()}))


if __name__ == "__main__":
    main()
