"""Camera models built from stages (projection → distortion → sensor → intrinsics), and their registry."""

from sightline.models.camera import CameraModel, ProjectionJacobians
from sightline.models.posed import PosedCamera
from sightline.models.protocols import Distortion, Projection, Sensor
from sightline.models.registry import MODELS, ModelSpec, get_spec, register, registered, unregister

__all__ = ["CameraModel", "ProjectionJacobians", "PosedCamera", "MODELS", "ModelSpec", "get_spec", "register",
           "registered", "unregister", "Projection", "Distortion", "Sensor"]
