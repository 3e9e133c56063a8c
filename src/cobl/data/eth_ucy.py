"""Adapter for the raw ETH/UCY pedestrian files.

Each file holds one observation per line, ``frame_id ped_id x y`` (whitespace separated,
metres in the scene's world frame). The pipeline here is

    read_tracks  -> contiguous per-pedestrian tracks at the native 2.5 Hz
    resample_track -> cubic-spline (or linear) interpolation at the planner's dt (10 Hz),
                      inside a track only
    load_scene   -> every resampled track of one file on one common absolute time grid

Times are absolute seconds ``frame / FRAME_STEP * NATIVE_DT`` so that tracks of different
pedestrians line up on one grid.

Files are read line by line in bounded pieces and checked against the limits below
(:data:`MAX_LINE_BYTES` …), so a corrupt or hostile file fails fast with ``file:line: problem``
instead of exhausting memory or surfacing as an arithmetic error later on.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from cobl.data.paths import DataUnreadableError
from cobl.errors import CoblError
from cobl.files import FileLimitError, open_regular
from cobl.types import MAX_COORDINATE

# s between consecutive annotations: the ETH/UCY annotations are 2.5 Hz (see the data README).
NATIVE_DT = 0.4
# Frame ids advance by 10 between consecutive annotations (the videos are 25 fps, annotated
# every 10th frame), so a frame difference of FRAME_STEP is one NATIVE_DT.
FRAME_STEP = 10

# Interpolation of the 2.5 Hz annotations: a cubic spline (not-a-knot) keeps the velocity
# continuous; linear interpolation makes it jump every 0.4 s, which quadruples the recorded
# walkers' worst-case control difference (smoothness 0.40 vs 0.15 m/s on students003).
INTERPOLATION = ("cubic", "linear")

# Tolerance (in units of dt) when placing observation times on the dt grid.
_GRID_TOL = 1e-6

# Limits on one file. The eight real files stay far inside them (longest line 46 bytes, at most
# 21 813 lines, frame ids <= 18 060, pedestrian ids <= 434, |x|, |y| < 16 m, at most 0.71
# million scene cells); anything beyond is a DataFormatError at its line. |x| and |y| are
# bounded by cobl.types.MAX_COORDINATE.
MAX_LINE_BYTES = 4096  # bytes per line, newline included
MAX_LINES = 1_000_000  # lines per file, blank lines included
MAX_ID = 10**7  # |frame id| and |pedestrian id|; frame 10^7 is 4.6 days of 25 fps video
# tracks x annotation steps spanned by the file; the 10 Hz grid of load_scene holds 4x as
# many columns, i.e. at most 1.6·10^7 cells (256 MB of float64 positions)
MAX_SCENE_CELLS = 4 * 10**6


class DataFormatError(CoblError, ValueError):
    """A malformed line in an ETH/UCY file; the message starts with ``file:line:``."""

    def __init__(self, path: str | Path, line: int, message: str) -> None:
        self.path = str(path)
        self.line = int(line)
        super().__init__(f"{self.path}:{self.line}: {message}")


@dataclass(frozen=True, eq=False)
class Track:
    """One contiguous track of one pedestrian (consecutive frames exactly FRAME_STEP apart).

    Attributes:
        ped_id: pedestrian id (unique within one file only).
        frames: ``[N]`` int frame ids, increasing by FRAME_STEP.
        positions: ``[N, 2]`` m world-frame positions at those frames.
    """

    ped_id: int
    frames: np.ndarray
    positions: np.ndarray

    @property
    def times(self) -> np.ndarray:
        """``[N]`` s absolute observation times."""
        return frame_to_time(self.frames)


def frame_to_time(frames) -> np.ndarray:
    """Absolute time in seconds of frame ids: ``frame / FRAME_STEP * NATIVE_DT``."""
    return np.asarray(frames, dtype=np.float64) / FRAME_STEP * NATIVE_DT


def _read_lines(path: Path) -> Iterator[tuple[int, str]]:
    """Yield ``(line number, text)`` of ``path``, reading at most MAX_LINE_BYTES + 1 bytes at a
    time (undecodable bytes become U+FFFD, which no number contains).

    Raises:
        DataFormatError: a NUL byte (binary data), a line longer than MAX_LINE_BYTES or more
            than MAX_LINES lines.
        DataUnreadableError: the file cannot be opened or read, or is not a regular file (a
            FIFO or a device).
    """
    try:
        with open_regular(path) as handle:
            number = 0
            while raw := handle.readline(MAX_LINE_BYTES + 1):
                number += 1
                if number > MAX_LINES:
                    raise DataFormatError(path, number, f"more than {MAX_LINES} lines; is this an ETH/UCY file?")
                if b"\0" in raw:
                    raise DataFormatError(
                        path, number, "binary data (a NUL byte); expected text lines of 4 columns (frame ped x y)"
                    )
                if len(raw) > MAX_LINE_BYTES:
                    raise DataFormatError(
                        path, number, f"line longer than {MAX_LINE_BYTES} bytes; expected 4 columns (frame ped x y)"
                    )
                yield number, raw.decode("utf-8", errors="replace")
    except FileLimitError as err:
        raise DataUnreadableError(f"{path}: {err}") from None
    except OSError as err:
        raise DataUnreadableError(f"{path}: cannot read: {err.strerror or err}") from None


def _parse_lines(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Parse into (frames [R] int64, ped ids [R] int64, xy [R, 2] float64 m, line numbers [R])."""
    frames: list[int] = []
    peds: list[int] = []
    xy: list[tuple[float, float]] = []
    line_numbers: list[int] = []
    for number, line in _read_lines(path):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 4:
            raise DataFormatError(
                path, number, f"expected 4 columns (frame ped x y), got {len(fields)}: {line.strip()[:80]!r}"
            )
        values = []
        for column, text in zip(("frame", "ped", "x", "y"), fields):
            try:
                value = float(text)
            except ValueError:
                raise DataFormatError(path, number, f"{column} is not a number: {text[:80]!r}") from None
            if not math.isfinite(value):
                raise DataFormatError(path, number, f"{column} is not finite: {text[:80]!r}")
            values.append(value)
        frame, ped, x, y = values
        for column, value, text in (("frame", frame, fields[0]), ("ped", ped, fields[1])):
            if value != round(value):
                raise DataFormatError(path, number, f"{column} id is not an integer: {text[:80]!r}")
            if abs(value) > MAX_ID:
                raise DataFormatError(path, number, f"{column} id {text[:80]} is out of range (|id| <= {MAX_ID})")
        for column, value, text in (("x", x, fields[2]), ("y", y, fields[3])):
            if abs(value) > MAX_COORDINATE:
                raise DataFormatError(
                    path, number, f"{column} = {text[:80]} is out of range (|{column}| <= {MAX_COORDINATE:g} m)"
                )
        frames.append(int(frame))
        peds.append(int(ped))
        xy.append((x, y))
        line_numbers.append(number)
    return (
        np.asarray(frames, dtype=np.int64),
        np.asarray(peds, dtype=np.int64),
        np.asarray(xy, dtype=np.float64).reshape(-1, 2),
        np.asarray(line_numbers, dtype=np.int64),
    )


def read_tracks(path: str | Path) -> list[Track]:
    """Parse one ETH/UCY file into contiguous tracks.

    Rows may come in any order; each pedestrian's rows are sorted by frame. A gap (frame
    difference > FRAME_STEP, a multiple of it) splits a pedestrian into several Tracks with
    the same ``ped_id``. Tracks are returned sorted by (ped_id, first frame).

    Raises:
        DataFormatError: wrong column count, a non-numeric or non-finite field, a
            non-integer frame or pedestrian id, an id, coordinate, line length or line count
            beyond the limits (:data:`MAX_ID`, :data:`MAX_COORDINATE`, :data:`MAX_LINE_BYTES`,
            :data:`MAX_LINES`), binary data, no observation at all, a duplicate frame for one
            pedestrian (at the line of the later duplicate), a frame difference that is not a
            multiple of FRAME_STEP (at the line of the later frame) or frames so far apart that
            the scene would exceed :data:`MAX_SCENE_CELLS` (at the line of the latest frame).
            Messages start with ``file:line:``.
        DataUnreadableError: the file cannot be read.
    """
    path = Path(path)
    frames, peds, xy, lines = _parse_lines(path)
    if frames.size == 0:
        raise DataFormatError(path, 1, "no observations (the file is empty or blank); expected lines 'frame ped x y'")
    # Sort by (ped, frame, line) so duplicates are reported at their later line.
    order = np.lexsort((lines, frames, peds))
    frames, peds, xy, lines = frames[order], peds[order], xy[order], lines[order]
    same_ped = peds[1:] == peds[:-1]
    step = np.diff(frames)

    duplicate = np.flatnonzero(same_ped & (step == 0))
    if duplicate.size:
        # Report the duplicate appearing first in the file.
        i = duplicate[np.argmin(lines[duplicate + 1])]
        raise DataFormatError(
            path,
            lines[i + 1],
            f"duplicate frame {frames[i + 1]} for pedestrian {peds[i + 1]} (first seen at line {lines[i]})",
        )
    bad_step = np.flatnonzero(same_ped & (step % FRAME_STEP != 0))
    if bad_step.size:
        i = bad_step[np.argmin(lines[bad_step + 1])]
        raise DataFormatError(
            path,
            lines[i + 1],
            f"frame {frames[i + 1]} of pedestrian {peds[i + 1]} is {step[i]} frames after the "
            f"previous one (frame {frames[i]}, line {lines[i]}); frame differences must be "
            f"multiples of {FRAME_STEP}",
        )

    # A new track starts at every pedestrian change or gap.
    breaks = np.flatnonzero(~same_ped | (step != FRAME_STEP)) + 1
    bounds = np.concatenate([[0], breaks, [frames.size]])
    steps_spanned = int(frames.max() - frames.min()) // FRAME_STEP + 1
    cells = (bounds.size - 1) * steps_spanned
    if cells > MAX_SCENE_CELLS:
        latest = int(np.argmax(frames))
        raise DataFormatError(
            path,
            lines[latest],
            f"frame {frames[latest]} is {steps_spanned - 1} annotations after the first frame {frames.min()}: "
            f"{bounds.size - 1} tracks over that span need {cells} grid cells, more than {MAX_SCENE_CELLS}",
        )
    return [
        Track(ped_id=int(peds[a]), frames=frames[a:b].copy(), positions=xy[a:b].copy())
        for a, b in zip(bounds[:-1], bounds[1:])
    ]


def _grid_indices(times: np.ndarray, dt: float) -> np.ndarray:
    """Integer k with k·dt inside [times[0], times[-1]] (tolerant to float rounding)."""
    first = math.ceil(times[0] / dt - _GRID_TOL)
    last = math.floor(times[-1] / dt + _GRID_TOL)
    return np.arange(first, last + 1, dtype=np.int64)


def resample_track(track: Track, dt: float = 0.1, method: str = "cubic") -> tuple[np.ndarray, np.ndarray]:
    """Interpolate a track at ``dt`` on the absolute grid ``k·dt``.

    Only times from the first to the last observation are produced (never extrapolates).
    ``method`` is ``"cubic"`` (not-a-knot cubic spline through the observations; tracks of two
    points are linear) or ``"linear"``.

    Returns:
        times: ``[M]`` s absolute times (multiples of dt).
        positions: ``[M, 2]`` m.
    """
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    if method not in INTERPOLATION:
        raise ValueError(f"interpolation must be one of {INTERPOLATION}, got {method!r}")
    obs_times = track.times
    k = _grid_indices(obs_times, dt)
    times = k * dt
    # Clip away float noise at the ends so the interpolant is never evaluated outside the track.
    query = np.clip(times, obs_times[0], obs_times[-1])
    if method == "cubic" and obs_times.size >= 3:
        positions = CubicSpline(obs_times, track.positions, axis=0)(query)
    else:
        positions = np.stack(
            [np.interp(query, obs_times, track.positions[:, 0]), np.interp(query, obs_times, track.positions[:, 1])],
            axis=1,
        )
    return times, positions


@dataclass(frozen=True, eq=False)
class SceneTracks:
    """All resampled tracks of one file on one common time grid.

    Attributes:
        name: file name (``students001.txt`` …).
        dt: s grid period.
        t0: s absolute time of column 0 (column j is at ``t0 + j·dt``).
        ped_ids: ``[P]`` int pedestrian id of each row (one row per Track, so a pedestrian
            whose track has gaps occupies several rows).
        positions: ``[P, 2, F]`` m world-frame positions, NaN where the row is absent.
    """

    name: str
    dt: float
    t0: float
    ped_ids: np.ndarray
    positions: np.ndarray

    @property
    def num_rows(self) -> int:
        return int(self.positions.shape[0])

    @property
    def num_columns(self) -> int:
        return int(self.positions.shape[2])

    @property
    def present(self) -> np.ndarray:
        """``[P, F]`` bool, True where the row has a position."""
        return np.all(np.isfinite(self.positions), axis=1)

    @property
    def times(self) -> np.ndarray:
        """``[F]`` s absolute time of each column."""
        return self.t0 + np.arange(self.num_columns) * self.dt


def load_scene(path: str | Path, dt: float = 0.1, method: str = "cubic") -> SceneTracks:
    """Read, resample at ``dt`` (``method`` as in :func:`resample_track`) and place every
    track of one file on one grid.

    Rows are ordered like :func:`read_tracks` (by ped id, then first frame).
    """
    path = Path(path)
    tracks = read_tracks(path)
    resampled = [resample_track(track, dt, method) for track in tracks]
    keep = [i for i, (times, _) in enumerate(resampled) if times.size > 0]
    tracks = [tracks[i] for i in keep]
    resampled = [resampled[i] for i in keep]
    if not resampled:
        return SceneTracks(path.name, float(dt), 0.0, np.zeros(0, dtype=np.int64), np.zeros((0, 2, 0)))
    columns = [np.rint(times / dt).astype(np.int64) for times, _ in resampled]
    k0 = min(int(c[0]) for c in columns)
    width = max(int(c[-1]) for c in columns) - k0 + 1
    positions = np.full((len(tracks), 2, width), np.nan)
    for row, (cols, (_, xy)) in enumerate(zip(columns, resampled)):
        positions[row, :, cols - k0] = xy
    ped_ids = np.asarray([track.ped_id for track in tracks], dtype=np.int64)
    return SceneTracks(name=path.name, dt=float(dt), t0=k0 * dt, ped_ids=ped_ids, positions=positions)


def scene_velocities(scene: SceneTracks) -> np.ndarray:
    """``[P, 2, F-1]`` m/s forward finite differences of the positions; NaN where either end
    is absent."""
    return np.diff(scene.positions, axis=-1) / scene.dt
