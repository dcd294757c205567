"""Issue 24, class 6: no stale results. A sweep's chunks record the settings as resolved (defaults
included) and the identity of the code (a digest of the package's sources), so a changed default or any
edit of the code reruns the chunk; ``sweep.json`` never says "running" after the sweep stopped."""

from __future__ import annotations

import errno
import json

from toolkit.cli import main
from toolkit.study import sweep as sweep_module

SWEEP = 'scenario = "paper"\nmethod = "lstdq"\nsteps = 20\nseeds = 2\n[grid]\nnoise = [0.0, 0.1]\n'


def _run(tmp_path, capsys, extra=()):
    config = tmp_path / "s.toml"
    config.write_text(SWEEP)
    code = main(["sweep", "--config", str(config), "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress",
                 *extra])
    return code, capsys.readouterr()


def test_a_changed_default_reruns_the_chunks(tmp_path, capsys, monkeypatch):
    """Was: a sweep reused its saved rows after a method's default changed (chunks recorded only the
    settings the sweep file names)."""
    assert _run(tmp_path, capsys)[0] == 0
    from toolkit.critics import registry

    spec = registry.METHODS["lstdq"]
    changed = type(spec.defaults)({**spec.defaults, "reg": spec.defaults["reg"] * 2})
    monkeypatch.setitem(registry.METHODS, "lstdq", type(spec)(**{**spec.__dict__, "defaults": changed}))
    code, out = _run(tmp_path, capsys)
    assert code == 0, out.err
    assert "(0 reused" in out.out, out.out


def test_a_changed_code_reruns_the_chunks(tmp_path, capsys, monkeypatch):
    """Was: the package version (0.1.0 for 86 commits) was the only identity of the code."""
    assert _run(tmp_path, capsys)[0] == 0
    from toolkit.study import sweep_config

    monkeypatch.setattr(sweep_config, "code_identity", lambda: "0" * 64)  # where the chunks' inputs are made
    code, out = _run(tmp_path, capsys)
    assert code == 0 and "(0 reused" in out.out, out.out
    cells = json.loads((tmp_path / "o" / "sweep.json").read_text())["cells"]
    assert cells[0]["inputs"]["code_sha256"] == "0" * 64
    assert cells[0]["inputs"]["params"]["reg"] is not None  # the resolved defaults are recorded


def test_sweep_json_is_not_running_after_an_interrupt_during_the_figures(tmp_path, capsys, monkeypatch):
    """Was: SIGTERM during the figures (exit 130) left ``"status": "running"`` beside a metrics.csv."""
    def interrupted(*a, **k):
        raise KeyboardInterrupt("signal SIGTERM")

    monkeypatch.setattr(sweep_module, "write_figures", interrupted)
    code, _ = _run(tmp_path, capsys)
    assert code == 130
    assert json.loads((tmp_path / "o" / "sweep.json").read_text())["status"] == "interrupted"


def test_sweep_json_is_not_running_after_a_full_disk(tmp_path, capsys, monkeypatch):
    """Was: a full disk (exit 1) left ``"status": "running"``."""
    from toolkit.study import output

    real = output.atomic_write_text

    def full(path, text):
        if path.name == "metrics.csv" or (path.name == "sweep.json" and '"status": "running"' not in text):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, text)

    monkeypatch.setattr(output, "atomic_write_text", full)
    monkeypatch.setattr(sweep_module, "atomic_write_text", full)  # the sweep's own reference to it
    code, _ = _run(tmp_path, capsys)
    assert code == 1
    status = tmp_path / "o" / "sweep.json"
    assert not status.exists() or json.loads(status.read_text())["status"] != "running"
    assert not (tmp_path / "o" / "metrics.csv").exists()
