"""04_pole_image parameters (one section of the study's typed configuration: `image.*`)."""

from __future__ import annotations

from dataclasses import dataclass

from spl.errors import ConfigError

ENCODINGS = ("max_height", "iris", "count")
THETA_REFS = ("world", "sensor")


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

    def validate(self) -> None:
        if self.radius <= 0 or self.z_max <= 0:
            raise ConfigError(f"image.radius and image.z_max must be > 0, got {self.radius}, {self.z_max}")
        if self.rows < 1 or self.cols < 1 or self.chunk_size < 1:
            raise ConfigError("image.rows, image.cols and image.chunk_size must be >= 1")
        if self.encoding not in ENCODINGS:
            raise ConfigError(f"image.encoding must be one of {', '.join(ENCODINGS)}, got '{self.encoding}'")
        if self.theta_ref not in THETA_REFS:
            raise ConfigError(f"image.theta_ref must be one of {', '.join(THETA_REFS)}, got '{self.theta_ref}'")
