"""One loop of Algorithm 2 around any plant: :func:`toolkit.engine.stepwise.run_plant` (the loop the
robot in the loop runs, stepped from Python) on the ideal plant (1) gives the trace of the compiled loop
(:func:`toolkit.engine.fused.run_range`) for every registered method, and the robot is that loop's plant.

Exact: the Python loop calls the compiled loop's own equations (``command_batch``, ``environment_batch``
and ``utility_batch`` of :mod:`toolkit.engine.loop` around ``impedance_force``, ``environment_step`` and
``utility``), so the traces and the diagnostics are equal bit for bit, every branch of every critic included.
"""

import numpy as np
import pytest

from toolkit.critics import registry
from toolkit.engine.noise import exploration_noise
from toolkit.engine.plant import IdealPlant
from toolkit.engine.stepwise import run_plant, simulate
from toolkit.model.scenarios import build_scenario
from toolkit.truth.ground_truth import cached_ground_truth

pytestmark = pytest.mark.slow  # the traced loop of every method compiles cold in minutes

STEPS = 300


@pytest.mark.parametrize("scenario", ["paper", "episodic"])
@pytest.mark.parametrize("name", registry.names())
def test_run_plant_on_the_ideal_plant_is_the_compiled_loop(name, scenario):
    sc = build_scenario(scenario, steps=STEPS)
    truth = cached_ground_truth(sc.problem)
    pb, seeds = sc.problem, (0, 1)
    e = np.ascontiguousarray(exploration_noise(seeds, sc.steps, pb.m, registry.spec(name).default_noise)
                             .transpose(1, 0, 2))
    compiled_method = registry.make(name, sc, truth, len(seeds), {})
    python_method = registry.make(name, sc, truth, len(seeds), {})
    compiled = simulate(pb, sc.env, sc.ref, compiled_method, sc.x0, e)
    p, valid = sc.ref.states(sc.steps)
    x0 = np.broadcast_to(np.asarray(sc.x0, dtype=float).reshape(1, -1), (len(seeds), sc.env.n))
    python = run_plant(IdealPlant(sc.env), python_method, pb.S, pb.R, sc.ref, p, valid, x0, e)
    for field in ("x", "f", "K", "e"):
        a, b = getattr(python, field), getattr(compiled, field)
        assert a.shape == b.shape, field
        np.testing.assert_array_equal(a, b, err_msg=field)
    assert python_method.diagnostics() == compiled_method.diagnostics()
