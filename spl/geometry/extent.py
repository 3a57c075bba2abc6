"""Where a local map can report a pole: `detect.extent`, shared by 02 (what it reports), 03 (what
it observes and counts as missed) and the detection scores (what a map could have found).

- disc: within `detect.max_range` of the map's reference sensor (this project's default);
- square: inside a `detect.square_m` square centred on the reference sensor and turned with the
  robot's heading, as Polex's local map is (its NCLT configuration: 30 x 30 m, so 15 m along the
  robot's axes and 21.2 m at the corners).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Extent:
    kind: str  # "disc" or "square"
    size: float  # the disc's radius or the square's side (m)

    @classmethod
    def of(cls, detect) -> Extent:
        """The extent a DetectConfig declares."""
        return cls(detect.extent, detect.max_range if detect.extent == "disc" else detect.square_m)

    @property
    def reach(self) -> float:
        """The farthest a reported pole can be from the reference sensor (m)."""
        return self.size if self.kind == "disc" else self.size / np.sqrt(2.0)

    @property
    def inscribed(self) -> float:
        """The largest disc inside the extent (m): every pole this close is always inside."""
        return self.size if self.kind == "disc" else self.size / 2.0

    def contains(self, dx: np.ndarray, dy: np.ndarray, heading: np.ndarray | float = 0.0) -> np.ndarray:
        """Whether offsets (dx, dy) in W from the reference sensor lie inside, the square turned by
        `heading` (rad, the robot's yaw in W; ignored by the disc)."""
        dx, dy = np.asarray(dx, dtype=np.float64), np.asarray(dy, dtype=np.float64)
        if self.kind == "disc":
            return np.hypot(dx, dy) <= self.size
        c, s = np.cos(heading), np.sin(heading)
        forward, left = c * dx + s * dy, -s * dx + c * dy
        half = self.size / 2.0
        return (np.abs(forward) <= half) & (np.abs(left) <= half)
