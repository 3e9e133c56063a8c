"""Where the ETH/UCY files live.

The project never ships the data. A user points it at a local copy, in this order of
precedence (the first one that is *given* wins; a given folder that does not exist is an
error, never a silent fall-through to the next source):

1. the ``--data-dir DIR`` command-line option (``data_dir`` argument here),
2. the ``COBL_DATA_DIR`` environment variable,
3. the user cache folder ``<cache root>/eth_ucy``, where the cache root is ``$COBL_CACHE_DIR``
   when set, else ``$XDG_CACHE_HOME/cobl``, else ``~/.cache/cobl``.
"""

from __future__ import annotations

from cobl.errors import CoblError

import os
from pathlib import Path

KNOWN_FILES: tuple[str, ...] = (
    "biwi_eth.txt",
    "biwi_hotel.txt",
    "crowds_zara01.txt",
    "crowds_zara02.txt",
    "crowds_zara03.txt",
    "students001.txt",
    "students003.txt",
    "uni_examples.txt",
)

DATA_DIR_ENV = "COBL_DATA_DIR"
CACHE_DIR_ENV = "COBL_CACHE_DIR"

_HOW_TO = (
    "Provide them with `--data-dir DIR` or `export COBL_DATA_DIR=DIR`, where DIR is a "
    "folder holding the raw ETH/UCY text files (4 columns: frame ped x y)."
)


class DataNotFoundError(CoblError, FileNotFoundError):
    """The ETH/UCY folder or one of its files is missing; the message says how to fix it."""


class DataUnreadableError(CoblError, OSError):
    """An ETH/UCY file exists but cannot be read (permissions, I/O error); the message names it."""


def cache_root() -> Path:
    """Root of cobl's user cache: ``$COBL_CACHE_DIR``, else ``$XDG_CACHE_HOME/cobl``, else
    ``~/.cache/cobl``."""
    override = os.environ.get(CACHE_DIR_ENV)
    if override:
        return Path(override).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "cobl"


def default_data_dir() -> Path:
    """The fallback data folder ``<cache root>/eth_ucy``."""
    return cache_root() / "eth_ucy"


def _expected_list() -> str:
    return ", ".join(KNOWN_FILES)


def resolve_data_dir(data_dir: str | Path | None = None) -> Path:
    """Choose the ETH/UCY folder (see the module docstring for the precedence).

    Args:
        data_dir: the ``--data-dir`` option, or ``None`` when not given.

    Returns:
        The chosen folder (absolute), which holds at least one of :data:`KNOWN_FILES`.

    Raises:
        DataNotFoundError: the chosen folder does not exist, is not a folder, or holds none
            of the known files. The message names the expected files, the folder and the
            source it came from, and how to provide the data.
    """
    env_value = os.environ.get(DATA_DIR_ENV)
    if data_dir is not None and str(data_dir) != "":
        folder, source = Path(data_dir), "the --data-dir option"
    elif env_value:
        folder, source = Path(env_value), f"the {DATA_DIR_ENV} environment variable"
    else:
        folder, source = default_data_dir(), (
            f"the default user cache folder ({DATA_DIR_ENV} is not set and no --data-dir was given)"
        )
    folder = folder.expanduser()
    if not folder.exists():
        problem = "does not exist"
    elif not folder.is_dir():
        problem = "is not a folder"
    elif not any((folder / name).is_file() for name in KNOWN_FILES):
        problem = "holds none of the expected files"
    else:
        return folder.resolve()
    raise DataNotFoundError(
        f"ETH/UCY data not found: {folder} (from {source}) {problem}. "
        f"Expected at least one of: {_expected_list()}. {_HOW_TO}"
    )


def require_file(data_dir: str | Path, name: str) -> Path:
    """``data_dir / name``, checked to be a readable file.

    Raises:
        DataNotFoundError: it is absent (the message names the file and how to provide it).
        DataUnreadableError: it exists but cannot be opened for reading.
    """
    path = Path(data_dir) / name
    if not path.is_file():
        raise DataNotFoundError(
            f"ETH/UCY file {name!r} not found in {Path(data_dir)} (looked for {path}). "
            f"Expected files: {_expected_list()}. {_HOW_TO}"
        )
    try:
        path.open("rb").close()
    except OSError as err:
        raise DataUnreadableError(f"{path}: cannot read: {err.strerror or err}") from None
    return path
