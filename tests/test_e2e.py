"""End to end: `spl reproduce` on the quick profile executes every notebook with papermill.

The quick twin is generated once for the module (it is what CI runs the study on); every
stage's artifacts, the executed notebooks with their recorded parameters, the detection
scores on the twin, the pinned digests of the key outputs and a CLI-only run's report are
checked.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import pytest

from spl import stages
from spl.app import reproduce
from spl.app.cli import main
from spl.compute import machine
from spl.config import load_config
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.digests import run_digests, twin_digests
from tests.cross_platform import REFERENCE, check, load_reference, summary
from tests.output_digests import PINNED
from tests.predictions import long_predictions

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    # train.device=cpu: the pinned bytes are the CPU's, and a CUDA build of torch would pick the GPU
    overrides = {"output_root": str(root / "runs"), "data.root": str(root / "twin"), "train.device": "cpu"}
    cfg = load_config("quick", overrides=overrides)
    status = reproduce.reproduce(cfg, report_root=root / "reports")
    return cfg, status


def test_reproduce_runs_every_stage_notebook(study):
    cfg, status = study
    assert status == 0
    for stage in stages.STAGES:
        executed = cfg.run_dir / "notebooks" / stage.notebook
        nb = nbformat.read(executed, as_version=4)
        injected = [c for c in nb.cells if "injected-parameters" in c.metadata.get("tags", [])]
        assert injected and str(cfg.run_dir.resolve()) in injected[0].source  # papermill recorded the run
        errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
        assert not errors, f"{stage.name}: {errors[0]['ename']}: {errors[0]['evalue']}"
        images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
        assert images, f"{stage.name}: the notebook shows no figure"
        # the kernel's own stderr (its start-up warning, forked workers' messages) went to its log,
        # not into `spl reproduce`'s output
        assert "Kernel is running over TCP" in executed.with_suffix(".kernel.log").read_text(), stage.name


def test_run_folder_holds_config_manifest_and_artifacts(study):
    cfg, _ = study
    manifest = json.loads((cfg.run_dir / "manifest.json").read_text())
    assert list(manifest["stages"]) == [s.name for s in stages.STAGES]
    assert manifest["git"]["commit"] is None or len(manifest["git"]["commit"]) == 40
    scans = pd.read_parquet(cfg.run_dir / stages.DECODE.name / "scans.parquet")
    assert set(scans["session"]) == set(cfg.data.sessions)
    assert scans.groupby("session").size().min() >= 100
    for stage in stages.STAGES:
        peak = manifest["stages"][stage.name]["peak_rss_bytes"]
        assert isinstance(peak, int) and 50e6 < peak < 8e9, (stage.name, peak)  # a Python with numpy: > 50 MB
        for figure in manifest["stages"][stage.name]["figures"]:
            assert (cfg.run_dir / stage.name / figure).stat().st_size > 5_000
    assert (Path(cfg.output_root) / "latest").resolve() == cfg.run_dir.resolve()


def _platform_of(run_dir: Path) -> str:
    """The one platform key every stage of the run was computed on."""
    manifest = json.loads((run_dir / "manifest.json").read_text())
    keys = {entry.get("platform_key") for entry in manifest["stages"].values()}
    assert len(keys) == 1 and None not in keys, keys
    return keys.pop()


def _mode_of(run_dir: Path) -> str:
    return json.loads((run_dir / "manifest.json").read_text())["platform"]["mode"]


def test_key_outputs_match_the_pinned_digests(study):
    """A refactor changes no result, and every x86-64-v3 machine computes the same bytes: the suite
    runs in the portable mode (tests/conftest.py), whose one pin every key output must equal byte
    for byte, whatever the CPU (an AVX-512 machine's capped kernels are an AVX2 machine's). A
    native run (SPL_PORTABLE=0, or a CPU below x86-64-v3) is checked against its own platform's
    pin where one was added, else with tolerances (test_a_native_run_agrees_with_the_pin).
    A change meant to alter results re-pins (SPL_UPDATE_DIGESTS=1, see tests/output_digests.py)
    and says why in its commit message; SPL_UPDATE_DIGESTS=add pins a native platform."""
    cfg, _ = study
    digests = {**twin_digests(cfg.data_root, cfg.data.sessions), **run_digests(cfg.run_dir)}
    key, mode = _platform_of(cfg.run_dir), _mode_of(cfg.run_dir)
    update = os.environ.get("SPL_UPDATE_DIGESTS")
    pins = json.loads(PINNED.read_text())
    if update == "1":
        assert mode == "portable", "the reference pin is the portable mode's: SPL_PORTABLE=1"
    if update in ("1", "add"):
        entry = {"platform": machine.summary(machine.fingerprint()), "digests": digests}
        pins = {"reference": key, "platforms": {key: entry}} if update == "1" else pins
        pins["platforms"][key] = entry
        PINNED.write_text(json.dumps(pins, indent=1) + "\n")
        if update == "1":
            REFERENCE.write_text(json.dumps(summary(cfg.run_dir)) + "\n")
    reference = pins["platforms"][pins["reference"]]
    if mode == "portable":
        changed = sorted(k for k in reference["digests"] if digests.get(k) != reference["digests"][k])
        assert not changed, (
            f"under the portable mode, on platform {key} ({machine.summary(machine.fingerprint())}), "
            f"outputs differ from the pin made on {pins['reference']} ({reference['platform']}): {changed}"
        )
        return
    pinned = pins["platforms"].get(key)
    if pinned is None:
        drifted = [k for k in reference["digests"] if digests.get(k) != reference["digests"][k]]
        pytest.skip(
            f"a native run on platform {key} ({machine.summary(machine.fingerprint())}), which has no pin; "
            f"against the portable pin the first output that differs is {drifted[0] if drifted else 'none'} "
            f"({len(drifted)} of {len(reference['digests'])}); the tolerance check covers it"
        )
    changed = sorted(k for k in pinned["digests"] if digests.get(k) != pinned["digests"][k])
    assert not changed, f"outputs changed on platform {key}: {changed}"


@pytest.fixture(scope="module")
def native_run(study, tmp_path_factory) -> Path:
    """The quick study on this machine's own kernels (SPL_PORTABLE=0), in a process of its own on the
    study's twin (whose bytes do not depend on the mode). Where the native kernels are the portable
    ones (an AVX2 machine), the study itself."""
    cfg, _ = study
    env = {**machine.native_environment(), "SPL_PROGRESS": "0"}
    probe = "import spl; from spl.compute import machine; print(machine.current_key())"
    native_key = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
    if native_key.stdout.strip() == _platform_of(cfg.run_dir):
        return cfg.run_dir
    root = tmp_path_factory.mktemp("native")
    command = [sys.executable, "-m", "spl", "reproduce", "--profile", "quick", "--run-id", "native"]
    command += [
        "--set",
        f"output_root={root / 'runs'}",
        "--set",
        f"data.root={cfg.data.root}",
        "--set",
        "train.device=cpu",
    ]
    done = subprocess.run(command, env=env, cwd=root, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    run_dir = root / "runs" / "native"
    assert _mode_of(run_dir) == "native" and _platform_of(run_dir) == native_key.stdout.strip()
    return run_dir


def test_a_native_run_agrees_with_the_pin(native_run):
    """What must hold on every platform in any mode (tests/cross_platform.py): the same detections
    within 1 cm, the same landmarks, observation counts within 1 %, every recall within the
    portable pin's interval."""
    failures = check(summary(native_run), load_reference())
    reference = json.loads(PINNED.read_text())["reference"]
    assert not failures, f"native, against the pin of {reference}: " + "; ".join(failures[:20])


def test_report_is_self_contained_and_has_both_tables(study):
    cfg, _ = study
    index = Path(cfg.output_root).parent / "reports" / cfg.resolved_run_id / "index.html"
    page = index.read_text()
    assert "Table I: Recall@K of SPL queries" in page and "Table II: Recall@K by query range" in page
    assert "paper (NCLT)" in page and "data:image/png;base64," in page
    assert 'src="http' not in page and 'href="http' not in page  # opens from disk
    assert f"key {_platform_of(cfg.run_dir)}" in page  # the platform that computed it
    for stage in stages.STAGES:
        assert (index.parent / f"{stage.name}.html").exists()
    overall = pd.read_csv(cfg.run_dir / stages.EVALUATE.name / "recall_overall.csv")
    assert set(overall["method"]) == {"sl", "cl", "raw", "random", "fourier", "ringkey", "fpfh"}
    assert "Robustness breakdown" in page and 'alt="recall_grid.png"' in page


def test_the_spl_query_set_is_table_one(study):
    """The breakdown's `spl` set is the paper's queries: its recalls are Table I's, to the last digit."""
    cfg, _ = study
    folder = cfg.run_dir / stages.EVALUATE.name
    overall = pd.read_csv(folder / "recall_overall.csv")
    table_one = overall[(overall["database"] == 0) & (overall["landmarks"] == "all")].set_index("method")
    sets = pd.read_csv(folder / "recall_sets.csv")
    spl = sets[sets["query_set"] == "spl"].set_index("method")
    for column in ("n_query", "R@1", "R@5", "R@10", "R@1_ci_low", "R@1_ci_high"):
        pd.testing.assert_series_equal(spl[column], table_one[column], check_names=False)
    for name, frame in sets.groupby("query_set"):
        assert (frame["n_query"] > 0).all(), name


def test_executed_notebooks_carry_no_noise(study):
    """What a reader does not need: Open3D's banner, PosixPath reprs, kernel warnings."""
    cfg, _ = study
    for stage in stages.STAGES:
        nb = nbformat.read(cfg.run_dir / "notebooks" / stage.notebook, as_version=4)
        text = "\n".join(
            o.get("text", "") if isinstance(o.get("text", ""), str) else "".join(o["text"])
            for c in nb.cells
            for o in c.get("outputs", [])
        )
        text += "\n".join(str(o.get("data", {}).get("text/plain", "")) for c in nb.cells for o in c.get("outputs", []))
        for noise in ("WebVisualizer", "PosixPath(", "Traceback"):
            assert noise not in text, f"{stage.notebook}: {noise}"


def test_detection_on_the_quick_twin(study):
    """A regression floor for the extractor on the twin (merged map, 1 m): see 02_detect."""
    cfg, _ = study
    summary = pd.read_parquet(cfg.run_dir / stages.DETECT.name / "score_summary.parquet")
    at_1m = summary[summary["match_radius"] == 1.0]
    assert len(at_1m) == 2
    assert (at_1m["recall"] >= 0.85).all(), at_1m
    assert (at_1m["precision"] >= 0.85).all(), at_1m
    matches = pd.read_parquet(cfg.run_dir / stages.DETECT.name / "score_matches.parquet")
    assert matches["centre_error"].median() <= 0.08


def test_a_cli_only_run_reports_every_key_figure(study, capsys):
    """`spl decode` ... `spl localize`, then `spl report`, without a notebook: the same figures.

    The run is the study's outputs hard-linked into another run folder with every figure, figure
    record and notebook removed (what the notebooks computed is the stages' same function): every
    stage command reuses what the notebooks' kernels computed (its key is the same in this process:
    a second run recomputes nothing) and draws its figures itself."""
    cfg, _ = study
    run_dir = Path(cfg.output_root) / "cli"
    shutil.copytree(cfg.run_dir, run_dir, copy_function=os.link)
    for folder in [*run_dir.glob("*/figures"), run_dir / "notebooks"]:
        shutil.rmtree(folder)
    flags = [
        "--profile",
        "quick",
        "--run-id",
        "cli",
        "--set",
        f"output_root={cfg.output_root}",
        "--set",
        f"data.root={cfg.data.root}",
        "--set",
        "train.device=cpu",
    ]
    for stage in stages.STAGES:
        assert main([stage.verb, *flags]) == 0, capsys.readouterr().err
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert all(manifest["stages"][s.name]["reused"] for s in stages.STAGES)
    reports = Path(cfg.output_root).parent / "cli-reports"
    assert main(["report", str(run_dir), "--out", str(reports)]) == 0
    page = (reports / "cli" / "index.html").read_text()
    for stage in stages.STAGES:
        for figure in stage.key_figures:
            if figure.requires == "":
                assert f'alt="{figure.file}"' in page, figure.file
    assert 'alt="scored_map.png"' in page and 'alt="retrieval_examples_cl.png"' in page
    shutil.rmtree(run_dir / stages.DETECT.name / "figures")  # a key figure the report needs, gone
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert "figures/scored_map.png" in manifest["stages"][stages.DETECT.name]["figures"]
    assert main(["report", str(run_dir), "--out", str(reports)]) == 2
    assert "scored_map.png is missing" in capsys.readouterr().err


@pytest.mark.parametrize("pooled", [False, True], ids=["in-process", "pooled"])
def test_the_range_sweep_is_reproducible_byte_for_byte(study, tmp_path, monkeypatch, pooled):
    """The sweep computed again (same run, same seed) into another folder writes the same bytes,
    with BLAS and torch at other thread counts than the notebook's kernel had, and either
    in-process (workers=1) or with its casting and its ranking in spawned workers and in chunks of
    queries (the quick run itself is too small for either pool): results depend on none of it (`pipeline.compute`
    fixes the thread counts; ringkey's near-ties once flipped with them)."""
    import dataclasses

    import torch
    from threadpoolctl import threadpool_limits

    from spl.runs.artifacts import Run
    from spl.runs.pipeline import StageContext, compute
    from spl.stages.sweep import casting, retrieval

    cfg, _ = study
    assert cfg.workers == 2
    observations = pd.read_parquet(cfg.run_dir / stages.RANGE_SWEEP.name / "observations.parquet")
    assert len(observations) // 2 < casting.POOL_MIN_POSITIONS and len(observations) < retrieval.POOL_MIN_QUERIES
    if pooled:
        monkeypatch.setattr(casting, "POOL_MIN_POSITIONS", 1)
        monkeypatch.setattr(casting, "CHUNK", 5)  # several tasks per worker, a short last one
        monkeypatch.setattr(retrieval, "POOL_MIN_QUERIES", 1)
        monkeypatch.setattr(retrieval, "QUERY_CHUNK", 128)  # several tasks per method and seed: the rows
        # come back in draw order whatever the chunks

    class Elsewhere(StageContext):
        def output(self, name: str) -> Path:
            return tmp_path / name

    run = Run.open(cfg.run_dir)
    run = Run(dataclasses.replace(run.config, workers=2 if pooled else 1), run.dir)
    # the kernel had one thread per core: another count here, whatever the machine's cores
    other = 3 if (os.cpu_count() or 1) < 3 else 1
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(other)
    try:
        with threadpool_limits(other, user_api="blas"):
            out = compute(Elsewhere(stages.RANGE_SWEEP, run, progress=False))
    finally:
        torch.set_num_threads(torch_threads)
    assert out.counts["positions"] > 0 and out.counts["landmarks"] == cfg.sweep.max_landmarks
    first = cfg.run_dir / stages.RANGE_SWEEP.name
    for name in [*stages.RANGE_SWEEP.writes, *out.outputs]:
        assert (tmp_path / name).read_bytes() == (first / name).read_bytes(), name


def test_a_sweep_ranking_task_describes_only_the_answered_queries(study, monkeypatch):
    """A missed detection ranks last whatever its descriptor, so none is described; the ranks are the run's."""
    from spl.stages.sweep import retrieval

    cfg, _ = study
    run = Run.open(cfg.run_dir)
    sweep = cfg.run_dir / stages.RANGE_SWEEP.name
    observations = pd.read_parquet(sweep / "observations.parquet")
    database = catalog.draws(run)[0]
    database = database[database["database"] == cfg.evaluate.database_size]
    groups = protocol.landmark_groups(catalog.landmarks(run), catalog.split(run), cfg.unseen_session)
    observations = observations.assign(landmarks=observations["landmark_id"].map(groups))
    described = []
    real = retrieval.descriptor

    def counting(*args):
        made = real(*args)
        describe = made.describe
        made.describe = lambda images: (described.append(len(images)), describe(images))[1]
        return made

    monkeypatch.setattr(retrieval, "descriptor", counting)
    shared = retrieval.RankInputs(run, observations, database, sweep / "images.npy")
    frames = retrieval.rank_task(retrieval.RankTask(shared, "fourier", -1, 0, 0, len(observations)))
    answered = observations["detected"] | (observations["variant"] == "true")
    assert described == [int(answered.sum())] and answered.sum() < len(observations)
    ranks = pd.read_parquet(sweep / "ranks.parquet")
    ranks = ranks[ranks["method"] == "fourier"].reset_index(drop=True)
    mine = pd.concat(frames, ignore_index=True)[retrieval.RANK_COLUMNS]
    pd.testing.assert_frame_equal(mine, ranks)


def test_the_sweep_observes_every_landmark_from_every_distance(study):
    cfg, _ = study
    sweep = cfg.run_dir / stages.RANGE_SWEEP.name
    obs = pd.read_parquet(sweep / "observations.parquet")
    assert set(obs["distance"]) == set(cfg.sweep.distances_m)
    per = obs[obs["variant"] == "true"].groupby(["landmark_id", "distance"]).size()
    assert per.max() == cfg.sweep.bearings and per.min() >= 1
    assert len(obs) == len(np.load(sweep / "images.npy", mmap_mode="r"))
    missed = obs[(obs["variant"] == "detected") & ~obs["detected"]]
    assert (missed["n_points"] == 0).all()
    ranks = pd.read_parquet(sweep / "ranks.parquet")
    missed_ranks = ranks[~ranks["detected"] & (ranks["variant"] == "detected")]
    assert len(missed_ranks) and (missed_ranks["rank"] == missed_ranks["database_entries"]).all()
    recall = pd.read_csv(sweep / "recall_by_distance.csv")
    assert set(recall["method"]) == {"sl", "cl", "random", "raw", "fourier", "ringkey"}
    page = (Path(cfg.output_root).parent / "reports" / cfg.resolved_run_id / "index.html").read_text()
    assert "Range sweep: the same landmarks from chosen distances" in page


def test_a_failing_stage_stops_the_run_and_keeps_its_notebook(tmp_path, capsys):
    """Real data that is not there: 01_decode fails, later notebooks are not run."""
    (tmp_path / "nclt").mkdir()
    cfg = load_config("nclt", overrides={"output_root": str(tmp_path / "runs"), "data.root": str(tmp_path / "nclt")})
    assert reproduce.reproduce(cfg, report_root=tmp_path / "reports") == 1
    out = capsys.readouterr().out
    assert f"[{stages.DECODE.name}] FAILED in cell" in out and "MissingInputError" in out
    executed = sorted(p.name for p in (cfg.run_dir / "notebooks").glob("*.ipynb"))
    assert executed == [stages.DECODE.notebook]  # kept, and nothing after it ran
    kernel_log = (cfg.run_dir / "notebooks" / stages.DECODE.notebook).with_suffix(".kernel.log")
    assert f"the kernel's own log at {kernel_log}" in out and kernel_log.is_file()


def test_localization_places_fixes_and_tables(study):
    cfg, _ = study
    folder = cfg.run_dir / stages.LOCALIZE.name
    places = pd.read_parquet(folder / "places.parquet")
    methods = json.loads((cfg.run_dir / "manifest.json").read_text())["stages"][stages.LOCALIZE.name]["counts"]
    assert set(places["method"]) == set(methods["methods"]) and "geometry" in set(places["method"])
    runs = places.groupby(["method", "train_seed", "seed", "view"]).size()
    assert runs.nunique() == 1  # every method, seed, draw and view localizes every place once
    assert set(places["view"]) == set(cfg.localize.views)
    assert (places.loc[places["method"] == "geometry", "correct_top_k"] == -1).all()
    assert (places["success_0.5m"] <= places["success_1m"]).all() and (
        places["success_1m"] <= places["success_2m"]
    ).all()
    two_pole = places["method"].str.endswith("+map2")  # fixes from two poles whose first candidates agree
    fixes = places[places["found"] & ~two_pole]
    assert (fixes["inliers"] >= cfg.localize.min_inliers).all() and fixes["error_m"].notna().all()
    assert (places.loc[places["found"] & two_pole, "inliers"] >= 2).all()
    assert {"sl+map", "cl+map2"} <= set(places["method"])
    assert (places["margin"] == places["inliers"] - places["runner_up"]).all()
    summary = pd.read_csv(folder / "localize_summary.csv")
    paired = pd.read_csv(folder / "localize_paired.csv")
    assert {("cl", "sl"), ("sl", "geometry")} <= set(zip(paired["method_a"], paired["method_b"]))
    assert len(summary) == len(cfg.localize.views) * len(methods["methods"])
    page = (Path(cfg.output_root).parent / "reports" / cfg.resolved_run_id / "index.html").read_text()
    assert "Localization: is the recall enough to find the robot?" in page


def test_localization_in_one_process_writes_the_pooled_runs_bytes(study, tmp_path):
    """08's tasks (method, training seed, draw) ran on the run's two forked workers; in this
    process they give the same places and tables (the summary's places/s aside: a timing)."""
    from spl.runs.pipeline import StageContext, compute

    cfg, _ = study
    assert cfg.workers == 2

    class Elsewhere(StageContext):
        def output(self, name: str) -> Path:
            return tmp_path / name

    run = Run.open(cfg.run_dir)
    run = Run(dataclasses.replace(run.config, workers=1), run.dir)
    out = compute(Elsewhere(stages.LOCALIZE, run, progress=False))
    first = cfg.run_dir / stages.LOCALIZE.name
    for name in (
        "places.parquet",
        "localize_breakdown.csv",
        "localize_paired.csv",
        "localize_confidence.csv",
        "localize_wrong_fix.csv",
        "localize_first_fix.csv",
        "localize_versus_geometry.csv",
    ):
        assert (tmp_path / name).read_bytes() == (first / name).read_bytes(), name
    summary = [
        pd.read_csv(folder / "localize_summary.csv").drop(columns="places_per_s") for folder in (tmp_path, first)
    ]
    pd.testing.assert_frame_equal(*summary)
    assert set(out.counts["seconds_by_method"]) == set(out.counts["methods"])
    # the places by method (the study's order), training seed and draw, the geometry baseline's last
    from spl.descriptors.methods import available_methods, training_seeds

    database = catalog.draws(run)[0]
    draws = np.unique(database.loc[database["database"] == cfg.evaluate.database_size, "seed"])
    draws = draws[: cfg.localize.draws] if cfg.localize.draws else draws
    variants = ("", "+map", "+map2")  # each task's candidates-only, map-verified and 2-pole fixes
    wanted = [
        (m + v, s, d)
        for m in available_methods(cfg, run)
        for s, _ in training_seeds(cfg, m)
        for d in draws
        for v in variants
    ]
    wanted += [("geometry", -1, d) for d in draws]
    places = pd.read_parquet(first / "places.parquet")
    blocks = places[["method", "train_seed", "seed"]].drop_duplicates()
    assert [(m, int(s), int(d)) for m, s, d in blocks.itertuples(index=False)] == wanted


def test_a_place_whose_poles_are_all_retrieved_at_rank_one_is_found_at_its_true_pose(study):
    """The oracle descriptor: every mapped pole's own landmark first (an unmapped pole gets a far-off
    one): the pose the twin's scan has, within the detector's centre errors."""
    from spl.runs import catalog
    from spl.runs.artifacts import Run
    from spl.stages.localize import stage
    from spl.stages.localize.places import observed_poles, places

    cfg, _ = study
    run = Run.open(cfg.run_dir)
    scans, observations = catalog.scans(run), catalog.observations(run)
    session = cfg.test_sessions[0]
    where = places(scans, session, cfg.localize.stride_m)
    seen = observed_poles(where, scans, observations, 1).assign(view="all")
    database, _ = catalog.draws(run)
    db = database[(database["seed"] == cfg.seed) & (database["database"] == 0)].sort_values("landmark_id")
    positions = catalog.landmarks(run).set_index("landmark_id").loc[db["landmark_id"], ["x", "y"]].to_numpy()
    column = {lm: j for j, lm in enumerate(db["landmark_id"])}
    own = np.array([column.get(lm, -1) for lm in seen["landmark_id"]])
    far = int(np.argmax(np.linalg.norm(positions - positions.mean(axis=0), axis=1)))
    top = np.where(own >= 0, own, far)[:, None]
    correct = np.where(own >= 0, 0, -1)
    config = dataclasses.replace(cfg, localize=dataclasses.replace(cfg.localize, views=["all"]))
    on = stage.Places(config, stage._place_groups(seen), seen, where)
    out = stage._localize(on, stage.Candidates(db, positions, top, correct), "oracle", 0, cfg.seed)
    able = out[out["n_mapped"] >= 3]
    assert len(able) >= 10 and able["found"].all()
    assert able["error_m"].max() < 0.3 and able["yaw_error_deg"].max() < 2.0
    assert (able["correct_top1"] == able["n_mapped"]).all()


def test_the_geometry_baseline_reads_no_descriptor(study, tmp_path, monkeypatch):
    """With every descriptor, image and embedding read refused, the geometry baseline alone gives the
    run's own geometry rows (draw 0)."""
    from spl.descriptors.methods import RowDescriptors
    from spl.runs import catalog
    from spl.runs.artifacts import Run
    from spl.runs.pipeline import StageContext, compute
    from spl.stages.localize import stage

    def refuse(*args, **kwargs):
        raise AssertionError("the geometry baseline read a descriptor")

    monkeypatch.setattr(stage, "available_methods", lambda *a, **k: [])
    monkeypatch.setattr(RowDescriptors, "get", refuse)
    monkeypatch.setattr(catalog, "images", refuse)
    monkeypatch.setattr(catalog, "embeddings", refuse)

    class Elsewhere(StageContext):
        def output(self, name: str) -> Path:
            return tmp_path / name

    cfg, _ = study
    run = Run.open(cfg.run_dir)
    run = Run(dataclasses.replace(run.config, localize=dataclasses.replace(run.config.localize, draws=1)), run.dir)
    compute(Elsewhere(stages.LOCALIZE, run, progress=False))
    alone = pd.read_parquet(tmp_path / "places.parquet")
    everything = pd.read_parquet(cfg.run_dir / stages.LOCALIZE.name / "places.parquet")
    first = everything[(everything["method"] == "geometry") & (everything["seed"] == alone["seed"].iloc[0])]
    assert set(alone["method"]) == {"geometry"}
    pd.testing.assert_frame_equal(alone.reset_index(drop=True), first.reset_index(drop=True))


def test_the_quick_run_exported_and_cl_rescored_elsewhere_gives_06s_numbers(study, tmp_path):
    """`spl export` of the quick run, CL's embeddings compared outside the study (one similarity per
    draw, query and entry), `spl score`: 06's own CL rows to the last digit."""
    from spl.app.export import export
    from spl.app.score import score

    cfg, _ = study
    run = Run.open(cfg.run_dir)
    bench = export(run.dir, tmp_path / "bench", points=False)
    blocks = []
    for k in range(cfg.train.seeds):
        emb = np.load(run.dir / stages.TRAIN.name / "cl" / f"seed{k}" / "embeddings.npy")
        blocks.append(long_predictions(bench, lambda rows, e=emb: e[rows], "cl_elsewhere", cfg.seed + k))
    path = tmp_path / "cl_elsewhere.parquet"
    pd.concat(blocks, ignore_index=True).to_parquet(path)
    tables = score(bench, path)
    theirs = catalog.recall_tables(run)
    for name in ("recall_overall", "recall_by_range"):
        ours = pd.read_csv(tmp_path / "cl_elsewhere_scores" / f"{name}.csv").drop(columns="method")
        cl = theirs[name][theirs[name]["method"] == "cl"].drop(columns="method").reset_index(drop=True)
        assert len(cl) and len(tables[name]) == len(cl)
        pd.testing.assert_frame_equal(ours, cl, check_exact=True)


def _script(name: str = "results"):
    """scripts/<name>.py as a module (scripts/ is not a package; its scripts import each other as
    they do when run, from their own folder)."""
    import importlib.util

    folder = Path(__file__).resolve().parents[1] / "scripts"
    if str(folder) not in sys.path:
        sys.path.append(str(folder))
    spec = importlib.util.spec_from_file_location(f"spl_{name}_script", folder / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _printed_forms(values) -> set[str]:
    """Every way the tables print a number: what a printed number must be one of."""
    forms = set()
    for v in values:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) or pd.isna(v):
            continue
        v = float(v)
        forms |= {f"{v:.0f}", f"{v:.1f}", f"{v:.2f}", f"{v:.3f}", f"{v:+.1f}", f"{v:+.2f}", f"{v:.3g}"}
        if v.is_integer():
            forms.add(str(int(v)))
    return forms


def test_the_results_script_prints_the_runs_own_numbers(study, tmp_path):
    """docs/results.md and the README's headline are written by scripts/results.py: every number in
    its tables is one of the run's CSV values as the tables print it, the headline cells are the
    run's exactly, and a snapshot of the run renders the same document."""
    import re

    from spl.stages.evaluate.tables import PAPER

    cfg, _ = study
    results = _script()
    text = results.document([results.RunResults(cfg.run_dir)], studies=False)
    tables = {
        name: pd.read_csv(cfg.run_dir / "06_range_analysis" / f"{name}.csv")
        for name in ("recall_overall", "recall_by_range", "recall_paired")
    }
    for name in ("summary", "paired", "wrong_fix", "first_fix"):
        tables[f"localize_{name}"] = pd.read_csv(cfg.run_dir / "08_localize" / f"localize_{name}.csv")
    for name in ("paired_by_points", "occluded_placement"):
        tables[f"sweep_{name}"] = pd.read_csv(cfg.run_dir / "07_range_sweep" / f"{name}.csv")
    allowed = set().union(*(_printed_forms(t.to_numpy().ravel()) for t in tables.values()))
    allowed |= _printed_forms(PAPER.select_dtypes("number").to_numpy().ravel()) | {f"{100 / 359:.2f}"}
    recorded = json.loads((cfg.run_dir / "manifest.json").read_text())["stages"].values()
    allowed |= _printed_forms(
        [e.get(k, 0.0) for e in recorded for k in ("seconds", "figure_seconds")]
        + [e.get("peak_rss_bytes", 0) / 1e9 for e in recorded]
    )
    lines = text.splitlines()
    header = {i - 1 for i, line in enumerate(lines) if line.startswith("|---")}
    rows = [line for i, line in enumerate(lines) if line.startswith("| ") and i not in header]
    cells = [cell for line in rows for cell in line.strip("| ").split(" | ")[1:]]  # the first column names the row
    allowed |= _printed_forms([cfg.detect.max_range, cfg.detect.square_m])  # the construction's extent
    labels = " ".join(tables["recall_by_range"]["range_bin"].unique())  # "(5, 10] m" is a label, not a value
    allowed |= set(re.findall(r"\d+", labels))
    numbers = [n for cell in cells for n in re.findall(r"[-+]?\d+(?:\.\d+)?", cell)]
    assert len(numbers) > 100
    stray = [n for n in numbers if n not in allowed]
    assert not stray, f"numbers in the results that are no value of the run: {stray[:10]}"

    overall = tables["recall_overall"]
    size = cfg.evaluate.database_size
    head = overall[(overall["database"] == size) & (overall["landmarks"] == "all")].set_index("method")
    paired = tables["recall_paired"]
    cl_sl = paired[
        (paired["database"] == size)
        & (paired["method_a"] == "cl")
        & (paired["method_b"] == "sl")
        & (paired["landmarks"] == "all")
        & (paired["range_bin"] == "all")
    ].iloc[0]
    row = results.RunResults(cfg.run_dir).verdict_row()
    sl = head.loc["sl"]
    assert row["SL R@1"] == f"{sl['R@1']:.2f} [{sl['R@1_ci_low']:.1f}, {sl['R@1_ci_high']:.1f}]"
    assert row["CL − SL, all"].startswith(f"{cl_sl['diff_R@1']:+.2f} [") or row["CL − SL, all"].startswith("too few")
    assert row["McNemar b / c"] == f"{cl_sl['mcnemar_b']} / {cl_sl['mcnemar_c']}"
    assert row["landmarks"] == str(int(sl["database_entries"]))

    kept = results.snapshot(cfg.run_dir, tmp_path / "runs")
    assert results.document([results.RunResults(kept)], studies=False) == text
    assert sum(f.stat().st_size for f in kept.rglob("*") if f.is_file()) < 2_000_000


def test_the_fullrate_table_reads_the_runs_counts_costs_and_verdict(study):
    """scripts/fullrate_table.py: a row per run, each number the run's own (here every scan kept)."""
    cfg, _ = study
    script = _script("fullrate_table")
    row = script.run_row(cfg.run_dir)
    manifest = json.loads((cfg.run_dir / "manifest.json").read_text())["stages"]
    track = manifest["03_track"]["counts"]
    assert row["view_spacing_m"] == 0.0 and row["dataset_scans"] == row["scans"]
    assert row["scans"] == sum(manifest["01_decode"]["counts"].values())
    assert row["observations"] == sum(track[s]["observations"] for s in cfg.data.sessions)
    assert row["05_s"] == manifest["05_train"]["seconds"] and row["train_seeds"] == cfg.train.seeds
    paired = pd.read_csv(cfg.run_dir / "06_range_analysis" / "recall_paired.csv")
    pair = paired[
        (paired["method_a"] == "cl")
        & (paired["method_b"] == "sl")
        & (paired["database"] == 0)
        & (paired["landmarks"] == "all")
        & (paired["range_bin"] == "all")
    ]
    assert row["cl_minus_sl"] == pair["diff_R@1"].iloc[0]
    table = script.markdown([row])
    assert "| every scan |" in table and f"{row['cl_minus_sl']:+.1f}" in table
