"""A 2-joint arm in its plane in the loop (planar2, double_pendulum, a planar URDF): the admittance, the
joint reference from the inverse kinematics, the inner loop on the controller's model (computed torque,
or the adaptive computed torque of ``adaptive.py``), Pinocchio's ABA with the contact force at the
end-effector. ``loop.simulate_robot`` steps it one outer step at a time, as it steps the Panda's
``panda.TaskSpaceArm``."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..errors import DivergenceError, InputError
from .adaptive import AdaptiveComputedTorque
from .contact import admittance_acceleration
from .kinematics import inverse_kinematics, planar_reference, reference_motion
from .model import Robot

__all__ = ["PlanarArm"]


def _planar_kinematics(l1: float, l2: float, q1: float, q2: float) -> tuple:
    """``x, y`` and the Jacobian ``J00, J01, J10, J11`` of a planar 2R arm at the origin (closed form,
    checked against Pinocchio in the tests)."""
    c1, s1, c12, s12 = math.cos(q1), math.sin(q1), math.cos(q1 + q2), math.sin(q1 + q2)
    return (l1 * c1 + l2 * c12, l1 * s1 + l2 * s12, -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12)


class PlanarArm:
    """A 2-joint arm in its plane: the admittance, the joint reference from the inverse kinematics, the
    inner-loop controller (computed torque or adaptive), Pinocchio's ABA with the contact force."""

    def __init__(self, robot: Robot, options, n_inner: int, dt: float, contact, stats, sensors):
        if robot.nv != 2:
            raise InputError(f"robot: the planar loop needs a 2-joint arm for the 2 plane coordinates, got nv = {robot.nv}")
        self.robot, self.o, self.n, self.dt = robot, options, n_inner, dt
        self.contact, self.stats, self.sens = contact, stats, sensors
        self.ctrl = robot.scaled(options.mass_scale)  # the controller's model, on its own data
        self.kin = robot.copy()                        # the reference's kinematics on their own data
        self.off = tuple(float(v) for v in options.offset)
        self.lower, self.upper = robot.lower_limit, robot.upper_limit
        self.adaptive = None
        if options.inner_loop == "adaptive":
            self.adaptive = AdaptiveComputedTorque(robot, self.ctrl, options.kp, options.kd, options.adaptation_gain)

    def start(self, s0: float) -> None:
        guess = np.zeros(2) if self.o.q_start is None else np.asarray(self.o.q_start, dtype=float)
        elbow = self.o.elbow if self.o.q_start is None or guess[1] == 0 else int(np.sign(guess[1]))
        self.elbow = elbow
        self.q = inverse_kinematics(self.robot, np.add(self.off, (s0, 0.0)), guess, elbow, self.o.margin, step=0)
        self.robot.check_configuration("q_start", self.q, what="the start configuration (the inverse kinematics of x(0))")
        if self.adaptive is not None:
            self.adaptive.set_start(self.q)
        self.v = np.zeros(2)
        self.qr = self.q.copy()
        self.xr, self.vr = s0, 0.0
        x, y, J00, J01, J10, J11 = self.kinematics(self.q)
        self.kin_now = (x, y, J00, J01, J10, J11)
        self.f_true = -(self.contact.stiffness[0] * (x - self.off[0]))  # at rest
        self.f_meas = self.sens.force(self.f_true)
        self.tau0 = np.zeros(2)

    def kinematics(self, q) -> tuple:
        if self.robot.closed_form_ik:
            return _planar_kinematics(*self.robot.lengths, float(q[0]), float(q[1]))
        x_ee, J = self.robot.fk_and_jacobian(np.asarray(q, dtype=float))
        return float(x_ee[0]), float(x_ee[1]), float(J[0, 0]), float(J[0, 1]), float(J[1, 0]), float(J[1, 1])

    def measured_position(self) -> float:
        qm, _ = self.sens.joints(self.q, self.v)
        return float(self.kinematics(qm)[0] - self.off[0])

    def snapshot(self) -> tuple:
        x, y = self.kin_now[0], self.kin_now[1]
        return self.q.copy(), self.v.copy(), np.array([x, y]), self.xr

    def _reference(self, k: int, xr: float, vr: float, ar: float) -> tuple:
        """``q_r = φ⁻¹(x_r)``, ``q̇_r = J⁻¹ẋ_r``, ``q̈_r = J⁻¹(ẍ_r - J̇q̇_r)`` (closed form for the 2R arm)."""
        off, robot = self.off, self.robot
        if robot.closed_form_ik:
            l1, l2 = robot.lengths
            return planar_reference(l1, l2, self.elbow, self.o.margin, off[0] + xr, off[1], vr, 0.0, ar, 0.0, k)
        qr, dqr, ddqr = reference_motion(robot, self.kin, (off[0] + xr, off[1]), (vr, 0.0), (ar, 0.0), self.qr,
                                         self.elbow, self.o.margin, k)
        self.qr = qr
        return float(qr[0]), float(qr[1]), float(dqr[0]), float(dqr[1]), float(ddqr[0]), float(ddqr[1])

    def outer_step(self, k: int, f_prev: float, f_star: float, ramp: np.ndarray) -> float:
        """The ``n_inner`` inner steps of outer step k; returns the mean measured force over ``(kT, (k+1)T]``.

        The state is kept in Python floats and only the Pinocchio calls see arrays (a NumPy operation on a
        2-vector costs about 1 µs, the arithmetic nothing): about 20 µs an inner step in all."""
        o, stats, sens, dt = self.o, self.stats, self.sens, self.dt
        model, data = self.robot.model, self.robot.data
        cm, cd = self.ctrl.model, self.ctrl.data
        c, kst = float(self.contact.damping[k]), float(self.contact.stiffness[k])
        offx, offy = float(self.off[0]), float(self.off[1])
        mv, kp, kd, tlim, amax = o.admittance_mass, o.kp, o.kd, o.torque_limit, o.accel_limit
        lo0, lo1, hi0, hi1 = self.lower[0], self.lower[1], self.upper[0], self.upper[1]
        q1, q2, v1, v2 = float(self.q[0]), float(self.q[1]), float(self.v[0]), float(self.v[1])
        xr, vr, fm, f_true = self.xr, self.vr, self.f_meas, self.f_true
        x, y, J00, J01, J10, J11 = self.kin_now
        adaptive, log, noisy = self.adaptive, stats.log, sens.noisy
        peak0, peak1 = stats.tau_peak[0], stats.tau_peak[1]
        sq_err, max_err, limited = stats.sq_err, stats.max_err, stats.limited
        f_sum = 0.0
        for i in range(self.n):
            fr = f_prev + (f_star - f_prev) * ramp[i]  # contact.force_ramp: the (optionally smoothed) f*
            ex, ey = x - offx - xr, y - offy
            e2 = ex * ex + ey * ey
            sq_err += e2
            if e2 > max_err:
                max_err = e2
            ar = admittance_acceleration(fm, fr, mv, amax)  # m_v ẍ_r = f_meas - f_ref, |ẍ_r| <= a_max
            q1r, q2r, dq1r, dq2r, ddq1r, ddq2r = self._reference(k, xr, vr, ar)
            qa, va = np.array((q1, q2)), np.array((v1, v2))
            if noisy:
                qm, vm = sens.joints(qa, va)
                _, _, M00, M01, _, _ = self.kinematics(qm)
                qm1, qm2, vm1, vm2 = float(qm[0]), float(qm[1]), float(vm[0]), float(vm[1])
            else:
                qm, vm, M00, M01, qm1, qm2, vm1, vm2 = qa, va, J00, J01, q1, q2, v1, v2
            if adaptive is None:
                # computed torque on the controller's model: τ = M̂(q̈_r + k_d ė + k_p e) + n̂ - Jᵀ f_meas  (RNEA)
                a = np.array((ddq1r + kd * (dq1r - vm1) + kp * (q1r - qm1), ddq2r + kd * (dq2r - vm2) + kp * (q2r - qm2)))
                tau = pin.rnea(cm, cd, qm, vm, a)
            else:
                tau = adaptive.torque(qm, vm, np.array((q1r, q2r)), np.array((dq1r, dq2r)), (ddq1r, ddq2r), dt)
            t1, t2 = float(tau[0]) - M00 * fm, float(tau[1]) - M01 * fm
            if tlim < math.inf and (abs(t1) > tlim or abs(t2) > tlim):
                t1, t2 = min(max(t1, -tlim), tlim), min(max(t2, -tlim), tlim)
                limited += 1
            if abs(t1) > peak0:
                peak0 = abs(t1)
            if abs(t2) > peak1:
                peak1 = abs(t2)
            if i == 0:
                self.tau0 = np.array((t1, t2))
            if log:
                for key, val in (("t", (k * self.n + i) * dt), ("x_ee", x), ("y_ee", y), ("x_r", offx + xr),
                                 ("f", fm), ("f_target", fr), ("tau1", t1), ("tau2", t2)):
                    log[key].append(float(val))
            # the arm: Pinocchio's ABA, the contact force at the end-effector as the joint torque Jᵀ f
            # (equal to ABA with the spatial force on the last joint: Robot.forward_dynamics, tested)
            ddq = pin.aba(model, data, qa, va, np.array((t1 + J00 * f_true, t2 + J01 * f_true)))
            v1 += dt * float(ddq[0])  # semi-implicit Euler
            v2 += dt * float(ddq[1])
            q1 += dt * v1
            q2 += dt * v2
            vr += dt * ar
            xr += dt * vr
            if not (lo0 <= q1 <= hi0 and lo1 <= q2 <= hi1):
                self.robot.joint_limit_error(k, i, np.array((q1, q2)))
            # the force of step k: the sensor's samples at the end of each inner step, (k T, (k+1) T]
            x, y, J00, J01, J10, J11 = self.kinematics((q1, q2))
            f_true = -(c * (J00 * v1 + J01 * v2) + kst * (x - offx))  # c ṡ + k s = -f
            fm = sens.force(f_true)
            f_sum += fm
        self.q, self.v = np.array((q1, q2)), np.array((v1, v2))
        if adaptive is not None:
            adaptive.outer_check(self.q, self.v)
        if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(f_sum)):
            raise DivergenceError(k, f"the arm's state is non-finite (q = {[q1, q2]}); the inner loop is unstable")
        self.xr, self.vr, self.f_meas, self.f_true = xr, vr, fm, f_true
        self.kin_now = (x, y, J00, J01, J10, J11)
        stats.tau_peak[0], stats.tau_peak[1] = peak0, peak1
        stats.sq_err, stats.max_err, stats.limited = sq_err, max_err, limited
        stats.count += self.n
        return f_sum / self.n

    def finish(self) -> dict:
        if self.adaptive is None:
            return {}
        return self.adaptive.report()
