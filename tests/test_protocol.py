"""Adding a method: one module (tests/copy_critic.py) and one registry entry; the per-step path and
the fused ensemble then agree on it, as on the package's own critics."""

import numpy as np
import pytest

from toolkit.critics import registry
from toolkit.engine.protocol import kernel_of
from toolkit.model.scenarios import build_scenario
from toolkit.study.run import run


@pytest.fixture
def copy_registered(monkeypatch):
    import copy_critic

    spec = registry.MethodSpec("lstdq-copy", "the LSTD-Q critic under another name",
                               lambda sc, truth, batch, params: copy_critic.CopyCritic(sc.problem.l, sc.problem.m,
                                                                                       batch=batch, **params),
                               registry.defaults("lstdq"), 0.1, True, ("H0",))
    monkeypatch.setitem(registry.METHODS, "lstdq-copy", spec)
    return copy_critic


@pytest.mark.slow  # a critic from outside the package runs in the uncached drivers: compiled anew in every process (1 min)
def test_an_added_critic_runs_in_both_drivers_and_they_agree(copy_registered):
    sc = build_scenario("episodic", steps=1500)
    crit = registry.make("lstdq-copy", sc, None, 1, {})
    assert kernel_of(crit.state).name == "lstdq-copy"
    traced = run(sc, "lstdq-copy", seeds=(0, 1, 2))
    fused = run(sc, "lstdq-copy", seeds=(0, 1, 2), traces=False, block=2)
    original = run(sc, "lstdq", seeds=(0, 1, 2))
    for a, b, c in zip(traced.metrics, fused.metrics, original.metrics):
        for key, value in a.items():
            if isinstance(value, float):
                assert b[key] == pytest.approx(value, rel=1e-12, abs=0.0), key
                assert c[key] == value, key  # the copy is the same critic
            else:
                assert b[key] == value == c[key], key
    np.testing.assert_array_equal(traced.trace.K, original.trace.K)


def test_the_cached_kernels_share_the_package_stamp(tmp_path, monkeypatch):
    """Was: numba 0.68 has no ``caching._CacheImpl``, the stamp was silently not installed, and the cached
    fused driver kept running a critic's old step after the critic's file changed (found when a new
    ``indirect`` step ran in the per-step path but not in the fused one). Every cached kernel of the
    package is located by the package's locator, whose stamp changes with any file of engine/ or critics/."""
    import shutil

    from toolkit.critics import drift, lstdq
    from toolkit.engine import config, fused

    assert config.installed()
    stamp = config._package_stamp()
    for kernel in (fused.run_range, drift.step, lstdq.step):
        locator = kernel._cache._impl.locator
        assert getattr(type(locator), "_occ_package_stamp", False), type(locator)
        assert locator.get_source_stamp() == stamp
    copies = []
    for folder in config._KERNEL_DIRS:
        copies.append(tmp_path / folder.name)
        shutil.copytree(folder, copies[-1], ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(config, "_KERNEL_DIRS", tuple(copies))
    assert config._package_stamp() == stamp  # the same sources, the same stamp
    critic = copies[1] / "drift.py"
    critic.write_text(critic.read_text() + "\n# an edit\n")
    assert config._package_stamp() != stamp


STALE_MODULE = """
from typing import NamedTuple
from numba import njit


class {name}(NamedTuple):
    a: float


@njit(cache=True)
def twice(p):
    return 2.0 * p.a
"""

STALE_RUN = """
import sys
sys.path.insert(0, {folder!r})
import toolkit.engine.config  # the package's cache machinery, as every kernel module imports it
import stale_kernel
print(stale_kernel.twice(stale_kernel.{name}(1.5)))
"""


def test_a_cache_index_naming_a_class_that_moved_away_is_recompiled_not_raised(tmp_path):
    """Numba unpickles a kernel's cache index before it compares the source stamp; the index names the
    classes of the cached signatures. With the class renamed (as ``TileScratch`` moved from soa to scratch),
    the old index raised ``AttributeError: Can't get attribute`` at the first call. Now it is stale: the
    kernel compiles again."""
    import subprocess
    import sys

    from toolkit.engine import config

    assert config.tolerates_stale_index()
    module = tmp_path / "stale_kernel.py"
    for name in ("Before", "After"):  # the second run finds the first's index, which names Before
        module.write_text(STALE_MODULE.format(name=name))
        out = subprocess.run([sys.executable, "-c", STALE_RUN.format(folder=str(tmp_path), name=name)],
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        assert out.stdout.strip() == "3.0"
    assert list((tmp_path / "__pycache__").glob("stale_kernel.twice-*.nbi"))  # the cache was used
