"""A critic added from outside the package, as a user would: the LSTD-Q critic's step under another
name, with its own state class, one registry entry. (tests/test_protocol.py runs it.)"""

from typing import NamedTuple

import numpy as np
from numba import njit

from toolkit.critics import lstdq
from toolkit.critics.base import CompiledMethod
from toolkit.engine.linalg import all_finite
from toolkit.engine.protocol import CriticKernel, register


class CopyState(NamedTuple):
    K: np.ndarray
    theta: np.ndarray
    stats: np.ndarray
    K0: np.ndarray
    guard: np.ndarray


# The step and workspace compiled again for this module, uncached: a cached function of the package
# called with CopyState would record the type in the package's cache index, which a process without
# this module on its path could not read back.
step = njit(error_model="numpy")(lstdq.step.py_func)
workspace = njit(error_model="numpy")(lstdq.workspace.py_func)


@njit(error_model="numpy")
def observe(k, eta, f, g, eta_next, state, settings):
    if not all_finite(eta, f, g, eta_next):
        return False
    st, se = CopyState(*state), lstdq.LSTDQSettings(*settings)
    ws = workspace(st, se, eta.shape[1], f.shape[1])
    for b in range(eta.shape[0]):
        step(b, b, k, eta, f, g[b], eta_next, st, se, ws)
    return True


KERNEL = register(CriticKernel("lstdq-copy", CopyState, lstdq.LSTDQSettings, step, workspace, observe,
                               inline=False))


class CopyCritic(CompiledMethod):
    name = "lstdq-copy"
    kernel = KERNEL

    def __init__(self, l, m, batch=1, **params):
        inner = lstdq.LSTDQCritic(l, m, batch=batch, **params)  # the same initial state and settings
        super().__init__(CopyState(*inner.state), inner.settings, batch)
