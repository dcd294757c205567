"""The one set of checks that occ verify and occ reproduce share (toolkit/study/checks.py)."""

from toolkit.study import checks
from toolkit.study.run import run


def test_reproduce_convergence_check_is_verifys_tolerance():
    tol = checks.TOLERANCES["K1_median"]
    rows = [{"case": "a", "K1_relerr_median": tol}, {"case": "b", "K1_relerr_median": 0.5 * tol}]
    assert checks.critic_converges(rows)["passed"]
    rows[0]["K1_relerr_median"] = tol * 1.0001
    assert not checks.critic_converges(rows)["passed"]
    assert checks.within_tolerance({"K1_median": tol * 1.0001}, {"K1_median": tol}) == {"K1_median": False}


def test_stability_and_robot_checks_can_fail():
    assert not checks.critic_stable([{"case": "a", "unstable_steps": 1}])["passed"]
    assert checks.critic_stable([{"case": "a", "unstable_steps": 0}])["passed"]
    assert not checks.robot_tracks(2 * checks.ROBOT_TRACKING_RMS_M, 1.0)["passed"]


def test_a_diverged_seed_fails_the_case(paper_scenario):
    """A seed that blows up leaves the statistics of the others, so its count is a tolerance of its own."""
    res = run(paper_scenario, "critic", seeds=range(3), noise=0.3, traces=False, divergence_bound=0.41)
    stats = checks.case_statistics(res)
    assert stats["diverged"] >= 1
    assert not checks.within_tolerance(stats, checks.TOLERANCES)["diverged"]


def test_every_seed_diverged_gives_infinite_statistics(paper_scenario):
    res = run(paper_scenario, "critic", seeds=range(2), noise=0.3, traces=False, divergence_bound=1e-3)
    stats = checks.case_statistics(res)
    assert stats["diverged"] == 2 and stats["K1_median"] == float("inf")
    assert not all(checks.within_tolerance(stats, checks.TOLERANCES).values())
