"""Rays in 3D: intersection with planes, the closest point of bundles of rays (one batched solver)."""

from __future__ import annotations

import numpy as np

from sightline.geometry.errors import DegenerateGeometryError, ShapeError
from sightline.geometry.arrays import checked


@checked(origins="points3", directions="points3", normal="vec3", offset="number")
def ray_plane_intersection(origins, directions, normal, offset):
    """Intersect rays ``o + s d`` with the plane ``n · X + offset = 0``.

    Parameters
    ----------
    origins, directions : (..., 3)
    normal : (3,) plane normal.
    offset : scalar, the plane's offset (``n · X + offset = 0``).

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


@checked(a="array", b="array", c="array", d="array", e="array", f="array", bx="array", by="array", bz="array", valid="array", cond_max="positive")
def solve_symmetric_3x3(a, b, c, d, e, f, bx, by, bz, valid, cond_max, dtype=np.float64):
    """Element-wise solve of the symmetric systems ``[[a b c] [b d e] [c e f]] x = (bx, by, bz)`` by the
    adjugate (exact, and far faster than a batched LAPACK call).

    Parameters
    ----------
    a, b, c, d, e, f : arrays of one shape, the six distinct matrix entries.
    bx, by, bz : the right-hand sides.
    valid : boolean array; False gives NaN.
    cond_max : systems with ``det`` below ``(trace/3)³ / cond_max`` give NaN (the eigenvalues of a ray
        bundle's normal matrix lie in [0, Σw]: nearly parallel rays).
    dtype : the arithmetic type (``np.float64`` or ``np.float32``).

    Returns
    -------
    x, y, z : the solution components (NaN where not solved).
    ok : the mask of solved systems.
    """
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    c11 = a * f - c * c
    c12 = b * c - a * e
    c22 = a * d - b * b
    det = a * c00 + b * c01 + c * c02
    tr = a + d + f
    ok = (det > tr * tr * tr / dtype(27 * cond_max)) & valid
    with np.errstate(invalid="ignore", divide="ignore"):
        idet = np.where(ok, dtype(1) / det, np.nan).astype(dtype)
    return ((c00 * bx + c01 * by + c02 * bz) * idet, (c01 * bx + c11 * by + c12 * bz) * idet,
            (c02 * bx + c12 * by + c22 * bz) * idet, ok)


@checked(origins="points3", directions="points3", weights="array?")
def closest_points_to_rays(origins, directions, weights=None, *, min_rays: int = 2, cond_max: float = 1e10):
    """The LSQ point of each of M bundles of up to K rays, vectorised.

    Solves ``(Σ_k w_k (I − d_k d_kᵀ)) X = Σ_k w_k (I − d_k d_kᵀ) C_k`` per bundle, element-wise
    (:func:`solve_symmetric_3x3`).

    Parameters
    ----------
    origins : (M, K, 3) or (K, 3) ray origins ``C`` (mm); (K, 3) is shared by every bundle.
    directions : (M, K, 3) ray directions (normalised here); NaN rows are missing rays.
    weights : (M, K) optional non-negative weights (0: ray not used); default 1 where the ray is finite.
    min_rays : bundles with fewer usable rays give NaN.
    cond_max : bundles whose normal matrix is worse conditioned (nearly parallel rays) give NaN.

    Returns
    -------
    X : (M, 3) points (NaN where undetermined).
    distances : (M, K) distance of X to each ray (NaN for unused rays).
    n_rays : (M,) number of rays used.
    """
    D = np.asarray(directions, float)
    if D.ndim != 3 or D.shape[-1] != 3:
        raise ShapeError(f"directions must be (M, K, 3), got {D.shape}")
    C = np.asarray(origins, float)
    C = np.broadcast_to(C, D.shape) if C.ndim == 2 else C
    if C.shape != D.shape:
        raise ShapeError(f"origins {C.shape} do not match directions {D.shape}")
    M = len(D)
    if M > RAYS_CHUNK:                 # row blocks: each bundle's arithmetic is its own, so the same numbers
        W = None if weights is None else np.broadcast_to(np.asarray(weights, float), D.shape[:2])
        X = np.empty((M, 3))
        dist = np.empty(D.shape[:2])
        n = np.empty(M, np.int64)
        for s0 in range(0, M, RAYS_CHUNK):
            sl = slice(s0, s0 + RAYS_CHUNK)
            X[sl], dist[sl], n[sl] = _closest_points(C[sl], D[sl], None if W is None else W[sl], min_rays, cond_max)
        return X, dist, n
    return _closest_points(C, D, weights, min_rays, cond_max)


#: bundles per block of :func:`closest_points_to_rays` (bounds its temporaries: ~15 arrays of (block, K) × 3)
RAYS_CHUNK = 1 << 16


def _closest_points(C, D, weights, min_rays, cond_max):
    """:func:`closest_points_to_rays` on one block of bundles (``C``, ``D`` (M, K, 3) float64)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        D = D / np.linalg.norm(D, axis=-1, keepdims=True)
    finite = np.isfinite(D).all(-1) & np.isfinite(C).all(-1)
    w = finite.astype(float) if weights is None else np.where(finite, np.asarray(weights, float), 0.0)
    Dz = np.where(finite[..., None], D, 0.0)
    Cz = np.where(finite[..., None], C, 0.0)
    sw = w.sum(1)
    # A = Σ w (I − d dᵀ), b = Σ w (C − d (d·C)), by components (elementwise over (M, K): fast)
    dx, dy, dz = Dz[..., 0], Dz[..., 1], Dz[..., 2]
    wx, wy, wz = w * dx, w * dy, w * dz
    a = sw - (wx * dx).sum(1)
    bb = -(wx * dy).sum(1)
    c = -(wx * dz).sum(1)
    d = sw - (wy * dy).sum(1)
    e = -(wy * dz).sum(1)
    f = sw - (wz * dz).sum(1)
    cx, cy, cz = Cz[..., 0], Cz[..., 1], Cz[..., 2]
    dc = dx * cx + dy * cy + dz * cz
    bx = (w * cx).sum(1) - (wx * dc).sum(1)
    by = (w * cy).sum(1) - (wy * dc).sum(1)
    bz = (w * cz).sum(1) - (wz * dc).sum(1)
    x, y, z, ok = solve_symmetric_3x3(a, bb, c, d, e, f, bx, by, bz, (finite.sum(1) >= min_rays) & (sw > 0), cond_max,
                              np.float64)
    X = np.stack([x, y, z], -1)
    r = X[:, None, :] - C
    along = (r * D).sum(-1)
    perp = r - along[..., None] * D
    dist = np.sqrt((perp * perp).sum(-1))
    dist = np.where((w > 0) & ok[:, None], dist, np.nan)
    return X, dist, finite.sum(1) * ok


@checked(origins="points3", directions="points3", weights="array?")
def closest_point_to_rays(origins, directions, weights=None):
    """The point minimising the (weighted) sum of squared distances to rays ``C_i + l d_i``.

    One bundle of :func:`closest_points_to_rays` (directions normalised first).

    Parameters
    ----------
    origins : (n, 3) ray origins.
    directions : (n, 3) ray directions.
    weights : (n,) optional non-negative weights.

    Returns
    -------
    X : (3,) the point; distances : (n,) its distance to each ray.

    Raises
    ------
    DegenerateGeometryError : fewer than 2 rays, or (nearly) parallel rays.
    """
    C = np.asarray(origins, float).reshape(-1, 3)
    d = np.asarray(directions, float).reshape(-1, 3)
    if len(C) < 2:
        raise DegenerateGeometryError(f"triangulation needs at least 2 rays, got {len(C)}")
    w = None if weights is None else np.asarray(weights, float).reshape(1, -1)
    X, dist, _ = closest_points_to_rays(C[None], d[None], w, cond_max=1e12)
    if not np.isfinite(X).all():
        raise DegenerateGeometryError("the rays are (nearly) parallel; their closest point is undetermined")
    return X[0], dist[0]
