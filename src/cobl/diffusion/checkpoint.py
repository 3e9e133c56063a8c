"""Checkpoint format: a folder whose ``checkpoint.json`` and ``weights.safetensors`` hold a model.

``checkpoint.json``
    ``{"format": 1, "step": int, "config": <TrainRunConfig as plain data>, "data_checksums":
    {file: sha256}, "losses": {"train": {...}, "val": {...}, "history": [...]}, "parameters": int}``
``weights.safetensors``
    the EMA weights used for sampling (tensor names are the model's ``state_dict`` keys;
    safetensors metadata ``step`` repeats the step).

The shipped checkpoints are just these two files (and the config as YAML). A training run
(``cobl train --out DIR``) has the same two files at the top of ``DIR`` and, to make every save
atomic as a whole:

``steps/<step>-<id>/``
    the last committed checkpoint, complete: ``checkpoint.json``, ``weights.safetensors`` and
    ``trainer_state.pt`` (raw weights, Adam state, generator state, history; for ``--resume``).
``run.json``
    the commit record ``{"format": 1, "step": int, "folder": "steps/<step>-<id>", "sha256":
    {file: hex digest}}`` naming that folder and its three files' SHA-256.

A save writes a fresh step folder (each file flushed to disk), then replaces ``run.json`` in one
``os.replace`` (the commit), then copies the two public files to the top of ``DIR``
(:func:`finish_save`; a resume repeats it) and deletes the older step folders. Killed at any point,
a run holds either the previous or the new checkpoint, never a mixture of both. Readers
(:func:`load_checkpoint`, :func:`read_meta`, :func:`read_run`) follow ``run.json`` wherever it
exists and verify the SHA-256 of what they read, so the top-level files of a run are copies for
other tools: a hand edit there is not what cobl loads.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as save_safetensors

from cobl.config import TrainRunConfig, config_from_dict, config_to_dict
from cobl.diffusion.forward import ForwardProcess
from cobl.diffusion.schedule import make_schedule, temporal_weights
from cobl.dynamics import robot_dynamics
from cobl.errors import CoblError, ConfigError
from cobl.models import TemporalUnet
from cobl.output import folder_mode, write_bytes

FORMAT = 1
META, WEIGHTS, STATE = "checkpoint.json", "weights.safetensors", "trainer_state.pt"
RUN, STEPS = "run.json", "steps"
# The model fields that decide the weights' names and shapes (named when weights do not fit).
SHAPE_FIELDS = ("kind", "base_channels", "channel_mults", "kernel_size", "embed_dim", "state_condition", "goal_embedding")


class CheckpointError(CoblError, ValueError):
    """A checkpoint folder is missing, malformed, or does not match the expected config."""


# ---------------------------------------------------------------------------- writing
def _write(path: Path, data: bytes) -> None:
    """Write ``path`` whole and flush it to disk (:func:`cobl.output.write_bytes`); every
    checkpoint file goes here, so a full disk is an ``OSError`` with its errno."""
    write_bytes(path, data, durable=True)


def _committed_folder(folder: Path) -> str | None:
    """The step folder ``run.json`` names (``None`` without a readable one)."""
    try:
        return json.loads((folder / RUN).read_text())["folder"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _torch_bytes(value: Any) -> bytes:
    buffer = io.BytesIO()
    torch.save(value, buffer)
    return buffer.getvalue()


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_checkpoint(
    folder: str | Path,
    config: TrainRunConfig,
    ema_weights: dict[str, torch.Tensor],
    step: int,
    data_checksums: dict[str, str],
    losses: dict[str, Any],
    trainer_state: dict[str, Any],
) -> None:
    """Commit the checkpoint at ``step`` to the training run in ``folder`` (created), in the
    order of the module docstring; the previous checkpoint stays until the new one is committed."""
    folder = Path(folder)
    steps = folder / STEPS
    steps.mkdir(mode=folder_mode(), parents=True, exist_ok=True)
    target = Path(tempfile.mkdtemp(dir=steps, prefix=f"{int(step):08d}-"))
    try:
        os.chmod(target, folder_mode())
        tensors = {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in ema_weights.items()}
        meta = {
            "format": FORMAT,
            "step": int(step),
            "config": config_to_dict(config),
            "data_checksums": data_checksums,
            "losses": losses,
            "parameters": int(sum(t.numel() for t in tensors.values())),
        }
        _write(target / STATE, _torch_bytes({**trainer_state, "step": int(step)}))
        _write(target / WEIGHTS, save_safetensors(tensors, metadata={"step": str(step)}))
        _write(target / META, (json.dumps(meta, indent=2) + "\n").encode())
        record = {
            "format": FORMAT,
            "step": int(step),
            "folder": f"{STEPS}/{target.name}",
            "sha256": {name: _sha256(target / name) for name in (META, WEIGHTS, STATE)},
        }
        _write(folder / RUN, (json.dumps(record, indent=2) + "\n").encode())  # the commit
    except BaseException:
        if _committed_folder(folder) != f"{STEPS}/{target.name}":
            shutil.rmtree(target, ignore_errors=True)  # never committed: the previous checkpoint stays
        raise
    finish_save(folder, target)


def finish_save(folder: Path, source: Path) -> None:
    """The steps after a commit: copy the committed step folder ``source``'s public files
    (weights, then ``checkpoint.json``) to the top of the run ``folder``, each in one rename,
    and delete every other step folder. Resuming repeats it, which completes a save that was
    killed after its commit."""
    for name in (WEIGHTS, META):
        _write(folder / name, (source / name).read_bytes())
    for old in (folder / STEPS).iterdir():
        if old == source:
            continue
        if old.is_dir():
            shutil.rmtree(old)
        else:
            old.unlink()


# ---------------------------------------------------------------------------- reading
def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except OSError as error:
        raise CheckpointError(f"{path}: cannot read it: {error.strerror or error}") from None
    except ValueError as error:  # JSON and text decoding errors
        raise CheckpointError(f"{path}: not valid JSON: {error}") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got a JSON {type(data).__name__}")
    return data


def is_run(folder: str | Path) -> bool:
    """Whether ``folder`` holds a resumable training run (a commit record)."""
    return (Path(folder) / RUN).is_file()


def _source(folder: Path, names: tuple[str, ...]) -> Path:
    """The folder that holds ``folder``'s current checkpoint files: the committed step folder of
    a training run (``names`` verified against ``run.json``), else ``folder`` itself."""
    path = folder / RUN
    if not path.exists():
        return folder
    record = _read_json(path)
    name, sha = record.get("folder"), record.get("sha256")
    parts = Path(name).parts if isinstance(name, str) else ()
    if record.get("format") != FORMAT or not isinstance(sha, dict) or len(parts) != 2 or parts[0] != STEPS or parts[1] in ("..", "."):
        raise CheckpointError(f"{path}: not a cobl run record (expected format {FORMAT}, a folder steps/NAME and SHA-256 digests)")
    source = folder / name
    for file in names:
        if not (source / file).is_file():
            raise CheckpointError(f"{source / file}: not found, but {path} names it (the run folder was changed by hand?)")
        if _sha256(source / file) != sha.get(file):
            raise CheckpointError(f"{source / file}: SHA-256 does not match {path} (the file was changed or damaged after the save)")
    return source


def read_meta(folder: str | Path) -> dict[str, Any]:
    """The validated ``checkpoint.json`` of a checkpoint folder (a run's committed one).

    Raises:
        CheckpointError: missing, unreadable, not a JSON object, another format, or without an
            integer ``step`` and a ``config`` object (the message names the file).
    """
    folder = Path(folder)
    path = _source(folder, (META,)) / META
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {folder}: {META} not found")
    meta = _read_json(path)
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: unsupported checkpoint format {meta.get('format')!r} (expected {FORMAT})")
    step = meta.get("step")
    if not isinstance(step, int) or isinstance(step, bool) or step < 0:
        raise CheckpointError(f"{path}: 'step' must be a non-negative integer, got {step!r}")
    for key in ("config", "data_checksums", "losses"):
        if not isinstance(meta.get(key), dict):
            raise CheckpointError(f"{path}: {key!r} must be a JSON object, got {meta.get(key)!r:.80}")
    return meta


def _config(meta: dict[str, Any], path: Path) -> TrainRunConfig:
    try:
        return config_from_dict(TrainRunConfig, meta["config"])
    except ConfigError as error:
        raise CheckpointError(f"{path}: invalid config: {error}") from None


def read_run(folder: str | Path) -> tuple[dict[str, Any], TrainRunConfig, Path]:
    """``(meta, config, trainer_state.pt path)`` of the run's committed checkpoint, all three
    files verified against ``run.json``; :class:`CheckpointError` when there is no valid run."""
    folder = Path(folder)
    if not is_run(folder):
        raise CheckpointError(f"{folder} holds no training run ({RUN} not found)")
    source = _source(folder, (META, WEIGHTS, STATE))
    meta = read_meta(source)
    return meta, _config(meta, source / META), source / STATE


def load_trainer_state(path: str | Path, device: str | torch.device = "cpu") -> dict[str, Any]:
    """The ``trainer_state.pt`` dict (tensors and plain data only: nothing is executed)."""
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch.load raises many types (pickle, zip, EOF, runtime) for a damaged file
        raise CheckpointError(f"{path}: not a readable trainer state: {error}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: not a trainer state (expected a dict, got {type(state).__name__})")
    return state


# ---------------------------------------------------------------------------- model
def build_model(config: TrainRunConfig, seed: int = 0) -> TemporalUnet:
    """The network a config describes: controls ``[B, 2, T]`` conditioned on states (``cobl``)
    or Diffuser's unconditioned joint sequences ``[B, 4, T]`` (``diffuser``).

    The initial weights come from torch's initialisers seeded with ``seed``; torch's global
    random state is left as it was. :class:`ConfigError` for a model section that cannot be built.
    """
    m = config.model
    if m.kind not in ("cobl", "diffuser"):
        raise ConfigError(f"model.kind must be 'cobl' or 'diffuser', got {m.kind!r}")
    cobl = m.kind == "cobl"
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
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
                initial_size=robot_dynamics(config.robot, config.data.dt).initial_size if cobl else 0,
            )
    except (ValueError, RuntimeError, IndexError) as error:  # e.g. groups not dividing the channels
        raise ConfigError(f"model: cannot build the network: {error}") from None


def build_process(config: TrainRunConfig) -> ForwardProcess:
    """The forward process a config describes; :class:`ConfigError` for invalid diffusion values."""
    d = config.diffusion
    weighted = d.temporal_weighting and config.model.kind == "cobl"  # Diffuser: plain DDPM noise
    try:
        v = temporal_weights(config.data.horizon, d.v_start, d.v_end, weighted)
        return ForwardProcess(make_schedule(d.schedule, d.n_steps), v)
    except ValueError as error:
        raise ConfigError(f"diffusion: {error}") from None


def config_differences(a: TrainRunConfig, b: TrainRunConfig, sections=("data", "model", "diffusion"), ignore=()) -> list[str]:
    """``section.field: a != b`` for every differing field in ``sections`` not named in ``ignore``."""
    da, db = config_to_dict(a), config_to_dict(b)
    return [
        f"{section}.{key}: {da[section][key]!r} != {db[section][key]!r}"
        for section in sections
        for key in da[section]
        if da[section][key] != db[section][key] and f"{section}.{key}" not in ignore
    ]


def _read_weights(path: Path) -> tuple[dict[str, torch.Tensor], str | None]:
    """``(tensors, metadata step)`` of a safetensors file; :class:`CheckpointError` naming it."""
    try:
        with safe_open(str(path), framework="pt") as handle:
            step = (handle.metadata() or {}).get("step")
            return {k: handle.get_tensor(k) for k in handle.keys()}, step
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{path}: not a readable safetensors file ({error})") from None


def _shape_mismatch(model: torch.nn.Module, weights: dict[str, torch.Tensor]) -> str | None:
    """One line describing how ``weights`` fail to fit ``model``, or None when they fit."""
    wanted = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    wrong = [k for k in wanted if k in weights and tuple(weights[k].shape) != wanted[k]]
    missing = [k for k in wanted if k not in weights]
    unexpected = [k for k in weights if k not in wanted]
    if not (wrong or missing or unexpected):
        return None
    parts = []
    if wrong:
        k = wrong[0]
        parts.append(f"tensor {k!r} has shape {list(weights[k].shape)}, expected {list(wanted[k])} "
                     f"({len(wrong)} of {len(wanted)} tensors differ in shape)")
    if missing:
        parts.append(f"{len(missing)} tensors missing (first {missing[0]!r})")
    if unexpected:
        parts.append(f"{len(unexpected)} unexpected tensors (first {unexpected[0]!r})")
    return "; ".join(parts)


def load_checkpoint(folder: str | Path, expected: TrainRunConfig | None = None, device: str = "cpu"):
    """Load ``(model in eval mode with the EMA weights, ForwardProcess, config, meta)``.

    Raises:
        CheckpointError: missing or damaged files, a config with invalid fields, weights that
            do not fit the config (one line: the first mismatching tensor and the model fields
            that decide shapes), or (when ``expected`` is given) a data/model/diffusion config
            that differs from it. Every message names the offending file.
    """
    folder = Path(folder)
    source = _source(folder, (META, WEIGHTS))
    meta = read_meta(source)
    config = _config(meta, source / META)
    if expected is not None:
        diff = config_differences(expected, config)
        if diff:
            raise CheckpointError(f"checkpoint {folder} was trained with a different config: " + "; ".join(diff))
    path = source / WEIGHTS
    if not path.is_file():
        raise CheckpointError(f"checkpoint {folder}: {WEIGHTS} not found")
    try:
        model, process = build_model(config), build_process(config)
    except ConfigError as error:
        raise CheckpointError(f"{source / META}: invalid config: {error}") from None
    weights, step = _read_weights(path)
    if step is not None and step != str(meta["step"]):
        raise CheckpointError(f"{path} is from step {step} but {source / META} is from step {meta['step']}: "
                              "the two files come from different saves")
    mismatch = _shape_mismatch(model, weights)
    if mismatch:
        fields = "model." + "/".join(SHAPE_FIELDS)
        raise CheckpointError(f"{path}: weights do not match the model in {source / META} (check {fields}): {mismatch}")
    model.load_state_dict(weights, strict=True)
    return model.to(device).eval(), process, config, meta
