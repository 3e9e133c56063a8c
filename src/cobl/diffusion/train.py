"""The training loop: ``cobl train --config FILE``.

Windows come from ETH/UCY (held-out scenes excluded) or the synthetic generator; a fraction of
*tracks* (not windows, which overlap) is held out for the validation loss. Every batch is
randomly rotated about its start (augmentation). Adam with the config's lr/betas, gradient
clipping, EMA weights (used for validation and sampling), atomic checkpoints every N steps and
at the end, and ``resume=True`` continues from ``trainer_state.pt`` with no lost progress.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from cobl.config import TrainRunConfig, config_from_dict
from cobl.data.cache import cached_windows
from cobl.data.paths import KNOWN_FILES, resolve_data_dir
from cobl.data.synthetic import synthetic_states
from cobl.diffusion.checkpoint import STATE, CheckpointError, build_model, build_process, config_differences, read_meta, save_checkpoint
from cobl.diffusion.forward import cobl_losses, diffuser_losses
from cobl.dynamics import SingleIntegrator

VAL_WINDOWS_MAX = 2048  # windows used per validation evaluation
VAL_SEED = 12345  # fixed noise for comparable validation losses


@dataclasses.dataclass(frozen=True)
class TrainingData:
    train: np.ndarray  # [N, 2, T+1] m windows starting at the origin
    val: np.ndarray  # [M, 2, T+1] m
    checksums: dict[str, str]  # {file: sha256}; {"synthetic": "seed=..."} for synthetic data
    files: tuple[str, ...]


def load_training_data(config: TrainRunConfig, data_dir: str | Path | None = None) -> TrainingData:
    """Windows for ``config.data``, split by track into train/validation."""
    d = config.data
    rng = np.random.default_rng(config.train.seed)
    if d.source == "synthetic":
        states = synthetic_states(d.synthetic_windows, d.horizon, d.dt, seed=config.train.seed).astype(np.float32)
        groups = np.arange(len(states))
        checksums, files = {"synthetic": f"seed={config.train.seed},n={d.synthetic_windows}"}, ()
    elif d.source == "eth_ucy":
        folder = resolve_data_dir(data_dir)
        unknown = set(d.holdout) - set(KNOWN_FILES)
        if unknown:
            raise ValueError(f"data.holdout names unknown files {sorted(unknown)}; known: {', '.join(KNOWN_FILES)}")
        files = tuple(f for f in KNOWN_FILES if f not in d.holdout and (folder / f).is_file())
        if not files:
            raise ValueError(f"no training files left in {folder} after holding out {list(d.holdout)}")
        states, scene, row, checksums = cached_windows(folder, files, d.horizon, d.stride, d.dt, d.interpolation)
        groups = scene * 1_000_000 + row
    else:
        raise ValueError(f"data.source must be 'eth_ucy' or 'synthetic', got {d.source!r}")
    unique = np.unique(groups)
    val_groups = rng.choice(unique, size=max(1, int(round(config.train.val_fraction * len(unique)))), replace=False)
    is_val = np.isin(groups, val_groups)
    if is_val.all() or not is_val.any():
        raise ValueError(f"cannot split {len(unique)} tracks into train and validation")
    return TrainingData(states[~is_val], states[is_val], checksums, files)


def _rotate(states: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Rotate ``states [B, 2, T+1]`` about the origin by uniform random angles."""
    angle = torch.rand(states.shape[0], generator=generator, dtype=states.dtype) * 2 * math.pi
    c, s = angle.cos(), angle.sin()
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # [B, 2, 2]
    return torch.einsum("bij,bjt->bit", rot, states)


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class Trainer:
    """Owns the model, its EMA copy, the optimiser and the data for one run."""

    def __init__(self, config: TrainRunConfig, data: TrainingData, out_dir: str | Path) -> None:
        t = config.train
        if t.num_threads:
            torch.set_num_threads(t.num_threads)
        torch.manual_seed(t.seed)
        self.config, self.data, self.out_dir = config, data, Path(out_dir)
        self.device = _device(t.device)
        self.dynamics = SingleIntegrator(dt=config.data.dt)
        self.model = build_model(config).to(self.device)
        self.ema = copy.deepcopy(self.model).eval()
        self.process = build_process(config)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=t.lr, betas=tuple(t.betas))
        self.generator = torch.Generator().manual_seed(t.seed)
        self.step = 0
        self.history: list[dict] = []
        self.train_states = torch.as_tensor(data.train, dtype=torch.float32)
        self.val_states = torch.as_tensor(data.val[:VAL_WINDOWS_MAX], dtype=torch.float32)

    # ---------------------------------------------------------------- one step
    def _losses(self, model, states: torch.Tensor, generator: torch.Generator) -> dict[str, torch.Tensor]:
        states = states.to(self.device)
        if self.config.model.kind == "diffuser":
            return diffuser_losses(model, self.process, states, self.config.data.dt, self.config.model.position_scale, generator)
        controls = self.dynamics.controls_from_states(states)
        d = self.config.diffusion
        return cobl_losses(
            model, self.process, self.dynamics.rollout, controls, states, generator, d.traj_loss_weight, d.traj_loss_snr_weighting
        )

    def train_step(self) -> dict[str, float]:
        t = self.config.train
        idx = torch.randint(0, len(self.train_states), (t.batch_size,), generator=self.generator)
        batch = self.train_states[idx]
        if self.config.data.rotate:
            batch = _rotate(batch, self.generator)
        self.model.train()
        losses = self._losses(self.model, batch, self.generator)
        self.optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        if t.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), t.grad_clip)
        self.optimizer.step()
        self.step += 1
        self._update_ema()
        return {k: float(v.detach()) for k, v in losses.items()}

    @torch.no_grad()
    def _update_ema(self) -> None:
        t = self.config.train
        decay = 0.0 if self.step < t.ema_start else t.ema_decay
        for e, p in zip(self.ema.parameters(), self.model.parameters()):
            e.mul_(decay).add_(p.detach(), alpha=1 - decay)
        for e, b in zip(self.ema.buffers(), self.model.buffers()):
            e.copy_(b)

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """EMA-model losses on the held-out windows with fixed noise (comparable across steps)."""
        generator = torch.Generator().manual_seed(VAL_SEED)
        totals: dict[str, float] = {}
        chunks = torch.split(self.val_states, 512)
        for chunk in chunks:
            for k, v in self._losses(self.ema, chunk, generator).items():
                totals[k] = totals.get(k, 0.0) + float(v) * len(chunk)
        return {k: v / len(self.val_states) for k, v in totals.items()}

    # ---------------------------------------------------------------- checkpoints
    def save(self, train_losses: dict[str, float], val_losses: dict[str, float]) -> None:
        state = {
            "model": self.model.state_dict(),
            "ema": self.ema.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "history": self.history,
        }
        save_checkpoint(
            self.out_dir,
            self.config,
            self.ema.state_dict(),
            self.step,
            self.data.checksums,
            {"train": train_losses, "val": val_losses, "history": self.history},
            trainer_state=state,
        )

    def resume(self) -> None:
        """Continue from ``out_dir``; the data/model/diffusion config must match the saved one."""
        meta = read_meta(self.out_dir)
        saved = config_from_dict(TrainRunConfig, meta["config"])
        diff = config_differences(self.config, saved)
        if diff:
            raise CheckpointError(f"cannot resume {self.out_dir}: config differs from the saved one: " + "; ".join(diff))
        if meta["data_checksums"] != self.data.checksums:
            raise CheckpointError(f"cannot resume {self.out_dir}: the training data changed since the checkpoint")
        path = self.out_dir / STATE
        if not path.is_file():
            raise CheckpointError(f"cannot resume {self.out_dir}: {STATE} not found")
        state = torch.load(path, map_location=self.device, weights_only=False)
        if state["step"] != meta["step"]:
            raise CheckpointError(f"{path} is at step {state['step']} but {meta} says {meta['step']}")
        self.model.load_state_dict(state["model"])
        self.ema.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.history = list(state["history"])
        self.step = int(state["step"])

    # ---------------------------------------------------------------- loop
    def fit(self, progress: bool = True) -> dict:
        t = self.config.train
        train_losses, val_losses = {}, {}
        running: dict[str, float] = {}
        count = 0
        start = time.perf_counter()
        bar = tqdm(total=t.steps, initial=self.step, desc="train", disable=not progress, dynamic_ncols=True)
        while self.step < t.steps:
            losses = self.train_step()
            bar.update(1)
            for k, v in losses.items():
                running[k] = running.get(k, 0.0) + v
            count += 1
            last = self.step == t.steps
            if self.step % t.log_every == 0 or last:
                train_losses = {k: v / count for k, v in running.items()}
                running, count = {}, 0
                bar.set_postfix({k: f"{v:.4f}" for k, v in train_losses.items()})
            if self.step % t.val_every == 0 or last:
                val_losses = self.validate()
                self.history.append({"step": self.step, "train": train_losses, "val": val_losses, "elapsed_s": time.perf_counter() - start})
                parts = ", ".join(f"{k} {v:.4f}" for k, v in val_losses.items() if k != "loss")
                bar.write(f"step {self.step}: train {train_losses['loss']:.4f} val {val_losses['loss']:.4f} ({parts})")
            if self.step % t.checkpoint_every == 0 or last:
                self.save(train_losses, val_losses)
        bar.close()
        return {"step": self.step, "train": train_losses, "val": val_losses}


def train(config: TrainRunConfig, out_dir: str | Path, data_dir: str | Path | None = None, resume: bool = False, progress: bool = True) -> dict:
    """Train a model for ``config`` into ``out_dir`` (created); returns the final losses."""
    data = load_training_data(config, data_dir)
    trainer = Trainer(config, data, out_dir)
    if resume:
        trainer.resume()
    elif (Path(out_dir) / STATE).exists():
        raise CheckpointError(f"{out_dir} already holds a training run; pass --resume to continue it or choose another --out")
    return trainer.fit(progress)
