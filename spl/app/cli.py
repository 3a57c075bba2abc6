"""`spl` command line: one sub-command per stage plus synth, config and reproduce.

Every command resolves the same typed configuration (profile < --config YAML < --set) and
calls the same functions the notebooks call.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from spl.config import PROFILES, dump_config, load_config, parse_set_flags
from spl.errors import SplError
from spl.stages import EVALUATE, STAGES


def _config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", choices=PROFILES, default=None, help="named profile (default: quick)")
    parser.add_argument("--config", dest="config_file", default=None, help="YAML file of overrides")
    parser.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one key, e.g. --set decode.max_scans=100 (repeatable)",
    )
    parser.add_argument("--root", default=None, help="data root (sets data.root), e.g. an NCLT download")
    parser.add_argument("--seed", type=int, default=None, help="sets seed")
    parser.add_argument("--run-id", default=None, help="run folder name under output_root (default: profile)")


def _resolve(args: argparse.Namespace):
    overrides = parse_set_flags(args.sets)
    if args.root is not None:
        overrides["data.root"] = args.root
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.run_id is not None:
        overrides["run_id"] = args.run_id
    return load_config(args.profile, args.config_file, overrides)


def cmd_config(args: argparse.Namespace) -> int:
    print(dump_config(_resolve(args)), end="")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    from spl import twin

    cfg = _resolve(args)
    out = Path(args.out) if args.out else cfg.data_root
    summary = twin.synth(
        cfg.twin, out, cfg.data.sessions, seed=cfg.seed, workers=cfg.workers, force=args.force, parallel=cfg.parallel
    )
    print(f"twin written to {out}: {summary}")
    return 0


def cmd_stage(args: argparse.Namespace) -> int:
    from spl import stages
    from spl.runs.artifacts import Run
    from spl.runs.pipeline import run_stage

    stage = stages.BY_VERB[args.command]
    run = Run.create(_resolve(args))
    result = run_stage(stage, run, force=args.force)
    _report_stage(stage.name, run.dir, result)
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from spl.app import reproduce

    return reproduce.reproduce(_resolve(args), force=args.force)


def cmd_doctor(args: argparse.Namespace) -> int:
    from spl.app import doctor

    return doctor.run(args)


def cmd_ablate(args: argparse.Namespace) -> int:
    from spl.app.ablate import ablate, parse_vary

    base = _resolve(args)
    overrides = parse_set_flags(args.sets)
    for flag in args.vary:
        key, values = parse_vary(flag)
        table, variants = ablate(
            base, key, values, args.config_file, overrides, args.through, args.reports, seeds=args.seeds
        )
        for v in variants:
            print(f"{key}={v.value}: {v.run.dir} (linked: {', '.join(v.linked) or 'none'})")
        print(f"ablation table: {table}" if table else f"no ablation table: --through {args.through} ends before 06")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from spl.app.export import export

    export(args.run_dir, args.out, points=not args.no_points, force=args.force)
    return 0


def cmd_score(args: argparse.Namespace) -> int:
    from spl.app.score import score
    from spl.stages.evaluate.summary import headline

    tables = score(args.benchmark, args.predictions, args.out)
    overall = tables["recall_overall"]
    if len(overall):
        rows = headline(overall, int(overall["database"].iloc[0]))
        shown = [
            c
            for c in ("session", "method", "database_entries", "n_query", "R@1", "R@1_ci_low", "R@1_ci_high")
            if c in rows
        ]
        print(rows[shown].to_string(index=False))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from spl.app.report import build_report

    index = build_report(args.run_dir, args.out)
    print(f"report: {index}")
    return 0


def _report_stage(stage: str, run_dir: Path, result) -> None:
    state = "reused (inputs and parameters unchanged)" if result.reused else f"done in {result.seconds:.1f} s"
    for text in result.counts.get("warnings", []):
        print(f"  warning: {text}")
    print(f"{stage}: {state} -> {run_dir / stage}")
    for session, count in result.counts.items():
        print(f"  {session}: {count}" + (" rows" if isinstance(count, int) else ""))
    for session, reasons in result.skipped.get("counts", {}).items():
        for reason, n in reasons.items():
            print(f"  {session}: skipped {n} ({reason})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="spl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("config", help="print the resolved configuration")
    _config_args(p)
    p.set_defaults(fn=cmd_config)

    p = sub.add_parser("synth", help="write the NCLT twin (simulated NCLT-layout sessions)")
    _config_args(p)
    p.add_argument("--out", default=None, help="output folder (default: the profile's data root)")
    p.add_argument("--force", action="store_true", help="overwrite a folder that holds other data")
    p.set_defaults(fn=cmd_synth)

    for stage in STAGES:
        p = sub.add_parser(stage.verb, help=f"{stage.name}: {stage.summary}")
        _config_args(p)
        p.add_argument("--force", action="store_true", help="recompute even if inputs are unchanged")
        p.set_defaults(fn=cmd_stage)

    p = sub.add_parser("ablate", help="one study variant per value of a key, unchanged stages reused; a table")
    _config_args(p)
    p.add_argument("--vary", action="append", required=True, metavar="KEY=V1,V2", help="e.g. image.radius=2,3,5")
    p.add_argument("--through", default=EVALUATE.name, help=f"last stage of every variant (default {EVALUATE.name})")
    p.add_argument("--reports", default="reports", help="folder of reports (default: reports)")
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="train this many seeds in the variants (default: the base's train.seeds); the table compares seeds 0..N-1",
    )
    p.set_defaults(fn=cmd_ablate)

    p = sub.add_parser("report", help="build reports/<run_id>/index.html from a run folder")
    p.add_argument("run_dir", help="a run folder, e.g. runs/quick or runs/latest")
    p.add_argument("--out", default="reports", help="folder of reports (default: reports)")
    p.set_defaults(fn=cmd_report)

    p = sub.add_parser("export", help="a run's SPL benchmark as a self-describing folder (docs/descriptors.md)")
    p.add_argument("run_dir", help="a run folder evaluated through 06, e.g. runs/quick")
    p.add_argument("out", help="the benchmark folder to write")
    p.add_argument("--no-points", action="store_true", help="leave out the observations' points (read from the scans)")
    p.add_argument("--force", action="store_true", help="replace a folder that exists")
    p.set_defaults(fn=cmd_export)

    p = sub.add_parser("score", help="score a ranking made elsewhere against an `spl export` folder")
    p.add_argument("benchmark", help="a folder `spl export` wrote")
    p.add_argument("predictions", help="predictions.parquet: a similarity per (draw, query, database entry)")
    p.add_argument("--out", default=None, help="folder of the tables (default: <predictions stem>_scores beside it)")
    p.set_defaults(fn=cmd_score)

    p = sub.add_parser("doctor", help="this machine's numerical platform and digests to compare with another's")
    p.add_argument("--stages", action="store_true", help="also compute the quick study (about 2 min on 2 cores)")
    p.add_argument("--profile", default="quick", choices=PROFILES, help="profile of --stages (default: quick)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE", help="override for --stages")
    p.add_argument("--keep", default=None, help="compute --stages in this folder and keep it (default: temporary)")
    p.add_argument("--json", default=None, help="write the fingerprint and every digest to this file")
    p.add_argument("--compare", default=None, help="a file another `spl doctor --json` wrote: list what differs")
    p.set_defaults(fn=cmd_doctor)

    p = sub.add_parser("reproduce", help="the whole study: twin, notebooks (papermill), report")
    _config_args(p)
    p.add_argument("--force", action="store_true", help="recompute every stage")
    p.set_defaults(fn=cmd_reproduce)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    unwind_on_sigterm()
    try:
        return args.fn(args)
    except SplError as exc:
        print(f"spl {args.command}: error: {exc}", file=sys.stderr)
        return 2


#: The process whose SIGTERM unwinds (`main`'s own).
_TERMINATED_IN: list[int] = []


def unwind_on_sigterm() -> None:
    """A `kill` (SIGTERM) of this process unwinds like Ctrl-C: every file being written is removed
    by its `finally` (spl.runs.atomic) instead of staying behind as a temporary file of gigabytes.
    Forked children die as by default."""
    _TERMINATED_IN[:] = [os.getpid()]
    signal.signal(signal.SIGTERM, _terminated)


def _terminated(signum, frame) -> None:
    if os.getpid() not in _TERMINATED_IN:
        # a forked child (a pool worker) inherits the handler: it must die as SIGTERM's default
        # does, or `Pool.terminate` waits on a worker that unwinds into a lock (seen: a hung test)
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
