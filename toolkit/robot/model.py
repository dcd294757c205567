"""A robot arm moving in a plane, from a URDF through Pinocchio: kinematics, dynamics, external force.

``load_robot("planar2")`` loads the Table I arm of ``robots/planar2.urdf``; ``load_robot("double_pendulum")``
the ``double_pendulum`` of example-robot-data; ``load_robot("path/to/arm.urdf", ee_frame=..., plane=...)``
any other serial arm whose end-effector moves in a plane of the world frame. The Cartesian
coordinates of the toolkit are the two world axes ``plane`` spans (``(0, 1)``: x, y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..validation import check_positive

__all__ = ["ROBOTS", "ROBOTS_DIR", "Robot", "load_robot"]

ROBOTS_DIR = Path(__file__).resolve().parents[2] / "robots"
"""The repository's ``robots/`` folder (URDF files)."""

GRAVITY = 9.81


@dataclass(frozen=True)
class _Preset:
    source: str            # "urdf" (a file in robots/) or "example-robot-data"
    name: str
    ee_frame: str
    plane: tuple[int, int]  # world axes of the Cartesian plane
    normal: int             # world axis normal to the plane (the joint axes)
    tip: tuple | None = None  # a frame to add: (parent frame, xyz offset), where the file has no end-effector
    offset: tuple = (0.0, 0.3)  # where the environment's origin sits in the plane (see loop.RobotOptions)
    start: float | None = None  # x(0) = p(0) that fits the workspace, where the scenario's 0.4 m does not


ROBOTS = {
    "planar2": _Preset("urdf", "planar2.urdf", "ee", (0, 1), 2),
    # example-robot-data's double pendulum: joint axes along x, links along z; its URDF has no tip
    # frame, so one is added 0.2 m along link 2 (twice its centre-of-mass distance, 0.10 m).
    # Its shoulder sits at (0, 0.035) in the (y, z) plane, l1 = 0.10, l2 = 0.20 m: the reach is an annulus of
    # radii 0.1-0.3 m, so the environment's origin goes to (0, 0.235) and the run starts at x(0) = p(0) = 0.15 m
    # (the optimal gains of (9) do not depend on x(0) or p(0)).
    "double_pendulum": _Preset("example-robot-data", "double_pendulum", "tip", (1, 2), 0, ("link2", (0.0, 0.0, 0.2)),
                               offset=(0.0, 0.235), start=0.15),
}


class Robot:
    """A Pinocchio model and data, the end-effector frame, and the plane the arm moves in.

    All Cartesian quantities are 2-vectors in the plane (world axes ``plane``); joint quantities
    are ``nv``-vectors. The external force of ``forward_dynamics`` acts at the end-effector point.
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
        from .kinematics import JointLimitError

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


def _gravity_vector(gravity, plane: tuple[int, int], normal: int) -> np.ndarray:
    if isinstance(gravity, str):
        g = np.zeros(3)
        if gravity == "vertical":      # the plane is vertical: gravity along minus the plane's second axis
            g[plane[1]] = -GRAVITY
        elif gravity == "horizontal":  # the plane is horizontal: gravity along its normal, no effect on the motion
            g[normal] = -GRAVITY
        elif gravity != "none":
            raise InputError(f"gravity: expected 'vertical', 'horizontal', 'none' or a 3-vector, got {gravity!r}")
        return g
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise InputError(f"gravity: expected a finite 3-vector, got {gravity!r}")
    return g


def load_robot(robot: str, ee_frame: str | None = None, plane=None, gravity="vertical",
               com_distance: float | None = None) -> Robot:
    """Load a robot by name (:data:`ROBOTS`) or from a URDF path.

    Parameters
    ----------
    robot : ``"planar2"``, ``"double_pendulum"``, ``"panda"`` (``panda.py``: the 7-DOF Franka Emika Panda,
        task-space control) or a path to a ``.urdf`` file.
    ee_frame : the end-effector frame (default: the preset's; required for a URDF path).
    plane : the two world axes of the motion plane (default: the preset's; ``(0, 1)`` for a path).
    gravity : ``"vertical"`` (default: the plane is vertical, gravity along minus its second axis),
        ``"horizontal"``, ``"none"`` or a 3-vector in m/s².
    com_distance : ``planar2`` only: the distance from each joint to its link's centre of mass
        (Table I names it without a value; the URDF has 0.20 m, half the link length).
    """
    if robot == "panda":  # a 7-DOF arm in 3-D: panda.py
        if com_distance is not None:
            raise InputError("com_distance: only the planar2 arm takes a centre-of-mass distance, not 'panda'")
        if plane is not None:
            raise InputError("plane: the Panda is not a planar arm; its task is 3-D (panda.py)")
        from .panda import load_panda

        return load_panda(ee_frame=ee_frame, gravity=gravity)
    preset = ROBOTS.get(robot)
    if preset is None:
        path = Path(robot)
        if path.suffix.lower() != ".urdf":
            raise InputError(f"robot: expected one of {list(ROBOTS) + ['panda']} or a path to a .urdf file, got {robot!r}")
        if not path.is_file():
            raise InputError(f"robot: the URDF file {robot!r} does not exist")
        if ee_frame is None:
            raise InputError("ee_frame: a robot loaded from a URDF path needs the name of its end-effector frame")
        plane = (0, 1) if plane is None else tuple(int(a) for a in plane)
        normal = 3 - sum(plane)
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises RuntimeError/ValueError with its parser's message
            raise InputError(f"robot: could not load the URDF {robot!r}: {exc}") from None
        name, closed = path.stem, False
    else:
        plane, normal, name = preset.plane, preset.normal, robot
        ee_frame = ee_frame or preset.ee_frame
        if preset.source == "urdf":
            model = pin.buildModelFromUrdf(str(ROBOTS_DIR / preset.name))
        else:
            import example_robot_data

            model = example_robot_data.load(preset.name).model
        if preset.tip is not None and not model.existFrame(ee_frame):
            parent = model.getFrameId(preset.tip[0])
            frame = model.frames[parent]
            model.addFrame(pin.Frame(ee_frame, frame.parentJoint, parent,
                                     frame.placement * pin.SE3(np.eye(3), np.array(preset.tip[1])), pin.FrameType.OP_FRAME))
        closed = robot == "planar2"  # the closed-form IK needs the chain to start at the origin
    if com_distance is not None:
        if robot != "planar2":
            raise InputError("com_distance: only the planar2 arm takes a centre-of-mass distance")
        lc = check_positive("com_distance", com_distance)
        for i in (1, 2):
            I = model.inertias[i]
            model.inertias[i] = pin.Inertia(I.mass, np.array([lc, 0.0, 0.0]), I.inertia)
    model.gravity.linear = _gravity_vector(gravity, plane, normal)
    if preset is None:
        return Robot(name, model, ee_frame, plane, closed_form_ik=closed)
    return Robot(name, model, ee_frame, plane, closed_form_ik=closed, offset=preset.offset, start=preset.start)


def planar_ik(target: np.ndarray, l1: float, l2: float, elbow: int = -1) -> np.ndarray:
    """Closed-form inverse kinematics ``q = φ⁻¹(x)`` of a planar 2-link arm (§II).

    ``elbow = -1`` takes ``q2 <= 0`` (the branch of the paper's ``q(0) = (π/3, -2π/3)``), ``+1`` the other.
    The caller checks reachability (``kinematics.check_reachable``).
    """
    x, y = float(target[0]), float(target[1])
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c2 = min(1.0, max(-1.0, c2))
    q2 = elbow * math.acos(c2)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return np.array([q1, q2])
