"""Stage 03_track: tracks of each session's poles -> common landmarks -> per-scan observations.

Reads `01_decode/scans.parquet` and `02_detect/detections.parquet`; writes `03_track/`
tracks.parquet, landmarks.parquet, observations.parquet, track_detections.parquet and, on
the twin, scores.csv (schemas in `spl/track/stage.py`). The implementation is imported on
first use: `spl.config` imports `spl.track.config`, and the stage needs `spl.config`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

STAGE = "03_track"

if TYPE_CHECKING:
    import pandas as pd

    from spl.artifacts import Run, StageResult
    from spl.config import Config


def run(config: Config, run: Run, force: bool = False, progress: bool | None = None) -> StageResult:
    """Track poles, match landmarks across the sessions and extract every scan's observations."""
    from spl.track import stage

    return stage.run(config, run, force=force, progress=progress)


def load_tracks(run: Run) -> pd.DataFrame:
    """03_track/tracks.parquet of a run."""
    from spl.track import stage

    return stage.load_tracks(run)


def load_landmarks(run: Run) -> pd.DataFrame:
    """03_track/landmarks.parquet of a run."""
    from spl.track import stage

    return stage.load_landmarks(run)


def load_observations(run: Run) -> pd.DataFrame:
    """03_track/observations.parquet of a run."""
    from spl.track import stage

    return stage.load_observations(run)


def load_track_detections(run: Run) -> pd.DataFrame:
    """03_track/track_detections.parquet of a run: each detection's track (-1: none)."""
    from spl.track import stage

    return stage.load_track_detections(run)


def load_scores(run: Run) -> pd.DataFrame | None:
    """03_track/scores.csv of a run (twin only); None where there is none."""
    from spl.track import stage

    return stage.load_scores(run)


__all__ = ["STAGE", "load_landmarks", "load_observations", "load_scores", "load_track_detections", "load_tracks", "run"]
