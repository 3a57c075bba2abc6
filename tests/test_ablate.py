"""`spl ablate`: variant runs that link every unchanged stage from the base run, and the table."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from spl.app.ablate import ablate, parse_vary
from spl.config import load_config
from spl.errors import ConfigError

TINY = {
    "twin.max_scans": 80,
    "train.epochs": 2,
    "train.validate_every": 1,
    "train.widths": [4, 4, 8, 8],
    "train.embedding_dim": 8,
    "train.methods": ["cl", "raw"],
    "evaluate.bootstrap": 50,
    "evaluate.n_seeds": 2,
    "evaluate.query_sets": ["spl"],
    "evaluate.baselines": [],
}


def test_two_values_make_two_variants_that_reuse_the_unchanged_stages(small_twin, tmp_path):
    overrides = {**TINY, "data.root": str(small_twin), "output_root": str(tmp_path / "runs")}
    base = load_config("quick", overrides=overrides)
    table_path, variants = ablate(
        base,
        "image.theta_ref",
        ["world", "sensor"],
        overrides=overrides,
        report_root=tmp_path / "reports",
        progress=False,
    )
    world, sensor = variants
    assert (
        world.run.dir.name == "quick__image.theta_ref=world" and sensor.run.dir.name == "quick__image.theta_ref=sensor"
    )
    # The base's own value: every stage linked, nothing computed; the other: 01-03 linked, 04-06 computed.
    assert world.computed == [] and world.linked == [
        "01_decode",
        "02_detect",
        "03_track",
        "04_pole_image",
        "05_train",
        "06_range_analysis",
    ]
    assert sensor.linked == ["01_decode", "02_detect", "03_track"]
    assert sensor.computed == ["04_pole_image", "05_train", "06_range_analysis"]
    base_dir = tmp_path / "runs" / "quick"
    for variant in variants:
        stages = json.loads((variant.run.dir / "manifest.json").read_text())["stages"]
        for name in variant.linked:
            assert stages[name]["linked_from"] == str(base_dir) and stages[name]["reused"]
            # hard links: the very same files, no recomputation
            for path in (base_dir / name).rglob("*"):
                if path.is_file():
                    assert (
                        variant.run.dir / name / path.relative_to(base_dir / name)
                    ).stat().st_ino == path.stat().st_ino
        for name in variant.computed:
            assert "linked_from" not in stages[name]
    table = pd.read_csv(table_path)
    assert table_path == tmp_path / "reports" / "quick" / "ablation_image.theta_ref.csv"
    assert set(table["value"]) == {"world", "sensor"} and set(table["method"]) == {"cl", "raw"}
    same = table[table["value"] == "world"]
    assert (same["diff_R@1"] == 0).all() and (same["diff_R@1_ci_low"] == 0).all()
    other = table[table["value"] == "sensor"]
    assert other["diff_R@1"].notna().all()
    # every seed used, the table's recall is 06's own headline row
    overall = pd.read_csv(base_dir / "06_range_analysis" / "recall_overall.csv")
    head = overall[(overall["landmarks"] == "all") & (overall["range_bin"] == "all")]
    head = head[head["database"] == base.evaluate.database_size].set_index("method")
    for _, row in same.iterrows():
        assert row["R@1"] == pytest.approx(head.loc[row["method"], "R@1"], abs=1e-9)
        assert row["R@5_ci_low"] == pytest.approx(head.loc[row["method"], "R@5_ci_low"], abs=1e-9)


def test_fewer_seeds_train_only_the_new_values_and_compare_the_same_seeds(small_twin, tmp_path):
    overrides = {**TINY, "train.seeds": 2, "data.root": str(small_twin), "output_root": str(tmp_path / "runs")}
    base = load_config("quick", overrides=overrides)
    key = "train.augment_dropout+train.augment_shift_deg"
    table_path, (on, off) = ablate(base, key, [(0.1, 3), (0.0, 0)], overrides=overrides, progress=False, seeds=1)
    assert on.computed == [] and off.computed == ["05_train", "06_range_analysis"]
    assert off.run.config.train.seeds == 1 and on.run.config.train.seeds == 2
    assert (off.run.config.train.augment_dropout, off.run.config.train.augment_shift_deg) == (0.0, 0)
    assert sorted(p.name for p in (off.run.dir / "05_train" / "cl").iterdir()) == ["seed0"]
    table = pd.read_csv(table_path)
    assert table_path.name == f"ablation_{key}.csv"
    assert list(table["value"].unique()) == ["0.1+3", "0.0+0"]
    cl = table[table["method"] == "cl"].set_index("value")
    assert (cl["train_seeds"] == 1).all()
    # the base's own value over seed 0 only: not 06's two-seed headline in general, and paired with itself
    ranks = pd.read_parquet(tmp_path / "runs" / "quick" / "06_range_analysis" / "ranks.parquet")
    seed0 = ranks[(ranks["method"] == "cl") & (ranks["train_seed"] == 0) & (ranks["query_set"] == "spl")]
    seed0 = seed0[seed0["database"] == base.evaluate.database_size]
    assert cl.loc["0.1+3", "R@1"] == pytest.approx(100.0 * (seed0["rank"] < 1).mean())
    assert cl.loc["0.1+3", "diff_R@1"] == 0.0
    assert cl.loc["0.1+3", "cl_minus_R@1"] == 0.0  # the base's CL against itself
    raw = table[table["method"] == "raw"].set_index("value")
    # the base's CL (seed 0) minus raw on the same queries: the two recalls' difference
    assert raw.loc["0.0+0", "cl_minus_R@1"] == pytest.approx(cl.loc["0.1+3", "R@1"] - raw.loc["0.0+0", "R@1"])
    assert table[table["method"] == "raw"]["train_seeds"].isna().all()


def test_seeds_beyond_the_base_run_are_refused(tmp_path):
    base = load_config("quick", overrides={"output_root": str(tmp_path)})
    with pytest.raises(ConfigError, match="--seeds 3: expected 1 to the base run's train.seeds"):
        ablate(base, "image.radius", [2, 3], seeds=3)


def test_bad_vary_flags_say_what_was_expected():
    assert parse_vary("image.radius=2,3,5") == ("image.radius", [2, 3, 5])
    with pytest.raises(ConfigError, match="--vary expects KEY=V1,V2"):
        parse_vary("image.radius")
    with pytest.raises(ConfigError, match="at least two distinct values"):
        parse_vary("image.radius=3,3")
    assert parse_vary("train.methods=[sl,cl],[supcon]") == ("train.methods", [["sl", "cl"], ["supcon"]])
    assert parse_vary("train.augment_dropout+train.augment_shift_deg=0.1+3,0+0") == (
        "train.augment_dropout+train.augment_shift_deg",
        [(0.1, 3), (0, 0)],
    )
    with pytest.raises(ConfigError, match="must give 2 '\\+'-separated values"):
        parse_vary("train.augment_dropout+train.augment_shift_deg=0.1,0")


def test_variants_that_stop_before_the_evaluation_write_no_table(small_twin, tmp_path):
    overrides = {**TINY, "data.root": str(small_twin), "output_root": str(tmp_path / "runs")}
    base = load_config("quick", overrides=overrides)
    table, variants = ablate(base, "detect.voxel", [0.1, 0.2], overrides=overrides, through="02_detect", progress=False)
    assert table is None
    assert [v.linked for v in variants] == [["01_decode", "02_detect"], ["01_decode"]]
    assert [v.computed for v in variants] == [[], ["02_detect"]]


def test_a_twin_key_writes_a_variant_twin_that_differs_only_in_that_parameter(small_twin, tmp_path):
    from spl.app.ablate import variant_config

    overrides = {**TINY, "data.root": str(small_twin), "output_root": str(tmp_path / "runs")}
    base = load_config("quick", overrides=overrides)
    noise = base.twin.range_noise_m
    _, variants = ablate(
        base, "twin.range_noise_m", [noise, 2 * noise], overrides=overrides, through="01_decode", progress=False
    )
    same, doubled = variants
    assert same.run.config.data_root == base.data_root and same.linked == ["01_decode"]  # the base's own twin
    root = doubled.run.config.data_root
    assert root == small_twin.parent / f"{small_twin.name}__twin.range_noise_m={2 * noise}"
    assert doubled.computed == ["01_decode"]
    identity = {p: json.loads((p / "twin.json").read_text()) for p in (small_twin, root)}
    changed = {k for k in identity[root]["twin"] if identity[root]["twin"][k] != identity[small_twin]["twin"][k]}
    assert changed == {"range_noise_m"}
    for name in ("objects.csv", "poles_gt.csv"):  # the scene is the same; only the sensor's noise differs
        assert (root / name).read_bytes() == (small_twin / name).read_bytes()
    scan = sorted((small_twin / base.data.sessions[0] / "velodyne_sync").glob("*.bin"))[3]
    assert (root / base.data.sessions[0] / "velodyne_sync" / scan.name).read_bytes() != scan.read_bytes()
    with pytest.raises(ConfigError, match="twin parameters vary the twin"):
        real = load_config("quick", overrides={**overrides, "data.source": "nclt"})
        variant_config(real, "twin.range_noise_m", 2 * noise, None, overrides)


def test_an_ablation_runs_only_the_stages_its_last_one_needs():
    from spl import stages

    names = [s.name for s in stages.upstream("08_localize")]
    assert names == [
        "01_decode",
        "02_detect",
        "03_track",
        "04_pole_image",
        "05_train",
        "06_range_analysis",
        "08_localize",
    ]
    assert [s.name for s in stages.upstream(stages.RANGE_SWEEP)] == [
        "01_decode", "02_detect", "03_track", "04_pole_image", "05_train", "06_range_analysis", "07_range_sweep"
    ]  # fmt: skip
    assert [s.name for s in stages.upstream("decode")] == ["01_decode"]
