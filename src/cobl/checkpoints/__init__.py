"""Checkpoints shipped with the package, one folder each (format: :mod:`cobl.diffusion.checkpoint`).

Each was produced by ``cobl train --config configs/NAME.yaml``; its ``checkpoint.json`` records
the config, the data files' SHA-256 and the final training and validation losses.
"""

from __future__ import annotations

from pathlib import Path

CHECKPOINT_DIR = Path(__file__).resolve().parent


def shipped(name: str) -> Path:
    """The folder of the shipped checkpoint ``name`` (``cobl``, ``cobl-1m``, ``cobl-minus``, ``diffuser``)."""
    folder = CHECKPOINT_DIR / name
    if not (folder / "checkpoint.json").is_file():
        available = sorted(p.name for p in CHECKPOINT_DIR.iterdir() if (p / "checkpoint.json").is_file())
        raise FileNotFoundError(
            f"no shipped checkpoint {name!r} (available: {', '.join(available) or 'none'}); train one with "
            f"`cobl train --config configs/{name}.yaml --out DIR` and pass --checkpoint DIR"
        )
    return folder
