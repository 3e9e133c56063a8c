"""Output folders and files that are never left half-written.

* :func:`write_json` — the one JSON writer of the eval outputs (``results.json``,
  ``metrics.json``, settings files): NaN and ±inf become ``null`` and the file is strict JSON
  (``allow_nan=False``), written to a temporary name and renamed.
* :func:`write_text` — the same for text files (tables).
* :func:`check_output_dir` — refuses an ``--out`` that is a file, sits under a file, cannot be
  written, or exists without being a cobl output folder; the commands call it (through
  :func:`staged_output`) before any work starts.
* :func:`staged_output` — a context manager that yields an empty temporary sibling folder to
  write into and, when the block completes, renames it into place (the previous folder, if
  any, is renamed to a backup first and deleted after), so ``--out`` holds either the old
  complete output or the new complete output, never a mixture; on an exception or Ctrl-C the
  temporary folder is removed and the old output stays as it was.

A folder written this way holds the marker file :data:`MARKER`; only an empty folder or one
with the marker is ever replaced, so a mistyped ``--out`` cannot delete unrelated files.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from cobl import __version__
from cobl.errors import OutputError

MARKER = ".cobl-output"


def strict_json_data(value: Any) -> Any:
    """``value`` with NumPy scalars / arrays as plain Python and NaN / ±inf as ``None``."""
    if isinstance(value, dict):
        return {str(k): strict_json_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json_data(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json_data(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _atomic_write(path: Path, text: str) -> Path:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as strict, indented JSON (non-finite numbers as ``null``); returns the path."""
    return _atomic_write(Path(path), json.dumps(strict_json_data(data), indent=2, allow_nan=False) + "\n")


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename; returns the path."""
    return _atomic_write(Path(path), text)


def _first_existing(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_output_dir(out: str | Path, option: str = "--out") -> Path:
    """Check that ``out`` can become (or be replaced by) an output folder; returns it absolute.

    Raises:
        OutputError: ``out`` is a file, lies under a file, cannot be created or written, or
            exists, is not empty and has no :data:`MARKER` (it was not written by cobl).
    """
    out = Path(out).expanduser().absolute()
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: is a file, not a folder")
    anchor = _first_existing(out.parent)
    if not anchor.is_dir():
        raise OutputError(f"{option} {out}: {anchor} is a file, not a folder")
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {out}: cannot write in {anchor} (permission denied)")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise OutputError(
            f"{option} {out}: exists and was not written by cobl (no {MARKER} file); "
            "remove it or choose another folder"
        )
    return out


def mark_output(folder: str | Path, command: str) -> None:
    """Write the :data:`MARKER` file into ``folder``."""
    write_json(Path(folder) / MARKER, {"command": command, "cobl": __version__})


def replace_dir(new: Path, out: Path) -> None:
    """Rename the folder ``new`` to ``out``, replacing a previous ``out`` (renamed to a
    backup first, restored if the second rename fails, deleted afterwards)."""
    if not out.exists():
        os.replace(new, out)
        return
    backup = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    os.rmdir(backup)
    os.replace(out, backup)
    try:
        os.replace(new, out)
    except BaseException:
        os.replace(backup, out)
        raise
    shutil.rmtree(backup, ignore_errors=True)


@contextlib.contextmanager
def staged_output(out: str | Path, command: str, option: str = "--out") -> Iterator[Path]:
    """Check ``out`` (:func:`check_output_dir`), yield a fresh temporary sibling folder, and on
    success mark it and rename it into place (see the module docstring).

    Folders created above ``out`` for the staging are removed again when the block fails.
    """
    out = check_output_dir(out, option)
    created = []
    parent = out.parent
    while not parent.exists():
        created.append(parent)
        parent = parent.parent
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    except OSError as error:
        raise OutputError(f"{option} {out}: cannot create it: {error.strerror or error}") from None
    try:
        yield tmp
        mark_output(tmp, command)
        replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for folder in created:
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
