"""Shared fixtures: the ETH/UCY data folder, seeded generators, closed figures."""

from __future__ import annotations

import os

# Set before torch starts its OpenMP pool: idle OpenMP threads that spin make the whole suite
# 30-160x slower whenever another process shares the 2 cores (measured on the 2-core reference machine).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MPLBACKEND", "Agg")  # never a GUI backend in tests

import random
import sys
from pathlib import Path

import numpy as np
import pytest
import torch



@pytest.fixture
def data_dir() -> Path:
    """The ETH/UCY folder from ``COBL_DATA_DIR``; skips the test when it is unset or missing."""
    value = os.environ.get("COBL_DATA_DIR")
    if not value:
        pytest.skip("COBL_DATA_DIR is not set: point it at the raw ETH/UCY files to run the data tests")
    folder = Path(value).expanduser()
    if not folder.is_dir():
        pytest.skip(f"COBL_DATA_DIR={value} is not a folder: point it at the raw ETH/UCY files")
    return folder


@pytest.fixture(autouse=True)
def _seed_and_close_figures():
    """Seed Python's, NumPy's and torch's global generators; close pyplot figures afterwards."""
    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)
    yield
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
