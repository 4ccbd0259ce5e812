"""Rays in 3D: intersection with planes, closest point to a bundle of rays."""

from __future__ import annotations

import numpy as np

from sightline.geometry.errors import DegenerateGeometryError


def ray_plane_intersection(origins, directions, normal, offset):
    """Intersect rays ``o + s d`` with the plane ``n · X + offset = 0``.

    Parameters
    ----------
    origins, directions : (..., 3)
    normal : (3,) plane normal; offset : scalar.

    Returns
    -------
    points : (..., 3); NaN where a ray is parallel to the plane.
    s : (...,) ray parameters (negative: the plane is behind the origin).
    """
    o = np.asarray(origins, float)
    d = np.asarray(directions, float)
    n = np.asarray(normal, float)
    den = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -(o @ n + offset) / den
    s = np.where(np.abs(den) < 1e-15 * np.linalg.norm(n), np.nan, s)
    return o + s[..., None] * d, s


def closest_point_to_rays(origins, directions, weights=None):
    """The point minimising the (weighted) sum of squared distances to rays ``C_i + l d_i``.

    Solves ``(Σ w_i (I − d_i d_iᵀ)) X = Σ w_i (I − d_i d_iᵀ) C_i`` (directions normalised first).

    Returns
    -------
    X : (3,) the point; distances : (n,) its distance to each ray.
    """
    C = np.asarray(origins, float).reshape(-1, 3)
    d = np.asarray(directions, float).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    w = np.ones(len(C)) if weights is None else np.asarray(weights, float)
    if len(C) < 2:
        raise DegenerateGeometryError(f"triangulation needs at least 2 rays, got {len(C)}")
    P = np.eye(3) - d[:, :, None] * d[:, None, :]
    A = np.einsum("i,ijk->jk", w, P)
    b = np.einsum("i,ijk,ik->j", w, P, C)
    if np.linalg.cond(A) > 1e12:
        raise DegenerateGeometryError("the rays are (nearly) parallel; their closest point is undetermined")
    X = np.linalg.solve(A, b)
    r = X - C
    dist = np.linalg.norm(r - (r * d).sum(1, keepdims=True) * d, axis=1)
    return X, dist
