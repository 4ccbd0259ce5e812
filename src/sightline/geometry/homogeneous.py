"""Homogeneous points and lines in the image plane, vanishing points, cross ratio.

A line is ``l = (a, b, c)`` with ``a u + b v + c = 0``; :func:`normalize_line` scales it to
``a² + b² = 1`` so that ``l · (u, v, 1)`` is the signed distance of a point in pixels.
"""

from __future__ import annotations

import numpy as np

from sightline.geometry.errors import DegenerateGeometryError, ShapeError
from sightline.geometry.arrays import checked


@checked(x="rows")
def to_homogeneous(x) -> np.ndarray:
    """(..., n) -> (..., n+1) by appending 1.

    Parameters
    ----------
    x : array_like, shape (..., n)
        Points in affine coordinates (pixels for image points).

    Returns
    -------
    ndarray, shape (..., n + 1)
        The same points with a last coordinate of 1.
    """
    x = np.asarray(x, float)
    return np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)


@checked(x="rows")
def from_homogeneous(x) -> np.ndarray:
    """(..., n+1) -> (..., n) by dividing by the last coordinate (inf for points at infinity).

    Parameters
    ----------
    x : array_like, shape (..., n + 1)
        Points in homogeneous coordinates.

    Returns
    -------
    ndarray, shape (..., n)
        The affine points (same unit as ``x``); ±inf or NaN where the last coordinate is 0.
    """
    x = np.asarray(x, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return x[..., :-1] / x[..., -1:]


@checked(l="vec3")
def normalize_line(l) -> np.ndarray:
    """Scale lines (..., 3) so that a² + b² = 1.

    Parameters
    ----------
    l : array_like, shape (..., 3)
        Lines ``(a, b, c)`` with ``a u + b v + c = 0``.

    Returns
    -------
    ndarray, shape (..., 3)
        The lines scaled so that ``l · (u, v, 1)`` is a signed distance in pixels.

    Raises
    ------
    DegenerateGeometryError
        If a line is the line at infinity (``a = b = 0``).
    """
    l = np.asarray(l, float)
    n = np.hypot(l[..., 0], l[..., 1])[..., None]
    if np.any(n < 1e-300):
        raise DegenerateGeometryError("the line at infinity (a = b = 0) has no normal form")
    return l / n


@checked(p="points2", q="points2")
def line_through(p, q) -> np.ndarray:
    """Normalized line through image points p and q (..., 2).

    Parameters
    ----------
    p, q : array_like, shape (..., 2)
        Two image points each (pixels).

    Returns
    -------
    ndarray, shape (..., 3)
        The normalized lines (``a² + b² = 1``).

    Raises
    ------
    DegenerateGeometryError
        If ``p`` and ``q`` coincide.
    """
    return normalize_line(np.cross(to_homogeneous(p), to_homogeneous(q)))


@checked(l1="vec3", l2="vec3")
def intersect_lines(l1, l2) -> np.ndarray:
    """Homogeneous intersection (..., 3) of two lines (a point at infinity if they are parallel).

    Parameters
    ----------
    l1, l2 : array_like, shape (..., 3)
        Homogeneous lines.

    Returns
    -------
    ndarray, shape (..., 3)
        The homogeneous intersection points (not normalized; last coordinate 0 for parallel lines).
    """
    return np.cross(np.asarray(l1, float), np.asarray(l2, float))


@checked(points="points2", line="vec3")
def point_line_distance(points, line) -> np.ndarray:
    """Signed distances (...,) of points (..., 2) to a line (3,) (normalized internally).

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Image points (pixels).
    line : array_like, shape (3,)
        A homogeneous line, any scale.

    Returns
    -------
    ndarray, shape (...,)
        Signed orthogonal distances in pixels (positive on the side ``(a, b)`` points to).

    Raises
    ------
    DegenerateGeometryError
        If ``line`` is the line at infinity.
    """
    l = normalize_line(line)
    return to_homogeneous(points) @ l


@checked(points="array", weights="array?")
def fit_line(points, weights=None) -> np.ndarray:
    """Total-least-squares line through points (n, 2), n ≥ 2; returns the normalized line (3,).

    Minimises the sum of squared orthogonal distances (optionally weighted).

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Image points (pixels), n ≥ 2.
    weights : array_like, shape (n,), optional
        Non-negative weight of each point's squared distance; all 1 by default.

    Returns
    -------
    ndarray, shape (3,)
        The normalized line ``(a, b, c)``, ``a² + b² = 1``.

    Raises
    ------
    ShapeError
        If ``points`` is not (n, 2).
    DegenerateGeometryError
        If there are fewer than 2 points or all points coincide.
    """
    p = np.asarray(points, float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ShapeError(f"fit_line expects (n, 2) points, got {p.shape}")
    if len(p) < 2:
        raise DegenerateGeometryError(f"a line needs at least 2 points, got {len(p)}")
    w = np.ones(len(p)) if weights is None else np.asarray(weights, float)
    c = (w[:, None] * p).sum(0) / w.sum()
    d = (p - c) * np.sqrt(w)[:, None]
    _, s, vt = np.linalg.svd(d, full_matrices=False)
    if s[0] < 1e-12 * max(1.0, np.abs(c).max()):
        raise DegenerateGeometryError("all points coincide; the line is undetermined")
    n = vt[-1]
    return np.array([n[0], n[1], -n @ c])


@checked(lines="points3")
def vanishing_point(lines) -> np.ndarray:
    """Common point (homogeneous unit 3-vector) of a family of lines (n, 3), n ≥ 2.

    The unit vector ``V`` minimising ``Σ (l_i · V)²`` over the normalized lines: the smallest right
    singular vector. Works for vanishing points at infinity (``V[2] ≈ 0``).

    Parameters
    ----------
    lines : array_like, shape (n, 3)
        Homogeneous image lines, n ≥ 2 (any scale; normalized here).

    Returns
    -------
    ndarray, shape (3,)
        The vanishing point, a unit homogeneous vector (sign arbitrary).

    Raises
    ------
    DegenerateGeometryError
        If fewer than 2 lines are given or one is the line at infinity.
    """
    L = normalize_line(np.asarray(lines, float).reshape(-1, 3))
    if len(L) < 2:
        raise DegenerateGeometryError(f"a vanishing point needs at least 2 lines, got {len(L)}")
    # condition the stack: translate/scale so the line offsets are O(1)
    scale = max(1.0, np.median(np.abs(L[:, 2])))
    Ls = L * np.array([1.0, 1.0, 1.0 / scale])
    _, _, vt = np.linalg.svd(Ls)
    V = vt[-1] * np.array([1.0, 1.0, 1.0 / scale])
    return V / np.linalg.norm(V)


def _collinear_params(points):
    """Parametrise collinear points (..., k, 2) by signed position along their common line."""
    p = np.asarray(points, float)
    o = p[..., 0, :]
    d = p[..., 1, :] - o
    nd = np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(nd < 1e-300):
        raise DegenerateGeometryError("the first two points coincide")
    d = d / nd
    return np.einsum("...kj,...j->...k", p - o[..., None, :], d)


@checked(a="points2", b="points2", c="points2", d="points2")
def cross_ratio(a, b, c, d) -> np.ndarray:
    """Cross ratio ``(A, B; C, D) = (AC · BD) / (BC · AD)`` of four collinear image points (..., 2).

    Parameters
    ----------
    a, b, c, d : array_like, shape (..., 2)
        The four collinear image points (pixels).

    Returns
    -------
    ndarray, shape (...,)
        The cross ratio (dimensionless).

    Raises
    ------
    DegenerateGeometryError
        If ``a`` and ``b`` coincide.
    """
    t = _collinear_params(np.stack([a, b, c, d], axis=-2))
    ta, tb, tc, td = np.moveaxis(t, -1, 0)
    return ((tc - ta) * (td - tb)) / ((tc - tb) * (td - ta))


@checked(a="points2", b="points2", c="points2")
def harmonic_conjugate(a, b, c) -> np.ndarray:
    """The point D on line AB with ``(A, B; C, D) = -1``, homogeneous (..., 3).

    Returned homogeneous so that D at infinity (C the midpoint of AB) is representable. Uses the
    1D projective form: with positions ``t`` along the line, ``t_D = (2 t_A t_B - t_C (t_A + t_B)) /
    (t_A + t_B - 2 t_C)``.

    Parameters
    ----------
    a, b, c : array_like, shape (..., 2)
        Collinear image points A, B, C (pixels).

    Returns
    -------
    ndarray, shape (..., 3)
        The homogeneous point D (last coordinate 0 when D is at infinity).

    Raises
    ------
    DegenerateGeometryError
        If ``a`` and ``b`` coincide.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    c = np.asarray(c, float)
    t = _collinear_params(np.stack([a, b, c], axis=-2))
    ta, tb, tc = np.moveaxis(t, -1, 0)
    num = 2 * ta * tb - tc * (ta + tb)
    den = ta + tb - 2 * tc
    dvec = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
    # D = a + (num/den) dvec  ->  homogeneous (den*a + num*dvec, den)
    return np.concatenate([den[..., None] * a + num[..., None] * dvec, den[..., None]], axis=-1)
