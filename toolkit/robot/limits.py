"""What the arm cannot do, as errors that name where it happened: a Cartesian point outside the
workspace (or too close to a singularity), a joint outside its limits."""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["WorkspaceError", "JointLimitError"]


class WorkspaceError(InputError):
    """A Cartesian reference the arm cannot reach, or one too close to a singularity."""

    def __init__(self, step, point, reason: str):
        self.step, self.point = step, np.asarray(point, dtype=float)
        where = "" if step is None else f" at step {step}"
        super().__init__(f"workspace{where}: the point {self.point.round(6).tolist()} m {reason}")


class JointLimitError(InputError):
    """A joint that left its limits during a run: the outer step, the inner step and the joint are named."""

    def __init__(self, step: int, inner_step: int, joint: str, value: float, lower: float, upper: float):
        self.step, self.inner_step, self.joint = step, inner_step, joint
        super().__init__(f"joint limit at step {step} (inner step {inner_step}): joint {joint} at {value:.4f} rad, "
                         f"outside its limits [{lower:.4f}, {upper:.4f}] rad")
