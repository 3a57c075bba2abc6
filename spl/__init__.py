"""spl: pole-centric LiDAR descriptors under sparse, long-range observations (the SPL study)."""

__version__ = "0.1.0"
