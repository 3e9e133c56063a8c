"""Checkpoint format: a folder with three files.

``checkpoint.json``
    ``{"format": 1, "step": int, "config": <TrainRunConfig as plain data>, "data_checksums":
    {file: sha256}, "losses": {"train": {...}, "val": {...}, "history": [...]}, "parameters": int}``
``weights.safetensors``
    the EMA weights used for sampling (tensor names are the model's ``state_dict`` keys;
    safetensors metadata ``step`` repeats the step).
``trainer_state.pt``
    optional, for ``--resume`` only (raw weights, optimiser, RNG states); not shipped.

Every file is written to a temporary name and renamed, and ``checkpoint.json`` is written last,
so an interrupted save leaves the previous checkpoint usable.
"""

from __future__ import annotations

from cobl.errors import CoblError

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from cobl.config import TrainRunConfig, config_from_dict, config_to_dict
from cobl.diffusion.forward import ForwardProcess
from cobl.diffusion.schedule import make_schedule, temporal_weights
from cobl.models import TemporalUnet

FORMAT = 1
META, WEIGHTS, STATE = "checkpoint.json", "weights.safetensors", "trainer_state.pt"


class CheckpointError(CoblError, ValueError):
    """A checkpoint folder is missing, malformed, or does not match the expected config."""


def _atomic(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def build_model(config: TrainRunConfig) -> TemporalUnet:
    """The network a config describes: controls ``[B, 2, T]`` conditioned on states (``cobl``)
    or Diffuser's unconditioned joint sequences ``[B, 4, T]`` (``diffuser``)."""
    m = config.model
    if m.kind not in ("cobl", "diffuser"):
        raise ValueError(f"model.kind must be 'cobl' or 'diffuser', got {m.kind!r}")
    cobl = m.kind == "cobl"
    return TemporalUnet(
        channels=2 if cobl else 4,
        base_channels=m.base_channels,
        channel_mults=tuple(m.channel_mults),
        kernel_size=m.kernel_size,
        embed_dim=m.embed_dim,
        groups=m.groups,
        state_condition=m.state_condition and cobl,
        goal_embedding=m.goal_embedding and cobl,
        position_scale=m.position_scale,
    )


def build_process(config: TrainRunConfig) -> ForwardProcess:
    d = config.diffusion
    weighted = d.temporal_weighting and config.model.kind == "cobl"  # Diffuser: plain DDPM noise
    v = temporal_weights(config.data.horizon, d.v_start, d.v_end, weighted)
    return ForwardProcess(make_schedule(d.schedule, d.n_steps), v)


def save_checkpoint(
    folder: str | Path,
    config: TrainRunConfig,
    ema_weights: dict[str, torch.Tensor],
    step: int,
    data_checksums: dict[str, str],
    losses: dict[str, Any],
    trainer_state: dict[str, Any] | None = None,
) -> None:
    folder = Path(folder)
    if trainer_state is not None:
        _atomic(folder / STATE, lambda tmp: torch.save({**trainer_state, "step": step}, tmp))
    tensors = {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in ema_weights.items()}
    _atomic(folder / WEIGHTS, lambda tmp: save_file(tensors, tmp, metadata={"step": str(step)}))
    meta = {
        "format": FORMAT,
        "step": int(step),
        "config": config_to_dict(config),
        "data_checksums": data_checksums,
        "losses": losses,
        "parameters": int(sum(t.numel() for t in tensors.values())),
    }
    _atomic(folder / META, lambda tmp: Path(tmp).write_text(json.dumps(meta, indent=2) + "\n"))


def read_meta(folder: str | Path) -> dict[str, Any]:
    path = Path(folder) / META
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {folder}: {META} not found")
    meta = json.loads(path.read_text())
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: unsupported checkpoint format {meta.get('format')!r} (expected {FORMAT})")
    return meta


def config_differences(a: TrainRunConfig, b: TrainRunConfig, sections=("data", "model", "diffusion")) -> list[str]:
    """``section.field: a != b`` for every differing field in ``sections``."""
    da, db = config_to_dict(a), config_to_dict(b)
    return [
        f"{section}.{key}: {da[section][key]!r} != {db[section][key]!r}"
        for section in sections
        for key in da[section]
        if da[section][key] != db[section][key]
    ]


def load_checkpoint(folder: str | Path, expected: TrainRunConfig | None = None, device: str = "cpu"):
    """Load ``(model in eval mode with the EMA weights, ForwardProcess, config, meta)``.

    Raises:
        CheckpointError: missing files, weights that do not fit the config, or (when
            ``expected`` is given) a data/model/diffusion config that differs from it.
    """
    folder = Path(folder)
    meta = read_meta(folder)
    try:
        config = config_from_dict(TrainRunConfig, meta["config"])
    except (KeyError, ValueError, TypeError) as error:
        raise CheckpointError(f"{folder / META}: invalid config: {error}") from None
    if expected is not None:
        diff = config_differences(expected, config)
        if diff:
            raise CheckpointError(f"checkpoint {folder} was trained with a different config: " + "; ".join(diff))
    if not (folder / WEIGHTS).is_file():
        raise CheckpointError(f"checkpoint {folder}: {WEIGHTS} not found")
    model = build_model(config)
    weights = load_file(str(folder / WEIGHTS))
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as error:
        raise CheckpointError(f"checkpoint {folder}: weights do not match its config: {error}") from None
    return model.to(device).eval(), build_process(config), config, meta
