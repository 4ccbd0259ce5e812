"""Geometry: rotations and poses, homogeneous points and lines, rays. No I/O, no images."""

from sightline.geometry.errors import DegenerateGeometryError, ShapeError, SightlineError
from sightline.geometry.homogeneous import (cross_ratio, fit_line, from_homogeneous, harmonic_conjugate,
                                            intersect_lines, line_through, normalize_line,
                                            point_line_distance, to_homogeneous, vanishing_point)
from sightline.geometry.pose import Pose
from sightline.geometry.rays import (closest_point_to_rays, closest_points_to_rays, ray_plane_intersection,
                                     solve_symmetric_3x3)
from sightline.geometry.rotations import (EULER_CONVENTIONS, camera_center, compose, euler_from_matrix, invert,
                                          matrix_from_euler, matrix_from_rotvec, rotate_with_jacobian,
                                          rotvec_from_matrix, skew, so3_left_jacobian)

__all__ = [
    "SightlineError", "ShapeError", "DegenerateGeometryError", "Pose",
    "to_homogeneous", "from_homogeneous", "normalize_line", "line_through", "intersect_lines",
    "point_line_distance", "fit_line", "vanishing_point", "cross_ratio", "harmonic_conjugate",
    "ray_plane_intersection", "closest_point_to_rays", "closest_points_to_rays", "solve_symmetric_3x3",
    "EULER_CONVENTIONS", "matrix_from_euler", "euler_from_matrix", "matrix_from_rotvec", "rotvec_from_matrix",
    "skew", "so3_left_jacobian", "rotate_with_jacobian", "camera_center", "compose", "invert",
]
