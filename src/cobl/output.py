"""The one output layer: every command that writes a folder goes through it.

A command's ``--out`` is opened once, before any work, by :func:`staged_output` (a folder that
is written whole and swapped in at the end: ``demo``, ``plan``, ``benchmark``, ``simulate``,
``data fit-deviations`` and each suite folder of ``reproduce``) or by :func:`output_folder` (a
folder written in place: ``train``, whose checkpoints commit themselves, and ``reproduce``'s
top folder). Opening it

1. **checks the path** (:func:`resolve_output`): a symbolic link is followed to the folder it
   names (a dangling one is refused), and a file, a path under a file, an unwritable parent, a
   name too long for the file system once the staging suffix is added, and a device with less
   than :data:`MIN_FREE_BYTES` free are refused;
2. **takes the lock**: an exclusive ``flock`` on ``.NAME.lock`` beside the folder, held until
   the command ends, so a second command writing the same folder fails at once;
3. **recovers** what an interrupted earlier run left beside the folder (``.NAME.tmp-*`` staging
   folders; a ``.NAME.old-*`` backup is restored if ``--out`` is missing), deleting only
   folders that hold :data:`MARKER` or nothing;
4. **checks the folder** may be replaced: it is new, empty, or holds the :data:`MARKER` of a
   cobl command (never a training run, for any command but ``train``).

Staged output is written into ``.NAME.tmp-XXXXXXXX`` (marked at once as incomplete). When the
block completes, the marker is rewritten as complete and the staging folder is swapped in:
with Linux's ``renameat2(RENAME_EXCHANGE)`` in one atomic step (the old output then sits under
the staging name and is deleted), else by two renames (old to ``.NAME.old-*``, new to
``NAME``; a kill between them is repaired at the next start by step 3). ``--out`` therefore
always holds the complete old output or the complete new one; SIGINT / SIGTERM arriving during
the swap wait until it is done. An exception or Ctrl-C inside the block removes the staging
folder and leaves ``--out`` as it was; a full disk (``ENOSPC``, ``EDQUOT``, ``EFBIG``) becomes
one :class:`~cobl.errors.OutputError` line naming the folder.

Folders and files are created with the permissions the umask allows (``0o777`` / ``0o666``
minus the umask). Files are written through :func:`write_bytes` (a temporary name and a
rename), which :func:`write_json`, :func:`write_text` and :func:`write_npz` use too.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import io
import json
import logging
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from cobl import __version__
from cobl.errors import OutputError

log = logging.getLogger(__name__)

MARKER = ".cobl-output"
STAGING_INFIX, BACKUP_INFIX, LOCK_SUFFIX = ".tmp-", ".old-", ".lock"
# Characters the staging name adds to the folder's name: "." + NAME + ".tmp-" + 8 random.
STAGING_EXTRA = 1 + len(STAGING_INFIX) + 8
# A device with less free space than this is refused before any work (a plan's outputs are
# about 0.3 MB; a full disk otherwise fails only when the results are written).
MIN_FREE_BYTES = 1 << 20
# errno values of a write that failed for lack of space.
DISK_FULL = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
# The command whose folders no other command may replace (its checkpoints took hours).
TRAIN_COMMAND = "train"
RUN_RECORD = "run.json"  # cobl.diffusion.checkpoint.RUN: the commit record of a training run


# ---------------------------------------------------------------------------- files
def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """Permissions of a new file: ``0o666`` minus the umask."""
    return 0o666 & ~_umask()


def folder_mode() -> int:
    """Permissions of a new folder: ``0o777`` minus the umask."""
    return 0o777 & ~_umask()


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_bytes(path: str | Path, data: bytes, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary sibling and one rename, so ``path`` is
    the old file or the whole new one; ``durable``: flush file and folder to disk first (the
    checkpoints). The one place cobl's outputs reach the disk. Returns the path."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            if durable:
                handle.flush()
                os.fsync(handle.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
        if durable:
            _fsync_folder(path.parent)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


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


def write_json(path: str | Path, data: Any, durable: bool = False) -> Path:
    """Write ``data`` as strict, indented JSON (non-finite numbers as ``null``); returns the path."""
    text = json.dumps(strict_json_data(data), indent=2, allow_nan=False) + "\n"
    return write_bytes(path, text.encode("utf-8"), durable)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) through :func:`write_bytes`; returns the path."""
    return write_bytes(path, text.encode("utf-8"))


def write_npz(path: str | Path, arrays: dict[str, np.ndarray], compressed: bool = True) -> Path:
    """Write ``arrays`` as an ``.npz`` archive through :func:`write_bytes`; returns the path."""
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return write_bytes(path, buffer.getvalue())


# ---------------------------------------------------------------------------- paths
def _first_existing(path: Path) -> Path:
    while not os.path.lexists(path) and path != path.parent:
        path = path.parent
    return path


def _limit(anchor: Path, name: str, default: int) -> int:
    try:
        return os.pathconf(anchor, name)
    except (OSError, ValueError):
        return default


def resolve_output(out: str | Path, option: str = "--out") -> Path:
    """``out`` as the absolute folder to write (a symbolic link followed), after the path
    checks of the module docstring (step 1).

    Raises:
        OutputError: a dangling link, a file, a path under a file, an unwritable parent, a name
            too long, or a full device.
    """
    given = Path(out).expanduser().absolute()
    if os.path.islink(given) and not os.path.exists(given):
        raise OutputError(f"{option} {given}: is a symbolic link to {os.readlink(given)}, which does not exist")
    real = Path(os.path.realpath(given))
    if real.parent == real:
        raise OutputError(f"{option} {given}: cannot be the root folder")
    anchor = _first_existing(real.parent)
    name_max = _limit(anchor, "PC_NAME_MAX", 255)
    for part in real.relative_to(anchor).parts:  # before any look at the path itself (ENAMETOOLONG)
        extra = STAGING_EXTRA if part == real.name else 0
        if len(os.fsencode(part)) + extra > name_max:
            raise OutputError(f"{option} {given}: the name {part[:40]!r}… is {len(os.fsencode(part))} bytes; "
                              f"at most {name_max - extra} fit (the file system allows {name_max}"
                              + (", and cobl stages the output beside it under a longer name)" if extra else ")"))
    path_max = _limit(anchor, "PC_PATH_MAX", 4096)
    if len(os.fsencode(str(real))) + STAGING_EXTRA >= path_max:
        raise OutputError(f"{option} {given}: the path is too long for the file system ({path_max} bytes at most)")
    if real.exists() and not real.is_dir():
        raise OutputError(f"{option} {given}: is a file, not a folder")
    if not anchor.is_dir():
        raise OutputError(f"{option} {given}: {anchor} is a file, not a folder")
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {given}: cannot write in {anchor} (permission denied)")
    free = shutil.disk_usage(anchor).free
    if free < MIN_FREE_BYTES:
        raise OutputError(f"{option} {given}: no space left on the device of {anchor} ({free} bytes free)")
    return real


def read_marker(folder: Path) -> dict | None:
    """The :data:`MARKER` of ``folder`` as a dict (``{}`` when unreadable), ``None`` without one."""
    path = folder / MARKER
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _contents(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def check_replaceable(out: Path, command: str, option: str = "--out") -> None:
    """Refuse to replace ``out`` unless it is missing, empty, or a cobl output that ``command``
    may replace (step 4 of the module docstring).

    Raises:
        OutputError: with the reason.
    """
    if not out.is_dir() or not _contents(out):
        return
    marker = read_marker(out)
    if marker is None:
        names = _contents(out)
        listing = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
        raise OutputError(f"{option} {out}: exists and was not written by cobl (no {MARKER} file; it holds {listing}); "
                          "remove it or choose another folder")
    if command != TRAIN_COMMAND and (marker.get("command") == TRAIN_COMMAND or (out / RUN_RECORD).exists()):
        raise OutputError(f"{option} {out}: holds a training run; cobl {command} does not replace it "
                          "(choose another folder)")


def mark_output(folder: Path, command: str, complete: bool = True) -> None:
    """Write the :data:`MARKER` file into ``folder``: a complete output's through a rename; an
    incomplete (staging) folder's in place, so that from the moment it exists, however short
    of its content, it marks the folder as cobl's (:func:`_ours`)."""
    data = {"command": command, "cobl": __version__, "complete": complete}
    if complete:
        write_json(folder / MARKER, data)
        return
    fd = os.open(folder / MARKER, os.O_WRONLY | os.O_CREAT | os.O_EXCL, file_mode())
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        json.dump(data, handle)


def _remove_ours(folder: Path) -> None:
    """Delete ``folder``, its :data:`MARKER` last, so a deletion cut short leaves a folder that
    is empty or still marked (which :func:`_recover` may then finish)."""
    if not os.path.isdir(folder) or os.path.islink(folder):
        return
    for child in folder.iterdir():
        if child.name == MARKER:
            continue
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()
    with contextlib.suppress(FileNotFoundError):
        (folder / MARKER).unlink()
    folder.rmdir()


def _ours(folder: Path) -> bool:
    """Whether ``folder`` is a real folder cobl may delete: marked, or empty."""
    return folder.is_dir() and not folder.is_symlink() and ((folder / MARKER).is_file() or not _contents(folder))


def _leftover_kind(name: str, out: Path) -> str | None:
    """``"staging"`` or ``"backup"`` when ``name`` is exactly a name this layer gives such a
    folder of ``out`` (``.NAME.tmp-`` or ``.NAME.old-`` and tempfile's 8 random characters),
    else ``None`` (so ``.a.tmp-x.tmp-…``, staged for a folder ``a.tmp-x``, is not ``a``'s)."""
    for kind, infix in (("staging", STAGING_INFIX), ("backup", BACKUP_INFIX)):
        head = f".{out.name}{infix}"
        rest = name[len(head):]
        if name.startswith(head) and len(rest) == 8 and all(c.isalnum() or c == "_" for c in rest):
            return kind
    return None


def _recover(out: Path) -> list[str]:
    """Step 3 of the module docstring, under the lock; returns what was done, for the log."""
    done = []
    leftovers = sorted((p for p in out.parent.iterdir() if _leftover_kind(p.name, out)), key=lambda p: p.name)
    for path in leftovers:
        if not _ours(path):
            continue
        if _leftover_kind(path.name, out) == "backup" and not os.path.lexists(out):
            os.replace(path, out)
            done.append(f"restored {out} from {path.name}")
            continue
        _remove_ours(path)
        done.append(f"removed {path.name}")
    return done


# ---------------------------------------------------------------------------- lock
class _Lock:
    """An exclusive ``flock`` on ``.NAME.lock`` beside ``out`` (the file holds the pid)."""

    def __init__(self, out: Path, option: str) -> None:
        self.path = out.parent / f".{out.name}{LOCK_SUFFIX}"
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, file_mode())
            try:
                if self._take(fd, out, option):
                    break
            except BaseException:
                os.close(fd)
                raise
            os.close(fd)
        self.fd = fd

    def _take(self, fd: int, out: Path, option: str) -> bool:
        """Lock ``fd`` and write the pid; ``False`` when the file was unlinked by its last
        holder between the open and the lock (then open it again)."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode("ascii", "replace").strip() or "?"
            raise OutputError(f"{option} {out}: another cobl process (pid {holder}) is writing it; "
                              "wait for it to finish or choose another folder") from None
        try:
            if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                return False
        except FileNotFoundError:
            return False
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        return True

    def release(self) -> None:
        try:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
        finally:
            os.close(self.fd)


# ---------------------------------------------------------------------------- swap
def _exchange(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` atomically (Linux ``renameat2(RENAME_EXCHANGE)``);
    ``False`` where the system or file system cannot, so the caller falls back to renames."""
    if not sys.platform.startswith("linux"):
        return False
    function = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if function is None:
        return False
    at_fdcwd, rename_exchange = -100, 2
    if function(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(b))


@contextlib.contextmanager
def _signals_held(final: bool) -> Iterator[None]:
    """SIGINT and SIGTERM arriving inside the block take effect after it. A held SIGTERM then
    ends the process as it would have; a held SIGINT is re-raised as KeyboardInterrupt unless
    ``final`` (nothing but printing follows the block: the command completes, with a warning)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {s: signal.signal(s, lambda number, frame: caught.append(number)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    if signal.SIGTERM in caught:
        signal.raise_signal(signal.SIGTERM)
    if signal.SIGINT in caught:
        if not final:
            raise KeyboardInterrupt
        log.warning("interrupted while the output was being swapped in; it was completed first")


def _swap_in(staging: Path, out: Path) -> None:
    """Put the complete ``staging`` folder at ``out`` (module docstring) and delete the old one."""
    if not os.path.lexists(out):
        os.rename(staging, out)
        return
    if _exchange(staging, out):
        old = staging
    else:
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}{BACKUP_INFIX}"))
        os.rmdir(old)
        os.rename(out, old)
        try:
            os.rename(staging, out)
        except BaseException:
            os.rename(old, out)
            raise
    try:
        _remove_ours(old)
    except OSError as error:  # the new output is in place; the next opening finishes this
        log.warning("could not delete the previous output %s: %s", old, error.strerror or error)


def _disk_error(error: BaseException, out: Path, option: str) -> OutputError | None:
    """The one-line error for a write that failed for lack of space, else ``None``."""
    if isinstance(error, OSError) and not isinstance(error, OutputError) and error.errno in DISK_FULL:
        where = f" ({error.filename})" if error.filename else ""
        return OutputError(f"{option} {out}: cannot write{where}: {error.strerror or os.strerror(error.errno)}; "
                           f"the previous contents of {out} are unchanged")
    return None


class _Opened:
    """Steps 1–3 of the module docstring for ``out``: the real folder, the lock held, leftovers
    recovered, and the parent folders this opening created (removed again on failure)."""

    def __init__(self, out: str | Path, option: str) -> None:
        self.option = option
        self.path = resolve_output(out, option)
        self.created = []
        parent = self.path.parent
        while not parent.exists():
            self.created.append(parent)
            parent = parent.parent
        try:
            for folder in reversed(self.created):
                folder.mkdir(mode=folder_mode())
        except OSError as error:
            self.remove_created()
            raise OutputError(f"{option} {self.path}: cannot create {error.filename}: {error.strerror or error}") from None
        try:
            self.lock = _Lock(self.path, option)
        except BaseException:
            self.remove_created()
            raise
        for line in _recover(self.path):
            log.info("%s: %s (left by an interrupted run)", option, line)

    def remove_created(self) -> None:
        for folder in self.created:
            with contextlib.suppress(OSError):
                folder.rmdir()

    def fail(self, error: BaseException) -> OutputError | None:
        """Clean up after ``error``; returns the disk-full error to raise instead, if it is one."""
        self.lock.release()
        if not os.path.lexists(self.path):
            self.remove_created()
        return _disk_error(error, self.path, self.option)


@contextlib.contextmanager
def staged_output(out: str | Path, command: str, option: str = "--out", final: bool = True) -> Iterator[Path]:
    """Open ``out`` (checks, lock, recovery: module docstring), yield an empty staging folder
    to write into, and when the block completes swap it in as ``out``; an exception leaves
    ``out`` as it was. ``final``: nothing but printing follows (see :func:`_signals_held`).

    Raises:
        OutputError: ``out`` cannot be written or replaced (before the block runs), or the disk
            filled up while writing.
    """
    opened = _Opened(out, option)
    staging = None
    try:
        check_replaceable(opened.path, command, option)
        staging = Path(tempfile.mkdtemp(dir=opened.path.parent, prefix=f".{opened.path.name}{STAGING_INFIX}"))
        mark_output(staging, command, complete=False)
        os.chmod(staging, folder_mode())
        yield staging
        mark_output(staging, command)
        with _signals_held(final):
            check_replaceable(opened.path, command, option)  # nothing else wrote it meanwhile
            _swap_in(staging, opened.path)
    except BaseException as error:
        if staging is not None:
            with contextlib.suppress(OSError):
                _remove_ours(staging)  # the new output, or after a swap the old one
        replacement = opened.fail(error)
        if replacement is not None:
            raise replacement from None
        raise
    opened.lock.release()


@contextlib.contextmanager
def output_folder(out: str | Path, command: str, option: str = "--out",
                  check: Callable[[Path], None] | None = None) -> Iterator[Path]:
    """Open ``out`` (checks, lock, recovery), create and mark it, and yield it to be written
    in place; the lock is held until the block ends. ``check(folder)`` replaces the usual
    :func:`check_replaceable` rule (``train`` has its own: a run to resume, or nothing).

    Raises:
        OutputError: ``out`` cannot be written or is refused (before the block runs), or the
            disk filled up while writing.
    """
    opened = _Opened(out, option)
    existed = opened.path.is_dir()
    try:
        (check or (lambda folder: check_replaceable(folder, command, option)))(opened.path)
        opened.path.mkdir(mode=folder_mode(), exist_ok=True)
        mark_output(opened.path, command)
        yield opened.path
    except BaseException as error:
        if not existed and opened.path.is_dir() and _contents(opened.path) in ([], [MARKER]):
            _remove_ours(opened.path)  # nothing was written: leave no folder behind
        replacement = opened.fail(error)
        if replacement is not None:
            raise replacement from None
        raise
    opened.lock.release()
