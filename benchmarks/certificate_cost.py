"""The time to certify a 26 000-step run of n = 2 (target: under 1 s).

    python benchmarks/certificate_cost.py

Two schedules of 26 000 steps, n = 2, m = 2, each certified in full (frozen radii, window growth of the
transition matrix, the time-varying Lyapunov certificate, Desoer's condition) by
:func:`toolkit.truth.certificate.certify_gains`, best of 5 after one warm-up call (compilation excluded):

* ``optimal``: a 2-D environment whose two axes follow profile (53) a quarter period apart, with a
  coupling of 0.02, under its time-varying optimal gains K1 (backward Riccati (9) of the ``episodic``
  reference, S1 = I, R1 = 0.2 I) -- a stable schedule, certified;
* ``growing``: the counter-example of docs/topics/certificate.md (frozen-stable, the state grows) --
  the expensive case, because no window contracts and every window length up to the peak's is searched.

Prints one JSON object per line.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

STEPS = 26000


def optimal_schedule():
    from toolkit.model.scenarios import build_scenario
    from toolkit.truth.ground_truth import cached_ground_truth

    k = np.arange(STEPS, dtype=float)
    cols = {}
    for axis, phase in ((1, 0.0), (2, np.pi / 2)):
        s = 0.1 * (np.sin(5e-4 * k + phase) + 1.1)  # (53)
        cols[f"Ae_{axis}_{axis}"], cols[f"Be_{axis}_{axis}"] = 1.0 - 0.004 / s, -0.01 / s
    cols["Ae_1_2"], cols["Ae_2_1"] = np.full(STEPS, 0.02), np.full(STEPS, -0.02)
    cols["Be_1_2"] = cols["Be_2_1"] = np.zeros(STEPS)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "env.csv"
        names = sorted(cols)
        rows = np.column_stack([cols[c] for c in names])
        path.write_text(",".join(names) + "\n" + "\n".join(",".join(map(repr, r)) for r in rows.tolist()) + "\n")
        sc = build_scenario("episodic", env_file=str(path), S1=np.eye(2).tolist(), R1=(0.2 * np.eye(2)).tolist(),
                            x0=[0.4, 0.4], p0=[0.4, 0.4], U=(0.99 * np.eye(2)).tolist(), G=np.eye(2).tolist())
        K = cached_ground_truth(sc.problem).K_opt
    n = 2
    return sc.problem.A[:, :n, :n], sc.problem.B[:, :n], K, sc.problem.A[0, n:, n:]


def growing_schedule():
    A0, K0 = np.array([[0.9, 2.0], [0.0, 0.9]]), 4.0 * np.eye(2)
    c, s = np.cos(np.pi / 2 * np.arange(STEPS)), np.sin(np.pi / 2 * np.arange(STEPS))
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    Rt = np.swapaxes(R, 1, 2)
    return R @ A0 @ Rt, np.broadcast_to(0.1 * np.eye(2), (STEPS, 2, 2)).copy(), R @ K0 @ Rt, None


def main() -> None:
    from toolkit.truth.certificate import certify_gains

    for name, build in (("optimal", optimal_schedule), ("growing", growing_schedule)):
        Ae, Be, K, U = build()
        cert = certify_gains(Ae, Be, K, U=U)  # compile or load the kernels
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            cert = certify_gains(Ae, Be, K, U=U)
            best = min(best, time.perf_counter() - t0)
        print(json.dumps({"schedule": name, "steps": STEPS, "n": 2, "certify_s": round(best, 4),
                          "target_s": 1.0, "certified": cert.certified, "constant": cert.constant,
                          "rate": cert.rate, "transition_contracts": cert.transition.contracts,
                          "transition_constant": cert.transition.constant, "transition_rate": cert.transition.rate, "frozen_unstable_steps": cert.frozen_unstable_steps,
                          "worst_window": [cert.transition.worst_start, cert.transition.window,
                                           cert.transition.contraction]}), flush=True)


if __name__ == "__main__":
    main()
