"""The study's stages, declared once: what each reads, computes from, writes and shows.

Everything that needs the list of stages reads it from here: the CLI (one verb per stage),
`spl reproduce` (one notebook per stage, in order), the cache keys (sections and the stages
whose outputs' digests enter a stage's key), the report (key figures) and every stage that
reads an upstream file (`Run.input(stages.TRACK, "observations.parquet")`). A new stage is
one entry here plus its module; see docs/architecture.md.

A stage's `module` provides `compute(ctx) -> StageOutput` and may provide
`input_fingerprint(config) -> dict` (inputs outside the run folder, e.g. the sessions' files);
its `figures` module provides `write(ctx)`, which writes every figure declared below into
`<stage>/figures/`. A stage's code (what recomputes it when it changes) is not listed here:
it is its module and every `spl` module it imports, transitively (`spl.runs.pipeline.stage_sources`),
less figures modules and this registry. This module imports nothing heavy: it only names modules.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Figure:
    """A figure a stage writes into its `figures/` folder.

    `requires` says when the figure exists: "" always; "twin" when the sessions are the twin's;
    "file:<name>" when the stage wrote that output; "method:<m>" when the stage scored
    method m (its counts' `methods`).
    `key` figures are embedded in the report's summary.
    """

    file: str
    caption: str
    key: bool = False
    requires: str = ""


@dataclass(frozen=True)
class Stage:
    name: str  # the run folder's sub-folder, e.g. "02_detect"
    verb: str  # `spl <verb>`
    summary: str
    module: str  # compute(ctx) [+ input_fingerprint(config)]
    figures_module: str  # write(ctx)
    sections: tuple[str, ...]  # configuration sections in the cache key
    reads: tuple[str, ...] = ()  # every stage whose files it reads (their outputs' digests enter its key)
    writes: tuple[str, ...] = ()  # files every run writes (relative to the stage folder)
    figures: tuple[Figure, ...] = ()
    seeded: bool = False  # the seed is part of the cache key
    extra: dict[str, str] = field(default_factory=dict)  # optional outputs: file -> when it exists
    method_files: tuple[str, ...] = ()  # files written per method (and seed): `<method>[/seed<k>]/<file>`
    #: outputs no later stage reads (reports and notebooks do): recorded and checked as any output,
    #: but left out of the digests later stages key on, so a diagnostic's change recomputes nothing after it
    diagnostics: tuple[str, ...] = ()

    @property
    def notebook(self) -> str:
        return f"{self.name}.ipynb"

    @property
    def key_figures(self) -> tuple[Figure, ...]:
        return tuple(f for f in self.figures if f.key)


DECODE = Stage(
    name="01_decode",
    verb="decode",
    summary="scans and their interpolated world poses; unreadable scans skipped and counted",
    module="spl.stages.scans.stage",
    figures_module="spl.stages.scans.figures",
    sections=("decode",),
    writes=("scans.parquet", "sessions.csv"),
    figures=(
        Figure("trajectories.png", "Trajectories", key=True),
        Figure("scan_birdseye.png", "One scan of the training session from above"),
        Figure("twin_map.png", "The NCLT twin: poles by type, buildings, trees and routes", requires="twin"),
        Figure("real_vs_twin.png", "The real NCLT scan beside a twin scan", requires="twin"),
        Figure("real_vs_sessions.png", "Every twin session against the real NCLT scan", requires="twin"),
        Figure(
            "fidelity_per_laser.png",
            "Returns per firing of every laser: each twin session against the real NCLT scan",
            requires="file:fidelity_per_laser.csv",
        ),
    ),
    extra={
        "fidelity.csv": "the sessions are the twin's",
        "fidelity_per_laser.csv": "the sessions are the twin's",
    },
    diagnostics=("fidelity.csv", "fidelity_per_laser.csv"),
)

DETECT = Stage(
    name="02_detect",
    verb="detect",
    summary="poles in local maps, scored against the reference pole map",
    module="spl.stages.detect.stage",
    figures_module="spl.stages.detect.figures",
    sections=("detect", "robot"),
    reads=(DECODE.name,),
    writes=("detections.parquet",),
    extra={
        **{
            f"score_{t}.parquet": "a reference pole map exists"
            for t in ("summary", "by_type", "by_range", "matches", "merged", "reference", "local_maps")
        },
        "polex_vs_real.csv": "a session has real Polex output shipped (2012-01-15)",
    },
    figures=(
        Figure(
            "scored_map.png", "Detections against the reference map", key=True, requires="file:score_summary.parquet"
        ),
        Figure("polex_vs_real.png", "Detections against real Polex output", requires="file:polex_vs_real.csv"),
        Figure("centre_errors.png", "Merged-map centre errors by pole type", requires="file:score_summary.parquet"),
        Figure("pole_close_up.png", "A thin pole at mid range, up close", requires="file:score_summary.parquet"),
    ),
)

TRACK = Stage(
    name="03_track",
    verb="track",
    summary="range-gated tracks, landmarks matched in the test sessions, SPL observations",
    module="spl.stages.track.stage",
    figures_module="spl.stages.track.figures",
    sections=("track", "detect", "robot"),
    reads=(DECODE.name, DETECT.name),
    writes=(
        "tracks.parquet",
        "landmarks.parquet",
        "landmark_matches.parquet",
        "observations.parquet",
        "track_detections.parquet",
    ),
    extra={"scores.csv": "the sessions are the twin's (true poles known)"},
    figures=(
        Figure("landmark_map.png", "Landmarks and the tracks of every session", key=True),
        Figure("observations_per_landmark.png", "Observations per landmark"),
        Figure("points_against_range.png", "Points on the pole against range"),
        Figure("spl_by_range.png", "SPL observations by range bin"),
        Figure("landmark_track.png", "One landmark's track in every session"),
    ),
)

POLE_IMAGE = Stage(
    name="04_pole_image",
    verb="image",
    summary="one 80 x 360 Pole-Image per observation (streamed into images.npy)",
    module="spl.stages.pole_image.stage",
    figures_module="spl.stages.pole_image.figures",
    sections=("image", "robot"),
    reads=(DECODE.name, TRACK.name),
    writes=("images.npy", "image_stats.parquet"),
    figures=(
        Figure("gallery.png", "Pole-Images of one landmark, close to far", key=True),
        Figure("landmark_two_sessions.png", "The same landmark in every session"),
        Figure("mean_image_by_range.png", "Mean Pole-Image per range bin"),
        Figure("empty_rate_by_range.png", "Empty images and occupied cells by range"),
    ),
)

TRAIN = Stage(
    name="05_train",
    verb="train",
    summary="SL and CL encoders (+ random, raw baselines), embeddings",
    module="spl.stages.train.stage",
    figures_module="spl.stages.train.figures",
    sections=("train",),
    reads=(TRACK.name, POLE_IMAGE.name),
    writes=("split.parquet",),
    method_files=("model.pt", "history.csv", "embeddings.npy", "method.json"),
    figures=(
        Figure(
            "learning_curves.png",
            "Validation Recall@1 against epochs (every method and seed; chosen epochs marked)",
            key=True,
        ),
        Figure("training_curves.png", "Training loss and accuracy per epoch"),
        Figure("tsne.png", "Test-session embeddings of a few landmarks (t-SNE)"),
    ),
    seeded=True,
)

EVALUATE = Stage(
    name="06_range_analysis",
    verb="evaluate",
    summary="the paper's database/query protocol: Recall@K overall and by range",
    module="spl.stages.evaluate.stage",
    figures_module="spl.stages.evaluate.figures",
    sections=("evaluate", "train"),
    reads=(DECODE.name, TRACK.name, POLE_IMAGE.name, TRAIN.name),  # 01: the scans fpfh describes
    writes=(
        "database.parquet",
        "queries.parquet",
        "ranks.parquet",
        "recall_overall.csv",
        "recall_by_range.csv",
        "recall_curve.csv",
        "recall_paired.csv",
        "recall_sets.csv",
        "recall_grid.csv",
        "recall_sessions.csv",
    ),
    extra={
        "recall_grid_paired.csv": "both CL and SL were evaluated",
        "recall_all_queries.csv": "the `all` query set is evaluated",
        "recall_all_queries_paired.csv": "the `all` query set is evaluated with both CL and SL",
    },
    figures=(
        Figure(
            "recall_paired.png",
            "CL - SL: paired difference of Recall@1 with its interval",
            key=True,
            requires="method:cl",
        ),
        Figure("recall_by_range.png", "Recall@1 by query range", key=True),
        Figure("recall_grid.png", "Robustness breakdown: Recall@1 by range and point count (CL - SL paired)"),
        Figure("recall_breakdown_curves.png", "Recall@1 against range and against point count"),
        Figure("recall_curves.png", "Recall@K curves", key=True),
        Figure(
            "query_ranges.png", "Where the SPL queries lie, beside the paper's 359 (40 within 5 m, 153 in (5, 10] m)"
        ),
        Figure("season_matrix.png", "Recall@1 per test session and method, and CL - SL per session", key=True),
        Figure("retrieval_examples_cl.png", "CL: queries and their top-5 retrievals", key=True, requires="method:cl"),
        Figure("retrieval_examples_sl.png", "SL: queries and their top-5 retrievals", requires="method:sl"),
    ),
    seeded=True,
)

RANGE_SWEEP = Stage(
    name="07_range_sweep",
    verb="sweep",
    summary="the twin's landmarks observed again from chosen distances: recall against distance, effective range",
    module="spl.stages.sweep.stage",
    figures_module="spl.stages.sweep.figures",
    sections=("sweep", "image", "track", "detect", "robot", "evaluate", "train", "twin"),
    reads=(TRACK.name, POLE_IMAGE.name, TRAIN.name, EVALUATE.name),
    writes=(
        "observations.parquet",
        "images.npy",
        "ranks.parquet",
        "recall_by_distance.csv",
        "points_by_distance.csv",
        "effective_range.csv",
        "occluded.parquet",
        "occluded_images.npy",
        "occluded_ranks.parquet",
        "occluded_placement.csv",
        "recall_by_points.csv",
    ),
    extra={
        "paired_by_distance.csv": "both CL and SL were evaluated",
        "paired_by_points.csv": "both CL and SL were evaluated",
    },
    figures=(
        Figure(
            "recall_by_distance.png",
            "Range sweep: Recall@1 and @5 against distance, the same landmarks from chosen distances",
            key=True,
            requires="twin",
        ),
        Figure("points_by_distance.png", "Range sweep: points per observation against distance", requires="twin"),
        Figure("sweep_gallery.png", "Range sweep: one landmark's Pole-Images from every distance", requires="twin"),
        Figure(
            "paired_by_points.png",
            "Range sweep: CL - SL Recall@1 per distance and points on the pole (occluders make near poles sparse)",
            key=True,
            requires="file:paired_by_points.csv",
        ),
    ),
    seeded=True,
)

LOCALIZE = Stage(
    name="08_localize",
    verb="localize",
    summary="global localization from the poles in view: each method's candidates, RANSAC poses, success rates",
    module="spl.stages.localize.stage",
    figures_module="spl.stages.localize.figures",
    sections=("localize", "evaluate", "train", "track"),
    reads=(DECODE.name, TRACK.name, POLE_IMAGE.name, TRAIN.name, EVALUATE.name),
    writes=(
        "places.parquet",
        "localize_summary.csv",
        "localize_breakdown.csv",
        "localize_paired.csv",
        "localize_confidence.csv",
        "localize_wrong_fix.csv",
        "localize_first_fix.csv",
        "localize_versus_geometry.csv",
    ),
    figures=(
        Figure(
            "success_by_poles.png",
            "Localization: success (1 m, 5 deg) against the poles in view, every method and the geometry baseline",
            key=True,
        ),
        Figure("success_breakdown.png", "Localization: success against SPL share, range and poles retrieved"),
        Figure("localize_paired.png", "Localization: paired differences of success with their intervals"),
        Figure("fix_errors.png", "Localization: position error of the fixes (cumulative)"),
        Figure(
            "localize_confidence.png",
            "Localization: success against wrong fixes as a fix is accepted only above a confidence margin",
        ),
        Figure(
            "localize_vs_geometry.png",
            "Localization: each descriptor less pole geometry alone, by what makes geometry ambiguous",
        ),
    ),
    seeded=True,
)

#: In the order they run.
STAGES: tuple[Stage, ...] = (DECODE, DETECT, TRACK, POLE_IMAGE, TRAIN, EVALUATE, RANGE_SWEEP, LOCALIZE)
BY_NAME = {s.name: s for s in STAGES}
BY_VERB = {s.verb: s for s in STAGES}


def upstream(stage: Stage | str) -> tuple[Stage, ...]:
    """The stages `stage` needs, itself included, in run order: what it reads and, recursively,
    what those read (08_localize needs 01-06, not 07's sweep)."""
    wanted, todo = set(), [get(stage)]
    while todo:
        current = todo.pop()
        if current.name not in wanted:
            wanted.add(current.name)
            todo += [BY_NAME[name] for name in current.reads]
    return tuple(s for s in STAGES if s.name in wanted)


def get(stage: Stage | str) -> Stage:
    """A stage by its object, name ("02_detect") or verb ("detect")."""
    if isinstance(stage, Stage):
        return stage
    found = BY_NAME.get(stage) or BY_VERB.get(stage)
    if found is None:
        raise KeyError(f"unknown stage '{stage}' (known: {', '.join(BY_NAME)})")
    return found
