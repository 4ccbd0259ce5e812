"""Cached ray tables: the undistorted normalised coordinates of every pixel of a camera model.

A :class:`RayTable` turns sub-pixel locations into camera-frame rays by bilinear interpolation of a
per-pixel table (built once per model, checked against exact ``unproject``); :func:`ray_table`
caches one per model (up to 17 models), :func:`camera_rays` uses it. Triangulation
(:mod:`sightline.measure.triangulate`), rig refinement (:mod:`sightline.calibrate.rig_refine`) and
the renderers of :mod:`sightline.synth` (pixel-center and sub-sample rays, :meth:`RayTable.grid_rays`)
all take their rays from here.
"""

from __future__ import annotations

import itertools
import threading
from collections import OrderedDict

import numpy as np

from sightline.geometry.arrays import checked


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

    The same object serves the renderers, each part built on first use:

    * :meth:`grid` — normalised coordinates on a tensor grid of sub-pixel columns and rows, from a
      bicubic spline on a coarse grid of pixel *corners* (every :data:`FIELD_COARSE_STEP` px, from
      −0.5, plus a border; exact ``undistort_points`` near nodes where unprojection fails; exact
      unprojection everywhere if the spline is off by more than :data:`FIELD_TOLERANCE_PX` at 2048
      random sub-pixel positions) — :func:`sightline.synth.render.render_coverage`;
    * :meth:`pixel_rays` — exact unit rays through every pixel center and its sub-samples —
      the fringe simulator :func:`sightline.synth.fringe.render_fringe`.

    The two splines have different nodes (pixel centers / pixel corners) because the renders and the
    triangulation numbers were built on them; sharing one would move every rendered image and every
    triangulated point by amounts below the tolerances.

    Parameters
    ----------
    model : the :class:`~sightline.models.CameraModel`.
    """

    #: whether :meth:`grid` results are kept for reuse (False for a one-off model, e.g. a cropped render's)
    keep_grids = True

    @checked(model="model")
    def __init__(self, model):
        self.model = model
        w, h = model.image_size
        self.width, self.height = int(w), int(h)
        self._field = None
        self._grids = {}
        self._serial = next(_SERIALS)

    def __getattr__(self, name):
        # the pixel tables (x, y, method, max_error_px) are built on first use
        if name in ("x", "y", "method", "max_error_px"):
            self._build_tables()
            return self.__dict__[name]
        raise AttributeError(name)

    def _build_tables(self):
        model = self.model
        w, h = self.width, self.height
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
        """Every pixel of the tables unprojected exactly."""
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
        """Bilinear normalised coordinates at sub-pixel positions.

        Parameters
        ----------
        px, py : arrays of one shape, float64 pixel coordinates.
        dtype : arithmetic of the interpolation.

        Returns
        -------
        x, y : normalised coordinates (0 where ``inside`` is False).
        inside : inside the image (False outside and for NaN).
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
        """Unit camera-frame rays through sub-pixel locations, bilinear in the tables.

        Parameters
        ----------
        pixels : (..., 2) sub-pixel locations.

        Returns
        -------
        (..., 3) unit rays; NaN outside the image. A wide (non-pinhole) projection's rays may point
            beyond 90°, where normalised coordinates do not exist: they are unprojected exactly.
        """
        p = np.asarray(pixels, float)
        if not is_pinhole(self.model):
            with np.errstate(invalid="ignore"):
                inside = (p[..., 0] >= 0) & (p[..., 1] >= 0) & (p[..., 0] <= self.width - 1) & (p[..., 1] <= self.height - 1)
            return np.where(inside[..., None], self.model.unproject(np.where(inside[..., None], p, 0.0)), np.nan)
        x, y, inside = self.normalized(p[..., 0], p[..., 1], np.float64)
        r = np.stack([x, y, np.ones_like(x)], -1)
        r /= np.linalg.norm(r, axis=-1, keepdims=True)
        return np.where(inside[..., None], r, np.nan)


    # ------------------------------------------------------------------ the renderer's spline field
    @property
    def field(self) -> "_SplineField":
        """The spline field behind :meth:`grid` (built on first use)."""
        if self._field is None:
            nodes = _coarse_nodes(self.model)
            r = nodes[2]
            # a lens that sees past 90°: a spline of its unit rays (exact unprojection if that fails its check)
            wide = bool(np.any(np.isfinite(r).all(-1) & (r[..., 2] <= 0)))
            self._field = (_RayField if wide else _SplineField)(self.model, nodes)
        return self._field

    def grid(self, u: np.ndarray, v: np.ndarray):
        """Ray directions on the tensor grid of pixel columns ``u`` and rows ``v``.

        Parameters
        ----------
        u : (n,) sub-pixel columns.
        v : (m,) sub-pixel rows.

        Returns
        -------
        x, y : (m, n) normalised coordinates (NaN where the model cannot unproject).
        z : 1.0, or for a lens that sees past 90° (m, n) — then ``(x, y, z)`` are the unit rays
            themselves, which ``x/z`` cannot carry.

        The arrays are read-only: they are kept (up to :data:`GRID_CACHE_BYTES`, of one table at a
        time — the last one rendered; :func:`clear_grids` drops them) and handed out again for the
        same ``u`` and ``v``, since the rays do not depend on the pose — a render of many views of
        one camera evaluates the spline once per sub-sample grid.
        """
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        key = (self._serial, u.tobytes(), v.tobytes())
        with _GRID_LOCK:
            got = _GRID_CACHE.get(key)
            if got is not None:
                _GRID_CACHE.move_to_end(key)
                return got[0]
        out = tuple(self.field.grid(u, v))
        for a in out:
            if isinstance(a, np.ndarray):
                a.setflags(write=False)
        if self.keep_grids:
            _keep_grid(key, out)
        return out

    # ------------------------------------------------------------------ exact rays of every pixel
    def pixel_rays(self, supersample: int = 1) -> np.ndarray:
        """Exact unit camera-frame rays through every pixel center and its sub-samples (cached, read-only).

        Parameters
        ----------
        supersample : sub-samples per pixel and axis, at offsets ``(k + 0.5) / s − 0.5``.

        Returns
        -------
        (s², H, W, 3) rays, sub-samples row-major (``dy`` outer, ``dx`` inner).
        """
        s = int(supersample)
        r = self._grids.get(s)
        if r is None:
            w, h = self.width, self.height
            offs = (np.arange(s) + 0.5) / s - 0.5
            out = []
            for dy in offs:
                for dx in offs:
                    U, V = np.meshgrid(np.arange(w, dtype=float) + dx, np.arange(h, dtype=float) + dy)
                    out.append(self.model.unproject(np.stack([U, V], -1)))
            r = np.stack(out)
            r.setflags(write=False)
            if len(self._grids) >= 4:
                self._grids.clear()
            self._grids[s] = r
        return r


def is_pinhole(model) -> bool:
    """Whether ``model``'s projection stage is the pinhole (rays ``(x, y, 1)`` through normalised coordinates).

    Parameters
    ----------
    model : CameraModel
        The :class:`~sightline.models.CameraModel` whose projection stage is looked at.

    Returns
    -------
    bool
        False for wide projections (``fisheye``, ``ds``, …), whose rays may point beyond 90° and
        are kept as unit rays rather than normalised coordinates.
    """
    from sightline.models.stages import Pinhole

    return isinstance(model.spec.projection, Pinhole)


def _coarse_nodes(model):
    """The renderer fields' coarse grid of pixel corners (every :data:`FIELD_COARSE_STEP` px, with a
    border): columns ``cu``, rows ``cv`` and the exact unit rays ``r`` (len(cv), len(cu), 3) there."""
    w, h = model.image_size
    g = FIELD_COARSE_STEP
    cu = np.arange(-0.5 - 2 * g, w - 0.5 + 3 * g, g, dtype=float)
    cv = np.arange(-0.5 - 2 * g, h - 0.5 + 3 * g, g, dtype=float)
    U, V = np.meshgrid(cu, cv)
    return cu, cv, model.unproject(np.stack([U, V], -1))


class _CoarseField:
    """What the two renderer fields share: the coarse nodes, the nodes where unprojection fails
    (``bad``, dilated), a bicubic spline of each interpolated component, and its check at random
    sub-pixel positions against the exact values (``spline`` None: exact everywhere).

    A field says what it interpolates (:meth:`_node_values`), what is exact (:meth:`_exact`) and how
    far off a spline value is (:meth:`_error`: times the focal length, px, against
    :data:`FIELD_TOLERANCE_PX`).

    Parameters
    ----------
    model : CameraModel
        The :class:`~sightline.models.CameraModel` of the field.
    nodes : tuple, optional
        ``(cu, cv, r)`` of :func:`_coarse_nodes` (computed here if not given).
    """

    def __init__(self, model, nodes=None):
        from scipy.interpolate import RectBivariateSpline

        self.model = model
        cu, cv, r = _coarse_nodes(model) if nodes is None else nodes
        comps, bad = self._node_values(r)
        self.cu, self.cv = cu, cv
        self.spline = None
        self.bad = None
        if bad.all():
            return
        if bad.any():
            # fill for the spline fit; sub-samples near a bad node are unprojected exactly
            iy, ix = self._fill_bad(bad)
            comps = [c[iy, ix] for c in comps]
        self.spline = tuple(RectBivariateSpline(cv, cu, c, kx=3, ky=3, s=0) for c in comps)
        # verify on random sub-sample positions against exact unprojection
        pts = self._check_positions()
        if len(pts):
            ex = self._exact(pts)
            ap = np.stack([sp.ev(pts[:, 1], pts[:, 0]) for sp in self.spline], -1)
            ok = np.isfinite(ex).all(-1)
            scale = max(abs(model.get("fx")), abs(model.get("fy")))
            err = self._error(ap[ok], ex[ok]).max(initial=0.0) * scale
            if not ok.all() or err > FIELD_TOLERANCE_PX:
                self.spline = None

    def _fill_bad(self, bad):
        """Indices of the nearest good node for every node (to fill the spline fit), and ``self.bad``."""
        from scipy.ndimage import binary_dilation, distance_transform_edt

        _, (iy, ix) = distance_transform_edt(bad, return_indices=True)
        self.bad = binary_dilation(bad, iterations=3)
        return iy, ix

    def _check_positions(self):
        """2048 seeded sub-pixel positions away from bad nodes (sub-samples near those are exact anyway)."""
        w, h = self.model.image_size
        rng = np.random.default_rng(12345)
        pts = rng.uniform([-0.5, -0.5], [w - 0.5, h - 0.5], size=(2048, 2))
        if self.bad is not None:
            pts = pts[~self._near_bad(pts[:, 0], pts[:, 1])]
        return pts

    def _near_bad(self, u, v):
        g = FIELD_COARSE_STEP
        iu = np.clip(np.rint((u - self.cu[0]) / g).astype(int), 0, len(self.cu) - 1)
        iv = np.clip(np.rint((v - self.cv[0]) / g).astype(int), 0, len(self.cv) - 1)
        return self.bad[iv, iu]

    def _near_bad_grid(self, u, v):
        """The sub-pixel positions of the tensor grid ``u × v`` near a bad node: ``None``, or their
        (k, 2) positions and (row, column) indices, row-major (as ``_near_bad`` on the meshgrid)."""
        near = self._near_bad(u[None, :], v[:, None])     # the node of each column and row, once
        if not near.any():
            return None
        r, c = np.nonzero(near)
        return np.stack([u[c], v[r]], -1), (r, c)

    def _spline_grid(self, u, v):
        """The spline's components at the tensor grid ``u × v`` (each (len(v), len(u))), exact
        (:meth:`_exact`) at the sub-pixel positions near a bad node."""
        comps = [s(v, u) for s in self.spline]
        near = None if self.bad is None else self._near_bad_grid(u, v)
        if near is not None:
            pts, at = near
            exact = self._exact(pts)
            for k, c in enumerate(comps):
                c[at] = exact[:, k]
        return comps


class _SplineField(_CoarseField):
    """Normalised undistorted coordinates of sub-pixel positions for one model: a bicubic spline on a
    coarse grid of pixel corners, checked against exact unprojection (or exact unprojection).

    Lenses that see past 90° get a :class:`_RayField` (unit rays) instead (:attr:`RayTable.field`)."""

    unit_rays = False

    @staticmethod
    def _node_values(r):
        # x/z and y/z at the nodes; bad where a node is the image of no ray in front
        with np.errstate(divide="ignore", invalid="ignore"):
            x = r[..., 0] / r[..., 2]
            y = r[..., 1] / r[..., 2]
        return [x, y], ~(np.isfinite(x) & np.isfinite(y) & (r[..., 2] > 0))

    def _exact(self, pts):
        return self.model.undistort_points(pts)

    @staticmethod
    def _error(ap, ex):
        return np.abs(ap - ex)

    def grid(self, u: np.ndarray, v: np.ndarray):
        """Ray directions ``(x, y, 1.0)`` at the tensor grid of pixel columns u and rows v.

        Normalized ``x, y`` (each (len(v), len(u)); NaN where a pixel is the image of no ray in front).
        """
        if self.spline is None:
            U, V = np.meshgrid(u, v)
            r = self.model.unproject(np.stack([U, V], -1))
            with np.errstate(divide="ignore", invalid="ignore"):
                x, y = r[..., 0] / r[..., 2], r[..., 1] / r[..., 2]
            miss = ~(r[..., 2] > 0)
            x[miss] = np.nan
            y[miss] = np.nan
            return x, y, 1.0
        x, y = self._spline_grid(u, v)
        return x, y, 1.0


class _RayField(_CoarseField):
    """Unit camera-frame rays of sub-pixel positions for a wide (non-pinhole) projection.

    The pinhole field's normalised coordinates ``x / z`` are undefined at 90° and fold back beyond
    it, so a fisheye or double-sphere model is interpolated in its unit rays instead: a bicubic
    spline of each ray component on the coarse grid of pixel corners (every :data:`FIELD_COARSE_STEP`
    px), exact :meth:`CameraModel.unproject` near nodes where unprojection fails (outside the image
    circle), exact unprojection everywhere if the spline is off by more than
    :data:`FIELD_TOLERANCE_PX` (angle × focal length) at 2048 random sub-pixel positions.

    Parameters
    ----------
    model : a :class:`~sightline.models.CameraModel` with a wide projection.
    """

    unit_rays = True

    @staticmethod
    def _node_values(r):
        # the unit rays' components; bad where unprojection fails
        return [r[..., k] for k in range(3)], ~np.isfinite(r).all(-1)

    def _exact(self, pts):
        return self.model.unproject(pts)

    @staticmethod
    def _error(ap, ex):
        # the angle between the normalised spline ray and the exact one (small: the chord)
        return np.linalg.norm(ap / np.linalg.norm(ap, axis=-1, keepdims=True) - ex, axis=-1)

    def grid(self, u: np.ndarray, v: np.ndarray):
        """Ray components ``(x, y, z)`` at the tensor grid of pixel columns u and rows v (as :meth:`RayTable.grid`).

        Each (len(v), len(u)), a ray direction per sub-pixel position, not normalised (NaN where unprojection fails).
        """
        if self.spline is None:
            U, V = np.meshgrid(u, v)
            r = self.model.unproject(np.stack([U, V], -1))
            return r[..., 0], r[..., 1], r[..., 2]
        x, y, z = self._spline_grid(u, v)
        return x, y, z


#: coarse grid step (px) of the exact unprojection behind a :class:`RayTable`
TABLE_COARSE_STEP = 8
#: largest accepted error (px) of a :class:`RayTable` against exact unprojection
TABLE_TOLERANCE_PX = 1e-4
#: spacing (px) of the pixel-corner grid of the renderer's spline field (:meth:`RayTable.grid`)
FIELD_COARSE_STEP = 4
#: largest accepted spline error of the field (px, normalised error × fx) before exact rays are used
FIELD_TOLERANCE_PX = 1e-4


#: bytes of :meth:`RayTable.grid` results kept for reuse, of one table at a time (another table's result drops them);
#: 512 MiB holds every grid of an 800 x 600 camera at supersample 8 (469 MiB: :func:`sightline.synth.simulate_procam`)
GRID_CACHE_BYTES = 512 * 2**20

_TABLES: dict = {}
_SERIALS = itertools.count()
_GRID_CACHE: "OrderedDict[tuple, tuple]" = OrderedDict()      # key -> ((x, y, z), nbytes)
_GRID_BYTES = [0]
_GRID_LOCK = threading.Lock()


def _drop_kept_grids() -> None:
    """Empty the kept :meth:`RayTable.grid` results and their byte count (the caller holds ``_GRID_LOCK``)."""
    _GRID_CACHE.clear()
    _GRID_BYTES[0] = 0


def _keep_grid(key, value) -> None:
    """Keep one :meth:`RayTable.grid` result. Only one table's results are kept at a time (the table
    rendering now): a result of another table drops them all first — a cropped render is a new model
    per view, and nothing else reuses a grid across cameras. A table whose own results fill the budget
    keeps what it has (later grids of it are not kept)."""
    nbytes = sum(a.nbytes for a in value if isinstance(a, np.ndarray))
    if nbytes > GRID_CACHE_BYTES:
        return
    with _GRID_LOCK:
        if key in _GRID_CACHE:
            return
        if _GRID_CACHE and next(iter(_GRID_CACHE))[0] != key[0]:
            _drop_kept_grids()
        if _GRID_BYTES[0] + nbytes <= GRID_CACHE_BYTES:
            _GRID_CACHE[key] = (value, nbytes)
            _GRID_BYTES[0] += nbytes


@checked(model="model", pixels="points2")
def camera_rays(model, pixels, *, table: bool = True) -> np.ndarray:
    """Unit camera-frame rays through sub-pixel locations.

    Parameters
    ----------
    model : a :class:`~sightline.models.CameraModel`.
    pixels : (..., 2) sub-pixel locations.
    table : bilinear in the model's cached :class:`RayTable` (default) or exact ``unproject``.

    Returns
    -------
    (..., 3) unit rays (NaN outside the image / where unprojection fails).
    """
    if not table:
        return model.unproject(pixels)
    return ray_table(model).rays(pixels)


@checked(model="model")
def ray_table(model) -> RayTable:
    """The cached :class:`RayTable` of ``model`` (one per model; up to 17 models are kept).

    Parameters
    ----------
    model : CameraModel
        The :class:`~sightline.models.CameraModel`; its hash (and equality) is the cache key, a new
        model's table is built here.

    Returns
    -------
    :class:`RayTable`
    """
    key = hash(model)
    t = _TABLES.get(key)
    if t is None or t.model != model:
        if len(_TABLES) > 16:
            _TABLES.clear()
        t = _TABLES[key] = RayTable(model)
    return t




@checked(model="model")
def forget(model) -> None:
    """Drop the cached :class:`RayTable` of ``model`` and its kept grids, if any (a one-off model whose
    table would otherwise push the others out of the cache).

    Parameters
    ----------
    model : a :class:`~sightline.models.CameraModel`.

    Returns
    -------
    None
    """
    t = _TABLES.get(hash(model))
    if t is None or t.model != model:
        return
    del _TABLES[hash(model)]
    with _GRID_LOCK:
        for k in [k for k in _GRID_CACHE if k[0] == t._serial]:
            _GRID_BYTES[0] -= _GRID_CACHE.pop(k)[1]


def clear_grids() -> None:
    """Drop the renderers' kept arrays — every kept :meth:`RayTable.grid` result and every table's
    :meth:`RayTable.pixel_rays` — and keep the tables themselves (their ray and bilinear tables).

    For a long run that is done rendering (``reproduce fringe``): the arrays are rebuilt, identically,
    on the next use.

    Returns
    -------
    None
    """
    with _GRID_LOCK:
        _drop_kept_grids()
    for t in list(_TABLES.values()):
        t._grids.clear()


def clear_cache() -> None:
    """Forget every cached :class:`RayTable` and kept :meth:`RayTable.grid` result (tests; after changing a tolerance).

    Returns
    -------
    None
    """
    _TABLES.clear()
    with _GRID_LOCK:
        _drop_kept_grids()


__all__ = ["RayTable", "ray_table", "camera_rays", "clear_cache", "is_pinhole", "TABLE_COARSE_STEP", "TABLE_TOLERANCE_PX",
           "FIELD_COARSE_STEP", "FIELD_TOLERANCE_PX", "GRID_CACHE_BYTES", "clear_grids", "forget"]
