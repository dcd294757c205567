"""One compiled driver per method (the engine's calls leave out what they do not need with zero-step
arguments, :func:`toolkit.engine.fused.no_truth` and friends, not with ``None``)."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.critics import registry
from toolkit.engine import fused, soa
from toolkit.jit import interpreted
from toolkit.model.scenarios import build_scenario
from toolkit.study.run import engine_inputs, fused_block, run
from toolkit.truth.ground_truth import cached_ground_truth

pytestmark = pytest.mark.skipif(interpreted(), reason="the kernels are interpreted: nothing compiles")


def _variants(dispatcher, position: int, state_cls) -> list:
    """The compiled signatures of ``dispatcher`` whose argument ``position`` is a state of ``state_cls``."""
    return [sig for sig in dispatcher.signatures if getattr(sig[position], "instance_class", None) is state_cls]


@pytest.mark.parametrize("name", registry.names())
def test_the_traced_run_the_scored_ensemble_and_the_bare_one_share_one_compiled_driver(name):
    sc = build_scenario("paper", steps=30)
    run(sc, name, seeds=(0,), traces=True)  # the traced loop
    run(sc, name, seeds=(0, 1), traces=False)  # the ensemble, scored, with the lqr reference
    truth = cached_ground_truth(sc.problem)
    inputs, scoring = engine_inputs(sc, truth)
    runner = registry.make(name, sc, truth, 2, {})
    noise = np.zeros((2, sc.steps, sc.problem.m))
    fused_block(runner, inputs, scoring, noise, 1e100, score=False, reference=False)  # bench's bare ensemble
    state_cls = type(runner.state)
    assert len(_variants(fused.run_range, 1, state_cls)) == 1, fused.run_range.signatures
    if soa.has_lanes(runner.state, runner.settings, 2):
        assert len(_variants(soa.run_tiles, 1, state_cls)) == 1, soa.run_tiles.signatures


def test_the_empty_arguments_have_the_types_of_the_real_ones():
    import numba

    from toolkit.study.metrics import score_truth

    sc = build_scenario("episodic", steps=40)
    truth = cached_ground_truth(sc.problem)
    pb = sc.problem
    _, (real, scoring) = engine_inputs(sc, truth)
    assert numba.typeof(fused.no_truth(pb.n, pb.l - pb.n, pb.m)) == numba.typeof(score_truth(pb, truth))
    assert numba.typeof(fused.no_scoring()) == numba.typeof(scoring)
    assert numba.typeof(fused.no_reference(pb.m, pb.l)) == numba.typeof(np.ascontiguousarray(truth.K_opt))
    assert fused.no_truth(pb.n, pb.l - pb.n, pb.m).K_opt.shape[0] == 0


def test_occ_reproduce_compiles_ahead_only_what_it_runs():
    """Its compile ahead leaves out the per-step entry of the methods it does not put on the arm (the robot
    loop's, :func:`toolkit.engine.protocol.observe`), and every method's loop is one compiled kernel: the
    traced path and the ensemble share :func:`toolkit.engine.fused.run_range`, nothing else: its ensembles
    of 5 seeds run in the per-run loop, so no tile loop (:func:`toolkit.engine.soa.run_tiles`) is compiled."""
    import subprocess
    import sys

    code = """if True:
        from toolkit.critics import registry
        from toolkit.engine import fused, protocol, soa
        from toolkit.study.precompile import precompile
        precompile(["lstdq", registry.RECOMMENDED], workers=1, stream=False, per_step=(registry.RECOMMENDED,),
                   lanes=False)
        states = lambda d: sorted({a.instance_class.__name__ for s in d.signatures for a in s
                                   if getattr(a, "instance_class", None) in protocol._KERNELS})  # the methods' states
        print(" ".join(states(protocol.observe)), "|", " ".join(states(fused.run_range)), "|", " ".join(states(soa.run_tiles)))
    """
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    stepped, loop, tiles = out.split("|")
    assert "LSTDQState" not in stepped and "SelfTuningState" in stepped, out  # the recommended critic, self-tuning
    assert {"SelfTuningState", "LSTDQState"} <= set(loop.split()) <= {"SelfTuningState", "LSTDQState", "ScheduleState"}, out
    assert tiles.split() == [], out  # reproduce runs its ensembles of 5 seeds in the per-run loop
