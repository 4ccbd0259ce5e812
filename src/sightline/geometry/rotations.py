"""Rotations and poses over :class:`scipy.spatial.transform.Rotation`.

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

    Parameters
    ----------
    rvec : array_like, shape (..., 3)
        Rotation vectors (axis times angle in radians).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rotation matrices.
    """
    return _rotation().from_rotvec(np.ascontiguousarray(rvec, dtype=float)).as_matrix()


@checked(R="mats3")
def rotvec_from_matrix(R) -> np.ndarray:
    """Rotation vectors (..., 3) from rotation matrices (..., 3, 3) (projected onto SO(3)).

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrices.

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vectors (axis times angle in radians, angle in [0, π]).
    """
    return _rotation().from_matrix(np.asarray(R, float)).as_rotvec()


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
