"""The registry of named camera models.

A model is four stages (:mod:`sightline.models.protocols`): projection → distortion → sensor →
intrinsics; its parameters are ``intrinsics + projection + distortion + sensor`` names, in that order.
Everything outside :mod:`sightline.models` reaches a model only through :class:`CameraModel`
(``project`` with Jacobians, ``unproject`` to unit rays, files), so adding a model touches only
``models/``, this registry and the tests. Checklist, in order:

1. Write or reuse its stages in ``models/`` (:mod:`~sightline.models.stages`, or a new module such
   as :mod:`~sightline.models.fisheye`), each satisfying its protocol: ``forward`` with Jacobians
   (``(..., 2, 3)`` / ``(..., 2, 2)`` and ``(..., 2, k)``), ``inverse`` (the projection's returns
   unit rays, NaN where undefined) and, for a projection, ``visible``.
2. :func:`register` a :class:`ModelSpec` below: a unique name, a one-line description, its stages,
   ``default_fixed``, ``opencv_compatible`` (``cv2.projectPoints`` computes it) or
   ``opencv_fisheye_compatible`` (``cv2.fisheye.projectPoints`` does), and ``opencv_layout`` (its
   OpenCV coefficient vector, if OpenCV has one). ``register`` checks the stages against the
   protocols and the layout against the parameter names.
3. In ``tests/test_models.py`` give each new parameter a range in ``RANGES`` and run
   ``pytest tests/test_models.py``: the parametrised suite picks up every registered model (round
   trip, Jacobians vs central differences, cv2 equivalence where flagged, file round trip).
   ``tests/test_projection_stage.py`` shows the whole procedure with a projection defined in a test.

Nothing else changes: calibration, the renderers, triangulation and camera files work through
:class:`CameraModel`. The exporters in :mod:`sightline.io.exports` refuse a model they cannot
express (not ``opencv_compatible``); teaching them a new format mapping is optional.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field

from sightline.errors import ModelError
from sightline.models.fisheye import DoubleSphere, Equidistant, KannalaBrandtDistortion
from sightline.models.protocols import Distortion, Projection, Sensor
from sightline.models.stages import (OPENCV_DISTORTION_ORDER, OPENCV_TILTED_ORDER, IdentitySensor, Intrinsics,
                                     NoDistortion, OpenCVTilt, PerpendicularPlaneDistortion, Pinhole, RadTanDistortion,
                                     ScheimpflugTilt)
from sightline.geometry.arrays import checked

#: OpenCV's 5-, 8- and 14-coefficient vectors of ``cv2.projectPoints`` and the 4-vector of ``cv2.fisheye``
OPENCV5 = OPENCV_DISTORTION_ORDER[:5]
OPENCV8 = OPENCV_DISTORTION_ORDER
OPENCV14 = OPENCV_TILTED_ORDER
OPENCV_FISHEYE = ("k1", "k2", "k3", "k4")


@dataclass(frozen=True)
class ModelSpec:
    """Metadata of a registered model: its stages, parameter names and flags.

    Parameters
    ----------
    name : str
        Unique model name (the ``model`` key of camera files).
    description : str
        One line for ``--help`` and docs.
    distortion : Distortion
        The distortion stage.
    sensor : Sensor
        The sensor stage (identity unless tilted).
    intrinsics : Intrinsics
        The affine pixel mapping ``fx fy cx cy skew``.
    has_tilt : bool
        The sensor is tilted.
    default_fixed : tuple of str
        Parameters calibration keeps fixed unless asked to free them.
    opencv_compatible : bool
        ``cv2.projectPoints(K, opencv_distortion())`` computes the same pixels (with skew = 0).
    projection : Projection
        The projection stage (default the pinhole, no parameters).
    opencv_layout : tuple of str
        OpenCV's distortion-coefficient vector for this model, in OpenCV's order: each entry a
        parameter name, or an OpenCV coefficient the model lacks (written as 0). ``()``: OpenCV has
        no vector for this model.
    opencv_fisheye_compatible : bool
        ``cv2.fisheye.projectPoints(K, opencv_distortion(), alpha = skew / fx)`` computes the same pixels.
    """

    name: str
    description: str
    distortion: Distortion
    sensor: Sensor = field(default_factory=IdentitySensor)
    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    has_tilt: bool = False
    #: parameters that calibration keeps fixed unless asked to free them
    default_fixed: tuple[str, ...] = ("skew",)
    #: does cv2.projectPoints compute the same thing (with skew = 0)?
    opencv_compatible: bool = True
    projection: Projection = field(default_factory=Pinhole)
    #: OpenCV's coefficient vector (names; absent names are 0); () if OpenCV has none
    opencv_layout: tuple[str, ...] = ()
    #: does cv2.fisheye.projectPoints compute the same thing?
    opencv_fisheye_compatible: bool = False

    @property
    def param_names(self) -> tuple[str, ...]:
        """All parameter names: intrinsics, projection, distortion, sensor."""
        return self.intrinsics.names + self.projection.names + self.distortion.names + self.sensor.names

    @property
    def n_params(self) -> int:
        """The number of parameters."""
        return len(self.param_names)

    @property
    def slices(self):
        """Slices of the parameter vector: (intrinsics, projection, distortion, sensor)."""
        a = len(self.intrinsics.names)
        b = a + len(self.projection.names)
        c = b + len(self.distortion.names)
        return slice(0, a), slice(a, b), slice(b, c), slice(c, c + len(self.sensor.names))


MODELS: dict[str, ModelSpec] = {}


def _check(spec: ModelSpec) -> None:
    for what, stage, proto in (("projection", spec.projection, Projection), ("distortion", spec.distortion, Distortion),
                               ("sensor", spec.sensor, Sensor)):
        if not isinstance(stage, proto):
            raise ModelError(f"model {spec.name!r}: its {what} stage {type(stage).__name__} lacks the "
                             f"{proto.__name__} protocol (names, forward, inverse"
                             f"{', visible' if proto is Projection else ''})")
    names = spec.param_names
    if len(set(names)) != len(names):
        raise ModelError(f"model {spec.name!r}: parameter names repeat: {' '.join(names)}")
    bad = set(spec.default_fixed) - set(names)
    if bad:
        raise ModelError(f"model {spec.name!r}: default_fixed names unknown parameter(s) {sorted(bad)}")
    known = set(OPENCV14) | set(OPENCV_FISHEYE)
    unknown = [n for n in spec.opencv_layout if n not in names and n not in known]
    if unknown:
        raise ModelError(f"model {spec.name!r}: opencv_layout names {unknown}, "
                         f"neither parameters nor OpenCV coefficients")
    if spec.opencv_compatible or spec.opencv_fisheye_compatible:
        lens = [n for n in spec.projection.names + spec.distortion.names + spec.sensor.names
                if n not in spec.opencv_layout]
        if lens:
            raise ModelError(f"model {spec.name!r} is flagged OpenCV-compatible but its opencv_layout lacks {lens}")


def register(spec: ModelSpec) -> ModelSpec:
    """Add a model to :data:`MODELS`.

    Parameters
    ----------
    spec : ModelSpec
        The model; its name must be new.

    Returns
    -------
    ModelSpec
        ``spec``.

    Raises
    ------
    ModelError
        The name is taken, a stage lacks its protocol, or the names/layout are inconsistent.
    """
    if not isinstance(spec, ModelSpec):
        from sightline.errors import ArgumentError

        raise ArgumentError(f"register takes a ModelSpec, got {type(spec).__name__} {spec!r:.40}")
    if spec.name in MODELS:
        raise ModelError(f"model {spec.name!r} is already registered")
    _check(spec)
    MODELS[spec.name] = spec
    return spec


@checked(name="str")
def unregister(name: str) -> ModelSpec:
    """Remove a model from :data:`MODELS` (for tests and plug-ins).

    Parameters
    ----------
    name : str
        A registered model name.

    Returns
    -------
    ModelSpec
        The removed spec.
    """
    get_spec(name)
    return MODELS.pop(name)


@contextmanager
def registered(spec: ModelSpec):
    """Register ``spec`` for the duration of a ``with`` block, then unregister it.

    Parameters
    ----------
    spec : ModelSpec
        A model whose name is not registered yet.

    Returns
    -------
    context manager
        Yields ``spec``.
    """
    register(spec)
    try:
        yield spec
    finally:
        MODELS.pop(spec.name, None)


@checked(name="str")
def get_spec(name: str) -> ModelSpec:
    """The registered spec of ``name``.

    Parameters
    ----------
    name : str
        A model name.

    Returns
    -------
    ModelSpec

    Raises
    ------
    ModelError
        Unknown name (the message lists the known ones).
    """
    try:
        return MODELS[name]
    except KeyError:
        raise ModelError(f"unknown camera model {name!r}; known: {', '.join(MODELS)}") from None


register(ModelSpec("pinhole", "pinhole, no distortion: fx fy cx cy skew", RadTanDistortion(()), opencv_layout=OPENCV5))
register(ModelSpec("radial1", "pinhole + one radial term k1", RadTanDistortion(("k1",)), opencv_layout=OPENCV5))
register(ModelSpec("radial2", "pinhole + radial k1 k2 (Heikkilä–Silvén's radial model)", RadTanDistortion(("k1", "k2")),
                   opencv_layout=OPENCV5))
register(ModelSpec("radtan4", "pinhole + radial k1 k2 + tangential p1 p2 (Bouguet's kc with k3 = 0)",
                   RadTanDistortion(("k1", "k2", "p1", "p2")), opencv_layout=OPENCV5))
register(ModelSpec("opencv5", "OpenCV's default: k1 k2 p1 p2 k3 (cv2.calibrateCamera semantics)",
                   RadTanDistortion(("k1", "k2", "p1", "p2", "k3")), opencv_layout=OPENCV5))
register(ModelSpec("opencv8", "OpenCV's rational model: k1 k2 p1 p2 k3 k4 k5 k6 (CALIB_RATIONAL_MODEL)",
                   RadTanDistortion(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")),
                   opencv_layout=OPENCV8))
register(ModelSpec("opencv-tilted", "OpenCV's tilted sensor (CALIB_TILTED_MODEL): k1 k2 p1 p2 k3, then tau_x tau_y "
                   "after distortion (radians); its 14-coefficient vector has k4-k6 s1-s4 = 0",
                   RadTanDistortion(("k1", "k2", "p1", "p2", "k3")), sensor=OpenCVTilt(), has_tilt=True,
                   opencv_layout=OPENCV14))
register(ModelSpec("scheimpflug", "paper 003's Scheimpflug camera: tilted sensor R_x(alpha_s) R_y(beta_s) (radians) "
                   "about the principal point, distortion k1 k2 k3 p1 p2 on the perpendicular plane "
                   "(measured -> ideal, normalized r^2)",
                   PerpendicularPlaneDistortion(), sensor=ScheimpflugTilt(), has_tilt=True,
                   opencv_compatible=False))
register(ModelSpec("fisheye", "OpenCV's fisheye (Kannala-Brandt): equidistant theta, theta_d = theta (1 + k1 theta^2 + "
                   "k2 theta^4 + k3 theta^6 + k4 theta^8) (cv2.fisheye semantics, alpha = skew / fx; beyond 90 deg too)",
                   KannalaBrandtDistortion(), projection=Equidistant(), opencv_compatible=False,
                   opencv_fisheye_compatible=True, opencv_layout=OPENCV_FISHEYE))
register(ModelSpec("ds", "Kalibr's double sphere (Usenko et al. 2018): xi alpha, no distortion; xi = alpha = 0 is the "
                   "pinhole", NoDistortion(), projection=DoubleSphere(), opencv_compatible=False))
