"""On-disk cache of processed windows, keyed by the processing config and the files' bytes.

The key is the SHA-256 of a JSON document holding the config and each file's SHA-256, so a
changed (or renamed) file or a changed stride/horizon/dt gives a new key. Entries are ``.npz``
files under ``<cache root>/windows`` (see :func:`cobl.data.paths.cache_root`), written to a
temporary file and renamed, so an interrupted write never leaves a corrupt entry.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from cobl.data.eth_ucy import load_scene
from cobl.data.paths import cache_root, require_file
from cobl.data.windows import make_windows

CACHE_VERSION = 1  # bump when the processing changes


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def data_checksums(data_dir: str | Path, files: tuple[str, ...]) -> dict[str, str]:
    """``{file name: sha256}`` for ``files`` in ``data_dir`` (each must exist)."""
    return {name: file_sha256(require_file(data_dir, name)) for name in files}


def cache_key(checksums: dict[str, str], **config) -> str:
    payload = json.dumps({"version": CACHE_VERSION, "files": checksums, "config": config}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def cached_windows(
    data_dir: str | Path,
    files: tuple[str, ...],
    horizon: int = 80,
    stride: int = 5,
    dt: float = 0.1,
    interpolation: str = "cubic",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, str]]:
    """All windows of ``files``, from the cache when present.

    Returns:
        states ``[N, 2, T+1]`` float32 m (each starting at the origin), scene index ``[N]`` int
        (position in ``files``), track row ``[N]`` int within its scene (windows of one track
        share it, for splits by track), and the files' checksums.
    """
    checksums = data_checksums(data_dir, files)
    key = cache_key(checksums, horizon=horizon, stride=stride, dt=dt, interpolation=interpolation)
    path = cache_root() / "windows" / f"{key}.npz"
    if path.is_file():
        with np.load(path) as entry:
            return entry["states"], entry["scene"], entry["row"], checksums
    states, scene, row = [], [], []
    for i, name in enumerate(files):
        windows = make_windows(load_scene(require_file(data_dir, name), dt, interpolation), horizon=horizon, stride=stride)
        states.append(windows.states.astype(np.float32))
        scene.append(np.full(len(windows), i, dtype=np.int64))
        row.append(windows.row)
    states_arr = np.concatenate(states) if states else np.zeros((0, 2, horizon + 1), np.float32)
    scene_arr = np.concatenate(scene) if scene else np.zeros(0, np.int64)
    row_arr = np.concatenate(row) if row else np.zeros(0, np.int64)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
    os.close(fd)
    np.savez(tmp, states=states_arr, scene=scene_arr, row=row_arr)
    os.replace(tmp, path)
    return states_arr, scene_arr, row_arr, checksums
