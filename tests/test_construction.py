"""The construction crossing's factor effects (spl/app/construction.py): every simple effect is the
difference of two cells' CL - SL with the interval of their replicates' differences, the main
effect their mean; a cell that is missing leaves its effects out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.app import construction
from spl.retrieval import paired

CELLS = [("spl", "disc", -5.0), ("polex", "disc", -3.0), ("spl", "square", -2.0), ("polex", "square", 1.0)]


def _table(cells) -> pd.DataFrame:
    return pd.DataFrame([{"run": f"{d}_{e}", "detector": d, "extent": e, "cl_sl_all_diff_R@1": v} for d, e, v in cells])


def _draws(cells, rng) -> dict[str, np.ndarray]:
    return {f"{d}_{e}": v + rng.normal(0, 1 + i, 4000) for i, (d, e, v) in enumerate(cells)}


def test_every_effect_by_hand():
    rng = np.random.default_rng(0)
    draws = _draws(CELLS, rng)
    effects = construction.effects_from(_table(CELLS), draws).set_index(["factor", "held"])
    assert len(effects) == 6  # two simple effects and their mean, per factor
    detector_disc = effects.loc[("detector", "extent disc")]
    assert detector_disc["effect"] == pytest.approx(-3.0 - -5.0)
    low, high = paired.interval(draws["polex_disc"] - draws["spl_disc"], 0.95)
    assert (detector_disc["ci_low"], detector_disc["ci_high"]) == (low, high)
    extent_polex = effects.loc[("extent", "detector polex")]
    assert extent_polex["effect"] == pytest.approx(1.0 - -3.0)
    main = effects.loc[("detector", "mean over extent")]
    assert main["effect"] == pytest.approx(((-3.0 + 5.0) + (1.0 + 2.0)) / 2)
    spread = ((draws["polex_disc"] - draws["spl_disc"]) + (draws["polex_square"] - draws["spl_square"])) / 2
    assert (main["ci_low"], main["ci_high"]) == paired.interval(spread, 0.95)
    # the mean of two independent contrasts is surer than the less sure of them
    square = effects.loc[("detector", "extent square")]
    assert main["ci_high"] - main["ci_low"] < square["ci_high"] - square["ci_low"]


def test_a_missing_cell_leaves_only_the_effects_it_has_no_part_in():
    three = [c for c in CELLS if (c[0], c[1]) != ("polex", "disc")]
    effects = construction.effects_from(_table(three), _draws(three, np.random.default_rng(1)))
    assert sorted(zip(effects["factor"], effects["held"], strict=True)) == [
        ("detector", "extent square"),
        ("extent", "detector spl"),
    ]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-20, 20), min_size=4, max_size=4))
def test_without_spread_an_interval_is_its_effect(values):
    cells = [(d, e, v) for (d, e, _), v in zip(CELLS, values, strict=True)]
    draws = {f"{d}_{e}": np.full(200, v) for d, e, v in cells}
    effects = construction.effects_from(_table(cells), draws)
    np.testing.assert_allclose(effects["ci_low"], effects["effect"], atol=1e-9)
    np.testing.assert_allclose(effects["ci_high"], effects["effect"], atol=1e-9)


def test_the_readme_sentence_gives_every_effect_and_names_only_a_decisive_one(tmp_path):
    """scripts/results.py's construction sentence: each simple effect with its interval as the
    effects table holds it; 'moves the verdict' only for an interval that leaves out zero."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "results_script", Path(__file__).parents[1] / "scripts" / "results.py"
    )
    results = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(results)
    cells = tmp_path / "construction_cells.csv"
    _table(CELLS[:3]).to_csv(cells, index=False)
    effects = pd.DataFrame(
        [
            ("detector", "polex − spl", "extent disc", 2.0, -1.5, 5.25),
            ("extent", "square − disc", "detector spl", 3.0, 0.5, 6.0),
        ],
        columns=["factor", "contrast", "held", "effect", "ci_low", "ci_high"],
    )
    effects.to_csv(tmp_path / "construction_effects.csv", index=False)
    sentence = results.construction_sentence(cells)
    assert "3 of the 4 cells" in sentence
    assert "the detector (polex − spl, extent disc) moves CL − SL by +2.00 [-1.5, +5.2] points" in sentence
    assert "the local map's extent (square − disc, detector spl) moves CL − SL by +3.00 [+0.5, +6.0]" in sentence
    assert sentence.rstrip().endswith("what moves the verdict: the local map's extent (detector spl).")
    effects.loc[1, "ci_low"] = -0.5
    effects.to_csv(tmp_path / "construction_effects.csv", index=False)
    assert "no construction choice measured so far moves the verdict" in results.construction_sentence(cells)
