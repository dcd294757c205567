"""The self-tuning critic on the paper scenario, seeds 0-19, one line per seed: K1 error p95, change
detections, fallback trips (first step), watchdog step, rejected updates.

    python benchmarks/self_tuning_paper_seeds.py S1 R1
"""
import sys
from toolkit.model.scenarios import build_scenario
from toolkit.study.run import run
S1, R1 = float(sys.argv[1]), float(sys.argv[2])
sc = build_scenario("paper", S1=S1, R1=R1)
res = run(sc, "self-tuning", seeds=range(20), traces=False)
for s, (m, d) in enumerate(zip(res.metrics, res.diagnostics)):
    print(s, round(m.get("K1_relerr_p95", float("nan")), 4), d["changes_detected"], d["fallback_trips"], d["first_fallback_step"], d["watchdog_step"], d["rejected_updates"])
