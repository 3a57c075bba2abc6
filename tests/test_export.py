"""`spl export` + `spl score`: the benchmark folder describes itself, holds each observation's cut
as 04 imaged it, and a ranking scored against it gives 06's own numbers to the last digit."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from spl import stages
from spl.app.cli import main
from spl.app.export import export
from spl.app.score import score
from spl.config import load_config
from spl.descriptors.points import PointTask, pole_frame_clouds
from spl.descriptors.raw import raw_embeddings
from spl.errors import InputFormatError, SplError
from spl.poles.scan_images import scan_points_world
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import run_stage
from tests.predictions import long_predictions


@pytest.fixture(scope="module")
def evaluated(small_twin, tmp_path_factory) -> Run:
    """01-06 on the small twin: `raw` (no training) and `fourier` scored, three draws."""
    out = tmp_path_factory.mktemp("export_run")
    config = load_config(
        "quick",
        overrides={
            "data.root": str(small_twin),
            "output_root": str(out),
            "twin.max_scans": 80,
            "train.methods": ["raw"],
            "evaluate.baselines": ["fourier"],
            "evaluate.n_seeds": 3,
            "evaluate.bootstrap": 200,
        },
    )
    run = Run.create(config)
    for stage in (stages.DECODE, stages.DETECT, stages.TRACK, stages.POLE_IMAGE, stages.TRAIN, stages.EVALUATE):
        run_stage(stage, run, progress=False, figures=False)
    return run


def _cosine_predictions(bench, method: str) -> pd.DataFrame:
    """`raw`'s similarities for every (draw, query, entry), as an outside tool would write them."""
    images = np.load(bench / "images.npy", mmap_mode="r")
    return long_predictions(bench, lambda rows: raw_embeddings(images, rows), method)


def test_the_export_holds_every_observation_its_cut_and_a_datasheet(evaluated, tmp_path):
    bench = export(evaluated.dir, tmp_path / "bench")
    obs = pd.read_parquet(bench / "observations.parquet")
    assert len(obs) == len(catalog.observations(evaluated)) and (obs["row"] == np.arange(len(obs))).all()
    assert set(obs["group"]) <= {"seen", "unseen", "validation", "too_few_views", "none"}
    np.testing.assert_array_equal(np.load(bench / "images.npy", mmap_mode="r"), catalog.images(evaluated))
    points, offsets = np.load(bench / "points.npy"), np.load(bench / "points_offsets.npy")
    robots = np.load(bench / "points_robot.npy")
    assert offsets[-1] == len(points) and (np.diff(offsets) == obs["points_used"].to_numpy()).all()
    # a few rows' blocks against their scans' cuts, computed here
    config, scans = evaluated.config, catalog.scans(evaluated)
    for row in np.random.default_rng(0).choice(len(obs), 5, replace=False):
        o = obs.iloc[row]
        scan = scans[(scans["session"] == o["session"]) & (scans["utime"] == o["utime"])].iloc[0]
        pose = scan[["x", "y", "z", "roll", "pitch", "yaw"]].to_numpy(np.float64)
        task = PointTask(
            scan["path"],
            pose,
            np.array([[o["x"], o["y"]]]),
            np.array([o["ground_z"]]),
            config.image.radius,
            config.image.below_ground,
            config.robot.min_return_range,
            (),
        )
        clouds, robot = pole_frame_clouds(scan_points_world(task.path, pose, task.min_return_range), task)
        np.testing.assert_array_equal(points[offsets[row] : offsets[row + 1]], clouds[0].astype(np.float32))
        np.testing.assert_array_equal(robots[row], robot[0].astype(np.float32))
    schema, record = json.loads((bench / "schema.json").read_text()), json.loads((bench / "protocol.json").read_text())
    assert set(schema["files"]) <= {p.name for p in bench.iterdir()}
    assert record["reference_methods"] == ["raw", "fourier"] and record["draws"] == 3
    sheet = (bench / "README.md").read_text()
    assert "NCLT twin" in sheet and f"observations: {len(obs)}" in sheet and "CC BY-NC-SA 4.0" in sheet
    assert not list(tmp_path.glob(".bench.tmp-*"))


def test_a_ranking_made_elsewhere_scores_as_06_scored_it(evaluated, tmp_path):
    bench = export(evaluated.dir, tmp_path / "bench", points=False)
    predictions = tmp_path / "mine.parquet"
    _cosine_predictions(bench, "mine").to_parquet(predictions)
    assert main(["score", str(bench), str(predictions)]) == 0
    ours = {
        name: pd.read_csv(tmp_path / "mine_scores" / f"{name}.csv") for name in ("recall_overall", "recall_by_range")
    }
    theirs = catalog.recall_tables(evaluated)
    for name, table in ours.items():
        raw = theirs[name][theirs[name]["method"] == "raw"].reset_index(drop=True)
        assert len(raw) and len(table) == len(raw)
        pd.testing.assert_frame_equal(table.drop(columns="method"), raw.drop(columns="method"), check_exact=True)
    paired = pd.read_csv(tmp_path / "mine_scores" / "recall_paired.csv")
    against_raw = paired[paired["method_b"] == "raw"]
    held = against_raw.dropna(subset=["diff_R@1"])  # a range bin without queries has no difference
    assert len(held) and (held["diff_R@1"] == 0).all() and (held["mcnemar_b"] == 0).all()
    assert set(paired["method_b"]) == {"raw", "fourier"} and set(paired["method_a"]) == {"mine"}


def test_what_score_and_export_refuse(evaluated, tmp_path):
    bench = export(evaluated.dir, tmp_path / "bench", points=False)
    good = _cosine_predictions(bench, "mine")
    cases = {
        "missing": (good.iloc[1:], r"is missing \(1 pairs missing in all\)"),
        "twice": (pd.concat([good, good.iloc[:1]]), r"given 2 times"),
        "unknown": (good.assign(entry_obs_id=good["entry_obs_id"].where(good.index != 0, -5)), "is not a query and"),
        "clash": (good.assign(method="raw"), r"\['raw'\] are the study's own names"),
        "nan": (good.assign(similarity=good["similarity"].where(good.index != 3, np.nan)), "row 3: similarity nan"),
        "columns": (good.drop(columns="entry_obs_id"), "missing column"),
    }
    for name, (frame, message) in cases.items():
        path = tmp_path / f"{name}.parquet"
        frame.to_parquet(path)
        with pytest.raises(InputFormatError, match=message):
            score(bench, path)
    with pytest.raises(InputFormatError, match="not an `spl export` folder"):
        score(tmp_path, tmp_path / "missing.parquet")
    with pytest.raises(SplError, match="exists and is not empty"):
        export(evaluated.dir, bench)


def test_a_failed_export_leaves_no_folder(evaluated, tmp_path, monkeypatch):
    from spl.app import export as export_module

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(export_module, "_write_points", broken)
    with pytest.raises(OSError, match="disk full"):
        export(evaluated.dir, tmp_path / "bench")
    assert list(tmp_path.iterdir()) == []
