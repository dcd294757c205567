"""The self-tuning critic's change test on stationary residuals: alarms per sample against the chosen
false-alarm rate, for a log-normal ``w res^2`` (the test's own model) and for the square of a Gaussian
residual (chi-square with one degree of freedom: heavier left tail of the log), 400 000 samples each.

    python benchmarks/self_tuning_false_alarms.py
"""

import numpy as np
from numba import njit

from toolkit.critics.self_tuning import TRACK, SelfTuningCritic
from toolkit.critics.self_tuning_checks import cusum_step


@njit
def _alarms(rn2, track, se):
    count = 0
    for v in rn2:
        if cusum_step(track[0], v, se):
            count += 1
    return count


def main(count=400_000):
    rng = np.random.default_rng(7)
    samples = {"log-normal": np.exp(1.7 * rng.standard_normal(count) - 3.0),
               "chi-square(1)": rng.standard_normal(count) ** 2}
    for rate in (1e-2, 1e-3, 1e-4):
        se = SelfTuningCritic(2, 1, 1, false_alarm=rate).settings
        for name, rn2 in samples.items():
            track = np.zeros(1, dtype=TRACK)
            n = _alarms(rn2, track, se)
            print(f"false_alarm {rate:g} (h = {se.cd_threshold:.3f}): {name}: {n} alarms in {count} samples = "
                  f"{n / count:.3g} per sample ({n / (rate * count):.2f} x the chosen rate)")


if __name__ == "__main__":
    main()
