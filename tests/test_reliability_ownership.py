"""Issue 24, class 1: one ownership rule for every folder the toolkit writes. A folder is the toolkit's
only when it holds the marker the toolkit wrote (with its own checksum) listing what it holds; a folder
with anything else is refused and left as it was, never emptied; a read-only ``--out`` is refused, not
replaced; ``--out .`` is a clear refusal (was: "Device or resource busy")."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from toolkit.cli import main

SWEEP = 'scenario = "paper"\nmethod = "lqr"\nsteps = 20\nseeds = 2\n[grid]\nnoise = [0.0]\n'


def _snapshot(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _commands(tmp_path: Path, out: Path) -> dict:
    config = tmp_path / "sweep.toml"
    config.write_text(SWEEP)
    return {
        "simulate": ["simulate", "--method", "lqr", "--steps", "20", "--out", str(out), "--no-progress"],
        "reproduce": ["reproduce", "--out", str(out), "--no-progress"],
        "sweep": ["sweep", "--config", str(config), "--out", str(out), "--workers", "1", "--no-progress",
                  "--no-figures"],
        "tune": ["tune", "--method", "paper", "--trials", "2", "--batch", "2", "--seeds", "1000", "--steps", "30",
                 "--out", str(out), "--no-progress"],
    }


FOREIGN = {  # a user's own files that look like a result of each command
    "simulate": {"summary.json": b'{"mine": 1}\n'},
    "reproduce": {"holiday.png": b"\x89PNG my photo", "report.md": b"my notes\n"},
    "sweep": {"metrics.csv": b"my,table\n", "notes.txt": b"keep me\n"},
    "tune": {"best.json": b"{}\n", "thesis.tex": b"\\begin{document}\n"},
}


@pytest.mark.parametrize("command", sorted(FOREIGN))
def test_a_folder_with_the_users_files_is_refused_and_left_as_it_was(tmp_path, capsys, command):
    """Was: ``occ reproduce --out pics`` deleted the user's ``*.png`` (a folder taken for a result set by
    file suffix); ``occ simulate`` replaced a folder holding the user's own summary.json; ``occ sweep``
    overwrote metrics.csv beside foreign files."""
    out = tmp_path / "mine"
    out.mkdir()
    for name, data in FOREIGN[command].items():
        (out / name).write_bytes(data)
    before = _snapshot(out)
    code = main(_commands(tmp_path, out)[command])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "--out" in err and "cannot prove" in err
    assert _snapshot(out) == before


@pytest.mark.parametrize("command", ["simulate", "sweep", "tune"])
def test_a_read_only_out_is_refused_not_replaced(tmp_path, capsys, command):
    """Was: a read-only ``--out`` was replaced by a writable folder of the same name."""
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    inode = out.stat().st_ino
    try:
        code = main(_commands(tmp_path, out)[command])
        err = capsys.readouterr().err
        assert code == 2, err
        assert "not writable" in err
        assert out.stat().st_ino == inode and (out.stat().st_mode & 0o777) == 0o555 and not os.listdir(out)
    finally:
        out.chmod(0o755)


@pytest.mark.parametrize("command", ["simulate", "reproduce"])
def test_out_dot_is_a_clear_refusal(tmp_path, capsys, monkeypatch, command):
    """Was: ``--out .`` exited 1 with ``internal error: OSError: [Errno 16] Device or resource busy``."""
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    code = main(_commands(tmp_path, Path("."))[command])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "current directory" in err and "internal error" not in err


def test_a_forged_or_edited_marker_proves_nothing(tmp_path, capsys):
    out = tmp_path / "s"
    args = _commands(tmp_path, out)["simulate"]
    assert main(args) == 0
    marker = out / ".occ-owner.json"
    record = json.loads(marker.read_text())
    record["entries"].append("photo.png")  # a marker edited by hand: its checksum no longer matches
    marker.write_text(json.dumps(record))
    (out / "photo.png").write_bytes(b"mine")
    capsys.readouterr()
    assert main(args) == 2
    assert (out / "photo.png").read_bytes() == b"mine"


def test_a_result_set_of_another_command_is_not_taken(tmp_path, capsys):
    """A folder the toolkit wrote for ``occ sweep`` is not an ``occ simulate`` result set."""
    out = tmp_path / "o"
    cmds = _commands(tmp_path, out)
    assert main(cmds["sweep"]) == 0
    before = _snapshot(out)
    capsys.readouterr()
    assert main(cmds["simulate"]) == 2
    assert _snapshot(out) == before


def test_reruns_into_the_toolkits_own_folders_still_work(tmp_path, capsys):
    for command in ("simulate", "sweep"):
        out = tmp_path / command
        args = _commands(tmp_path, out)[command]
        assert main(args) == 0 and main(args) == 0, capsys.readouterr().err


def test_the_committed_reproduce_folder_is_the_toolkits():
    """``occ reproduce --out docs/reproduce`` (the README's command) may replace the committed set."""
    from toolkit.study.ownership import foreign_entries

    folder = Path(__file__).resolve().parents[1] / "docs" / "reproduce"
    assert foreign_entries(folder, "reproduce") == []
