"""Which folders the toolkit may write into: one rule for every command that writes (``simulate``,
``reproduce``, ``sweep``, ``tune``).

A folder is the toolkit's when it holds a marker, :data:`MARKER`, that the toolkit wrote: a small JSON
record of the folder's kind (``simulate``, ``reproduce``, ``sweep``, ``tune`` or ``temporary``) and of the
entries the toolkit put there, with a SHA-256 checksum of that record. Ownership is proven by the
marker, never guessed from the names or suffixes of the files. :func:`check_out` is the rule:

* a missing or empty folder may be written;
* a folder that holds anything is written only if its marker is valid, of the same kind, and lists
  every entry the folder holds (besides the marker and the toolkit's own half-written temporaries of
  those entries); otherwise it is refused, and nothing in it is changed;
* a folder that is not writable is refused (never replaced by a writable one), and so is a symbolic
  link (a swap would replace the link, not the folder) and, for a result set that is swapped in whole,
  the current directory or a folder that holds it.

Cheap to import: no NumPy.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

from ..errors import InputError

__all__ = ["MARKER", "write_marker", "read_marker", "check_out", "claim"]

MARKER = ".occ-owner.json"
_SALT = "occ-toolkit folder owner v1"


def _checksum(record: dict) -> str:
    text = json.dumps({**record, "salt": _SALT}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_marker(folder: Path, kind: str, entries) -> None:
    """Write ``folder/.occ-owner.json``: the folder is the toolkit's, of ``kind``, holding ``entries``."""
    record = {"toolkit": "occ", "kind": kind, "entries": sorted(set(entries) - {MARKER})}
    text = json.dumps({**record, "checksum": _checksum(record)}, indent=1) + "\n"
    tmp = folder / f"{MARKER}.{os.getpid()}.tmp"
    tmp.write_text(text)
    os.replace(tmp, folder / MARKER)


def read_marker(folder: Path) -> dict | None:
    """The folder's marker record when it is one the toolkit wrote (its checksum matches), else None."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text())
        record = {k: data[k] for k in ("toolkit", "kind", "entries")}
        if data.get("checksum") == _checksum(record) and isinstance(record["entries"], list):
            return record
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass
    return None


def _own_temporary(name: str, entries: set) -> bool:
    """A half-written temporary of a listed entry (``.NAME.XXXX.tmp``, :func:`atomic_write_text`), or of the
    marker itself."""
    if name.startswith(MARKER + ".") and name.endswith(".tmp"):
        return True
    return name.startswith(".") and name.endswith(".tmp") and name[1:].split(".", 1)[0] in \
        {e.split(".", 1)[0] for e in entries}


def foreign_entries(folder: Path, kind: str) -> list[str] | None:
    """The entries of ``folder`` the toolkit cannot prove it wrote as a folder of ``kind`` (all of them when
    the marker is missing, damaged or of another kind); None when the folder is empty or missing."""
    try:
        names = sorted(e.name for e in Path(folder).iterdir())
    except FileNotFoundError:
        return None
    if not names:
        return None
    record = read_marker(folder)
    if record is None or record["kind"] != kind:
        return [n for n in names if n != MARKER] or names
    entries = set(record["entries"])
    return [n for n in names if n != MARKER and n not in entries and not _own_temporary(n, entries)]


def check_out(path, kind: str, whole: bool) -> Path:
    """``--out`` for a folder of ``kind``, checked by the rule of this module; ``whole`` for a result set
    that replaces the folder in one swap (``simulate``, ``reproduce``). Raises :class:`InputError`
    naming ``--out``; changes nothing."""
    out = Path(path)
    if out.is_symlink():
        raise InputError(f"--out: {str(out)!r} is a symbolic link; expected a directory (or a new name)")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {str(out)!r} exists and is not a directory")
    if whole:
        here, target = Path.cwd().resolve(), out.resolve()
        if target == here or target in here.parents:
            raise InputError(f"--out: {str(out)!r} is the current directory or holds it; a result set replaces "
                             "its folder whole: expected a subfolder (e.g. --out out/run)")
        if out.exists() and os.path.ismount(out):
            raise InputError(f"--out: {str(out)!r} is a mount point; expected a folder inside it")
    if out.is_dir():
        if not os.access(out, os.W_OK | os.X_OK) or not out.stat().st_mode & stat.S_IWUSR:  # root too
            raise InputError(f"--out: the directory {str(out)!r} is not writable (it is left as it is)")
        foreign = foreign_entries(out, kind)
        if foreign:
            raise InputError(f"--out: {str(out)!r} holds files the toolkit cannot prove it wrote as an `occ {kind}` "
                             f"result ({foreign[:5]}{' ...' if len(foreign) > 5 else ''}; its marker {MARKER} is "
                             "missing, damaged, of another command or does not list them); "
                             "expected a new or empty directory, or an earlier result of the same command "
                             "(nothing was changed)")
    return out


def claim(path, kind: str, entries) -> Path:
    """Check ``--out`` (:func:`check_out`) for a folder written file by file (a sweep's or a study's
    store), create it, and mark it as the toolkit's, holding ``entries``."""
    out = check_out(path, kind, whole=False)
    try:
        out.mkdir(parents=True, exist_ok=True)
        record = read_marker(out)
        if record is None or set(entries) - set(record["entries"]):
            write_marker(out, kind, set(entries) | set(record["entries"] if record else ()))
    except OSError as exc:
        raise InputError(f"--out: cannot write to the directory {str(out)!r} ({exc.strerror or exc})") from None
    return out
