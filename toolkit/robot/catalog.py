"""Which robots the toolkit knows and how each is loaded: ``load_robot("planar2")`` the Table I arm of
``robots/planar2.urdf``, ``load_robot("double_pendulum")`` the ``double_pendulum`` of example-robot-data,
``load_robot("panda")`` the 7-DOF Franka Emika Panda (``panda.py``), ``load_robot("path/to/arm.urdf",
ee_frame=..., plane=...)`` any other serial arm whose end-effector moves in a plane of the world frame.
The Cartesian coordinates of a planar arm are the two world axes ``plane`` spans (``(0, 1)``: x, y).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.resources import as_file, files
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..validation import check_positive
from .model import GRAVITY, Robot
from .panda import load_panda

__all__ = ["ROBOTS", "ROBOT_FILES", "load_robot"]

ROBOT_FILES = files("toolkit") / "data" / "robots"
"""The URDF files of the named robots, package data: the repository's ``robots/`` folder, which
``toolkit/data/robots`` links to and a build copies into the wheel (``pyproject.toml``, package-data)."""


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
    robot : str
        ``"planar2"``, ``"double_pendulum"``, ``"panda"`` (``panda.py``: the 7-DOF Franka Emika Panda,
        task-space control) or a path to a ``.urdf`` file.
    ee_frame : str, optional
        The end-effector frame (default: the preset's; required for a URDF path).
    plane : (int, int), optional
        The two world axes of the motion plane (default: the preset's; ``(0, 1)`` for a path).
    gravity : str or array_like, optional
        ``"vertical"`` (default: the plane is vertical, gravity along minus its second axis),
        ``"horizontal"``, ``"none"`` or a 3-vector in m/s².
    com_distance : float, optional
        ``planar2`` only: the distance from each joint to its link's centre of mass
        (Table I names it without a value; the URDF has 0.20 m, half the link length).

    Returns
    -------
    Robot
        The robot (the Panda: its task-space counterpart of :mod:`toolkit.robot.panda`).

    Raises
    ------
    InputError
        If the name is unknown, the URDF cannot be read, the frame does not exist, or ``gravity`` or
        ``com_distance`` is malformed or not for this robot.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import load_robot
    >>> robot = load_robot("planar2", gravity="none")
    >>> bool(np.allclose(robot.gravity(np.array([0.3, 0.5])), 0.0))
    True
    """
    if robot == "panda":  # a 7-DOF arm in 3-D: panda.py
        if com_distance is not None:
            raise InputError("com_distance: only the planar2 arm takes a centre-of-mass distance, not 'panda'")
        if plane is not None:
            raise InputError("plane: the Panda is not a planar arm; its task is 3-D (panda.py)")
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
            with as_file(ROBOT_FILES / preset.name) as urdf:  # a file path, which Pinocchio's parser needs
                model = pin.buildModelFromUrdf(str(urdf))
        else:
            import example_robot_data  # lazy: its model loaders take 0.5 s to import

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
