"""What the portable mode costs on this machine: the quick study end to end, native against portable.

    python benchmarks/bench_portable.py [--pairs 2] [--profile quick] [--keep DIR]

`spl reproduce` runs in a fresh process per mode, SPL_PORTABLE=0 (this machine's own kernels)
and SPL_PORTABLE=1 (every library capped at x86-64-v3), alternated pair by pair on one twin that
both read (written first, untimed: its bytes do not depend on the mode). Prints each run's wall
seconds, its stages' seconds from the manifest, the ratio portable / native per pair and their
median, and which of the key outputs the two modes wrote alike (on an AVX2 machine the two modes
are the same kernels: ratio ~1 and every output the same). Training and embedding images/s alone:
`benchmarks/bench_train.py --portable`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def environment(portable: bool) -> dict[str, str]:
    from spl.compute import machine

    env = machine.native_environment()  # this machine's own variables, whatever this process runs in
    env.update(SPL_PORTABLE="1" if portable else "0", SPL_PROGRESS="0")
    return env


def spl(args: list[str], portable: bool, log: Path, cwd: Path) -> float:
    """Seconds of one `spl` command in its own process (the report lands under `cwd`)."""
    cwd.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with log.open("w") as out:
        subprocess.run(
            [sys.executable, "-m", "spl", *args], env=environment(portable), cwd=cwd, stdout=out, stderr=out, check=True
        )
    return time.perf_counter() - start


def stage_seconds(run_dir: Path) -> dict[str, float]:
    manifest = json.loads((run_dir / "manifest.json").read_text())
    return {name: entry.get("seconds", 0.0) for name, entry in manifest["stages"].items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=2)
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--keep", type=Path, default=None, help="write the runs here (default: a temporary folder)")
    args = parser.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench-portable-"))
    twin = root / "twin"
    common = ["--profile", args.profile, "--set", f"data.root={twin}"]
    spl(["synth", *common], portable=False, log=root / "synth.log", cwd=root)
    ratios, runs = [], {}
    for pair in range(args.pairs):
        seconds = {}
        for portable in (False, True):
            name = f"{'portable' if portable else 'native'}-{pair}"
            out = root / name
            seconds[portable] = spl(
                ["reproduce", *common, "--set", f"output_root={out / 'runs'}", "--run-id", name],
                portable,
                root / f"{name}.log",
                cwd=out,
            )
            runs[name] = out / "runs" / name
            stages = "  ".join(f"{k[:2]} {v:.0f}" for k, v in stage_seconds(runs[name]).items())
            print(f"{name:11s} {seconds[portable]:7.1f} s   stages (s): {stages}", flush=True)
        ratios.append(seconds[True] / seconds[False])
        print(f"pair {pair}: portable / native {ratios[-1]:.2f}", flush=True)
    ratios.sort()
    print(f"median portable / native over {len(ratios)} pairs: {ratios[len(ratios) // 2]:.2f}")
    from spl.runs.digests import run_digests

    native, portable = run_digests(runs["native-0"]), run_digests(runs["portable-0"])
    same = [k for k in native if native[k] == portable.get(k)]
    differ = [k for k in native if native[k] != portable.get(k)]
    print(f"key outputs the same bytes in both modes: {len(same)} of {len(native)}")
    if differ:
        print("differ: " + ", ".join(differ))
    print(f"runs in {root}")


if __name__ == "__main__":
    main()
