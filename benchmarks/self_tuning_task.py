"""One method on tasks of the family, with its diagnostics (change detections, fallback trips, the gain's
relative standard error, the last exploration factor, rejected updates, the watchdog).

    python benchmarks/self_tuning_task.py FAMILY_SEED I,J,... [PARAMS_JSON [NOISE [TWO_AXIS_FRACTION [METHOD]]]]
"""
import sys, json
from toolkit.model.tasks import TaskFamily, draw_tasks
from toolkit.study.run import run
from toolkit.study.checks import case_statistics
fs, idx = int(sys.argv[1]), [int(x) for x in sys.argv[2].split(",")]
params = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
noise = float(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[4] != "-" else None
family = TaskFamily(two_axis_fraction=float(sys.argv[5])) if len(sys.argv) > 5 else TaskFamily()
method = sys.argv[6] if len(sys.argv) > 6 else "self-tuning"
tasks = draw_tasks(family, fs, max(idx) + 1)
for i in idx:
    t = tasks[i]
    res = run(t.scenario(), method, seeds=[t.noise_seed], params=params, noise=noise, traces=False)
    st = case_statistics(res)
    d = res.diagnostics[0]
    print(i, {k: round(v, 4) if isinstance(v, float) else v for k, v in t.parameters().items() if k in ("n","period","step_factor","S1_over_R1")},
          {k: round(float(st[k]), 4) for k in ("K1_median","K1_p95","cost_ratio","unstable_all")},
          {k: d.get(k) for k in ("changes_detected","first_change_step","fallback_trips","first_fallback_step","fallback_trips_without_safe_gain","contracting_gains_certified","gain_relative_se_last","exploration_factor_last","rejected_updates","watchdog_step")})
