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

Cameras (and the projector) are :class:`sightline.models.PosedCamera` objects (pose ``cam_from_world``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import DegenerateGeometryError, ShapeError, SightlineError
from sightline.models import PosedCamera


# ====================================================================== closed-form LSQ point, batched
def _solve_sym3(a, b, c, d, e, f, bx, by, bz, valid, cond_max, dtype):
    """Element-wise solve of the symmetric systems [[a b c] [b d e] [c e f]] x = (bx, by, bz) by the adjugate
    (exact, and far faster than a batched LAPACK call).

    NaN where the system is ill-conditioned (det below (trace/3)³ / cond_max; the eigenvalues of a ray
    bundle's normal matrix lie in [0, Σw]) or ``valid`` is False; returns x, y, z and the validity mask.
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
    bx = (w * cx).sum(1) - (wx * dc).sum(1)
    by = (w * cy).sum(1) - (wy * dc).sum(1)
    bz = (w * cz).sum(1) - (wz * dc).sum(1)
    x, y, z, ok = _solve_sym3(a, bb, c, d, e, f, bx, by, bz, (finite.sum(1) >= min_rays) & (sw > 0), cond_max,
                              np.float64)
    X = np.stack([x, y, z], -1)
    r = X[:, None, :] - C
    along = (r * D).sum(-1)
    perp = r - along[..., None] * D
    dist = np.sqrt((perp * perp).sum(-1))
    dist = np.where((w > 0) & ok[:, None], dist, np.nan)
    return X, dist, finite.sum(1) * ok


# ====================================================================== rays of posed cameras
def _pose(cam):
    """``(model, R_cam_world, t_cam_world, center)`` of a :class:`~sightline.models.PosedCamera`."""
    if not isinstance(cam, PosedCamera):
        raise SightlineError(f"a posed camera must be a sightline.models.PosedCamera, got {type(cam).__name__}")
    p = cam.cam_from_world
    return cam.model, p.R, p.t, cam.center


class RayTable:
    """Undistorted normalised coordinates ``(x/z, y/z)`` of every pixel of a model, for fast sub-pixel rays.

    Built once per model (:func:`camera_rays` caches one per model): the model is unprojected exactly
    on a coarse grid (every :data:`TABLE_COARSE_STEP` px, plus a border) and an interpolating bicubic
    spline of the normalised coordinates is evaluated at every pixel center (as ``synth/render.py``
    does). The result, *bilinearly* interpolated at sub-pixel positions, is checked against exact
    ``unproject`` at 2048 random sub-pixel positions; above :data:`TABLE_TOLERANCE_PX` (normalised
    error × focal length), or where the coarse unprojection fails, every pixel is unprojected
    exactly instead. ``max_error_px`` records the check.

    Storage: two flat float32 tables (H·W) — 8 MiB per megapixel; float32 normalised coordinates are
    good to ~3e-8, i.e. a few nm at a 200 mm working distance.
    """

    def __init__(self, model):
        self.model = model
        w, h = model.image_size
        self.width, self.height = int(w), int(h)
        g = TABLE_COARSE_STEP
        cu = np.arange(-2 * g, w - 1 + 3 * g, g, dtype=float)
        cv = np.arange(-2 * g, h - 1 + 3 * g, g, dtype=float)
        U, V = np.meshgrid(cu, cv)
        r = model.unproject(np.stack([U, V], -1))
        with np.errstate(divide="ignore", invalid="ignore"):
            x = r[..., 0] / r[..., 2]
            y = r[..., 1] / r[..., 2]
        self.method = "spline"
        if np.isfinite(x).all() and np.isfinite(y).all() and (r[..., 2] > 0).all():
            from scipy.interpolate import RectBivariateSpline

            rows, cols = np.arange(h, dtype=float), np.arange(w, dtype=float)
            self.x = RectBivariateSpline(cv, cu, x, kx=3, ky=3, s=0)(rows, cols).astype(np.float32).ravel()
            self.y = RectBivariateSpline(cv, cu, y, kx=3, ky=3, s=0)(rows, cols).astype(np.float32).ravel()
            self.max_error_px = self._check()
            if not self.max_error_px <= TABLE_TOLERANCE_PX:
                self._exact()
        else:
            self._exact()

    def _exact(self):
        self.method = "exact"
        U, V = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        r = self.model.unproject(np.stack([U, V], -1))
        with np.errstate(divide="ignore", invalid="ignore"):
            self.x = (r[..., 0] / r[..., 2]).astype(np.float32).ravel()
            self.y = (r[..., 1] / r[..., 2]).astype(np.float32).ravel()
        self.max_error_px = self._check()

    def _check(self) -> float:
        """Largest error (px) of the bilinearly interpolated table against exact unprojection."""
        rng = np.random.default_rng(12345)
        pts = rng.uniform([0, 0], [self.width - 1, self.height - 1], size=(2048, 2))
        ex = self.model.unproject(pts)
        ap = self.rays(pts)
        scale = max(abs(float(self.model.get("fx"))), abs(float(self.model.get("fy"))))
        ok = np.isfinite(ex).all(-1)
        with np.errstate(invalid="ignore"):
            err = float(np.max(np.linalg.norm(ap[ok] - ex[ok], axis=-1), initial=0.0)) * scale
        return err if ok.all() and np.isfinite(err) else float("inf")

    @property
    def xy(self) -> np.ndarray:
        """(H, W, 2) normalised coordinates of the pixel centers (a float64 copy)."""
        return np.stack([self.x, self.y], -1).reshape(self.height, self.width, 2).astype(np.float64)

    def normalized(self, px, py, dtype=np.float32):
        """Bilinear normalised coordinates at sub-pixel ``(px, py)`` (arrays of one shape, float64 px).

        Returns ``(x, y, inside)``; ``x``, ``y`` are 0 where ``inside`` is False (outside the image, NaN).
        """
        w, h = self.width, self.height
        px = np.asarray(px, float)
        py = np.asarray(py, float)
        with np.errstate(invalid="ignore"):
            inside = (px >= 0) & (py >= 0) & (px <= w - 1) & (py <= h - 1)
        xs = np.where(inside, px, 0.0)
        ys = np.where(inside, py, 0.0)
        x0 = np.minimum(xs.astype(np.int64), w - 2)
        y0 = np.minimum(ys.astype(np.int64), h - 2)
        fx = (xs - x0).astype(dtype)
        fy = (ys - y0).astype(dtype)
        i = y0 * w + x0
        out = []
        for T in (self.x, self.y):
            a = T.take(i).astype(dtype, copy=False)
            b = T.take(i + 1).astype(dtype, copy=False)
            c = T.take(i + w).astype(dtype, copy=False)
            d = T.take(i + w + 1).astype(dtype, copy=False)
            top = a + fx * (b - a)
            top += fy * ((c + fx * (d - c)) - top)
            out.append(top)
        return out[0], out[1], inside

    @property
    def bilinear(self) -> np.ndarray:
        """(H·W, 8) float32 bilinear coefficients per pixel cell, built on first use (32 MiB per megapixel).

        Row ``i = y0·W + x0`` holds ``a, p, q, r`` for x then for y, with the value at
        ``(x0 + fx, y0 + fy)`` equal to ``a + fx p + fy (q + fx r)`` (``a`` the corner, ``p, q`` the
        edge differences, ``r`` the twist: the same bilinear interpolant as :meth:`normalized`). The
        differences of neighbouring float32 table values are exact in float32 (Sterbenz). The last
        row/column repeat their neighbour (lookups clamp ``x0 ≤ W − 2``, ``y0 ≤ H − 2``).
        """
        t = getattr(self, "_bilinear", None)
        if t is None:
            w, h = self.width, self.height
            t = np.zeros((h, w, 8), np.float32)
            for j, T in enumerate((self.x, self.y)):
                T = T.reshape(h, w).astype(np.float64)
                a, b, c, d = T[:-1, :-1], T[:-1, 1:], T[1:, :-1], T[1:, 1:]
                t[:-1, :-1, 4 * j] = a
                t[:-1, :-1, 4 * j + 1] = b - a
                t[:-1, :-1, 4 * j + 2] = c - a
                t[:-1, :-1, 4 * j + 3] = (d - c) - (b - a)
            t = self._bilinear = t.reshape(h * w, 8)
        return t

    def rays(self, pixels) -> np.ndarray:
        """Unit camera-frame rays (..., 3) through sub-pixel ``pixels`` (..., 2); NaN outside the image."""
        p = np.asarray(pixels, float)
        x, y, inside = self.normalized(p[..., 0], p[..., 1], np.float64)
        r = np.stack([x, y, np.ones_like(x)], -1)
        r /= np.linalg.norm(r, axis=-1, keepdims=True)
        return np.where(inside[..., None], r, np.nan)


#: coarse grid step (px) of the exact unprojection behind a :class:`RayTable`
TABLE_COARSE_STEP = 8
#: largest accepted error (px) of a :class:`RayTable` against exact unprojection
TABLE_TOLERANCE_PX = 1e-4


_TABLES: dict = {}


def camera_rays(model, pixels, *, table: bool = True) -> np.ndarray:
    """Unit camera-frame rays through ``pixels`` (..., 2): bilinear :class:`RayTable` (cached) or exact."""
    if not table:
        return model.unproject(pixels)
    key = hash(model)
    t = _TABLES.get(key)
    if t is None or t.model != model:
        t = ray_table(model)
    return t.rays(pixels)


def ray_table(model) -> RayTable:
    """The cached :class:`RayTable` of ``model`` (built on first use: once per rig)."""
    key = hash(model)
    t = _TABLES.get(key)
    if t is None or t.model != model:
        if len(_TABLES) > 16:
            _TABLES.clear()
        t = _TABLES[key] = RayTable(model)
    return t


def world_rays(cameras, pixels, *, table: bool = True):
    """World ray origins and directions for pixels per camera.

    Parameters
    ----------
    cameras : K :class:`~sightline.models.PosedCamera`.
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
    """∂m/∂x, ∂m/∂y of a (H, W) float32 map with NaN holes: central differences, one-sided at holes.

    NaN where both neighbours along the axis are holes. ``fmin`` picks the finite one-sided
    difference where the central one is NaN (it is NaN as soon as one side is).
    """
    out = []
    for axis in (1, 0):
        fwd = np.diff(m, axis=axis)                              # at x + ½
        g = np.empty(m.shape, np.float32)
        lo, hi = (fwd[:, :-1], fwd[:, 1:]) if axis == 1 else (fwd[:-1], fwd[1:])
        mid = (slice(None), slice(1, -1)) if axis == 1 else (slice(1, -1), slice(None))
        c = lo + hi
        c *= np.float32(0.5)
        np.copyto(c, np.fmin(lo, hi), where=np.isnan(c))
        g[mid] = c
        if axis == 1:
            g[:, 0], g[:, -1] = fwd[:, 0], fwd[:, -1]
        else:
            g[0], g[-1] = fwd[0], fwd[-1]
        out.append(g)
    return out[0], out[1]


def _map_gradient_cv(m):
    """:func:`_map_gradient` with OpenCV passes: central differences everywhere (one ``addWeighted``),
    then the few NaN results (a hole on one side) replaced by the finite one-sided difference, on
    their flat indices only. Same values as :func:`_map_gradient` up to float32 rounding.
    """
    import cv2

    H, W = m.shape
    flat = m.ravel()
    out = []
    for axis in (1, 0):
        g = np.empty((H, W), np.float32)
        gf = g.ravel()
        if axis == 1:
            cv2.addWeighted(m[:, 2:], 0.5, m[:, :-2], -0.5, 0.0, dst=g[:, 1:-1])
            step = 1
        else:
            cv2.addWeighted(m[2:], 0.5, m[:-2], -0.5, 0.0, dst=g[1:-1])
            step = W
        # borders: one-sided (written over whatever the interior pass left there)
        if axis == 1:
            b0 = np.arange(0, H * W, W)
            b1 = b0 + (W - 1)
            gf[b0] = flat[b0 + 1] - flat[b0]
            gf[b1] = flat[b1] - flat[b1 - 1]
            idx = np.flatnonzero(np.isnan(g))
            col = idx % W
            idx = idx[(col > 0) & (col < W - 1)]
        else:
            g[0] = m[1] - m[0]
            g[-1] = m[-1] - m[-2]
            idx = np.flatnonzero(np.isnan(g[1:-1])) + W
        if len(idx):
            lo = flat[idx] - flat[idx - step]
            hi = flat[idx + step] - flat[idx]
            gf[idx] = np.fmin(lo, hi)
        out.append(g)
    return out[0], out[1]


def _camera_cell_sums(u, v, cell, ncx, ncy, lim):
    """Per-pixel cell index and sub-pixel cell-center estimate of one camera, OpenCV passes, no compress.

    Returns ``key`` (H·W,) int64 — the cell, or ``ncx·ncy`` (a dump bin) for a rejected pixel — and
    ``px``, ``py`` (H·W,) float64 estimates ``x + J⁻¹(q − u)`` (any value in the dump bin).
    """
    import cv2

    H, W = u.shape
    ux, uy = _map_gradient_cv(u)
    vx, vy = _map_gradient_cv(v)
    b = float(np.nextafter(np.float32(lim), np.float32(0)))   # |g| < lim, strict (inRange is inclusive)
    b4 = float(np.nextafter(np.float32(4), np.float32(0)))
    f32 = np.float32
    key = np.empty((H, W), np.int64)
    px = np.empty((H, W))
    py = np.empty((H, W))
    xs = np.arange(W, dtype=np.float64)[None, :]
    ys = np.arange(H, dtype=np.float64)[:, None]
    rows = max(1, CELL_BLOCK_PIXELS // W)
    for r0 in range(0, H, rows):                               # row blocks: temporaries stay in cache
        r = slice(r0, min(H, r0 + rows))
        ub, vb, uxb, uyb, vxb, vyb = u[r], v[r], ux[r], uy[r], vx[r], vy[r]
        good = cv2.inRange(uxb, -b, b)
        for g in (uyb, vxb, vyb):
            cv2.bitwise_and(good, cv2.inRange(g, -b, b), dst=good)
        if cell == 1:
            cxf = np.add(ub, f32(0.5))
            cyf = np.add(vb, f32(0.5))
        else:
            inv = f32(1.0 / cell)
            cxf = ub * inv
            cxf += f32(0.5)
            cyf = vb * inv
            cyf += f32(0.5)
        with np.errstate(invalid="ignore"):
            np.floor(cxf, out=cxf)
            np.floor(cyf, out=cyf)
        if cell == 1:
            du = cv2.subtract(cxf, ub)                         # q − u
            dv = cv2.subtract(cyf, vb)
        else:
            du = cv2.scaleAdd(cxf, float(cell), -ub)
            dv = cv2.scaleAdd(cyf, float(cell), -vb)
        det = cv2.multiply(uxb, vyb)
        cv2.subtract(det, cv2.multiply(uyb, vxb), dst=det)
        with np.errstate(invalid="ignore", divide="ignore"):
            ox = cv2.multiply(vyb, du)
            cv2.subtract(ox, cv2.multiply(uyb, dv), dst=ox)
            np.divide(ox, det, out=ox)                          # J⁻¹ (q − u), x
            oy = cv2.multiply(uxb, dv)
            cv2.subtract(oy, cv2.multiply(vxb, du), dst=oy)
            np.divide(oy, det, out=oy)
        cv2.bitwise_and(good, cv2.inRange(ox, -b4, b4), dst=good)
        cv2.bitwise_and(good, cv2.inRange(oy, -b4, b4), dst=good)
        cv2.bitwise_and(good, cv2.inRange(cxf, 0, ncx - 1), dst=good)
        cv2.bitwise_and(good, cv2.inRange(cyf, 0, ncy - 1), dst=good)
        kf = cv2.scaleAdd(cyf, float(ncx), cxf)                # exact in float32 below 2**24 cells
        cv2.bitwise_not(good, dst=good)
        np.copyto(kf, f32(ncx * ncy), where=good.astype(bool))  # rejected pixels → the dump bin
        np.copyto(key[r], kf, casting="unsafe")
        np.add(xs, ox, out=px[r])
        np.add(ys[r], oy, out=py[r])
    return key.ravel(), px.ravel(), py.ravel()


#: pixels per row block of :func:`_camera_cell_sums`
CELL_BLOCK_PIXELS = 1 << 15

#: use the OpenCV per-pixel kernel (:func:`_camera_cell_sums`) in :func:`correspondences`; False: the numpy path
FAST_CORRESPONDENCES = True


def correspondences(maps, projector_size, *, cell: float = 1.0, min_cameras: int = 2,
                    min_pixels: int = 1, max_gradient: float = 8.0) -> Correspondences:
    """Group camera pixels by projector cell into sub-pixel related-pixel regions across cameras.

    Every valid pixel ``x`` with decoded projector coordinate ``u`` and local Jacobian
    ``J = ∂(u, v)/∂(x, y)`` (central differences of the decoded maps) estimates the camera location
    of its cell center ``q`` as ``x + J⁻¹ (q − u)`` (exact for a locally affine map); a camera's
    location of the cell is the mean of its pixels' estimates. Three ``np.bincount`` per camera.

    Parameters
    ----------
    maps : K per-camera decodings (anything with ``u``, ``v`` (H, W) maps, NaN where invalid, e.g.
        :class:`sightline.detect.fringe.FringeDecoding`), or K ``(u, v)`` pairs.
    projector_size : (width, height) of the projector (px).
    cell : cell size in projector px (1: one correspondence per projector pixel).
    min_cameras : keep cells seen by at least this many cameras.
    min_pixels : a camera sees a cell when at least this many of its pixels fall in it.
    max_gradient : a pixel whose projector-map gradient (projector px per camera px, any entry)
        exceeds this is left out (depth edges, decoding glitches); so is a pixel whose correction
        ``J⁻¹ (q − u)`` exceeds 4 px.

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
    lim = np.float32(max_gradient)
    f32 = np.float32
    inv_cell = f32(1.0 / cell)
    for m in maps:
        u, v = (m.u, m.v) if hasattr(m, "u") else (m[0], m[1])
        u = np.ascontiguousarray(u, np.float32)
        v = np.ascontiguousarray(v, np.float32)
        if u.ndim != 2 or u.shape != v.shape:
            raise ShapeError(f"u and v maps must be equal (H, W) arrays, got {u.shape} and {v.shape}")
        if FAST_CORRESPONDENCES and min(u.shape) >= 3:
            key, px, py = _camera_cell_sums(u, v, cell, ncx, ncy, max_gradient)
            n = np.bincount(key, minlength=ncell + 1)[:ncell]
            sums.append((n, np.bincount(key, weights=px, minlength=ncell + 1)[:ncell],
                         np.bincount(key, weights=py, minlength=ncell + 1)[:ncell]))
            seen += n >= min_pixels
            continue
        W = u.shape[1]
        ux, uy = _map_gradient(u)
        vx, vy = _map_gradient(v)
        # NaN compares False: a NaN gradient (hole on both sides, or u/v NaN) drops the pixel
        good = np.abs(ux) < lim
        good &= np.abs(uy) < lim
        good &= np.abs(vx) < lim
        good &= np.abs(vy) < lim
        iy, ix = np.nonzero(good)
        del good
        idx = iy * W + ix
        a, b, c, d = ux.ravel()[idx], uy.ravel()[idx], vx.ravel()[idx], vy.ravel()[idx]
        del ux, uy, vx, vy
        uu, vv = u.ravel()[idx], v.ravel()[idx]
        cx = np.floor(uu * inv_cell + f32(0.5)).astype(np.int32)
        cy = np.floor(vv * inv_cell + f32(0.5)).astype(np.int32)
        du = cx * f32(cell) - uu                                  # q − u
        dv = cy * f32(cell) - vv
        det = a * d - b * c
        with np.errstate(invalid="ignore", divide="ignore"):
            ox = (d * du - b * dv) / det                          # J⁻¹ (q − u)
            oy = (a * dv - c * du) / det
        ok = (cx >= 0) & (cx < ncx) & (cy >= 0) & (cy < ncy) & (np.abs(ox) < 4) & (np.abs(oy) < 4)
        key = (cy * ncx + cx)[ok]
        px = ix[ok] + ox[ok].astype(np.float64)
        py = iy[ok] + oy[ok].astype(np.float64)
        n = np.bincount(key, minlength=ncell)
        sums.append((n, np.bincount(key, weights=px, minlength=ncell), np.bincount(key, weights=py, minlength=ncell)))
        seen += n >= min_pixels
    keep = np.flatnonzero(seen >= min_cameras)
    M = len(keep)
    qx = (keep % ncx) * cell
    qy = (keep // ncx) * cell
    pixels = np.empty((M, K, 2))
    counts = np.empty((M, K), np.int32)
    proj = np.empty((M, 2))
    nan = np.float64(np.nan)
    B = 1 << 14                                  # blocks of cells: the interleaved outputs stay in cache
    for b0 in range(0, M, B):
        kb = keep[b0:b0 + B]
        ob = slice(b0, b0 + len(kb))
        proj[ob, 0] = qx[ob]
        proj[ob, 1] = qy[ob]
        for k, (n, sx, sy) in enumerate(sums):
            nk = n.take(kb)
            has = nk >= min_pixels
            inv = np.divide(1.0, nk, out=np.full(len(kb), nan), where=has)   # NaN: the camera misses the cell
            np.multiply(sx.take(kb), inv, out=pixels[ob, k, 0])
            np.multiply(sy.take(kb), inv, out=pixels[ob, k, 1])
            np.multiply(nk, has, out=counts[ob, k], casting="unsafe")
    return Correspondences(keep, proj, pixels, counts, float(cell))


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


#: float64 triangulation by :func:`_bundle_cv` (False: the numpy :func:`_bundle_fast`)
FAST_BUNDLE = True

#: correspondences triangulated at once by the fast path (bounds temporaries; they stay in cache)
TRIANGULATE_CHUNK = 1 << 15
#: bundles per chunk of :func:`_bundle_cv` (16 k: ~10 % faster than 32 k here, 128 KiB float64 temporaries)
CV_TRIANGULATE_CHUNK = 1 << 14


def _bundle_fast(pixels, cameras, dtype=np.float32, chunk: int | None = None, cond_max: float = 1e10):
    """Closed-form LSQ points of camera-ray bundles from cached ray tables, chunked, in ``dtype``.

    The adjugate of the symmetric 3 × 3 normal matrix is written out element-wise; origins are taken
    relative to a reference point ``X0`` near the scene (the LSQ point of the cameras' optical axes)
    so that float32 keeps the sums' cancellation small. Returns ``X (M, 3)`` float64 world points
    (NaN where undetermined) and ``dist (M, K)`` float64 point-to-ray distances (NaN: ray not used).
    """
    from sightline.geometry import closest_point_to_rays

    M, K = pixels.shape[:2]
    chunk = chunk or TRIANGULATE_CHUNK
    poses = [_pose(c) for c in cameras]
    tables = [ray_table(m) for m, _, _, _ in poses]
    Rs = [R for _, R, _, _ in poses]
    Cs = np.array([C for _, _, _, C in poses])
    axes = np.array([R[2] for R in Rs])                       # optical axes in the world (Rᵀ e_z)
    try:
        X0 = np.asarray(closest_point_to_rays(Cs, axes)[0], float).reshape(3)
        if not np.isfinite(X0).all():
            raise ValueError
    except Exception:
        X0 = Cs.mean(0)
    Cr = Cs - X0                                              # (K, 3) origins relative to X0, float64
    X = np.full((M, 3), np.nan)
    dist = np.full((M, K), np.nan)
    for s0 in range(0, M, chunk):
        sl = slice(s0, min(M, s0 + chunk))
        n = sl.stop - sl.start
        dxs, dys, dzs, ws = [], [], [], []
        sw = np.zeros(n, dtype)
        A = [np.zeros(n, dtype) for _ in range(6)]            # a b c / d e / f of Σ w (I − ddᵀ)
        # b = Σ w (I − ddᵀ) C' cancels ~200 mm terms down to the ray's offset from X0: float64
        bx = np.zeros(n)
        by = np.zeros(n)
        bz = np.zeros(n)
        for k in range(K):
            nx, ny, inside = tables[k].normalized(pixels[sl, k, 0], pixels[sl, k, 1], dtype)
            R = Rs[k].astype(dtype)
            dx = R[0, 0] * nx + R[1, 0] * ny + R[2, 0]
            dy = R[0, 1] * nx + R[1, 1] * ny + R[2, 1]
            dz = R[0, 2] * nx + R[1, 2] * ny + R[2, 2]
            w = inside.astype(dtype)
            inv = w / np.sqrt(dx * dx + dy * dy + dz * dz)
            dx *= inv
            dy *= inv
            dz *= inv                                          # unit, or 0 for a missing ray
            sw += w
            A[0] -= dx * dx
            A[1] -= dx * dy
            A[2] -= dx * dz
            A[3] -= dy * dy
            A[4] -= dy * dz
            A[5] -= dz * dz
            cx, cy, cz = (np.float64(v) for v in Cr[k])
            dc = dx * cx + dy * cy + dz * cz                   # float64
            bx += w * cx - dx * dc
            by += w * cy - dy * dc
            bz += w * cz - dz * dc
            dxs.append(dx), dys.append(dy), dzs.append(dz), ws.append(inside)
        x, y, z, _ = _solve_sym3(A[0] + sw, A[1], A[2], A[3] + sw, A[4], A[5] + sw, bx, by, bz, sw >= 2, cond_max,
                              dtype)                               # X − X0
        for k in range(K):
            rx, ry, rz = x - Cr[k, 0], y - Cr[k, 1], z - Cr[k, 2]
            al = rx * dxs[k] + ry * dys[k] + rz * dzs[k]
            rx -= al * dxs[k]
            ry -= al * dys[k]
            rz -= al * dzs[k]
            dk = np.sqrt(rx * rx + ry * ry + rz * rz)
            dist[sl, k] = np.where(ws[k], dk, np.nan)
        X[sl, 0] = x
        X[sl, 1] = y
        X[sl, 2] = z
    X += X0
    return X, dist


def _bundle_cv(pixels, cameras, chunk: int | None = None, cond_max: float = 1e10):
    """Float64 :func:`_bundle_fast` in fewer passes (OpenCV fused kernels where they fuse).

    Per camera and chunk: one 32-byte gather of the bilinear coefficients (:attr:`RayTable.bilinear`),
    the rotation ``Rᵀ (x, y, 1)`` by three ``addWeighted``, no normalisation — the normal matrix
    uses ``s = 1/|d|² = 1/(x² + y² + 1)`` (rotations keep the norm): ``A = Σ w I − Σ s d dᵀ``,
    ``b = Σ w C' − Σ s d (d·C')``, the products accumulated by ``cv2.accumulateProduct``.
    Distances ``|r × d| √s`` (cross product: no cancellation). Same arithmetic (float64) as
    :func:`_bundle_fast`; results agree to float64 rounding.
    """
    import cv2

    from sightline.geometry import closest_point_to_rays

    M, K = pixels.shape[:2]
    chunk = chunk or CV_TRIANGULATE_CHUNK
    poses = [_pose(c) for c in cameras]
    tables = [ray_table(m) for m, _, _, _ in poses]
    coefs = [t.bilinear for t in tables]
    Rs = [R for _, R, _, _ in poses]
    Cs = np.array([C for _, _, _, C in poses])
    axes = np.array([R[2] for R in Rs])
    try:
        X0 = np.asarray(closest_point_to_rays(Cs, axes)[0], float).reshape(3)
        if not np.isfinite(X0).all():
            raise ValueError
    except Exception:
        X0 = Cs.mean(0)
    Cr = Cs - X0
    X = np.empty((M, 3))
    dist = np.empty((M, K))
    res = np.empty(M)
    cnt = np.empty(M, np.int64)
    f32 = np.float32
    for s0 in range(0, M, chunk):
        sl = slice(s0, min(M, s0 + chunk))
        n = sl.stop - sl.start
        S = [np.zeros((n, 1)) for _ in range(6)]               # Σ s d dᵀ: xx xy xz yy yz zz
        Bp = [np.zeros((n, 1)) for _ in range(3)]              # Σ s d (d·C')
        Wk = np.empty((K, n))                                  # ray used (1) or not (0)
        keep = []
        xs, ys = np.empty((n, 1)), np.empty((n, 1))
        fx, fy = np.empty((n, 1)), np.empty((n, 1))
        fx32, fy32 = np.empty((n, 1), f32), np.empty((n, 1), f32)
        t1, t2 = np.empty((n, 1), f32), np.empty((n, 1), f32)
        tmp = np.empty((n, 1))
        for k in range(K):
            T = tables[k]
            w_, h_ = T.width, T.height
            pxv = pixels[sl, k, 0:1]                           # (n, 1) strided views, no copy
            pyv = pixels[sl, k, 1:2]
            np.copyto(xs, pxv)                                 # contiguous (OpenCV is slow on strided rows)
            np.copyto(ys, pyv)
            ins = cv2.inRange(xs, 0, w_ - 1)                   # NaN: outside
            cv2.bitwise_and(ins, cv2.inRange(ys, 0, h_ - 1), dst=ins)
            cv2.bitwise_and(ins, 1, dst=ins)
            out = ~ins.view(bool)
            np.fmax(xs, 0.0, out=xs)                           # NaN → 0; clamped (outside rays get weight 0)
            np.fmin(xs, w_ - 1, out=xs)
            np.fmax(ys, 0.0, out=ys)
            np.fmin(ys, h_ - 1, out=ys)
            np.floor(xs, out=fx)
            np.floor(ys, out=fy)
            np.minimum(fx, w_ - 2, out=fx)
            np.minimum(fy, h_ - 2, out=fy)
            idx = cv2.addWeighted(fy, float(w_), fx, 1.0, 0.0).astype(np.intp).ravel()
            np.subtract(xs, fx, out=fx32, casting="same_kind")   # fractions in [0, 1]: float32 is plenty
            np.subtract(ys, fy, out=fy32, casting="same_kind")
            G = cv2.transpose(coefs[k].take(idx, axis=0)).reshape(8, n, 1)  # one 32-byte gather per ray
            nxy = []
            for j in (0, 4):
                # δ = fy (q + fx r) + fx p in float32 (|δ| ≲ 1e-3: ~1e-10 error), then a + δ in float64
                cv2.multiply(G[j + 3], fx32, dst=t1)
                cv2.add(t1, G[j + 2], dst=t1)
                cv2.multiply(t1, fy32, dst=t1)
                cv2.multiply(G[j + 1], fx32, dst=t2)
                cv2.add(t1, t2, dst=t1)
                nxy.append(cv2.add(G[j], t1, dtype=cv2.CV_64F))
            nx, ny = nxy
            R = Rs[k]
            dx = cv2.addWeighted(nx, R[0, 0], ny, R[1, 0], R[2, 0])
            dy = cv2.addWeighted(nx, R[0, 1], ny, R[1, 1], R[2, 1])
            dz = cv2.addWeighted(nx, R[0, 2], ny, R[1, 2], R[2, 2])
            sk = np.square(nx, out=nx)
            cv2.accumulateSquare(ny, sk)
            sk += 1.0
            cv2.divide(1.0, sk, dst=sk)                        # 1/|d|², rotations keep the norm
            wk = Wk[k].reshape(n, 1)
            np.copyto(wk, ins, casting="unsafe")
            sk *= wk                                           # 0 for a missing ray
            tx = cv2.multiply(dx, sk, dst=ny)
            ty = cv2.multiply(dy, sk)
            tz = cv2.multiply(dz, sk)
            cv2.accumulateProduct(tx, dx, S[0])
            cv2.accumulateProduct(tx, dy, S[1])
            cv2.accumulateProduct(tx, dz, S[2])
            cv2.accumulateProduct(ty, dy, S[3])
            cv2.accumulateProduct(ty, dz, S[4])
            cv2.accumulateProduct(tz, dz, S[5])
            cx, cy, cz = (float(c) for c in Cr[k])
            dc = cv2.addWeighted(dx, cx, dy, cy, 0.0)
            cv2.scaleAdd(dz, cz, dc, dst=dc)
            cv2.accumulateProduct(tx, dc, Bp[0])
            cv2.accumulateProduct(ty, dc, Bp[1])
            cv2.accumulateProduct(tz, dc, Bp[2])
            keep.append((dx, dy, dz, sk, out))
        sw = Wk.sum(0).reshape(n, 1)
        WC = (Cr.T @ Wk).reshape(3, n, 1)                      # Σ w C'

        a = sw - S[0]
        bb = -S[1]
        c = -S[2]
        d = sw - S[3]
        e_ = -S[4]
        f = sw - S[5]
        bx = WC[0] - Bp[0]
        by = WC[1] - Bp[1]
        bz = WC[2] - Bp[2]
        x, y, zz, ok = _solve_sym3(a, bb, c, d, e_, f, bx, by, bz, sw >= 2, cond_max, np.float64)   # X − X0
        rsum = np.zeros((n, 1))
        for k, (dx, dy, dz, sk, out) in enumerate(keep):
            rx = x - Cr[k, 0]
            ry = y - Cr[k, 1]
            rz = zz - Cr[k, 2]
            # |r × d|² = (ry dz − rz dy)² + (rz dx − rx dz)² + (rx dy − ry dx)²; no cancellation
            q = cv2.multiply(ry, dz)
            cv2.subtract(q, cv2.multiply(rz, dy, dst=tmp), dst=q)
            n2 = np.square(q, out=q)
            p2 = cv2.multiply(rz, dx, dst=rz)
            cv2.subtract(p2, cv2.multiply(rx, dz, dst=tmp), dst=p2)
            cv2.accumulateSquare(p2, n2)
            cv2.multiply(rx, dy, dst=rx)
            cv2.subtract(rx, cv2.multiply(ry, dx, dst=tmp), dst=rx)
            cv2.accumulateSquare(rx, n2)
            n2 *= sk
            np.sqrt(n2, out=n2)
            np.copyto(n2, 0.0, where=out)
            rsum += n2                                         # NaN where the bundle failed
            np.copyto(n2, np.nan, where=out)
            dist[sl, k] = n2[:, 0]
        cnt[sl] = sw[:, 0]
        res[sl] = np.where(ok[:, 0], rsum[:, 0] / np.maximum(sw[:, 0], 1), np.nan)
        X[sl, 0] = x[:, 0]
        X[sl, 1] = y[:, 0]
        X[sl, 2] = zz[:, 0]
    X += X0
    return X, dist, cnt, res


def triangulate(corr: Correspondences, cameras, *, projector=None, table: bool = True,
                projector_weight: float = 1.0, dtype=np.float64) -> PointCloud:
    """Triangulate every correspondence from its camera rays (and optionally the projector's ray).

    Parameters
    ----------
    corr : :class:`Correspondences` for these K cameras.
    cameras : K :class:`~sightline.models.PosedCamera`.
    projector : optional calibrated projector (:class:`~sightline.models.PosedCamera`): its ray through each
        cell center joins the bundle (paper §6).
    table : interpolate rays from a per-model :class:`RayTable` (fast) instead of exact unprojection.
    projector_weight : weight of the projector ray relative to a camera ray.
    dtype : arithmetic of the fast path (camera rays from tables, no projector): float64 (default) or
        float32 (the older numpy kernel, now slower than the float64 OpenCV kernel :func:`_bundle_cv`;
        median 37 nm, 99th percentile 0.14 µm, max 0.6 µm from float64 on the
        benchmark scan: float32 unit directions limit it, see docs/benchmarks_fringe.md).

    Returns
    -------
    :class:`PointCloud` (only the correspondences whose bundle is well conditioned).
    """
    if projector is None and table:
        pix = np.asarray(corr.pixels, float)
        K = len(cameras)
        if pix.ndim != 3 or pix.shape[1:] != (K, 2):
            raise ShapeError(f"pixels must be (M, {K}, 2) for {K} cameras, got {pix.shape}")
        if np.dtype(dtype) == np.float64 and FAST_BUNDLE:
            X, dist, cnt, res = _bundle_cv(pix, cameras)
            ok = np.isfinite(res)                              # NaN exactly where the bundle failed
        else:
            X, dist = _bundle_fast(pix, cameras, np.dtype(dtype).type)
            ok = np.isfinite(X).all(1)
            cnt = np.isfinite(dist).sum(1)
            res = np.nansum(dist, axis=1) / np.maximum(cnt, 1)
        if ok.all():
            return PointCloud(X, res, cnt, dist, np.array(corr.proj, float), False)   # a copy, as X[ok] would be
        return PointCloud(X[ok], res[ok], cnt[ok], dist[ok], corr.proj[ok], False)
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


__all__ = ["closest_points_to_rays", "RayTable", "ray_table", "camera_rays", "world_rays", "Correspondences", "correspondences",
           "PointCloud", "triangulate", "scan_cloud"]
