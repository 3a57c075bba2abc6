"""The study's results as Markdown, written from runs (never typed in).

    python scripts/results.py RUN_DIR [RUN_DIR ...] > docs/results.md
    python scripts/results.py --snapshot docs/runs RUN_DIR [RUN_DIR ...]   # keep what the tables read
    python scripts/results.py --write                                     # docs/results.md and README from docs/runs

Each RUN_DIR is a run folder (`runs/paper`) or its snapshot: the files these tables read, copied
byte for byte (`config.yaml`, `manifest.json`, 06's recall tables, 08's localization tables) into
`docs/runs/<run_id>/`, so the committed docs can be re-rendered and checked without the run's
gigabytes. `--write` renders every snapshot under docs/runs into docs/results.md and the
README's headline block (between its `results:headline` markers); `tests/test_results_doc.py`
fails when either differs from what the snapshots give.

Every number comes from the run's CSV files and manifest, through the same formatting the HTML
report uses (`spl.stages.evaluate.tables`, `spl.stages.localize.tables`); each run is stamped with its commit,
its platform key and its mode.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

# isort: off
import spl  # noqa: F401  (first: SPL_PORTABLE=1 caps NumPy as it loads)
import pandas as pd

# isort: on

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOTS = ROOT / "docs" / "runs"
RESULTS = ROOT / "docs" / "results.md"
README = ROOT / "README.md"
SENSITIVITY = ROOT / "docs" / "sensitivity.csv"
CONSTRUCTION = ROOT / "docs" / "construction_cells.csv"
WINDOW = ROOT / "docs" / "localize_window.csv"
#: The paper's claim: CL ahead on sparse poles 5-10 m away; the sweep's cells that test it.
SPARSE_RANGE, SPARSE_BANDS = "(5, 10]", ("1-5", "6-10")
BEGIN, END = "<!-- results:headline (scripts/results.py --write) -->", "<!-- /results:headline -->"

#: What a snapshot keeps of a run, relative to its folder (a file the run lacks is left out).
KEPT = (
    "config.yaml",
    "manifest.json",
    "06_range_analysis/recall_overall.csv",
    "06_range_analysis/recall_by_range.csv",
    "06_range_analysis/recall_paired.csv",
    "07_range_sweep/paired_by_points.csv",
    "07_range_sweep/recall_by_points.csv",
    "07_range_sweep/occluded_placement.csv",
    "07_range_sweep/figures/paired_by_points.png",
    "08_localize/localize_summary.csv",
    "08_localize/localize_paired.csv",
    "08_localize/localize_breakdown.csv",
    "08_localize/localize_wrong_fix.csv",
    "08_localize/localize_first_fix.csv",
    "08_localize/localize_versus_geometry.csv",
    "08_localize/figures/localize_vs_geometry.png",
)


def markdown(frame: pd.DataFrame) -> str:
    """A pipe table of a styled frame (every cell already a string, or a number written as is)."""
    if frame.empty:
        return "(no rows)\n"
    cells = [[str(c) for c in frame.columns]] + [[_text(v) for v in row] for row in frame.itertuples(index=False)]
    lines = ["| " + " | ".join(cells[0]) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(row) + " |" for row in cells[1:]]
    return "\n".join(lines) + "\n"


def _text(value) -> str:
    return "" if value is None or (isinstance(value, float) and pd.isna(value)) else str(value).replace("|", "/")


class RunResults:
    """One run's tables, read as the report reads them."""

    def __init__(self, run_dir: Path):
        from spl.runs import catalog
        from spl.runs.artifacts import Run

        self.dir = Path(run_dir)
        self.run = Run.open(self.dir)
        self.manifest = json.loads((self.dir / "manifest.json").read_text())
        self.config = self.run.config
        self.size = self.config.evaluate.database_size
        self.few = self.config.evaluate.min_queries
        self.tables = {
            name: catalog.of_session(pd.read_csv(self.dir / "06_range_analysis" / f"{name}.csv"), self.run)
            for name in ("recall_overall", "recall_by_range", "recall_paired")
        }
        self.localize = (
            catalog.localize_tables(self.run) if (self.dir / "08_localize" / "localize_summary.csv").exists() else None
        )
        sweep = self.dir / "07_range_sweep" / "paired_by_points.csv"
        self.sparse = pd.read_csv(sweep) if sweep.exists() else None  # 07's CL - SL by range x points
        recall = sweep.with_name("recall_by_points.csv")
        self.sparse_recall = pd.read_csv(recall) if recall.exists() else None
        self.upstream: str | None = None  # the run whose 01-07 this one's 08 read, where only 08 is its own
        self.localized_in: str | None = None  # the run whose 08 stands in for this one's (see `load`)

    @property
    def run_id(self) -> str:
        return self.manifest.get("run_id", self.dir.name)

    def stamp(self) -> str:
        from spl.compute import machine

        git = self.manifest.get("git", {})
        platform = self.manifest.get("platform")
        mode = platform.get("mode", machine.mode(platform)) if platform else "not recorded"
        key = platform["key"] if platform else "not recorded"
        commit = str(git.get("commit", "not recorded"))[:7] + (" with uncommitted changes" if git.get("dirty") else "")
        return (
            f"profile `{self.manifest.get('profile')}`, commit `{commit}`, platform key `{key}`, {mode} mode, "
            f"run updated {self.manifest.get('updated', 'not recorded')}"
        )

    def construction(self) -> str:
        detect, config = self.config.detect, self.config
        if detect.extent == "square":
            text = f"detector `{detect.method}` in {detect.square_m:g} × {detect.square_m:g} m squares"
        else:
            text = f"detector `{detect.method}` in a {detect.max_range:g} m disc"
        if config.data.source == "twin" and config.twin.scan_stride == 1:
            text += ", every 10 Hz scan tracked"
        if config.track.view_spacing_m > 0:
            text += f", one view per {config.track.view_spacing_m:g} m of travel"
        return text

    def _headline(self, name: str) -> pd.DataFrame:
        from spl.stages.evaluate import summary

        return summary.headline(self.tables[name], self.size)

    def cl_sl(self, landmarks: str = "all", range_bin: str = "all") -> pd.Series | None:
        from spl.config import HEADLINE_PAIR

        paired = self.tables["recall_paired"]
        rows = paired[
            (paired["database"] == self.size)
            & (paired["method_a"] == HEADLINE_PAIR[0])
            & (paired["method_b"] == HEADLINE_PAIR[1])
            & (paired["landmarks"] == landmarks)
            & (paired["range_bin"] == range_bin)
        ]
        return rows.iloc[0] if len(rows) else None

    def verdict_row(self) -> dict[str, str]:
        """One line of the across-runs table: the data, SL and CL R@1 and CL - SL paired."""
        from spl.stages.evaluate.tables import recall_cell

        overall = self._headline("recall_overall").set_index("method")
        row = {
            "run": self.run_id,
            "construction": self.construction(),
            "landmarks": f"{int(overall['database_entries'].iloc[0])}",
            "SPL queries per draw": f"{overall['n_query'].iloc[0]:.1f}",
        }
        for method in ("sl", "cl"):
            row[f"{method.upper()} R@1"] = recall_cell(overall.loc[method], 1) if method in overall.index else "not run"
        for label, landmarks, range_bin in (("all", "all", "all"), ("unseen", "unseen", "all")):
            row[f"CL − SL, {label}"] = self._difference(self.cl_sl(landmarks, range_bin))
        five_ten = self.cl_sl("all", "(5, 10] m")
        row["CL − SL, (5, 10] m"] = self._difference(five_ten, with_count=True)
        pair = self.cl_sl()
        row["McNemar b / c"] = "" if pair is None else f"{pair['mcnemar_b']} / {pair['mcnemar_c']}"
        row["verdict"] = self.verdict(pair)
        row.update(self.localization_cells())
        return row

    def verdict(self, pair: pd.Series | None) -> str:
        """What the interval of CL - SL over all landmarks supports."""
        if pair is None or pair["n_query"] < self.few:
            return "too few queries"
        if pair["diff_R@1_ci_high"] < 0:
            return "SL ahead"
        if pair["diff_R@1_ci_low"] > 0:
            return "CL ahead"
        return "no difference shown"

    def localization_cells(self) -> dict[str, str]:
        """Success of SL, CL and geometry alone at the middle threshold, every pole in view and SPL poles only."""
        from spl.stages.localize import summary

        middle = sorted(self.config.localize.success_m)[len(self.config.localize.success_m) // 2]
        name = f"fixed within {middle:g} m: SL / CL / geometry, every pole in view; SPL poles only"
        if self.localize is None or self.localize["summary"].empty:
            return {name: "not run"}
        table = self.localize["summary"]
        table = table[table["session"] == self.config.test_sessions[0]].set_index(["view", "method"])
        column = summary.success_column(middle)

        def cell(view: str, method: str) -> str:
            if (view, method) not in table.index:
                return "–"
            value = table.loc[(view, method), column]
            return "too few" if pd.isna(value) else f"{value:.1f}"

        views = [" / ".join(cell(view, m) for m in ("sl", "cl", summary.GEOMETRY)) for view in ("all", "spl")]
        where = f" (08 of `{self.localized_in}`)" if self.localized_in else ""
        return {name: "; ".join(views) + where}

    def _difference(self, r: pd.Series | None, with_count: bool = False) -> str:
        if r is None:
            return "not paired"
        if r["n_query"] < self.few:
            return f"too few ({r['n_query']:.1f})"
        text = f"{r['diff_R@1']:+.2f} [{r['diff_R@1_ci_low']:+.1f}, {r['diff_R@1_ci_high']:+.1f}]"
        return text + (f" ({r['n_query']:.1f})" if with_count else "")

    def sparse_cell(self, variant: str, band: str, range_bin: str = SPARSE_RANGE) -> str:
        """07's CL - SL Recall@1 in one range bin and band of points on the pole, with its queries per draw."""
        if self.sparse is None:
            return "not run"
        rows = _range_cells(self.sparse, variant, [band], range_bin)
        if rows.empty:
            return "not swept"
        r = rows.iloc[0]
        if bool(r["too_few"]):
            return f"too few ({r['n_query']:.0f} queries per draw)"
        return (
            f"{r['diff_R@1']:+.2f} [{r['diff_R@1_ci_low']:+.1f}, {r['diff_R@1_ci_high']:+.1f}] "
            f"({self._sparse_recalls(variant, band, range_bin)}{r['n_query']:.0f} queries per draw)"
        )

    def _sparse_recalls(self, variant: str, band: str, range_bin: str) -> str:
        """'SL 12.0 %, CL 9.2 %; ' for one of 07's cells, from recall_by_points.csv ('' without it)."""
        from spl.config import HEADLINE_PAIR

        if self.sparse_recall is None:
            return ""
        rows = _range_cells(self.sparse_recall, variant, [band], range_bin).set_index("method")
        found = [m for m in reversed(HEADLINE_PAIR) if m in rows.index]
        return ", ".join(f"{m.upper()} {rows.loc[m, 'R@1']:.1f} %" for m in found) + "; " if found else ""

    def sparse_answer(self, variant: str = "true") -> str:
        """What 07's sparse (5, 10] m cells of one variant support, all bands together."""
        from spl.config import HEADLINE_PAIR

        rows = _range_cells(self.sparse, variant, SPARSE_BANDS)
        if len(rows) < len(SPARSE_BANDS) or rows["too_few"].astype(bool).any():
            return "too few queries to say"
        if self.sparse_recall is not None:
            cells = _range_cells(self.sparse_recall, variant, SPARSE_BANDS)
            cells = cells[cells["method"].isin(HEADLINE_PAIR)]
            if len(cells) and (cells["R@1"] < 1.0).all():
                return "not testable: both identify under 1 % of them (the run's detector finds almost none)"
        if (rows["diff_R@1_ci_high"] < 0).all():
            return "no, SL is ahead"
        if (rows["diff_R@1_ci_low"] > 0).all():
            return "yes, CL is ahead"
        return "no difference shown"

    def sparse_sentence(self) -> str:
        """The paper's claim put to 07: CL - SL on poles with few points in (5, 10] m, made sparse by occluders."""
        if self.sparse is None:
            return ""
        bands = " and ".join(f"{b}" for b in SPARSE_BANDS)
        true = ", ".join(f"{band} points {self.sparse_cell('true', band)}" for band in SPARSE_BANDS)
        detected = ", ".join(f"{band} points {self.sparse_cell('detected', band)}" for band in SPARSE_BANDS)
        sample = self.config.sweep.max_landmarks
        sweep = f"range sweep (a seeded sample of {sample} landmarks)" if sample else "range sweep"
        return (
            f"  Is CL better than SL on sparse poles at 5–10 m? On its {sweep}, where occluders leave poles in "
            f"{SPARSE_RANGE} m {bands} points: {self.sparse_answer('true')} at the true centre (CL − SL Recall@1 "
            f"{true}); at the detected centre, {self.sparse_answer('detected')} ({detected}).\n"
        )

    def localization_sentence(self) -> str:
        """Does a pole descriptor help a robot localize, and where (08): SL and CL verified against the
        map less geometry alone on the same places, per view, and the ambiguity cells where one leads."""
        if self.localize is None or self.localize["paired"].empty or self.localized_in:
            return ""
        from spl.stages.localize import summary
        from spl.stages.localize.tables import VERSUS_SHOWN, VIEW_NAMES, bin_label

        session, lc = self.config.test_sessions[0], self.config.localize
        middle = sorted(lc.success_m)[len(lc.success_m) // 2]
        column = f"diff_{summary.success_column(middle)}"
        paired = self.localize["paired"]
        paired = paired[(paired["session"] == session) & (paired["method_b"] == summary.GEOMETRY)]
        views = []
        for view in lc.views:
            rows = paired[(paired["view"] == view) & paired["method_a"].isin(VERSUS_SHOWN)]
            cells = [
                f"{r['method_a']} {r[column]:+.1f} [{r[column + '_ci_low']:+.1f}, {r[column + '_ci_high']:+.1f}]"
                for _, r in rows.iterrows()
            ]
            if cells:
                views.append(f"{VIEW_NAMES.get(view, view)}, " + ", ".join(cells) + self._at_budget(view))
        versus = self.localize.get("versus_geometry", pd.DataFrame())
        where = ""
        if not versus.empty:
            shown = versus[
                (versus["session"] == session) & versus["method"].isin(VERSUS_SHOWN) & ~versus["too_few"].astype(bool)
            ]
            ahead = shown[shown["ci_low"] > 0]
            behind = shown[shown["ci_high"] < 0]
            listed = "; ".join(
                f"{r.method}, {VIEW_NAMES.get(r.view, r.view)}, {r.by.replace('_', ' ')} "
                f"{bin_label(r.by, r.bin_low, r.bin_high)}: {r.diff:+.1f} [{r.ci_low:+.1f}, {r.ci_high:+.1f}]"
                for r in ahead.itertuples()
            )
            where = (
                f"; of {len(shown)} cells of poles in view, regularity, SPL share and range with enough places, a "
                f"descriptor leads geometry in {len(ahead)}"
                + (f" ({listed})" if listed else "")
                + f" and trails it in {len(behind)}"
            )
        window = f", poles of the last {lc.window_m:g} m" if lc.window_m else ", one scan's poles"
        return (
            f"  Does a pole descriptor help a robot localize? Fixed within {middle:g} m, verified against the map, "
            f"less pole geometry alone on the same places ({len(lc.views)} views{window}), percentage points: "
            + "; ".join(views)
            + where
            + ".\n"
        )

    def _at_budget(self, view: str, budget: float = 1.0) -> str:
        """The success each shown method and geometry keep when only fixes above the margin that holds
        wrong fixes to `budget` % are accepted (08's wrong_fix table, pooled, no interval)."""
        from spl.stages.localize import summary
        from spl.stages.localize.tables import VERSUS_SHOWN

        table = self.localize["wrong_fix"]
        if table.empty:
            return ""
        table = table[(table["session"] == self.config.test_sessions[0]) & (table["view"] == view)]
        table = table.set_index("method")[f"success_at_wrong_{budget:g}pct"]
        shown = [m for m in (*VERSUS_SHOWN, summary.GEOMETRY) if m in table.index]
        cells = ", ".join(f"{m} {'never' if pd.isna(table[m]) else f'{table[m]:.1f} %'}" for m in shown)
        return f" (accepting only fixes with wrong fixes held to {budget:g} %, pooled: {cells})"

    def sweep_section(self) -> list[str]:
        if self.sparse is None:
            return []
        from spl.stages.sweep.tables import placement_style, points_grid_style

        parts = [
            "### Sparse at every distance: the range sweep behind occluders (07)\n",
            "The same landmarks from chosen distances, and the first bearing of each cast again behind a wall and a "
            "corner placed to leave the pole about each share of its returns (points: what the cast gave). "
            "CL − SL Recall@1, paired, percentage points [95 % interval] (queries per draw), clear and occluded "
            "observations together, by range bin and points on the pole.\n",
        ]
        for variant, name in (("true", "true centre"), ("detected", "detected centre (the run's detector)")):
            parts += [f"{name}:\n", markdown(points_grid_style(self.sparse, variant))]
        figure = self.dir / "07_range_sweep" / "figures" / "paired_by_points.png"
        if figure.exists() and figure.is_relative_to(RESULTS.parent):
            parts.append(f"![CL − SL per distance and points on the pole]({figure.relative_to(RESULTS.parent)})\n")
        placement = self.dir / "07_range_sweep" / "occluded_placement.csv"
        if placement.exists():
            parts += [
                "Share of the pole's returns the occluders left, median [quartiles], and the points left, per share "
                "asked and distance:\n",
                markdown(placement_style(pd.read_csv(placement))),
            ]
        return parts

    def section(self) -> str:
        from spl.config import HEADLINE_PAIR
        from spl.stages.evaluate.tables import paired_style, paper_style, versus_style

        by_range = self._headline("recall_by_range")
        paired = self.tables["recall_paired"]
        head_pairs = paired[(paired["database"] == self.size) & (paired["landmarks"] == "all")]
        sizes = [self.size, *self.config.evaluate.extra_database_sizes]
        cl_sl = paired[
            paired["database"].isin(sizes)
            & (paired["method_a"] == HEADLINE_PAIR[0])
            & (paired["method_b"] == HEADLINE_PAIR[1])
        ]
        parts = [
            f"## Run `{self.run_id}`\n",
            f"{self.stamp()}; {self.construction()}; database session {self.config.train_session}, "
            f"test session {self.config.test_sessions[0]}.\n",
            "### Every method, SPL queries, the whole database\n",
            "Recall@K [95 % interval over training seeds, draws and queries]; Recall@1 per range bin "
            "(queries per draw); CL minus the method on hit@1 on the same queries.\n",
            markdown(versus_style(by_range, head_pairs, min_queries=self.few)),
            "### CL − SL, paired\n",
            "Percentage points [95 % interval]; McNemar's exact test on hit@1 per (training seed, draw); "
            f"against {' and then '.join(f'{n} landmarks' if n else 'every common landmark' for n in sizes)}.\n",
            markdown(paired_style(cl_sl[cl_sl["range_bin"] == "all"], min_queries=self.few)),
            "### Beside the paper's Table II\n",
            "Our rows and the paper's (real NCLT, 359 landmarks; different data, for reference only).\n",
            markdown(paper_style(by_range[by_range["method"].isin(["sl", "cl"])], min_queries=self.few)),
        ]
        parts += self.sweep_section()
        parts += self._localization()
        parts += [
            "### Stage times\n",
            "From the run's manifest: seconds computing (figures apart) and the peak resident memory of the "
            "stage's process tree.\n",
            markdown(self.stage_table()),
        ]
        return "\n".join(parts)

    def localization_section(self) -> str:
        """08 alone: a run that recomputed only 08 on another run's 01-07 (hard-linked)."""
        head = [
            f"## Localization, run `{self.run_id}`\n",
            f"08_localize computed with {self.stamp()}, on the 01–07 outputs of run `{self.upstream}` "
            "(linked, not recomputed).\n",
        ]
        seconds = self.manifest.get("stages", {}).get("08_localize", {}).get("seconds")
        tail = [f"08 took {seconds:.1f} s.\n"] if seconds is not None else []
        return "\n".join(head + self._localization() + tail)

    def _localization(self) -> list[str]:
        parts = []
        if self.localize is not None and not self.localize["summary"].empty:
            from spl.stages.localize.tables import summary_style

            thresholds = list(self.config.localize.success_m)
            parts += [
                "### Localization from the poles in view (08)\n",
                f"Places every {self.config.localize.stride_m:g} m of the test route; success within each distance "
                "and 5°, % of places [95 % interval].\n",
                markdown(summary_style(self.localize["summary"], thresholds, self.config.test_sessions[0])),
            ]
            if not self.localize["wrong_fix"].empty:
                from spl.stages.localize.tables import wrong_fix_style

                parts += [
                    "Success kept when a fix is accepted only from the confidence margin (inliers over the best "
                    "other pose's) that holds wrong fixes to each budget; pooled over seeds, draws and places.\n",
                    markdown(wrong_fix_style(self.localize["wrong_fix"], self.config.test_sessions[0])),
                ]
            if not self.localize["paired"].empty:
                from spl.stages.localize.tables import paired_style

                parts += [
                    "Paired on the same places: success at each distance, A − B in points [95 % interval], and "
                    "McNemar's test at the middle distance.\n",
                    markdown(paired_style(self.localize["paired"], thresholds, self.config.test_sessions[0])),
                ]
            versus = self.localize.get("versus_geometry", pd.DataFrame())
            if not versus.empty:
                from spl.stages.localize.tables import versus_geometry_style, where_descriptors_help

                session = self.config.test_sessions[0]
                parts += [
                    "Where a descriptor beats pole geometry alone: SL and CL verified against the map less geometry, "
                    "on the same places, per bin of what makes geometry ambiguous (bins with too few places left "
                    "out; success within the middle distance).\n",
                    "".join(f"- {s}\n" for s in where_descriptors_help(versus[versus["session"] == session])),
                    markdown(versus_geometry_style(versus, session)),
                ]
                figure = self.dir / "08_localize" / "figures" / "localize_vs_geometry.png"
                if figure.exists() and figure.is_relative_to(RESULTS.parent):
                    parts.append(f"![descriptor less geometry]({figure.relative_to(RESULTS.parent)})\n")
            first = self.dir / "08_localize" / "localize_first_fix.csv"
            if first.exists():
                table = pd.read_csv(first)
                table = table[table["session"] == self.config.test_sessions[0]].drop(columns="session")
                parts += [
                    "Driving on: from each place, the route distance (m) to the first correct fix at or after it "
                    "(places 20 m apart), and the share of starts never fixed before the route ends (%).\n",
                    markdown(table.round(1)),
                ]
        return parts

    def stage_table(self) -> pd.DataFrame:
        rows = []
        for name, entry in self.manifest.get("stages", {}).items():
            rows.append(
                {
                    "stage": name,
                    "seconds": f"{entry.get('seconds', 0.0):.1f}",
                    "figures, s": f"{entry.get('figure_seconds', 0.0):.1f}",
                    "peak memory, GB": f"{entry.get('peak_rss_bytes', 0) / 1e9:.2f}",
                }
            )
        return pd.DataFrame(rows)


def _range_cells(table: pd.DataFrame, variant: str, bands, range_bin: str = SPARSE_RANGE) -> pd.DataFrame:
    """07's rows (paired_by_points or recall_by_points) of one range bin, variant and bands."""
    return table[
        (table["scale"] == "range bin")
        & (table["range_bin"] == range_bin)
        & (table["variant"] == variant)
        & table["band"].isin(list(bands))
    ]


def verdict_table(results: list[RunResults]) -> str:
    return markdown(pd.DataFrame([r.verdict_row() for r in results]))


def verdict_sentence(r: RunResults) -> str:
    """The run's answer in words, every number from its tables."""
    row = r.verdict_row()
    verdict = {
        "SL ahead": "SL identifies a landmark better than CL",
        "CL ahead": "CL identifies a landmark better than SL",
        "no difference shown": "CL and SL do not differ measurably",
    }.get(row["verdict"], "there are too few queries to compare CL and SL")
    near = row["CL − SL, (5, 10] m"]
    near_text = (
        "too few SPL queries lie in (5, 10] m to test the paper's range claim"
        if near.startswith("too few")
        else f"in (5, 10] m CL − SL is {near}"
    )
    return (
        f"- With {r.construction()} (`{r.run_id}`): {verdict}, CL − SL {row['CL − SL, all']} Recall@1 points "
        f"over {row['SPL queries per draw']} SPL queries per draw against {row['landmarks']} landmarks; "
        f"{near_text}.\n" + r.sparse_sentence() + r.localization_sentence()
    )


def construction_sentence(path: Path) -> str:
    """What the construction crossing says moves CL - SL (docs/construction_effects.csv), in words:
    every simple effect with its interval, and whether any interval leaves out zero."""
    effects_path = path.with_name("construction_effects.csv")
    if not effects_path.exists():
        return ""
    effects = pd.read_csv(effects_path)
    if effects.empty:
        return ""
    names = {"detector": "the detector", "extent": "the local map's extent"}
    parts = [
        f"{names.get(r.factor, r.factor)} ({r.contrast}, {r.held}) moves CL − SL by {r.effect:+.2f} "
        f"[{r.ci_low:+.1f}, {r.ci_high:+.1f}] points"
        for r in effects.itertuples()
    ]
    decisive = effects[(effects["ci_low"] > 0) | (effects["ci_high"] < 0)]
    if decisive.empty:
        answer = "no construction choice measured so far moves the verdict beyond its interval"
    else:
        answer = "what moves the verdict: " + ", ".join(
            f"{names.get(f, f)} ({h})" for f, h in zip(decisive["factor"], decisive["held"])
        )
    cells = pd.read_csv(path)
    return (
        f"- The dataset's construction ({len(cells)} of the 4 cells of detector × extent at paper scale, "
        f"`{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}`): " + "; ".join(parts) + f"; {answer}.\n"
    )


def window_sentence(path: Path, method: str = "sl+map") -> str:
    """Where a descriptor helps as the robot drives on (docs/localize_window.csv): `method` less
    geometry alone per construction, view and window, with the paired intervals, in words."""
    if not path.exists():
        return ""
    frame = pd.read_csv(path)
    if "vs_geometry" not in frame.columns:
        return ""
    from spl.stages.localize.tables import VIEW_NAMES

    frame = frame[frame["method"] == method]
    parts = []
    for (construction, view), g in frame.groupby(["construction", "view"], sort=False):
        cells = ", ".join(
            f"{r.window_m:g} m {r.vs_geometry:+.1f} [{r.vs_geometry_ci_low:+.1f}, {r.vs_geometry_ci_high:+.1f}]"
            for r in g.sort_values("window_m").itertuples()
        )
        ahead = g[g["vs_geometry_ci_low"] > 0]["window_m"]
        verdict = f"ahead at {', '.join(f'{w:g}' for w in ahead)} m" if len(ahead) else "never ahead"
        parts.append(f"{construction}, {VIEW_NAMES.get(view, view)}: {cells} ({verdict})")
    return (
        f"- And as the robot drives on, poles of the last 0–50 m put together by odometry "
        f"(`{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}`), {method} less geometry alone, "
        "fixed within 1 m, percentage points: " + "; ".join(parts) + ".\n"
    )


def headline_block(results: list[RunResults]) -> str:
    stamps = "; ".join(f"`{r.run_id}`: {r.stamp()}" for r in results)
    return (
        f"{BEGIN}\n"
        + "".join(verdict_sentence(r) for r in results)
        + window_sentence(WINDOW)
        + construction_sentence(CONSTRUCTION)
        + "\n"
        "Recall@1 (%) of SPL queries against every common landmark, mean [95 % interval over training seeds, "
        "database draws and queries]; CL − SL paired on the same queries (percentage points; the (5, 10] m "
        "column gives its queries per draw).\n\n"
        f"{verdict_table(results)}\n"
        f"Written by `scripts/results.py` from {stamps}.\n"
        f"{END}"
    )


def document(results: list[RunResults], studies: bool = True, localized: list[RunResults] = ()) -> str:
    """The whole results page; `studies` adds the tables of studies over several runs that scripts
    keep under docs/ (the construction crossing, the twin's sensitivity); `localized`, runs whose own
    part is 08 on another run's 01-07, adds their localization."""
    parts = [
        "# Results\n",
        "Written by `scripts/results.py` from the runs below, each stamped with its commit, platform key and mode "
        "(the committed file from the snapshots in `docs/runs/`, byte copies of the runs' tables: `python "
        "scripts/results.py --write`); nothing here is typed in. "
        "How the numbers are computed: [method](method.md). History: [CHANGELOG](../CHANGELOG.md).\n",
        "## The verdict across runs\n",
        "Recall@1 (%) of SPL queries against every common landmark, mean [95 % interval over training seeds, "
        "database draws and queries]; CL − SL paired on the same queries; 'too few' below "
        f"{results[0].few if results else 20} queries per draw.\n",
        verdict_table(results),
    ]
    sections = [r.section() for r in results] + [r.localization_section() for r in localized]
    if not studies:
        return "\n".join(parts + sections)
    return "\n".join(
        parts
        + construction_section(CONSTRUCTION)
        + sections
        + window_section(WINDOW)
        + sensitivity_section(SENSITIVITY)
    )


def _percent(row: pd.Series, name: str) -> str:
    return f"{row[name]:.1f} [{row[name + '_ci_low']:.1f}, {row[name + '_ci_high']:.1f}]"


def window_section(path: Path) -> list[str]:
    """Localization against the window of travel (docs/localize_window.csv, scripts/window_table.py)."""
    if not path.exists():
        return []
    frame = pd.read_csv(path)
    middle = (
        "success_1m" if "success_1m" in frame.columns else next(c for c in frame.columns if c.startswith("success_"))
    )
    rows = []
    for _, d in frame.iterrows():
        rows.append(
            {
                "construction": d.get("construction", ""),
                "view": d["view"],
                "window (m)": f"{d['window_m']:g}",
                "method": d["method"],
                f"{middle.removeprefix('success_')} fix, %": _percent(d, middle),
                "wrong fix, %": _percent(d, "wrong_fix"),
                "no fix, %": f"{d['no_fix']:.1f}",
                "less geometry, points": (
                    f"{d['vs_geometry']:+.1f} [{d['vs_geometry_ci_low']:+.1f}, {d['vs_geometry_ci_high']:+.1f}]"
                    if pd.notna(d.get("vs_geometry"))
                    else "–"
                ),
                "median hypotheses": f"{d['median_hypotheses']:.0f}",
                "m to first fix (median, p90)": (
                    f"{d['median_m_to_first_fix']:.1f}, {d['p90_m_to_first_fix']:.1f}"
                    if pd.notna(d.get("median_m_to_first_fix"))
                    else "–"
                ),
            }
        )
    return [
        "## Localization against the window of travel\n",
        f"`{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}`, written by `scripts/window_table.py` from "
        "one 08 per `localize.window_m` on the same run's 01–07 (`spl ablate --vary localize.window_m=… --through "
        "08_localize`): the poles seen over the last window of travel, placed by odometry with its stated noise, "
        "localized together. Success within 1 m and 5°, wrong fix and no fix, % of places [95 % interval].\n",
        markdown(pd.DataFrame(rows)),
    ]


def construction_section(path: Path) -> list[str]:
    """The construction crossing: docs/construction_cells.csv and _effects.csv (scripts/construction_table.py)."""
    if not path.exists():
        return []
    from spl.app import construction

    effects = pd.read_csv(path.with_name("construction_effects.csv"))
    parts = [
        "## What decides the verdict: the dataset's construction\n",
        f"`{path.relative_to(ROOT)}` and `construction_effects.csv`, written by `scripts/construction_table.py` "
        "from one whole paper-profile study per detector × local-map extent on the same twin (three training "
        "seeds each). CL − SL is paired on each cell's own queries (queries per draw in brackets); cells share "
        "no query, so a factor's effect has its interval from the cells' independent bootstrap replicates. "
        "True poles and merged tracks: the twin's truth about the landmarks.\n",
        markdown(construction.formatted(pd.read_csv(path))),
    ]
    if len(effects):
        parts.append(markdown(construction.effects_formatted(effects)))
    else:
        parts.append("No two cells differ in one factor alone yet: no effect to give.\n")
    figure = path.with_name("construction.png")
    if figure.exists():
        parts.append(f"![CL − SL per construction]({figure.name})\n")
    return parts


def _yes(value: bool) -> str:
    return "yes" if value else "no"


def sensitivity_section(path: Path, min_queries: int = 20) -> list[str]:
    """The verdict under the twin's known errors: docs/sensitivity.csv (scripts/sensitivity_table.py)."""
    if not path.exists():
        return []
    from spl.app import sensitivity

    frame = pd.read_csv(path, keep_default_na=False, na_values=[""])
    frame["change"] = frame["change"].fillna("")
    verdict = sensitivity.survives(frame)
    sides = "; ".join(f"{variant}: {side}" for variant, side in verdict["per_variant"].items())
    return [
        "## The verdict under the twin's known errors\n",
        f"`{path.relative_to(ROOT)}`, written by `scripts/sensitivity_table.py` from one whole paper-profile study "
        "per variant of the twin (the first row the reference, three training seeds; the others one seed each, "
        "their own twin, detections and queries, so rows are not paired with each other). Computed with the "
        "encoder before its channels-last layout and the twin before its libm poses (see the CHANGELOG): not "
        "re-run since. ×real: the test session's median over the real scan's value (01's scorecard).\n",
        markdown(sensitivity.formatted(frame, min_queries)),
        f"What each row's interval supports: {sides}; every variant agrees: {_yes(verdict['all_agree'])}.\n",
    ]


def snapshot(run_dir: Path, into: Path) -> Path:
    """Copy what the tables read of one run into `into/<run_id>/` (replaced whole)."""
    manifest = json.loads((run_dir / "manifest.json").read_text())
    target = into / manifest.get("run_id", run_dir.name)
    staging = target.with_name(target.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    for name in KEPT:
        source = run_dir / name
        if source.exists():
            (staging / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, staging / name)
    shutil.rmtree(target, ignore_errors=True)
    staging.rename(target)
    return target


def snapshots() -> list[tuple[Path, str | None]]:
    """The committed run snapshots in the order docs/runs/order.txt gives (else by name), each with
    the run whose 01-07 it shares where only its 08 is its own (a line `RUN localization OF`)."""
    order = SNAPSHOTS / "order.txt"
    if not order.exists():
        return [(p, None) for p in sorted(SNAPSHOTS.iterdir()) if (p / "manifest.json").exists()]
    out = []
    for line in order.read_text().splitlines():
        words = line.split()
        if not words:
            continue
        if len(words) == 3 and words[1] == "localization":
            out.append((SNAPSHOTS / words[0], words[2]))
        elif len(words) == 1:
            out.append((SNAPSHOTS / words[0], None))
        else:
            raise SystemExit(f"{order}: {line!r}: expected RUN, or RUN localization OF_RUN")
    return out


def load(entries: list[tuple[Path, str | None]]) -> tuple[list[RunResults], list[RunResults]]:
    """(whole runs, runs whose own part is 08 on another run's 01-07)."""
    whole = [RunResults(p) for p, of in entries if of is None]
    localized = []
    for p, of in entries:
        if of is not None:
            r = RunResults(p)
            r.upstream = of
            localized.append(r)
            for w in whole:
                if w.run_id == of and w.localize is None:  # its own 08 was not run: the headline shows this one's
                    w.localize, w.localized_in = r.localize, r.run_id
    return whole, localized


def readme_with(headline: str, readme: str) -> str:
    if BEGIN not in readme or END not in readme:
        raise SystemExit(f"{README} has no {BEGIN} … {END} block to fill")
    head, rest = readme.split(BEGIN, 1)
    return head + headline + rest.split(END, 1)[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--snapshot", type=Path, help="copy each run's tables into this folder")
    parser.add_argument("--write", action="store_true", help="render docs/runs into docs/results.md and README")
    args = parser.parse_args()
    if args.snapshot:
        for run_dir in args.runs:
            print(snapshot(run_dir, args.snapshot), file=sys.stderr)
        return
    if args.write:
        results, localized = load(snapshots())
        RESULTS.write_text(document(results, localized=localized))
        README.write_text(readme_with(headline_block(results), README.read_text()))
        return
    if not args.runs:
        parser.error("name at least one run folder")
    sys.stdout.write(document([RunResults(p) for p in args.runs]))


if __name__ == "__main__":
    main()
