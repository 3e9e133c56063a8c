"""Per-sample noise: a sample's random draws depend only on (seed, scenario name, sample index).

A batched planner draws all the noise of one sample from its own generator, seeded by those
three values, so sample ``j`` of scenario ``s`` is the same whether it is planned alone
(``cobl plan --scenario ucy/goal3``), with more samples (``--samples 8`` starts with the 4 of
``--samples 4``), or inside a whole benchmark suite, and whatever the batch size.
"""

from __future__ import annotations

import zlib
from typing import Sequence

import numpy as np
import torch


def sample_seed(seed: int, scenario: str, index: int) -> np.random.SeedSequence:
    """The seed sequence of sample ``index`` of the scenario named ``scenario``."""
    return np.random.SeedSequence([int(seed), zlib.crc32(scenario.encode("utf-8", "surrogateescape")), int(index)])


def sample_noise(
    seed: int, scenarios: Sequence[str], indices: Sequence[int], shape: tuple[int, ...], dtype=torch.float32
) -> torch.Tensor:
    """Standard normal noise ``[B, *shape]``: row b from :func:`sample_seed` of
    ``(seed, scenarios[b], indices[b])``."""
    rows = [np.random.default_rng(sample_seed(seed, name, j)).standard_normal(shape, dtype=np.float32)
            for name, j in zip(scenarios, indices)]
    return torch.from_numpy(np.stack(rows)).to(dtype)
