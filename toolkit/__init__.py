"""Optimal critic learning for robot interaction control (Wang, Li, Ge, Lee): ground truth, critics, metrics.

The public API is re-exported here, as python-control exports ``control.dare``: ``toolkit.build_scenario``,
``toolkit.frozen_dare``, ``toolkit.run`` ... Each name is imported from its module on first use (PEP 562),
so ``import toolkit`` (and ``occ --help``) loads nothing heavy; ``dir(toolkit)`` lists them all.
"""

import importlib

from .version import __version__

# name -> module (relative to this package) that defines it; the API reference documents each at its module
_WHERE = {
    # §II, §III-C, §IV: the problem
    "Environment": "model.environment",
    "paper_profile": "model.environment",
    "abrupt_profile": "model.environment",
    "constant_environment": "model.environment",
    "from_callables": "model.environment",
    "from_csv": "model.environment",
    "Reference": "model.reference",
    "Weights": "model.augmented",
    "AugmentedProblem": "model.augmented",
    "augment": "model.augmented",
    "ScenarioSpec": "model.scenarios",
    "Scenario": "model.scenarios",
    "build_scenario": "model.scenarios",
    "TaskFamily": "model.tasks",
    "draw_tasks": "model.tasks",
    # §III-A: the model-based ground truth
    "RiccatiSolution": "truth.riccati",
    "DareSolution": "truth.riccati",
    "q_matrix": "truth.riccati",
    "gain_from_q": "truth.riccati",
    "backward_riccati": "truth.riccati",
    "forward_riccati": "truth.riccati",
    "frozen_dare": "truth.riccati",
    "GroundTruth": "truth.ground_truth",
    "ground_truth": "truth.ground_truth",
    "LQTrajectory": "truth.qp_check",
    "riccati_rollout": "truth.qp_check",
    "solve_tracking_qp": "truth.qp_check",
    "spectral_radius": "truth.stability",
    "Certificate": "truth.certificate",
    "certify_gains": "truth.certificate",
    "gain_cost": "truth.stability",
    # §III-B, Algorithm 2: the critics and the baselines
    "PaperCritic": "critics.paper",
    "LSTDQCritic": "critics.lstdq",
    "DriftCritic": "critics.drift",
    "LQRMethod": "critics.baselines",
    "TimeInvariantMethod": "critics.baselines",
    "IndirectMethod": "critics.baselines",
    "Method": "critics.base",
    "CompiledMethod": "critics.base",
    "MethodSpec": "critics.registry",
    # §IV: runs, checks and studies
    "RunResult": "study.run",
    "run": "study.run",
    "Case": "study.verify",
    "verify": "study.verify",
    "reproduce": "study.reproduce",
    "compare": "study.compare",
    "TuneConfig": "study.tune",
    "tune": "study.tune",
    "SweepConfig": "study.sweep_config",
    "load_config": "study.sweep_config",
    "run_sweep": "study.sweep",
    # the robot in the loop
    "Robot": "robot.model",
    "load_robot": "robot.catalog",
    "RobotOptions": "robot.loop",
    "RobotTrace": "robot.loop",
    "simulate_robot": "robot.loop",
    # errors
    "InputError": "errors",
    "DivergenceError": "errors",
}

__all__ = list(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value  # the next access skips this hook
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
