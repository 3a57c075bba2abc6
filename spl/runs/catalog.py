"""One catalogue of the study's data: every artifact a stage reads, by name, from a run.

Paths come from spl/stages/__init__.py (`Run.input` checks the file is declared and exists, and a
missing one names the command that writes it); nothing here builds a path by hand.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.runs.artifacts import Run
from spl.stages import DECODE, DETECT, EVALUATE, LOCALIZE, POLE_IMAGE, RANGE_SWEEP, TRACK, TRAIN


def scans(run: Run) -> pd.DataFrame:
    """01_decode/scans.parquet: one row per scan (session, utime, path, n_points, pose in W)."""
    return pd.read_parquet(run.input(DECODE, "scans.parquet"))


def sessions(run: Run) -> pd.DataFrame:
    """01_decode/sessions.csv: one summary row per session."""
    return pd.read_csv(run.input(DECODE, "sessions.csv"))


def fidelity(run: Run) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """01_decode/fidelity.csv and fidelity_per_laser.csv: the twin against the real scan (None on
    real sessions)."""
    if not run.path(DECODE, "fidelity.csv").exists():
        return None
    return pd.read_csv(run.input(DECODE, "fidelity.csv")), pd.read_csv(run.input(DECODE, "fidelity_per_laser.csv"))


def detections(run: Run) -> pd.DataFrame:
    """02_detect/detections.parquet: one row per pole found in a local map."""
    return pd.read_parquet(run.input(DETECT, "detections.parquet"))


def detection_scores(run: Run) -> dict[str, pd.DataFrame]:
    """02_detect/score_*.parquet by table name ({} where there was no reference map)."""
    names = [name for name in DETECT.extra if name.startswith("score_") and (run.dir / DETECT.name / name).exists()]
    return {
        name.removeprefix("score_").removesuffix(".parquet"): pd.read_parquet(run.path(DETECT, name)) for name in names
    }


def polex_vs_real(run: Run) -> pd.DataFrame | None:
    """02_detect/polex_vs_real.csv (None where no session has real Polex output)."""
    path = run.dir / DETECT.name / "polex_vs_real.csv"
    return pd.read_csv(path) if path.exists() else None


def tracks(run: Run) -> pd.DataFrame:
    return pd.read_parquet(run.input(TRACK, "tracks.parquet"))


def landmarks(run: Run) -> pd.DataFrame:
    return pd.read_parquet(run.input(TRACK, "landmarks.parquet"))


def landmark_matches(run: Run) -> pd.DataFrame:
    """03_track/landmark_matches.parquet: which track of which test session each landmark matched."""
    return pd.read_parquet(run.input(TRACK, "landmark_matches.parquet"))


def observations(run: Run) -> pd.DataFrame:
    """03_track/observations.parquet; row i is image i and embedding i of later stages."""
    return pd.read_parquet(run.input(TRACK, "observations.parquet"))


def track_detections(run: Run) -> pd.DataFrame:
    """03_track/track_detections.parquet: each detection's track (-1: none)."""
    return pd.read_parquet(run.input(TRACK, "track_detections.parquet"))


def track_scores(run: Run) -> pd.DataFrame | None:
    """03_track/scores.csv (twin only); None where the run has none."""
    path = run.path(TRACK, "scores.csv")
    return pd.read_csv(path) if path.exists() else None


def images(run: Run) -> np.ndarray:
    """04_pole_image/images.npy, memory-mapped read-only (never loaded whole)."""
    return np.load(run.input(POLE_IMAGE, "images.npy"), mmap_mode="r")


def image_stats(run: Run) -> pd.DataFrame:
    """04_pole_image/image_stats.parquet (row i = observation i)."""
    return pd.read_parquet(run.input(POLE_IMAGE, "image_stats.parquet"))


def split(run: Run) -> pd.DataFrame:
    """05_train/split.parquet: track_id, role (train, validation, unseen, too_few_views)."""
    return pd.read_parquet(run.input(TRAIN, "split.parquet"))


def embeddings(run: Run, method: str, k: int = 0) -> np.ndarray:
    """05_train/<method>/seed<k>/embeddings.npy, memory-mapped (row i = observation i)."""
    return np.load(run.input(TRAIN, f"{method}/seed{k}/embeddings.npy"), mmap_mode="r")


def has_embeddings(run: Run, method: str, k: int = 0) -> bool:
    return run.path(TRAIN, f"{method}/seed{k}/embeddings.npy").exists()


def history(run: Run, method: str, k: int = 0) -> pd.DataFrame:
    """05_train/<method>/seed<k>/history.csv: one row per epoch (validation scores where scored)."""
    return pd.read_csv(run.input(TRAIN, f"{method}/seed{k}/history.csv"))


def raw_record(run: Run) -> dict:
    """05_train/raw/method.json: what the raw baseline is, and its validation score."""
    import json

    return json.loads(run.input(TRAIN, "raw/method.json").read_text())


def recall_tables(run: Run, session: str | None = None) -> dict[str, pd.DataFrame]:
    """06_range_analysis's recall tables by name (recall_overall, recall_by_range, recall_curve,
    recall_paired, recall_sets, recall_grid): the rows of one test session, None = the first
    (`config.test_sessions[0]`, the one every single-session table and figure shows; the season
    matrix, `session_matrix`, shows them all)."""
    names = ("recall_overall", "recall_by_range", "recall_curve", "recall_paired", "recall_sets", "recall_grid")
    return {name: of_session(_read_table(run.input(EVALUATE, f"{name}.csv")), run, session) for name in names}


def all_query_tables(run: Run, session: str | None = None) -> dict[str, pd.DataFrame] | None:
    """06's recall per landmark subset with any observation as the query (recall_all_queries) and
    its CL - SL paired table (recall_all_queries_paired, empty without both), one test session's
    rows; None where the run did not evaluate the `all` query set."""
    if not run.path(EVALUATE, "recall_all_queries.csv").exists():
        return None
    tables = {
        "recall_all_queries": of_session(_read_table(run.input(EVALUATE, "recall_all_queries.csv")), run, session)
    }
    paired = run.path(EVALUATE, "recall_all_queries_paired.csv")
    tables["recall_all_queries_paired"] = (
        of_session(_read_table(run.input(EVALUATE, "recall_all_queries_paired.csv")), run, session)
        if paired.exists()
        else pd.DataFrame()
    )
    return tables


def of_session(table: pd.DataFrame, run: Run, session: str | None = None) -> pd.DataFrame:
    """The rows of one test session (None = the first) of a table with a `session` column."""
    if table.empty or "session" not in table.columns:
        return table
    session = session or run.config.test_sessions[0]
    return table[table["session"] == session].reset_index(drop=True)


def session_matrix(run: Run) -> pd.DataFrame:
    """06_range_analysis/recall_sessions.csv: Recall@K per (test session, method), CL - SL per session."""
    return _read_table(run.input(EVALUATE, "recall_sessions.csv"))


def _read_table(path) -> pd.DataFrame:
    """A CSV table; one with no rows and no columns (recall_grid.csv without point bands) is empty."""
    try:
        return pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return pd.DataFrame()


def recall_grid_paired(run: Run, session: str | None = None) -> pd.DataFrame | None:
    """06_range_analysis/recall_grid_paired.csv (CL - SL per grid cell) of one test session (None =
    the first), None without both methods."""
    path = run.path(EVALUATE, "recall_grid_paired.csv")
    return of_session(pd.read_csv(path), run, session) if path.exists() else None


def draws(run: Run) -> tuple[pd.DataFrame, pd.DataFrame]:
    """06_range_analysis's (database, queries) of every draw."""
    return (
        pd.read_parquet(run.input(EVALUATE, "database.parquet")),
        pd.read_parquet(run.input(EVALUATE, "queries.parquet")),
    )


def ranks(run: Run) -> pd.DataFrame:
    return pd.read_parquet(run.input(EVALUATE, "ranks.parquet"))


def sweep_observations(run: Run) -> pd.DataFrame:
    """07_range_sweep/observations.parquet (row i = sweep image i)."""
    return pd.read_parquet(run.input(RANGE_SWEEP, "observations.parquet"))


def sweep_images(run: Run) -> np.ndarray:
    """07_range_sweep/images.npy, memory-mapped read-only."""
    return np.load(run.input(RANGE_SWEEP, "images.npy"), mmap_mode="r")


def sweep_tables(run: Run) -> dict[str, pd.DataFrame]:
    """07_range_sweep's tables by name (recall_by_distance, points_by_distance, effective_range,
    occluded_placement, recall_by_points and, with CL and SL, paired_by_distance and
    paired_by_points); an empty frame for a table with no rows (no sweep)."""

    def read(name: str) -> pd.DataFrame:
        try:
            return pd.read_csv(run.input(RANGE_SWEEP, f"{name}.csv"))
        except pd.errors.EmptyDataError:
            return pd.DataFrame()

    names = ["recall_by_distance", "points_by_distance", "effective_range", "occluded_placement", "recall_by_points"]
    names += [n for n in ("paired_by_distance", "paired_by_points") if run.path(RANGE_SWEEP, f"{n}.csv").exists()]
    return {name: read(name) for name in names}


def localize_places(run: Run) -> pd.DataFrame:
    """08_localize/places.parquet: one row per method, training seed, draw and place."""
    return pd.read_parquet(run.input(LOCALIZE, "places.parquet"))


def localize_tables(run: Run) -> dict[str, pd.DataFrame]:
    """08_localize's tables by name: summary, breakdown, paired, wrong_fix, versus_geometry (empty
    frames where a table has no rows)."""

    def read(name: str) -> pd.DataFrame:
        try:
            return pd.read_csv(run.input(LOCALIZE, f"localize_{name}.csv"))
        except pd.errors.EmptyDataError:
            return pd.DataFrame()

    tables = {name: read(name) for name in ("summary", "breakdown", "paired")}
    # the confidence trade-off, absent from runs made before 08 wrote it
    held = run.path(LOCALIZE, "localize_wrong_fix.csv").exists()
    tables["wrong_fix"] = read("wrong_fix") if held else pd.DataFrame()
    held = run.path(LOCALIZE, "localize_versus_geometry.csv").exists()  # likewise
    tables["versus_geometry"] = read("versus_geometry") if held else pd.DataFrame()
    return tables
