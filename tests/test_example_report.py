"""The committed example report (reports/example) is a report of today's quick study: its run.json
records the digests of the run it was built from (scripts/example_report.py), which must be the
quick pins. When a change renews the pins (another result), this fails until the example is made
again, so the README never links to a report of other numbers."""

from __future__ import annotations

import json
from pathlib import Path

from spl import stages
from tests.output_digests import PINNED

EXAMPLE = Path(__file__).resolve().parents[1] / "reports" / "example"


def test_the_example_is_a_report_of_the_pinned_quick_study():
    record = json.loads((EXAMPLE / "run.json").read_text())
    pins = json.loads(PINNED.read_text())
    reference = pins["platforms"][pins["reference"]]["digests"]
    assert record["profile"] == "quick"
    differ = sorted(k for k in reference if record["digests"].get(k) != reference[k])
    assert not differ, (
        f"reports/example was made from other outputs than the quick pins ({differ}): "
        "SPL_PORTABLE=1 make study && .venv/bin/python scripts/example_report.py runs/quick"
    )
    assert record["platform_key"] == pins["reference"] and record["mode"] == "portable"


def test_the_example_has_every_stages_page_and_names_its_commit():
    record = json.loads((EXAMPLE / "run.json").read_text())
    index = (EXAMPLE / "index.html").read_text()
    for stage in stages.STAGES:
        assert (EXAMPLE / f"{stage.name}.html").exists(), stage.name
        assert f'href="{stage.name}.html"' in index, stage.name
    assert str(record["git"]["commit"]) in index and not record["git"].get("dirty")
    assert "portable mode" in index
