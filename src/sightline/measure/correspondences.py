"""Fringe correspondences: decoded projector maps of K cameras → related pixel regions (paper 003 §4).

Related pixel regions (:func:`correspondences`): the projector image is cut into square cells of
``cell`` projector px centred on the integer coordinates; every valid camera pixel falls in the cell
of its decoded projector coordinate. Per camera and cell the sub-pixel location of the cell center
``q`` is ``x̄ + J⁻¹ (q − ū)``: the region's mean pixel ``x̄`` moved by the local inverse Jacobian of
the projector map (``J = ∂(u, v)/∂(x, y)`` from finite differences of the decoded maps, averaged
over the region) from the region's mean projector coordinate ``ū`` to ``q``. It is exact for a
locally affine map, so every camera's ray aims at the same projector ray, to first order. All
sums are indexed adds over the cell index (``np.add.at`` per row block of pixels): no Python loop
over pixels or cells.

The rays of these locations are triangulated by :mod:`sightline.measure.triangulate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline._docs import fill
from sightline.errors import ShapeError, SightlineError
from sightline.geometry.arrays import check_instance, check_number, checked, real_array


def _check_map(x, name):
    # a decoded map: real numbers (looked at, not converted: maps are large)
    a = x if isinstance(x, np.ndarray) else real_array(x, name)
    if a.dtype.kind not in "biuf":
        real_array(a, name)


def _check_limit(x, name):
    # a positive bound; +inf: no bound
    if not (isinstance(x, (float, np.floating)) and x == np.inf):
        check_number(x, name, lo=0.0, lo_open=True)


@fill
def _check_decodings(x, name):
    """Check a sequence of decodings: each with ``u``, ``v`` maps or a ``(u, v)`` pair of real arrays.

    %(check_x_name)s

    Raises
    ------
    ArgumentError
        Not a list, tuple or array, or an item neither a decoding nor a pair.
    ShapeError
        A map not of real numbers.
    """
    check_instance(x, name, (list, tuple, np.ndarray), "sequence of decodings (u, v maps)")
    for k, m in enumerate(x):
        if hasattr(m, "u") and hasattr(m, "v"):
            u, v = m.u, m.v
        else:
            check_instance(m, f"{name}[{k}]", (list, tuple, np.ndarray), "decoding or (u, v) pair")
            if len(m) != 2:
                raise ShapeError(f"{name}[{k}] must be a (u, v) pair of maps, got {len(m)} items")
            u, v = m
        _check_map(u, f"{name}[{k}].u")
        _check_map(v, f"{name}[{k}].v")


@dataclass
class Correspondences:
    """Projector cells seen by several cameras, with each camera's sub-pixel location.

    Parameters
    ----------
    cells : (M,) cell index (row-major over the projector's cell grid).
    proj : (M, 2) projector coordinate of the cell center (px).
    pixels : (M, K, 2) sub-pixel camera location of the cell center; NaN where unseen.
    counts : (M, K) camera pixels in each related pixel region.
    cell : cell size (projector px).
    """

    cells: np.ndarray      #: (M,) cell index (row-major over the projector's cell grid)
    proj: np.ndarray       #: (M, 2) projector coordinate of the cell center (px)
    pixels: np.ndarray     #: (M, K, 2) sub-pixel camera location of the cell center; NaN where unseen
    counts: np.ndarray     #: (M, K) camera pixels in each related pixel region
    cell: float            #: cell size (projector px)

    @property
    def n_cameras(self) -> np.ndarray:
        """(M,) cameras that see each cell."""
        return np.isfinite(self.pixels[..., 0]).sum(1)

    def __len__(self):
        return len(self.cells)

    def subset(self, idx) -> "Correspondences":
        """The correspondences selected by ``idx``.

        Parameters
        ----------
        idx : an index or boolean mask over the M correspondences.

        Returns
        -------
        :class:`Correspondences`
        """
        return Correspondences(self.cells[idx], self.proj[idx], self.pixels[idx], self.counts[idx], self.cell)

    @staticmethod
    def concatenate(parts) -> "Correspondences":
        """Correspondences of several scans of the same cameras, one after the other.

        Parameters
        ----------
        parts : iterable of :class:`Correspondences` (same cameras and cell size).

        Returns
        -------
        :class:`Correspondences`

        Raises
        ------
        SightlineError : no parts.
        """
        parts = list(parts)
        if not parts:
            raise SightlineError("no correspondences to concatenate")
        return Correspondences(np.concatenate([p.cells for p in parts]), np.concatenate([p.proj for p in parts]),
                               np.concatenate([p.pixels for p in parts]), np.concatenate([p.counts for p in parts]),
                               parts[0].cell)


def _map_gradient_rows(m, r0, r1, gx, gy):
    """∂m/∂x, ∂m/∂y of rows ``r0:r1`` of a (H, W) float32 map with NaN holes, into ``gx``, ``gy`` (r1 − r0, W).

    Central differences (one ``addWeighted`` per axis, on the block's rows: they stay in cache),
    one-sided at the borders; where the central difference is NaN (a hole on one side) the finite
    one-sided difference (``fmin`` of the two, NaN where both neighbours are holes) — patched on the
    flat indices of those pixels only, and only where the pixel itself is not a hole (a hole's
    gradient is NaN whichever side is taken). Rows ``r0 − 1`` and ``r1`` are read for ``gy``. The
    numpy reference of the tests (tests/fringe_reference.py) agrees up to float32 rounding.

    Parameters
    ----------
    m : (H, W) float32 C-contiguous map, H, W ≥ 3.
    r0, r1 : the block's rows.
    gx, gy : (r1 − r0, W) float32 C-contiguous outputs.
    """
    import cv2

    H, W = m.shape
    flat = m.ravel()
    mb = m[r0:r1]
    center = cv2.compare(mb, mb, cv2.CMP_EQ)                  # 255 where the pixel is not a hole …
    cv2.bitwise_and(center, 1, dst=center)                    # … 1 (so that the patch masks read as bool)
    # ∂/∂x: one pass over the block's flat rows; the two border columns (which it gets wrong) are one-sided
    cv2.addWeighted(mb.ravel()[2:], 0.5, mb.ravel()[:-2], -0.5, 0.0, dst=gx.ravel()[1:-1])
    gx[:, 0] = mb[:, 1] - mb[:, 0]
    gx[:, -1] = mb[:, -1] - mb[:, -2]
    bad = cv2.compare(gx, gx, cv2.CMP_NE)                     # NaN
    bad[:, 0] = 0
    bad[:, -1] = 0
    _patch_holes(bad, center, gx, flat, r0 * W, 1)
    # ∂/∂y: interior rows from rows r0 − 1 … r1; rows 0 and H − 1 one-sided
    a, b = max(r0, 1), min(r1, H - 1)
    if b > a:
        cv2.addWeighted(m[a + 1:b + 1], 0.5, m[a - 1:b - 1], -0.5, 0.0, dst=gy[a - r0:b - r0])
    bad = cv2.compare(gy, gy, cv2.CMP_NE)
    if r0 == 0:
        gy[0] = m[1] - m[0]
        bad[0] = 0
    if r1 == H:
        gy[-1] = m[-1] - m[-2]
        bad[-1] = 0
    _patch_holes(bad, center, gy, flat, r0 * W, W)


def _patch_holes(bad, center, g, flat, off, step):
    # g at the flagged non-hole pixels ← the finite one-sided difference along ``step`` (fmin: NaN if none)
    import cv2

    cv2.bitwise_and(bad, center, dst=bad)                      # 0/1: numpy's nonzero on bool is ~8× its uint8 one
    idx = np.flatnonzero(bad.view(bool))
    if len(idx):
        j = idx + off
        lo = flat[j] - flat[j - step]
        hi = flat[j + step] - flat[j]
        g.ravel()[idx] = np.fmin(lo, hi)


def _camera_cell_sums(u, v, cell, ncx, ncy, lim, n, sxy):
    """Add one camera's pixels to the per-cell count and sums of its cell-center estimates, OpenCV passes.

    Row blocks of :data:`CELL_BLOCK_PIXELS` pixels, everything in cache: the map gradients
    (:func:`_map_gradient_rows`), the checks, the per-pixel cell index and estimate ``x + J⁻¹(q − u)``,
    then ``np.add.at`` into ``n`` and ``sxy`` (in pixel order: the same sums as one ``np.bincount``
    over the whole image; x and y as the real and imaginary parts of one complex sum, which adds
    them independently: one indexed pass for both). A rejected pixel goes to the dump bin
    ``ncx·ncy`` (no compress).

    Parameters
    ----------
    u, v : (H, W) float32 C-contiguous decoded maps (NaN: not decoded).
    cell : cell size (projector px).
    ncx, ncy : cells per projector row and column.
    lim : the gradient bound (``max_gradient`` of :func:`correspondences`).
    n : (ncx·ncy + 1,) int32 counts, added to.
    sxy : (ncx·ncy + 1,) complex128 sums of the estimates, ``x + i y``, added to.
    """
    import cv2

    H, W = u.shape
    b = float(np.nextafter(np.float32(lim), np.float32(0)))   # |g| < lim, strict (inRange is inclusive)
    b4 = float(np.nextafter(np.float32(4), np.float32(0)))
    f32 = np.float32
    rows = max(1, CELL_BLOCK_PIXELS // W)
    ux, uy, vx, vy = (np.empty((rows, W), np.float32) for _ in range(4))
    key = np.empty(rows * W, np.int64)
    ones = np.ones(rows * W, np.int32)                          # (an int32 array: a Python 1 takes add.at's slow path)
    pxy = np.empty((rows, W), np.complex128)
    xs = np.arange(W, dtype=np.float64)[None, :]
    ys = np.arange(H, dtype=np.float64)[:, None]
    dump = np.full((rows, W), ncx * ncy, np.float32)
    for r0 in range(0, H, rows):                               # row blocks: temporaries stay in cache
        r1 = min(H, r0 + rows)
        h = r1 - r0
        uxb, uyb, vxb, vyb, pb = ux[:h], uy[:h], vx[:h], vy[:h], pxy[:h]
        kb = key[:h * W]
        _map_gradient_rows(u, r0, r1, uxb, uyb)
        _map_gradient_rows(v, r0, r1, vxb, vyb)
        ub, vb = u[r0:r1], v[r0:r1]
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
        cv2.copyTo(dump[:h], good, dst=kf)                     # rejected pixels → the dump bin
        np.copyto(kb.reshape(h, W), kf, casting="unsafe")
        np.add(xs, ox, out=pb.real)
        np.add(ys[r0:r1], oy, out=pb.imag)
        np.add.at(n, kb, ones[:h * W])
        np.add.at(sxy, kb, pb.ravel())


#: pixels per row block of :func:`_camera_cell_sums` (64 k: ~6 % faster than 32 k and 128 k here)
CELL_BLOCK_PIXELS = 1 << 16

@checked(maps=_check_decodings, projector_size="vec2", cell="number", min_cameras="count", min_pixels="count",
         max_gradient=_check_limit)
def correspondences(maps, projector_size, *, cell: float = 1.0, min_cameras: int = 2,
                    min_pixels: int = 1, max_gradient: float = 8.0) -> Correspondences:
    """Group camera pixels by projector cell into sub-pixel related-pixel regions across cameras.

    Every valid pixel ``x`` with decoded projector coordinate ``u`` and local Jacobian
    ``J = ∂(u, v)/∂(x, y)`` (central differences of the decoded maps) estimates the camera location
    of its cell center ``q`` as ``x + J⁻¹ (q − u)`` (exact for a locally affine map); a camera's
    location of the cell is the mean of its pixels' estimates. Two ``np.add.at`` per row block; the
    per-pixel work is the OpenCV kernel :func:`_camera_cell_sums`.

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

    Raises
    ------
    SightlineError : a cell size ≤ 0.
    ShapeError : u and v maps of different shapes, or smaller than 3 × 3 px.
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
        u = np.ascontiguousarray(u, np.float32)
        v = np.ascontiguousarray(v, np.float32)
        if u.ndim != 2 or u.shape != v.shape:
            raise ShapeError(f"u and v maps must be equal (H, W) arrays, got {u.shape} and {v.shape}")
        if min(u.shape) < 3:
            raise ShapeError(f"decoded maps must be at least 3 x 3 px (central differences), got {u.shape}")
        n, sxy = np.zeros(ncell + 1, np.int32), np.zeros(ncell + 1, np.complex128)
        _camera_cell_sums(u, v, cell, ncx, ncy, max_gradient, n, sxy)
        n = n[:ncell]
        sums.append((n, sxy))
        seen += n >= min_pixels
    keep = np.flatnonzero(seen >= min_cameras)
    cy = keep // ncx                             # the kept cells' row and column (numpy divides by a scalar
    cx = keep - cy * ncx                         # fast; its % and 2-D nonzero are ~5x slower)
    M = len(keep)
    pixels = np.empty((M, K, 2))
    counts = np.empty((M, K), np.int32)
    proj = np.empty((M, 2))
    np.multiply(cx, cell, out=proj[:, 0])
    np.multiply(cy, cell, out=proj[:, 1])
    nan = np.float64(np.nan)
    plain = min_pixels <= 1                      # a camera sees a cell when it has a pixel there
    B = 1 << 14                                  # blocks of cells: the interleaved outputs stay in cache
    with np.errstate(divide="ignore", invalid="ignore"):
        for b0 in range(0, M, B):
            kb = keep[b0:b0 + B]
            ob = slice(b0, b0 + len(kb))
            for k, (n, sxy) in enumerate(sums):
                nk = n.take(kb)
                if plain:                        # 1/0 = inf where the camera misses the cell: 0·inf = NaN below
                    inv = np.divide(1.0, nk)
                    np.copyto(counts[ob, k], nk, casting="unsafe")
                else:
                    has = nk >= min_pixels
                    inv = np.divide(1.0, nk, out=np.full(len(kb), nan), where=has)   # NaN: the camera misses the cell
                    np.multiply(nk, has, out=counts[ob, k], casting="unsafe")
                s = sxy.take(kb)
                np.multiply(s.real, inv, out=pixels[ob, k, 0])
                np.multiply(s.imag, inv, out=pixels[ob, k, 1])
    return Correspondences(keep, proj, pixels, counts, float(cell))


@checked(u="array", v="array", projector_size="vec2", min_pixels="count")
def cell_centroids(u, v, projector_size, *, min_pixels: int = 1) -> Correspondences:
    """One camera's integer projector codes → the centroid of the camera pixels of each projector pixel.

    For a Gray code with one code per projector pixel (``opencv-graycode``), the decoded column and row
    are integers and the camera pixels that carry one code form a small patch; its centroid is the
    sub-pixel camera location of that projector pixel's center (the pixel-center origin of the decode),
    where :func:`correspondences`' finite-difference Jacobian would be zero on the patch's plateau.

    Parameters
    ----------
    u, v : (H, W) projector column and row per camera pixel (rounded to integers here), NaN where masked.
    projector_size : (width, height) of the projector (px).
    min_pixels : keep projector pixels covered by at least this many camera pixels.

    Returns
    -------
    :class:`Correspondences` for one camera (``pixels`` (M, 1, 2)), cell size 1.

    Raises
    ------
    ShapeError : u and v of different shapes or not 2-D.
    """
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    if u.ndim != 2 or u.shape != v.shape:
        raise ShapeError(f"u and v maps must be equal (H, W) arrays, got {u.shape} and {v.shape}")
    pw, ph = (int(s) for s in projector_size)
    with np.errstate(invalid="ignore"):
        cu = np.rint(u)
        cv_ = np.rint(v)
        ok = np.isfinite(cu) & np.isfinite(cv_) & (cu >= 0) & (cu < pw) & (cv_ >= 0) & (cv_ < ph)
    ys, xs = np.nonzero(ok)
    key = cv_[ok].astype(np.int64) * pw + cu[ok].astype(np.int64)
    n = np.bincount(key, minlength=pw * ph)
    keep = np.flatnonzero(n >= max(int(min_pixels), 1))
    sx = np.bincount(key, weights=xs, minlength=pw * ph)[keep]
    sy = np.bincount(key, weights=ys, minlength=pw * ph)[keep]
    nk = n[keep]
    pixels = np.stack([sx / nk, sy / nk], axis=1)[:, None, :]
    proj = np.stack([keep % pw, keep // pw], axis=1).astype(float)
    return Correspondences(keep, proj, pixels, nk[:, None].astype(np.int32), 1.0)


__all__ = ["Correspondences", "correspondences", "cell_centroids", "CELL_BLOCK_PIXELS"]
