"""Reading the user's input files safely: regular files only, of a bounded size.

A FIFO or a device (``/dev/zero``, ``/dev/stdin``) would block on opening or never end, and a
huge file would exhaust memory before any check ran. Every loader of user files (configs,
scenario files, ETH/UCY data files) opens them through :func:`open_regular`, and those read
whole through :func:`read_bounded`. Both raise :class:`FileLimitError` (an ``OSError``) for a
refused file and the ordinary ``OSError`` when the file cannot be opened or read; each loader
turns either into its own one-line error naming the file.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


class FileLimitError(OSError):
    """A file refused before it is read: not a regular file, or larger than the limit;
    ``str(error)`` is the reason (``not a regular file (a FIFO)``, ``larger than N bytes``)."""


def open_regular(path: str | Path) -> BinaryIO:
    """``path`` opened for binary reading, checked to be a regular file. It is opened without
    blocking (a FIFO without a writer would block) and checked on the open descriptor.

    Raises:
        FileLimitError: it is not a regular file.
        OSError: it cannot be opened.
    """
    nonblocking = getattr(os, "O_NONBLOCK", 0)  # POSIX; Windows has no FIFOs to block on
    fd = os.open(path, os.O_RDONLY | nonblocking)
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _KINDS if test(mode)), "a special file")
            raise FileLimitError(f"not a regular file ({kind})")
        if nonblocking:
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them (reads one more to
    tell).

    Raises:
        FileLimitError: it is not a regular file, or it is larger than ``max_bytes``.
        OSError: it cannot be opened or read.
    """
    with open_regular(path) as handle:
        raw = handle.read(max_bytes + 1)
    if len(raw) > max_bytes:
        raise FileLimitError(f"larger than {max_bytes} bytes")
    return raw
