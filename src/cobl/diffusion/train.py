"""The training loop: ``cobl train --config FILE``.

Windows come from ETH/UCY (held-out scenes excluded) or the synthetic generator; a fraction of
*tracks* (not windows, which overlap) is held out for the validation loss. Every batch is
randomly rotated about its start (augmentation). Adam with the config's lr/betas, gradient
clipping, EMA weights (used for validation and sampling), checkpoints every N steps and at the
end, each committed atomically as a whole (:mod:`cobl.diffusion.checkpoint`), and
``resume=True`` continues from the last commit with no lost progress, bit for bit.

Every random draw comes from the trainer's own ``torch.Generator`` objects (the initial weights
from a private one seeded with ``train.seed``); torch's global random state is never touched and
``train.num_threads`` applies only while :meth:`Trainer.fit` runs.

Devices and reproducibility: ``train.device`` picks the CPU or CUDA, ``train.precision`` bf16 or
fp16 autocast on CUDA (fp16 with a gradient scaler; the CPU always trains in fp32). Every random
draw (window indices, rotation angles, diffusion steps, noise) is made **on the CPU** from the
trainer's generator and the batch is then moved to the device, so a CPU and a CUDA run with the
same seed see the same batches and the same noise, and only the arithmetic differs.

Several processes (``torchrun``, :mod:`cobl.diffusion.distributed`): ``train.batch_size`` is the
*global* batch. Each step every process draws the whole global batch's randomness in the order
of a single process (indices ``[B]``, angles ``[B]``, steps ``[B]``, noise ``[B, C, T]``) and
trains on its slice of ``B / WORLD_SIZE`` samples, so the randomness of a sample depends on its
position in the global batch, never on the rank, and N processes compute the gradient one
process computes with batch ``B``. Rank 0 validates, writes checkpoints and shows progress.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from cobl.config import TrainRunConfig, check_ranges
from cobl.data.cache import cached_windows
from cobl.data.paths import KNOWN_FILES, resolve_data_dir
from cobl.data.synthetic import synthetic_states
from cobl.data.windows import rotate
from cobl.diffusion.checkpoint import (
    RUN, CheckpointError, build_model, build_process, config_differences, finish_save, is_run, load_trainer_state, read_run,
    save_checkpoint,
)
from cobl.diffusion.distributed import Distributed, session
from cobl.devices import PRECISIONS, resolve_device
from cobl.diffusion.forward import cobl_losses, diffuser_losses
from cobl.dynamics import planar, robot_dynamics
from cobl.errors import ConfigError, OutputError
from cobl.output import MARKER, output_folder
from cobl.threads import torch_threads

VAL_WINDOWS_MAX = 2048  # windows used per validation evaluation
VAL_SEED = 12345  # fixed noise for comparable validation losses
# Train fields a resume may change: the length of the run and where it runs, not how it learns.
RESUME_MAY_CHANGE = ("train.steps", "train.device", "train.num_threads")


@dataclasses.dataclass(frozen=True)
class TrainingData:
    train: np.ndarray  # [N, 2, T+1] m windows starting at the origin
    val: np.ndarray  # [M, 2, T+1] m
    checksums: dict[str, str]  # {file: sha256}; {"synthetic": "seed=..."} for synthetic data
    files: tuple[str, ...]


def check_config(config: TrainRunConfig) -> None:
    """Raise :class:`ConfigError` (naming the field) for values a run would fail on later; the
    types were checked when the config was loaded, this checks ranges and choices and builds the
    network and forward process once (cheap next to loading the data)."""
    check_ranges(config)
    _device(config.train.device)
    build_model(config)
    build_process(config)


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
            raise ConfigError(f"data.holdout names unknown files {sorted(unknown)}; known: {', '.join(KNOWN_FILES)}")
        files = tuple(f for f in KNOWN_FILES if f not in d.holdout and (folder / f).is_file())
        if not files:
            raise ConfigError(f"no training files left in {folder} after holding out {list(d.holdout)}")
        states, scene, row, checksums = cached_windows(folder, files, d.horizon, d.stride, d.dt, d.interpolation)
        groups = scene * 1_000_000 + row
    else:
        raise ConfigError(f"data.source must be 'eth_ucy' or 'synthetic', got {d.source!r}")
    unique = np.unique(groups)
    val_groups = rng.choice(unique, size=max(1, int(round(config.train.val_fraction * len(unique)))), replace=False)
    is_val = np.isin(groups, val_groups)
    if is_val.all() or not is_val.any():
        raise ConfigError(f"cannot split {len(unique)} tracks into train and validation (train.val_fraction = {config.train.val_fraction})")
    return TrainingData(states[~is_val], states[is_val], checksums, files)


def robot_targets(dynamics, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch of recorded windows ``positions [B, 2, T+1]`` m as the robot's training targets:
    (initial states ``[B, n]``, controls ``[B, 2, T]`` within its limits, the positions those
    controls drive ``[B, 2, T+1]`` m). The single integrator's are the windows themselves."""
    x0, controls = dynamics.controls_from_positions(positions)
    if dynamics.state_dim == 2:
        return x0, controls, positions
    x0 = dynamics.limit_state(x0)
    controls = dynamics.limit(controls, x0)
    return x0, controls, dynamics.position(dynamics.rollout(x0, controls))


def _device(name: str) -> torch.device:
    """``train.device`` as a torch device ("auto": CUDA when present, else the CPU)."""
    return resolve_device(name, "train.device")


class Trainer:
    """Owns the model, its EMA copy, the optimiser and the data for one run (in one process of
    ``dist``; default: a single process on ``train.device``)."""

    def __init__(self, config: TrainRunConfig, data: TrainingData, out_dir: str | Path, dist: Distributed | None = None) -> None:
        t = config.train
        self.config, self.data, self.out_dir = config, data, Path(out_dir)
        self.dist = dist if dist is not None else Distributed(device=_device(t.device))
        self.device = self.dist.device
        self.dist.part(t.batch_size)  # ConfigError unless the global batch splits evenly
        # Autocast dtype (None: fp32). The CPU always trains in fp32 (fit() says so once).
        self.amp_dtype = PRECISIONS[t.precision] if self.device.type == "cuda" else None
        if self.amp_dtype is torch.bfloat16 and not torch.cuda.is_bf16_supported():
            raise ConfigError(f"train.precision: 'bf16', but {torch.cuda.get_device_name(self.device)} does not support bf16; use 'fp16'")
        self.scaler = torch.amp.GradScaler("cuda") if self.amp_dtype is torch.float16 else None
        self.dynamics = robot_dynamics(config.robot, config.data.dt)
        self.model = build_model(config, seed=t.seed).to(self.device)
        self.ema = copy.deepcopy(self.model).eval()
        self.net = self.dist.wrap(self.model)  # what the training step calls (DDP with several processes)
        self.process = build_process(config)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=t.lr, betas=tuple(t.betas))
        self.generator = torch.Generator().manual_seed(t.seed)  # batches, rotations, noise (same on every rank)
        self.step = 0
        self.history: list[dict] = []
        self.last_losses: tuple[dict[str, float], dict[str, float]] = ({}, {})  # (train, val) of the last checkpoint
        self.train_states = torch.as_tensor(data.train, dtype=torch.float32)
        self.val_states = torch.as_tensor(data.val[:VAL_WINDOWS_MAX], dtype=torch.float32)

    # ---------------------------------------------------------------- one step
    def _autocast(self):
        return torch.autocast("cuda", dtype=self.amp_dtype) if self.amp_dtype is not None else contextlib.nullcontext()

    def _losses(self, model, states: torch.Tensor, generator: torch.Generator | None = None,
                i: torch.Tensor | None = None, noise: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Losses of ``states [B, 2, T+1]`` (any device); ``i``/``noise`` drawn from ``generator`` unless given."""
        states = states.to(self.device, non_blocking=True)
        with self._autocast():
            if self.config.model.kind == "diffuser":
                return diffuser_losses(model, self.process, states, self.config.data.dt, self.config.model.position_scale,
                                       generator, i=i, noise=noise)
            x0, controls, states = robot_targets(self.dynamics, states)
            d = self.config.diffusion
            initial = self.dynamics.initial_features(x0) if self.dynamics.initial_size else None
            return cobl_losses(model, self.process, planar(self.dynamics, x0).rollout, controls, states, generator,
                               d.traj_loss_weight, d.traj_loss_snr_weighting, i=i, noise=noise, initial=initial)

    def _draw(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """This rank's slice of one global batch: ``(states [b, 2, T+1] m, steps [b], noise [b, C, T])``
        and the ``[b]`` window indices, all drawn on the CPU in a single process's order (see the
        module docstring)."""
        t, d = self.config.train, self.config.data
        B, part, g = t.batch_size, self.dist.part(t.batch_size), self.generator
        idx = torch.randint(0, len(self.train_states), (B,), generator=g)
        angles = torch.rand(B, generator=g) * 2 * math.pi if d.rotate else None  # [B] rad
        steps = torch.randint(0, self.process.schedule.n_steps, (B,), generator=g)
        channels = 4 if self.config.model.kind == "diffuser" else 2
        noise = torch.randn((B, channels, d.horizon), generator=g, dtype=torch.float32)
        batch = self.train_states[idx[part]]  # [b, 2, T+1] m, on the CPU
        if angles is not None:
            batch = torch.as_tensor(rotate(batch.numpy(), angles[part].numpy()), dtype=torch.float32)
        return batch, steps[part], noise[part], idx[part]

    def _to_device(self, x: torch.Tensor) -> torch.Tensor:
        if self.device.type == "cuda":  # pinned host memory: the copy need not wait for the GPU
            return x.pin_memory().to(self.device, non_blocking=True)
        return x.to(self.device)

    def train_step(self) -> dict[str, float]:
        """One optimiser step; returns this rank's losses (its slice of the global batch)."""
        return {k: float(v) for k, v in self._step().items()}

    def _step(self) -> dict[str, torch.Tensor]:
        """:meth:`train_step` with the losses as float64 tensors on the device (no GPU sync)."""
        t = self.config.train
        batch, steps, noise = (self._to_device(x) for x in self._draw()[:3])
        self.model.train()
        losses = self._losses(self.net, batch, i=steps, noise=noise)
        self.optimizer.zero_grad(set_to_none=True)
        if self.scaler is not None:  # fp16: scaled loss, gradients unscaled before clipping
            self.scaler.scale(losses["loss"]).backward()
            self.scaler.unscale_(self.optimizer)
        else:
            losses["loss"].backward()
        if t.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), t.grad_clip)
        if self.scaler is not None:
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            self.optimizer.step()
        self.step += 1
        self._update_ema()
        return {k: v.detach().double() for k, v in losses.items()}

    @torch.no_grad()
    def _update_ema(self) -> None:
        t = self.config.train
        decay = 0.0 if self.step < t.ema_start else t.ema_decay
        ema, params = list(self.ema.parameters()), [p.detach() for p in self.model.parameters()]
        torch._foreach_mul_(ema, decay)  # e = e * decay + p * (1 - decay), all tensors in one call each
        torch._foreach_add_(ema, params, alpha=1 - decay)
        for e, b in zip(self.ema.buffers(), self.model.buffers()):
            e.copy_(b)

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """EMA-model losses on the held-out windows with fixed noise (comparable across steps)."""
        generator = torch.Generator().manual_seed(VAL_SEED)
        totals: dict[str, float] = {}
        for chunk in torch.split(self.val_states, 512):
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
        if self.scaler is not None:
            state["scaler"] = self.scaler.state_dict()
        save_checkpoint(
            self.out_dir,
            self.config,
            self.ema.state_dict(),
            self.step,
            self.data.checksums,
            {"train": train_losses, "val": val_losses, "history": self.history},
            trainer_state=state,
        )
        self.last_losses = (train_losses, val_losses)

    def load_state(self, state: dict, meta: dict) -> None:
        """Continue from a committed checkpoint: ``state`` from its ``trainer_state.pt``, ``meta``
        its ``checkpoint.json`` (both from :func:`~cobl.diffusion.checkpoint.read_run`)."""
        try:
            self.model.load_state_dict(state["model"])
            self.ema.load_state_dict(state["ema"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.generator.set_state(state["generator"].cpu())
            if self.scaler is not None and "scaler" in state:
                self.scaler.load_state_dict(state["scaler"])
            history, step = list(state["history"]), int(state["step"])
        except (KeyError, RuntimeError, ValueError, TypeError) as error:
            raise CheckpointError(f"{self.out_dir}: the trainer state does not fit the config: {error}") from None
        if step != meta["step"]:
            raise CheckpointError(f"{self.out_dir}: the trainer state is at step {step} but {meta['step']} was committed")
        self.step, self.history = step, history
        losses = meta["losses"]
        self.last_losses = (dict(losses.get("train") or {}), dict(losses.get("val") or {}))

    # ---------------------------------------------------------------- loop
    def fit(self, progress: bool = True) -> dict:
        """Train from :attr:`step` up to ``train.steps``.

        The mean training losses since the previous report are computed at every log,
        validation and checkpoint step; every checkpoint step also validates, so the cadences
        (``log_every``, ``val_every``, ``checkpoint_every``) are independent. The progress bar
        (loss and ETA) goes to stderr, only when ``progress`` and stderr is a terminal, and only
        on rank 0. With several processes the reported training losses are the means over the
        ranks (the global batch's); rank 0 validates and saves while the others wait, and every
        rank returns the same losses.

        Returns:
            ``{"step", "steps_run", "train", "val"}``: the losses of the last checkpoint, the
            saved ones when the run was already at ``train.steps`` (``steps_run == 0``).
        """
        t, dist = self.config.train, self.dist
        train_losses, val_losses = self.last_losses
        first = self.step
        running: dict[str, torch.Tensor] = {}  # loss sums since the last report, float64 on the device
        count = 0
        start = time.perf_counter()
        shown = progress and dist.is_main
        bar = tqdm(total=t.steps, initial=self.step, desc="train", unit="step", disable=None if shown else True, dynamic_ncols=True)

        def report(checkpoint: bool) -> dict:  # rank 0: validate, record, save
            entry = {"step": self.step, "train": train_losses, "val": self.validate(), "elapsed_s": time.perf_counter() - start}
            self.history.append(entry)
            parts = ", ".join(f"{k} {v:.4f}" for k, v in entry["val"].items() if k != "loss")
            bar.write(f"step {self.step}: train {train_losses['loss']:.4f} val {entry['val']['loss']:.4f} ({parts})")
            if checkpoint:
                self.save(train_losses, entry["val"])
            return entry

        if self.amp_dtype is None and t.precision != "fp32" and dist.is_main and self.step < t.steps:
            bar.write(f"train.precision {t.precision!r} applies on CUDA only: training in fp32 on {self.device}")
        with torch_threads(dist.threads(t.num_threads)), bar:
            while self.step < t.steps:
                for k, v in self._step().items():
                    running[k] = running[k] + v if k in running else v
                count += 1
                bar.update(1)
                checkpoint = self.step % t.checkpoint_every == 0 or self.step == t.steps
                validate = checkpoint or self.step % t.val_every == 0
                if validate or self.step % t.log_every == 0:
                    train_losses = dist.mean({k: float(v) / count for k, v in running.items()})
                    running, count = {}, 0
                    bar.set_postfix({k: f"{v:.4f}" for k, v in train_losses.items()})
                if validate:
                    entry = dist.on_main(lambda: report(checkpoint))  # the other ranks wait here
                    val_losses = entry["val"]
                    if not dist.is_main:
                        self.history.append(entry)
                        if checkpoint:
                            self.last_losses = (train_losses, val_losses)
        return {"step": self.step, "steps_run": self.step - first, "train": train_losses, "val": val_losses}


def check_run_folder(out: Path, resume: bool) -> None:
    """Refuse, with :class:`OutputError`, a folder training must not write to: one holding a
    run (unless ``resume``), one holding anything else but the output marker, or (with
    ``resume``) one without a run. The path itself is checked by :mod:`cobl.output`."""
    if resume and not is_run(out):
        raise OutputError(f"cannot resume {out}: it holds no training run ({RUN} not found); train without --resume to start one")
    if not resume and is_run(out):
        raise OutputError(f"{out} already holds a training run; pass --resume to continue it or choose another --out")
    names = sorted(p.name for p in out.iterdir() if p.name != MARKER) if out.is_dir() else []
    if not resume and names:
        listing = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise OutputError(f"refusing to train into {out}: it is not empty and holds no training run (it holds {listing}); "
                          "choose a new or empty --out")


def _check_resume(config: TrainRunConfig, out: Path) -> tuple[dict, Path]:
    """``(meta, trainer_state.pt path)`` of the run in ``out`` when ``config`` may continue it."""
    meta, saved, state_path = read_run(out)
    diff = config_differences(config, saved)
    if diff:
        raise CheckpointError(f"cannot resume {out}: config differs from the saved one: " + "; ".join(diff))
    diff = config_differences(config, saved, ("train",), ignore=RESUME_MAY_CHANGE)
    if diff:
        raise ConfigError(f"cannot resume {out}: train settings differ from the saved run (now != saved): " + "; ".join(diff)
                          + "; only " + ", ".join(RESUME_MAY_CHANGE) + " may change on resume")
    if config.train.steps < meta["step"]:
        raise ConfigError(f"cannot resume {out} to train.steps = {config.train.steps}: it is already at step {meta['step']}; "
                          f"pass --steps {meta['step']} or more")
    return meta, state_path


def _open_out(config: TrainRunConfig, out: Path, resume: bool, stack: contextlib.ExitStack) -> tuple[dict, Path] | None:
    """Open ``out`` for the run (:func:`cobl.output.output_folder`: path checks, the lock held
    until ``stack`` closes, :func:`check_run_folder`); with ``resume``, the saved run's
    ``(meta, trainer_state.pt path)``."""
    stack.enter_context(output_folder(out, "train", check=lambda folder: check_run_folder(folder, resume)))
    return _check_resume(config, out) if resume else None


def _resume_state(out: Path, meta: dict, state_path: Path, data: TrainingData) -> dict:
    """The saved trainer state (on the CPU) after checking the data and completing the save."""
    if meta["data_checksums"] != data.checksums:
        raise CheckpointError(f"cannot resume {out}: the training data changed since the checkpoint")
    state = load_trainer_state(state_path, "cpu")
    finish_save(out, state_path.parent)
    return state


def train(config: TrainRunConfig, out_dir: str | Path, data_dir: str | Path | None = None, resume: bool = False, progress: bool = True) -> dict:
    """Train a model for ``config`` into ``out_dir``; returns :meth:`Trainer.fit`'s summary.

    ``out_dir`` must be new or empty, or with ``resume`` hold a run (:func:`check_run_folder`); a
    resume may change only ``RESUME_MAY_CHANGE``, and resuming a run already at ``train.steps``
    trains nothing and returns the saved losses. Everything that needs no data (config values,
    the folder, the saved run) is checked before the data is loaded.

    Started by ``torchrun`` (``WORLD_SIZE > 1``) it trains in DistributedDataParallel
    (:mod:`cobl.diffusion.distributed`): rank 0 checks and writes ``out_dir`` (which need not be
    reachable from the other machines), every rank loads the data (the same files everywhere:
    checked), and on resume rank 0 reads the saved state and sends it to every rank.

    Raises:
        ConfigError, OutputError, CheckpointError: (all :class:`~cobl.errors.CoblError`) see above;
            under torchrun on every rank.
    """
    out = Path(out_dir)
    check_config(config)
    with session(_device(config.train.device)) as dist, contextlib.ExitStack() as folder:
        dist.part(config.train.batch_size)  # the same ConfigError on every rank, before any work
        saved = dist.on_main(lambda: _open_out(config, out, resume, folder))
        data = dist.on_all(lambda: load_training_data(config, data_dir))
        checksums = dist.broadcast(data.checksums)
        dist.on_all(lambda: _same_data(checksums, data))
        trainer = Trainer(config, data, out, dist)
        if saved is not None:
            meta, state_path = saved
            trainer.load_state(dist.on_main(lambda: _resume_state(out, meta, state_path, data)), meta)
        return trainer.fit(progress)


def _same_data(expected: dict[str, str], data: TrainingData) -> None:
    if data.checksums != expected:
        raise ConfigError("the training processes read different data files (checksums differ from rank 0's): "
                          "give every machine the same ETH/UCY files")
