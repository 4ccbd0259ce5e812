"""Numpy reference kernels of the fringe pipeline: the oracles the production (OpenCV) kernels are
tested against (tests/test_fringe.py, tests/test_triangulate.py). Not production code: the only
production paths are :func:`sightline.measure.correspondences.correspondences` and
:func:`sightline.measure.triangulate.triangulate`.
"""

from __future__ import annotations

import numpy as np

from sightline.geometry.rays import closest_point_to_rays, solve_symmetric_3x3
from sightline.measure.correspondences import Correspondences
from sightline.measure.triangulate import PointCloud, _pose
from sightline.models.raytable import ray_table


# ====================================================================== correspondences, numpy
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


def correspondences_reference(maps, projector_size, *, cell: float = 1.0, min_cameras: int = 2,
                              min_pixels: int = 1, max_gradient: float = 8.0) -> Correspondences:
    """Numpy version of :func:`sightline.measure.correspondences.correspondences` (same arguments)."""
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
    pixels = np.full((M, K, 2), np.nan)
    counts = np.zeros((M, K), np.int32)
    proj = np.stack([(keep % ncx) * cell, (keep // ncx) * cell], -1).astype(float)
    for k, (n, sx, sy) in enumerate(sums):
        nk = n[keep]
        has = nk >= min_pixels
        pixels[has, k, 0] = sx[keep][has] / nk[has]
        pixels[has, k, 1] = sy[keep][has] / nk[has]
        counts[:, k] = np.where(has, nk, 0)
    return Correspondences(keep, proj, pixels, counts, float(cell))


# ====================================================================== bundle, numpy
def bundle_reference(pixels, cameras, dtype=np.float64, chunk: int | None = None, cond_max: float = 1e10):
    """Closed-form LSQ points of camera-ray bundles from cached ray tables, chunked, in ``dtype``.

    The adjugate of the symmetric 3 × 3 normal matrix is written out element-wise; origins are taken
    relative to a reference point ``X0`` near the scene (the LSQ point of the cameras' optical axes)
    so that float32 keeps the sums' cancellation small. Returns ``X (M, 3)`` float64 world points
    (NaN where undetermined) and ``dist (M, K)`` float64 point-to-ray distances (NaN: ray not used).
    """
    M, K = pixels.shape[:2]
    chunk = chunk or 1 << 15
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
        x, y, z, _ = solve_symmetric_3x3(A[0] + sw, A[1], A[2], A[3] + sw, A[4], A[5] + sw, bx, by, bz, sw >= 2, cond_max,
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


def triangulate_reference(corr: Correspondences, cameras, dtype=np.float64) -> PointCloud:
    """:func:`sightline.measure.triangulate.triangulate` (tables, no projector) by :func:`bundle_reference`."""
    X, dist = bundle_reference(np.asarray(corr.pixels, float), cameras, np.dtype(dtype).type)
    ok = np.isfinite(X).all(1)
    cnt = np.isfinite(dist).sum(1)
    res = np.nansum(dist, axis=1) / np.maximum(cnt, 1)
    return PointCloud(X[ok], res[ok], cnt[ok], dist[ok], corr.proj[ok], False)
