"""The sensitivity table: the study's verdict on each twin variant (spl/app/sensitivity.py).

    .venv/bin/python scripts/sensitivity_table.py OUT.csv RUN_DIR[:LABEL[:SEEDS]] ...

The first run is the reference; `SEEDS` restricts a row to training seeds 0..SEEDS-1. Writes the
numeric table to OUT.csv (the report of the reference run shows it when OUT is
`reports/<its run id>/sensitivity.csv`), prints it as Markdown and says whether every variant
reaches the same conclusion on CL - SL.
"""

from __future__ import annotations

import sys
from pathlib import Path

from spl.app import sensitivity
from spl.runs.atomic import write_csv


def main(out: str, specs: list[str]) -> None:
    variants = [sensitivity.parse_spec(spec) for spec in specs]
    frame = sensitivity.table(variants)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    write_csv(Path(out), frame)
    shown = sensitivity.formatted(frame, variants[0].run.config.evaluate.min_queries)
    print("| " + " | ".join(shown.columns) + " |\n|" + "---|" * len(shown.columns))
    for _, row in shown.iterrows():
        print("| " + " | ".join(str(v) for v in row) + " |")
    verdict = sensitivity.survives(frame)
    print("\nCL - SL per variant:", verdict["per_variant"], "| every variant agrees:", verdict["all_agree"])


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    main(sys.argv[1], sys.argv[2:])
