"""`spl ablate`: one study variant per value of a configuration key, every unchanged stage reused.

    spl ablate --profile paper --vary image.radius=2,3,5

The base run is the configuration's own run (`runs/<run id>`); each value gets a variant run
`runs/<run id>__<key>=<value>`. Stage by stage, in order, a variant stage whose cache key equals
the base run's record of that stage is not computed: the base's folder is linked into the variant
(hard links, so a later write in the variant replaces its own entry and never the base's) and its
record is copied into the variant's manifest with `linked_from`. The first stage whose key differs
and every stage after it are computed in the variant, without figures (what an ablation compares
is the table; a variant's notebook or `spl <verb> --run-id <variant>` draws them, reusing its
outputs). Stages run up to `--through` (default 06_range_analysis: 07 is the twin's sweep, long
on the paper profile), and only those it needs (`stages.upstream`: `--through 08_localize` runs
01-06 and 08, not 07, which 08 does not read).

Several keys that change together are one ablation: `--vary train.augment_dropout+train.augment_shift_deg=0.1+3,0+0`
sets both keys per value.

`--seeds N` trains N seeds (the first N) in every variant whose value is not the base's, where a
variant's training is the cost of the ablation; the base's value is the base run itself, every
stage linked. Every row of the table is then computed over the same training seeds 0..N-1, the
base's included, so that the comparison is like for like (and says `train_seeds`).

A `twin.<key>` (the NCLT twin's own parameters, e.g. `--vary twin.range_noise_m=0.02,0.04`) varies
the data itself: each value other than the base's gets its own twin, written by `spl synth` into
`<base data root>__<key>=<value>` (reused there when it is complete with the same parameters), and
the variant's study reads it; the base run reads the base's twin as it is.

List values are written as YAML lists (`--vary 'train.methods=[sl,cl,random,raw],[supcon,raw]'`).

The comparison, `reports/<run id>/ablation_<key>.csv`: for every value and method, the headline
recall (SPL queries, the headline database, all landmarks: n_query, R@K with intervals over the
training seeds used, draws and queries) and, where the variant's queries are the base's (they are
drawn from 03's observations with the study seed, so any key after 03 keeps them), the paired
difference of hit@K against the base value with its hierarchical bootstrap interval, and the base
run's CL minus the row (`cl_minus_R@K`, paired the same way): how a variant, or a method only a
variant trains, stands against the study's reference.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spl import stages
from spl.config import Config, load_config, parse_set_flags
from spl.errors import ConfigError
from spl.runs.artifacts import Run
from spl.runs.atomic import write_csv, write_json
from spl.runs.pipeline import cache_key, run_stage
from spl.stages.evaluate import grid, summary

PAIR_KEYS = ["method", "query_set", "train_seed", "database", "seed", "obs_id"]
REFERENCE = "cl"  # every row also says how the base's CL compares with it, on the same queries


@dataclass
class Variant:
    value: object
    run: Run
    linked: list[str]  # stages linked from the base run
    computed: list[str]  # stages computed in this run


def parse_vary(text: str) -> tuple[str, list]:
    """ "image.radius=2,3,5" -> ("image.radius", [2, 3, 5]) (values parsed as --set values);
    "a.x+a.y=1+2,3+4" -> ("a.x+a.y", [(1, 2), (3, 4)]): keys that change together."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise ConfigError(f"--vary expects KEY=V1,V2,... (or KEY1+KEY2=V1a+V1b,V2a+V2b), got '{text}'")
    keys = [k.strip() for k in key.split("+")]
    parsed = []
    for value in _top_level(values):
        parts = value.split("+") if len(keys) > 1 else [value]
        if len(parts) != len(keys) or not all(k for k in keys):
            raise ConfigError(f"--vary {key}: value '{value}' must give {len(keys)} '+'-separated values, one per key")
        one = [parse_set_flags([f"{k}={v.strip()}"])[k] for k, v in zip(keys, parts, strict=True)]
        parsed.append(tuple(one) if len(keys) > 1 else one[0])
    if len(parsed) < 2 or len({repr(v) for v in parsed}) != len(parsed):
        raise ConfigError(f"--vary {key}: give at least two distinct values, got {values}")
    return key, parsed


def _top_level(values: str) -> list[str]:
    """Split on the commas outside brackets: "[a,b],[c]" -> ["[a,b]", "[c]"] (list values)."""
    parts, depth, start = [], 0, 0
    for i, char in enumerate(values):
        depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "," and depth == 0:
            parts.append(values[start:i])
            start = i + 1
    return parts + [values[start:]]


def key_values(key: str, value) -> dict:
    """The --set overrides of one ablation value ("a.x+a.y", (1, 2) -> {"a.x": 1, "a.y": 2})."""
    keys = key.split("+")
    return dict(zip(keys, value, strict=True)) if len(keys) > 1 else {key: value}


def is_base_value(base: Config, key: str, value) -> bool:
    """Whether `value` is what the base configuration already has for `key`."""
    return all(_get(base, k) == v for k, v in key_values(key, value).items())


def _get(config: Config, dotted: str):
    section, _, name = dotted.partition(".")
    obj = getattr(config, section)
    return getattr(obj, name) if name else obj


TWIN_PREFIX = "twin."  # keys of the twin's own parameters: a variant reads its own twin


def varies_twin(key: str) -> bool:
    return any(k.startswith(TWIN_PREFIX) for k in key.split("+"))


def variant_config(
    base: Config, key: str, value, config_file: str | None, overrides: dict, seeds: int | None = None
) -> Config:
    """The base configuration with `key` set to `value`, in its own run folder (training `seeds`
    seeds where given and the value is not the base's own); a twin key's value other than the
    base's reads its own twin, `<base data root>__<key>=<value>`."""
    label = f"{key}={_label(value)}"
    own = is_base_value(base, key, value)
    extra = {} if seeds is None or own else {"train.seeds": seeds}
    if varies_twin(key) and not own:
        if base.data.source != "twin":
            raise ConfigError(f"--vary {key}: twin parameters vary the twin; data.source is '{base.data.source}'")
        extra["data.root"] = f"{base.data_root}__{label}"
    run_id = f"{base.resolved_run_id}__{label}"
    return load_config(base.profile, config_file, {**overrides, **key_values(key, value), **extra, "run_id": run_id})


def write_variant_twin(base: Config, config: Config, progress: bool | None) -> None:
    """`spl synth` of a variant's own twin (reused where it is complete with the same parameters)."""
    if config.data_root == base.data_root:
        return
    from spl.app.reproduce import ensure_twin

    ensure_twin(config, progress)


def _label(value) -> str:
    if isinstance(value, tuple):
        return "+".join(_label(v) for v in value)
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
    for stage in stages.upstream(through):
        module = importlib.import_module(stage.module)
        base_record = base.recorded(stage)
        same = base_record is not None and base_record.get("cache_key") == cache_key(stage, run, module)
        if same and base.cached(stage, base_record["cache_key"]) is not None:
            _link_stage(base, run, stage)
            linked.append(stage.name)
            continue
        run_stage(stage, run, progress=progress, figures=False)  # drawn when the variant is opened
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
    seeds: int | None = None,
) -> tuple[Path | None, list[Variant]]:
    """Run the base study and one variant per value; write and return the comparison table
    (None when `through` stops before 06_range_analysis: there is nothing to compare yet)."""
    overrides = dict(overrides or {})
    if seeds is not None and not 1 <= seeds <= base_config.train.seeds:
        raise ConfigError(f"--seeds {seeds}: expected 1 to the base run's train.seeds ({base_config.train.seeds})")
    last = stages.get(through)
    base = Run.create(base_config)
    for stage in stages.upstream(last):
        run_stage(stage, base, progress=progress)
    variants = []
    for value in values:
        config = variant_config(base_config, key, value, config_file, overrides, seeds)
        write_variant_twin(base_config, config, progress)
        variants.append(run_variant(base, config, value, last, progress))
    if stages.STAGES.index(last) < stages.STAGES.index(stages.EVALUATE):
        return None, variants  # nothing to compare before 06's recall tables
    table = comparison(base, key, variants, seeds)
    out = Path(report_root) / base_config.resolved_run_id / f"ablation_{key}.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(out, table)
    return out, variants


def comparison(base: Run, key: str, variants: list[Variant], seeds: int | None = None) -> pd.DataFrame:
    """One row per (value, method): the headline recall over training seeds 0..seeds-1 (all where
    None) and the paired difference against the base on the same queries."""
    config = base.config
    ev = config.evaluate
    stats = dict(n_resamples=ev.bootstrap, level=ev.ci, seed=config.seed)
    base_ranks = grid.headline_ranks(base, seeds)
    ks = list(ev.ks)
    rows = []
    for variant in variants:
        ranks = grid.headline_ranks(variant.run, seeds)
        same_queries = _same_queries(base_ranks, ranks)
        for method in _methods(variant.run, ranks):
            mine = ranks[ranks["method"] == method]
            train_seeds, draws = np.unique(mine["train_seed"]), np.unique(mine["seed"])
            out = {"key": key, "value": _label(variant.value), "run": variant.run.dir.name, "method": method}
            recall = summary.recall_row(mine, ks, train_seeds, draws, **stats)
            out.update({c: v for c, v in recall.items() if c == "n_query" or c.startswith("R@")})
            out["train_seeds"] = int((train_seeds >= 0).sum()) or None  # None: no training randomness
            out.update(_paired(base_ranks, ranks, method, ks, same_queries, stats))
            versus = _paired(ranks, base_ranks, REFERENCE, ks, same_queries, stats, base_method=method)
            out.update({f"{REFERENCE}_minus_{c[5:]}": v for c, v in versus.items()})  # base CL - this row
            out["linked_stages"] = " ".join(variant.linked)
            rows.append(out)
    return pd.DataFrame(rows)


def _methods(run: Run, ranks: pd.DataFrame) -> list[str]:
    """The run's evaluated methods in 06's order."""
    order = pd.read_csv(run.dir / stages.EVALUATE.name / "recall_overall.csv")["method"].drop_duplicates()
    return [m for m in order if m in set(ranks["method"])]


def _same_queries(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    keys = ["seed", "obs_id", "landmark_id"]
    return a[keys].drop_duplicates().sort_values(keys).to_numpy().tolist() == (
        b[keys].drop_duplicates().sort_values(keys).to_numpy().tolist()
    )


def _paired(
    base: pd.DataFrame,
    variant: pd.DataFrame,
    method: str,
    ks: list[int],
    same: bool,
    stats: dict,
    base_method: str | None = None,
) -> dict:
    """Variant's `method` - base's `base_method` (default the same method) on the same queries (NaN
    where the queries differ or the base has no such method)."""
    a, b = variant[variant["method"] == method], base[base["method"] == (base_method or method)]
    if not same or a.empty or b.empty:
        return {f"diff_R@{k}{s}": float("nan") for k in ks for s in ("", "_ci_low", "_ci_high")}
    seeds = (a["train_seed"].unique(), b["train_seed"].unique())
    draws, landmarks = a["seed"].unique(), a["landmark_id"].unique()
    cell = summary.paired_cell(a, b, ks, seeds, draws, landmarks, stats["n_resamples"], stats["level"], stats["seed"])
    cell.pop("n_query", None)
    return cell
