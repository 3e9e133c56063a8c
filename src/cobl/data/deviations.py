"""How real pedestrians depart from a constant-velocity extrapolation, learned from ETH/UCY.

A planner that is told only where people are and how fast they walk (the ``init`` / ``2s`` /
``4s`` knowledge levels of Table II, or a closed-loop predictor) sees a constant-velocity line;
the people then turn, slow down and stop. :class:`DeviationModel` is a Gaussian over the
*deviation* ``r(j) = x(k + j) - (x_k + j·dt·v_k)`` of a pedestrian's true track from that line,
``j = 1…T``, in the frame of the walking direction (x along ``v_k``, y to its left), one Gaussian
per speed band (:data:`SPEED_EDGES`), kept as its mean and its :data:`COMPONENTS` leading
principal directions. :meth:`DeviationModel.hypotheses` turns a planner's extrapolated
obstacles into ``H`` plausible futures per person; :func:`collision_probability` scores plans
against them (used by :mod:`cobl.planners.selection`).

:func:`fit_deviations` fits it from the training files (every ETH/UCY file but the held-out
``students003.txt``), every :data:`FIT_STRIDE` columns of every fully present 8 s track window,
on the same 10 Hz cubic resampling as the scenarios. ``cobl data fit-deviations`` runs it; the
shipped fit is ``src/cobl/checkpoints/deviations/`` (its JSON records the files' SHA-256 and the
samples per band). Only these summary statistics are stored, never a track.

A scene cut from a training file must not be scored by a fit that has seen its people (its own
future would be in the fit): :func:`held_out_fits` fits once per training file on all the others,
shipped under ``deviations/held-out/FILE-STEM/``, and ``shipped_deviations(held_out=FILE)`` gives
the one that left ``FILE`` out (the dev suites' scenes name their file in ``metadata["file"]``).
On crowd-dense-dev at init knowledge the in-sample fit made the best-of-8 choice look better than
it is: 1.4 % collisions against 2.3 % with the held-out fits (the same 64 draws per scene, seed 0).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobl.data.cache import data_checksums
from cobl.data.eth_ucy import load_scene
from cobl.data.paths import KNOWN_FILES, DataNotFoundError, require_file, resolve_data_dir
from cobl.errors import ConfigError
from cobl.output import write_json, write_npz

SPEED_EDGES = (0.3, 0.8, 1.3)  # m/s: bands standing / slow / walking / fast (initial speed)
COMPONENTS = 16  # principal directions kept per band (the calibration does not change from 16 to 48)
FIT_STRIDE = 10  # columns (1 s) between the windows a track contributes
HYPOTHESES = 64  # futures per person drawn by DeviationModel.hypotheses
HYPOTHESIS_SEED = 0  # the draws are fixed: selection is a function of the scenario and the plans
HOLDOUT = ("students003.txt",)  # the ucy evaluation scene is never fitted on
STANDING_SPEED = SPEED_EDGES[0]  # m/s: below this the walking direction is undefined; it is drawn at random

DEVIATIONS_JSON = "deviations.json"
DEVIATIONS_NPZ = "deviations.npz"
HELD_OUT_DIR = "held-out"  # beside the shipped fit: one folder per training file, fitted without it


@dataclass(frozen=True, eq=False)
class DeviationModel:
    """Per speed band ``b``: ``mean[b]`` ``[2, T]`` m and ``components[b]`` ``[K, 2, T]`` m (principal
    directions scaled by their standard deviations) of the deviation ``r(1…T)`` in the walking frame.

    Attributes:
        speed_edges: ``[B-1]`` m/s band edges (band b holds speeds in [edge b-1, edge b)).
        mean: ``[B, 2, T]`` m.
        components: ``[B, K, 2, T]`` m.
        counts: ``[B]`` windows per band in the fit.
        dt: s between steps; horizon: T.
        metadata: files, their SHA-256, the fit settings.
    """

    speed_edges: np.ndarray
    mean: np.ndarray
    components: np.ndarray
    counts: np.ndarray
    dt: float
    metadata: dict

    @property
    def horizon(self) -> int:
        return int(self.mean.shape[-1])

    def covers(self, dt: float, steps: int) -> bool:
        """Whether the model can describe ``steps`` steps of extrapolation at ``dt``."""
        return abs(dt - self.dt) < 1e-9 and 0 <= steps <= self.horizon

    def hypotheses(self, known: np.ndarray, known_index: int, dt: float, count: int = HYPOTHESES) -> np.ndarray:
        """``count`` futures per person: ``known [Q, 2, T+1]`` m (true up to ``known_index``, then
        constant velocity) -> ``[Q, count, 2, T+1]`` m, equal to ``known`` up to ``known_index`` and
        ``known + R(heading)·r`` after it, with ``r`` drawn from the person's speed band. People
        unknown (NaN) at ``known_index`` stay NaN. Deterministic (:data:`HYPOTHESIS_SEED`)."""
        known = np.asarray(known, dtype=np.float64)
        Q, _, T1 = known.shape
        k = int(known_index)
        steps = T1 - 1 - k
        if not self.covers(dt, steps):
            raise ValueError(f"the deviation model covers {self.horizon} steps at dt={self.dt}; "
                             f"asked for {steps} at dt={dt}")
        out = np.repeat(known[:, None], count, axis=1)
        if steps == 0 or Q == 0:
            return out
        rng = np.random.default_rng(HYPOTHESIS_SEED)
        z = rng.standard_normal((count, self.components.shape[1]))  # [H, K]
        random_heading = rng.uniform(-np.pi, np.pi, count)  # [H] rad, for standing people
        velocity = (known[:, :, k + 1] - known[:, :, k]) / dt  # [Q, 2] m/s
        speed = np.linalg.norm(velocity, axis=1)
        band = np.digitize(np.where(np.isfinite(speed), speed, 0.0), self.speed_edges)  # [Q]
        # [Q, H, 2, steps] deviations in the walking frame
        r = self.mean[band][:, None] + np.einsum("hk,qkct->qhct", z, self.components[band])
        r = r[..., :steps]
        heading = np.where((speed >= STANDING_SPEED)[:, None], np.arctan2(velocity[:, 1], velocity[:, 0])[:, None],
                           random_heading[None])  # [Q, H]
        c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
        world = np.stack([c * r[:, :, 0] - s * r[:, :, 1], s * r[:, :, 0] + c * r[:, :, 1]], axis=2)
        out[..., k + 1:] = known[:, None, :, k + 1:] + world  # NaN rows stay NaN
        return out

    @classmethod
    def fit(cls, speeds: np.ndarray, deviations: np.ndarray, dt: float, components: int = COMPONENTS,
            metadata: dict | None = None) -> "DeviationModel":
        """The model of :func:`walking_frame_deviations`' samples (:func:`fit_gaussians` per band
        of :data:`SPEED_EDGES`).

        Raises:
            ValueError: a band holds fewer than two samples.
        """
        mean, comps, counts = fit_gaussians(speeds, deviations, SPEED_EDGES, components)
        return cls(np.asarray(SPEED_EDGES, dtype=np.float64), mean, comps, counts, dt, dict(metadata or {}))

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        write_npz(folder / DEVIATIONS_NPZ, {"speed_edges": self.speed_edges, "mean": self.mean.astype(np.float32),
                                            "components": self.components.astype(np.float32), "counts": self.counts},
                  compressed=False)
        write_json(folder / DEVIATIONS_JSON, {"dt": self.dt, **self.metadata})
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> "DeviationModel":
        folder = Path(folder)
        meta = json.loads((folder / DEVIATIONS_JSON).read_text())
        with np.load(folder / DEVIATIONS_NPZ) as arrays:
            return cls(arrays["speed_edges"].astype(np.float64), arrays["mean"].astype(np.float64),
                       arrays["components"].astype(np.float64), arrays["counts"].astype(np.int64),
                       float(meta.pop("dt")), meta)


def walking_frame_deviations(positions: np.ndarray, dt: float, horizon: int, stride: int = FIT_STRIDE
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Every ``stride`` columns of ``positions [P, 2, K]`` m (NaN where absent), each track fully
    present over ``horizon + 1`` columns gives one sample. Returns initial speeds ``[N]`` m/s and
    deviations ``[N, 2, horizon]`` m in the walking frame (x along the initial velocity)."""
    speeds, deviations = [], []
    j = np.arange(1, horizon + 1) * dt  # [T] s
    for c in range(0, positions.shape[2] - horizon, stride):
        x = positions[:, :, c:c + horizon + 1]
        x = x[np.all(np.isfinite(x), axis=(1, 2))]
        if not len(x):
            continue
        v = (x[:, :, 1] - x[:, :, 0]) / dt  # [n, 2]
        r = x[:, :, 1:] - (x[:, :, :1] + v[:, :, None] * j)  # [n, 2, T]
        heading = np.arctan2(v[:, 1], v[:, 0])
        cos, sin = np.cos(heading)[:, None], np.sin(heading)[:, None]
        deviations.append(np.stack([cos * r[:, 0] + sin * r[:, 1], -sin * r[:, 0] + cos * r[:, 1]], axis=1))
        speeds.append(np.linalg.norm(v, axis=1))
    if not speeds:
        return np.zeros(0), np.zeros((0, 2, horizon))
    return np.concatenate(speeds), np.concatenate(deviations)


def fit_gaussians(speeds: np.ndarray, deviations: np.ndarray, speed_edges=SPEED_EDGES, components: int = COMPONENTS
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per band: mean ``[2, T]`` and the ``components`` leading principal directions of the
    covariance, scaled by their standard deviations ``[K, 2, T]``. Returns stacked
    ``(mean [B, 2, T], components [B, K, 2, T], counts [B])``.

    Raises:
        ValueError: a band holds fewer than two samples.
    """
    T = deviations.shape[-1]
    band = np.digitize(speeds, speed_edges)
    means, comps, counts = [], [], []
    for b in range(len(speed_edges) + 1):
        X = deviations[band == b].reshape(-1, 2 * T)
        if len(X) < 2:
            raise ValueError(f"speed band {b} holds {len(X)} samples; at least 2 are needed to fit it")
        mu = X.mean(axis=0)
        w, V = np.linalg.eigh(np.cov(X - mu, rowvar=False))
        order = np.argsort(w)[::-1][:components]
        means.append(mu.reshape(2, T))
        comps.append((V[:, order] * np.sqrt(np.maximum(w[order], 0.0))).T.reshape(-1, 2, T))
        counts.append(len(X))
    return np.stack(means), np.stack(comps), np.asarray(counts)


def fit_deviations(data_dir: str | Path | None = None, files: tuple[str, ...] | None = None, dt: float = 0.1,
                   horizon: int = 80, stride: int = FIT_STRIDE, components: int = COMPONENTS) -> DeviationModel:
    """Fit :class:`DeviationModel` on ``files`` (default: every known file but :data:`HOLDOUT`
    that is present in the data folder).

    Raises:
        DataNotFoundError: no data folder, a named file is missing, or no training file is present.
        ConfigError: a speed band has fewer than two windows.
    """
    folder, files = _training_files(data_dir, files)
    samples = _file_samples(folder, files, dt, horizon, stride)
    return _fit_files(folder, samples, files, dt, horizon, stride, components)


def held_out_fits(data_dir: str | Path | None = None, files: tuple[str, ...] | None = None, dt: float = 0.1,
                  horizon: int = 80, stride: int = FIT_STRIDE, components: int = COMPONENTS
                  ) -> dict[str, DeviationModel]:
    """``{file: the fit on every other one of files}`` (``files`` as in :func:`fit_deviations`),
    for scoring scenes cut from ``file`` (module docstring); see :func:`fit_with_held_out`."""
    return fit_with_held_out(data_dir, files, dt, horizon, stride, components)[1]


def fit_with_held_out(data_dir: str | Path | None = None, files: tuple[str, ...] | None = None, dt: float = 0.1,
                      horizon: int = 80, stride: int = FIT_STRIDE, components: int = COMPONENTS
                      ) -> tuple[DeviationModel, dict[str, DeviationModel]]:
    """:func:`fit_deviations` and :func:`held_out_fits` of the same files, each file read once.

    Raises:
        DataNotFoundError: as :func:`fit_deviations`; ConfigError: fewer than two files, or a
            speed band of a fit has fewer than two windows.
    """
    folder, files = _training_files(data_dir, files)
    if len(files) < 2:
        raise ConfigError(f"leaving one file out needs at least two training files, got {', '.join(files)}")
    samples = _file_samples(folder, files, dt, horizon, stride)
    held_out = {name: _fit_files(folder, samples, tuple(f for f in files if f != name), dt, horizon, stride,
                                 components) for name in files}
    return _fit_files(folder, samples, files, dt, horizon, stride, components), held_out


def _training_files(data_dir, files: tuple[str, ...] | None) -> tuple[Path, tuple[str, ...]]:
    folder = resolve_data_dir(data_dir)
    if files is None:
        files = tuple(f for f in KNOWN_FILES if f not in HOLDOUT and (folder / f).is_file())
    if not files:
        raise DataNotFoundError(f"{folder} holds none of the training files "
                                f"({', '.join(f for f in KNOWN_FILES if f not in HOLDOUT)}) to fit the deviations on")
    return folder, tuple(files)


def _file_samples(folder: Path, files: tuple[str, ...], dt: float, horizon: int, stride: int
                  ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{file: (speeds [N], deviations [N, 2, T])}`` (:func:`walking_frame_deviations`)."""
    return {name: walking_frame_deviations(load_scene(require_file(folder, name), dt).positions, dt, horizon, stride)
            for name in files}


def _fit_files(folder: Path, samples: dict, files: tuple[str, ...], dt: float, horizon: int, stride: int,
               components: int) -> DeviationModel:
    """The model of the ``files`` among ``samples``, with its provenance in the metadata."""
    speeds = np.concatenate([samples[f][0] for f in files])
    deviations = np.concatenate([samples[f][1] for f in files])
    try:
        model = DeviationModel.fit(speeds, deviations, dt, components)
    except ValueError as err:
        raise ConfigError(f"{err} (files: {', '.join(files)})") from None
    model.metadata.update({"files": data_checksums(folder, files), "stride": stride, "components": components,
                           "horizon": horizon, "samples": int(len(speeds)), "speed_edges": list(SPEED_EDGES),
                           "counts": model.counts.tolist()})
    return model


def collision_probability(states: np.ndarray, hypotheses: np.ndarray, radius: float) -> np.ndarray:
    """``states [n, 2, T+1]`` m, ``hypotheses [Q, H, 2, T+1]`` m -> ``[n]``: the probability that a
    plan comes within ``radius`` of someone, ``1 - Π_q (1 - p_q)`` with ``p_q`` the fraction of
    person q's futures it comes that close to (people taken as independent; NaN points ignored)."""
    clear = np.ones(states.shape[0])  # probability of missing everyone so far
    for futures in hypotheses:  # one person at a time: memory [n, H, 2, T+1] whatever the crowd
        diff = states[:, None] - futures[None]  # [n, H, 2, T+1]
        dist = np.sqrt(np.sum(diff * diff, axis=2))
        near = np.any(np.where(np.isfinite(dist), dist, np.inf) < radius, axis=-1)  # [n, H]
        clear *= 1.0 - near.mean(axis=1)
    return 1.0 - clear


_SHIPPED: dict[str | None, DeviationModel] = {}


def shipped_deviations(held_out: str | None = None) -> DeviationModel:
    """The fit shipped in ``cobl/checkpoints/deviations`` (loaded once); with ``held_out`` one of
    its files (``"students001.txt"``), the shipped fit on all its files but that one (module
    docstring). Any other ``held_out`` (``None``, the held-out ``students003.txt``, a user's file)
    gives the full fit."""
    from cobl.checkpoints import CHECKPOINT_DIR

    if None not in _SHIPPED:
        _SHIPPED[None] = DeviationModel.load(CHECKPOINT_DIR / "deviations")
    if not isinstance(held_out, str) or held_out not in _SHIPPED[None].metadata["files"]:
        return _SHIPPED[None]
    if held_out not in _SHIPPED:
        _SHIPPED[held_out] = DeviationModel.load(CHECKPOINT_DIR / "deviations" / HELD_OUT_DIR / Path(held_out).stem)
    return _SHIPPED[held_out]
