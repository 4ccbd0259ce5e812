"""Triangulation from ray bundles: correspondences from fringe maps, the closed-form LSQ point, clouds.

Measurement principle (paper 003 §4, METHODS.md §4 "Measurement"): a correspondence is a projector
cell (a "related pixel region") seen by ≥ 2 cameras; each camera contributes the ray through its
sub-pixel location of that cell, ``r_i(l) = C_i + l d_i`` in the world. The 3D point minimises the
sum of squared distances to the rays, in closed form

    (Σ_i (I − d_i d_iᵀ)) X = Σ_i (I − d_i d_iᵀ) C_i,

and its residual — the mean distance of ``X`` to its rays — is the paper's accuracy measure.

Related pixel regions (:func:`correspondences`): the projector image is cut into square cells of
``cell`` projector px centred on the integer coordinates; every valid camera pixel falls in the cell
of its decoded projector coordinate. Per camera and cell the sub-pixel location of the cell center
``q`` is ``x̄ + J⁻¹ (q − ū)``: the region's mean pixel ``x̄`` moved by the local inverse Jacobian of
the projector map (``J = ∂(u, v)/∂(x, y)`` from finite differences of the decoded maps, averaged
over the region) from the region's mean projector coordinate ``ū`` to ``q``. It is exact for a
locally affine map, so every camera's ray aims at the same projector ray, to first order. All
sums are ``np.bincount`` over the cell index: no Python loop over pixels or cells.

Cameras are anything unpacking to ``(model, rvec, tvec)`` with the pose ``R_cam_world`` /
``t_cam_world`` (e.g. :class:`sightline.synth.fringe.PosedCamera`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import DegenerateGeometryError, ShapeError, SightlineError
from sightline.geometry import matrix_from_rotvec


# ====================================================================== closed-form LSQ point, batched
def closest_points_to_rays(origins, directions, weights=None, *, min_rays: int = 2, cond_max: float = 1e10):
    """The LSQ point of each of M bundles of up to K rays, vectorised.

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
    b = np.stack([(w * cx).sum(1) - (wx * dc).sum(1), (w * cy).sum(1) - (wy * dc).sum(1),
                  (w * cz).sum(1) - (wz * dc).sum(1)], -1)
    # symmetric 3x3 inverse by cofactors (exact, and far faster than a batched LAPACK call)
    c00 = d * f - e * e
    c01 = c * e - bb * f
    c02 = bb * e - c * d
    c11 = a * f - c * c
    c12 = bb * c - a * e
    c22 = a * d - bb * bb
    det = a * c00 + bb * c01 + c * c02
    with np.errstate(invalid="ignore", divide="ignore"):
        X = np.stack([c00 * b[:, 0] + c01 * b[:, 1] + c02 * b[:, 2],
                      c01 * b[:, 0] + c11 * b[:, 1] + c12 * b[:, 2],
                      c02 * b[:, 0] + c12 * b[:, 1] + c22 * b[:, 2]], -1) / det[:, None]
        # conditioning from the trace (eigenvalues of A lie in [0, Σw]): det / (tr/3)^3 small = degenerate
        tr = a + d + f
        ok = (det > (tr / 3) ** 3 / cond_max) & (finite.sum(1) >= min_rays) & (sw > 0)
    X = np.where(ok[:, None], X, np.nan)
    r = X[:, None, :] - C
    along = (r * D).sum(-1)
    perp = r - along[..., None] * D
    dist = np.sqrt((perp * perp).sum(-1))
    dist = np.where((w > 0) & ok[:, None], dist, np.nan)
    return X, dist, finite.sum(1) * ok


# ====================================================================== rays of posed cameras
def posed(cam):
    """``(model, rvec, tvec)`` of a posed camera: a 3-tuple or an object with ``model``, ``rvec``, ``tvec``."""
    if hasattr(cam, "model") and hasattr(cam, "rvec"):
        return cam.model, np.asarray(cam.rvec, float), np.asarray(cam.tvec, float)
    return cam[0], np.asarray(cam[1], float), np.asarray(cam[2], float)


def _pose(cam):
    model, rvec, tvec = posed(cam)
    R = matrix_from_rotvec(rvec)
    return model, R, tvec, -R.T @ tvec


class RayTable:
    """Undistorted normalised coordinates of every pixel of a model, for fast sub-pixel rays.

    ``rays(pixels)`` interpolates the table bilinearly (the map is smooth: the interpolation error is
    far below 1e-4 px for lens distortion) instead of undistorting each point iteratively. Build it
    once per camera model; :func:`camera_rays` caches one per model.
    """

    def __init__(self, model):
        self.model = model
        w, h = model.image_size
        U, V = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        self.xy = model.undistort_points(np.stack([U, V], -1)).astype(np.float64)   # (H, W, 2)

    def rays(self, pixels) -> np.ndarray:
        """Unit camera-frame rays (..., 3) through sub-pixel ``pixels`` (..., 2); NaN outside the image."""
        p = np.asarray(pixels, float)
        h, w = self.xy.shape[:2]
        x, y = p[..., 0], p[..., 1]
        inside = np.isfinite(x) & np.isfinite(y) & (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
        xs = np.where(inside, x, 0)
        ys = np.where(inside, y, 0)
        x0 = np.minimum(np.floor(xs).astype(np.int64), w - 2)
        y0 = np.minimum(np.floor(ys).astype(np.int64), h - 2)
        fx = (xs - x0)[..., None]
        fy = (ys - y0)[..., None]
        T = self.xy
        n = (T[y0, x0] * (1 - fx) * (1 - fy) + T[y0, x0 + 1] * fx * (1 - fy) + T[y0 + 1, x0] * (1 - fx) * fy
             + T[y0 + 1, x0 + 1] * fx * fy)
        r = np.concatenate([n, np.ones(n.shape[:-1] + (1,))], -1)
        r /= np.linalg.norm(r, axis=-1, keepdims=True)
        return np.where(inside[..., None], r, np.nan)


_TABLES: dict = {}


def camera_rays(model, pixels, *, table: bool = True) -> np.ndarray:
    """Unit camera-frame rays through ``pixels`` (..., 2): bilinear :class:`RayTable` (cached) or exact."""
    if not table:
        return model.unproject(pixels)
    key = hash(model)
    t = _TABLES.get(key)
    if t is None or t.model != model:
        if len(_TABLES) > 16:
            _TABLES.clear()
        t = _TABLES[key] = RayTable(model)
    return t.rays(pixels)


def world_rays(cameras, pixels, *, table: bool = True):
    """World ray origins and directions for pixels per camera.

    Parameters
    ----------
    cameras : K posed cameras ``(model, rvec, tvec)``.
    pixels : (M, K, 2) sub-pixel locations (NaN: camera does not see the point).

    Returns
    -------
    origins : (K, 3) camera centers; directions : (M, K, 3) unit world directions (NaN where missing).
    """
    pixels = np.asarray(pixels, float)
    K = len(cameras)
    if pixels.ndim != 3 or pixels.shape[1:] != (K, 2):
        raise ShapeError(f"pixels must be (M, {K}, 2) for {K} cameras, got {pixels.shape}")
    D = np.empty(pixels.shape[:2] + (3,))
    Cs = np.empty((K, 3))
    for k, cam in enumerate(cameras):
        model, R, _, C = _pose(cam)
        r = camera_rays(model, pixels[:, k], table=table)
        D[:, k] = r @ R
        Cs[k] = C
    return Cs, D


# ====================================================================== related pixel regions
@dataclass
class Correspondences:
    """Projector cells seen by several cameras, with each camera's sub-pixel location."""

    cells: np.ndarray      #: (M,) cell index (row-major over the projector's cell grid)
    proj: np.ndarray       #: (M, 2) projector coordinate of the cell center (px)
    pixels: np.ndarray     #: (M, K, 2) sub-pixel camera location of the cell center; NaN where unseen
    counts: np.ndarray     #: (M, K) camera pixels in each related pixel region
    cell: float            #: cell size (projector px)

    @property
    def n_cameras(self) -> np.ndarray:
        return np.isfinite(self.pixels[..., 0]).sum(1)

    def __len__(self):
        return len(self.cells)

    def subset(self, idx) -> "Correspondences":
        return Correspondences(self.cells[idx], self.proj[idx], self.pixels[idx], self.counts[idx], self.cell)

    @staticmethod
    def concatenate(parts) -> "Correspondences":
        parts = list(parts)
        if not parts:
            raise SightlineError("no correspondences to concatenate")
        return Correspondences(np.concatenate([p.cells for p in parts]), np.concatenate([p.proj for p in parts]),
                               np.concatenate([p.pixels for p in parts]), np.concatenate([p.counts for p in parts]),
                               parts[0].cell)


def _map_gradient(m):
    """∂m/∂x, ∂m/∂y of a (H, W) float32 map with NaN holes: central differences, one-sided at holes."""
    gx = np.full(m.shape, np.nan, np.float32)
    gy = np.full(m.shape, np.nan, np.float32)
    fwd = m[:, 1:] - m[:, :-1]                                  # at x + ½
    c = 0.5 * (fwd[:, 1:] + fwd[:, :-1])
    gx[:, 1:-1] = np.where(np.isfinite(c), c, np.where(np.isfinite(fwd[:, 1:]), fwd[:, 1:], fwd[:, :-1]))
    gx[:, 0], gx[:, -1] = fwd[:, 0], fwd[:, -1]
    fwd = m[1:] - m[:-1]
    c = 0.5 * (fwd[1:] + fwd[:-1])
    gy[1:-1] = np.where(np.isfinite(c), c, np.where(np.isfinite(fwd[1:]), fwd[1:], fwd[:-1]))
    gy[0], gy[-1] = fwd[0], fwd[-1]
    return gx, gy


def correspondences(maps, projector_size, *, cell: float = 1.0, min_cameras: int = 2,
                    min_pixels: int = 1, max_gradient: float = 8.0) -> Correspondences:
    """Group camera pixels by projector cell into sub-pixel related-pixel regions across cameras.

    Parameters
    ----------
    maps : K per-camera decodings (anything with ``u``, ``v`` (H, W) maps, NaN where invalid, e.g.
        :class:`sightline.detect.fringe.FringeDecoding`), or K ``(u, v)`` pairs.
    projector_size : (width, height) of the projector (px).
    cell : cell size in projector px (1: one correspondence per projector pixel).
    min_cameras : keep cells seen by at least this many cameras.
    min_pixels : a camera sees a cell when at least this many of its pixels fall in it.
    max_gradient : a pixel whose projector-map gradient (projector px per camera px, any entry)
        exceeds this is left out (depth edges, decoding glitches).

    Returns
    -------
    :class:`Correspondences`.
    """
    if not cell > 0:
        raise SightlineError(f"cell size must be > 0, got {cell}")
    pw, ph = projector_size
    ncx = int(np.floor((pw - 0.5) / cell + 0.5)) + 1
    ncy = int(np.floor((ph - 0.5) / cell + 0.5)) + 1
    ncell = ncx * ncy
    K = len(maps)
    sums = []
    seen = np.zeros(ncell, np.int32)
    for m in maps:
        u, v = (m.u, m.v) if hasattr(m, "u") else (m[0], m[1])
        u = np.asarray(u, np.float32)
        v = np.asarray(v, np.float32)
        ux, uy = _map_gradient(u)
        vx, vy = _map_gradient(v)
        lim = np.float32(max_gradient)
        good = np.isfinite(u) & np.isfinite(v) & np.isfinite(ux) & np.isfinite(uy) & np.isfinite(vx) & \
            np.isfinite(vy) & (np.abs(ux) < lim) & (np.abs(uy) < lim) & (np.abs(vx) < lim) & (np.abs(vy) < lim)
        iy, ix = np.nonzero(good)
        uu, vv = u[good], v[good]
        cx = np.floor(uu / np.float32(cell) + np.float32(0.5)).astype(np.int64)
        cy = np.floor(vv / np.float32(cell) + np.float32(0.5)).astype(np.int64)
        inb = (cx >= 0) & (cx < ncx) & (cy >= 0) & (cy < ncy)
        key = (cy * ncx + cx)[inb]
        f64 = np.float64
        cols = [ix[inb].astype(f64), iy[inb].astype(f64), uu[inb].astype(f64), vv[inb].astype(f64),
                ux[good][inb], uy[good][inb], vx[good][inb], vy[good][inb]]
        n = np.bincount(key, minlength=ncell)
        s = [np.bincount(key, weights=c, minlength=ncell) for c in cols]
        sums.append((n, s))
        seen += (n >= min_pixels)
    keep = np.flatnonzero(seen >= min_cameras)
    M = len(keep)
    qx = (keep % ncx) * cell
    qy = (keep // ncx) * cell
    pixels = np.full((M, K, 2), np.nan)
    counts = np.zeros((M, K), np.int32)
    for k, (n, s) in enumerate(sums):
        nk = n[keep]
        has = nk >= min_pixels
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = [si[keep] / nk for si in s]
        xm, ym, um, vm, a, b, c, d = mean
        det = a * d - b * c
        du, dv = qx - um, qy - vm
        with np.errstate(invalid="ignore", divide="ignore"):
            px = xm + (d * du - b * dv) / det
            py = ym + (-c * du + a * dv) / det
        # the correction must stay within the region's reach (a few pixels)
        ok = has & np.isfinite(px) & np.isfinite(py) & (np.abs(px - xm) < 4) & (np.abs(py - ym) < 4)
        pixels[ok, k, 0] = px[ok]
        pixels[ok, k, 1] = py[ok]
        counts[:, k] = np.where(ok, nk, 0)
    final = np.isfinite(pixels[..., 0]).sum(1) >= min_cameras
    return Correspondences(keep[final], np.stack([qx, qy], -1)[final].astype(float), pixels[final], counts[final],
                           float(cell))


# ====================================================================== bundle → cloud
@dataclass
class PointCloud:
    """Triangulated points with their ray residuals."""

    points: np.ndarray       #: (M, 3) world (mm)
    residual: np.ndarray     #: (M,) mean distance of the point to its rays (mm)
    n_cameras: np.ndarray    #: (M,) camera rays used (the projector ray, when used, is not counted)
    distances: np.ndarray    #: (M, K[+1]) distance to each ray (NaN: not used); last column the projector's
    proj: np.ndarray         #: (M, 2) projector coordinate of each point
    uses_projector: bool = False

    def __len__(self):
        return len(self.points)

    @property
    def mean_residual(self) -> float:
        return float(np.nanmean(self.residual)) if len(self) else float("nan")


def triangulate(corr: Correspondences, cameras, *, projector=None, table: bool = True,
                projector_weight: float = 1.0) -> PointCloud:
    """Triangulate every correspondence from its camera rays (and optionally the projector's ray).

    Parameters
    ----------
    corr : :class:`Correspondences` for these K cameras.
    cameras : K posed cameras ``(model, rvec, tvec)``.
    projector : optional calibrated posed projector ``(model, rvec, tvec)``: its ray through each
        cell center joins the bundle (paper §6).
    table : interpolate rays from a per-model :class:`RayTable` (fast) instead of exact unprojection.
    projector_weight : weight of the projector ray relative to a camera ray.

    Returns
    -------
    :class:`PointCloud` (only the correspondences whose bundle is well conditioned).
    """
    Cs, D = world_rays(cameras, corr.pixels, table=table)
    origins = np.broadcast_to(Cs, D.shape)
    w = None
    if projector is not None:
        model, R, _, Cp = _pose(projector)
        dp = model.unproject(corr.proj) @ R
        D = np.concatenate([D, dp[:, None, :]], axis=1)
        origins = np.concatenate([origins, np.broadcast_to(Cp, (len(D), 1, 3))], axis=1)
        w = np.ones(D.shape[:2])
        w[:, -1] = projector_weight
    X, dist, n = closest_points_to_rays(origins, D, w)
    ok = np.isfinite(X).all(1)
    ncam = np.isfinite(D[:, :len(cameras), 0]).sum(1)
    cnt = np.isfinite(dist).sum(1)
    res = np.where(cnt > 0, np.nansum(dist, axis=1) / np.maximum(cnt, 1), np.nan)
    return PointCloud(X[ok], res[ok], ncam[ok], dist[ok], corr.proj[ok], projector is not None)


def scan_cloud(maps, cameras, projector_size, *, cell: float = 1.0, min_cameras: int = 2, projector=None,
               max_residual: float | None = None) -> tuple[PointCloud, Correspondences]:
    """Decoded maps of K cameras → correspondences → point cloud (optionally residual-filtered)."""
    if len(maps) != len(cameras):
        raise SightlineError(f"{len(maps)} decoded maps for {len(cameras)} cameras")
    corr = correspondences(maps, projector_size, cell=cell, min_cameras=min_cameras)
    if len(corr) == 0:
        raise DegenerateGeometryError("no projector cell is seen by at least "
                                      f"{min_cameras} cameras: nothing to triangulate")
    cloud = triangulate(corr, cameras, projector=projector)
    if max_residual is not None:
        keep = cloud.residual <= max_residual
        cloud = PointCloud(cloud.points[keep], cloud.residual[keep], cloud.n_cameras[keep], cloud.distances[keep],
                           cloud.proj[keep], cloud.uses_projector)
    return cloud, corr


__all__ = ["posed", "closest_points_to_rays", "RayTable", "camera_rays", "world_rays", "Correspondences", "correspondences",
           "PointCloud", "triangulate", "scan_cloud"]
