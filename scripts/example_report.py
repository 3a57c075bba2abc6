"""Renew the committed example report, `reports/example/`, from a finished quick run.

    SPL_PORTABLE=1 make study && .venv/bin/python scripts/example_report.py runs/quick

Builds the run's report (every stage's page) into `reports/example/` and writes
`reports/example/run.json`: the commit, platform key and mode that computed the run, and the
digests of its twin and key outputs. `tests/test_example_report.py` fails when those digests are
not the quick study's pinned ones, so an example made before the pins last changed (another result)
cannot stay committed unnoticed.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "reports" / "example"


def main(run_dir: Path) -> None:
    from spl.app.report import build_report
    from spl.runs.artifacts import Run
    from spl.runs.digests import run_digests, twin_digests

    run = Run.open(run_dir)
    manifest = json.loads((run_dir / "manifest.json").read_text())
    cfg = run.config
    with tempfile.TemporaryDirectory(dir=EXAMPLE.parent) as staging:
        built = build_report(run_dir, out_root=staging)
        record = {
            "run_id": manifest.get("run_id"),
            "profile": manifest.get("profile"),
            "git": manifest.get("git"),
            "platform_key": manifest["platform"]["key"],
            "mode": manifest["platform"]["mode"],
            "digests": {**twin_digests(cfg.data_root, cfg.data.sessions), **run_digests(run_dir)},
        }
        (built.parent / "run.json").write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        shutil.rmtree(EXAMPLE, ignore_errors=True)
        shutil.move(str(built.parent), EXAMPLE)
    made = f"commit {str(record['git'].get('commit'))[:7]}, {record['mode']} mode, key {record['platform_key']}"
    print(f"wrote {EXAMPLE} from {run_dir} ({made})")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    main(Path(sys.argv[1]))
