"""Share of a call's time spent in named functions (cProfile, cumulative): the benchmarks' step tables."""

from __future__ import annotations

import cProfile
import pstats
from collections.abc import Callable


def step_shares(call: Callable[[], object], steps: list[tuple[str, str]]) -> dict[str, float]:
    """{label: share of `call`'s profiled time in functions named like its name}.

    A name matches a function of that name (a module-level function or a method:
    "extract_poles", "_cast") or numpy's ufunc method of that name ("at"). Shares are of
    cumulative time, so a step includes the steps it calls (nested labels read as parts).
    """
    profile = cProfile.Profile()
    profile.runcall(call)
    stats = pstats.Stats(profile).stats
    total = sum(tt for _, _, tt, _, _ in stats.values())
    cumulative = dict.fromkeys((name for _, name in steps), 0.0)
    for (_, _, function), (_, _, _, ct, _callers) in stats.items():
        for name in cumulative:
            if function == name or function == f"<method '{name}' of 'numpy.ufunc' objects>":
                cumulative[name] += ct
    return {label: cumulative[name] / total for label, name in steps}


def print_shares(shares: dict[str, float], title: str) -> None:
    print(title)
    for label, share in shares.items():
        print(f"  {label:<46}{100 * share:5.1f} %")
