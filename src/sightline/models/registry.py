"""The registry of named camera models.

Adding a model (checklist, in order):

1. Write or reuse its stages in :mod:`sightline.models.stages` (forward with Jacobians, inverse).
2. Register a :class:`ModelSpec` below: a unique name, its stages, a one-line description,
   flags (``has_tilt`` …) and the default parameter values.
3. If other tools should read it, teach :mod:`sightline.io.exports` its parameter mapping.
4. Run ``pytest tests/test_models.py``: the parametrised suite picks up every registered model
   (round trip, Jacobians vs central differences, cv2 equivalence where defined, file round trip).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sightline.errors import ModelError
from sightline.models.stages import (IdentitySensor, Intrinsics, OpenCVTilt, PerpendicularPlaneDistortion,
                                     RadTanDistortion, ScheimpflugTilt)


@dataclass(frozen=True)
class ModelSpec:
    """Metadata of a registered model: its stages, parameter names and flags."""

    name: str
    description: str
    distortion: RadTanDistortion | PerpendicularPlaneDistortion
    sensor: object = field(default_factory=IdentitySensor)
    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    has_tilt: bool = False
    #: parameters that calibration keeps fixed unless asked to free them
    default_fixed: tuple[str, ...] = ("skew",)
    #: does cv2.projectPoints compute the same thing (with skew = 0)?
    opencv_compatible: bool = True

    @property
    def param_names(self) -> tuple[str, ...]:
        return self.intrinsics.names + self.distortion.names + self.sensor.names

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    @property
    def slices(self):
        a = len(self.intrinsics.names)
        b = a + len(self.distortion.names)
        return slice(0, a), slice(a, b), slice(b, b + len(self.sensor.names))


MODELS: dict[str, ModelSpec] = {}


def register(spec: ModelSpec) -> ModelSpec:
    if spec.name in MODELS:
        raise ModelError(f"model {spec.name!r} is already registered")
    MODELS[spec.name] = spec
    return spec


def get_spec(name: str) -> ModelSpec:
    try:
        return MODELS[name]
    except KeyError:
        raise ModelError(f"unknown camera model {name!r}; known: {', '.join(MODELS)}") from None


register(ModelSpec("pinhole", "pinhole, no distortion: fx fy cx cy skew", RadTanDistortion(())))
register(ModelSpec("radial1", "pinhole + one radial term k1", RadTanDistortion(("k1",))))
register(ModelSpec("radial2", "pinhole + radial k1 k2 (Heikkilä–Silvén's radial model)", RadTanDistortion(("k1", "k2"))))
register(ModelSpec("radtan4", "pinhole + radial k1 k2 + tangential p1 p2 (Bouguet's kc with k3 = 0)",
                   RadTanDistortion(("k1", "k2", "p1", "p2"))))
register(ModelSpec("opencv5", "OpenCV's default: k1 k2 p1 p2 k3 (cv2.calibrateCamera semantics)",
                   RadTanDistortion(("k1", "k2", "p1", "p2", "k3"))))
register(ModelSpec("opencv8", "OpenCV's rational model: k1 k2 p1 p2 k3 k4 k5 k6 (CALIB_RATIONAL_MODEL)",
                   RadTanDistortion(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"))))
register(ModelSpec("opencv-tilted", "OpenCV's tilted sensor (CALIB_TILTED_MODEL): k1 k2 p1 p2 k3, then tau_x tau_y "
                   "after distortion (radians); its 14-coefficient vector has k4-k6 s1-s4 = 0",
                   RadTanDistortion(("k1", "k2", "p1", "p2", "k3")), sensor=OpenCVTilt(), has_tilt=True))
register(ModelSpec("scheimpflug", "paper 003's Scheimpflug camera: tilted sensor R_x(alpha_s) R_y(beta_s) (radians) "
                   "about the principal point, distortion k1 k2 k3 p1 p2 on the perpendicular plane "
                   "(measured -> ideal, normalized r^2)",
                   PerpendicularPlaneDistortion(), sensor=ScheimpflugTilt(), has_tilt=True,
                   opencv_compatible=False))
