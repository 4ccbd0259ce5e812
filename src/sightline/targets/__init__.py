"""Target geometry: 3D feature points and ids; knows nothing about images."""

from sightline.targets.planar import Checkerboard, DotGrid
from sightline.targets.spec import parse_length, parse_target, target_from_dict

__all__ = ["Checkerboard", "DotGrid", "parse_target", "parse_length", "target_from_dict"]
