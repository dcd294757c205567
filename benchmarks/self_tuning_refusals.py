"""Why one seed of the self-tuning critic holds a wrong gain: per step of a ``verify`` case, the K1 error, the
gain applied, and what the step's policy iteration decided (the Lemma 2 test of ``h_test`` on the
``[x; f]`` block, ``reg``, and on the excited directions, ``exc``, with their count; each accepted gain step,
``gain``, before -> after). The kernels run interpreted (``NUMBA_DISABLE_JIT``), so the decisions are read
by wrapping the critic's calls; the numbers are the compiled run's (the same code).

    python benchmarks/self_tuning_refusals.py paper_S1-1_R1-0.01 10 8 80      # CASE SEED FIRST LAST

Prints one line per step from FIRST to LAST, then the run's diagnostics.
"""

import os
import sys

os.environ["NUMBA_DISABLE_JIT"] = "1"  # before Numba's first import: the critic's calls are plain Python

import toolkit.critics.self_tuning as critic  # noqa: E402
from toolkit.model.scenarios import build_scenario  # noqa: E402
from toolkit.study.run import run  # noqa: E402
from toolkit.study.verify import CASES  # noqa: E402


def main(case_name: str, seed: int, first: int, last: int) -> None:
    decisions: dict = {}
    step = {"k": -1}

    def wrap(name, label):
        inner = getattr(critic, name)

        def wrapped(*args):
            out = inner(*args)
            if name == "change_test":
                step["k"] = args[2]
            elif name == "improve_at":
                decisions.setdefault(step["k"], []).append(f"gain {args[6][args[0]].round(3).tolist()}")
            else:
                decisions.setdefault(step["k"], []).append(f"{label} {'ok' if out else 'refused'}")
            return out

        setattr(critic, name, wrapped)

    for name, label in (("change_test", ""), ("regulator_definite", "reg"), ("excited_definite", "exc"),
                        ("improve_at", "")):
        wrap(name, label)
    case = CASES[case_name]
    res = run(build_scenario(case.scenario, S1=case.S1, R1=case.R1), "self-tuning", seeds=(seed,), traces=True)
    K1 = res.scores[0].K1_relerr
    for k in range(first, min(last, len(K1))):
        print(k, f"K1 error {K1[k]:.3f}", "K", res.trace.K[k, 0, 0].round(3).tolist(), "; ".join(decisions.get(k, [])))
    print(res.diagnostics[0])


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
