"""04_pole_image parameters (one section of the study's typed configuration: `image.*`)."""

from __future__ import annotations

from dataclasses import dataclass

from spl.errors import ConfigError

ENCODINGS = ("max_height", "iris", "count")
THETA_REFS = ("world", "sensor")
GROUND_MODES = ("track", "scan", "sensor")


@dataclass
class PoleImageConfig:
    """Pole-Image: pole-centric cylindrical projection of a scan's points (Xie & Tanaka)."""

    radius: float = 3.0  # points within this horizontal distance of the pole centre (m)
    rows: int = 80  # radial bins, row 0 at the pole
    cols: int = 360  # azimuth bins (one degree each by default)
    encoding: str = "max_height"  # max_height | iris | count
    theta_ref: str = "world"  # world: theta from +x of W; sensor: theta = 0 towards the sensor
    z_max: float = 8.0  # heights above the pole's ground level mapped to the grey scale (m)
    chunk_size: int = 4096  # images written per streaming chunk
    ground: str = "track"  # pole's ground level: track (shared by a track's images) | scan | sensor
    ground_quantile: float = 0.25  # track: this quantile of the observations' lowest points
    below_ground: float = 0.25  # points down to this far below the ground are kept (at height 0)
    count_max: int = 32  # count: this many points in a cell (one per laser) map to 255
    min_return_range: float = 2.5  # returns closer to the sensor are the robot itself (m)

    def validate(self) -> None:
        for name in ("radius", "z_max"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"image.{name} must be > 0, got {getattr(self, name)}")
        for name in ("rows", "cols", "chunk_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"image.{name} must be >= 1, got {getattr(self, name)}")
        if self.encoding not in ENCODINGS:
            raise ConfigError(f"image.encoding must be one of {', '.join(ENCODINGS)}, got '{self.encoding}'")
        if self.theta_ref not in THETA_REFS:
            raise ConfigError(f"image.theta_ref must be one of {', '.join(THETA_REFS)}, got '{self.theta_ref}'")
        if self.ground not in GROUND_MODES:
            raise ConfigError(f"image.ground must be one of {', '.join(GROUND_MODES)}, got '{self.ground}'")
        if not 0 <= self.ground_quantile <= 1:
            raise ConfigError(f"image.ground_quantile must be in [0, 1], got {self.ground_quantile}")
        if self.below_ground < 0 or self.min_return_range < 0:
            raise ConfigError("image.below_ground and image.min_return_range must be >= 0, got "
                              f"{self.below_ground}, {self.min_return_range}")
        if self.count_max < 2:
            raise ConfigError(f"image.count_max must be >= 2, got {self.count_max}")
