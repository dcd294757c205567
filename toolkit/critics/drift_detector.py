"""The drift critic's change detector: the a-priori TD residual of each sample, normalised by
``(|z|^2 + w_eps)^2``, its short mean against its long-term (clipped) scale. On a change the critic
resets its sums (covariance resetting, as (42) does for EWRLS) and restarts its fast estimator,
its exploration schedule and its first-improvement delay (the kernel step ``toolkit.critics.drift.step``)."""

from __future__ import annotations

from numba import njit

from ..engine.config import INLINE

__all__ = ["detect_change", "record_change"]


@njit(**INLINE)
def detect_change(rec, rn2, se):
    """Whether the normalised TD residual ``rn2`` of a new sample signals a change of the environment,
    updating the detector's fields of ``rec`` (a :data:`toolkit.critics.drift.TRACK` record): the
    short mean ``short`` (forgetting ``cd_short``) against ``cd_ratio`` times the long-term scale
    ``resid_scale`` (forgetting ``cd_forgetting``, each sample clipped at ``cd_clip`` times it, learnt
    quickly in the first ``cd_warm`` samples); ``cd_skip`` samples after a re-trigger of (46) are left
    out (the sample points where the window has no data).

    Parameters
    ----------
    rec : record of TRACK
        The run's record (``since``, ``after_retrigger``, ``scale_n``, ``short``, ``resid_scale``).
    rn2 : float
        The sample's normalised squared residual.
    se : DriftSettings
        The critic's settings (the ``cd_*`` fields).

    Returns
    -------
    bool
    """
    changed = False
    if rec.after_retrigger >= se.cd_skip:  # just after a re-trigger the sample points where the window has no data
        if rec.scale_n == 0:
            rec.short = rn2
            rec.resid_scale = rn2
        else:
            rec.short = se.cd_short * rec.short + (1.0 - se.cd_short) * rn2
            changed = rec.since >= se.cd_warm and rec.short > se.cd_ratio * rec.resid_scale
            if rec.since < se.cd_warm:  # the scale re-learnt quickly after the start / a change
                rec.resid_scale = se.cd_short * rec.resid_scale + (1.0 - se.cd_short) * rn2
            elif not changed:  # the running scale, each sample clipped at cd_clip times it (robust)
                rec.resid_scale = (se.cd_forgetting * rec.resid_scale
                                   + (1.0 - se.cd_forgetting) * min(rn2, se.cd_clip * rec.resid_scale))
        rec.scale_n += 1
    rec.after_retrigger += 1
    return changed


@njit(**INLINE)
def record_change(rec, k):
    """A change detected at step k on run ``rec``: counted, its step the last (and the first, if none was
    before), and the samples since the start or the last change back to 0."""
    if rec.changes == 0:
        rec.first_change = k
    rec.last_change = k
    rec.changes += 1
    rec.since = 0
