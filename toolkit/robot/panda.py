"""The Franka Emika Panda in the loop: example-robot-data's model with the fingers locked, task-space
inverse dynamics with the admittance along the environment's axis, the other five task directions
held stiff, and a null-space posture task.

* **Model.** ``example_robot_data.load("panda")`` has 9 joints (7 arm + 2 fingers); the fingers are
  locked with ``pinocchio.buildReducedModel`` at 0 (closed), so their mass joins the hand. The
  end-effector is the frame ``panda_hand_tcp``; torque limits are the model's ``effortLimit``
  (87 N m on joints 1-4, 12 N m on 5-7, Franka's datasheet), gravity -9.81 m/s² along world z.
* **Task.** The environment's axis is world x. Its origin sits at ``offset`` = (0.2, 0, 0.4) m, so
  ``s`` in [-0.05, 0.45] m puts the TCP between x = 0.15 and 0.65 m at z = 0.4 m, where the smallest
  singular value of the 6 x 7 Jacobian stays above 0.13 (the hand pointing down, as at the ready
  posture). The reference of the 6-D task is ``(offset_x + x_r, offset_y, offset_z)`` with the hand's
  orientation at the start, ``x_r`` the admittance's (``contact.py``, as for the planar arms).
* **Inner loop** (at the inner rate, on the controller's model)::

      a_task = [ẍ_r + k_d (ẋ_r - ẋ) + k_p (x_ref - x);  -k_d ω + k_p log(R_ref Rᵀ)] - J̇ q̇
      a_post = k_pn (q_post - q) - k_dn q̇
      q̈_des  = J⁺ (a_task - J a_post) + a_post              (= J⁺ a_task + (1 - J⁺J) a_post)
      τ      = RNEA(q, q̇, q̈_des) - J_xᵀ f_meas

  ``J`` the TCP Jacobian in the world-aligned frame, ``J⁺ = Jᵀ(JJᵀ)⁻¹``; with the exact model every
  task direction obeys computed torque's ``ë + k_d ė + k_p e = 0``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit

from ..engine.linalg import is_pd
from ..errors import DivergenceError, InputError
from .contact import admittance_acceleration
from .limits import WorkspaceError
from .model import GRAVITY, Robot

__all__ = ["PANDA_READY", "PANDA_OFFSET", "Panda", "load_panda", "TaskSpaceArm", "task_inverse_kinematics",
           "KERNELS", "warm_kernels"]

PANDA_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
"""The Panda's "ready" posture: the default ``q_start`` and posture of the null-space task."""

PANDA_OFFSET = (0.2, 0.0, 0.4)
"""Where the environment's origin sits in the Panda's base frame (m)."""

FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


class Panda(Robot):
    """The Panda's reduced model as the loop sees it: 3-D offset and end-effector position, task-space
    control. ``full_model`` is the 9-joint model it was reduced from (fingers at ``finger_position``)."""

    task_dim = 3
    default_accel_limit = 8.0  # m/s²: joint 2 carries ≤ 39 N m of gravity and 3.5 N m per m/s² of limit 87 (budget.py)
    axis_names = ("x_ee", "y_ee", "z_ee")
    joint_space_control = False

    def __init__(self, model: pin.Model, full_model: pin.Model, ee_frame: str, finger_position: float):
        super().__init__("panda", model, ee_frame, plane=(0, 2), closed_form_ik=False, offset=PANDA_OFFSET)
        self.full_model, self.finger_position = full_model, finger_position

    def scaled(self, mass_scale: float) -> Robot:
        """A controller's model with every mass and inertia times ``mass_scale`` (a plain Robot: only its
        model and data are used)."""
        return Robot.scaled(self, mass_scale)

    def tcp(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMf[self.fid])


def load_panda(ee_frame: str | None = None, gravity="vertical", finger_position: float = 0.0) -> Panda:
    """The Panda of example-robot-data, fingers locked at ``finger_position`` (m) by ``buildReducedModel``."""
    import example_robot_data  # lazy: its model loaders take 0.5 s to import, and only the Panda needs them

    full = example_robot_data.load("panda").model
    lock = [full.getJointId(name) for name in FINGERS]
    q_ref = pin.neutral(full)
    q_ref[: full.nq - len(lock)] = PANDA_READY
    for jid in lock:
        q_ref[full.idx_qs[jid]] = finger_position
    model = pin.buildReducedModel(full, lock, q_ref)
    if isinstance(gravity, str):
        if gravity == "vertical":
            g = np.array([0.0, 0.0, -GRAVITY])
        elif gravity == "none":
            g = np.zeros(3)
        else:
            raise InputError(f"gravity: the Panda takes 'vertical' (-9.81 m/s² along z), 'none' or a 3-vector, got {gravity!r}")
    else:
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InputError(f"gravity: expected a finite 3-vector, got {gravity!r}")
    model.gravity.linear = g
    full.gravity.linear = g
    return Panda(model, full, ee_frame or "panda_hand_tcp", finger_position)


def task_inverse_kinematics(robot: Panda, position: np.ndarray, rotation: np.ndarray, q_guess: np.ndarray,
                            tol: float = 1e-10, max_iter: int = 200) -> np.ndarray:
    """A configuration putting the TCP at ``position`` with ``rotation`` (damped least squares from ``q_guess``)."""
    q = np.array(q_guess, dtype=float)
    m, d, fid = robot.model, robot.data, robot.fid
    err = np.inf
    for _ in range(max_iter):
        pin.framesForwardKinematics(m, d, q)
        oMf = d.oMf[fid]
        e = np.concatenate([position - oMf.translation, pin.log3(rotation @ oMf.rotation.T)])
        err = float(np.linalg.norm(e))
        if err < tol:
            break
        J = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL_WORLD_ALIGNED)
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
    if err > 1e-8:
        raise WorkspaceError(0, position, f"is out of the Panda's reach with the start orientation: damped least "
                                          f"squares ends {err:.3g} away")
    return q


@njit(cache=True)
def task_acceleration(J: np.ndarray, a_task: np.ndarray, a_post: np.ndarray) -> np.ndarray:
    """``q̈ = J⁺ (a_task - J a_post) + a_post`` with ``J⁺ = Jᵀ (J Jᵀ)⁻¹`` (``J`` (6, n) of full row rank):
    the task acceleration exactly, the posture acceleration projected on the null space of ``J``.
    The Cholesky factor ``J Jᵀ = L Lᵀ`` of :func:`toolkit.engine.linalg.is_pd`, then two triangular solves
    (a LAPACK call costs ten times the arithmetic at this size); NaN where ``J`` is rank deficient."""
    m, n = J.shape
    A = J @ J.T
    r = a_task - J @ a_post
    L = np.zeros((m, m))
    if not is_pd(A, 0.0, L):  # A = L Lᵀ
        return np.full(n, np.nan)
    y = np.empty(m)
    for i in range(m):  # L y = r
        acc = r[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
    w = np.empty(m)
    for i in range(m - 1, -1, -1):  # Lᵀ w = y
        acc = y[i]
        for k in range(i + 1, m):
            acc -= L[k, i] * w[k]
        w[i] = acc / L[i, i]
    return J.T @ w + a_post


@njit(cache=True)
def _log3(R: np.ndarray) -> np.ndarray:
    """The rotation vector of ``R`` (``pinocchio.log3``, written out for the kernel; tested against it)."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-6:
        return 0.5 * w  # sin θ ≈ θ
    return w * (th / (2.0 * math.sin(th)))


class TcpKinematics(NamedTuple):
    """The TCP at one inner step: the Jacobian ``J`` (6, n) (world-aligned), the placement ``H`` (4, 4), the
    spatial velocity ``twist`` = ``J q̇`` (6,) and the drift ``J̇ q̇`` (6,)."""

    J: np.ndarray
    H: np.ndarray
    twist: np.ndarray
    drift: np.ndarray


class TaskGains(NamedTuple):
    """The inner loop's gains: ``kp``, ``kd`` of the task (1/s², 1/s) and ``kpn``, ``kdn`` of the null-space posture."""

    kp: float
    kd: float
    kpn: float
    kdn: float


@njit(cache=True)
def task_step(kin: TcpKinematics, ref: np.ndarray, R_ref: np.ndarray, ar: float, vr: float, gains: TaskGains,
              q_post: np.ndarray, q: np.ndarray, v: np.ndarray) -> tuple:
    """The task-space law of the module docstring at one inner step: ``(q̈_des, |x_ref - x|²)``; ``kin`` the
    TCP's kinematics at ``(q, v)``, ``ref`` its position reference, ``R_ref`` its orientation reference,
    ``ar``, ``vr`` the admittance's ẍ_r, ẋ_r."""
    J, H, twist, drift = kin
    kp, kd, kpn, kdn = gains
    e_p = ref - H[:3, 3]
    a_task = np.empty(6)
    a_task[:3] = kp * e_p - kd * twist[:3]
    a_task[0] += ar + kd * vr  # along the environment's axis: the admittance's ẍ_r, ẋ_r
    a_task[3:] = kp * _log3(R_ref @ np.ascontiguousarray(H[:3, :3]).T) - kd * twist[3:]
    a_task -= drift  # - J̇ q̇
    a_post = kpn * (q_post - q) - kdn * v  # the posture task, in the null space
    return task_acceleration(J, a_task, a_post), float(e_p @ e_p)


@njit(cache=True)
def _torques(tau: np.ndarray, J0: np.ndarray, Jm0: np.ndarray, f_meas: float, f_true: float, limit: float,
             peak: np.ndarray) -> tuple:
    """In place: ``τ ← clip(τ - J_xᵀ f_meas, ±limit)``, ``peak ← max(peak, |τ|)``; returns the plant's joint
    torque ``τ + J_xᵀ f`` (the contact force at the TCP) and whether the limit acted."""
    limited = False
    plant = np.empty(tau.shape[0])
    for j in range(tau.shape[0]):
        t = tau[j] - Jm0[j] * f_meas
        if t > limit:
            t, limited = limit, True
        elif t < -limit:
            t, limited = -limit, True
        tau[j] = t
        if abs(t) > peak[j]:
            peak[j] = abs(t)
        plant[j] = t + J0[j] * f_true
    return plant, limited


@njit(cache=True)
def _integrate(q: np.ndarray, v: np.ndarray, ddq: np.ndarray, dt: float, lower: np.ndarray, upper: np.ndarray) -> int:
    """Semi-implicit Euler in place (``v += dt q̈``, ``q += dt v``); the first joint outside its limits, or -1."""
    bad = -1
    for j in range(q.shape[0]):
        v[j] += dt * ddq[j]
        q[j] += dt * v[j]
        if bad < 0 and not (lower[j] <= q[j] <= upper[j]):
            bad = j
    return bad


KERNELS = (task_acceleration, _log3, task_step, _torques, _integrate)
"""The inner loop's compiled kernels (Numba caches each next to this file)."""


def warm_kernels() -> None:
    """Compile (or load from the cache) :data:`KERNELS` for the argument types :class:`TaskSpaceArm` passes
    them, by one call each on small arrays (their types decide what compiles, not their sizes): about 12 s
    cold, off the critical path when :func:`toolkit.study.precompile.precompile` runs it beside the
    methods' drivers (``occ reproduce`` runs the Panda in the loop once). tests/test_robot_panda.py
    checks that a run of the arm adds no other signature."""
    nv = 7
    J = np.ones((6, nv)) + np.eye(6, nv)
    a, q, v = np.zeros(6), np.zeros(nv), np.zeros(nv)
    kin = TcpKinematics(J, np.eye(4), np.zeros(6), np.zeros(6))
    task_step(kin, np.zeros(3), np.eye(3), 0.0, 0.0, TaskGains(1.0, 1.0, 1.0, 1.0), q.copy(), q, v)
    task_acceleration(J, a, q)
    _log3(np.eye(3))
    _torques(np.zeros(nv), J[0], J[0], 0.0, 0.0, 1.0, np.zeros(nv))
    _integrate(q, v, np.zeros(nv), 0.001, q - 1.0, q + 1.0)


class TaskSpaceArm:
    """The Panda's inner loop (module docstring), stepped by ``loop.simulate_robot`` one outer step at a time."""

    def __init__(self, robot: Panda, options, n_inner: int, dt: float, contact, stats, sensors):
        self.robot, self.o, self.n, self.dt = robot, options, n_inner, dt
        self.contact, self.stats, self.sens = contact, stats, sensors
        self.ctrl = robot.scaled(options.mass_scale)
        self.off = np.asarray(options.offset, dtype=float)
        self.lower, self.upper = robot.lower_limit, robot.upper_limit
        self.nv = robot.nv
        self._zeros = np.zeros(robot.nv)

    def start(self, s0: float) -> None:
        robot = self.robot
        seed = robot.check_configuration("q_start", PANDA_READY if self.o.q_start is None else self.o.q_start)
        self.q_post = seed.copy()
        self.R_ref = robot.tcp(seed).rotation.copy()
        self.q = task_inverse_kinematics(robot, self.off + [s0, 0.0, 0.0], self.R_ref, seed)
        robot.check_configuration("q_start", self.q, what="the start configuration (the inverse kinematics of x(0))")
        self.v = np.zeros(self.nv)
        self.xr, self.vr = s0, 0.0
        self._kinematics(self.robot.model, self.robot.data, self.q, self.v)
        self.f_true = -(self.contact.stiffness[0] * (self.x[0] - self.off[0]))  # at rest
        self.f_meas = self.sens.force(self.f_true)
        self.tau0 = np.zeros(self.nv)

    def _kinematics(self, model, data, q, v) -> None:
        """TCP placement ``H`` (4, 4), Jacobian ``J`` (world-aligned), spatial velocity ``J q̇`` and drift
        ``J̇ q̇`` (the classical acceleration at zero ``q̈``) from one pass."""
        fid = self.robot.fid
        pin.forwardKinematics(model, data, q, v, self._zeros)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self.H = data.oMf[fid].homogeneous
        self.x = self.H[:3, 3]
        self.J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        self.twist = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector  # J q̇
        self.drift = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector

    def measured_position(self) -> float:
        qm, _ = self.sens.joints(self.q, self.v)
        if qm is self.q:
            return float(self.x[0] - self.off[0])
        return float(self.robot.tcp(qm).translation[0] - self.off[0])

    def snapshot(self) -> tuple:
        return self.q.copy(), self.v.copy(), self.x.copy(), self.xr

    def outer_step(self, k: int, f_prev: float, f_star: float, ramp: np.ndarray) -> float:
        """The ``n_inner`` inner steps of outer step k; returns the mean measured force over ``(kT, (k+1)T]``."""
        o, stats, sens, dt, nv = self.o, self.stats, self.sens, self.dt, self.nv
        model, data = self.robot.model, self.robot.data
        cm, cd = self.ctrl.model, self.ctrl.data
        c, kst = float(self.contact.damping[k]), float(self.contact.stiffness[k])
        offx = float(self.off[0])
        mv, kp, kd, tlim, amax = o.admittance_mass, o.kp, o.kd, o.torque_limit, o.accel_limit
        gains = TaskGains(kp=float(kp), kd=float(kd), kpn=float(o.posture_kp), kdn=float(o.posture_kd))
        q, v = self.q.copy(), self.v.copy()  # stepped in place
        xr, vr, fm, f_true = self.xr, self.vr, self.f_meas, self.f_true
        R_ref, q_post = self.R_ref, self.q_post
        lo, hi = self.lower, self.upper
        log = stats.log
        ref = self.off.copy()
        tlim = tlim if tlim < math.inf else 1e300
        f_sum = 0.0
        for i in range(self.n):
            fr = f_prev + (f_star - f_prev) * ramp[i]
            ref[0] = offx + xr
            ar = admittance_acceleration(fm, fr, mv, amax)  # along the environment's axis, |ẍ_r| <= a_max
            if sens.noisy:  # the controller's kinematics at the measured state, on its own data
                qm, vm = sens.joints(q, v)
                true_kin = self.H, self.x, self.J, self.twist, self.drift
                self._kinematics(cm, cd, qm, vm)
                qdd, _ = task_step(TcpKinematics(self.J, self.H, self.twist, self.drift), ref, R_ref, ar, vr, gains,
                                   q_post, qm, vm)
                Jm0 = self.J[0]
                self.H, self.x, self.J, self.twist, self.drift = true_kin
                e2 = float(np.sum((ref - self.x) ** 2))
            else:
                qm, vm = q, v
                qdd, e2 = task_step(TcpKinematics(self.J, self.H, self.twist, self.drift), ref, R_ref, ar, vr, gains,
                                    q_post, q, v)
                Jm0 = self.J[0]
            stats.sq_err += e2
            if e2 > stats.max_err:
                stats.max_err = e2
            tau = pin.rnea(cm, cd, qm, vm, qdd)  # τ = RNEA(q, q̇, q̈_des) - J_xᵀ f_meas
            tau_plant, limited = _torques(tau, self.J[0], Jm0, fm, f_true, tlim, stats.tau_peak)
            if limited:
                stats.limited += 1
            if i == 0:
                self.tau0 = tau.copy()
            if log:
                for key, val in (("t", (k * self.n + i) * dt), ("x_ee", self.x[0]), ("y_ee", self.x[1]),
                                 ("z_ee", self.x[2]), ("x_r", offx + xr), ("f", fm), ("f_target", fr)):
                    log[key].append(float(val))
                for j in range(nv):
                    log[f"tau{j + 1}"].append(float(tau[j]))
            # the arm: ABA with the contact force at the TCP as the joint torque J_xᵀ f
            ddq = pin.aba(model, data, q, v, tau_plant)
            if _integrate(q, v, ddq, dt, lo, hi) >= 0:  # semi-implicit Euler, in place
                self.robot.joint_limit_error(k, i, q)
            vr += dt * ar
            xr += dt * vr
            self._kinematics(model, data, q, v)
            f_true = -(c * float(self.twist[0]) + kst * (float(self.x[0]) - offx))  # c ṡ + k s = -f
            fm = sens.force(f_true)
            f_sum += fm
        if not (np.all(np.isfinite(q)) and math.isfinite(f_sum)):
            raise DivergenceError(k, f"the arm's state is non-finite (q = {q.tolist()}); the inner loop is unstable")
        self.q, self.v, self.xr, self.vr, self.f_meas, self.f_true = q, v, xr, vr, fm, f_true
        stats.count += self.n
        return f_sum / self.n

    def finish(self) -> dict:
        return {}
