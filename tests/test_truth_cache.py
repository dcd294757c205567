"""The ground truth's disk cache (:func:`toolkit.truth.ground_truth.cached_ground_truth`): what it gives back is
the truth computed anew, bit for bit; a file cut short, another problem, other code or the cache turned off
each compute it again."""

from dataclasses import fields

import numpy as np
import pytest

from toolkit.model.scenarios import build_scenario
from toolkit.truth import ground_truth as gt


def _assert_same(a, b):
    np.testing.assert_array_equal(a.frozen_cost, b.frozen_cost)
    for name in ("backward", "frozen", "forward"):
        x, y = getattr(a, name), getattr(b, name)
        for f in fields(x):
            np.testing.assert_array_equal(getattr(x, f.name), getattr(y, f.name), err_msg=f"{name}.{f.name}")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(gt.TRUTH_CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(gt, "_CACHE", type(gt._CACHE)())  # this process's memory: empty, and restored after
    return tmp_path


def test_the_kept_truth_is_the_truth_computed_anew(cache):
    pb = build_scenario("paper", steps=60).problem
    first = gt.cached_ground_truth(pb)
    (kept,) = cache.glob("*.npz")
    gt._CACHE.clear()
    again = gt.cached_ground_truth(pb)  # read from the file
    assert again is not first
    _assert_same(again, gt.ground_truth(pb))
    kept.write_bytes(kept.read_bytes()[:200])  # a file cut short (a kill while writing cannot leave one: renamed)
    gt._CACHE.clear()
    _assert_same(gt.cached_ground_truth(pb), first)
    gt._CACHE.clear()
    assert gt._load(kept, gt._key(pb)) is not None  # written again, whole
    assert not list(cache.glob(".tmp-*"))


def test_another_problem_or_other_code_is_another_key(cache, monkeypatch):
    a = build_scenario("paper", steps=60).problem
    b = build_scenario("paper", steps=60, R1=0.01).problem
    assert gt._key(a) != gt._key(b)
    gt.cached_ground_truth(a)
    gt.cached_ground_truth(b)
    assert len(list(cache.glob("*.npz"))) == 2
    before = gt._key(a)
    gt._code_stamp.cache_clear()
    monkeypatch.setattr(gt, "_SOURCES", gt._SOURCES[:-1])  # as if the code had changed
    try:
        assert gt._key(a) != before
    finally:
        gt._code_stamp.cache_clear()
    path = cache / f"{before}.npz"
    assert gt._load(path, "another key") is None  # a file holds its key: renamed by hand, it is not read


def test_the_cache_turned_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(gt.TRUTH_CACHE_ENV, "off")
    monkeypatch.setattr(gt, "_CACHE", type(gt._CACHE)())
    assert gt.truth_cache_dir() is None
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    gt.cached_ground_truth(build_scenario("paper", steps=30).problem)
    assert not list(tmp_path.rglob("*.npz"))
    monkeypatch.setenv(gt.TRUTH_CACHE_ENV, "")
    assert gt.truth_cache_dir() == tmp_path / ".cache" / "occ-toolkit" / "truth"


def test_an_unwritable_folder_leaves_the_cache_out(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv(gt.TRUTH_CACHE_ENV, str(blocked / "truth"))
    monkeypatch.setattr(gt, "_CACHE", type(gt._CACHE)())
    pb = build_scenario("paper", steps=30).problem
    _assert_same(gt.cached_ground_truth(pb), gt.ground_truth(pb))
