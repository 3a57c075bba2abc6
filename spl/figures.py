"""What every stage's figures share: atomic PNG writing and the session colours."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from spl.artifacts import atomic_path

SESSION_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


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
