"""Algorithm 2 with the robot in the loop: the impedance law realised by an admittance virtual
trajectory, a computed-torque inner loop at the inner rate, Pinocchio's forward dynamics with the
contact force at the end-effector (see ``contact.py`` for the model and its equations).

The method learns only from what a real robot measures: the end-effector position from the joint
encoders through forward kinematics, and the force sensor (its mean over the outer step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..critics.base import Method
from ..errors import DivergenceError, InputError
from ..progress import Progress
from ..validation import check_nonnegative, check_positive
from .contact import spring_damper
from .kinematics import inverse_kinematics, reference_motion
from .model import Robot

__all__ = ["RobotOptions", "RobotTrace", "simulate_robot"]


@dataclass(frozen=True)
class RobotOptions:
    """What the robot brings, with the defaults this toolkit chose (the paper leaves them open).

    * ``inner_rate_hz`` 1000: computed torque at 1 kHz, a multiple of the outer rate ``1/sample_time``.
    * ``kp`` 400 1/s², ``kd`` 40 1/s: the joint PD of computed torque (critically damped, 20 rad/s).
    * ``admittance_mass`` 0.002 kg: the virtual mass of the admittance (``contact.py``); the loop is
      stable for the (53) profile above about 0.0011 kg at 1 kHz.
    * ``offset`` (0, 0.3) m: where the environment's origin sits in the arm's base frame. The
      reference (46) decays toward ``x = 0``; with the paper's ``(0, 0)`` that is the arm's base, the
      folded singularity, and the run stops with a workspace error. ``y`` (interaction-free) is held
      at ``offset[1]``.
    * ``mass_scale`` 1: the controller's model has every link mass and inertia times this (1.2: +20 %).
    * ``encoder_noise`` rad, ``velocity_noise`` rad/s, ``force_noise`` N: standard deviations of
      white sensor noise, drawn from ``sensor_seed``; ``torque_limit`` N m per joint.
    * ``margin`` 0.02 m: the workspace margin of ``kinematics.inverse_kinematics``; ``elbow`` -1.
    * ``inner_log``: keep the inner-rate samples (``RobotTrace.inner``).
    """

    inner_rate_hz: float = 1000.0
    kp: float = 400.0
    kd: float = 40.0
    admittance_mass: float = 0.002
    offset: tuple = (0.0, 0.3)
    mass_scale: float = 1.0
    encoder_noise: float = 0.0
    velocity_noise: float = 0.0
    force_noise: float = 0.0
    torque_limit: float = math.inf
    margin: float = 0.02
    elbow: int = -1
    sensor_seed: int = 0
    inner_log: bool = False

    def validated(self, sample_time: float) -> tuple["RobotOptions", int]:
        """Checked options and the number of inner steps per outer step."""
        rate = check_positive("inner_rate", self.inner_rate_hz)
        ratio = rate * sample_time
        n_inner = int(round(ratio))
        if n_inner < 1 or abs(ratio - n_inner) > 1e-9 * max(1.0, ratio):
            raise InputError(f"inner_rate: expected a multiple of the outer rate 1/sample_time = {1 / sample_time:g} Hz, "
                             f"got {rate:g} Hz")
        for name in ("kp", "kd", "encoder_noise", "velocity_noise", "force_noise"):
            check_nonnegative(name, getattr(self, name))
        check_positive("admittance_mass", self.admittance_mass)
        check_positive("mass_scale", self.mass_scale)
        check_positive("torque_limit", self.torque_limit, allow_inf=True)
        check_nonnegative("margin", self.margin)
        off = np.asarray(self.offset, dtype=float)
        if off.shape != (2,) or not np.all(np.isfinite(off)):
            raise InputError(f"offset: expected two finite numbers (m), got {self.offset!r}")
        if self.elbow not in (-1, 1):
            raise InputError(f"elbow: expected -1 or 1, got {self.elbow!r}")
        return self, n_inner


@dataclass(frozen=True)
class RobotTrace:
    """The robot's side of a run, at the outer rate (row k: the start of step k): joint angles ``q``,
    rates ``dq``, torques ``tau`` (N, nv); end-effector ``x_ee`` (N, 2) in the base frame; and over the
    whole run, the Cartesian tracking error ``|x_ee - x_r|`` (RMS and max, m) and the peak torque."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    x_ee: np.ndarray
    tracking_rms_m: float
    tracking_max_m: float
    torque_peak_Nm: float
    torque_limited_steps: int
    inner: dict = field(default_factory=dict)


def simulate_robot(scenario, method: Method, robot: Robot, options: RobotOptions, noise: np.ndarray,
                   progress: Progress | None = None):
    """Run ``method`` with ``robot`` in the loop; returns ``(Trace, RobotTrace)``. Batch size 1.

    Raises
    ------
    WorkspaceError (an InputError)
        where the virtual trajectory leaves the workspace (the step and the point are named).
    DivergenceError
        where the arm's state or torque becomes non-finite.
    """
    from ..engine.stepwise import Trace

    N, B, m = noise.shape
    if B != 1:
        raise InputError(f"robot: the robot loop runs one seed at a time, got a batch of {B}")
    spec, env, ref, pb = scenario.spec, scenario.env, scenario.ref, scenario.problem
    T = spec.sample_time
    options, n_inner = options.validated(T)
    dt = 1.0 / options.inner_rate_hz
    contact = spring_damper(env, T)
    nv = robot.nv
    if nv != 2:
        raise InputError(f"robot: the robot loop needs a 2-joint arm for the 2 plane coordinates, got nv = {nv}")
    ctrl = robot.scaled(options.mass_scale)  # the controller's model, on its own data
    ref_kin = robot.copy()  # the reference's kinematics on their own data
    rng = np.random.default_rng(options.sensor_seed)
    off = np.asarray(options.offset, dtype=float)
    S, R = pb.S, pb.R
    l = pb.l
    p, valid = ref.states(N)
    Up = p[:N] @ ref.U.T
    kp, kd, mv = options.kp, options.kd, options.admittance_mass
    tlim = options.torque_limit

    s0 = float(np.asarray(scenario.x0).ravel()[0])
    q = inverse_kinematics(robot, off + [s0, 0.0], np.zeros(nv), options.elbow, options.margin, step=0)
    v = np.zeros(nv)
    qr = q.copy()
    xr, vr = s0, 0.0
    X, F = np.empty((N, 1, 1)), np.empty((N, 1, 1))
    Ks = np.empty((N, 1, m, l))
    Qs, DQs, TAUs, XEE = np.empty((N, nv)), np.empty((N, nv)), np.zeros((N, nv)), np.empty((N, 2))
    eta, eta_next = np.empty((1, l)), np.empty((1, l))
    f_out, g_out = np.empty((1, m)), np.empty(1)
    inner = {"t": [], "x_ee": [], "y_ee": [], "x_r": [], "f": [], "f_target": [], "tau1": [], "tau2": []} \
        if options.inner_log else {}
    sq_err, max_err, tau_peak, limited = 0.0, 0.0, 0.0, 0
    enc, vel, fno = options.encoder_noise, options.velocity_noise, options.force_noise

    def measure(q_true, v_true):
        qm = q_true + enc * rng.standard_normal(nv) if enc > 0 else q_true
        vm = v_true + vel * rng.standard_normal(nv) if vel > 0 else v_true
        return qm, vm


    def force_sample(q_, v_, k_):
        x_ee_, J_ = robot.fk_and_jacobian(q_)
        s_ = x_ee_[0] - off[0]
        f_ = -(contact.damping[k_] * float(J_[0] @ v_) + contact.stiffness[k_] * s_)  # the spring-damper on the robot
        return x_ee_, J_, s_, f_, (f_ + fno * rng.standard_normal() if fno > 0 else f_)

    qm, vm = measure(q, v)
    s_meas = robot.fk(qm)[0] - off[0]
    for k in range(N):
        X[k, 0, 0] = s_meas
        eta[0, 0] = s_meas
        eta[0, 1:] = p[k]
        K = method.gain(k)
        Ks[k, 0] = K[0]
        f_target = float(noise[k, 0, 0] - K[0, 0] @ eta[0])  # (50)/(43): the force the robot should feel
        x_ee, J, s, f_true, f_meas = force_sample(q, v, k)
        Qs[k], DQs[k], XEE[k] = q, v, x_ee
        f_sum = 0.0
        for i in range(n_inner):
            err = math.hypot(s - xr, x_ee[1] - off[1])
            sq_err += err * err
            max_err = max(max_err, err)
            # the admittance virtual trajectory: m_v a_r = f_meas - f*  (contact.py)
            ar = (f_meas - f_target) / mv
            qr, dqr, ddqr = reference_motion(robot, ref_kin, (off[0] + xr, off[1]), (vr, 0.0), (ar, 0.0), qr,
                                             options.elbow, options.margin, k)
            # computed torque on the controller's model at the measured state, the measured force compensated
            if enc > 0 or vel > 0:
                qm, vm = measure(q, v)
                Jm = ctrl.jacobian(qm)
            else:
                qm, vm, Jm = q, v, J
            tau = ctrl.mass_matrix(qm) @ (ddqr + kd * (dqr - vm) + kp * (qr - qm)) + ctrl.nonlinear(qm, vm) \
                - Jm[0] * f_meas
            if tlim < math.inf and (abs(tau[0]) > tlim or abs(tau[1]) > tlim):
                tau = np.clip(tau, -tlim, tlim)
                limited += 1
            tau_peak = max(tau_peak, abs(tau[0]), abs(tau[1]))
            if i == 0:
                TAUs[k] = tau
            if inner:
                for key, val in (("t", (k * n_inner + i) * dt), ("x_ee", x_ee[0]), ("y_ee", x_ee[1]),
                                 ("x_r", off[0] + xr), ("f", f_meas), ("f_target", f_target),
                                 ("tau1", tau[0]), ("tau2", tau[1])):
                    inner[key].append(float(val))
            # the arm: Pinocchio's ABA with the contact force at the end-effector; semi-implicit Euler
            ddq = robot.forward_dynamics(q, v, tau, (f_true, 0.0), kinematics_done=True)
            v = v + dt * ddq
            q = q + dt * v
            vr += dt * ar
            xr += dt * vr
            # the force of step k: the sensor's samples at the end of each inner step, (k T, (k+1) T]
            x_ee, J, s, f_true, f_meas = force_sample(q, v, k)
            f_sum += f_meas
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and math.isfinite(f_sum)):
            raise DivergenceError(k, f"the arm's state is non-finite (q = {q.tolist()}); the inner loop is unstable")
        qm, vm = measure(q, v)
        s_meas = robot.fk(qm)[0] - off[0]
        f_mean = f_sum / n_inner
        F[k, 0, 0] = f_mean
        f_out[0, 0] = f_mean
        eta_next[0, 0] = s_meas
        eta_next[0, 1:] = Up[k]
        g_out[0] = eta[0] @ S @ eta[0] + f_out[0] @ R @ f_out[0]  # (51), from measurements
        method.observe(k, eta, f_out, g_out, eta_next, bool(valid[k]))
        if progress is not None:
            progress.advance(1)
    trace = Trace(x=X, p=p[:N], xd=p[:N] @ ref.G.T, f=F, K=Ks, e=noise)
    n_total = N * n_inner
    rtrace = RobotTrace(q=Qs, dq=DQs, tau=TAUs, x_ee=XEE, tracking_rms_m=math.sqrt(sq_err / n_total),
                        tracking_max_m=max_err, torque_peak_Nm=tau_peak, torque_limited_steps=limited,
                        inner={k2: np.asarray(v2) for k2, v2 in inner.items()})
    return trace, rtrace
