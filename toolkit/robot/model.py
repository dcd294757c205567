"""A robot arm moving in a plane, as a Pinocchio model and data: kinematics, dynamics, external force
(``catalog.load_robot`` builds one by name or from a URDF). The Cartesian coordinates of the toolkit
are the two world axes ``plane`` spans (``(0, 1)``: x, y).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..validation import check_positive
from .limits import JointLimitError

__all__ = ["GRAVITY", "Robot"]

GRAVITY = 9.81


class Robot:
    """A Pinocchio model and data, the end-effector frame, and the plane the arm moves in.

    All Cartesian quantities are 2-vectors in the plane (world axes ``plane``); joint quantities
    are ``nv``-vectors. The external force of ``forward_dynamics`` acts at the end-effector point.
    Load one with :func:`toolkit.robot.catalog.load_robot`.

    Parameters
    ----------
    name : str
        The robot's name.
    model : pinocchio.Model
        Its model (revolute or prismatic joints only, ``nq == nv``).
    ee_frame : str
        The end-effector frame.
    plane : (int, int), optional
        The two world axes of the motion plane ((0, 1)).
    closed_form_ik : bool, optional
        Use the closed-form inverse kinematics of a 2-link planar arm (False; only for ``nv = 2``).
    offset : (float, float), optional
        The default position of the environment's origin in the plane ((0, 0.3) m).
    start : float or None, optional
        The default initial position ``x(0) = p(0)`` of a run with this robot (None: the scenario's).

    Attributes
    ----------
    nv : int
        The number of joints.
    joint_names : tuple of str
        The joints' names.
    lower_limit, upper_limit : (nv,) ndarray
        The joint limits (infinite where the model has none).
    effort_limit : (nv,) ndarray
        The torque limits of the model.

    Raises
    ------
    InputError
        If the model has no frame ``ee_frame`` or has joints with ``nq != nv``.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import load_robot
    >>> robot = load_robot("planar2")
    >>> robot.nv, robot.joint_names, robot.fk(np.zeros(2))
    (2, ('joint1', 'joint2'), array([0.8, 0. ]))
    >>> M = robot.mass_matrix(np.array([0.3, 0.5]))
    >>> bool(np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0))
    True
    """

    def __init__(self, name: str, model: pin.Model, ee_frame: str, plane=(0, 1), closed_form_ik: bool = False,
                 offset=(0.0, 0.3), start: float | None = None):
        if not model.existFrame(ee_frame):
            names = [f.name for f in model.frames]
            raise InputError(f"ee_frame: the robot {name!r} has no frame {ee_frame!r}; its frames are {names}")
        if model.nq != model.nv:
            raise InputError(f"robot {name!r}: expected revolute/prismatic joints only (nq == nv), got nq={model.nq}, nv={model.nv}")
        self.name, self.model, self.ee_frame = name, model, ee_frame
        self.default_offset, self.default_start = tuple(offset), start
        self.plane = (int(plane[0]), int(plane[1]))
        self._rows = list(self.plane)
        self.data = model.createData()
        self.fid = model.getFrameId(ee_frame)
        self.nv = model.nv
        self.joint_of_ee = model.frames[self.fid].parentJoint
        self.closed_form_ik = closed_form_ik and model.nv == 2
        self.lengths = self._planar_lengths() if self.closed_form_ik else None
        self._lower = np.tril_indices(self.nv, -1)
        self._fvec = pin.StdVec_Force()
        for _ in range(model.njoints):
            self._fvec.append(pin.Force.Zero())
        self.joint_names = tuple(model.names[j] for j in range(1, model.njoints))
        lo, hi = np.array(model.lowerPositionLimit, dtype=float), np.array(model.upperPositionLimit, dtype=float)
        free = ~(lo < hi)  # a URDF joint without limits reads [0, 0] (the double_pendulum's): unlimited
        lo[free], hi[free] = -np.inf, np.inf
        self.lower_limit, self.upper_limit = lo, hi
        self.effort_limit = np.asarray(model.effortLimit, dtype=float).copy()

    # the loop's view of the robot (the Panda of panda.py answers the same questions)
    default_accel_limit = 20.0      # m/s², the admittance's acceleration limit (the torque budget: budget.py)
    task_dim = 2                    # the offset and the end-effector position: plane coordinates
    axis_names = ("x_ee", "y_ee")   # columns of trace.csv / inner.csv
    joint_space_control = True      # the inner loop tracks a joint reference from the inverse kinematics

    def check_configuration(self, name: str, q, what: str | None = None) -> np.ndarray:
        """``q`` as an (nv,) array within the model's joint limits; otherwise an InputError naming ``name``
        and the first joint outside."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nv,) or not np.all(np.isfinite(q)):
            raise InputError(f"{name}: expected {self.nv} finite joint angles (rad) for {self.name!r}, got {q.tolist()}")
        lo, hi = self.lower_limit, self.upper_limit
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size:
            j = int(bad[0])
            raise InputError(f"{name}: {what or 'the configuration'} puts joint {self.joint_names[j]} at {q[j]:.4f} rad, "
                             f"outside its limits [{lo[j]:.4f}, {hi[j]:.4f}] rad")
        return q

    def joint_limit_error(self, step: int, inner_step: int, q) -> None:
        """Raise the JointLimitError of the first joint of ``q`` outside its limits."""
        lo, hi = self.lower_limit, self.upper_limit
        j = int(np.flatnonzero((q < lo) | (q > hi))[0])
        raise JointLimitError(step, inner_step, self.joint_names[j], float(q[j]), float(lo[j]), float(hi[j]))

    # --- kinematics -------------------------------------------------------------------------------
    def _planar_lengths(self) -> tuple[float, float]:
        """Link lengths of a 2-joint planar chain, read off the model (joint 2 and end-effector placements)."""
        l1 = float(np.linalg.norm(self.model.jointPlacements[2].translation))
        l2 = float(np.linalg.norm(self.model.frames[self.fid].placement.translation))
        return l1, l2

    def fk(self, q: np.ndarray) -> np.ndarray:
        """End-effector position in the plane, ``x = φ(q)`` (§II)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        t = self.data.oMf[self.fid].translation
        return np.array([t[self.plane[0]], t[self.plane[1]]])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The (2, nv) end-effector Jacobian in the plane (world-aligned linear rows)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return J[self._rows, :]

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``fk(q)`` and ``jacobian(q)`` from one kinematics pass (frame placements left valid)."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        t = self.data.oMf[self.fid].translation
        J = pin.getFrameJacobian(self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return np.array([t[self.plane[0]], t[self.plane[1]]]), J[self._rows, :]

    def copy(self) -> "Robot":
        """The same model with its own data (for computations that must not disturb this one's)."""
        return Robot(self.name, self.model, self.ee_frame, self.plane, self.closed_form_ik, self.default_offset,
                     self.default_start)

    def drift(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``J̇(q, v) v`` in the plane: the end-effector acceleration at zero joint acceleration."""
        pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.nv))
        a = pin.getFrameClassicalAcceleration(self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED).linear
        return np.array([a[self.plane[0]], a[self.plane[1]]])

    # --- dynamics ---------------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` (crba, symmetrised)."""
        M = pin.crba(self.model, self.data, q).copy()  # Pinocchio fills the upper triangle
        M[self._lower] = M.T[self._lower]
        return M

    def nonlinear(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, v) v + g(q)`` (rnea at zero acceleration)."""
        return pin.nonLinearEffects(self.model, self.data, q, v)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The matrix ``C(q, v)`` with ``C v`` the Coriolis and centrifugal torques."""
        return pin.computeCoriolisMatrix(self.model, self.data, q, v)

    def _external(self, q: np.ndarray, force_plane: np.ndarray, kinematics_done: bool = False) -> pin.StdVec_Force:
        """A world-aligned force at the end-effector point, as the spatial force on its joint (local frame).
        ``kinematics_done``: ``fk(q)`` was the last call on this robot's data (its frame placements hold)."""
        if not kinematics_done:
            pin.framesForwardKinematics(self.model, self.data, q)
        F = np.zeros(3)
        F[self.plane[0]], F[self.plane[1]] = force_plane
        px, py, pz = self.data.oMf[self.fid].translation
        moment = np.array([py * F[2] - pz * F[1], pz * F[0] - px * F[2], px * F[1] - py * F[0]])  # p x F
        # the force as a spatial force about the world origin, then in the joint's local frame
        self._fvec[self.joint_of_ee] = self.data.oMi[self.joint_of_ee].actInv(pin.Force(F, moment))
        return self._fvec

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, force_plane: np.ndarray,
                         kinematics_done: bool = False) -> np.ndarray:
        """``q̈`` from ABA with ``force_plane`` (N, world-aligned, in the plane) acting on the end-effector."""
        return pin.aba(self.model, self.data, q, v, tau, self._external(q, force_plane, kinematics_done))

    def inverse_dynamics(self, q, v, a, force_plane) -> np.ndarray:
        """``τ`` from RNEA with ``force_plane`` acting on the end-effector (the check of ``forward_dynamics``)."""
        return pin.rnea(self.model, self.data, q, v, a, self._external(q, force_plane))

    # --- a controller's (possibly wrong) model ----------------------------------------------------
    def scaled(self, mass_scale: float) -> "Robot":
        """The same robot with every link's mass and rotational inertia multiplied by ``mass_scale``
        (a model mismatch for a controller)."""
        check_positive("mass_scale", mass_scale)
        model = self.model.copy()
        for i in range(1, model.njoints):
            I = model.inertias[i]
            model.inertias[i] = pin.Inertia(I.mass * mass_scale, I.lever, I.inertia * mass_scale)
        return Robot(self.name, model, self.ee_frame, self.plane, self.closed_form_ik, self.default_offset,
                     self.default_start)
