"""8 s training/evaluation windows cut from resampled ETH/UCY scenes.

A window is one pedestrian's trajectory over ``horizon + 1`` consecutive columns of a
:class:`~cobl.data.eth_ucy.SceneTracks` grid (81 states / 80 controls at dt = 0.1 s), translated
so that it starts at the origin. Only rows present in every column of the window are used
(resampling never extrapolates, so a window never spans a gap in a track).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobl.data.eth_ucy import SceneTracks


@dataclass(frozen=True, eq=False)
class Windows:
    """Windows of one scene.

    Attributes:
        states: ``[N, 2, T+1]`` m positions, translated so ``states[:, :, 0] == 0``.
        origin: ``[N, 2]`` m world-frame position of each window's first state.
        row: ``[N]`` int row of the scene the window was cut from.
        start_col: ``[N]`` int first column of the window in the scene grid.
        scene: the scene the windows come from (for neighbours).
    """

    states: np.ndarray
    origin: np.ndarray
    row: np.ndarray
    start_col: np.ndarray
    scene: SceneTracks

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.states.shape[-1]) - 1

    @property
    def controls(self) -> np.ndarray:
        """``[N, 2, T]`` m/s finite-difference velocities (single-integrator controls)."""
        return np.diff(self.states, axis=-1) / self.scene.dt

    def neighbours(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The other pedestrians present at any column of window ``i``.

        Returns:
            positions ``[K, 2, T+1]`` m in the window's frame (NaN where absent) and
            velocities ``[K, 2, T]`` m/s (NaN where either end is absent).
        """
        cols = slice(int(self.start_col[i]), int(self.start_col[i]) + self.horizon + 1)
        block = self.scene.positions[:, :, cols]
        present = np.any(np.all(np.isfinite(block), axis=1), axis=1)
        present[int(self.row[i])] = False
        positions = block[present] - self.origin[i][None, :, None]
        return positions, np.diff(positions, axis=-1) / self.scene.dt


def make_windows(scene: SceneTracks, horizon: int = 80, stride: int = 5) -> Windows:
    """Cut every fully present ``horizon + 1``-column window of every row, starting every
    ``stride`` columns (on the absolute column grid, so strides line up across rows)."""
    if horizon < 1 or stride < 1:
        raise ValueError(f"horizon and stride must be >= 1, got {horizon}, {stride}")
    width = horizon + 1
    states = np.zeros((0, 2, width))
    rows = cols = np.zeros(0, dtype=np.int64)
    if scene.num_columns >= width:
        # full[p, c]: row p is present in every column c .. c + horizon.
        full = np.lib.stride_tricks.sliding_window_view(scene.present, width, axis=1).all(-1)
        full[:, np.arange(full.shape[1]) % stride != 0] = False
        rows, cols = np.nonzero(full)
        idx = cols[:, None] + np.arange(width)[None, :]  # [N, T+1]
        states = np.transpose(scene.positions[rows[:, None], :, idx], (0, 2, 1))  # [N, 2, T+1]
    origin = states[:, :, 0].copy()
    return Windows(
        states=states - origin[:, :, None],
        origin=origin,
        row=np.asarray(rows, dtype=np.int64),
        start_col=np.asarray(cols, dtype=np.int64),
        scene=scene,
    )


def rotation_matrices(angles: np.ndarray) -> np.ndarray:
    """``[N]`` rad -> ``[N, 2, 2]`` counter-clockwise rotation matrices."""
    c, s = np.cos(angles), np.sin(angles)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rotate(states: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotate ``states [N, 2, T+1]`` about the origin by ``angles [N]`` rad (counter-clockwise).

    The package's one rotation; the training augmentation (``cobl.diffusion.train``) uses it with
    angles drawn from the trainer's torch generator. Computed in float64.
    """
    return np.einsum("nij,njt->nit", rotation_matrices(np.asarray(angles, dtype=np.float64)), states)
