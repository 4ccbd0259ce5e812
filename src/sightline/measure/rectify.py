"""Undistortion and stereo rectification of images, for every camera model.

Both map each pixel of an *ideal pinhole* image back into the source image and resample there
(``cv2.remap``). The maps come from the model's own projection: an output pixel ``(u', v')`` is
the ray ``R^T K'^{-1} (u', v', 1)`` in the source camera (``R`` the rectifying rotation, identity
for plain undistortion), and :meth:`CameraModel.project` of that ray is where to sample. So a
Scheimpflug, tilted, fisheye or double-sphere camera undistorts exactly like an OpenCV one, and
straight lines in the scene are straight in the output.

The ideal camera ``K'`` follows ``cv2.getOptimalNewCameraMatrix``'s free scaling ``alpha``: ``0``
maps the largest rectangle of valid pixels onto the output (no black border), ``1`` keeps every
source pixel (black around). For OpenCV-compatible models ``K'`` *is*
``cv2.getOptimalNewCameraMatrix(K, D, size, alpha)``; for the others (:func:`optimal_pinhole`) it
is the same construction on the model's unprojection (a 9 × 9 grid of source pixels, inner and
outer rectangles of their pinhole coordinates, linear blend by ``alpha``). A pinhole image covers
less than 180°: rays further than ``fov_deg / 2`` from the axis are clamped to that angle when the
rectangles are formed, so a fisheye's undistorted image spans at most ``fov_deg`` (default
:data:`DEFAULT_FOV_DEG`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline._docs import fill
from sightline.errors import SightlineError
from sightline.geometry import Pose
from sightline.geometry.arrays import checked

#: the widest field (degrees, full angle) an undistorted pinhole image covers unless asked otherwise
DEFAULT_FOV_DEG = 120.0
#: source-pixel grid (per side) whose rays bound the ideal camera, as in OpenCV's icvGetRectangles
GRID = 9


def _opencv_route(model) -> bool:
    spec = model.spec
    return spec.opencv_compatible and not spec.has_tilt and model.get("skew") == 0.0


def _check_alpha(alpha: float) -> float:
    alpha = float(alpha)
    if not 0.0 <= alpha <= 1.0:
        raise SightlineError(f"alpha must be in [0, 1] (0: only valid pixels, 1: every source pixel), got {alpha:g}")
    return alpha


def _normalized_grid(model, R=None, fov_deg: float = DEFAULT_FOV_DEG, grid: int = GRID):
    """Pinhole coordinates (grid, grid, 2) of a grid of source pixels, in the frame rotated by R."""
    w, h = model.image_size
    g = np.arange(grid) / (grid - 1)
    U, V = np.meshgrid(g * (w - 1), g * (h - 1))             # pixel centers 0 .. w - 1, as OpenCV 5's grid
    rays = model.unproject(np.stack([U, V], -1))          # NaN outside a model's image circle: ignored
    if not np.isfinite(rays).all(-1).any():
        raise SightlineError(f"model {model.name}: no pixel of the image unprojects to a ray; "
                             f"cannot bound an undistorted image")
    if R is not None:
        rays = rays @ np.asarray(R, float).T
    half = np.radians(float(fov_deg)) / 2
    if not 0 < half < np.pi / 2:
        raise SightlineError(f"fov_deg must be in (0, 180), got {fov_deg:g}")
    theta = np.arctan2(np.hypot(rays[..., 0], rays[..., 1]), rays[..., 2])
    rho = np.hypot(rays[..., 0], rays[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        m = rays[..., :2] / rays[..., 2:]
        clamp = theta > half
        direction = rays[..., :2] / np.where(rho > 0, rho, 1.0)[..., None]
    m = np.where(clamp[..., None], np.tan(half) * direction, m)
    return m


def _rectangles(m):
    """OpenCV's inner and outer rectangles (x0, y0, x1, y1) of a (grid, grid, 2) array.

    Grid points that are the image of no ray (NaN: outside a model's valid image circle) are left
    out: the inner rectangle comes from the border of the largest centred sub-grid whose border
    is valid (the whole grid, as OpenCV, when every point is), the outer one from every valid point.
    """
    fin = np.isfinite(m).all(-1)
    n = min(m.shape[:2])
    for k in range((n + 1) // 2):
        sub, ok = m[k:m.shape[0] - k, k:m.shape[1] - k], fin[k:m.shape[0] - k, k:m.shape[1] - k]
        if ok[0].all() and ok[-1].all() and ok[:, 0].all() and ok[:, -1].all():
            break
    else:
        raise SightlineError("no valid ring of image pixels around the center; cannot bound an undistorted image")
    inner = (sub[:, 0, 0].max(), sub[0, :, 1].max(), sub[:, -1, 0].min(), sub[-1, :, 1].min())
    outer = (m[fin][:, 0].min(), m[fin][:, 1].min(), m[fin][:, 0].max(), m[fin][:, 1].max())
    return inner, outer


def _blend(inner, outer, size, alpha, square: bool = False):
    w, h = size
    ks = []
    for x0, y0, x1, y1 in (inner, outer):
        if not (x1 > x0 and y1 > y0):
            raise SightlineError("the valid region of the image is empty after undistortion; try alpha = 1")
        fx, fy = (w - 1) / (x1 - x0), (h - 1) / (y1 - y0)
        if square:
            fx = fy = min(fx, fy)
            cx = (w - 1) / 2 - fx * (x0 + x1) / 2
            cy = (h - 1) / 2 - fy * (y0 + y1) / 2
        else:
            cx, cy = -fx * x0, -fy * y0
        ks.append(np.array([fx, fy, cx, cy]))
    fx, fy, cx, cy = ks[0] * (1 - alpha) + ks[1] * alpha
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@checked(model="model", alpha="number", fov_deg="positive?", new_size="vec2?")
def optimal_pinhole(model, alpha: float = 0.0, *, fov_deg: float | None = None, new_size=None) -> np.ndarray:
    """The camera matrix ``K'`` of the ideal pinhole image of ``model``.

    Parameters
    ----------
    model : CameraModel
        Any registered model.
    alpha : float, default 0
        Free scaling in [0, 1] as ``cv2.getOptimalNewCameraMatrix``'s: 0 keeps only valid pixels,
        1 every source pixel.
    fov_deg : float, optional
        The widest field (full angle, degrees) the ideal image may cover (default
        :data:`DEFAULT_FOV_DEG`). Ignored for OpenCV-compatible models unless given.
    new_size : (int, int), optional
        The output image size (default: the model's).

    Returns
    -------
    (3, 3) ndarray
        ``[[fx', 0, cx'], [0, fy', cy'], [0, 0, 1]]``.
    """
    alpha = _check_alpha(alpha)
    size = tuple(int(s) for s in (new_size or model.image_size))
    if _opencv_route(model) and fov_deg is None:
        import cv2

        K, _ = cv2.getOptimalNewCameraMatrix(model.K, model.opencv_distortion(), tuple(model.image_size), alpha,
                                             size)
        return np.asarray(K, float)
    m = _normalized_grid(model, fov_deg=DEFAULT_FOV_DEG if fov_deg is None else fov_deg)
    inner, outer = _rectangles(m)
    return _blend(inner, outer, size, alpha)


@checked(model="model", K_new="mat3", R="mat3?", size="vec2?")
@fill
def remap_tables(model, K_new, R=None, size=None):
    """The ``cv2.remap`` tables from an ideal pinhole image into ``model``'s image.

    %(undistort_source_camera)s
    K_new : (3, 3) array
        The ideal camera's matrix.
    R : (3, 3) array, optional
        ``rectified_from_camera`` rotation (identity: plain undistortion).
    size : (int, int), optional
        Output ``(width, height)`` (default: the model's).

    Returns
    -------
    map_x, map_y : (H, W) float32 arrays
        Source pixel of each output pixel; -1e4 (far outside any image, so
        ``cv2.remap`` gives its constant border) where the model sees no such ray.
    """
    w, h = (int(s) for s in (size or model.image_size))
    U, V = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    Kinv = np.linalg.inv(np.asarray(K_new, float))
    rays = np.stack([U, V, np.ones_like(U)], -1) @ Kinv.T
    if R is not None:
        rays = rays @ np.asarray(R, float)               # camera ray = R^T rectified ray
    uv = model.project(rays)
    bad = ~np.isfinite(uv).all(-1)
    uv[bad] = -1.0e4                                     # far outside: remap's constant border
    return uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32)


def _remap(image, maps):
    import cv2

    img = np.asarray(image)
    return cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


@fill
@dataclass(frozen=True, eq=False)
class Undistortion:
    """An undistortion: the ideal pinhole camera and the remap tables into the source camera.

    %(undistort_source_camera)s
    K : (3, 3) ndarray
        The ideal pinhole's matrix.
    map_x, map_y : (H, W) float32 ndarrays
        The ``cv2.remap`` tables.
    """

    model: object
    K: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray

    def apply(self, image) -> np.ndarray:
        """The undistorted image (bilinear, black outside the source).

        Parameters
        ----------
        image : (H, W) or (H, W, C) array
            A source image of the model's size.

        Returns
        -------
        ndarray
            Same dtype, the ideal image's size.
        """
        img = np.asarray(image)
        if img.shape[:2] != (self.model.image_size[1], self.model.image_size[0]):
            raise SightlineError(f"image is {img.shape[1]}x{img.shape[0]}, the camera "
                                 f"{self.model.image_size[0]}x{self.model.image_size[1]}")
        return _remap(img, (self.map_x, self.map_y))

    @fill
    def points(self, pixels) -> np.ndarray:
        """Where source pixels land in the undistorted image.

        %(pixels_in)s

        Returns
        -------
        (..., 2) array
            NaN for rays at or behind 90°.
        """
        return _to_pinhole(self.model, pixels, self.K)

    def pinhole_model(self):
        """The ideal camera as a sightline ``pinhole`` model.

        Returns
        -------
        CameraModel
        """
        from sightline.models import CameraModel

        K = self.K
        return CameraModel.create("pinhole", (self.map_x.shape[1], self.map_x.shape[0]), fx=K[0, 0], fy=K[1, 1],
                                  cx=K[0, 2], cy=K[1, 2])


def _to_pinhole(model, pixels, K, R=None):
    r = model.unproject(pixels)
    if R is not None:
        r = r @ np.asarray(R, float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where((r[..., 2] > 0)[..., None], r[..., :2] / r[..., 2:], np.nan)
    return m @ np.asarray(K, float)[:2, :2].T + np.asarray(K, float)[:2, 2]


@checked(model="model", alpha="number", fov_deg="positive?", new_size="vec2?")
def undistortion(model, alpha: float = 0.0, *, fov_deg: float | None = None, new_size=None) -> Undistortion:
    """The undistortion of ``model`` onto its ideal pinhole image (see the module docs).

    Parameters
    ----------
    model : CameraModel
        Any registered model.
    alpha : float, default 0
        Free scaling (see :func:`optimal_pinhole`).
    fov_deg : float, optional
        The widest field the ideal image covers (wide-angle models; default 120°).
    new_size : (int, int), optional
        Output size (default: the model's).

    Returns
    -------
    Undistortion
    """
    K = optimal_pinhole(model, alpha, fov_deg=fov_deg, new_size=new_size)
    mx, my = remap_tables(model, K, size=new_size)
    return Undistortion(model, K, mx, my)


# -------------------------------------------------------------------------------------------- stereo
@dataclass(frozen=True, eq=False)
class StereoRectification:
    """A rectified stereo pair: rotations, projection matrices and remap tables.

    Parameters
    ----------
    left, right : CameraModel
        The source cameras.
    R1, R2 : (3, 3) ndarray
        ``rectified_from_camera`` rotations of the left and right camera.
    P1, P2 : (3, 4) ndarray
        The rectified cameras' projection matrices (in the rectified left frame; ``P2[0, 3] = fx' T_x``).
    Q : (4, 4) ndarray
        Disparity-to-depth matrix, as ``cv2.stereoRectify``'s.
    maps1, maps2 : tuple of (H, W) float32 ndarrays
        ``cv2.remap`` tables of the left and right images.
    route : str
        ``"opencv"`` (``cv2.stereoRectify`` + ``initUndistortRectifyMap``) or ``"rays"``.
    """

    left: object
    right: object
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    maps1: tuple
    maps2: tuple
    route: str

    def apply(self, left_image, right_image):
        """The rectified left and right images.

        Parameters
        ----------
        left_image, right_image : arrays
            Source images of the two cameras' sizes.

        Returns
        -------
        (ndarray, ndarray)
        """
        return _remap(left_image, self.maps1), _remap(right_image, self.maps2)

    def points(self, left_pixels=None, right_pixels=None):
        """Where source pixels land in the rectified images.

        Parameters
        ----------
        left_pixels, right_pixels : (..., 2) arrays, optional

        Returns
        -------
        (ndarray or None, ndarray or None)
        """
        out = []
        for model, px, R, P in ((self.left, left_pixels, self.R1, self.P1), (self.right, right_pixels, self.R2,
                                                                               self.P2)):
            out.append(None if px is None else _to_pinhole(model, px, P[:, :3], R))
        return tuple(out)


@checked(left="model", right="model", alpha="number", fov_deg="positive?", new_size="vec2?")
def stereo_rectify(left, right, right_from_left: Pose, alpha: float = 0.0, *, fov_deg: float | None = None,
                   new_size=None) -> StereoRectification:
    """Rectify a stereo pair so that corresponding points share an image row.

    Two OpenCV-compatible cameras of one size take OpenCV's route: ``cv2.stereoRectify`` (Bouguet,
    ``CALIB_ZERO_DISPARITY``, the given ``alpha``) and ``cv2.initUndistortRectifyMap``. Any other
    pair (fisheye, double sphere, Scheimpflug, tilted, different sizes) takes the ray route: the
    same rotations (``cv2.stereoRectify`` of the rotation and baseline alone), one square-pixel
    ideal camera for both whose inner/outer rectangles are the intersection/union of the two
    cameras' (blended by ``alpha``, rays clamped to ``fov_deg``), and maps from each model's
    projection.

    Parameters
    ----------
    left, right : CameraModel
        The two cameras.
    right_from_left : Pose
        ``p_right = R p_left + t`` (the right camera's pose in the left camera's frame, inverted).
    alpha : float, default 0
        Free scaling (0: only valid pixels, 1: every source pixel).
    fov_deg : float, optional
        Ray route: the widest field the rectified images cover (default 120°).
    new_size : (int, int), optional
        Output size (default: the left camera's).

    Returns
    -------
    StereoRectification
    """
    import cv2

    alpha = _check_alpha(alpha)
    if not isinstance(right_from_left, Pose):
        raise SightlineError(f"right_from_left must be a sightline.geometry.Pose, got {type(right_from_left).__name__}")
    R = np.asarray(right_from_left.R, float)
    T = np.asarray(right_from_left.t, float).reshape(3, 1)
    if not np.linalg.norm(T) > 0:
        raise SightlineError("the two cameras share a center (zero baseline): nothing to rectify")
    size = tuple(int(s) for s in (new_size or left.image_size))
    if _opencv_route(left) and _opencv_route(right) and left.image_size == right.image_size and fov_deg is None:
        D1, D2 = left.opencv_distortion(), right.opencv_distortion()
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(left.K, D1, right.K, D2, tuple(left.image_size), R, T,
                                                    flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha, newImageSize=size)
        m1 = cv2.initUndistortRectifyMap(left.K, D1, R1, P1, size, cv2.CV_32FC1)
        m2 = cv2.initUndistortRectifyMap(right.K, D2, R2, P2, size, cv2.CV_32FC1)
        return StereoRectification(left, right, R1, R2, P1, P2, Q, tuple(m1), tuple(m2), "opencv")
    # ray route: Bouguet's rotations from the geometry alone (no distortion enters them)
    K0 = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    R1, R2, _, _, _, _, _ = cv2.stereoRectify(K0, np.zeros(5), K0, np.zeros(5), size, R, T,
                                              flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)
    fov = DEFAULT_FOV_DEG if fov_deg is None else fov_deg
    rects = [_rectangles(_normalized_grid(m, Ri, fov)) for m, Ri in ((left, R1), (right, R2))]
    (i1, o1), (i2, o2) = rects
    inner = (max(i1[0], i2[0]), max(i1[1], i2[1]), min(i1[2], i2[2]), min(i1[3], i2[3]))
    outer = (min(o1[0], o2[0]), min(o1[1], o2[1]), max(o1[2], o2[2]), max(o1[3], o2[3]))
    K = _blend(inner, outer, size, alpha, square=True)
    P1 = np.hstack([K, np.zeros((3, 1))])
    Tr = R2 @ T                                          # the right center in the rectified right frame
    P2 = np.hstack([K, np.array([[K[0, 0] * Tr[0, 0]], [0.0], [0.0]])])
    Q = np.array([[1.0, 0, 0, -K[0, 2]], [0, 1.0, 0, -K[1, 2]], [0, 0, 0, K[0, 0]], [0, 0, -1.0 / Tr[0, 0], 0]])
    m1 = remap_tables(left, K, R1, size)
    m2 = remap_tables(right, K, R2, size)
    return StereoRectification(left, right, R1, R2, P1, P2, Q, m1, m2, "rays")


# -------------------------------------------------------------------------------------------- files
@checked(path="path")
@fill
def read_stereo(path):
    """Read a stereo result: ``{"devices": [camera, camera], "poses": [{"name", "R", "t"}, ...]}``.

    Each device is a camera dict (``{"name", "model", "image_size", "parameters"}``, as
    :meth:`CameraModel.to_dict` plus a name); each pose names a device and gives
    ``device_from_reference`` (``R`` a 3×3 matrix or a rotation vector, ``t`` in mm). A device
    without a pose is the reference (identity). The first two devices are the left and right
    cameras.

    %(path_json_in)s

    Returns
    -------
    left, right : CameraModel
    right_from_left : Pose
    names : (str, str)

    Raises
    ------
    FileFormatError
        Missing or malformed entries.
    """
    from sightline.errors import FileFormatError
    from sightline.io._jsonfile import load_json
    from sightline.models import CameraModel

    doc = load_json(path, "stereo file")
    schema = doc.get("schema") if isinstance(doc, dict) else None
    if schema is not None and schema != "sightline.stereo/1":       # schema-less documents are read as before
        raise FileFormatError(f"{path}: unknown schema {schema!r}; expected sightline.stereo/1")
    devices = doc.get("devices") if isinstance(doc, dict) else None
    if not isinstance(devices, list) or len(devices) < 2:
        raise FileFormatError(f"{path}: a stereo file needs \"devices\": a list of (at least) two cameras")
    models, names = [], []
    for i, d in enumerate(devices[:2]):
        if not isinstance(d, dict):
            raise FileFormatError(f"{path}: devices[{i}] must be a camera object")
        name = str(d.get("name", f"cam{i}"))
        inner = d.get("camera") if isinstance(d.get("camera"), dict) else d
        try:
            models.append(CameraModel.from_dict(inner))
        except (SightlineError, ValueError) as exc:
            raise FileFormatError(f"{path}: device {name!r}: {exc}") from None
        names.append(name)
    poses = doc.get("poses", [])
    if not isinstance(poses, list):
        raise FileFormatError(f"{path}: \"poses\" must be a list of {{name, R, t}}")
    by_name = {}
    for i, p in enumerate(poses):
        if not isinstance(p, dict) or "name" not in p:
            raise FileFormatError(f"{path}: poses[{i}] must be an object with name, R and t")
        try:
            by_name[str(p["name"])] = Pose.from_dict(p)
        except SightlineError as exc:
            raise FileFormatError(f"{path}: pose of {p['name']!r}: {exc}") from None
    if names[0] not in by_name and names[1] not in by_name:
        raise FileFormatError(f"{path}: no pose for either {names[0]!r} or {names[1]!r}")
    ident = Pose(np.eye(3), np.zeros(3))
    left_from_ref = by_name.get(names[0], ident)
    right_from_ref = by_name.get(names[1], ident)
    return models[0], models[1], right_from_ref @ left_from_ref.inverse(), tuple(names)


__all__ = ["DEFAULT_FOV_DEG", "optimal_pinhole", "remap_tables", "Undistortion", "undistortion",
           "StereoRectification", "stereo_rectify", "read_stereo"]
