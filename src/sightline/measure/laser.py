"""Measuring with a calibrated line-laser sensor: stripe pixel → ray ∩ light plane.

The sensor model (:class:`sightline.models.laser.LaserSensor`: a calibrated camera and a light
plane ``n · X + d = 0`` in its frame) lives in models and is re-exported here.
:func:`triangulate` turns stripe centers into 3D points (camera frame, mm);
:func:`mark_positions` / :func:`mark_distance` find dark marks that interrupt the stripe on a flat
object and measure the distance between two of them along the stripe.

Marks: the stripe's peak height (background removed, as in
:func:`sightline.detect.stripe.stripe_centers`) is sampled per column along the stripe line; a
mark is a run of columns whose height falls below half-way between the bright level (median of the
stripe) and the mark's lowest value. Its two edges are located to sub-pixel by linear
interpolation of the half-level crossing, each edge pixel (on the stripe line) is triangulated, and
the mark's 3D position is the mean of its two edge points (symmetric, so blur and the perspective of
the mark's width cancel to first order).
"""

from __future__ import annotations

import cv2
import numpy as np

from sightline.errors import DegenerateGeometryError, FileFormatError, ShapeError, TargetNotFoundError
from sightline.geometry.arrays import check_covariance_pair, check_names, check_number, checked, has, real_array
from sightline.models.laser import LaserSensor

#: the argument checks of this module's entries (they only look: nothing is converted)
_SENSOR = has("points", "normal", "camera", what="laser sensor (sightline.models.laser.LaserSensor)")


def _check_image(x, name):
    # a grey (H, W) or BGR(A) (H, W, 3|4) image, as the stripe detector and cv2.cvtColor take
    a = x if type(x) is np.ndarray and x.dtype.kind in "uif" else real_array(x, name)
    if a.size == 0 or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise ShapeError(f"{name} must be a grey (H, W) or colour (H, W, 3|4) image, got shape {a.shape}")


def _check_background(x, name):
    if x is not None:
        _check_image(x, name)


def _check_edges(x, name):
    a = real_array(x, name)
    if a.size % 4:
        raise ShapeError(f"{name} must be (k, 2, 2) edge pixels, got shape {a.shape}")


def _check_index(x, name):
    check_number(x, name, integer=True)


@checked(sensor=_SENSOR, pixels="points2")
def triangulate(sensor: LaserSensor, pixels) -> np.ndarray:
    """3D points of stripe pixels: ray ∩ light plane (:meth:`sightline.models.laser.LaserSensor.points`).

    Parameters
    ----------
    sensor : the calibrated :class:`~sightline.models.laser.LaserSensor`.
    pixels : (n, 2) stripe pixels.

    Returns
    -------
    (n, 3) points, camera frame (mm); NaN where the ray is parallel to the plane or meets it behind.
    """
    return sensor.points(pixels)


def _stripe_height(image, *, background=None, tophat: int = 31):
    img = np.asarray(image, np.float64)
    if img.ndim == 3:
        img = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_BGR2GRAY).astype(np.float64)
    if background is not None:
        return img - np.asarray(background, np.float64)
    k = int(tophat) | 1
    return cv2.morphologyEx(img.astype(np.float32), cv2.MORPH_TOPHAT, np.ones((k, 1), np.uint8)).astype(np.float64)


@checked(sensor=_SENSOR, image=_check_image)
def mark_positions(sensor: LaserSensor, image, **options):
    """3D positions of the dark marks crossed by the stripe, in order of increasing u.

    Parameters
    ----------
    sensor : the calibrated sensor.
    image : laser-on image of a flat object carrying dark marks.
    **options : as in :func:`mark_edges`.

    Returns
    -------
    marks : (k, 3) mark positions (mm, camera frame).
    edges_px : (k, 2, 2) the edge pixels of each mark.
    """
    edges = mark_edges(image, **options)
    return marks_from_edges(sensor, edges), edges


@checked(sensor=_SENSOR, edges=_check_edges)
def marks_from_edges(sensor: LaserSensor, edges) -> np.ndarray:
    """3D mark positions: the mean of the triangulated edge pixels of each mark.

    Parameters
    ----------
    sensor : the calibrated sensor.
    edges : (k, 2, 2) edge pixels (from :func:`mark_edges`).

    Returns
    -------
    (k, 3) positions (mm, camera frame).
    """
    e = np.asarray(edges, float).reshape(-1, 2, 2)
    return triangulate(sensor, e.reshape(-1, 2)).reshape(-1, 2, 3).mean(1)


@checked(image=_check_image, line="vec3?", background=_check_background, tophat="count", band="count",
         min_width_px="number")
def mark_edges(image, *, line=None, background=None, tophat: int = 31, band: int = 3, min_width_px: float = 3.0):
    """Sub-pixel edge pixels (k, 2, 2) of the dark marks that interrupt the stripe, in order of u.

    Parameters
    ----------
    image : laser-on image of a flat object carrying dark marks across the stripe.
    line : optional (3,) image stripe line; default fitted to the stripe centers.
    background, tophat : background removal (see :func:`sightline.detect.stripe.stripe_centers`).
    band : half-height (px) of the band around the line searched for the stripe's peak.
    min_width_px : shorter dark runs are noise.

    Returns
    -------
    (k, 2, 2) the two edge pixels (u, v) of each mark (on the stripe line).
    """
    from sightline.detect.stripe import fit_stripe_line, stripe_centers

    if line is None:
        sd = stripe_centers(image, background=background, tophat=tophat)
        line, _, _ = fit_stripe_line(sd.points)
        u_lo, u_hi = sd.points[:, 0].min(), sd.points[:, 0].max()
    else:
        u_lo, u_hi = 0, np.asarray(image).shape[1] - 1
    if abs(line[1]) < 0.5:
        raise DegenerateGeometryError("the stripe is steeper than 60° to the image rows; marks are found per column")
    T = _stripe_height(image, background=background, tophat=tophat)
    h, w = T.shape
    u = np.arange(int(np.ceil(u_lo)), int(np.floor(u_hi)) + 1)
    v = -(line[0] * u + line[2]) / line[1]
    rows = np.clip(np.rint(v)[:, None].astype(int) + np.arange(-band, band + 1)[None, :], 0, h - 1)
    hgt = T[rows, u[:, None]].max(1)
    hi = np.median(hgt[hgt > np.percentile(hgt, 30)])
    low = hgt < 0.5 * hi
    # runs of low columns
    edges = []
    i = 0
    while i < len(u):
        if not low[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(u) and low[j + 1]:
            j += 1
        if i == 0 or j == len(u) - 1 or (j - i + 1) < min_width_px:
            i = j + 1
            continue
        lvl = 0.5 * (hi + hgt[i:j + 1].min())
        # left edge between i-1 (above) and the first column below lvl
        a = i
        while a <= j and hgt[a] >= lvl:
            a += 1
        b = j
        while b >= i and hgt[b] >= lvl:
            b -= 1
        if a > b:
            i = j + 1
            continue
        uL = u[a - 1] + (hgt[a - 1] - lvl) / (hgt[a - 1] - hgt[a])
        uR = u[b] + (hgt[b] - lvl) / (hgt[b] - hgt[b + 1])
        edges.append([[uL, -(line[0] * uL + line[2]) / line[1]], [uR, -(line[0] * uR + line[2]) / line[1]]])
        i = j + 1
    if not edges:
        raise TargetNotFoundError("no dark mark interrupts the stripe")
    return np.array(edges, float)


@checked(sensor=_SENSOR, image=_check_image, first=_check_index, second=_check_index)
def mark_distance(sensor: LaserSensor, image, first: int = 0, second: int = -1, **options) -> float:
    """Distance along the stripe between two marks.

    Parameters
    ----------
    sensor : the calibrated sensor.
    image : laser-on image of a flat object carrying dark marks.
    first, second : mark indices in order of u (default the first and the last).
    **options : as in :func:`mark_edges`.

    Returns
    -------
    float : the distance (mm).

    Raises
    ------
    TargetNotFoundError : fewer than two marks, or ``first`` / ``second`` beyond the marks found.
    """
    marks, _ = mark_positions(sensor, image, **options)
    if len(marks) < 2:
        raise TargetNotFoundError(f"found {len(marks)} mark(s) on the stripe; a distance needs two")
    if not (-len(marks) <= first < len(marks) and -len(marks) <= second < len(marks)):
        raise TargetNotFoundError(f"mark indices {first} and {second}: found {len(marks)} marks on the stripe")
    return float(np.linalg.norm(marks[second] - marks[first]))


@checked(sensor=_SENSOR, image=_check_image, background=_check_background)
def profile(sensor: LaserSensor, image, *, background=None, **options):
    """The stripe of one image as pixels and 3D points.

    Parameters
    ----------
    sensor : the calibrated sensor.
    image : laser-on image.
    background : optional laser-off image (subtracted).
    **options : as in :func:`sightline.detect.stripe.stripe_centers`.

    Returns
    -------
    pixels : (n, 2) stripe centers (px).
    points : (n, 3) their 3D points (mm, camera frame).
    """
    from sightline.detect.stripe import stripe_centers

    sd = stripe_centers(image, background=background, **options)
    return sd.points, triangulate(sensor, sd.points)


@checked(sensor=_SENSOR, points="points3", pixel_std="nonnegative", covariance=check_covariance_pair)
def point_sigma(sensor: LaserSensor, points, pixel_std: float, covariance=None):
    """Each stripe point's std from the stripe center's pixel noise (and the calibration), first order (mm).

    A pixel error of std ``σ`` moves the camera ray at the point ``X`` (depth ``z``) laterally by
    ``e ⊥ d`` of std ``s = σ z / f``; the intersection with the light plane ``n · X + d = 0`` then moves
    by ``P e``, ``P = I − d nᵀ / (n · d)`` (along the ray onto the plane), so
    ``Cov X = s² P (I − d dᵀ) Pᵀ``. With ``covariance`` the calibration's share is added
    (:func:`calibration_point_covariance`: camera intrinsics and light plane, jointly).

    Parameters
    ----------
    sensor : the calibrated :class:`~sightline.models.laser.LaserSensor`.
    points : (n, 3) stripe points (camera frame, mm), e.g. from :func:`profile`.
    pixel_std : std of a stripe center, px.
    covariance : optional ``(names, matrix)`` of the sensor calibration
        (:attr:`sightline.calibrate.light_plane.SensorCalibration.sensor_covariance`, :func:`read_sensor_covariance`).

    Returns
    -------
    sigma : (n,) ``sqrt(trace Cov X)``, mm; cov : (n, 3, 3).
    """
    X = np.asarray(points, float).reshape(-1, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = X / np.linalg.norm(X, axis=1, keepdims=True)
    n = np.asarray(sensor.normal, float).reshape(3)
    K = np.asarray(sensor.camera.K, float)
    f = float(np.sqrt(abs(K[0, 0] * K[1, 1])))
    s = float(pixel_std) * X[:, 2] / f
    with np.errstate(invalid="ignore", divide="ignore"):
        P = np.eye(3) - d[:, :, None] * n[None, None, :] / (d @ n)[:, None, None]
    A = np.eye(3) - d[:, :, None] * d[:, None, :]
    cov = (s ** 2)[:, None, None] * (P @ A @ np.swapaxes(P, 1, 2))
    if covariance is not None:
        cov = cov + calibration_point_covariance(sensor, X, *covariance)
    return np.sqrt(np.trace(cov, axis1=1, axis2=2)), cov


@checked(sensor=_SENSOR, points="points3", names=check_names)
def calibration_point_jacobian(sensor: LaserSensor, points, names):
    """``∂X/∂θ`` of stripe points (fixed pixels) w.r.t. the sensor's calibration parameters (camera frame).

    The point is ``X = l r`` on the unit ray ``r`` of its pixel, ``n · X + d = 0``. A change of the camera
    intrinsics moves the ray through the fixed pixel, at ``X``, by ``e = −J_X⁺ J_θ δθ`` (``J_X`` the
    pixel's Jacobian w.r.t. the point, ``J_θ`` w.r.t. the intrinsics); the point slides along the new ray
    onto the plane: ``δX = P e``, ``P = I − r nᵀ / (n · r)``. A change of the plane moves it along the
    ray: ``δX = −r (Xᵀ δn + δd) / (n · r)``.

    Parameters
    ----------
    sensor : the :class:`~sightline.models.laser.LaserSensor`.
    points : (M, 3) its stripe points (camera frame, mm).
    names : parameter names, ``"camera.<parameter>"`` and ``"plane.nx|ny|nz|d"``; others get zero columns.

    Returns
    -------
    (M, 3, P) Jacobian, mm per parameter unit (NaN rows for NaN points).
    """
    X = np.asarray(points, float).reshape(-1, 3)
    names = [str(x) for x in names]
    n = np.asarray(sensor.normal, float).reshape(3)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = X / np.linalg.norm(X, axis=1, keepdims=True)
        nr = r @ n
    J = np.zeros((len(X), 3, len(names)))
    model = sensor.camera
    intr = [(j, names.index(f"camera.{p}")) for j, p in enumerate(model.param_names) if f"camera.{p}" in names]
    if intr:
        _, Jp = model.project(X, jacobians=True)
        JX = Jp.points
        with np.errstate(invalid="ignore", divide="ignore"):
            Ni = np.linalg.inv(np.where(np.isfinite(JX).all((1, 2))[:, None, None],
                                        JX @ np.swapaxes(JX, 1, 2), np.eye(2)))
            E = -(np.swapaxes(JX, 1, 2) @ (Ni @ Jp.intrinsics[:, :, [j for j, _ in intr]]))   # (M, 3, q)
            P = np.eye(3) - r[:, :, None] * n[None, None, :] / nr[:, None, None]
        J[:, :, [c for _, c in intr]] = P @ E
    with np.errstate(invalid="ignore", divide="ignore"):
        along = -r / nr[:, None]                                          # δX per unit (Xᵀ δn + δd)
    for k, comp in enumerate(("nx", "ny", "nz")):
        if f"plane.{comp}" in names:
            J[:, :, names.index(f"plane.{comp}")] = along * X[:, k:k + 1]
    if "plane.d" in names:
        J[:, :, names.index("plane.d")] = along
    return J


@checked(sensor=_SENSOR, points="points3", names=check_names, covariance="array")
def calibration_point_covariance(sensor: LaserSensor, points, names, covariance):
    """(M, 3, 3) covariance of stripe points from the sensor calibration's covariance, ``J Σ Jᵀ``.

    The calibration's errors are common to every point: this is each point's marginal covariance.

    Parameters
    ----------
    sensor : the :class:`~sightline.models.laser.LaserSensor`.
    points : (M, 3) stripe points (camera frame, mm).
    names : (P,) parameter names of ``covariance`` (see :func:`calibration_point_jacobian`).
    covariance : (P, P).

    Returns
    -------
    (M, 3, 3) covariances, mm².

    Raises
    ------
    FileFormatError : ``covariance`` is not (P, P).
    """
    C = np.asarray(covariance, float)
    if C.shape != (len(names), len(names)):
        raise FileFormatError(f"the sensor covariance is {C.shape} for {len(names)} names")
    J = calibration_point_jacobian(sensor, points, names)
    cov = J @ C @ np.swapaxes(J, 1, 2)
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


@checked(path="path")
def read_sensor_covariance(path):
    """The ``covariance`` entry of a sensor file (``calibrate-laser`` writes it), or None (older files).

    Parameters
    ----------
    path : a ``sightline.laser-sensor/1`` file.

    Returns
    -------
    ``(names, matrix)`` or None.

    Raises
    ------
    FileFormatError : a malformed covariance entry.
    """
    from sightline.io._jsonfile import load_json

    entry = load_json(path, "laser sensor").get("covariance")
    if entry is None:
        return None
    names = entry.get("names") if isinstance(entry, dict) else None
    if not (isinstance(names, list) and names and all(isinstance(x, str) for x in names)):
        raise FileFormatError(f"{path}: covariance.names must be a non-empty list of strings")
    try:
        C = np.array(entry.get("matrix"), float)
    except (TypeError, ValueError):
        C = np.zeros(0)
    if C.shape != (len(names), len(names)) or not np.all(np.isfinite(C)) or np.any(np.diag(C) < 0):
        raise FileFormatError(f"{path}: covariance.matrix must be a {len(names)}x{len(names)} covariance")
    return tuple(names), C


@checked(path="path")
def stripe_sigma_px(path):
    """The stripe-center noise a sensor file records (``stripe_sigma_px``, from its calibration), or None.

    Parameters
    ----------
    path : str or os.PathLike
        A ``sightline.laser-sensor/1`` file.

    Returns
    -------
    float or None
        The noise in pixels; None where the file has no positive finite value.
    """
    from sightline.io._jsonfile import load_json

    v = load_json(path, "laser sensor").get("stripe_sigma_px")
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0 else None


__all__ = ["LaserSensor", "triangulate", "mark_positions", "marks_from_edges", "mark_edges", "mark_distance",
           "profile", "point_sigma", "calibration_point_jacobian", "calibration_point_covariance",
           "read_sensor_covariance", "stripe_sigma_px"]
