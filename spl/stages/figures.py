"""What every stage's figures share: atomic PNG writing, the session colours and each method's
colour and label (`method_style`: a method without one, a user's descriptor, gets a colour of its own),
and how a Pole-Image is drawn (`draw_pole_image`: 04's, 06's and 07's figures alike)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from scipy import ndimage

from spl.runs.atomic import atomic_path

SESSION_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
METHOD_STYLE = {
    "cl": ("tab:blue", "CL"),
    "sl": ("tab:orange", "SL"),
    "supcon": ("tab:red", "SupCon"),
    "raw": ("tab:gray", "raw"),
    "random": ("tab:green", "random"),
    "fourier": ("tab:purple", "fourier"),
    "ringkey": ("tab:brown", "ringkey"),
    "fpfh": ("tab:olive", "fpfh"),
}
_SPARE_COLOURS = ("tab:pink", "tab:cyan", "darkgoldenrod", "teal", "indigo", "crimson")


def method_style(method: str) -> tuple[str, str]:
    """(colour, label) of a method; one not in METHOD_STYLE a spare colour fixed by its name."""
    if method in METHOD_STYLE:
        return METHOD_STYLE[method]
    return _SPARE_COLOURS[sum(method.encode()) % len(_SPARE_COLOURS)], method


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write a PNG atomically (the report embeds these files) and close the figure."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def placeholder(text: str) -> plt.Figure:
    """A figure that says why there is nothing to draw (a run without landmarks, say): the
    report then shows the reason instead of silently missing the figure."""
    fig, ax = plt.subplots(figsize=(6, 1.2))
    ax.text(0.5, 0.5, text, ha="center", va="center")
    ax.axis("off")
    return fig


def _cmap():
    """magma for occupied cells (dark = low, bright = high), white for empty ones (value 0)."""
    return plt.get_cmap("magma").with_extremes(under="white")


def draw_pole_image(
    ax: plt.Axes,
    image: np.ndarray,
    title: str = "",
    radius: float = 3.0,
    vmax: float = 255,
    vmin: float = 0.5,
    spread: int = 1,
) -> None:
    """A Pole-Image as a reader can see it: theta (deg) across, r (m) down, empty cells white,
    each occupied cell drawn `spread` cells wider on every side (display only: a sparse view's
    few returns are single cells of 1 deg x 3.75 cm, invisible at figure size)."""
    shown = np.asarray(image)
    if spread:
        size = 2 * spread + 1  # theta wraps around the pole, r does not
        shown = ndimage.maximum_filter1d(
            ndimage.maximum_filter1d(shown, size, axis=1, mode="wrap"), size, axis=0, mode="nearest"
        )
    # vmin above 0: empty cells fall under it (white), value 1 (a point on the ground) stays visible.
    ax.imshow(
        shown, cmap=_cmap(), vmin=vmin, vmax=vmax, aspect="auto", interpolation="nearest", extent=(0, 360, radius, 0)
    )
    ax.set_title(title, fontsize=8)
    ax.set_xticks([0, 90, 180, 270, 360])
    ax.set_yticks([0, radius / 2, radius])
    ax.tick_params(labelsize=6)
