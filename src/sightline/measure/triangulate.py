"""Triangulation from ray bundles: the closed-form LSQ point of camera rays, point clouds.

Measurement principle (paper 003 §4, METHODS.md §4 "Measurement"): a correspondence is a projector
cell (a "related pixel region", :mod:`sightline.measure.correspondences`) seen by ≥ 2 cameras; each
camera contributes the ray through its sub-pixel location of that cell, ``r_i(l) = C_i + l d_i`` in
the world. The 3D point minimises the sum of squared distances to the rays, in closed form

    (Σ_i (I − d_i d_iᵀ)) X = Σ_i (I − d_i d_iᵀ) C_i,

and its residual — the mean distance of ``X`` to its rays — is the paper's accuracy measure.

Camera rays come from the models' cached ray tables (:mod:`sightline.models.raytable`); the batched
solver for general bundles is :func:`sightline.geometry.rays.closest_points_to_rays`; the production
kernel for camera bundles is the float64 OpenCV kernel :func:`_bundle_cv`. Cameras (and the
projector) are :class:`sightline.models.PosedCamera` objects (pose ``cam_from_world``).
:class:`Correspondences` and :func:`correspondences` are re-exported from
:mod:`sightline.measure.correspondences`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import DegenerateGeometryError, ShapeError, SightlineError
from sightline.geometry.arrays import (check_covariance_pair, check_instance, check_names, check_number, checked, has,
                                       real_array)
from sightline.geometry.rays import closest_point_to_rays, closest_points_to_rays
from sightline.measure.correspondences import Correspondences, _check_decodings, correspondences
from sightline.models import PosedCamera
from sightline.models.raytable import RayTable, camera_rays, ray_table

#: the argument checks of this module's entries (they only look: nothing is converted)
_CORR = has("pixels", "proj", what="Correspondences (sightline.measure.correspondences)")
_CLOUD = has("points", "distances", "uses_projector", what="PointCloud (sightline.measure.triangulate)")


def _check_cameras(x, name):
    # the devices' container; each device is checked where it is used (_pose)
    check_instance(x, name, (list, tuple), "list or tuple of PosedCamera")


def _check_decoding(x, name):
    # one camera's decoding (.column/.row, .u/.v) or a (u, v) pair of real maps (v may be None)
    if hasattr(x, "column") or hasattr(x, "u"):
        return
    check_instance(x, name, (list, tuple, np.ndarray), "decoding or (u, v) pair")
    if len(x) != 2:
        raise ShapeError(f"{name} must be a (u, v) pair of maps, got {len(x)} items")
    for k, m in enumerate(x):
        if m is not None and not (isinstance(m, np.ndarray) and m.dtype.kind in "biuf"):
            real_array(m, f"{name}[{k}]")


def _check_chunk(x, name):
    check_number(x, name, lo=1, integer=True)


# ====================================================================== rays of posed cameras
def _pose(cam):
    """``(model, R_cam_world, t_cam_world, center)`` of a :class:`~sightline.models.PosedCamera`."""
    if not isinstance(cam, PosedCamera):
        raise SightlineError(f"a posed camera must be a sightline.models.PosedCamera, got {type(cam).__name__}")
    p = cam.cam_from_world
    return cam.model, p.R, p.t, cam.center


@checked(cameras=_check_cameras, pixels="array")
def world_rays(cameras, pixels, *, table: bool = True):
    """World ray origins and directions for pixels per camera.

    Parameters
    ----------
    cameras : K :class:`~sightline.models.PosedCamera`.
    pixels : (M, K, 2) sub-pixel locations (NaN: camera does not see the point).
    table : rays from the models' cached ray tables (default) or exact ``unproject``.

    Returns
    -------
    origins : (K, 3) camera centers; directions : (M, K, 3) unit world directions (NaN where missing).

    Raises
    ------
    ShapeError : ``pixels`` not (M, K, 2).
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


# ====================================================================== bundle → cloud
@dataclass
class PointCloud:
    """Triangulated points with their ray residuals.

    Parameters
    ----------
    points : (M, 3) world points (mm).
    residual : (M,) mean distance of the point to its rays (mm).
    n_cameras : (M,) camera rays used (the projector ray, when used, is not counted).
    distances : (M, K[+1]) distance to each ray (NaN: not used); the last column the projector's.
    proj : (M, 2) projector coordinate of each point.
    uses_projector : whether the projector's ray joined the bundles.
    """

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
        """Mean of :attr:`residual` (mm; NaN for an empty cloud)."""
        return float(np.nanmean(self.residual)) if len(self) else float("nan")

    def _within(self, max_residual):
        # the points whose mean ray distance is at most max_residual (mm); all of them for None
        if max_residual is None:
            return self
        keep = self.residual <= max_residual
        return PointCloud(self.points[keep], self.residual[keep], self.n_cameras[keep], self.distances[keep],
                          self.proj[keep], self.uses_projector)


#: bundles per chunk of :func:`_bundle_cv` (16 k: ~10 % faster than 32 k here, 128 KiB float64 temporaries)
CV_TRIANGULATE_CHUNK = 1 << 14


def _bundle_cv(pixels, cameras, chunk: int | None = None, cond_max: float = 1e10):
    """Closed-form LSQ points of camera-ray bundles from cached ray tables, chunked, float64, OpenCV kernels.

    Origins are taken relative to a reference point ``X0`` near the scene (the LSQ point of the
    cameras' optical axes), so the sums' cancellation stays small. Per camera and chunk: one 32-byte gather of the bilinear coefficients (:attr:`RayTable.bilinear`),
    the rotation ``Rᵀ (x, y, 1)`` by three ``addWeighted``, no normalisation — the normal matrix
    uses ``s = 1/|d|² = 1/(x² + y² + 1)`` (rotations keep the norm): ``A = Σ w I − Σ s d dᵀ``,
    ``b = Σ w C' − Σ s d (d·C')``, the products accumulated by ``cv2.accumulateProduct``.
    Distances ``|r × d| √s`` (cross product: no cancellation). The element-wise numpy kernel the
    tests compare against (tests/fringe_reference.py) agrees to float64 rounding.

    Returns ``X (M, 3)`` world points, ``dist (M, K)`` point-to-ray distances (NaN: ray not used),
    ``cnt (M,)`` rays used and ``res (M,)`` mean distance (NaN exactly where the bundle failed).
    """
    import cv2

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
        # the chunk's pixels as 2K contiguous rows (x, y of each camera): one transpose of its (n, 2K) rows
        # instead of 2K strided copies (OpenCV is slow on strided rows)
        Pt = cv2.transpose(np.ascontiguousarray(pixels[sl]).reshape(n, 2 * K))
        fx, fy = np.empty((n, 1)), np.empty((n, 1))
        fx32, fy32 = np.empty((n, 1), f32), np.empty((n, 1), f32)
        t1, t2 = np.empty((n, 1), f32), np.empty((n, 1), f32)
        tmp = np.empty((n, 1))
        for k in range(K):
            T = tables[k]
            w_, h_ = T.width, T.height
            xs = Pt[2 * k].reshape(n, 1)
            ys = Pt[2 * k + 1].reshape(n, 1)
            ins = cv2.inRange(xs, 0, w_ - 1)                   # NaN: outside
            cv2.bitwise_and(ins, cv2.inRange(ys, 0, h_ - 1), dst=ins)
            cv2.bitwise_and(ins, 1, dst=ins)
            out = ~ins.view(bool)
            np.copyto(xs, 0.0, where=out)                      # NaN or outside → pixel (0, 0), with weight 0: its
            np.copyto(ys, 0.0, where=out)                      # ray adds exact zeros (s·0) to every sum
            np.floor(xs, out=fx)
            np.floor(ys, out=fy)
            np.minimum(fx, w_ - 2, out=fx)
            np.minimum(fy, h_ - 2, out=fy)
            idx = cv2.addWeighted(fy, float(w_), fx, 1.0, 0.0).astype(np.intp).ravel()
            cv2.subtract(xs, fx, dst=fx32, dtype=cv2.CV_32F)     # fractions in [0, 1]: float32 is plenty
            cv2.subtract(ys, fy, dst=fy32, dtype=cv2.CV_32F)     # (the difference in float64, then rounded)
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

        x, y, zz, ok = _solve_normal(S, sw, WC, Bp, cond_max)  # X − X0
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
            np.sqrt(n2, out=n2)                                # 0 for a missing ray (s = 0) of a solved bundle
            rsum += n2                                         # NaN where the bundle failed
            np.copyto(n2, np.nan, where=out)
            dist[sl, k] = n2[:, 0]
        cnt[sl] = sw[:, 0]
        res[sl] = np.where(ok[:, 0], rsum[:, 0] / np.maximum(sw[:, 0], 1), np.nan)
        for j, v in enumerate((x, y, zz)):
            np.add(v[:, 0], X0[j], out=X[sl, j])              # the world point: one pass less than X += X0
    return X, dist, cnt, res


def _solve_normal(S, sw, WC, Bp, cond_max):
    """The bundles' points ``X − X0`` from :func:`_bundle_cv`'s sums: ``A = sw I − S``, ``b = Σ w C' − Bp``.

    The arithmetic of :func:`~sightline.geometry.rays.solve_symmetric_3x3` operation for operation
    (the same numbers bit for bit), written into a few reused buffers: the off-diagonal entries
    ``−S`` are never formed (``(−p) q = −(p q)`` and ``x − (−y) = x + y`` exactly in IEEE
    arithmetic), and no temporary is allocated per operation.

    Parameters
    ----------
    S : the six (n, 1) sums ``Σ s d dᵀ`` (xx xy xz yy yz zz).
    sw : (n, 1) rays used per bundle.
    WC : (3, n, 1) ``Σ w C'``.
    Bp : the three (n, 1) sums ``Σ s d (d·C')``.
    cond_max : the conditioning bound of ``solve_symmetric_3x3``.

    Returns
    -------
    x, y, z : (n, 1) solution components (NaN where not solved); ok : (n, 1) bool, solved.
    """
    S0, S1, S2, S3, S4, S5 = S
    mul, add, sub = np.multiply, np.add, np.subtract
    a, d, f = sw - S0, sw - S3, sw - S5
    t = np.empty_like(sw)

    def cof(p, q, op, r, s):
        # p q ± r s in a new array, the second product through t
        o = mul(p, q)
        op(o, mul(r, s, out=t), out=o)
        return o

    c00 = cof(d, f, sub, S4, S4)                               # d f − e e
    c01 = cof(S2, S4, add, S1, f)                              # c e − b f
    c02 = cof(S1, S4, add, S2, d)                              # b e − c d
    c11 = cof(a, f, sub, S2, S2)                               # a f − c c
    c12 = cof(S1, S2, add, a, S4)                              # b c − a e
    c22 = cof(a, d, sub, S1, S1)                               # a d − b b
    det = mul(a, c00)
    sub(det, mul(S1, c01, out=t), out=det)                     # a c00 + b c01 + c c02
    sub(det, mul(S2, c02, out=t), out=det)
    tr = add(a, d, out=a)                                      # a, d, f are not needed any more
    add(tr, f, out=tr)
    thr = mul(tr, tr, out=d)
    mul(thr, tr, out=thr)
    np.divide(thr, np.float64(27 * cond_max), out=thr)
    ok = det > thr
    ok &= sw >= 2
    idet = np.divide(1.0, det, out=det, where=ok)
    np.copyto(idet, np.nan, where=~ok)
    bx = sub(WC[0], Bp[0], out=f)
    by = sub(WC[1], Bp[1], out=tr)
    bz = sub(WC[2], Bp[2], out=thr)
    out = []
    for r0, r1, r2 in ((c00, c01, c02), (c01, c11, c12), (c02, c12, c22)):
        o = mul(r0, bx)
        add(o, mul(r1, by, out=t), out=o)
        add(o, mul(r2, bz, out=t), out=o)
        o *= idet
        out.append(o)
    return out[0], out[1], out[2], ok


@checked(corr=_CORR, cameras=_check_cameras, projector_weight="number")
def triangulate(corr: Correspondences, cameras, *, projector=None, table: bool = True,
                projector_weight: float = 1.0) -> PointCloud:
    """Triangulate every correspondence from its camera rays (and optionally the projector's ray).

    Parameters
    ----------
    corr : :class:`Correspondences` for these K cameras.
    cameras : K :class:`~sightline.models.PosedCamera`.
    projector : optional calibrated projector (:class:`~sightline.models.PosedCamera`): its ray through each
        cell center joins the bundle (paper §6).
    table : interpolate rays from a per-model :class:`RayTable` (fast) instead of exact unprojection.
    projector_weight : weight of the projector ray relative to a camera ray.

    With camera rays from tables and no projector, the bundles go through the float64 OpenCV kernel
    :func:`_bundle_cv`; otherwise through :func:`closest_points_to_rays` on world rays.

    Returns
    -------
    :class:`PointCloud` (only the correspondences whose bundle is well conditioned).

    Raises
    ------
    ShapeError : pixels of the correspondences not (M, K, 2) for K cameras.
    """
    if projector is None and table:
        pix = np.asarray(corr.pixels, float)
        K = len(cameras)
        if pix.ndim != 3 or pix.shape[1:] != (K, 2):
            raise ShapeError(f"pixels must be (M, {K}, 2) for {K} cameras, got {pix.shape}")
        X, dist, cnt, res = _bundle_cv(pix, cameras)
        ok = np.isfinite(res)                                  # NaN exactly where the bundle failed
        # the kernel's own outputs (and a copy of proj) lose their failed rows in place
        X, res, cnt, dist, proj = _drop_rows(~ok, X, res, cnt, dist, np.array(corr.proj, float))
        return PointCloud(X, res, cnt, dist, proj, False)
    pixels = np.asarray(corr.pixels, float)
    proj = np.asarray(corr.proj, float)
    K = len(cameras)
    if pixels.ndim != 3 or pixels.shape[1:] != (K, 2):
        raise ShapeError(f"pixels must be (M, {K}, 2) for {K} cameras, got {pixels.shape}")
    M = len(pixels)
    X = np.empty((M, 3))
    dist = np.empty((M, K + (projector is not None)))
    ncam = np.empty(M, np.int64)
    for s0 in range(0, max(M, 1), TRIANGULATE_CHUNK):     # row blocks: bounded temporaries, the same numbers
        sl = slice(s0, min(M, s0 + TRIANGULATE_CHUNK))
        X[sl], dist[sl], ncam[sl] = _bundle_rays(pixels[sl], proj[sl], cameras, projector, table, projector_weight)
    ok = np.isfinite(X).all(1)
    cnt = np.isfinite(dist).sum(1)
    res = np.where(cnt > 0, np.nansum(dist, axis=1) / np.maximum(cnt, 1), np.nan)
    return PointCloud(X[ok], res[ok], ncam[ok], dist[ok], corr.proj[ok], projector is not None)


def _drop_rows(bad, *arrays):
    """``a[~bad]`` of each array (rows), by moving the segments between the bad rows forward in place.

    The result is a leading slice of each (modified) array. For a few bad rows among many this is a
    few memory moves instead of a boolean gather into new arrays, whose first touch (page faults)
    alone cost more; for many bad rows, the gather."""
    idx = np.flatnonzero(bad)
    if len(idx) > 4096:
        return [a[~bad] for a in arrays]
    out = []
    for a in arrays:
        w = prev = 0
        for b in idx.tolist():
            if b > prev:
                a[w:w + b - prev] = a[prev:b]
                w += b - prev
            prev = b + 1
        a[w:w + len(a) - prev] = a[prev:]
        out.append(a[:len(a) - len(idx)])
    return out


#: correspondences per block of :func:`triangulate`'s general path (world rays + :func:`closest_points_to_rays`)
TRIANGULATE_CHUNK = 1 << 16


def _bundle_rays(pixels, proj, cameras, projector, table, projector_weight):
    """One row block of :func:`triangulate`'s general path: ``X (n, 3)``, ``dist (n, K[+1])`` and the camera
    rays used ``(n,)``, from world rays (and the projector's ray through each cell center)."""
    Cs, D = world_rays(cameras, pixels, table=table)
    origins = np.broadcast_to(Cs, D.shape)
    w = None
    if projector is not None:
        model, R, _, Cp = _pose(projector)
        dp = model.unproject(proj) @ R
        D = np.concatenate([D, dp[:, None, :]], axis=1)
        origins = np.concatenate([origins, np.broadcast_to(Cp, (len(D), 1, 3))], axis=1)
        w = np.ones(D.shape[:2])
        w[:, -1] = projector_weight
    X, dist, _ = closest_points_to_rays(origins, D, w)
    return X, dist, np.isfinite(D[:, :len(cameras), 0]).sum(1)


@checked(maps=_check_decodings, cameras=_check_cameras, projector_size="vec2", cell="number", min_cameras="count",
         max_residual="nonnegative?")
def scan_cloud(maps, cameras, projector_size, *, cell: float = 1.0, min_cameras: int = 2, projector=None,
               max_residual: float | None = None) -> tuple[PointCloud, Correspondences]:
    """Decoded maps of K cameras → correspondences → point cloud (optionally residual-filtered).

    Parameters
    ----------
    maps : K decodings (see :func:`sightline.measure.correspondences.correspondences`).
    cameras : K :class:`~sightline.models.PosedCamera`.
    projector_size : (width, height) of the projector (px).
    cell, min_cameras : see :func:`~sightline.measure.correspondences.correspondences`.
    projector : optional calibrated projector (:class:`~sightline.models.PosedCamera`) whose ray joins
        each bundle.
    max_residual : keep points whose mean ray distance is at most this (mm).

    Returns
    -------
    cloud : :class:`PointCloud`.
    correspondences : the :class:`~sightline.measure.correspondences.Correspondences` triangulated.

    Raises
    ------
    SightlineError : a different number of maps and cameras.
    DegenerateGeometryError : no projector cell is seen by ``min_cameras`` cameras.
    """
    if len(maps) != len(cameras):
        raise SightlineError(f"{len(maps)} decoded maps for {len(cameras)} cameras")
    corr = correspondences(maps, projector_size, cell=cell, min_cameras=min_cameras)
    if len(corr) == 0:
        raise DegenerateGeometryError("no projector cell is seen by at least "
                                      f"{min_cameras} cameras: nothing to triangulate")
    cloud = triangulate(corr, cameras, projector=projector)
    return cloud._within(max_residual), corr


# ====================================================================== one camera + projector
def _uv(m):
    """``(u, v)`` maps of a decoding: ``.u/.v`` (fringe), ``.column/.row`` (Gray code) or a pair."""
    if hasattr(m, "column"):
        return np.asarray(m.column, float), np.asarray(m.row, float)
    if hasattr(m, "u"):
        return np.asarray(m.u, float), np.asarray(m.v, float)
    u, v = m
    return np.asarray(u, float), (None if v is None else np.asarray(v, float))


def column_surface_points(camera, projector, pixels, columns, *, iterations: int = 6):
    """Camera rays ∩ the projector's column surfaces: the point of each ray that the projector sees at its column.

    With only columns coded, a decoded column ``c`` says the point lies on the surface of projector
    rays of column ``c`` (a plane through the projector's center for an undistorted projector). The
    start is the ray's intersection with the plane through the projector center and the rays of
    ``(c, 0)`` and ``(c, H − 1)``; then secant steps on the ray's parameter ``l`` solve
    ``u_proj(C + l d) = c`` exactly, distortion included.

    Parameters
    ----------
    camera, projector : :class:`~sightline.models.PosedCamera` (same world).
    pixels : (M, 2) camera pixels.
    columns : (M,) projector columns (px).
    iterations : secant steps.

    Returns
    -------
    (M, 3) world points (NaN where the ray misses the surface: parallel, or behind a device).
    """
    model, R, _, C = _pose(camera)
    pm, Rp, _, Cp = _pose(projector)
    pixels = np.asarray(pixels, float).reshape(-1, 2)
    columns = np.asarray(columns, float).reshape(-1)
    d = model.unproject(pixels) @ R
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = float(pm.image_size[1])
    uc, back = np.unique(columns, return_inverse=True)           # a few distinct columns (integer codes): each once
    top = pm.unproject(np.stack([uc, np.zeros_like(uc)], 1)) @ Rp
    bot = pm.unproject(np.stack([uc, np.full_like(uc, h - 1)], 1)) @ Rp
    n = np.cross(top, bot)[back.reshape(-1)]
    with np.errstate(invalid="ignore", divide="ignore"):
        l0 = (n @ (Cp - C)) / (n * d).sum(1)

        def f(lam):
            return projector.project(C + lam[:, None] * d)[:, 0] - columns

        l1 = l0 * 1.001 + 1e-6
        f0, f1 = f(l0), f(l1)
        for _ in range(iterations):
            den = f1 - f0
            step = np.where(den != 0, f1 * (l1 - l0) / den, 0.0)
            l0, f0 = l1, f1
            l1 = l1 - step
            f1 = f(l1)
    bad = ~np.isfinite(l1) | (l1 <= 0) | ~(np.abs(f1) < 1e-3)
    X = C + l1[:, None] * d
    X[bad] = np.nan
    return X


@checked(maps=_check_decoding, camera=PosedCamera, projector=PosedCamera, max_residual="nonnegative?",
         min_pixels="count")
def procam_cloud(maps, camera, projector, *, columns_only: bool | None = None, max_residual: float | None = None,
                 min_pixels: int = 1) -> tuple[PointCloud, Correspondences]:
    """One camera + a calibrated projector: the decoded maps → a point cloud.

    With columns and rows decoded, every projector pixel seen by the camera is a correspondence:
    for integer codes (Gray code, one code per projector pixel) at the centroid of the camera pixels
    carrying it (:func:`~sightline.measure.correspondences.cell_centroids`), for sub-pixel maps
    (phase shifting) at the related-pixel-region location of
    :func:`~sightline.measure.correspondences.correspondences`; the camera's ray and the projector's
    ray through the pixel's center are intersected in the least-squares sense (:func:`triangulate`;
    the residual is the mean distance to the two rays, half their gap). With only columns
    (``columns_only``, or a row map with nothing decoded) every decoded camera pixel's ray meets its
    column's surface (:func:`column_surface_points`): an exact intersection, residual 0.

    Parameters
    ----------
    maps : the camera's decoding (:class:`sightline.detect.graycode.GrayCodeMaps`,
        :class:`sightline.detect.fringe.FringeDecoding` or a ``(u, v)`` pair; ``v`` may be None).
    camera, projector : :class:`~sightline.models.PosedCamera` in one world frame.
    columns_only : use the columns only (default: when no row is decoded).
    max_residual : keep points whose mean ray distance is at most this (world units).
    min_pixels : a projector pixel needs this many camera pixels (two-ray mode).

    Returns
    -------
    cloud : :class:`PointCloud` (``n_cameras`` 1, ``uses_projector`` True).
    correspondences : the one-camera :class:`Correspondences` (column mode: every decoded pixel,
        ``proj`` (column, NaN)).

    Raises
    ------
    DegenerateGeometryError : nothing decoded.
    """
    from sightline.measure.correspondences import cell_centroids

    u, v = _uv(maps)
    if columns_only is None:
        columns_only = v is None or not np.isfinite(v).any()
    psize = tuple(int(s) for s in projector.model.image_size)
    if columns_only:
        ys, xs = np.nonzero(np.isfinite(u))
        if not len(xs):
            raise DegenerateGeometryError("no camera pixel has a decoded projector column: nothing to triangulate")
        pix = np.stack([xs, ys], 1).astype(float)
        X = column_surface_points(camera, projector, pix, u[ys, xs])
        ok = np.isfinite(X).all(1)
        M = int(ok.sum())
        proj = np.stack([u[ys, xs], np.full(len(xs), np.nan)], 1)
        corr = Correspondences(ys * u.shape[1] + xs, proj, pix[:, None, :], np.ones((len(xs), 1), np.int32), 1.0)
        corr = corr.subset(ok)
        cloud = PointCloud(X[ok], np.zeros(M), np.ones(M, np.int64), np.zeros((M, 2)), proj[ok], True)
    else:
        finite = np.isfinite(u) & np.isfinite(v)
        with np.errstate(invalid="ignore"):
            integer = bool(finite.any()) and bool(np.all(u[finite] == np.rint(u[finite]))
                                                  and np.all(v[finite] == np.rint(v[finite])))
        if integer:
            corr = cell_centroids(u, v, psize, min_pixels=min_pixels)
        else:
            corr = correspondences([(u, v)], psize, min_cameras=1, min_pixels=min_pixels)
        if len(corr) == 0:
            raise DegenerateGeometryError("no projector pixel is seen by the camera: nothing to triangulate")
        cloud = triangulate(corr, [camera], projector=projector)
        if len(cloud) != len(corr):                            # triangulate drops ill-conditioned bundles
            key = corr.proj[:, 1] * 1e7 + corr.proj[:, 0]
            corr = corr.subset(np.isin(key, cloud.proj[:, 1] * 1e7 + cloud.proj[:, 0]))
    return cloud._within(max_residual), corr


@checked(points="points3")
def fit_plane(points):
    """Least-squares plane of a point set (total least squares, SVD).

    Parameters
    ----------
    points : (N, 3), N ≥ 3.

    Returns
    -------
    normal : (3,) unit normal; offset : float, the plane is ``normal · X = offset``;
    distances : (N,) signed distances of the points to it; rms : their rms.

    Raises
    ------
    DegenerateGeometryError : fewer than 3 finite points.
    """
    P = np.asarray(points, float).reshape(-1, 3)
    P = P[np.isfinite(P).all(1)]
    if len(P) < 3:
        raise DegenerateGeometryError(f"a plane needs at least 3 points, got {len(P)}")
    c = P.mean(0)
    _, _, Vt = np.linalg.svd(P - c, full_matrices=False)
    nrm = Vt[2]
    dist = (P - c) @ nrm
    return nrm, float(nrm @ c), dist, float(np.sqrt(np.mean(dist ** 2)))


# ====================================================================== point uncertainty
def _focal(model) -> float:
    K = np.asarray(model.K, float)
    return float(np.sqrt(abs(K[0, 0] * K[1, 1])))


@checked(points="points3", centers="points3", directions="points3", lateral_std="array", weights="array?")
def point_covariance(points, centers, directions, lateral_std, weights=None):
    """First-order covariance of least-squares ray intersections from each ray's lateral std at the point.

    The point of rays ``C_i + l d_i`` (unit ``d_i``, weights ``w_i``) solves ``M X = Σ w_i A_i C_i`` with
    ``A_i = I − d_i d_iᵀ`` and ``M = Σ w_i A_i``. A ray displaced at the point by ``e_i ⊥ d_i`` (a pixel
    error ``δ`` moves camera ray ``i`` by ``δ z_i / f_i`` there: depth ``z_i``, focal length ``f_i``; a
    rotation about the center moves ``C_i + l d_i`` near ``X`` by the same amount) moves the point by
    ``δX = M⁻¹ Σ w_i A_i e_i``, so with independent isotropic ``e_i`` of std ``s_i``
    (``Cov e_i = s_i² A_i``, ``A_i³ = A_i``)

        Cov X = M⁻¹ (Σ w_i² s_i² A_i) M⁻¹,

    which for ``w_i = 1/s_i²`` is ``(Σ A_i / s_i²)⁻¹``.

    Parameters
    ----------
    points : (M, 3) the intersections (used only for the count; the formula is evaluated at the rays).
    centers : (K, 3) or (M, K, 3) ray origins.
    directions : (M, K, 3) ray directions (NaN: ray not used).
    lateral_std : (M, K) each ray's lateral std at its point (world units).
    weights : (M, K) the weights the intersection used (default 1).

    Returns
    -------
    (M, 3, 3) covariances (NaN where fewer than 2 rays or singular).
    """
    D = np.asarray(directions, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        D = D / np.linalg.norm(D, axis=-1, keepdims=True)
    fin = np.isfinite(D).all(-1)
    w = fin.astype(float) if weights is None else np.where(fin, np.asarray(weights, float), 0.0)
    s = np.where(fin, np.asarray(lateral_std, float), 0.0)
    D0 = np.where(fin[..., None], D, 0.0)
    A = np.eye(3) - D0[..., :, None] * D0[..., None, :]                       # (M, K, 3, 3)
    M = np.einsum("mk,mkij->mij", w, A)
    S = np.einsum("mk,mkij->mij", (w * s) ** 2, A)
    ok = (fin.sum(1) >= 2) & np.isfinite(M).all((1, 2))
    out = np.full(M.shape, np.nan)
    if ok.any():
        Mi = np.linalg.inv(M[ok])
        out[ok] = Mi @ S[ok] @ Mi
    return out


@checked(cloud=_CLOUD, cameras=_check_cameras, pixel_std="array", projector_std="nonnegative",
         calibration=check_covariance_pair)
def cloud_sigma(cloud: PointCloud, cameras, pixel_std, *, projector=None, projector_std: float = 0.0,
                calibration=None):
    """Each point's std (world units): ``sqrt(trace Cov X)`` from pixel noise (and the calibration's covariance).

    ``Cov X`` is :func:`point_covariance` of the pixel noise plus, with ``calibration``,
    :func:`calibration_point_covariance` of the calibration's parameters (independent of the scan's
    pixel noise).

    Parameters
    ----------
    cloud : a :class:`PointCloud` of :func:`triangulate` (its ``distances`` say which rays were used).
    cameras : the K :class:`~sightline.models.PosedCamera` it was triangulated from.
    pixel_std : std of a camera correspondence location, px (scalar or (K,)).
    projector : the projector, when its ray joined the bundles (``cloud.uses_projector``).
    projector_std : std of the projector coordinate, projector px (0: the cell center is exact).
    calibration : optional ``(names, covariance)`` of the devices' parameters (e.g.
        :func:`sightline.io.rig_file.read_scan_covariance`); parameters of devices not in the bundle are
        ignored.

    Returns
    -------
    sigma : (M,) ``sqrt(trace Cov X)``; cov : (M, 3, 3).

    Raises
    ------
    ShapeError : ``pixel_std`` neither a scalar nor (K,).
    """
    if np.ndim(pixel_std) and np.shape(pixel_std) not in ((len(cameras),), (1,)):
        raise ShapeError(f"pixel_std must be a scalar or ({len(cameras)},) for {len(cameras)} cameras, "
                         f"got shape {np.shape(pixel_std)}")
    devs = list(cameras) + ([projector] if cloud.uses_projector and projector is not None else [])
    stds = list(np.broadcast_to(np.asarray(pixel_std, float), (len(cameras),)))
    if len(devs) > len(cameras):
        stds.append(float(projector_std))
    X, Cs, D, lat = _ray_geometry(cloud, devs, stds)
    cov = point_covariance(X, Cs, D, lat)
    if calibration is not None:
        cov = cov + calibration_point_covariance(cloud, devs, *calibration)
    return np.sqrt(np.trace(cov, axis1=1, axis2=2)), cov


#: order of a device pose's components in a calibration covariance (``<device>.pose.<component>``)
POSE_COMPONENTS = ("rx", "ry", "rz", "tx", "ty", "tz")


def _named_parameters(device_name: str, model, names):
    """Where a device's parameters stand in a calibration's parameter list.

    Parameters
    ----------
    device_name : str
        The device's name, the prefix of its entries (``"<device>.<parameter>"``, ``"<device>.pose.<component>"``).
    model : CameraModel
        The device's model (its ``param_names``).
    names : sequence of str
        The calibration's parameter names.

    Returns
    -------
    intr, pose : list of int
        Positions among the model's parameters and among :data:`POSE_COMPONENTS` of the intrinsics
        and pose components that ``names`` names.
    columns : ndarray of int
        Their positions in ``names``, intrinsics first.
    """
    index = {n: i for i, n in enumerate(names)}
    keys = [f"{device_name}.{p}" for p in model.param_names] + [f"{device_name}.pose.{c}" for c in POSE_COMPONENTS]
    named = [k in index for k in keys]
    n = len(model.param_names)
    intr = [j for j in range(n) if named[j]]
    pose = [j for j in range(len(POSE_COMPONENTS)) if named[n + j]]
    return intr, pose, np.array([index[k] for k, ok in zip(keys, named) if ok], int)


def ray_displacement_jacobian(device, points, names):
    """How a device's parameters move its ray through a fixed pixel, at a point: ``e = G δθ`` (world frame).

    The pixel ``q = π(R X + t; θ)`` of the point ``X`` is held fixed; a change ``δθ`` of the intrinsics
    or of the pose ``cam_from_world`` (rotation vector and translation, as the calibration solves them)
    moves the ray of ``q`` so that it passes through ``X + e`` with ``J_X e = −J_θ δθ`` (first order),
    ``J_X`` the (2, 3) Jacobian of the pixel w.r.t. the world point. The displacement across the ray is
    ``e = −J_X⁺ J_θ δθ`` (``J_X⁺ = J_Xᵀ (J_X J_Xᵀ)⁻¹``: its range is orthogonal to the ray).

    Parameters
    ----------
    device : :class:`~sightline.models.PosedCamera` (its ``name`` prefixes the parameter names).
    points : (M, 3) world points on the device's rays.
    names : the parameter names of a calibration covariance, ``"<device>.<parameter>"`` (intrinsics,
        the model's ``param_names``) and ``"<device>.pose.<rx|ry|rz|tx|ty|tz>"`` (``cam_from_world``).

    Returns
    -------
    G : (M, 3, q) ray displacement per unit parameter change (world units per parameter unit).
    columns : (q,) int, the positions in ``names`` of the device's parameters found there (q may be 0).
    """
    model, R, t, _ = _pose(device)
    intr, pose, cols = _named_parameters(device.name, model, names)
    X = np.asarray(points, float).reshape(-1, 3)
    if not len(cols):
        return np.zeros((len(X), 3, 0)), cols
    rvec = device.cam_from_world.rvec
    _, J = model.project(X, rvec, t, jacobians=True)
    JX = J.points                                                              # (M, 2, 3), w.r.t. the world point
    Jt = np.concatenate([J.intrinsics[:, :, intr], J.pose[:, :, pose]], axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        N = JX @ np.swapaxes(JX, 1, 2)                                         # (M, 2, 2)
        det = N[:, 0, 0] * N[:, 1, 1] - N[:, 0, 1] * N[:, 1, 0]
        Ni = np.stack([np.stack([N[:, 1, 1], -N[:, 0, 1]], -1), np.stack([-N[:, 1, 0], N[:, 0, 0]], -1)], 1)
        Ni = Ni / det[:, None, None]
        G = -(np.swapaxes(JX, 1, 2) @ (Ni @ Jt))
    return G, cols


@checked(cloud=_CLOUD, devices=_check_cameras, names=check_names, covariance="array", weights="array?",
         chunk=_check_chunk)
def calibration_point_covariance(cloud: PointCloud, devices, names, covariance, *, weights=None,
                                 chunk: int = 1 << 15):
    """First-order covariance of each triangulated point from the calibration's parameter covariance.

    Each device ``i`` of the bundle moves its ray at the point by ``e_i = G_i δθ``
    (:func:`ray_displacement_jacobian`); the least-squares point of the rays moves by
    ``δX = M⁻¹ Σ_i w_i A_i e_i = J δθ`` (``A_i = I − d_i d_iᵀ``, ``M = Σ_i w_i A_i``; exact to first
    order for rays that meet, the residual-ray term is of the order of the pixel noise times
    ``δθ``), so ``Cov X = J Σ_θ Jᵀ`` with the calibration's covariance ``Σ_θ`` of every device's
    intrinsics and poses (jointly: the parameters are correlated). The calibration's errors are common
    to every point of a scan: this is each point's marginal covariance, the points' errors are not
    independent.

    Parameters
    ----------
    cloud : a :class:`PointCloud` (its ``distances`` say which device's ray each point used).
    devices : the :class:`~sightline.models.PosedCamera` of the bundle, in the cloud's ray order (the
        cameras, then the projector when ``cloud.uses_projector``); poses in the covariance's world
        frame.
    names : (P,) parameter names of ``covariance`` (see :func:`ray_displacement_jacobian`); parameters
        not named (held fixed) contribute nothing.
    covariance : (P, P) their covariance.
    weights : (M, K) the ray weights the intersection used (default 1).
    chunk : points per batch (memory ``chunk × 3 × P`` floats).

    Returns
    -------
    (M, 3, 3) covariances (NaN where the point's rays do not determine it).

    Raises
    ------
    ShapeError : ``covariance`` is not (P, P) for the P names.
    """
    names = tuple(str(n) for n in names)
    C = np.asarray(covariance, float)
    if C.shape != (len(names), len(names)):
        raise ShapeError(f"covariance must be ({len(names)}, {len(names)}) for {len(names)} names, got {C.shape}")
    X = np.asarray(cloud.points, float).reshape(-1, 3)
    K = len(devices)
    used = np.isfinite(np.asarray(cloud.distances, float)[:, :K])
    w = used.astype(float) if weights is None else np.where(used, np.asarray(weights, float), 0.0)
    Cs = np.array([_pose(c)[3] for c in devices])
    out = np.full((len(X), 3, 3), np.nan)
    for s0 in range(0, len(X), chunk):
        sl = slice(s0, min(len(X), s0 + chunk))
        Xs = X[sl]
        with np.errstate(invalid="ignore", divide="ignore"):
            D = Xs[:, None, :] - Cs[None]
            D /= np.linalg.norm(D, axis=-1, keepdims=True)
        ws = w[sl]
        D0 = np.where(ws[..., None] > 0, D, 0.0)
        Mm = np.einsum("mk,mkij->mij", ws, np.eye(3) - D0[..., :, None] * D0[..., None, :])
        Jt = np.zeros((len(Xs), 3, len(names)))
        for k, dev in enumerate(devices):
            G, cols = ray_displacement_jacobian(dev, Xs, names)
            if len(cols):
                Jt[:, :, cols] += ws[:, k, None, None] * np.nan_to_num(G)
        ok = (used[sl].sum(1) >= 2) & np.isfinite(Mm).all((1, 2)) & (np.abs(np.linalg.det(Mm)) > 1e-12)
        if ok.any():
            J = np.linalg.solve(Mm[ok], Jt[ok])
            cov = J @ C @ np.swapaxes(J, 1, 2)
            out[np.flatnonzero(ok) + s0] = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return out


@checked(camera=PosedCamera, projector=PosedCamera, pixels="rows2", points="rows3", column_std="array",
         chunk=_check_chunk)
def column_surface_covariance(camera, projector, pixels, points, column_std, names=None, covariance=None, *,
                              chunk: int = 1 << 15):
    """First-order covariance of camera ray ∩ projector column surface points (:func:`column_surface_points`).

    The point ``X = C + l d`` lies on the camera ray of the pixel ``q`` and satisfies ``u_p(X) = c``
    (the projector's column coordinate of the decoded column ``c``). A change ``δθ_c`` of the camera's
    parameters moves its ray at ``X`` by ``e = G δθ_c`` (:func:`ray_displacement_jacobian`, ``q``
    held); the point then slides along the ray back onto the surface. With ``a = ∂u_p/∂X`` and
    ``J_p = ∂u_p/∂θ_p`` (the column row of the projector's projection Jacobians)

        δX = (I − d aᵀ / (a · d)) e + d (δc − J_p δθ_p) / (a · d),

    exact to first order (the surface is implicit: no approximation of its shape). The camera pixel is
    the decoded pixel's center (exact); the column's noise ``δc`` (std ``column_std``, projector px)
    moves the point along the camera ray, ``Cov = column_std² d dᵀ / (a · d)²``.

    Parameters
    ----------
    camera, projector : :class:`~sightline.models.PosedCamera` (one world frame).
    pixels : (M, 2) camera pixels (unused by the formula beyond the ray direction at the point: the
        direction is taken from the camera center to ``points``; kept for the caller's bookkeeping).
    points : (M, 3) the intersections (NaN rows stay NaN).
    column_std : std of the decoded column, projector px (scalar or (M,)).
    names, covariance : optional calibration ``(P,)`` parameter names (``"<device>.<parameter>"``,
        ``"<device>.pose.<component>"``, see :func:`ray_displacement_jacobian`) and their ``(P, P)``
        covariance; parameters of other devices are ignored.
    chunk : points per batch (memory ``chunk × 3 × P`` floats; the figures do not depend on it).

    Returns
    -------
    pixel : (M, 3, 3) covariance from the column's noise.
    calibration : (M, 3, 3) covariance from the calibration's parameters, or None without ``names``.

    Raises
    ------
    ShapeError : ``covariance`` is not (P, P) for the P names, or pixels/points disagree in length.
    """
    X = np.asarray(points, float).reshape(-1, 3)
    if len(np.asarray(pixels, float).reshape(-1, 2)) != len(X):
        raise ShapeError(f"pixels and points differ in length ({len(np.asarray(pixels).reshape(-1, 2))} vs {len(X)})")
    names_t = tuple(str(n) for n in names) if names is not None else ()
    Cv = None
    if names is not None:
        Cv = np.asarray(covariance, float)
        if Cv.shape != (len(names_t), len(names_t)):
            raise ShapeError(f"covariance must be ({len(names_t)}, {len(names_t)}) for {len(names_t)} names, "
                             f"got {Cv.shape}")
    s = np.broadcast_to(np.asarray(column_std, float), (len(X),))
    pix = np.empty((len(X), 3, 3))
    cal = None if Cv is None else np.empty((len(X), 3, 3))
    for s0 in range(0, len(X), chunk):                          # per point: batches of chunk points, same figures
        sl = slice(s0, min(len(X), s0 + chunk))
        p, c = _column_surface_covariance(camera, projector, X[sl], s[sl], names_t, Cv)
        pix[sl] = p
        if c is not None:
            cal[sl] = c
    return pix, cal


def _column_surface_covariance(camera, projector, X, s, names_t, Cv):
    """:func:`column_surface_covariance` of a batch of points ``X`` (M, 3) with column std ``s`` (M,)."""
    _, _, _, C = _pose(camera)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = X - C
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    pm, _, tp, _ = _pose(projector)
    intr, pose, pcols = _named_parameters(projector.name, pm, names_t)
    _, Jp = pm.project(X, projector.cam_from_world.rvec, tp, jacobians=True)
    a = Jp.points[:, 0, :]                                                     # (M, 3) ∂u_p/∂X
    with np.errstate(invalid="ignore", divide="ignore"):
        ad = (a * d).sum(1)                                                    # (M,)
        along = d / ad[:, None]                                                # δX per unit δc
    pix = (s ** 2)[:, None, None] * along[:, :, None] * along[:, None, :]
    if Cv is None:
        return pix, None
    J = np.zeros((len(X), 3, len(names_t)))
    G, cols = ray_displacement_jacobian(camera, X, names_t)
    if len(cols):
        P = np.eye(3) - along[:, :, None] * a[:, None, :]                      # slide back onto the surface
        J[:, :, cols] += P @ G
    if len(pcols):
        Jt = np.concatenate([Jp.intrinsics[:, 0, intr], Jp.pose[:, 0, pose]], axis=1)
        J[:, :, pcols] -= along[:, :, None] * Jt[:, None, :]
    cal = J @ Cv @ np.swapaxes(J, 1, 2)
    return pix, 0.5 * (cal + np.swapaxes(cal, 1, 2))


@checked(columns="array")
def estimate_column_std(columns) -> tuple[float, str]:
    """Std of a decoded projector column map (projector px), for the sigma of column-surface points.

    Integer codes (a Gray code, one code per projector column) carry their quantisation: the camera
    pixel's center sees somewhere within the decoded column's unit interval, ``1/√12`` px. A sub-pixel
    map (phase shifting) is judged from its own roughness: along each camera row the second difference
    ``c(x+1) − 2 c(x) + c(x−1)`` of independent noise of std ``σ`` has std ``√6 σ`` and that of a smooth
    surface is small, so ``σ̂ = 1.4826 median|Δ²c| / √6`` (robust: depth edges and glitches are few).

    Parameters
    ----------
    columns : (H, W) projector column per camera pixel, NaN where not decoded.

    Returns
    -------
    sigma : float, projector px (NaN when no three consecutive pixels of a row are decoded).
    how : ``"quantisation"`` or ``"second differences"``.
    """
    u = np.asarray(columns, float)
    fin = np.isfinite(u)
    if fin.any() and np.all(u[fin] == np.rint(u[fin])):
        return float(1 / np.sqrt(12.0)), "quantisation"
    if u.ndim != 2 or u.shape[1] < 3:
        return float("nan"), "second differences"
    d2 = u[:, 2:] - 2 * u[:, 1:-1] + u[:, :-2]
    d2 = d2[np.isfinite(d2)]
    if not len(d2):
        return float("nan"), "second differences"
    return float(1.4826 * np.median(np.abs(d2)) / np.sqrt(6.0)), "second differences"


def _ray_geometry(cloud: PointCloud, devices, stds):
    X = np.asarray(cloud.points, float)
    used = np.isfinite(np.asarray(cloud.distances, float)[:, :len(devices)])
    Cs = np.array([_pose(c)[3] for c in devices])
    D = X[:, None, :] - Cs[None]                                              # rays through the point
    g = np.empty(used.shape)
    for k, c in enumerate(devices):
        g[:, k] = stds[k] * c.to_camera(X)[:, 2] / _focal(c.model)
    D[~used] = np.nan
    return X, Cs, D, np.where(used, g, 0.0)


@checked(cloud=_CLOUD, cameras=_check_cameras)
def estimate_pixel_std(cloud: PointCloud, cameras, *, projector=None, robust: bool = True) -> float:
    """Pixel std of the camera correspondences from the scan's own ray residuals (unweighted bundles).

    With camera rays of lateral std ``s_i = σ g_i`` (``g_i = z_i / f_i``) and, when it joined the
    bundles, an exact projector ray (``g = 0``), the residual rays of the unweighted least-squares
    point satisfy ``E[Σ_i dist_i²] = σ² (2 Σ_i g_i² − tr(M⁻¹ Σ_i g_i² A_i))`` (``A_i = I − d_i d_iᵀ``,
    ``M = Σ A_i``; ``(2K − 3) σ² g²`` for K equal rays), so ``σ̂² = Σ_points Σ_i dist_i² / Σ_points (…)``.

    Parameters
    ----------
    cloud : a :class:`PointCloud` of :func:`triangulate`.
    cameras : the K :class:`~sightline.models.PosedCamera`.
    projector : the projector when ``cloud.uses_projector``.
    robust : per point ``q = Σ dist² / (…)`` is ``σ² χ²_ν / ν`` (``ν = 2 n − 3`` for ``n`` rays); take
        ``σ̂² = median(q) / (median(χ²_ν) / ν)`` per ``ν`` (pooled by count), so edges, glitches and
        surfaces that break the noise model do not inflate it; False: the plain ratio of sums.

    Returns
    -------
    float : σ̂, px (NaN where the bundles have no redundancy).
    """
    devs = list(cameras) + ([projector] if cloud.uses_projector and projector is not None else [])
    stds = [1.0] * len(cameras) + [0.0] * (len(devs) - len(cameras))
    X, Cs, D, g = _ray_geometry(cloud, devs, stds)
    with np.errstate(invalid="ignore", divide="ignore"):
        Dn = D / np.linalg.norm(D, axis=-1, keepdims=True)
    fin = np.isfinite(Dn).all(-1)
    D0 = np.where(fin[..., None], Dn, 0.0)
    A = np.eye(3) - D0[..., :, None] * D0[..., None, :]
    M = np.einsum("mk,mkij->mij", fin.astype(float), A)
    G = np.einsum("mk,mkij->mij", g ** 2, A)
    ok = fin.sum(1) >= 2
    if not ok.any():
        return float("nan")
    expect = 2 * (g[ok] ** 2).sum(1) - np.trace(np.linalg.solve(M[ok], G[ok]), axis1=1, axis2=2)
    d2 = np.nansum(np.asarray(cloud.distances, float)[ok, :len(devs)] ** 2, axis=1)
    if robust:
        from scipy.stats import chi2

        good = expect > 0
        q = d2[good] / expect[good]
        nu = 2 * fin[ok].sum(1)[good] - 3
        est, cnt = 0.0, 0
        for v in np.unique(nu):
            sel = nu == v
            est += sel.sum() * np.median(q[sel]) / (chi2.ppf(0.5, v) / v)
            cnt += int(sel.sum())
        return float(np.sqrt(est / cnt)) if cnt else float("nan")
    den = float(expect.sum())
    return float(np.sqrt(d2.sum() / den)) if den > 0 else float("nan")


__all__ = ["world_rays", "PointCloud", "triangulate", "scan_cloud", "procam_cloud", "column_surface_points",
           "column_surface_covariance", "estimate_column_std",
           "fit_plane", "point_covariance", "cloud_sigma", "estimate_pixel_std", "ray_displacement_jacobian",
           "calibration_point_covariance", "POSE_COMPONENTS",
           # re-exported from geometry.rays, models.raytable and measure.correspondences (older import paths)
           "closest_point_to_rays", "closest_points_to_rays", "RayTable", "ray_table", "camera_rays",
           "Correspondences", "correspondences"]
