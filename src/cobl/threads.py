"""Torch's CPU settings (thread count, oneDNN convolutions) changed for one block and restored
after it, so that no part of cobl changes process-wide torch state for its caller."""

from __future__ import annotations

import contextlib
import warnings
from typing import Iterator

import torch


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Use ``n`` torch CPU threads inside the block (``None`` or 0: leave the setting alone),
    then restore the previous count."""
    previous = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if n:
            torch.set_num_threads(previous)


@contextlib.contextmanager
def onednn_convolutions(enabled: bool) -> Iterator[None]:
    """Inside the block, CPU convolutions use oneDNN (``enabled``) or ATen's own im2col + GEMM
    kernel; the previous setting is restored after it."""
    with warnings.catch_warnings():
        # flags() also re-applies oneDNN's TF32 setting, which warns on builds without Intel GPUs
        warnings.filterwarnings("ignore", message="TF32 acceleration on top of oneDNN")
        context = torch.backends.mkldnn.flags(enabled=enabled)
        context.__enter__()
    try:
        yield
    finally:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="TF32 acceleration on top of oneDNN")
            context.__exit__(None, None, None)
