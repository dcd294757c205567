import fcntl
import os
import sys
from pathlib import Path

import numpy as np
import pytest

# Under pytest-xdist (``-n N``) each worker, and the occ processes its tests start, gets an equal share of
# the cores for Numba's threads: two workers with a thread per core each would oversubscribe the cores (the
# OpenMP threads spin while they wait). Read by Numba at its import, which comes after this.
_XDIST_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _XDIST_WORKERS > 1:
    os.environ.setdefault("NUMBA_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // _XDIST_WORKERS)))

from toolkit.model.scenarios import build_scenario  # noqa: E402 - after the thread count is set


@pytest.fixture(scope="session", autouse=True)
def compiled_drivers(request):
    """For a session of more than 50 tests (the suite, the fast lane): every method's drivers compiled
    (or loaded from the cache) first, one process per core, so that a fresh clone's cold compile runs
    two at a time instead of one test after another (``occ compile``). ``OCC_TEST_PRECOMPILE=0`` skips
    it; a session of a few tests compiles on first use.

    Under pytest-xdist (``-n``) every worker has this session fixture: a lock file in the pytest cache
    lets one worker compile (with a process per core) while the others wait, then load the cache."""
    if request.session.testscollected > 50 and os.environ.get("OCC_TEST_PRECOMPILE", "1") != "0":
        from toolkit.study.precompile import precompile

        lock = request.config.cache.mkdir("occ") / "precompile.lock"
        with open(lock, "w") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            precompile(workers=os.cpu_count() or 1)


def pytest_collection_modifyitems(items):
    """Under ``pytest -n N --dist loadgroup`` (the README's command) a test file runs on one worker, as
    ``--dist loadfile`` would (its module fixtures are built once), except the files that name their own
    group: the notebooks and the site's build share one (``docs``), so the build reads the notebooks'
    executions from the docs' cache in collection order. Without pytest-xdist the marker does nothing."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


@pytest.fixture(scope="session")
def paper_scenario():
    return build_scenario("paper")


@pytest.fixture(scope="session")
def episodic_scenario():
    return build_scenario("episodic")


@pytest.fixture
def rng():
    return np.random.default_rng(20240611)


def pytest_sessionfinish(session):
    """With ``OCC_MODULES_REPORT=FILE``: write to FILE the toolkit modules no test of this session imported
    (the fast lane's check that it touches every module; docs/topics/package-layout.md)."""
    report = os.environ.get("OCC_MODULES_REPORT")
    if not report:
        return
    root = Path(__file__).resolve().parents[1] / "toolkit"
    names = {".".join(("toolkit", *p.relative_to(root).with_suffix("").parts)).removesuffix(".__init__")
             for p in root.rglob("*.py")}
    missing = sorted(n for n in names if n not in sys.modules and n != "toolkit.__main__")
    Path(report).write_text("".join(f"{n}\n" for n in missing))
