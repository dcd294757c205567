"""A non-editable install finds the data it reads at run time from any folder: the arm's URDF
(``robots/``) and the tuning records (``benchmarks/tuning/``) are package data (issue 19, item 7: a
``pip install .`` used to lose both, and ``occ simulate --robot planar2`` failed outside the repository)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # builds a wheel (pip fetches the build backend), and the installed copy compiles its kernels
def test_a_non_editable_install_runs_from_another_folder(tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site), str(ROOT)],
                   check=True, capture_output=True, text=True, cwd=tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}  # the installed copy first on the path
    where = subprocess.run([sys.executable, "-c", "import toolkit; print(toolkit.__file__)"], check=True,
                           capture_output=True, text=True, cwd=elsewhere, env=env).stdout.strip()
    assert Path(where).is_relative_to(site)
    proc = subprocess.run([sys.executable, "-m", "toolkit", "simulate", "--robot", "planar2", "--method", "lqr",
                           "--steps", "5", "--out", "run", "--no-progress"], capture_output=True, text=True,
                          cwd=elsewhere, env=env)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((elsewhere / "run" / "summary.json").read_text())["robot_settings"]["robot"] == "planar2"
    code = ("from toolkit.study.reproduce import tuning_records; r = tuning_records(); "
            "print(sorted((s, m, len(v['K1'])) for s, ms in r.items() for m, v in ms.items()))")
    records = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=elsewhere,
                             env=env).stdout
    assert "('paper', 'paper', 100)" in records and "('episodic', 'drift', 100)" in records
