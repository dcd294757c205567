import os
import sys
from pathlib import Path

import numpy as np
import pytest

from toolkit.model.scenarios import build_scenario


@pytest.fixture(scope="session", autouse=True)
def compiled_drivers(request):
    """For a session of more than 50 tests (the suite, the fast lane): every method's drivers compiled
    (or loaded from the cache) first, one process per core, so that a fresh clone's cold compile runs
    two at a time instead of one test after another (``occ compile``). ``OCC_TEST_PRECOMPILE=0`` skips
    it; a session of a few tests compiles on first use."""
    if request.session.testscollected > 50 and os.environ.get("OCC_TEST_PRECOMPILE", "1") != "0":
        from toolkit.study.precompile import precompile

        precompile(workers=os.cpu_count() or 1)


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
