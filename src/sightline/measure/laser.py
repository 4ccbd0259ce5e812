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

from sightline.errors import DegenerateGeometryError, TargetNotFoundError
from sightline.models.laser import LaserSensor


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
    TargetNotFoundError : fewer than two marks.
    """
    marks, _ = mark_positions(sensor, image, **options)
    if len(marks) < 2:
        raise TargetNotFoundError(f"found {len(marks)} mark(s) on the stripe; a distance needs two")
    return float(np.linalg.norm(marks[second] - marks[first]))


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


def point_sigma(sensor: LaserSensor, points, pixel_std: float):
    """Each stripe point's std from the stripe center's pixel noise, to first order (camera frame, mm).

    A pixel error of std ``σ`` moves the camera ray at the point ``X`` (depth ``z``) laterally by
    ``e ⊥ d`` of std ``s = σ z / f``; the intersection with the light plane ``n · X + d = 0`` then moves
    by ``P e``, ``P = I − d nᵀ / (n · d)`` (along the ray onto the plane), so
    ``Cov X = s² P (I − d dᵀ) Pᵀ``. The light plane's and the camera's calibration uncertainty are not
    included (the sensor file holds no covariance).

    Parameters
    ----------
    sensor : the calibrated :class:`~sightline.models.laser.LaserSensor`.
    points : (n, 3) stripe points (camera frame, mm), e.g. from :func:`profile`.
    pixel_std : std of a stripe center, px.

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
    return np.sqrt(np.trace(cov, axis1=1, axis2=2)), cov


__all__ = ["LaserSensor", "triangulate", "mark_positions", "marks_from_edges", "mark_edges", "mark_distance",
           "profile", "point_sigma"]
