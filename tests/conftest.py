import numpy as np
import pytest

from toolkit.model.scenarios import build_scenario


@pytest.fixture(scope="session")
def paper_scenario():
    return build_scenario("paper")


@pytest.fixture(scope="session")
def episodic_scenario():
    return build_scenario("episodic")


@pytest.fixture
def rng():
    return np.random.default_rng(20240611)
