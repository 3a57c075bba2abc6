"""The twin's ground: height z(x, y) in W, the real relief of the pole map smoothed, plus small waves."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial import cKDTree

from spl.geometry import libm

if TYPE_CHECKING:  # annotations only
    from spl.config import TwinConfig


@dataclass
class Terrain:
    """Ground height z(x, y) in W: real relief (from the poles) plus small roughness."""

    relief: RegularGridInterpolator
    rough_k: np.ndarray  # (n, 2) wave vectors
    rough_phase: np.ndarray
    rough_amp: np.ndarray

    @classmethod
    def fit(cls, poles: np.ndarray, origin: np.ndarray, cfg: TwinConfig, rng: np.random.Generator) -> Terrain:
        """Kernel-smoothed pole z on a 5 m grid (sigma 20 m), 0 at `origin`, plus waves."""
        lo, hi = poles[:, :2].min(0) - 300, poles[:, :2].max(0) + 300
        gx, gy = np.arange(lo[0], hi[0], 5.0), np.arange(lo[1], hi[1], 5.0)
        grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        tree = cKDTree(poles[:, :2])
        # Gaussian weights of the poles within 60 m; a weak prior on the mean where none are.
        idx = tree.query_ball_point(grid, 60.0)
        z = poles[:, 2]
        mean = float(np.median(z))
        lengths = np.fromiter((len(i) for i in idx), int, len(idx))
        flat = np.concatenate([np.asarray(i, dtype=int) for i in idx]) if lengths.sum() else np.zeros(0, int)
        owner = np.repeat(np.arange(len(grid)), lengths)
        d2 = ((grid[owner] - poles[flat, :2]) ** 2).sum(1)
        w = libm.exp(-d2 / (2 * 20.0**2))
        wsum = np.bincount(owner, w, len(grid)) + 0.05
        values = (np.bincount(owner, w * z[flat], len(grid)) + 0.05 * mean) / wsum
        table = values.reshape(len(gx), len(gy)) * cfg.terrain_relief_scale
        relief = RegularGridInterpolator((gx, gy), table, bounds_error=False, fill_value=None)
        table -= relief(origin[None])[0]
        relief = RegularGridInterpolator((gx, gy), table, bounds_error=False, fill_value=None)
        n = 12
        wavelength = rng.uniform(4.0, 30.0, n)
        angle = rng.uniform(0, 2 * np.pi, n)
        k = (2 * np.pi / wavelength)[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        amp = cfg.terrain_roughness_m * rng.uniform(0.3, 1.0, n) / np.sqrt(n / 2)
        return cls(relief, k, rng.uniform(0, 2 * np.pi, n), amp)

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground z at (N, 2) points."""
        xy = np.atleast_2d(xy)
        # sums in a fixed order, not BLAS products, whose rounding depends on the CPU's kernel
        phase = xy[:, 0, None] * self.rough_k[:, 0] + xy[:, 1, None] * self.rough_k[:, 1] + self.rough_phase
        waves = np.sin(phase)
        total = waves[:, 0] * self.rough_amp[0]
        for j in range(1, len(self.rough_amp)):
            total += waves[:, j] * self.rough_amp[j]
        return self.relief(xy) + total
