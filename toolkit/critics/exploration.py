"""The exploration schedule (43) a critic may own: the factor by which it multiplies its next noise.

The engine draws ``e = sigma xi`` and applies ``factor * e`` (:mod:`toolkit.engine.protocol`), so the
run's sigma is the floor of the schedule and a critic decides its excitation:

.. math::
    \\mathrm{factor}(n) = \\sqrt{1 + (\\mathrm{info}^2 - 1) / \\sqrt{1 + n / \\mathrm{half}}}

after ``n`` samples since the start or the last restart (a reset (42), a detected change), with
``explore_start`` in the first ``explore_start_steps`` samples and ``explore_change`` in the first
``explore_change_steps`` after a restart (Simchowitz & Foster 2020: ``sigma^2 ~ 1/sqrt(n)``; the
run's sigma is the floor, because the environment drifts). A critic's settings carry the six fields
``explore_start``, ``explore_start_steps``, ``explore_info``, ``explore_half``, ``explore_change``,
``explore_change_steps``; with ``explore_start_steps = explore_change_steps = 0`` and
``explore_info = 1`` the factor is 1.0 exactly (the noise as drawn).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..engine.config import INLINE

__all__ = ["factor", "initial_factor"]


@njit(**INLINE)
def factor(since, information, restarted, se):
    """The factor of the next noise (43) after ``since`` samples (``information``: the same count, as
    the caller keeps it) since the start or the last restart (``restarted``: there was one).

    Parameters
    ----------
    since : int
        Samples since the start or the last restart.
    information : int or float
        The sample count the decaying branch uses (equal to ``since``).
    restarted : bool
        Whether a restart (a reset (42), a detected change) has happened.
    se : NamedTuple
        The critic's settings, with the six ``explore_*`` fields.

    Returns
    -------
    float
    """
    if restarted and since < se.explore_change_steps:
        return se.explore_change  # re-excite after a restart
    if since < se.explore_start_steps:
        return se.explore_start
    return np.sqrt(1.0 + (se.explore_info * se.explore_info - 1.0) / np.sqrt(1.0 + information / se.explore_half))


def initial_factor(settings) -> float:
    """The factor of the first step's noise: ``explore_start`` if the schedule starts with it, else 1.0."""
    return settings.explore_start if settings.explore_start_steps > 0 else 1.0
