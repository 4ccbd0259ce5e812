"""A camera model with its pose: the one posed-camera type (cameras of a rig, the projector, simulators).

``PosedCamera(model, cam_from_world, name)`` projects world points and casts world rays. A projector
is a posed camera model used backwards (its ``cam_from_world`` is projector ← world).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sightline.errors import SightlineError
from sightline.geometry.pose import Pose
from sightline.models.camera import CameraModel


@dataclass(frozen=True, eq=False)
class PosedCamera:
    """A camera model and the pose mapping world points into its frame.

    Parameters
    ----------
    model : the camera's :class:`~sightline.models.camera.CameraModel`.
    cam_from_world : :class:`~sightline.geometry.pose.Pose`, ``p_cam = R p_world + t``.
    name : optional label (a rig camera's name, ``"projector"``).
    """

    model: CameraModel
    cam_from_world: Pose
    name: str = ""

    def __post_init__(self):
        if not isinstance(self.model, CameraModel):
            raise SightlineError(f"PosedCamera: model must be a CameraModel, got {type(self.model).__name__}")
        if not isinstance(self.cam_from_world, Pose):
            raise SightlineError(f"PosedCamera: cam_from_world must be a Pose, got {type(self.cam_from_world).__name__}")

    @property
    def center(self) -> np.ndarray:
        """The center of projection in the world frame (3,)."""
        return self.cam_from_world.center

    @property
    def world_from_cam(self) -> Pose:
        """The inverse pose, world ← camera."""
        return self.cam_from_world.inverse()

    def with_pose(self, cam_from_world: Pose) -> "PosedCamera":
        """A copy with another pose.

        Parameters
        ----------
        cam_from_world : Pose
            The new pose camera ← world.

        Returns
        -------
        PosedCamera
        """
        return replace(self, cam_from_world=cam_from_world)

    def with_model(self, model: CameraModel) -> "PosedCamera":
        """A copy with another model.

        Parameters
        ----------
        model : CameraModel
            The new model.

        Returns
        -------
        PosedCamera
        """
        return replace(self, model=model)

    def project(self, points_world, jacobians: bool = False):
        """Pixels (..., 2) of world points (..., 3); see :meth:`CameraModel.project` (pose columns = rvec, t).

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points (the pose's length unit).
        jacobians : bool, optional
            Also return :class:`~sightline.models.camera.ProjectionJacobians` (pose columns w.r.t. rvec, t).

        Returns
        -------
        pixels : ndarray, shape (..., 2)
            NaN where the projection does not see a point.
        jac : ProjectionJacobians
            Only if ``jacobians``.
        """
        p = self.cam_from_world
        return self.model.project(points_world, p.rvec, p.t, jacobians=jacobians)

    def to_camera(self, points_world) -> np.ndarray:
        """World points (..., 3) in the camera frame.

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points (any length unit, the pose's).

        Returns
        -------
        ndarray, shape (..., 3)
            ``R p + t``: the points in the camera frame, in the same unit; ``z > 0`` in front of the camera.
        """
        return self.cam_from_world.apply(points_world)

    def rays(self, pixels):
        """World rays through pixels (..., 2): ``(origin (3,), unit directions (..., 3))``.

        NaN where unprojection fails.

        Parameters
        ----------
        pixels : array_like, shape (..., 2)
            Pixel coordinates.

        Returns
        -------
        origin : ndarray, shape (3,)
            The center of projection in the world frame.
        directions : ndarray, shape (..., 3)
            Unit ray directions in the world frame; NaN where the model cannot unproject.
        """
        d_cam = self.model.unproject(pixels)
        return self.center, self.cam_from_world.inverse().rotate(d_cam)

    def __eq__(self, other):
        return (isinstance(other, PosedCamera) and self.name == other.name and self.model == other.model
                and self.cam_from_world == other.cam_from_world)

    def __hash__(self):
        return hash((self.name, self.model, self.cam_from_world))

    def __repr__(self):
        label = f"{self.name!r}, " if self.name else ""
        return f"PosedCamera({label}{self.model.name}, {self.cam_from_world!r})"
