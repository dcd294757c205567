"""How a method plugs into the compiled engine: one small protocol, one registry entry.

A compiled method is a :class:`CriticKernel`:

* ``state``: a ``NamedTuple`` class of the arrays one batch of runs owns (batch axis first), with a
  field ``K``: the gains, (B, m, l) for a learner (run b applies ``K[b]``), or (N, m, l) for a
  schedule (every run applies ``K[k]`` at step k: ``schedule=True``);
* ``settings``: a ``NamedTuple`` class of its scalar settings;
* ``step(b, r, k, eta, f, g, eta_next, state, settings, ws)``: one learning step of run b on the
  valid transition ``eta(k), f(k) -> eta(k+1)`` with utility ``g`` (row ``r`` of the arrays), in the
  workspace ``ws``;
* ``workspace(state, settings, l, m)``: allocates that workspace (once per run in the ensemble,
  once per step call in the per-step path);
* ``inline``: whether the loop inlines ``step`` (faster per step, longer to compile);
* ``exploration`` (optional): ``exploration(state, b)``, the factor by which run b's next exploration
  noise (43) is multiplied: the engine draws ``e = sigma xi`` (``sigma`` the run's noise, ``xi``
  standard normal, :mod:`toolkit.engine.noise`) and applies ``exploration(state, b) * e``, so a critic
  decides its own excitation and the run's ``sigma`` scales its schedule. Without one the factor is
  1.0, exactly (so such a method's traces do not change). A Python loop reads the same factor from
  :meth:`toolkit.critics.base.CompiledMethod.exploration_scale`;
* ``soa`` (optional): a :class:`toolkit.engine.soa.LaneKernel`, the same step on a tile of runs laid
  out as structure of arrays, which the ensemble then runs in :func:`toolkit.engine.soa.run_block_lanes`.

:func:`register` records a kernel under its ``state`` class. The loop of Algorithm 2
(:func:`toolkit.engine.fused.run_range`) and :func:`observe` call :func:`critic_step`,
:func:`critic_workspace`, :func:`gain_row` and :func:`exploration_scale`, which Numba resolves at
compile time from the type of ``state`` to the registered functions (``numba.extending.overload``),
so they run any registered method without knowing it. :func:`observe` is the one per-step entry of
every compiled method (a Python loop, such as the robot's, calls it once per step for the batch). Adding a method is one module that defines these and calls :func:`register`
(one defined outside the package runs in an uncached copy of the driver:
:func:`toolkit.engine.fused.run_for`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import types

from numba import njit
from numba.extending import overload

from .config import INLINE, JIT
from .linalg import all_finite

__all__ = ["CriticKernel", "register", "kernel_of", "critic_step", "critic_workspace", "gain_row", "exploration_scale",
           "is_registered", "observe", "observe_for", "uncached_copy"]


class CriticKernel(NamedTuple):
    name: str
    state: type
    settings: type
    step: Callable
    workspace: Callable
    schedule: bool = False
    inline: bool = True
    exploration: Callable | None = None
    soa: object = None  # a toolkit.engine.soa.LaneKernel: the step on a tile of runs, for the lanes' driver


_KERNELS: dict[type, CriticKernel] = {}
_INLINE_STEPS: dict[type, Callable] = {}


def register(kernel: CriticKernel) -> CriticKernel:
    """Record ``kernel`` for its state class (again for the same class: the newer one)."""
    if "K" not in getattr(kernel.state, "_fields", ()):
        raise TypeError(f"{kernel.name}: the state {kernel.state.__name__} needs a field K (the gains)")
    _KERNELS[kernel.state] = kernel
    # inlined into the fused driver (faster per step, longer to compile), or called
    step = getattr(kernel.step, "py_func", None)  # None: interpreted (the kernels are plain functions)
    _INLINE_STEPS[kernel.state] = njit(**INLINE)(step) if kernel.inline and step is not None else kernel.step
    return kernel


def kernel_of(state) -> CriticKernel:
    """The registered kernel of a state (a ``NamedTuple`` instance of a registered class)."""
    try:
        return _KERNELS[type(state)]
    except KeyError:
        raise TypeError(f"no compiled kernel is registered for the state {type(state).__name__}") from None


def is_registered(state) -> bool:
    """Whether ``state`` is an instance of a registered state class (a compiled method's state)."""
    return type(state) in _KERNELS


def _registered(state_type):
    cls = getattr(state_type, "instance_class", None)
    return cls if cls in _KERNELS else None


def critic_step(b, r, k, eta, f, g, eta_next, state, settings, ws):
    """The registered ``step`` of ``state``'s method (resolved when a driver is compiled; this body runs
    when the kernels are interpreted, :func:`toolkit.jit.interpreted`)."""
    _KERNELS[type(state)].step(b, r, k, eta, f, g, eta_next, state, settings, ws)


def critic_workspace(state, settings, l, m):
    """The registered ``workspace`` of ``state``'s method (resolved when a driver is compiled)."""
    return _KERNELS[type(state)].workspace(state, settings, l, m)


def gain_row(state, b, k):
    """The row of ``state.K`` run b applies at step k: ``b`` for a learner, ``k`` for a schedule."""
    return k if _KERNELS[type(state)].schedule else b


def exploration_scale(state, b):
    """The factor of run b's next exploration noise (43): the registered ``exploration`` of ``state``'s
    method, or 1.0 (resolved when a driver is compiled)."""
    exploration = _KERNELS[type(state)].exploration
    return 1.0 if exploration is None else exploration(state, b)


@overload(critic_step, inline="always")
def _critic_step(b, r, k, eta, f, g, eta_next, state, settings, ws):
    cls = _registered(state)
    if cls is None:
        return None
    step = _INLINE_STEPS[cls]

    def impl(b, r, k, eta, f, g, eta_next, state, settings, ws):
        step(b, r, k, eta, f, g, eta_next, state, settings, ws)

    return impl


@overload(critic_workspace, inline="always")
def _critic_workspace(state, settings, l, m):
    cls = _registered(state)
    if cls is None:
        return None
    workspace = _KERNELS[cls].workspace

    def impl(state, settings, l, m):
        return workspace(state, settings, l, m)

    return impl


@overload(gain_row, inline="always")
def _gain_row(state, b, k):
    cls = _registered(state)
    if cls is None:
        return None
    if _KERNELS[cls].schedule:
        return lambda state, b, k: k
    return lambda state, b, k: b


@overload(exploration_scale, inline="always")
def _exploration_scale(state, b):
    cls = _registered(state)
    if cls is None:
        return None
    exploration = _KERNELS[cls].exploration
    if exploration is None:
        return lambda state, b: 1.0

    def impl(state, b):
        return exploration(state, b)

    return impl


@njit(**JIT)
def observe(k, eta, f, g, eta_next, state, settings):
    """One learning step of every run b of a batch on its transition (row b of ``eta`` (B, l), ``f``
    (B, m), ``g`` (B,), ``eta_next`` (B, l)) at step k: the registered ``step`` of ``state``'s method,
    in a workspace allocated for the call.

    Returns
    -------
    bool
        False, and no step, when a measurement is not finite.
    """
    if not all_finite(eta, f, g, eta_next):
        return False
    ws = critic_workspace(state, settings, eta.shape[1], f.shape[1])
    for b in range(eta.shape[0]):
        critic_step(b, b, k, eta, f, g[b], eta_next, state, settings, ws)
    return True


def uncached_copy(kernel, **names):
    """``kernel``'s Python function compiled again, serial and uncached, with ``names`` in its globals:
    the copy a method registered from outside the package runs in, so that the package's cache index
    names no module another process may lack."""
    func = getattr(kernel, "py_func", None)
    if func is None:  # interpreted: nothing is compiled, nothing cached
        return kernel
    glob = {**func.__globals__, **names}
    return njit(error_model="numpy")(types.FunctionType(func.__code__, glob, func.__name__, func.__defaults__))


observe_uncached = uncached_copy(observe)


def observe_for(state):
    """:func:`observe` for ``state``'s method: the cached one for the package's own methods."""
    return observe if type(state).__module__.startswith("toolkit.") else observe_uncached
