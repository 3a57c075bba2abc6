"""Stage 04_pole_image: one 80 x 360 Pole-Image per observation (Xie & Tanaka, arXiv 2510.17237).

Reads `03_track/observations.parquet` and `01_decode/scans.parquet`; writes
`04_pole_image/images.npy` (uint8, N x rows x cols, memory-mapped, row i = observation i)
and `04_pole_image/image_stats.parquet` (obs_id, occupied_cells, points_used, ground_z).
The pure image builders live in `spl.pole_image.imaging` (geometry, encodings and the
choices the source leaves open), the stage in `spl.pole_image.stage` (ground level, pool,
streaming writer). The stage is imported on first use: `spl.config` imports
`spl.pole_image.config`, and the stage needs `spl.config`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from spl.pole_image.imaging import PoleImageBatch, encode, lowest_points, neighbours, pole_images

STAGE = "04_pole_image"

__all__ = ["STAGE", "run", "load_images", "load_stats", "pole_images", "lowest_points", "neighbours",
           "encode", "PoleImageBatch"]

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

    from spl.artifacts import Run, StageResult
    from spl.config import Config


def run(config: Config, run: Run, force: bool = False, progress: bool | None = None) -> StageResult:
    """Image every observation of 03_track into images.npy and image_stats.parquet."""
    from spl.pole_image import stage

    return stage.run(config, run, force=force, progress=progress)


def load_images(run: Run) -> np.ndarray:
    """04_pole_image/images.npy of a run, memory-mapped read-only (never loaded whole)."""
    from spl.pole_image import stage

    return stage.load_images(run)


def load_stats(run: Run) -> pd.DataFrame:
    """04_pole_image/image_stats.parquet of a run (row i = observation i)."""
    from spl.pole_image import stage

    return stage.load_stats(run)
