"""Board poses for synthetic calibration sets.

:func:`random_views` draws well-spread views: each board is tilted by an angle from
``tilt_range_deg`` about an axis in the sensor plane whose direction steps by the golden angle from
view to view (so the board normals fan out in all directions, which Zhang's method needs), rolled
about the optical axis, placed at a depth where it fills a chosen fraction of the image, and kept
only if the whole printed board (its outline, distortion included) lies inside the image with a
margin. :func:`fronto_parallel_views` gives the degenerate case: every board parallel to the
sensor, only translated.

Poses are :class:`~sightline.geometry.Pose` values ``cam_from_target``: ``p_cam = R @ P + t``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sightline.errors import SightlineError
from sightline.geometry.pose import Pose
from sightline.geometry.arrays import checked

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def board_center(target) -> np.ndarray:
    """Center (3,) of the target's printed area, target frame."""
    x0, x1, y0, y1 = target.extent
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])


def board_outline(target, per_edge: int = 16) -> np.ndarray:
    """Points (4·per_edge, 3) along the border of the printed area, target frame."""
    x0, x1, y0, y1 = target.extent
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    xs = np.concatenate([x0 + (x1 - x0) * s, np.full_like(s, x1), x1 - (x1 - x0) * s, np.full_like(s, x0)])
    ys = np.concatenate([np.full_like(s, y0), y0 + (y1 - y0) * s, np.full_like(s, y1), y1 - (y1 - y0) * s])
    return np.stack([xs, ys, np.zeros_like(xs)], -1)


@checked(model="model", target="target")
def board_in_view(model, cam_from_target: Pose, target, margin: float = 0.0) -> bool:
    """Whether the whole printed board is seen from its front, inside the image with ``margin`` px.

    The outline is projected and each projection is unprojected again to make sure the point is
    really seen there (distortion can fold far points back into the image).

    Parameters
    ----------
    model : CameraModel
    cam_from_target : Pose
        Camera ← target.
    target : planar target (uses ``extent``).
    margin : float
        Pixels kept free between the board's outline and the image border.

    Returns
    -------
    bool
    """
    R, t = cam_from_target.R, cam_from_target.t
    if not (-R.T @ t)[2] < 0:
        return False
    q = board_outline(target) @ R.T + t
    if not np.all(q[:, 2] > 0):
        return False
    uv = model.project(q)
    if not np.isfinite(uv).all():
        return False
    w, h = model.image_size
    if (uv.min(0) < -0.5 + margin).any() or uv[:, 0].max() > w - 0.5 - margin or uv[:, 1].max() > h - 0.5 - margin:
        return False
    ray = model.unproject(uv)
    qn = q / np.linalg.norm(q, axis=1, keepdims=True)
    cos = np.sum(ray * qn, axis=1)
    return bool(np.all(np.nan_to_num(cos, nan=-1.0) > 1 - 1e-10))


def _mean_focal(model) -> float:
    return 0.5 * (abs(model.get("fx")) + abs(model.get("fy")))


def _depth_for_fill(model, target, fill: float) -> float:
    """Depth at which a fronto-parallel board's diagonal spans ``fill`` of the image diagonal."""
    x0, x1, y0, y1 = target.extent
    w, h = model.image_size
    return _mean_focal(model) * np.hypot(x1 - x0, y1 - y0) / (fill * np.hypot(w, h))


def _pose_at(model, target, R, depth, pixel):
    """The translation placing the board center at camera depth ``depth`` on the ray of ``pixel``."""
    ray = model.unproject(np.asarray(pixel, float))
    if not (np.isfinite(ray).all() and ray[2] > 0):
        return None
    c = depth * ray / ray[2]
    return c - R @ board_center(target)


@checked(model="model", target="target", n="count")
def random_views(model, target, n: int, seed, *, distance=None, tilt_range_deg=(10.0, 45.0), fill=(0.3, 0.8),
                 margin: float = 16.0, roll_deg: float = 30.0, max_tries: int = 500):
    """Random, well-spread board poses with the whole board in view.

    Parameters
    ----------
    model : CameraModel
    target : planar target (uses ``extent``).
    n : number of views.
    seed : int or numpy Generator; the same seed gives the same poses.
    distance : None, float or (min, max)
        Depth (camera z, target unit) of the board center. None: chosen from ``fill``.
    tilt_range_deg : (min, max)
        Angle between the board normal and the optical axis, degrees, drawn uniformly.
        The tilt axis direction advances by the golden angle (≈137.5°) per view plus jitter.
    fill : float or (min, max)
        Fronto-parallel size of the board: its diagonal over the image diagonal (used when
        ``distance`` is None).
    margin : float
        Pixels kept free between the board's printed border and the image border.
    roll_deg : float
        In-plane rotation drawn uniformly in ±roll_deg (kept moderate so row/column order stays
        easy for detectors).
    max_tries : int
        Redraws per view before giving up.

    Returns
    -------
    list of Pose
        ``cam_from_target`` per view (built from its rotation vector, which it keeps exactly).

    Raises
    ------
    SightlineError
        If a view cannot be placed (board too large for ``fill``/``distance`` and ``margin``).
    """
    n = int(n)
    if n < 0:
        raise SightlineError(f"number of views must be ≥ 0, got {n}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    t_lo, t_hi = np.radians(np.broadcast_to(np.asarray(tilt_range_deg, float), (2,)))
    f_lo, f_hi = np.broadcast_to(np.asarray(fill, float), (2,))
    if not (0 < f_lo <= f_hi):
        raise SightlineError(f"fill must be in (0, 1], got {fill!r}")
    if distance is not None:
        d_lo, d_hi = np.broadcast_to(np.asarray(distance, float), (2,))
        if not (0 < d_lo <= d_hi):
            raise SightlineError(f"distance must be positive, got {distance!r}")
    w, h = model.image_size
    phi0 = rng.uniform(0, 2 * np.pi)
    views = []
    for i in range(n):
        for _ in range(max_tries):
            phi = phi0 + i * _GOLDEN_ANGLE + rng.uniform(-0.2, 0.2)
            theta = rng.uniform(t_lo, t_hi)
            psi = np.radians(rng.uniform(-roll_deg, roll_deg))
            f = rng.uniform(f_lo, f_hi)
            depth = rng.uniform(d_lo, d_hi) if distance is not None else _depth_for_fill(model, target, f)
            axis = np.array([np.cos(phi), np.sin(phi), 0.0])
            rot = Rotation.from_rotvec(theta * axis) * Rotation.from_rotvec([0.0, 0.0, psi])
            R = rot.as_matrix()
            room = max(0.0, 1.0 - f)
            pix = [(w - 1) / 2 + rng.uniform(-0.5, 0.5) * w * room, (h - 1) / 2 + rng.uniform(-0.5, 0.5) * h * room]
            t = _pose_at(model, target, R, depth, pix)
            if t is None:
                continue
            pose = Pose.from_rvec(rot.as_rotvec(), t)
            if board_in_view(model, pose, target, margin):
                views.append(pose)
                break
        else:
            raise SightlineError(
                f"could not place view {i} of the {target.kind} inside the {w}x{h} image in {max_tries} tries; "
                f"use a smaller fill/larger distance or a smaller margin")
    return views


@checked(model="model", target="target", n="count")
def fronto_parallel_views(model, target, n: int, *, distance=None, fill: float = 0.5, spread: float = 0.6,
                          margin: float = 16.0):
    """Deterministic views with every board parallel to the sensor (rvec = 0), only translated.

    The degenerate case of plane-based calibration (Zhang's method cannot separate focal length
    from distance). The board center moves on a circle around the image center (view 0 at the
    center) and the depth alternates by ±10 % around ``distance``.

    Parameters
    ----------
    model, target : as in :func:`random_views`.
    n : number of views.
    distance : depth of the board center (target unit); None: from ``fill``.
    fill : board diagonal over image diagonal when ``distance`` is None.
    spread : fraction (0..1) of the free room in the image used by the translations.
    margin : px kept free around the board.

    Returns
    -------
    list of Pose
        ``cam_from_target`` per view, every rotation vector zero.
    """
    w, h = model.image_size
    d0 = float(distance) if distance is not None else _depth_for_fill(model, target, fill)
    x0, x1, y0, y1 = target.extent
    fm = _mean_focal(model)
    R = np.eye(3)
    views = []
    for i in range(int(n)):
        depth = d0 * (1.0 + (0.1 if i % 2 else -0.1 if i else 0.0))
        half_w = 0.5 * (x1 - x0) * fm / depth
        half_h = 0.5 * (y1 - y0) * fm / depth
        room_u = max(0.0, w / 2 - margin - half_w)
        room_v = max(0.0, h / 2 - margin - half_h)
        ang = (i - 1) * 2 * np.pi / max(1, n - 1) if i else 0.0
        k = spread if i else 0.0
        for _ in range(12):
            pix = [(w - 1) / 2 + k * room_u * np.cos(ang), (h - 1) / 2 + k * room_v * np.sin(ang)]
            t = _pose_at(model, target, R, depth, pix)
            if t is not None and board_in_view(model, Pose.from_rvec(np.zeros(3), t), target, margin):
                break
            k *= 0.5
        else:
            raise SightlineError(f"fronto-parallel view {i}: the board does not fit the {w}x{h} image; "
                                 f"use a smaller fill or larger distance")
        views.append(Pose.from_rvec(np.zeros(3), t))
    return views
