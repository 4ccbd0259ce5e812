"""Rotations and poses: rotation vectors and matrices in numpy, Euler conventions over scipy's ``Rotation``.

Poses map target/world points into the camera frame: ``p_cam = R_cam_world @ P + t_cam_world``.
In parameter vectors a rotation is a rotation vector (axis × angle, radians).

Named Euler conventions used by the papers (all checked against scipy in the tests):

==================  ==============  ====================================================================
name                scipy sequence  meaning
==================  ==============  ====================================================================
``echigo``          ``"ZYZ"``       Echigo 1990 Eq. 4: ``R_world_cam = Rz(phi) Ry(theta) Rz(psi)``, angles
                                    given as (phi, theta, psi); the matrix's columns are the camera axes in
                                    world coordinates.
``tomasi-zhang``    ``"XYZ"``       Tomasi & Zhang: ``R = Rx(a) Ry(b) Rz(c)``, recovered as
                                    ``[-atan2(R23, R33), asin(R13), -atan2(R12, R11)]``.
``tsai``            ``"xyz"``       Tsai / Willson roll-pitch-yaw: ``R_cam_world = Rz(Rz) Ry(Ry) Rx(Rx)``
                                    (``r7 = -sin(Ry)``), angles given as (Rx, Ry, Rz).
==================  ==============  ====================================================================
"""

from __future__ import annotations

import numpy as np

from sightline.geometry.errors import SightlineError
from sightline.geometry.arrays import checked

EULER_CONVENTIONS = {"echigo": "ZYZ", "tomasi-zhang": "XYZ", "tsai": "xyz"}
_ROTATION = None


def _rotation():
    """scipy's ``Rotation``, imported on first use.

    Importing it loads scipy.spatial and scipy.sparse (docs/benchmarks.md, "Start-up"), which a
    verb that never rotates anything (``detect``, ``export``) need not pay for.

    Returns
    -------
    type
        :class:`scipy.spatial.transform.Rotation`.
    """
    global _ROTATION
    if _ROTATION is None:
        from scipy.spatial.transform import Rotation

        _ROTATION = Rotation
    return _ROTATION


def _seq(convention: str) -> str:
    try:
        return EULER_CONVENTIONS[convention]
    except KeyError:
        raise SightlineError(f"unknown Euler convention {convention!r}; known: {sorted(EULER_CONVENTIONS)}") from None


@checked(angles="vec3", convention="str")
def matrix_from_euler(angles, convention: str, degrees: bool = False) -> np.ndarray:
    """Rotation matrix (..., 3, 3) from Euler angles (..., 3) in a named convention.

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        Euler angles, in radians (degrees if ``degrees``).
    convention : str
        A key of ``EULER_CONVENTIONS``.
    degrees : bool, optional
        Whether ``angles`` are in degrees.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rotation matrices.

    Raises
    ------
    SightlineError
        If ``convention`` is unknown.
    """
    return _rotation().from_euler(_seq(convention), np.asarray(angles, float), degrees=degrees).as_matrix()


@checked(R="mats3", convention="str")
def euler_from_matrix(R, convention: str, degrees: bool = False) -> np.ndarray:
    """Euler angles (..., 3) of rotation matrices (..., 3, 3) in a named convention.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrices.
    convention : str
        A key of ``EULER_CONVENTIONS``.
    degrees : bool, optional
        Whether to return degrees instead of radians.

    Returns
    -------
    ndarray, shape (..., 3)
        Euler angles, in radians (degrees if ``degrees``).

    Raises
    ------
    SightlineError
        If ``convention`` is unknown.
    """
    return _rotation().from_matrix(np.asarray(R, float)).as_euler(_seq(convention), degrees=degrees)


@checked(rvec="vec3")
def matrix_from_rotvec(rvec) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3).

    Computed here in numpy through the unit quaternion (scipy's ``Rotation.from_rotvec(...).as_matrix()``
    route and series, equal to it to rounding): importing scipy's ``Rotation`` costs ≈ 0.25 s of CPU
    (docs/benchmarks.md, "Start-up"), more than a calibration's own pose conversions.

    Parameters
    ----------
    rvec : array_like, shape (..., 3)
        Rotation vectors (axis times angle in radians).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rotation matrices.
    """
    return _matrix_from_quat(_quat_from_rotvec(np.asarray(rvec, dtype=float)))


@checked(R="mats3")
def rotvec_from_matrix(R) -> np.ndarray:
    """Rotation vectors (..., 3) from rotation matrices (..., 3, 3) (projected onto SO(3)).

    A matrix that is not orthogonal (its Gram matrix off the identity by more than 1e-12) is first
    replaced by the nearest rotation ``U Vᵀ`` of its SVD (orthogonal Procrustes); then Markley's
    quaternion and the rotation vector, as scipy's ``Rotation.from_matrix(...).as_rotvec()`` does
    (equal to it to rounding; computed in numpy to leave scipy unimported).

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrices.

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vectors (axis times angle in radians, angle in [0, π]).

    Raises
    ------
    SightlineError
        If a matrix has a determinant ≤ 0 (a reflection or a null frame).
    """
    return _rotvec_from_quat(_quat_from_matrix(np.asarray(R, dtype=float)))


# quaternions below are (x, y, z, w), scalar last, as scipy's
def _quat_from_rotvec(r):
    angle = np.sqrt(np.sum(r * r, axis=-1))[..., None]
    small = angle <= 1e-3
    a2 = angle * angle
    # sin(θ/2)/θ, by its series near 0
    scale = np.where(small, 0.5 - a2 / 48 + a2 * a2 / 3840, np.sin(angle / 2) / np.where(small, 1.0, angle))
    return np.concatenate([r * scale, np.cos(angle / 2)], axis=-1)


def _matrix_from_quat(q):
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = x2 - y2 - z2 + w2
    m[..., 0, 1] = 2 * (xy - zw)
    m[..., 0, 2] = 2 * (xz + yw)
    m[..., 1, 0] = 2 * (xy + zw)
    m[..., 1, 1] = -x2 + y2 - z2 + w2
    m[..., 1, 2] = 2 * (yz - xw)
    m[..., 2, 0] = 2 * (xz - yw)
    m[..., 2, 1] = 2 * (yz + xw)
    m[..., 2, 2] = -x2 - y2 + z2 + w2
    return m


def _quat_from_matrix(m):
    det = np.atleast_1d(np.linalg.det(m))
    if np.any(det <= 0):
        i = int(np.flatnonzero(det <= 0)[0])
        raise SightlineError(f"rotation matrix {i} has determinant {det[i]:.3g} (a reflection or a null "
                             "frame), not a rotation")
    gram = m @ np.swapaxes(m, -1, -2)
    ortho = np.all(np.abs(gram - np.eye(3)) <= 1e-12, axis=(-2, -1))
    if not np.all(ortho):                     # nearest rotation U Vᵀ (orthogonal Procrustes)
        m = m.copy()
        bad = ~ortho
        U, _, Vt = np.linalg.svd(m[bad])
        m[bad] = U @ Vt
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    choice = np.argmax(np.stack([m00, m11, m22, tr], axis=-1), axis=-1)
    # Markley's four candidates; the one with the largest diagonal term is the best conditioned
    cands = np.stack([
        np.stack([1 - tr + 2 * m00, m[..., 1, 0] + m[..., 0, 1], m[..., 2, 0] + m[..., 0, 2],
                  m[..., 2, 1] - m[..., 1, 2]], axis=-1),
        np.stack([m[..., 1, 0] + m[..., 0, 1], 1 - tr + 2 * m11, m[..., 2, 1] + m[..., 1, 2],
                  m[..., 0, 2] - m[..., 2, 0]], axis=-1),
        np.stack([m[..., 2, 0] + m[..., 0, 2], m[..., 2, 1] + m[..., 1, 2], 1 - tr + 2 * m22,
                  m[..., 1, 0] - m[..., 0, 1]], axis=-1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1],
                  1 + tr], axis=-1),
    ], axis=-2)                                                   # (..., 4 candidates, 4)
    q = np.take_along_axis(cands, choice[..., None, None], axis=-2)[..., 0, :]
    return q / np.sqrt(np.sum(q * q, axis=-1))[..., None]


def _rotvec_from_quat(q):
    # canonical sign: w ≥ 0 (ties broken by the first non-zero of x, y, z being positive)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    flip = (w < 0) | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
    q = np.where(flip[..., None], -q, q)
    v = q[..., :3]
    angle = 2 * np.arctan2(np.sqrt(np.sum(v * v, axis=-1)), q[..., 3])[..., None]
    small = angle <= 1e-3
    a2 = angle * angle
    # θ / sin(θ/2), by its series near 0
    scale = np.where(small, 2 + a2 / 12 + 7 * a2 * a2 / 2880, angle / np.where(small, 1.0, np.sin(angle / 2)))
    return scale * v


@checked(v="vec3")
def skew(v) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) with ``skew(v) @ w == cross(v, w)``.

    Parameters
    ----------
    v : array_like, shape (..., 3)
        Vectors.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        The skew-symmetric matrices ``[v]x``.
    """
    v = np.asarray(v, float)
    z = np.zeros(v.shape[:-1])
    return np.stack([
        np.stack([z, -v[..., 2], v[..., 1]], -1),
        np.stack([v[..., 2], z, -v[..., 0]], -1),
        np.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


@checked(rvec="vec3")
def so3_left_jacobian(rvec) -> np.ndarray:
    """Left Jacobian of SO(3), (..., 3, 3).

    For ``R = exp([r]x)``, a change ``dr`` of the rotation vector moves a rotated point ``q = R p``
    by ``dq = -[q]x J_l(r) dr``.

    Parameters
    ----------
    rvec : array_like, shape (..., 3)
        Rotation vectors ``r`` (radians).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``J_l(r)``.
    """
    r = np.asarray(rvec, float)
    th2 = np.sum(r * r, axis=-1)[..., None, None]
    th = np.sqrt(th2)
    K = skew(r)
    small = th2 < 1e-10
    safe = np.where(small, 1.0, th)
    # (1 - cos θ)/θ² written as ½ (sin(θ/2)/(θ/2))²: no cancellation for small θ (the direct form loses
    # ~eps/θ² relative accuracy, 3e-7 just above the series switch)
    a = np.where(small, 0.5 - th2 / 24.0, 0.5 * (np.sin(safe / 2) / (safe / 2)) ** 2)
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) + a * K + b * (K @ K)


@checked(rvec="vec3", points="points3")
def rotate_with_jacobian(rvec, points):
    """Rotate points and return the Jacobian w.r.t. the rotation vector.

    Parameters
    ----------
    rvec : (..., 3) rotation vectors (broadcast against ``points``).
    points : (..., 3)

    Returns
    -------
    q : (..., 3) rotated points ``R(rvec) @ p``.
    dq_dr : (..., 3, 3)
    R : (..., 3, 3) the rotation matrices (broadcast shape of ``rvec``).
    """
    rvec = np.asarray(rvec, float)
    points = np.asarray(points, float)
    R = matrix_from_rotvec(rvec.reshape(-1, 3)).reshape(rvec.shape[:-1] + (3, 3))
    q = np.einsum("...ij,...j->...i", R, points)
    J = -skew(q) @ so3_left_jacobian(rvec)
    return q, J, R


@checked(R_cam_world="mats3", t_cam_world="vec3")
def camera_center(R_cam_world, t_cam_world) -> np.ndarray:
    """Camera center in the world, ``C = -R^T t``, (..., 3).

    Parameters
    ----------
    R_cam_world : array_like, shape (..., 3, 3)
        Rotations camera ← world.
    t_cam_world : array_like, shape (..., 3)
        Translations camera ← world (world units).

    Returns
    -------
    ndarray, shape (..., 3)
        The camera centers in world coordinates (world units).
    """
    R = np.asarray(R_cam_world, float)
    t = np.asarray(t_cam_world, float)
    return -np.einsum("...ji,...j->...i", R, t)


@checked(R_a_b="mats3", t_a_b="vec3", R_b_c="mats3", t_b_c="vec3")
def compose(R_a_b, t_a_b, R_b_c, t_b_c):
    """Compose poses: ``a_from_c = a_from_b ∘ b_from_c``; returns (R_a_c, t_a_c).

    Parameters
    ----------
    R_a_b : array_like, shape (..., 3, 3)
        Rotation a ← b.
    t_a_b : array_like, shape (..., 3)
        Translation a ← b.
    R_b_c : array_like, shape (..., 3, 3)
        Rotation b ← c.
    t_b_c : array_like, shape (..., 3)
        Translation b ← c.

    Returns
    -------
    R_a_c : ndarray, shape (..., 3, 3)
        Rotation a ← c.
    t_a_c : ndarray, shape (..., 3)
        Translation a ← c.
    """
    R_a_b = np.asarray(R_a_b, float)
    return R_a_b @ np.asarray(R_b_c, float), np.einsum("...ij,...j->...i", R_a_b, t_b_c) + t_a_b


@checked(R_a_b="mats3", t_a_b="vec3")
def invert(R_a_b, t_a_b):
    """Inverse pose: returns (R_b_a, t_b_a).

    Parameters
    ----------
    R_a_b, t_a_b : array_like, shapes (..., 3, 3) and (..., 3)
        The pose a ← b (translation in its own length unit).

    Returns
    -------
    R_b_a, t_b_a : ndarray, shapes (..., 3, 3) and (..., 3)
        The pose b ← a, ``(Rᵀ, −Rᵀ t)``.
    """
    R_b_a = np.swapaxes(np.asarray(R_a_b, float), -1, -2)
    return R_b_a, -np.einsum("...ij,...j->...i", R_b_a, t_a_b)
