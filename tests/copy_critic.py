"""A critic added from outside the package, as a user would: the LSTD-Q critic's step under another
name, with its own state class, one registry entry (its step, workspace and state; the loop, the
per-step entry and the Python view come from the engine). (tests/test_protocol.py runs it.)"""

from typing import NamedTuple

import numpy as np
from numba import njit

from toolkit.critics import lstdq
from toolkit.critics.base import CompiledMethod
from toolkit.engine.protocol import CriticKernel, register


class CopyState(NamedTuple):
    K: np.ndarray
    theta: np.ndarray
    mom: np.ndarray
    cmom: np.ndarray
    gmom: np.ndarray
    K0: np.ndarray
    guard: np.ndarray
    Ksafe: np.ndarray


# The step and workspace compiled again for this module, uncached: a cached function of the package
# called with CopyState would record the type in the package's cache index, which a process without
# this module on its path could not read back.
step = njit(error_model="numpy")(lstdq.step.py_func)
workspace = njit(error_model="numpy")(lstdq.workspace.py_func)


KERNEL = register(CriticKernel("lstdq-copy", CopyState, lstdq.LSTDQSettings, step, workspace, inline=False))


class CopyCritic(CompiledMethod):
    name = "lstdq-copy"
    kernel = KERNEL

    def __init__(self, l, m, batch=1, **params):
        inner = lstdq.LSTDQCritic(l, m, batch=batch, **params)  # the same initial state and settings
        super().__init__(CopyState(*inner.state), inner.settings, batch)
