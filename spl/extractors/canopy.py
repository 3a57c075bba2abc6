"""The session-wide canopy vote: a pole whose local maps mostly see a crown about it is a tree.

One sparse, distant view of a crown is ambiguous (see step 4 of spl/extractors/extractor.py), so
the decision is taken over every local map that saw the pole.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.poles.pole_map import single_linkage


def reject_canopied(found: pd.DataFrame, merge_radius: float, max_share: float) -> tuple[pd.DataFrame, int]:
    """Drop the canopied detections, and every detection of a pole (detections within
    `merge_radius`, single linkage) whose share of canopied local maps exceeds `max_share`.
    Returns the kept rows and the number of trees removed."""
    if found.empty:
        return found, 0
    cluster = single_linkage(found[["x", "y"]].to_numpy(), merge_radius)
    share = pd.Series(found["canopied"].to_numpy(float)).groupby(cluster).transform("mean").to_numpy()
    trees = share > max_share
    keep = ~trees & ~found["canopied"].to_numpy(bool)
    return found[keep].reset_index(drop=True), int(len(np.unique(cluster[trees])))
