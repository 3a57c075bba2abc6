"""`spl ablate`: one study variant per value of a configuration key, every unchanged stage reused.

    spl ablate --profile paper --vary image.radius=2,3,5

The base run is the configuration's own run (`runs/<run id>`); each value gets a variant run
`runs/<run id>__<key>=<value>`. Stage by stage, in order, a variant stage whose cache key equals
the base run's record of that stage is not computed: the base's folder is linked into the variant
(hard links, so a later write in the variant replaces its own entry and never the base's) and its
record is copied into the variant's manifest with `linked_from`. The first stage whose key differs
and every stage after it are computed in the variant. Stages run up to `--through` (default
06_range_analysis: 07 is the twin's sweep, long on the paper profile).

The comparison, `reports/<run id>/ablation_<key>.csv`: for every value and method, 06's headline
row (SPL queries, the headline database, all landmarks: n_query, R@K with intervals) and, where the
variant's queries are the base's (they are drawn from 03's observations with the study seed, so
any key after 03 keeps them), the paired difference of hit@K against the base value with its
hierarchical bootstrap interval (training seeds, draws and landmarks).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from spl import stages
from spl.artifacts import Run, write_csv, write_json
from spl.config import Config, load_config, parse_set_flags
from spl.errors import ConfigError
from spl.evaluate import grid, summary
from spl.pipeline import cache_key, run_stage

PAIR_KEYS = ["method", "query_set", "train_seed", "database", "seed", "obs_id"]


@dataclass
class Variant:
    value: object
    run: Run
    linked: list[str]  # stages linked from the base run
    computed: list[str]  # stages computed in this run


def parse_vary(text: str) -> tuple[str, list]:
    """ "image.radius=2,3,5" -> ("image.radius", [2.0, 3.0, 5.0]) (values parsed as --set values)."""
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise ConfigError(f"--vary expects KEY=V1,V2,..., got '{text}'")
    parsed = [parse_set_flags([f"{key.strip()}={v.strip()}"])[key.strip()] for v in values.split(",")]
    if len(parsed) < 2 or len({repr(v) for v in parsed}) != len(parsed):
        raise ConfigError(f"--vary {key}: give at least two distinct values, got {values}")
    return key.strip(), parsed


def variant_config(base: Config, key: str, value, config_file: str | None, overrides: dict) -> Config:
    """The base configuration with `key` set to `value`, in its own run folder."""
    label = f"{base.resolved_run_id}__{key}={_label(value)}"
    return load_config(base.profile, config_file, {**overrides, key: value, "run_id": label})


def _label(value) -> str:
    text = "-".join(str(v) for v in value) if isinstance(value, list) else str(value)
    return "".join(c if c.isalnum() or c in ".-_" else "_" for c in text)


def _link_stage(base: Run, variant: Run, stage: stages.Stage) -> None:
    """The base's stage folder as hard links in the variant (replacing what the variant had)."""
    src, dst = base.dir / stage.name, variant.dir / stage.name
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst, copy_function=os.link)
    manifest = variant.manifest()
    record = dict(base.manifest().get("stages", {}).get(stage.name, {}))
    record.update(reused=True, linked_from=str(base.dir))
    manifest.setdefault("stages", {})[stage.name] = record
    write_json(variant.dir / "manifest.json", manifest)


def run_variant(base: Run, config: Config, value, through: stages.Stage, progress: bool | None) -> Variant:
    """Link or compute every stage of one variant, up to `through`."""
    import importlib

    run = Run.create(config)
    linked, computed = [], []
    for stage in stages.STAGES[: stages.STAGES.index(through) + 1]:
        module = importlib.import_module(stage.module)
        base_record = base.recorded(stage)
        same = base_record is not None and base_record.get("cache_key") == cache_key(stage, run, module)
        if same and base.cached(stage, base_record["cache_key"]) is not None:
            _link_stage(base, run, stage)
            linked.append(stage.name)
            continue
        run_stage(stage, run, progress=progress)
        computed.append(stage.name)
    return Variant(value, run, linked, computed)


def ablate(
    base_config: Config,
    key: str,
    values: list,
    config_file: str | None = None,
    overrides: dict | None = None,
    through: str = stages.EVALUATE.name,
    report_root: str | os.PathLike = "reports",
    progress: bool | None = None,
) -> tuple[Path | None, list[Variant]]:
    """Run the base study and one variant per value; write and return the comparison table
    (None when `through` stops before 06_range_analysis: there is nothing to compare yet)."""
    overrides = dict(overrides or {})
    last = stages.get(through)
    base = Run.create(base_config)
    for stage in stages.STAGES[: stages.STAGES.index(last) + 1]:
        run_stage(stage, base, progress=progress)
    variants = []
    for value in values:
        config = variant_config(base_config, key, value, config_file, overrides)
        variants.append(run_variant(base, config, value, last, progress))
    if stages.STAGES.index(last) < stages.STAGES.index(stages.EVALUATE):
        return None, variants  # nothing to compare before 06's recall tables
    table = comparison(base, key, variants)
    out = Path(report_root) / base_config.resolved_run_id / f"ablation_{key}.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(out, table)
    return out, variants


def comparison(base: Run, key: str, variants: list[Variant]) -> pd.DataFrame:
    """One row per (value, method): 06's headline recall and the paired difference against the base."""
    config = base.config
    ev = config.evaluate
    stats = dict(n_resamples=ev.bootstrap, level=ev.ci, seed=config.seed)
    base_ranks = _headline_ranks(base)
    rows = []
    for variant in variants:
        overall = summary.headline(
            pd.read_csv(variant.run.dir / stages.EVALUATE.name / "recall_overall.csv"), ev.database_size
        )
        ranks = _headline_ranks(variant.run)
        same_queries = _same_queries(base_ranks, ranks)
        for _, row in overall[overall["range_bin"] == "all"].iterrows():
            out = {"key": key, "value": _label(variant.value), "run": variant.run.dir.name, "method": row["method"]}
            out.update({c: row[c] for c in row.index if c == "n_query" or c.startswith("R@")})
            out.update(_paired(base_ranks, ranks, row["method"], list(ev.ks), same_queries, stats))
            out["linked_stages"] = " ".join(variant.linked)
            rows.append(out)
    return pd.DataFrame(rows)


def _headline_ranks(run: Run) -> pd.DataFrame:
    ranks = pd.read_parquet(run.dir / stages.EVALUATE.name / "ranks.parquet")
    size = run.config.evaluate.database_size
    return ranks[(ranks["query_set"] == grid.SPL) & (ranks["database"] == size)]


def _same_queries(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    keys = ["seed", "obs_id", "landmark_id"]
    return a[keys].drop_duplicates().sort_values(keys).to_numpy().tolist() == (
        b[keys].drop_duplicates().sort_values(keys).to_numpy().tolist()
    )


def _paired(base: pd.DataFrame, variant: pd.DataFrame, method: str, ks: list[int], same: bool, stats: dict) -> dict:
    """Variant - base of one method on the same queries (NaN where the queries differ or the
    base has no such method)."""
    a, b = variant[variant["method"] == method], base[base["method"] == method]
    if not same or a.empty or b.empty:
        return {f"diff_R@{k}{s}": float("nan") for k in ks for s in ("", "_ci_low", "_ci_high")}
    seeds = (a["train_seed"].unique(), b["train_seed"].unique())
    draws, landmarks = a["seed"].unique(), a["landmark_id"].unique()
    cell = summary.paired_cell(a, b, ks, seeds, draws, landmarks, stats["n_resamples"], stats["level"], stats["seed"])
    cell.pop("n_query", None)
    return cell
