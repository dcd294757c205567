"""How force and motion close the loop with the robot: the environment (1) as a spring-damper at the
inner rate, and the admittance form of the impedance law with its stability analysis.

The model (the docs' "Robot in the loop" section writes it out):

* **Environment.** Over the outer step k the environment (1) is the massless spring-damper
  ``c_k ṡ + k_k s = -f`` whose zero-order-hold discretisation at the sample time T is exactly
  ``(Ae(k), Be(k))``: ``a = ln(Ae)/T``, ``b = Be a / (Ae - 1)`` (``b = Be/T`` when ``Ae = 1``), and
  ``c = -1/b``, ``k = a/b``. ``s`` is the contact point's position along the environment's x axis,
  ``f`` the force of (1), which is the force the environment exerts on the robot along +x. For (53),
  ``k = 0.4 N/m`` and ``c = sin(5e-4 k) + 1.1 N s/m``: least damped (0.1) at step 9425.
* **Contact.** The end-effector stays on the contact point: ``s = x_ee - offset_x``.
* **Admittance.** The impedance law gives the force the robot should feel, ``f*(k) = -K η(k) + e(k)``
  (50)/(43), held over the step. A position-controlled arm realises it through the virtual
  trajectory ``x_r`` (§II): ``m_v ẍ_r = f_meas - f*`` (a virtual mass; with the spring-damper this is
  ``m_v s̈ + c ṡ + k s = -f*``, so ``f = f* + m_v s̈`` and the force follows ``f*`` with the time
  constant ``m_v / c``), integrated at the inner rate by semi-implicit Euler.
* **Inner loop.** Computed torque tracks ``q_r = φ⁻¹(x_r)``; with an exact model the Cartesian error
  obeys ``ë + k_d ė + k_p e = 0``.

The discrete loop at the inner step ``dt`` (``loop_matrix``) is unstable when the virtual mass is
too small for the damping, ``dt c / m_v`` beyond about 2 (the force measured from the velocity the
loop itself commands is fed back one step late); a large virtual mass makes the force lag ``f*``
where the environment is least damped. ``admittance_stability`` checks every step of a profile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.environment import Environment

__all__ = ["SpringDamper", "spring_damper", "admittance_acceleration", "force_ramp", "loop_matrix", "loop_matrices",
           "loop_input", "AdmittanceStability", "admittance_stability"]


@dataclass(frozen=True)
class SpringDamper:
    """Per outer step: ``stiffness`` k (N/m) and ``damping`` c (N s/m) of ``c ṡ + k s = -f``."""

    stiffness: np.ndarray
    damping: np.ndarray


def spring_damper(env: Environment, sample_time: float) -> SpringDamper:
    """The continuous-time spring-damper whose zero-order hold at ``sample_time`` is the environment (1)."""
    if env.n != 1 or env.m != 1:
        raise InputError(f"robot: the robot loop needs a scalar environment (x and f along x), got n={env.n}, m={env.m}")
    Ae, Be = env.Ae[:, 0, 0], env.Be[:, 0, 0]
    bad = np.flatnonzero(~((Ae > 0) & (Ae <= 1) & (Be != 0)))
    if bad.size:
        k = int(bad[0])
        raise InputError(f"robot: the environment at step {k} (Ae = {Ae[k]:.6g}, Be = {Be[k]:.6g}) is not a passive "
                         "first-order contact; expected 0 < Ae <= 1 and Be != 0")
    a = np.log(Ae) / sample_time
    with np.errstate(invalid="ignore", divide="ignore"):
        b = np.where(Ae < 1, Be * a / (Ae - 1), Be / sample_time)
    return SpringDamper(stiffness=a / b, damping=-1.0 / b)


def admittance_acceleration(f_meas: float, f_ref: float, mass: float, limit: float) -> float:
    """The admittance's virtual acceleration ``ẍ_r = (f_meas - f_ref) / m_v`` saturated at ``±a_max``
    (``limit``, the torque budget of ``budget.py``; inf: none). Python floats: the inner loop's hot path."""
    a = (f_meas - f_ref) / mass
    if a > limit:
        return limit
    if a < -limit:
        return -limit
    return a


def force_ramp(n_inner: int, dt: float, ramp_s: float) -> np.ndarray:
    r"""The share ``h_i`` of the new target in the force reference at inner step ``i = 0..n_inner-1``:

    .. math:: f_{ref,i} = f^*(k-1) + h_i \, (f^*(k) - f^*(k-1)),\quad
              h_i = \tfrac12 \left(1 - \cos \frac{\pi t_i}{t_r}\right) \text{ for } t_i = (i+1)\,dt < t_r,\ 1 \text{ after.}

    A raised-cosine transition of length ``ramp_s`` (``t_r``) at the start of each outer step in place of
    the jump of ``f*``: the force rate is at most ``π Δf* / (2 t_r)`` and continuous, so the arm's
    acceleration ``s̈ ≈ -ḟ/c`` is bounded and continuous. ``ramp_s = 0`` is the held (zero-order hold) ``f*``.
    The map from ``(f*(k-1), f*(k))`` to the reference is linear, so the loop stays linear (``plant.py``).
    """
    t = (np.arange(n_inner) + 1.0) * dt
    if ramp_s <= 0:
        return np.ones(n_inner)
    return np.where(t < ramp_s, 0.5 * (1.0 - np.cos(np.pi * np.minimum(t, ramp_s) / ramp_s)), 1.0)


def loop_matrix(damping: float, stiffness: float, admittance_mass: float, kp: float, kd: float, dt: float) -> np.ndarray:
    """The (4, 4) state matrix of the inner-rate loop, state ``(s, ṡ, x_r, v_r)``, as ``simulate_robot`` steps it:

    ``f = -c ṡ - k s``; ``a_r = (f - f*)/m_v``; ``v_r += dt a_r``; ``x_r += dt v_r``;
    ``s̈ = a_r + k_d (v_r - ṡ) + k_p (x_r - s)``; ``ṡ += dt s̈``; ``s += dt ṡ`` (old ``x_r, v_r`` in ``s̈``).
    """
    return loop_matrices(np.array([damping], dtype=float), np.array([stiffness], dtype=float), admittance_mass, kp, kd,
                         dt)[0]


def loop_matrices(damping, stiffness, admittance_mass: float, kp: float, kd: float, dt: float) -> np.ndarray:
    """:func:`loop_matrix` at every ``(damping[i], stiffness[i])``, (N, 4, 4), without a Python loop over the
    steps."""
    c, k = np.asarray(damping, dtype=float), np.asarray(stiffness, dtype=float)
    m, h = admittance_mass, dt
    # rows of the update written as x+ = A x with x = (s, sd, xr, vr); a_r = (-k s - c sd)/m
    ar = np.zeros((c.size, 4))
    ar[:, 0], ar[:, 1] = -k / m, -c / m
    vr_new = np.array([0.0, 0.0, 0.0, 1.0]) + h * ar
    xr_new = np.array([0.0, 0.0, 1.0, 0.0]) + h * vr_new
    sdd = ar + np.array([-kp, -kd, kp, kd])
    sd_new = np.array([0.0, 1.0, 0.0, 0.0]) + h * sdd
    s_new = np.array([1.0, 0.0, 0.0, 0.0]) + h * sd_new
    return np.stack([s_new, sd_new, xr_new, vr_new], axis=1)


def loop_input(admittance_mass: float, dt: float) -> np.ndarray:
    """The (4,) input column of :func:`loop_matrix` for the force reference: ``x+ = A x + b f_ref``
    (``a_r = (f - f_ref)/m_v`` enters ``v_r``, ``x_r`` and, through the feedforward of computed torque, ``s̈``)."""
    h, m = dt, admittance_mass
    ar = -1.0 / m
    return np.array([h * h * ar, h * ar, h * h * ar, h * ar])


@dataclass(frozen=True)
class AdmittanceStability:
    """``spectral_radius`` per outer step; ``worst_step`` its largest; ``stable`` all below 1;
    ``force_time_constant_s`` the lag ``m_v / c`` per step; ``poles_worst`` from python-control."""

    spectral_radius: np.ndarray
    worst_step: int
    stable: bool
    force_time_constant_s: np.ndarray
    poles_worst: np.ndarray


def admittance_stability(contact: SpringDamper, admittance_mass: float, kp: float, kd: float,
                         dt: float) -> AdmittanceStability:
    """The inner-rate loop's stability at every outer step (frozen ``c, k``), the worst step's poles from
    python-control (a discrete ``ss`` with sample time ``dt``)."""
    import control  # lazy: python-control takes 1.4 s to import, and only this check needs it

    A_all = loop_matrices(contact.damping, contact.stiffness, admittance_mass, kp, kd, dt)
    rho = np.max(np.abs(np.linalg.eigvals(A_all)), axis=1)  # LAPACK's geev per matrix, as one call
    worst = int(np.argmax(rho))
    sys = control.ss(A_all[worst], np.zeros((4, 1)), np.eye(4), np.zeros((4, 1)), dt)
    return AdmittanceStability(spectral_radius=rho, worst_step=worst, stable=bool(np.all(rho < 1.0)),
                               force_time_constant_s=admittance_mass / contact.damping,
                               poles_worst=np.asarray(sys.poles()))
