"""NCLT sessions: `velodyne_sync/<utime>.bin` scans and `groundtruth_<date>.csv` poses.

Layout of the public download (and of the twin that `spl synth` writes)::

    <root>/<date>/velodyne_sync/<utime>.bin
    <root>/<date>/groundtruth_<date>.csv   or  <root>/ground_truth/groundtruth_<date>.csv
                                            or  <root>/groundtruth_<date>.csv

A scan file is a flat array of 8-byte little-endian records: x, y, z as uint16
(metres = value * 0.005 - 100, body frame), intensity uint8, laser id uint8.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from spl.errors import GroundTruthError, MissingInputError, ScanFormatError
from spl.geometry import frames, sensor

RECORD_BYTES = 8
GROUNDTRUTH_COLUMNS = ("utime", "x", "y", "z", "roll", "pitch", "yaw")
_UINT16_MAX = np.iinfo(np.uint16).max
#: Representable coordinate range of the quantised format (m).
COORD_MIN = sensor.OFFSET
COORD_MAX = _UINT16_MAX * sensor.SCALE + sensor.OFFSET
_ZERO_WORD = np.float32(round(-sensor.OFFSET / sensor.SCALE))  # the word that decodes to 0 m
_WORDS_PER_METRE = np.float32(round(1.0 / sensor.SCALE))


# --------------------------------------------------------------------------- scan codec


@dataclass(frozen=True)
class ScanPoints:
    """One decoded scan: body-frame points and their per-point attributes."""

    xyz: np.ndarray  # (N, 3) float32, metres, body frame (x fwd, y right, z down); may be a view
    intensity: np.ndarray  # (N,) uint8 (read-only view of the file's bytes)
    laser: np.ndarray  # (N,) uint8, 0..31 (read-only view)

    def __len__(self) -> int:
        return len(self.xyz)


def decode_scan(buffer: bytes | np.ndarray, source: str | os.PathLike = "<bytes>") -> ScanPoints:
    """Decode `velodyne_sync` bytes; `source` names the file in errors."""
    raw = np.frombuffer(buffer, dtype=np.uint8) if not isinstance(buffer, np.ndarray) else buffer
    if raw.size == 0:
        raise ScanFormatError(f"{source}: empty scan file (expected N x {RECORD_BYTES}-byte records)")
    if raw.size % RECORD_BYTES:
        raise ScanFormatError(
            f"{source}: size {raw.size} bytes is not a multiple of {RECORD_BYTES} "
            f"(truncated or not a velodyne_sync file)"
        )
    # Four little-endian uint16 words per record: x, y, z and (laser << 8 | intensity).
    # Converting all four words keeps the float32 pass contiguous (3x faster than converting
    # a strided x, y, z slice); (word - 20000) / 200 rounds once, so each coordinate is the
    # float32 nearest to word * 0.005 - 100 exactly. xyz is a (N, 3) view of that buffer.
    metres = raw.view("<u2").astype(np.float32)
    metres -= _ZERO_WORD
    metres /= _WORDS_PER_METRE
    xyz = metres.reshape(-1, 4)[:, :3]
    records = raw.reshape(-1, RECORD_BYTES)
    intensity, laser = records[:, 6], records[:, 7]
    if laser.max() >= sensor.N_LASERS:
        bad = int(np.argmax(laser >= sensor.N_LASERS))
        raise ScanFormatError(f"{source}: record {bad} has laser id {laser[bad]} (expected 0..{sensor.N_LASERS - 1})")
    return ScanPoints(xyz=xyz, intensity=intensity, laser=laser)


def read_scan(path: str | os.PathLike) -> ScanPoints:
    """Read and decode one `velodyne_sync/<utime>.bin` file."""
    with open(path, "rb") as fh:
        return decode_scan(fh.read(), source=path)


def encode_scan(xyz: np.ndarray, intensity: np.ndarray, laser: np.ndarray) -> bytes:
    """Quantise body-frame points exactly as NCLT does (round to the 5 mm grid)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz must have shape (N, 3), got {xyz.shape}")
    if not np.all(np.isfinite(xyz)):
        raise ValueError("xyz contains NaN or inf")
    if xyz.size and (xyz.min() < COORD_MIN or xyz.max() > COORD_MAX):
        raise ValueError(f"coordinates outside the representable range [{COORD_MIN}, {COORD_MAX:.3f}] m")
    laser = np.asarray(laser)
    if laser.size and (laser.min() < 0 or laser.max() >= sensor.N_LASERS):
        raise ValueError(f"laser ids must be in 0..{sensor.N_LASERS - 1}")
    words = np.empty((len(xyz), 4), dtype="<u2")
    words[:, :3] = np.rint((xyz - sensor.OFFSET) / sensor.SCALE)
    words[:, 3] = (laser.astype(np.uint16) << 8) | np.asarray(intensity, dtype=np.uint16)
    return words.tobytes()


def write_scan(path: str | os.PathLike, xyz, intensity, laser) -> None:
    """Write one scan atomically (temporary name, then rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(encode_scan(xyz, intensity, laser))
    os.replace(tmp, path)


# --------------------------------------------------------------------------- ground truth


@dataclass(frozen=True)
class GroundTruth:
    """Body poses of one session in NCLT's frame, sorted by strictly increasing utime."""

    utime: np.ndarray  # (M,) int64 µs
    xyz: np.ndarray  # (M, 3) float64, NCLT local frame (north-east-down)
    rpy: np.ndarray  # (M, 3) float64 rad
    path: str = ""
    n_nan_rows: int = 0
    n_duplicate_rows: int = 0

    def __len__(self) -> int:
        return len(self.utime)

    def interpolate(self, utime: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses in W at `utime` (linear position, slerp rotation).

        Returns (inside, xyz_w, rpy_w): `inside` marks query times within the ground-truth
        span; positions and angles are given for those rows only.
        """
        utime = np.asarray(utime, dtype=np.int64)
        inside = (utime >= self.utime[0]) & (utime <= self.utime[-1])
        # Seconds relative to the first pose: keeps float64 exact at µs resolution.
        t_ref = self.utime[0]
        t = (self.utime - t_ref) * 1e-6
        q = (utime[inside] - t_ref) * 1e-6
        xyz_o = np.column_stack([np.interp(q, t, self.xyz[:, k]) for k in range(3)])
        if len(self.utime) == 1:
            rot = frames.rotation_from_rpy(np.repeat(self.rpy, len(q), axis=0))
        else:
            rot = frames.slerp(t, self.rpy, q)
        xyz_w, rpy_w = frames.nclt_to_world_pose(xyz_o, frames.rpy_from_rotation(rot))
        return inside, xyz_w, rpy_w


def _numeric_frame(path: Path) -> pd.DataFrame:
    try:
        frame = pd.read_csv(path, header=None, comment="#", skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise GroundTruthError(f"{path}: empty file (expected rows of {', '.join(GROUNDTRUTH_COLUMNS)})") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise GroundTruthError(f"{path}: not a CSV file ({exc})") from exc
    first = frame.iloc[0].astype(str).str.strip().str.lower().tolist()
    if first and first[0] == "utime":  # tolerate a header line
        frame = frame.iloc[1:].reset_index(drop=True)
    return frame


def read_groundtruth(path: str | os.PathLike) -> GroundTruth:
    """Read `groundtruth_<date>.csv`: utime, x, y, z, roll, pitch, yaw (NCLT frame).

    Rows with NaN are dropped and counted, exact duplicate rows are dropped and counted;
    anything else that is not a strictly increasing series of poses is an error that names
    the file and the row (1-based, as in a text editor).
    """
    path = Path(path)
    frame = _numeric_frame(path)
    if frame.shape[1] != len(GROUNDTRUTH_COLUMNS):
        raise GroundTruthError(
            f"{path}: {frame.shape[1]} columns, expected {len(GROUNDTRUTH_COLUMNS)} ({', '.join(GROUNDTRUTH_COLUMNS)})"
        )
    frame.columns = list(GROUNDTRUTH_COLUMNS)
    values = frame.apply(pd.to_numeric, errors="coerce")
    unparsable = (
        values.isna()
        & frame.notna()
        & ~frame.astype(str).apply(lambda col: col.str.strip().str.lower().isin(["nan", ""]))
    )
    if unparsable.to_numpy().any():
        row, col = np.argwhere(unparsable.to_numpy())[0]
        raise GroundTruthError(
            f"{path}: row {row + 1}, column '{GROUNDTRUTH_COLUMNS[col]}': {frame.iat[row, col]!r} is not a number"
        )
    nan_rows = values.isna().any(axis=1).to_numpy()
    values = values[~nan_rows]
    rows = np.flatnonzero(~nan_rows) + 1
    if values.empty:
        raise GroundTruthError(f"{path}: no pose without NaN ({int(nan_rows.sum())} NaN rows)")
    utime_f = values["utime"].to_numpy()
    if np.any(utime_f != np.round(utime_f)):
        bad = int(np.argmax(utime_f != np.round(utime_f)))
        raise GroundTruthError(f"{path}: row {rows[bad]}: utime {utime_f[bad]} is not an integer")
    utime = values["utime"].to_numpy().astype(np.int64)
    data = values[list(GROUNDTRUTH_COLUMNS[1:])].to_numpy(dtype=np.float64)
    step = np.diff(utime)
    same = np.flatnonzero(step == 0)
    identical = np.all(data[same] == data[same + 1], axis=1) if same.size else np.array([], bool)
    if same.size and not identical.all():
        k = same[np.argmin(identical)]
        raise GroundTruthError(
            f"{path}: rows {rows[k]} and {rows[k + 1]} give different poses for the same "
            f"utime {utime[k]} (expected one pose per utime)"
        )
    if np.any(step < 0):
        k = int(np.argmax(step < 0))
        raise GroundTruthError(
            f"{path}: row {rows[k + 1]} (utime {utime[k + 1]}) comes before row {rows[k]} "
            f"(utime {utime[k]}); expected utimes in increasing order"
        )
    keep = np.ones(len(utime), dtype=bool)
    keep[same + 1] = False
    return GroundTruth(
        utime=utime[keep],
        xyz=data[keep, :3],
        rpy=data[keep, 3:],
        path=str(path),
        n_nan_rows=int(nan_rows.sum()),
        n_duplicate_rows=int(same.size),
    )


def write_groundtruth(path: str | os.PathLike, utime, xyz_o, rpy_o) -> None:
    """Write poses in NCLT's frame in the download's format (no header), atomically."""
    path = Path(path)
    frame = pd.DataFrame(np.column_stack([xyz_o, rpy_o]), columns=list(GROUNDTRUTH_COLUMNS[1:]))
    frame.insert(0, "utime", np.asarray(utime, dtype=np.int64))
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    frame.to_csv(tmp, header=False, index=False, float_format="%.15g")
    os.replace(tmp, path)


# --------------------------------------------------------------------------- sessions


def groundtruth_candidates(root: Path, date: str) -> list[Path]:
    """Where a session's ground truth may be, in the order searched."""
    name = f"groundtruth_{date}.csv"
    return [root / date / name, root / "ground_truth" / name, root / name]


def find_groundtruth(root: str | os.PathLike, date: str) -> Path:
    root = Path(root)
    candidates = groundtruth_candidates(root, date)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise MissingInputError(
        f"ground truth of session {date} not found; looked for: " + ", ".join(str(c) for c in candidates)
    )


@dataclass
class Scan:
    """One scan of a session with its interpolated world pose."""

    session: str
    utime: int
    path: Path
    xyz_w: np.ndarray  # (3,) body position in W
    rpy_w: np.ndarray  # (3,) roll, pitch, yaw of the body's z-up twin in W

    def read(self) -> ScanPoints:
        return read_scan(self.path)

    def body_to_world(self) -> np.ndarray:
        """4x4 body -> W transform at scan time."""
        return frames.body_to_world_matrix(self.xyz_w, self.rpy_w)

    def points_world(self, points: ScanPoints | None = None) -> np.ndarray:
        """(N, 3) float64 points in W (decodes the file unless `points` is given)."""
        points = self.read() if points is None else points
        return frames.body_to_world(points.xyz, self.xyz_w, self.rpy_w)

    @property
    def sensor_world(self) -> np.ndarray:
        """(3,) position of the sensor (the laser cones' apex) in W."""
        return frames.body_to_world(sensor.SENSOR_ORIGIN_BODY[None], self.xyz_w, self.rpy_w)[0]


@dataclass
class NCLTSession:
    """An NCLT session folder: scans sorted by utime, each with its interpolated pose.

    Only the scan list and poses live in memory; points are decoded on access, so
    iterating over a session streams it. Files that cannot be used are counted in
    `skipped` (reason -> count) rather than silently ignored.
    """

    root: Path
    date: str
    groundtruth_path: Path | None = None
    utimes: np.ndarray = field(init=False, repr=False)
    xyz_w: np.ndarray = field(init=False, repr=False)
    rpy_w: np.ndarray = field(init=False, repr=False)
    skipped: dict[str, int] = field(init=False, default_factory=dict)
    skipped_examples: dict[str, list[str]] = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.root = Path(self.root)
        self.scan_dir = self.root / self.date / "velodyne_sync"
        if not self.scan_dir.is_dir():
            raise MissingInputError(f"session {self.date}: no velodyne_sync folder; looked for {self.scan_dir}")
        if self.groundtruth_path is None:
            self.groundtruth_path = find_groundtruth(self.root, self.date)
        self.groundtruth = read_groundtruth(self.groundtruth_path)
        utimes = self._list_scans()
        inside, self.xyz_w, self.rpy_w = self.groundtruth.interpolate(utimes)
        self._skip("outside ground-truth time span", utimes[~inside].astype(str).tolist())
        self.utimes = utimes[inside]
        if self.groundtruth.n_nan_rows:
            self.skipped["ground-truth rows with NaN"] = self.groundtruth.n_nan_rows
        if self.groundtruth.n_duplicate_rows:
            self.skipped["duplicate ground-truth rows"] = self.groundtruth.n_duplicate_rows

    def _skip(self, reason: str, names: list[str]) -> None:
        if names:
            self.skipped[reason] = self.skipped.get(reason, 0) + len(names)
            self.skipped_examples.setdefault(reason, []).extend(names[:5])

    def _list_scans(self) -> np.ndarray:
        utimes, bad_names = [], []
        with os.scandir(self.scan_dir) as entries:
            for entry in entries:
                if entry.name.startswith(".") or not entry.is_file():
                    continue  # temporary files of an interrupted writer, folders
                stem, ext = os.path.splitext(entry.name)
                if ext == ".bin" and stem.isdigit():
                    utimes.append(int(stem))
                else:
                    bad_names.append(entry.name)
        self._skip("file name is not <utime>.bin", sorted(bad_names))
        return np.array(sorted(utimes), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.utimes)

    def scan_path(self, i: int) -> Path:
        return self.scan_dir / f"{self.utimes[i]}.bin"

    def __getitem__(self, i: int) -> Scan:
        if not -len(self) <= i < len(self):
            raise IndexError(f"scan index {i} out of range for session {self.date} ({len(self)} scans)")
        i = i % len(self)
        return Scan(self.date, int(self.utimes[i]), self.scan_path(i), self.xyz_w[i], self.rpy_w[i])

    def __iter__(self) -> Iterator[Scan]:
        for i in range(len(self)):
            yield self[i]

    def poses(self) -> pd.DataFrame:
        """One row per usable scan: utime, path and the pose in W (no points decoded)."""
        return pd.DataFrame(
            {
                "utime": self.utimes,
                "path": [str(self.scan_dir / f"{u}.bin") for u in self.utimes],
                "x": self.xyz_w[:, 0],
                "y": self.xyz_w[:, 1],
                "z": self.xyz_w[:, 2],
                "roll": self.rpy_w[:, 0],
                "pitch": self.rpy_w[:, 1],
                "yaw": self.rpy_w[:, 2],
            }
        )


def discover_sessions(root: str | os.PathLike) -> list[str]:
    """Dates of the session folders under `root` that hold a velodyne_sync folder."""
    root = Path(root)
    if not root.is_dir():
        raise MissingInputError(f"NCLT root {root} does not exist")
    return sorted(p.name for p in root.iterdir() if (p / "velodyne_sync").is_dir())
