"""Algorithm 2 with the robot in the loop: the impedance law realised by an admittance virtual
trajectory, an inner loop at the inner rate (computed torque, adaptive computed torque, or for the
Panda task-space inverse dynamics), Pinocchio's forward dynamics with the contact force at the
end-effector (see ``contact.py`` for the model and its equations).

The method learns only from what a real robot measures: the end-effector position from the joint
encoders through forward kinematics, and the force sensor (its mean over the outer step).

Per outer step k the force reference of the admittance moves from ``f*(k-1)`` to ``f*(k)`` along the
raised cosine of ``contact.force_ramp`` (``force_ramp_s``) instead of jumping: a jump of ``f*`` asks
the massless contact for a jump of velocity, which a light virtual mass turns into a spike of
acceleration and torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..engine.stepwise import run_plant
from ..errors import InputError
from ..progress import Progress
from ..validation import check_nonnegative, check_positive
from .contact import force_ramp, spring_damper
from .model import Robot
from .panda import TaskSpaceArm
from .planar import PlanarArm

__all__ = ["INNER_LOOPS", "RobotOptions", "RobotTrace", "ArmPlant", "simulate_robot"]

INNER_LOOPS = ("computed-torque", "adaptive")
"""``--inner-loop``: computed torque on the controller's (possibly wrong) model, or the adaptive
computed torque of ``adaptive.py`` that learns the inertial parameters on line."""


@dataclass(frozen=True)
class RobotOptions:
    """What the robot brings, with the defaults this toolkit chose (the paper leaves them open).

    Parameters
    ----------
    inner_rate_hz : float, optional
        1000: the inner loop at 1 kHz, a multiple of the outer rate ``1/sample_time``.
    kp, kd : float, optional
        400 1/s², 40 1/s: the PD of the inner loop (critically damped, 20 rad/s); joint space for the
        planar arms, task space for the Panda.
    admittance_mass : float, optional
        0.002 kg: the virtual mass of the admittance (``contact.py``); the loop is stable for the (53)
        profile above about 0.0011 kg at 1 kHz.
    accel_limit : float or None, optional
        None: the robot's, 20 m/s² for the planar arms, 8 for the Panda. The admittance's virtual
        acceleration is saturated at ``±a_max`` (the torque budget: ``contact.torque_budget``). A jump
        ``Δf*`` of the target then takes ``|Δf*| / (c a_max)`` instead of a few ``m_v / c``: small jumps
        stay fast, large ones are spread just enough (inf: no limit).
    force_ramp_s : float, optional
        0 s: a raised-cosine transition of the force reference between outer steps
        (``contact.force_ramp``; 0: the held ``f*`` of the ideal loop). Off by default: a fixed ramp long
        enough for the torque budget leaves a memory of ``f*(k-1)`` in the plant that biases the critic
        (``plant.py``; README "Robot in the loop").
    offset : tuple or None, optional
        None: the robot's, (0, 0.3) m for planar2: where the environment's origin sits in the arm's
        base frame (the Panda: a 3-vector in the world frame). The reference (46) decays toward
        ``x = 0``; with the paper's ``(0, 0)`` that is the arm's base, the folded singularity, and the
        run stops with a workspace error. The interaction-free directions are held at the offset's
        other coordinates.
    mass_scale : float, optional
        1: the controller's model has every link mass and inertia times this (1.3: +30 %); with
        ``inner_loop="adaptive"`` this is the initial estimate of the inertial parameters.
    inner_loop : str, optional
        One of :data:`INNER_LOOPS` (``"computed-torque"``).
    adaptation_gain : float, optional
        γ of the adaptive law (``adaptive.py``, > 0), 20.
    q_start : tuple or None, optional
        The joint configuration the inverse kinematics of ``x(0)`` starts from (None: the robot's);
        for the Panda also the posture of the null-space task. Must lie within the joint limits.
    posture_kp, posture_kd : float, optional
        25 1/s², 10 1/s: the Panda's null-space posture task.
    encoder_noise, velocity_noise, force_noise : float, optional
        0: standard deviations (rad, rad/s, N) of white sensor noise, drawn from ``sensor_seed``.
    torque_limit : float, optional
        The torque limit per joint, N m (inf).
    margin : float, optional
        0.02 m: the workspace margin of ``kinematics.inverse_kinematics``.
    elbow : int, optional
        -1: the elbow branch of the closed-form inverse kinematics (``q2 <= 0``, the branch of the
        paper's ``q(0) = (π/3, -2π/3)``; +1 the other).
    sensor_seed : int, optional
        The seed of the sensor noise (0).
    inner_log : bool, optional
        Keep the inner-rate samples (``RobotTrace.inner``) (False).
    plant_report : bool, optional
        ``toolkit.study.run`` scores the learned gains against the LQR of the plant in the loop too
        (``study/plant_gains.py``, about 0.5 s for ``paper``) (True).

    Raises
    ------
    InputError
        If a setting is out of its domain (the message names it).

    Examples
    --------
    >>> from toolkit import RobotOptions, load_robot
    >>> options = RobotOptions(kp=900.0, kd=60.0).for_robot(load_robot("planar2"))
    >>> options.offset, options.accel_limit
    ((0.0, 0.3), 20.0)
    """

    inner_rate_hz: float = 1000.0
    kp: float = 400.0
    kd: float = 40.0
    admittance_mass: float = 0.002
    accel_limit: float | None = None
    force_ramp_s: float = 0.0
    offset: tuple | None = None
    mass_scale: float = 1.0
    inner_loop: str = "computed-torque"
    adaptation_gain: float = 20.0
    q_start: tuple | None = None
    posture_kp: float = 25.0
    posture_kd: float = 10.0
    encoder_noise: float = 0.0
    velocity_noise: float = 0.0
    force_noise: float = 0.0
    torque_limit: float = math.inf
    margin: float = 0.02
    elbow: int = -1
    sensor_seed: int = 0
    inner_log: bool = False
    plant_report: bool = True

    def for_robot(self, robot) -> "RobotOptions":
        """These options with the robot's defaults filled in (``offset``, ``accel_limit``)."""
        return replace(self, offset=robot.default_offset if self.offset is None else tuple(self.offset),
                       accel_limit=robot.default_accel_limit if self.accel_limit is None else self.accel_limit)

    def validated(self, sample_time: float, robot=None) -> tuple["RobotOptions", int]:
        """Checked options and the number of inner steps per outer step (with ``robot``, also the
        options that depend on it: the offset's length, the start configuration against the joint limits)."""
        rate = check_positive("inner_rate", self.inner_rate_hz)
        ratio = rate * sample_time
        n_inner = int(round(ratio))
        if n_inner < 1 or abs(ratio - n_inner) > 1e-9 * max(1.0, ratio):
            raise InputError(f"inner_rate: expected a multiple of the outer rate 1/sample_time = {1 / sample_time:g} Hz, "
                             f"got {rate:g} Hz")
        for name in ("kp", "kd", "encoder_noise", "velocity_noise", "force_noise", "posture_kp", "posture_kd"):
            check_nonnegative(name, getattr(self, name))
        check_positive("admittance_mass", self.admittance_mass)
        if self.accel_limit is not None:
            check_positive("accel_limit", self.accel_limit, allow_inf=True)
        ramp = check_nonnegative("force_ramp", self.force_ramp_s)
        if ramp > sample_time:
            raise InputError(f"force_ramp: expected at most the sample time {sample_time:g} s, got {ramp:g} s")
        check_positive("mass_scale", self.mass_scale)
        check_positive("torque_limit", self.torque_limit, allow_inf=True)
        check_nonnegative("margin", self.margin)
        if self.inner_loop not in INNER_LOOPS:
            raise InputError(f"inner_loop: expected one of {', '.join(INNER_LOOPS)}, got {self.inner_loop!r}")
        check_positive("adaptation_gain", self.adaptation_gain)
        if self.elbow not in (-1, 1):
            raise InputError(f"elbow: expected -1 or 1, got {self.elbow!r}")
        off = np.asarray((0.0, 0.0) if self.offset is None else self.offset, dtype=float)
        dim = 2 if robot is None else robot.task_dim
        if off.ndim != 1 or off.shape[0] not in ((2, 3) if robot is None else (dim,)) or not np.all(np.isfinite(off)):
            raise InputError(f"offset: expected {dim} finite numbers (m), got {self.offset!r}")
        if robot is not None:
            if self.inner_loop == "adaptive" and not robot.joint_space_control:
                raise InputError(f"inner_loop: 'adaptive' needs a joint-space arm (planar2, double_pendulum, a planar "
                                 f"URDF); {robot.name!r} uses task-space control")
            if self.q_start is not None:
                robot.check_configuration("q_start", self.q_start)
        return self, n_inner


@dataclass(frozen=True)
class RobotTrace:
    """The robot's side of a run, at the outer rate (row k: the start of step k), and its statistics.

    Attributes
    ----------
    q, dq, tau : (N, nv) ndarray
        Joint angles, rates and torques.
    x_ee : (N, d) ndarray
        The end-effector in the base frame (d = 2 in the plane, 3 for the Panda).
    tracking_rms_m, tracking_max_m : float
        Over the whole run, the Cartesian tracking error ``|x_ee - x_r|`` (RMS and max, m).
    torque_peak_Nm : float
        The peak torque.
    torque_limited_steps : int
        The inner steps at the torque limit.
    inner : dict
        The inner-rate samples (with ``RobotOptions.inner_log``).
    torque_peak_per_joint_Nm, effort_limit_Nm : (nv,) ndarray or None
        The peak torque per joint and the model's limits (the Panda's datasheet values).
    torque_peak_ratio : float or None
        The largest peak over limit.
    inner_loop : str
        The inner loop's name.
    param_error_initial, param_error_final : float or None
        The adaptive inner loop: the relative error ``|θ̂ - θ| / |θ|`` of all inertial parameters.
    base_param_error_initial, base_param_error_final : float or None
        The same for the identifiable part (the projection onto the regressor's row space,
        ``adaptive.py``).
    lyapunov_margin_min : float or None
        The smallest eigenvalue of ``K_D - Ṁ/2`` seen (positive: V decreased).
    joint_names : tuple of str
        The joints' names.
    x_r : (N,) ndarray or None
        The admittance's virtual trajectory at the start of each step.
    offset : tuple
        The offset used.
    K1_relerr_median_loop : float or None
        The plant in the loop (filled by ``toolkit.study.run`` with ``plant_report``,
        ``study/plant_gains.py``; None from :func:`simulate_robot` alone): the learned K1 against the
        LQR of the plant in the loop (on the critic's coordinates).
    loop_lqr_apart_median : float or None
        How far that LQR is from the LQR of ``(Ae, Be)``.
    loop_memory_rel_median : float or None
        The plant's memory of ``f*(k-1)`` over ``|Be|``.
    loop_full_Ks_apart_median, loop_full_Kf_median : float or None
        The full-state LQR's gain on ``s`` against the ideal K1, and its gain on ``f*(k-1)``.

    Examples
    --------
    >>> import numpy as np
    >>> from toolkit import LQRMethod, RobotOptions, build_scenario, ground_truth, load_robot, simulate_robot
    >>> scenario = build_scenario("paper", steps=20)
    >>> method = LQRMethod(ground_truth(scenario.problem).K_opt)
    >>> _, robot_trace = simulate_robot(scenario, method, load_robot("planar2"), RobotOptions(), np.zeros((20, 1, 1)))
    >>> robot_trace.q.shape, robot_trace.x_ee.shape, robot_trace.joint_names
    ((20, 2), (20, 2), ('joint1', 'joint2'))
    """

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    x_ee: np.ndarray
    tracking_rms_m: float
    tracking_max_m: float
    torque_peak_Nm: float
    torque_limited_steps: int
    inner: dict = field(default_factory=dict)
    torque_peak_per_joint_Nm: np.ndarray | None = None
    effort_limit_Nm: np.ndarray | None = None
    torque_peak_ratio: float | None = None
    inner_loop: str = "computed-torque"
    param_error_initial: float | None = None
    param_error_final: float | None = None
    base_param_error_initial: float | None = None
    base_param_error_final: float | None = None
    lyapunov_margin_min: float | None = None
    joint_names: tuple = ()
    x_r: np.ndarray | None = None
    offset: tuple = ()
    K1_relerr_median_loop: float | None = None
    loop_lqr_apart_median: float | None = None
    loop_memory_rel_median: float | None = None
    loop_full_Ks_apart_median: float | None = None
    loop_full_Kf_median: float | None = None


class _Stats:
    """Running totals of one run (tracking error, torque peaks, limited steps, the inner-rate log)."""

    def __init__(self, nv: int, log: bool, axes: tuple):
        self.sq_err, self.max_err, self.count, self.limited = 0.0, 0.0, 0, 0
        self.tau_peak = np.zeros(nv)
        self.log = {k: [] for k in ("t", *axes, "x_r", "f", "f_target", *(f"tau{j + 1}" for j in range(nv)))} \
            if log else {}


class _Sensors:
    """White sensor noise from one seeded generator (``sensor_seed``)."""

    def __init__(self, options: RobotOptions, nv: int):
        self.rng = np.random.default_rng(options.sensor_seed)
        self.enc, self.vel, self.fno, self.nv = options.encoder_noise, options.velocity_noise, options.force_noise, nv
        self.noisy = self.enc > 0 or self.vel > 0

    def joints(self, q, v):
        qm = q + self.enc * self.rng.standard_normal(self.nv) if self.enc > 0 else q
        vm = v + self.vel * self.rng.standard_normal(self.nv) if self.vel > 0 else v
        return qm, vm

    def force(self, f: float) -> float:
        return f + self.fno * self.rng.standard_normal() if self.fno > 0 else f


class ArmPlant:
    """The robot in the loop as the plant of Algorithm 2 (:class:`toolkit.engine.plant.Plant`), one run:
    the command ``f*(k)`` is the admittance's force reference over step k (moving from ``f*(k-1)`` along
    the raised cosine ``ramp``, ``contact.force_ramp``); the arm's inner loop runs the step; the learner
    measures the end-effector position from the encoders and the force sensor's mean over the step. It
    keeps the robot's side of the run at the outer rate: ``Qs``, ``DQs``, ``TAUs``, ``XEE``, ``XR``."""

    n = 1
    m = 1

    def __init__(self, arm, ramp: np.ndarray, N: int, robot: Robot):
        self.arm, self.ramp = arm, ramp.tolist()  # Python floats: NumPy scalars are slower
        nv, d = robot.nv, len(robot.axis_names)
        self.Qs, self.DQs, self.TAUs = np.empty((N, nv)), np.empty((N, nv)), np.zeros((N, nv))
        self.XEE, self.XR = np.empty((N, d)), np.empty(N)
        self.f_prev = 0.0

    def start(self, x0: np.ndarray) -> np.ndarray:
        self.arm.start(float(x0[0, 0]))
        self.f_prev = self.arm.f_meas  # the force at rest: the first ramp starts from it
        return np.array([[self.arm.measured_position()]])

    def step(self, k: int, f_star: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        arm, command = self.arm, float(f_star[0, 0])
        self.Qs[k], self.DQs[k], self.XEE[k], self.XR[k] = arm.snapshot()
        f_mean = arm.outer_step(k, self.f_prev, command, self.ramp)
        self.TAUs[k] = arm.tau0
        self.f_prev = command
        return np.array([[f_mean]]), np.array([[arm.measured_position()]])


def simulate_robot(scenario, method, robot: Robot, options: RobotOptions, noise: np.ndarray,
                   progress: Progress | None = None):
    """Run ``method`` with ``robot`` in the loop: Algorithm 2 around the arm's inner loop. Batch size 1.

    Parameters
    ----------
    scenario : Scenario
        The scenario (the environment (1) acts on the end effector).
    method : Method
        A method of :mod:`toolkit.critics` for one run (:class:`toolkit.critics.base.Method`).
    robot : Robot
        The arm (:func:`toolkit.robot.catalog.load_robot`).
    options : RobotOptions
        The inner loop, the admittance and the sensors.
    noise : (N, 1, m) ndarray
        The exploration noise (43) of each step, before the method's exploration factor.
    progress : Progress, optional
        A progress bar advanced per outer step.

    Returns
    -------
    trace : Trace
        The run at the outer rate, as the ideal loop records it (x, p, xd, f, K, e).
    robot_trace : RobotTrace
        The robot's side of the run.

    Raises
    ------
    WorkspaceError (an InputError)
        where the virtual trajectory leaves the workspace (the step and the point are named).
    JointLimitError (an InputError)
        where a joint leaves its limits (the step, the inner step and the joint are named).
    DivergenceError
        where the arm's state or torque becomes non-finite.
    InputError
        If ``noise`` holds a batch of more than one run.

    Examples
    --------
    The optimum applied through the arm: the end effector tracks the virtual trajectory to a
    fraction of a millimetre.

    >>> import numpy as np
    >>> from toolkit import LQRMethod, RobotOptions, build_scenario, ground_truth, load_robot, simulate_robot
    >>> scenario = build_scenario("paper", steps=20)
    >>> method = LQRMethod(ground_truth(scenario.problem).K_opt)
    >>> trace, robot_trace = simulate_robot(scenario, method, load_robot("planar2"), RobotOptions(),
    ...                                     np.zeros((20, 1, 1)))
    >>> trace.x.shape, bool(robot_trace.tracking_rms_m < 1e-4)
    ((20, 1, 1), True)
    """
    N, B, m = noise.shape
    if B != 1:
        raise InputError(f"robot: the robot loop runs one seed at a time, got a batch of {B}")
    spec, env, ref, pb = scenario.spec, scenario.env, scenario.ref, scenario.problem
    T = spec.sample_time
    options, n_inner = options.for_robot(robot).validated(T, robot)
    dt = 1.0 / options.inner_rate_hz
    contact = spring_damper(env, T)
    stats = _Stats(robot.nv, options.inner_log, robot.axis_names)
    sensors = _Sensors(options, robot.nv)
    if robot.joint_space_control:
        arm = PlanarArm(robot, options, n_inner, dt, contact, stats, sensors)
    else:
        arm = TaskSpaceArm(robot, options, n_inner, dt, contact, stats, sensors)
    plant = ArmPlant(arm, force_ramp(n_inner, dt, options.force_ramp_s), N, robot)
    p, valid = ref.states(N)
    x0 = np.asarray(scenario.x0, dtype=float).reshape(1, -1)[:, :1]
    trace = run_plant(plant, method, pb.S, pb.R, ref, p, valid, x0, noise, progress=progress, check_every=1)
    limits = np.asarray(robot.effort_limit, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = float(np.max(stats.tau_peak / limits)) if np.all(limits > 0) else None
    rtrace = RobotTrace(q=plant.Qs, dq=plant.DQs, tau=plant.TAUs, x_ee=plant.XEE, tracking_rms_m=math.sqrt(stats.sq_err / stats.count),
                        tracking_max_m=math.sqrt(stats.max_err), torque_peak_Nm=float(stats.tau_peak.max()),
                        torque_limited_steps=stats.limited,
                        inner={k2: np.asarray(v2) for k2, v2 in stats.log.items()},
                        torque_peak_per_joint_Nm=stats.tau_peak.copy(), effort_limit_Nm=limits,
                        torque_peak_ratio=ratio, inner_loop=options.inner_loop, joint_names=robot.joint_names,
                        x_r=plant.XR, offset=tuple(options.offset), **arm.finish())
    return trace, rtrace
