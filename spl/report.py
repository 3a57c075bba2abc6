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
from spl.artifacts import Run, write_text
from spl.errors import SplError
from spl.evaluate.tables import paper_style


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
    parts.append(
        f"<p>Profile <b>{html.escape(manifest.get('profile', ''))}</b> on {source}: sessions "
        f"{html.escape(', '.join(data['sessions']))} (train, test); seed {manifest.get('seed')}; "
        f"code {html.escape(str(git.get('commit')))}{' (uncommitted changes)' if git.get('dirty') else ''}; "
        f"report written {datetime.now(UTC).isoformat(timespec='seconds')}.</p>"
    )
    analysis = run_dir / stages.EVALUATE.name
    if (analysis / "recall_overall.csv").exists():
        parts.append(
            '<p class="note">Our rows were measured on the data named above; the grey rows are the '
            "source paper's numbers on real NCLT (2012-05-26 / 2012-08-04, 359 landmarks), for "
            "reference only: different data, not a like-for-like comparison. Ours: mean ± std over "
            "the draws [95% bootstrap interval].</p>"
        )
        for name, title in (
            ("recall_overall", "Table I: Recall@K of SPL queries"),
            ("recall_by_range", "Table II: Recall@K by query range"),
        ):
            styled = paper_style(pd.read_csv(analysis / f"{name}.csv"))
            parts.append(f"<h2>{title}</h2>" + _table(styled, styled["data"] != "ours"))
    else:
        parts.append(
            f'<p class="note">This run has no {stages.EVALUATE.name} results yet: the recall tables '
            "appear once every stage has run.</p>"
        )
    detect_summary = run.path(stages.DETECT, "score_summary.parquet")
    if detect_summary.exists():
        parts.append("<h2>Pole detection against the reference map</h2>" + _table(pd.read_parquet(detect_summary)))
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
