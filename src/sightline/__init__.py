"""sightline: geometric calibration of cameras, projectors and line-laser sensors."""

__version__ = "0.1.0"
