"""`spl report RUN_DIR`: one self-contained HTML report of a run (opens from disk, no Jupyter).

`reports/<run_id>/index.html` holds the summary: what was run on which data, the recall
tables next to the paper's, the key figures (embedded), stage timings from the manifest and
the resolved configuration. Each executed notebook is rendered beside it with nbconvert
(code hidden, images embedded) and linked from the summary.
"""

from __future__ import annotations

import base64
import html
import json
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from spl import stages
from spl.compute import machine
from spl.config import HEADLINE_PAIR
from spl.errors import SplError
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.atomic import write_text
from spl.stages.evaluate import summary
from spl.stages.evaluate.tables import matrix_style, paired_style, paper_style, sets_style, versus_style


class ReportError(SplError):
    """A run folder the report cannot be built from (a key figure missing, say)."""


STYLE = """
body { font-family: system-ui, -apple-system, Segoe UI, Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; line-height: 1.45; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ddd; padding-bottom: .2em; margin-top: 1.6em; }
table { border-collapse: collapse; font-size: .88em; margin: .6em 0; }
th, td { border: 1px solid #ccc; padding: .25em .55em; text-align: right; }
th { background: #f3f3f3; } td:first-child, th:first-child { text-align: left; }
tr.paper td { color: #666; background: #fafafa; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: .9em; color: #555; }
.note { background: #fff8e1; border-left: 4px solid #f0c040; padding: .5em .8em; }
pre { background: #f6f6f6; padding: .8em; overflow-x: auto; font-size: .82em; }
"""


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">'


def _table(frame: pd.DataFrame, paper_rows: pd.Series | None = None) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    body = []
    for i, (_, row) in enumerate(frame.iterrows()):
        cls = ' class="paper"' if paper_rows is not None and paper_rows.iloc[i] else ""
        cells = "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in row)
        body.append(f"<tr{cls}>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 1 else f"{value:.2f}"
    return str(value)


def render_notebook(notebook: Path, target: Path) -> None:
    """An executed notebook as standalone HTML with the code hidden."""
    import nbformat
    from nbconvert import HTMLExporter

    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True, exclude_output_prompt=True)
    body, _ = exporter.from_notebook_node(nbformat.read(notebook, as_version=4))
    write_text(target, body)


def key_figures(run: Run, manifest: dict) -> list[tuple[Path, str]]:
    """(path, caption) of every key figure of the stages this run has recorded, last stage first.

    A stage that ran must have written its key figures; one that is missing is an error naming
    it (never a report that silently lacks it).
    """
    found = []
    for stage in reversed(stages.STAGES):
        entry = manifest.get("stages", {}).get(stage.name)
        if entry is None:
            continue
        written = set(entry.get("figures", []))
        for figure in stage.key_figures:
            path = run.figure(stage, figure.file)
            if f"figures/{figure.file}" not in written:
                continue  # its condition does not hold for this run (no reference map, say)
            if not path.exists():
                raise ReportError(f"key figure {path} is missing: rerun `spl {stage.verb}` for {run.dir}")
            found.append((path, figure.caption))
    return found


def _recall_sections(run: Run) -> list[str]:
    """Tables I and II (beside the paper's), CL - SL paired, seen and unseen, other database sizes."""
    tables, size = catalog.recall_tables(run), run.config.evaluate.database_size
    few = run.config.evaluate.min_queries
    overall, by_range, paired = tables["recall_overall"], tables["recall_by_range"], tables["recall_paired"]
    parts = [
        '<p class="note">Our rows were measured on the data named above; the grey rows are the source paper\'s '
        "numbers on real NCLT (2012-05-26 / 2012-08-04, 359 landmarks), for reference only: different data, not a "
        "like-for-like comparison. Ours: mean over training seeds, draws and queries [95% hierarchical bootstrap "
        "interval over all three]; the spread of Recall@1 over training seeds and over draws; chance level.</p>"
    ]
    tests = run.config.test_sessions
    if run.path(stages.EVALUATE, "recall_sessions.csv").exists():  # runs made before N sessions have none
        parts.append(
            f"<h2>Test sessions</h2><p>The database is drawn from {run.config.train_session}; every test session has "
            "its own SPL queries against the same database draws. Recall@K [95% interval over training seeds, draws "
            "and queries] and CL − SL paired on each session's queries. The tables after this one show the first "
            f"test session, {tests[0]}.</p>" + _table(matrix_style(catalog.session_matrix(run), min_queries=few))
        )
    for table, title in (
        (overall, "Table I: Recall@K of SPL queries"),
        (by_range, "Table II: Recall@K by query range"),
    ):
        styled = paper_style(summary.headline(table, size), min_queries=few)
        parts.append(f"<h2>{title}</h2>" + _table(styled, styled["data"] != "ours"))
    if "cl" in set(overall["method"]):
        head_pairs = paired[(paired["database"] == size) & (paired["landmarks"] == "all")]
        parts.append(
            "<h2>Every method against CL</h2><p>SPL queries, headline database, all landmarks: Recall@K [95% "
            "interval], Recall@1 in each range bin (queries per draw), and CL minus the method on hit@1 on the "
            "same queries, paired [95% interval over training seeds, draws and queries].</p>"
            + _table(versus_style(summary.headline(by_range, size), head_pairs, min_queries=few))
        )
    cl_sl = paired[
        (paired["database"] == size)
        & (paired["method_a"] == HEADLINE_PAIR[0])
        & (paired["method_b"] == HEADLINE_PAIR[1])
    ]
    if len(cl_sl):
        parts.append(
            "<h2>CL − SL, paired on the same queries</h2><p>Difference of hit@K in percentage points "
            "[95% interval over training seeds, draws and queries]; McNemar's exact test on hit@1 per "
            "(training seed, draw).</p>" + _table(paired_style(cl_sl, min_queries=few))
        )
    titles = {
        "seen": "Landmarks seen in training",
        "unseen": "Landmarks unseen in training (interleaved tracks)",
        summary.NEW_AREA: "Landmarks of the held-out area (train.split: region)",
        summary.UNSEEN_SESSION: f"Every landmark: the encoders trained on {run.config.encoder_session} (train.session)",
    }
    for subset, title in titles.items():
        rows = overall[(overall["database"] == size) & (overall["landmarks"] == subset)]
        if rows.empty:  # a run has the subsets of its split only
            continue
        parts.append(f"<h2>{title}</h2>" + _table(paper_style(rows, with_paper=False, min_queries=few)))
    held = catalog.all_query_tables(run)
    if held is not None and len(held["recall_all_queries_paired"]):
        rows = held["recall_all_queries_paired"]
        rows = rows[(rows["database"] == size) & (rows["range_bin"] == summary.ALL)]
        parts.append(
            "<h2>CL − SL with any observation as the query</h2><p>Every landmark subset, the query any "
            "observation of the landmark in the test session (the <i>all</i> query set): for subsets whose SPL "
            "queries are too few for an interval.</p>" + _table(paired_style(rows, min_queries=few))
        )
    parts += _breakdown_section(run, tables, few)
    for extra in run.config.evaluate.extra_database_sizes:
        styled = paper_style(summary.headline(overall, extra), min_queries=few)
        parts.append(
            f"<h2>Database of {extra} landmarks (the paper's size)</h2>" + _table(styled, styled["data"] != "ours")
        )
    return parts


BREAKDOWN = (
    (
        "recall_grid.png",
        "Recall@1 of every method in each cell of range (columns) by points on the pole (rows), "
        "from queries drawn by point count, with the queries per draw in brackets; the last panel is CL - SL paired "
        "on the same queries, with its 95% interval. Hatched cells have too few queries for a number.",
    ),
    (
        "recall_breakdown_curves.png",
        "The two one-dimensional views: Recall@1 against range for the point band "
        "with the most usable cells, and against point count for the range bin with the most (95% intervals).",
    ),
)


def _breakdown_section(run: Run, tables: dict, few: int) -> list[str]:
    """The robustness breakdown: recall per query set, the range x point-count grid, the curves."""
    parts = [
        "<h2>Robustness breakdown</h2><p>Range and sparsity are confounded (a far pole is also a sparse one), "
        "so queries are also drawn by point count, against the same database draws: <i>spl</i> (the paper's, "
        f"fewer than {run.config.track.spl_max_points} points), <i>all</i> (any observation) and one set per "
        "point band.</p>",
        _table(sets_style(tables["recall_sets"], few)),
    ]
    recorded = set((run.recorded(stages.EVALUATE) or {}).get("figures", []))
    for name, sentence in BREAKDOWN:
        path = run.figure(stages.EVALUATE, name)
        if not path.exists():
            if f"figures/{name}" in recorded:
                raise ReportError(f"figure {path} is missing: rerun `spl {stages.EVALUATE.verb}` for {run.dir}")
            continue
        parts.append(f"<figure>{_img(path)}<figcaption>{html.escape(sentence)}</figcaption></figure>")
    return parts


def _ablation_sections(out: Path) -> list[str]:
    """Every `spl ablate` table written for this run (reports/<run id>/ablation_<key>.csv)."""
    parts = []
    for path in sorted(out.glob("ablation_*.csv")):
        table = pd.read_csv(path)
        if table.empty:
            continue
        key = str(table["key"].iloc[0])
        plain = ("value", "method", "n_query", "train_seeds")
        versus = ("cl_minus_R@1", "cl_minus_R@1_ci_low", "cl_minus_R@1_ci_high")
        shown = [c for c in table.columns if c in plain + versus or c.startswith(("R@", "diff_R@"))]
        shown = [c for c in shown if not c.endswith(("_seed_std", "_draw_std")) and not c.startswith("chance")]
        parts.append(
            f"<h2>Ablation: {html.escape(key)}</h2><p>One study variant per value (<code>spl ablate</code>), "
            "every unchanged stage reused from this run; SPL queries, headline database, all landmarks; "
            "diff: the variant minus this run's value on the same queries, with its 95% interval over "
            "training seeds, draws and landmarks; cl_minus: this run's CL minus the row, paired the same way. "
            f"Table: <code>{html.escape(path.name)}</code>.</p>" + _table(table[shown])
        )
    return parts


def _sensitivity_section(out: Path, min_queries: int) -> list[str]:
    """The verdict on every twin variant (reports/<run id>/sensitivity.csv, written by
    scripts/sensitivity_table.py with this run as the reference)."""
    path = out / "sensitivity.csv"
    if not path.exists():
        return []
    from spl.app import sensitivity

    table = pd.read_csv(path)
    table["change"] = table["change"].fillna("")
    verdict = sensitivity.survives(table)
    agree = (
        f"Every variant reaches the same conclusion on CL − SL: {next(iter(set(verdict['per_variant'].values())))}."
        if verdict["all_agree"]
        else "The variants do not agree on CL − SL: "
        + "; ".join(f"{html.escape(k)}: {html.escape(v)}" for k, v in verdict["per_variant"].items())
        + "."
    )
    return [
        "<h2>The verdict under the twin's known errors</h2><p>The whole study on twin variants, this run's "
        "twin first; ×real: the variant's twin median over the real NCLT scan's value (01's scorecard, first "
        "test session); SPL queries of the first test session at the headline database; CL − SL paired on "
        "each variant's own queries with its 95% interval over the training seeds shown, draws and queries. "
        "Variants' queries differ, so rows are compared by their conclusions, not paired with each other. "
        f"{agree} Table: <code>{html.escape(path.name)}</code>.</p>",
        _table(sensitivity.formatted(table, min_queries)),
    ]


def _construction_section(out: Path, min_queries: int) -> list[str]:
    """The construction crossing (reports/<run id>/construction_cells.csv and construction_effects.csv,
    written by scripts/construction_table.py for any set of runs)."""
    cells_path, effects_path = out / "construction_cells.csv", out / "construction_effects.csv"
    if not cells_path.exists():
        return []
    from spl.app import construction

    parts = [
        "<h2>What decides the verdict: the dataset's construction</h2><p>One whole study per detector × "
        "local-map extent on the same twin; CL − SL paired on each cell's own queries (queries per draw in "
        "brackets). Cells share no query, so a factor's effect (the change of CL − SL) has its interval from "
        f"the cells' independent bootstrap replicates. Tables: <code>{cells_path.name}</code>, "
        f"<code>{effects_path.name}</code>.</p>",
        _table(construction.formatted(pd.read_csv(cells_path), min_queries)),
    ]
    if effects_path.exists():
        effects = pd.read_csv(effects_path)
        if len(effects):
            parts.append(_table(construction.effects_formatted(effects)))
    caption = "CL − SL per construction and each factor's effect, 95% intervals."
    return parts + _figure(out / "construction.png", caption)


def _fidelity_section(run: Run) -> list[str]:
    """The twin's sessions against the real NCLT scan (01's scorecard), where the sessions are the twin's."""
    held = catalog.fidelity(run)
    if held is None:
        return []
    from spl.datasets import fidelity

    parts = [
        "<h2>The twin against the real sensor</h2><p>Every statistic the project can compare with real data, "
        f"for each twin session (median over {int(held[0]['scans'].iloc[0])} evenly spaced scans) against "
        f"{html.escape(fidelity.REAL_SOURCE)}; ratio = twin / real. Return shares are returns per firing in the "
        "azimuths outside the robot's blocked rear sector and fixture. One real scan is the reference: a ratio "
        "says how far the twin's typical scan is from it, not from a real session's spread. Polex detection "
        "statistics against real Polex output, where a run has them, follow below.</p>",
        _table(fidelity.wide(held[0])),
    ]
    caption = "Returns per firing of every laser: each twin session against the real NCLT scan."
    return parts + _figure(run.figure(stages.DECODE, "fidelity_per_laser.png"), caption)


def _real_polex_section(run: Run) -> list[str]:
    """This run's detections against real Polex output on the same NCLT session (where shipped)."""
    held = catalog.polex_vs_real(run)
    if held is None:
        return []
    method, extent = held["method"].iloc[0], held["extent"].iloc[0]
    parts = [
        "<h2>Pole detection against real Polex output</h2><p>This run's detector "
        f"(<code>{html.escape(method)}</code>, {html.escape(extent)}) on the session beside Polex's own output on "
        "the real NCLT session (spl/data/nclt_polex): poles per local map, their range from the robot, and each "
        "session map against the PRBonn ground-truth poles (1:1 within 1 m). "
        + ("" if method == "polex" else "A different detector: like is compared with like with detect.method polex.")
        + "</p>",
        _table(held.drop(columns=["method", "extent"])),
    ]
    caption = "Range from the robot and poles per local map: this run against real Polex output."
    return parts + _figure(run.figure(stages.DETECT, "polex_vs_real.png"), caption)


def _sweep_section(run: Run) -> list[str]:
    """The range sweep (twin only): recall against distance, the effective range, what the sensor saw."""
    if not run.path(stages.RANGE_SWEEP, "recall_by_distance.csv").exists():
        return []
    from spl.stages.sweep.tables import distance_style, effective_style

    tables = catalog.sweep_tables(run)
    recall = tables["recall_by_distance"]
    if recall.empty:
        return []
    sweep = run.config.sweep
    parts = [
        "<h2>Range sweep: the same landmarks from chosen distances</h2><p>Every swept landmark (a true pole of the "
        f"twin) observed from {', '.join(f'{d:g}' for d in sweep.distances_m)} m at {sweep.bearings} bearings each, "
        "on free ground of the test-session world, everything else held fixed; the observations are cut and imaged "
        "as the study does, centred on the true pole centre (below) or on the centre the detector finds in that scan "
        "(a miss where it finds none), and ranked against 06's database draws. Recall@K [95% interval over training "
        "seeds, draws and landmarks]; CL − SL paired on the same sweep queries.</p>",
        _table(distance_style(recall, "true", paired=tables.get("paired_by_distance"))),
        "<p>Effective range: where Recall@1 first falls below half its value at the nearest distance "
        f"(&gt; {max(sweep.distances_m):g} m: never within the sweep), and the range to half of the curve's peak.</p>",
        _table(effective_style(tables["effective_range"], sweep.distances_m)),
    ]
    caption = (
        "Points on the pole per sweep observation against distance, beside the SPL threshold; shares "
        "detected, with a clear line of sight, and SPL."
    )
    return parts + _figure(run.figure(stages.RANGE_SWEEP, "points_by_distance.png"), caption)


def _localize_section(run: Run) -> list[str]:
    """Global localization from the poles in view: success per method and view, paired, the recall it needs."""
    if not run.path(stages.LOCALIZE, "localize_summary.csv").exists():
        return []
    from spl.stages.localize.tables import paired_style, recall_needed, summary_style, wrong_fix_style

    tables = catalog.localize_tables(run)
    if tables["summary"].empty:
        return []
    lc = run.config.localize
    thresholds = list(lc.success_m)
    middle = sorted(thresholds)[len(thresholds) // 2]
    parts = [
        "<h2>Localization: is the recall enough to find the robot?</h2><p>At places every "
        f"{lc.stride_m:g} m along each test session's route, every pole the robot observes there (all, or only the "
        f"SPL ones) gets its top {lc.top_k} landmarks by each method; RANSAC over pairs of these correspondences "
        f"(inliers within {lc.inlier_m:g} m, at least {lc.min_inliers} for a fix) gives a 2-D pose. The geometry-only "
        "baseline takes candidates from pole constellations alone. Success: a fix within the distance and 5 deg of "
        "the scan's pose; % of places [95% interval over training seeds, database draws and places].</p>",
    ]
    for session in run.config.test_sessions:
        parts += [f"<h3>{html.escape(session)}</h3>", _table(summary_style(tables["summary"], thresholds, session))]
        if not tables["paired"].empty:
            parts.append(_table(paired_style(tables["paired"], thresholds, session)))
    if not tables["wrong_fix"].empty:
        parts.append(
            "<p>A robot cares more about a wrong fix than a missed one: accepting a fix only when its inliers "
            "exceed the best other pose's by a margin trades success for fewer wrong fixes (pooled over "
            "training seeds, draws and places; the curves in the figure below).</p>"
            + "".join(_table(wrong_fix_style(tables["wrong_fix"], s)) for s in run.config.test_sessions)
        )
    sentences = recall_needed(tables["breakdown"], tables["summary"], middle, lc.top_k)
    parts += [f"<p>{html.escape(s)}</p>" for s in sentences]
    caption = "Paired differences of success on the same places (CL - SL, every method - geometry)."
    parts += _figure(run.figure(stages.LOCALIZE, "localize_paired.png"), caption)
    caption = "Success against wrong fixes as a fix is accepted only above a confidence margin."
    return parts + _figure(run.figure(stages.LOCALIZE, "localize_confidence.png"), caption)


def _figure(path: Path, caption: str) -> list[str]:
    """An embedded figure with its caption, or nothing where the run has not written it."""
    if not path.exists():
        return []
    return [f"<figure>{_img(path)}<figcaption>{html.escape(caption)}</figcaption></figure>"]


def build_report(run_dir: str | Path, out_root: str | Path = "reports") -> Path:
    """Write reports/<run_id>/index.html (+ one HTML page per executed notebook)."""
    run_dir = Path(run_dir).resolve()
    run = Run.open(run_dir)
    manifest = json.loads((run_dir / "manifest.json").read_text())
    config_text = (run_dir / "config.yaml").read_text()
    out = Path(out_root) / manifest.get("run_id", run_dir.name)
    out.mkdir(parents=True, exist_ok=True)
    parts = [f"<h1>SPL study: run <code>{html.escape(manifest.get('run_id', run_dir.name))}</code></h1>"]

    import yaml

    cfg = yaml.safe_load(config_text)
    data = cfg["data"]
    source = "the NCLT twin (a simulation built from real NCLT geometry)" if data["source"] == "twin" else "NCLT"
    git = manifest.get("git", {})
    train, tests = run.config.train_session, run.config.test_sessions
    encoders = run.config.encoder_session
    sessions = f"database session {html.escape(train)}" + (
        f", encoders trained on {html.escape(encoders)}" if encoders != train else " (the encoders' too)"
    )
    parts.append(
        f"<p>Profile <b>{html.escape(manifest.get('profile', ''))}</b> on {source}: {sessions}, "
        f"test session{'s' if len(tests) > 1 else ''} {html.escape(', '.join(tests))}; "
        f"seed {manifest.get('seed')}; "
        f"code {html.escape(str(git.get('commit')))}{' (uncommitted changes)' if git.get('dirty') else ''}; "
        f"report written {datetime.now(UTC).isoformat(timespec='seconds')}.</p>"
    )
    keys = sorted({entry.get("platform_key") or "not recorded" for entry in manifest.get("stages", {}).values()})
    if "platform" in manifest:
        parts.append(
            f"<p>Computed on {html.escape(machine.summary(manifest['platform']))}"
            + (f" (stages on platforms {html.escape(', '.join(keys))})" if len(keys) > 1 else "")
            + "; what this machine's numbers share with another's: docs/reproducibility.md.</p>"
        )
    analysis = run_dir / stages.EVALUATE.name
    if (analysis / "recall_overall.csv").exists():
        parts += _recall_sections(run)
    else:
        parts.append(
            f'<p class="note">This run has no {stages.EVALUATE.name} results yet: the recall tables '
            "appear once every stage has run.</p>"
        )
    parts += _sweep_section(run)
    parts += _localize_section(run)
    parts += _ablation_sections(out)
    parts += _sensitivity_section(out, run.config.evaluate.min_queries)
    parts += _construction_section(out, run.config.evaluate.min_queries)
    detect_summary = run.path(stages.DETECT, "score_summary.parquet")
    if detect_summary.exists():
        parts.append("<h2>Pole detection against the reference map</h2>" + _table(pd.read_parquet(detect_summary)))
    parts += _fidelity_section(run)
    parts += _real_polex_section(run)
    figures = key_figures(run, manifest)
    if figures:
        parts.append("<h2>Key figures</h2>")
        parts += [f"<figure>{_img(p)}<figcaption>{html.escape(c)}</figcaption></figure>" for p, c in figures]
    recorded = manifest.get("stages", {})
    if recorded:
        timing = pd.DataFrame(
            [
                {
                    "stage": s,
                    "seconds": v.get("seconds"),
                    "figure seconds": v.get("figure_seconds"),
                    "peak memory (GB)": round(v.get("peak_rss_bytes", 0) / 1e9, 2) if v.get("peak_rss_bytes") else None,
                    "reused": v.get("reused"),
                    "finished": v.get("finished"),
                }
                for s, v in recorded.items()
            ]
        )
        parts.append("<h2>Stages</h2>" + _table(timing))
        skipped = {
            s: v.get("skipped", {}).get("counts") for s, v in recorded.items() if v.get("skipped", {}).get("counts")
        }
        skipped = {s: c for s, c in skipped.items() if any(c.values())}
        if skipped:
            listing = html.escape(json.dumps(skipped, indent=1))
            parts.append(f"<p>Skipped inputs (counted, not silently dropped):</p><pre>{listing}</pre>")
    notebooks = sorted((run_dir / "notebooks").glob("*.ipynb"))
    if notebooks:
        links = []
        for nb in notebooks:
            render_notebook(nb, out / f"{nb.stem}.html")
            links.append(f'<li><a href="{nb.stem}.html">{html.escape(nb.stem)}</a></li>')
        parts.append("<h2>Executed notebooks</h2><ul>" + "".join(links) + "</ul>")
    parts.append(f"<h2>Configuration</h2><pre>{html.escape(config_text)}</pre>")
    versions = manifest.get("versions", {})
    parts.append("<h2>Environment</h2><pre>" + html.escape(json.dumps(versions, indent=1)) + "</pre>")
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>SPL study report</title>"
        f"<style>{STYLE}</style></head><body>{''.join(parts)}</body></html>"
    )
    index = out / "index.html"
    write_text(index, page)
    return index
