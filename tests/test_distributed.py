"""Distributed training: `torchrun --nproc_per_node 2 -m cobl train` on the CPU (gloo) equals one
process with the same global batch; resume under DDP; errors reach every rank; batch slicing."""

import dataclasses
import os
import subprocess
import sys

import pytest
import torch

from cobl.config import save_config
from cobl.diffusion.checkpoint import read_run
from cobl.diffusion.distributed import Distributed
from cobl.diffusion.train import Trainer, load_training_data, train
from cobl.errors import ConfigError
from test_training import TINY

CONFIG = dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, steps=20, val_every=10, checkpoint_every=10))
TORCHRUN_ENV = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "LOCAL_WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT", "GROUP_RANK")


def torchrun(tmp_path, *args, nproc=2):
    """``torchrun --standalone --nproc_per_node NPROC -m cobl train --config CONFIG ARGS`` in ``tmp_path``."""
    config = tmp_path / "tiny.yaml"
    if not config.exists():
        save_config(CONFIG, config)
    env = {k: v for k, v in os.environ.items() if k not in TORCHRUN_ENV}
    env["OMP_NUM_THREADS"] = "1"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}",
               "-m", "cobl", "train", "--config", str(config), "--no-progress", *args]
    return subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)


def trainer_state(folder):
    return torch.load(read_run(folder)[2], weights_only=True)


def assert_same_run(a, b, atol=1e-5):
    """Raw and EMA weights within ``atol``, generators identical (same data order and noise)."""
    sa, sb = trainer_state(a), trainer_state(b)
    assert sa["step"] == sb["step"]
    for part in ("model", "ema"):
        for k in sa[part]:
            torch.testing.assert_close(sa[part][k], sb[part][k], rtol=0, atol=atol, msg=f"{part}.{k}")
    assert torch.equal(sa["generator"], sb["generator"])


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """One process, global batch 32, 20 steps."""
    folder = tmp_path_factory.mktemp("single") / "run"
    train(CONFIG, folder, progress=False)
    return folder


@pytest.mark.slow
def test_two_gloo_processes_match_one_process_and_resume(single, tmp_path):
    done = torchrun(tmp_path, "--out", "ddp", "--steps", "20")
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("wrote ddp") == 1  # rank 0 alone reports
    assert_same_run(tmp_path / "ddp", single)
    losses, reference = trainer_state(tmp_path / "ddp")["history"], trainer_state(single)["history"]
    for got, want in zip(losses, reference):
        assert got["train"] == pytest.approx(want["train"], rel=1e-4) and got["val"] == pytest.approx(want["val"], rel=1e-4)
    # interrupted at step 10, resumed under DDP: the same run again
    first = torchrun(tmp_path, "--out", "resumed", "--steps", "10")
    assert first.returncode == 0, first.stderr[-3000:]
    again = torchrun(tmp_path, "--out", "resumed", "--resume")
    assert again.returncode == 0, again.stderr[-3000:]
    assert_same_run(tmp_path / "resumed", single)
    assert sorted(p.name for p in (tmp_path / "resumed").iterdir()) == [".cobl-output", "checkpoint.json", "run.json", "steps",
                                                                         "weights.safetensors"]


@pytest.mark.slow
def test_an_error_on_rank_zero_stops_every_rank(single, tmp_path):
    done = torchrun(tmp_path, "--out", str(single))  # a run, without --resume: refused by rank 0
    assert done.returncode != 0
    assert done.stderr.count("cobl: error: ") == 2 and "already holds a training run" in done.stderr
    assert "cobl/cli.py" not in done.stderr and "cobl/diffusion" not in done.stderr  # no worker traceback


def test_rank_slices_of_the_global_batch_are_the_single_process_batch(tmp_path):
    """Every rank draws the whole global batch and keeps its slice: concatenated, the slices of
    2 or 4 ranks are the one-process batch (indices, rotated windows, steps, noise)."""
    data = load_training_data(TINY)
    trainers = {world: [Trainer(TINY, data, tmp_path) for _ in range(world)] for world in (1, 2, 4)}
    for world, group in trainers.items():
        for rank, trainer in enumerate(group):
            trainer.dist = Distributed(rank=rank, world_size=world)
    for _ in range(2):  # two consecutive steps: the generators stay in step
        draws = {world: [t._draw() for t in group] for world, group in trainers.items()}
        (whole,) = draws[1]
        for world in (2, 4):
            for i in range(4):
                assert torch.equal(torch.cat([d[i] for d in draws[world]]), whole[i])
    assert Distributed(rank=1, world_size=4).part(32) == slice(8, 16)
    assert Distributed(local_world_size=2).threads(2) == 1 and Distributed(local_world_size=2).threads(0) == 0
    with pytest.raises(ConfigError, match="train.batch_size: must be divisible by the 3 training processes, got 32"):
        Distributed(rank=0, world_size=3).part(32)
