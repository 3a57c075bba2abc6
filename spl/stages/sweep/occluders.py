"""Sparse observations made physically: occluders stood between a sweep sensor and its pole.

A sweep position sees its pole whole (up to what the scene already hides); an occluded copy of
that position casts the same scan again with two panels in the scene (`Caster.scan(occluders=)`),
so that the pole keeps about a chosen share of its returns. The point count is whatever that
cast gives: no label is set, and a ray the panels do not block returns exactly what it returned
without them (the same random stream, and the panels draw nothing).

Both panels stand on a plane across the line of sight, `sweep.occluder_gap_m` in front of the
pole, outside the Pole-Image of the default radius; a pole nearer than that gap plus 1 m has them
1 m in front of the sensor, inside its 2 m blanking, where they hide without returning anything:

- a *wall*, as wide as the pole's returns and more, whose top hides the lowest returns;
- a *corner* (of a building, a hoarding), higher than any ray that reaches the pole, whose
  vertical edge hides the returns on one side (the side alternates between copies).

A pole's returns form a grid of lasers (rows) by firing columns; one panel alone can only keep
whole rows or whole columns, never the few returns of a sparse view at 7.5 m, where a pole gives
hundreds. Together they keep a corner of the grid: the wall is set so that about sqrt(share) of
the returns stay above it, then the corner so that round(share * returns) of those stay beside
it (at least one), each edge half-way between two rows (lasers) or two firing columns. The asked share is then met up to
the grid's granularity, which the tests measure; the rows' and columns' heights and offsets are
taken on the panels' plane from the rays' exact directions, so the prediction is the cast's.
"""

from __future__ import annotations

import numpy as np

from spl.twin.meshes import CLASS_ID, MATERIALS
from spl.twin.sensor_model import Occluders

NEAREST_M = 1.0  # the panels' plane is never nearer the sensor than this
PANEL_THICKNESS_M = 0.001  # a sheet: across it a ray moves < 0.1 mm, against >= 2 mm between rays
MARGIN_M = 1.0  # the panels reach this far beyond the outermost return on their plane
CORNER_RISE_M = 30.0  # the corner's top above the sensor: above every ray that reaches a pole
CLASSES = np.array([CLASS_ID["wall"], CLASS_ID["building"]], np.uint8)
REFLECTIVITY = np.array([MATERIALS["concrete"], MATERIALS["facade"]])


def panel_plane(apex: np.ndarray, pole_xy: np.ndarray, gap: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(unit line of sight in xy, its left normal, the plane's distance from the apex)."""
    line = np.asarray(pole_xy, np.float64) - apex[:2]
    distance = float(np.hypot(*line))
    along = line / distance
    return along, np.array([-along[1], along[0]]), max(distance - gap, min(NEAREST_M, distance / 2))


def on_plane(dirs: np.ndarray, apex: np.ndarray, along: np.ndarray, normal: np.ndarray, u: float):
    """(height in W, signed lateral offset) where rays from the apex cross the plane at u."""
    reach = u / (dirs[:, :2] @ along)
    return apex[2] + reach * dirs[:, 2], reach * (dirs[:, :2] @ normal)


def _cut_between(values: np.ndarray, groups: np.ndarray, keep: int) -> float:
    """A threshold between two groups of values (a pole's rows or columns of returns) with at
    least `keep` values above it, as few as whole groups allow: half-way between the highest
    value of the groups it hides and the lowest of those it keeps (-inf: keep them all)."""
    if keep >= len(values):
        return -np.inf
    ids, group = np.unique(groups, return_inverse=True)
    low = np.full(len(ids), np.inf)
    high = np.full(len(ids), -np.inf)
    np.minimum.at(low, group, values)
    np.maximum.at(high, group, values)
    order = np.argsort(low, kind="stable")
    counts = np.bincount(group, minlength=len(ids))[order]
    above = np.cumsum(counts[::-1])[::-1]  # above[i]: values in the i-th lowest group and higher ones
    i = int(np.flatnonzero(above >= keep)[-1])
    return -np.inf if i == 0 else float((high[order[:i]].max() + low[order[i]]) / 2)


def place(
    dirs: np.ndarray,
    laser: np.ndarray,
    column: np.ndarray,
    apex: np.ndarray,
    pole_xy: np.ndarray,
    kept_share: float,
    gap: float,
    side: int,
) -> tuple[Occluders, np.ndarray]:
    """(the wall and corner, which of the pole's returns they leave) for returns along world
    directions `dirs` from the sensor apex, fired by `laser` in firing `column`; `side` +1 hides
    the left of the line of sight, -1 the right. The returns left are the rays the panels do not
    meet (the cast's own test)."""
    dirs = np.asarray(dirs, np.float64)
    n = len(dirs)
    if n == 0:
        return Occluders(np.zeros((0, 7)), CLASSES[:0], REFLECTIVITY[:0]), np.zeros(0, bool)
    along, normal, u = panel_plane(apex, pole_xy, gap)
    height, lateral = on_plane(dirs, apex, along, normal, u)
    lateral = lateral * side
    target = int(np.clip(round(kept_share * n), 1, n))
    top = _cut_between(height, laser, int(np.ceil(np.sqrt(kept_share) * n)))
    over = height > top
    edge = _cut_between(-lateral[over], column[over], target)  # the corner comes from +lateral
    centre = apex[:2] + u * along
    yaw = float(np.arctan2(normal[1], normal[0]))
    reach = float(np.abs(lateral).max()) + MARGIN_M
    base = min(float(height.min()), apex[2]) - 10.0
    boxes = []
    if np.isfinite(top):  # the wall: across the whole width of the returns
        boxes.append([*centre, base, yaw, 2 * reach, PANEL_THICKNESS_M, top - base])
    if np.isfinite(edge):  # the corner: from its edge outwards, past the outermost return
        inner = -edge  # the edge's lateral offset (side-signed)
        middle = centre + side * normal * (inner + reach) / 2
        boxes.append([*middle, base, yaw, reach - inner, PANEL_THICKNESS_M, apex[2] + CORNER_RISE_M - base])
    which = [0] * int(np.isfinite(top)) + [1] * int(np.isfinite(edge))
    panels = Occluders(np.array(boxes, np.float64).reshape(-1, 7), CLASSES[which], REFLECTIVITY[which])
    return panels, ~np.isfinite(panels.hits(apex, dirs)[0])  # both stand before the pole: a hit hides it
