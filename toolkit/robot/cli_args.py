"""The robot's part of ``occ simulate``: its argument group and the options it builds (cheap to import:
Pinocchio is loaded only by :func:`from_args`).

``occ simulate --robot planar2|double_pendulum|panda|path.urdf ...``; every bad value exits 2 with a
message naming the argument (the CLI turns :class:`~toolkit.errors.InputError` into exit 2).
"""

from __future__ import annotations

import argparse
import math
from typing import NamedTuple

from ..errors import InputError

__all__ = ["add_arguments", "from_args", "RobotSetup", "PLANAR_ONLY"]

PLANAR_ONLY = ("com_distance",)
"""Options that only fit a planar arm (the Panda refuses them by name)."""


def add_arguments(group: argparse._ArgumentGroup) -> None:
    """The robot argument group of ``occ simulate`` (defaults that depend on the robot are ``None`` here)."""
    group.add_argument("--robot", default=None, help="planar2, double_pendulum, panda or a path to a URDF file")
    group.add_argument("--ee-frame", default=None, help="end-effector frame (default: the robot's)")
    group.add_argument("--gravity", default="vertical", help="vertical (default), horizontal or none")
    group.add_argument("--com-distance", type=float, default=None, help="planar2: joint to centre of mass, m (0.2)")
    group.add_argument("--inner-loop", default="computed-torque",
                       help="the inner loop: computed-torque (default) or adaptive (loop.INNER_LOOPS)")
    group.add_argument("--adaptation-gain", type=float, default=20.0,
                       help="adaptive: the gain γ of the parameter update law (> 0; default 20)")
    group.add_argument("--inner-rate", type=float, default=1000.0, help="inner-loop rate, Hz (1000)")
    group.add_argument("--kp", type=float, default=400.0, help="inner-loop P gain, 1/s^2 (400)")
    group.add_argument("--kd", type=float, default=40.0, help="inner-loop D gain, 1/s (40)")
    group.add_argument("--admittance-mass", type=float, default=0.002, help="virtual mass of the admittance, kg")
    group.add_argument("--accel-limit", type=float, default=None,
                       help="the admittance's acceleration limit, m/s^2 (planar arms 20, panda 8; inf: none)")
    group.add_argument("--force-ramp", type=float, default=0.0,
                       help="raised-cosine transition of the force target between outer steps, s (0: held)")
    group.add_argument("--env-offset", type=float, nargs="+", default=None, metavar="X",
                       help="the environment's origin: X Y in a planar arm's plane (planar2: 0 0.3), "
                            "X Y Z for the panda (0.2 0 0.4), m")
    group.add_argument("--q-start", type=float, nargs="+", default=None, metavar="Q",
                       help="start configuration (rad, one per joint): the inverse kinematics of x(0) starts "
                            "from it; the panda's null-space posture (default: its ready posture)")
    group.add_argument("--posture-kp", type=float, default=25.0, help="panda: null-space posture P gain, 1/s^2")
    group.add_argument("--posture-kd", type=float, default=10.0, help="panda: null-space posture D gain, 1/s")
    group.add_argument("--mass-mismatch", type=float, default=0.0,
                       help="relative error of the controller's link masses and inertias (0.3: +30 %%); "
                            "adaptive: of its initial estimate")
    group.add_argument("--encoder-noise", type=float, default=0.0, help="joint angle noise, rad (std)")
    group.add_argument("--velocity-noise", type=float, default=0.0, help="joint rate noise, rad/s (std)")
    group.add_argument("--force-noise", type=float, default=0.0, help="force sensor noise, N (std)")
    group.add_argument("--torque-limit", type=float, default=math.inf, help="per joint, N m")
    group.add_argument("--inner-log", action="store_true", help="also write DIR/inner.csv at the inner rate")


class RobotSetup(NamedTuple):
    """What ``occ simulate`` needs from the robot arguments: the robot, its options, and ``x0``/``p0``
    (a small arm starts where its workspace allows; ``None`` keeps the scenario's)."""

    robot: object
    options: object
    x0: object
    p0: object


def from_args(args) -> RobotSetup:
    """The robot and :class:`~toolkit.robot.loop.RobotOptions` of parsed ``occ simulate`` arguments."""
    from .catalog import load_robot  # lazy: Pinocchio (1 s), which `occ --help` does not need
    from .loop import INNER_LOOPS, RobotOptions  # lazy: Pinocchio

    if args.inner_loop not in INNER_LOOPS:
        raise InputError(f"--inner-loop: expected one of {', '.join(INNER_LOOPS)}, got {args.inner_loop!r}")
    if args.robot == "panda":
        for name in PLANAR_ONLY:
            if getattr(args, name) is not None:
                raise InputError(f"--{name.replace('_', '-')}: an option of the planar arms; the panda does not take it")
        if args.gravity == "horizontal":
            raise InputError("--gravity: 'horizontal' means a horizontal plane of motion; the panda takes vertical or none")
    if not args.adaptation_gain > 0:
        raise InputError(f"--adaptation-gain: expected a positive number, got {args.adaptation_gain}")
    if args.mass_mismatch <= -1:
        raise InputError(f"--mass-mismatch: expected a number > -1, got {args.mass_mismatch}")
    robot = load_robot(args.robot, ee_frame=args.ee_frame, gravity=args.gravity, com_distance=args.com_distance)
    if args.env_offset is not None and len(args.env_offset) != robot.task_dim:
        raise InputError(f"--env-offset: expected {robot.task_dim} numbers for {robot.name!r}, got {len(args.env_offset)}")
    if args.q_start is not None:
        robot.check_configuration("--q-start", args.q_start)
    if args.accel_limit is not None and not args.accel_limit > 0:
        raise InputError(f"--accel-limit: expected a positive number (inf allowed), got {args.accel_limit}")
    options = RobotOptions(inner_rate_hz=args.inner_rate, kp=args.kp, kd=args.kd, admittance_mass=args.admittance_mass,
                           accel_limit=args.accel_limit, force_ramp_s=args.force_ramp,
                           offset=None if args.env_offset is None else tuple(args.env_offset),
                           mass_scale=1.0 + args.mass_mismatch, inner_loop=args.inner_loop,
                           adaptation_gain=args.adaptation_gain,
                           q_start=None if args.q_start is None else tuple(args.q_start),
                           posture_kp=args.posture_kp, posture_kd=args.posture_kd,
                           encoder_noise=args.encoder_noise, velocity_noise=args.velocity_noise,
                           force_noise=args.force_noise, torque_limit=args.torque_limit, sensor_seed=args.seed,
                           inner_log=args.inner_log).for_robot(robot)
    x0, p0 = args.x0, args.p0
    if robot.default_start is not None:
        x0 = robot.default_start if x0 is None else x0
        p0 = robot.default_start if p0 is None else p0
    return RobotSetup(robot, options, x0, p0)
