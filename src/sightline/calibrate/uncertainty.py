"""Projection uncertainty of a calibrated camera, and the pixel noise measured without a model.

**What is measured.** A calibration's parameters are uncertain because the corners it was fitted to
are noisy. What a user needs is not the std of ``k2`` but where a point of the world lands in the
image: the std (px) of the projection of a *fixed* 3D point at range ``d``, over the image. As in
mrcal, the point is fixed not in the camera frame (which is itself only defined by the solve) but
relative to the calibration boards: a solve ``θ = (intrinsics g, board poses L_1..L_V)`` maps a
point ``p`` given in the camera frame of the solution to each board's frame, ``b_k = T_k⁻¹ p``;
a perturbed solve ``θ'`` maps those board points back, ``p' = mean_k T'_k b_k`` (the camera frame
of ``θ'`` relative to the *mean* of the boards), and projects them with its intrinsics,
``q' = project(g', p')``. The drift of the camera frame relative to the boards is so part of the
uncertainty, as it is part of the error of any later use (a rig, a measurement).

**Propagation.** To first order ``δq = J_g δg + Σ_k J_k δL_k`` with ``J_k = (∂q/∂p)(∂(T_k b_k)/∂L_k)/V``,
and the covariance of ``(g, L)`` is the full inverse normal matrix of the solve (intrinsics and
every pose, all coupled). The engine's Schur complement gives it exactly in a factored form:
``δL_k = −X_k δg + e_k`` with ``X_k = V_k⁻¹ W_kᵀ`` and the ``e_k`` independent of ``δg`` and of each
other, ``Cov(e_k) = σ̂² V_k⁻¹`` (:attr:`EngineResult.item_gain`, :attr:`EngineResult.item_conditional`).
Hence ``Cov(q) = M Σ_g Mᵀ + Σ_k J_k Cov(e_k) J_kᵀ`` with ``M = J_g − Σ_k J_k X_k``: no
``(9 + 6V)²`` matrix is ever formed, and the camera file only keeps, per view, the 6×n gain and the
6×6 conditional covariance (``"pose_covariance"``).

**Noise.** The covariance is scaled by the fit's σ̂ (the residual std). A wrong model inflates σ̂;
:func:`pixel_noise` measures the corner noise without any camera model instead: over every 5×5
patch of neighbouring corners of one view it fits a bivariate quartic in the grid indices (the
image of a smooth lens and a flat board is smooth at the scale of a few squares) and takes the
residual variance per degree of freedom. Noise-free projections through a strongly distorted
opencv5 camera (k1 = −0.28) give 0.002 px; the OpenCV left set gives 0.047 px where the opencv5
fit's σ̂ is 0.117 px.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import ShapeError, SightlineError
from sightline.geometry.pose import POSE_COLUMNS
from sightline.geometry.rotations import matrix_from_rotvec
from sightline.models import CameraModel

#: the ``"pose_covariance"`` block of a camera file has this ``"form"``
FILE_FORM = "gain-conditional/1"


class MissingCovarianceError(SightlineError):
    """The calibration (or camera file) lacks the covariance that the uncertainty needs."""


class UncertaintyInputError(SightlineError):
    """A bad argument to an uncertainty computation (distance, grid, noise)."""


# ------------------------------------------------------------------------------------------ the solve
@dataclass(frozen=True, eq=False)
class SolveCovariance:
    """What the projection uncertainty needs of a solve (from a calibration or a camera file).

    Made by :func:`solve_covariance`; the per-view blocks let a point fixed to the boards carry the pose
    uncertainty into the image, not only that of the intrinsics.

    Parameters
    ----------
    model : CameraModel
        The calibrated model.
    names : tuple of str
        The free intrinsic parameters, in the order of ``covariance``.
    covariance : (n, n) ndarray
        Covariance of the free intrinsics (scaled by ``sigma``).
    rvecs, tvecs : (V, 3) ndarray
        Board poses ``R_cam_target`` (rotation vectors), ``t_cam_target``.
    gain : (V, 6, n) ndarray
        ``X_k``: to first order the pose of view k moves as ``δL_k = −X_k δg + e_k``.
    conditional : (V, 6, 6) ndarray
        ``Cov(e_k)`` (scaled by ``sigma``).
    sigma : float
        The pixel noise (px per coordinate) the covariances are scaled with (the fit's σ̂).
    noise_px : float or None
        The model-free pixel noise measured on the observations (:func:`pixel_noise`), if known.
    """

    model: CameraModel
    names: tuple
    covariance: np.ndarray
    rvecs: np.ndarray
    tvecs: np.ndarray
    gain: np.ndarray
    conditional: np.ndarray
    sigma: float
    noise_px: float | None = None

    def __post_init__(self):
        n, V = len(self.names), len(self.rvecs)
        shapes = {"covariance": (n, n), "rvecs": (V, 3), "tvecs": (V, 3), "gain": (V, 6, n),
                  "conditional": (V, 6, 6)}
        for key, shape in shapes.items():
            a = np.asarray(getattr(self, key), float)
            if a.shape != shape:
                raise ShapeError(f"pose covariance: {key} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, key, a)
        unknown = [p for p in self.names if p not in self.model.param_names]
        if unknown:
            raise ShapeError(f"covariance names {unknown} are not parameters of model {self.model.name}")
        if not (np.isfinite(self.covariance).all() and np.isfinite(self.gain).all()
                and np.isfinite(self.conditional).all()):
            raise MissingCovarianceError("the calibration's covariance is not finite (an unobservable parameter); "
                                         "no projection uncertainty can be given")

    @property
    def n_views(self) -> int:
        """Number of board views of the solve."""
        return len(self.rvecs)

    def scaled(self, sigma: float) -> "SolveCovariance":
        """The same solve with the covariances rescaled to pixel noise ``sigma`` (px per coordinate).

        Parameters
        ----------
        sigma : float
            The noise to assume, > 0.

        Returns
        -------
        SolveCovariance
        """
        sigma = float(sigma)
        if not (np.isfinite(sigma) and sigma > 0):
            raise UncertaintyInputError(f"pixel noise must be a positive number of px, got {sigma!r}")
        if not (self.sigma > 0):
            raise MissingCovarianceError("the solve's own sigma is 0 (an exact fit): cannot rescale its covariance")
        f = (sigma / self.sigma) ** 2
        return SolveCovariance(self.model, self.names, self.covariance * f, self.rvecs, self.tvecs, self.gain,
                               self.conditional * f, sigma, self.noise_px)

    def to_dict(self) -> dict:
        """The camera file's ``"pose_covariance"`` block (plain lists).

        Returns
        -------
        dict
            ``{"form", "names", "intrinsics", "sigma_px", "noise_px", "views": [{"gain", "conditional"}]}``.
        """
        return {"form": FILE_FORM, "names": list(POSE_COLUMNS), "intrinsics": list(self.names),
                "sigma_px": float(self.sigma), "noise_px": None if self.noise_px is None else float(self.noise_px),
                "views": [{"gain": g.tolist(), "conditional": c.tolist()} for g, c in zip(self.gain, self.conditional)]}


def _poses_of(calibration):
    """(rvecs (V, 3), tvecs (V, 3)) of a calibration: ``rvecs``/``tvecs`` arrays or ``poses`` (Pose values)."""
    rv, tv = getattr(calibration, "rvecs", None), getattr(calibration, "tvecs", None)
    if rv is not None and tv is not None:
        return np.asarray(rv, float).reshape(-1, 3), np.asarray(tv, float).reshape(-1, 3)
    poses = getattr(calibration, "poses", None)
    if poses is None:
        raise MissingCovarianceError(f"{type(calibration).__name__} has no board poses (rvecs/tvecs or poses)")
    return (np.array([np.asarray(p.rvec, float) for p in poses]).reshape(-1, 3),
            np.array([np.asarray(p.t, float) for p in poses]).reshape(-1, 3))


def solve_covariance(calibration, noise_px: float | None = None) -> SolveCovariance:
    """The :class:`SolveCovariance` of a calibration result or of a camera file.

    Parameters
    ----------
    calibration : CameraCalibration, CameraFile or SolveCovariance
        A result of :func:`sightline.calibrate.calibrate_camera` (its engine result holds the
        factored covariance), or a camera file read by :func:`sightline.io.read_camera` that has a
        ``"pose_covariance"`` block.
    noise_px : float, optional
        Attach this measured pixel noise (see :func:`pixel_noise`).

    Returns
    -------
    SolveCovariance

    Raises
    ------
    MissingCovarianceError
        The calibration or file lacks the covariance of the poses (an older camera file, a solve
        run without uncertainty).
    """
    if isinstance(calibration, SolveCovariance):
        sc = calibration
    elif hasattr(calibration, "pose_covariance") and hasattr(calibration, "views"):     # a CameraFile
        sc = _from_camera_file(calibration)
    else:
        res = getattr(calibration, "engine", None)
        if res is None or "pose" not in getattr(res, "item_gain", {}):
            raise MissingCovarianceError("the calibration holds no covariance of its poses (solved without "
                                         "uncertainty, or by a solver path that does not factor it)")
        rv, tv = _poses_of(calibration)
        gain, cond = res.item_gain["pose"], res.item_conditional["pose"]
        if gain.shape[0] != len(rv) or gain.shape[1] != 6:
            raise MissingCovarianceError("the calibration's pose covariance does not cover every pose (fixed views?)")
        sc = SolveCovariance(calibration.model, tuple(calibration.covariance_names), calibration.covariance, rv, tv,
                             gain, cond, float(calibration.sigma))
    if noise_px is not None:
        sc = SolveCovariance(sc.model, sc.names, sc.covariance, sc.rvecs, sc.tvecs, sc.gain, sc.conditional, sc.sigma,
                             float(noise_px))
    return sc


def _from_camera_file(cf) -> SolveCovariance:
    where = cf.path if cf.path is not None else "the camera file"
    block = cf.pose_covariance
    if block is None or cf.covariance is None:
        missing = "\"pose_covariance\"" if block is None else "\"covariance\""
        raise MissingCovarianceError(f"{where} has no {missing} (written by an older sightline or another tool); "
                                     "recalibrate with this sightline to get the projection uncertainty")
    if not cf.views or len(cf.views) != len(block["gain"]):
        raise MissingCovarianceError(f"{where}: \"pose_covariance\" has {len(block['gain'])} views but the file "
                                     f"has {len(cf.views)} poses")
    names = tuple(cf.covariance["names"])
    if tuple(block["intrinsics"]) != names:
        raise MissingCovarianceError(f"{where}: \"pose_covariance\" is over intrinsics {list(block['intrinsics'])} "
                                     f"but \"covariance\" over {list(names)}")
    return SolveCovariance(cf.model, names, cf.covariance["matrix"], np.array([v.rvec for v in cf.views]),
                           np.array([v.tvec for v in cf.views]), block["gain"], block["conditional"],
                           block["sigma_px"], block.get("noise_px"))


def pose_covariance_block(calibration, target=None) -> dict | None:
    """The ``"pose_covariance"`` block to write into a camera file, or None if there is none.

    Parameters
    ----------
    calibration : CameraCalibration
        The result to describe.
    target : planar grid target, optional
        With it (and the calibration's feature ids), the model-free pixel noise is measured and kept
        (``noise_px``).

    Returns
    -------
    dict or None
    """
    try:
        sc = solve_covariance(calibration)
    except MissingCovarianceError:
        return None
    noise = None
    ids = getattr(calibration, "feature_ids", None)
    if target is not None and ids is not None:
        try:
            noise = pixel_noise_of(target, calibration.view_index, ids, calibration.pixels).sigma_px
        except SightlineError:
            noise = None
    return solve_covariance(sc, noise).to_dict()


# ------------------------------------------------------------------------------------------ propagation
def _check_distance(distance) -> float:
    if distance is None:
        return np.inf
    try:
        d = float(distance)
    except (TypeError, ValueError):
        raise UncertaintyInputError(f"distance must be a number (target units, e.g. mm), got {distance!r}") from None
    if not d > 0:
        raise UncertaintyInputError(f"distance must be > 0 (target units, e.g. mm; inf for points at infinity), "
                                    f"got {distance!r}")
    return d


def grid_pixels(image_size, grid=(16, 12)) -> np.ndarray:
    """Cell centres (H_cells, W_cells, 2) of a ``grid = (W_cells, H_cells)`` partition of the image.

    Parameters
    ----------
    image_size : (width, height)
    grid : (W_cells, H_cells), each >= 1

    Returns
    -------
    (H_cells, W_cells, 2) ndarray of (x, y) pixels (pixel-centre origin).
    """
    try:
        gw, gh = (int(g) for g in grid)
    except (TypeError, ValueError):
        raise UncertaintyInputError(f"grid must be (W_cells, H_cells), got {grid!r}") from None
    if gw < 1 or gh < 1:
        raise UncertaintyInputError(f"grid cells must be >= 1, got {grid!r}")
    w, h = image_size
    xs = (np.arange(gw) + 0.5) * w / gw - 0.5
    ys = (np.arange(gh) + 0.5) * h / gh - 0.5
    X, Y = np.meshgrid(xs, ys)
    return np.stack([X, Y], -1)


def _free_index(model: CameraModel, names) -> np.ndarray:
    return np.array([model.param_names.index(n) for n in names], dtype=int)


def projection_jacobians(solve: SolveCovariance, pixels, distance=None):
    """First-order sensitivities of the projection of fixed points (see the module docstring).

    Parameters
    ----------
    solve : SolveCovariance
    pixels : (N, 2) pixels whose points (range ``distance`` along their ray) are followed.
    distance : float or None
        Range of the points along their rays, target units; None or inf: points at infinity.

    Returns
    -------
    M : (N, 2, n)
        ``J_g − Σ_k J_k X_k``: effect of the intrinsics, pose coupling included.
    Jk : (N, V, 2, 6)
        ``J_k``: effect of each view's pose through the mean-of-boards frame.
    Jg : (N, 2, n)
        The intrinsics alone at a fixed camera-frame point.
    """
    d = _check_distance(distance)
    model = solve.model
    q = np.asarray(pixels, float).reshape(-1, 2)
    v = model.unproject(q)
    if not np.isfinite(v).all():
        raise UncertaintyInputError("some pixels cannot be unprojected by the model (outside its valid field)")
    finite = np.isfinite(d)
    p = v * d if finite else v
    R = matrix_from_rotvec(solve.rvecs)                                   # (V, 3, 3)
    t = solve.tvecs if finite else np.zeros_like(solve.tvecs)
    b = np.einsum("vji,nvj->nvi", R, p[:, None, :] - t[None])            # board-frame points R_kᵀ (p − t_k)
    V = solve.n_views
    _, J = model.project(b, solve.rvecs[None], t[None], jacobians=True)
    Jk = J.pose / V                                                       # (N, V, 2, 6)
    if not finite:
        Jk = Jk.copy()
        Jk[..., 3:] = 0.0                                                 # a direction does not translate
    _, J0 = model.project(p, jacobians=True)
    Jg = J0.intrinsics[..., _free_index(model, solve.names)]             # (N, 2, n)
    M = Jg - np.einsum("nvij,vjk->nik", Jk, solve.gain)
    return M, Jk, Jg


def projection_covariance(solve, pixels, distance=None, sigma: float | None = None) -> np.ndarray:
    """Covariance (N, 2, 2), px², of the projection of the fixed points seen at ``pixels``.

    Parameters
    ----------
    solve : SolveCovariance, CameraCalibration or CameraFile
    pixels : (N, 2)
    distance : float or None
        Range along the rays (target units); None or inf: at infinity.
    sigma : float, optional
        Pixel noise to assume (px per coordinate) instead of the fit's σ̂.

    Returns
    -------
    (N, 2, 2) ndarray
    """
    sc = solve_covariance(solve)
    if sigma is not None:
        sc = sc.scaled(sigma)
    M, Jk, _ = projection_jacobians(sc, pixels, distance)
    C = M @ sc.covariance @ np.swapaxes(M, 1, 2)
    C = C + np.einsum("nvij,vjk,nvlk->nil", Jk, sc.conditional, Jk)
    return 0.5 * (C + np.swapaxes(C, 1, 2))


def std_of_covariance(C, how: str = "worst") -> np.ndarray:
    """Scalar std (px) of 2×2 covariances: ``"worst"`` direction (sqrt of the larger eigenvalue) or ``"rms"``.

    Parameters
    ----------
    C : (..., 2, 2)
    how : "worst" or "rms" (``sqrt(trace / 2)``, the rms over the two coordinates)

    Returns
    -------
    (...) ndarray
    """
    C = np.asarray(C, float)
    if how == "rms":
        return np.sqrt(np.maximum(0.5 * (C[..., 0, 0] + C[..., 1, 1]), 0))
    if how == "worst":
        return np.sqrt(np.maximum(np.linalg.eigvalsh(C)[..., -1], 0))
    raise UncertaintyInputError(f"how must be 'worst' or 'rms', got {how!r}")


def projection_uncertainty(calibration, distance=None, grid=(16, 12), how: str = "worst", sigma: float | None = None):
    """Std (px) of the projection of a fixed point at range ``distance``, over the image.

    Parameters
    ----------
    calibration : CameraCalibration, CameraFile or SolveCovariance
        Needs the covariance of intrinsics and poses (camera files written by this sightline).
    distance : float or None
        Range of the point along each cell's ray, in the target's unit (mm); None or inf: at infinity.
    grid : (W_cells, H_cells)
        The image is cut into these cells; the std is evaluated at each cell centre.
    how : "worst" (std in the worst direction, mrcal's default) or "rms" (sqrt of half the trace).
    sigma : float, optional
        Pixel noise (px) to scale the covariance with instead of the fit's σ̂ (e.g. the measured
        :func:`pixel_noise`).

    Returns
    -------
    std : (H_cells, W_cells) ndarray, px
    stats : dict
        ``median_px``, ``p95_px``, ``max_px``, ``min_px`` over the cells, the ``distance``, the ``grid``,
        ``how`` and the ``sigma_px`` the covariance was scaled with.

    Raises
    ------
    MissingCovarianceError
        No covariance of the poses (old camera file).
    UncertaintyInputError
        ``distance`` <= 0, a bad grid or ``how``.
    """
    d = _check_distance(distance)
    sc = solve_covariance(calibration)
    if sigma is not None:
        sc = sc.scaled(sigma)
    px = grid_pixels(sc.model.image_size, grid)
    C = projection_covariance(sc, px.reshape(-1, 2), d)
    std = std_of_covariance(C, how).reshape(px.shape[:2])
    stats = {"median_px": float(np.median(std)), "p95_px": float(np.percentile(std, 95)),
             "max_px": float(std.max()), "min_px": float(std.min()),
             "distance": None if not np.isfinite(d) else d, "grid": [int(px.shape[1]), int(px.shape[0])],
             "how": how, "sigma_px": float(sc.sigma)}
    return std, stats


def project_fixed_points(calibration, points, ref_rvecs, ref_tvecs) -> np.ndarray:
    """Where ``calibration`` projects points fixed relative to the mean of the boards.

    The points are given in a reference camera frame in which the same boards (same views, same
    order) had the poses ``ref_rvecs``/``ref_tvecs`` (e.g. the truth, or another solve). Each point
    is taken into every board's frame, brought back through the calibration's own pose of that
    board, averaged over the boards and projected: the ``q'`` of the module docstring. Used to
    check the uncertainty by Monte Carlo.

    Parameters
    ----------
    calibration : CameraCalibration (or anything with ``model`` and the poses)
    points : (N, 3) reference camera frame; a point with a 4th column 0 (N, 4) is a direction.
    ref_rvecs, ref_tvecs : (V, 3)

    Returns
    -------
    (N, 2) pixels
    """
    rv, tv = _poses_of(calibration)
    Rr = matrix_from_rotvec(np.asarray(ref_rvecs, float))
    tr = np.asarray(ref_tvecs, float)
    if len(Rr) != len(rv):
        raise ShapeError(f"{len(Rr)} reference poses for a calibration of {len(rv)} views")
    P = np.asarray(points, float)
    w = np.ones(len(P)) if P.shape[1] == 3 else P[:, 3]
    P = P[:, :3]
    b = np.einsum("vji,nvj->nvi", Rr, P[:, None, :] - w[:, None, None] * tr[None])
    Rn = matrix_from_rotvec(rv)
    p = np.einsum("vij,nvj->nvi", Rn, b) + w[:, None, None] * tv[None]
    return calibration.model.project(p.mean(axis=1))


# ------------------------------------------------------------------------------------------ noise
@dataclass(frozen=True)
class NoiseEstimate:
    """The corner noise measured by :func:`pixel_noise`.

    Parameters
    ----------
    sigma_px : float
        Std per pixel coordinate, px.
    patches : int
        Number of corner patches used.
    dof : int
        Degrees of freedom of the estimate (per coordinate and patch, summed).
    patch : int
        Patch side (corners).
    degree : int
        Degree of the local polynomial.
    """

    sigma_px: float
    patches: int
    dof: int
    patch: int
    degree: int


def _patch_projector(k: int, deg: int):
    a, b = np.meshgrid(np.arange(k) - (k - 1) / 2, np.arange(k) - (k - 1) / 2, indexing="ij")
    a, b = a.ravel(), b.ravel()
    A = np.stack([a**i * b**j for i in range(deg + 1) for j in range(deg + 1 - i)], 1)
    return np.eye(k * k) - A @ np.linalg.pinv(A), k * k - A.shape[1]


#: windows per block of :func:`pixel_noise_of` (its two (k², 2 × windows) arrays stay a few MB)
NOISE_BLOCK_WINDOWS = 8192


def pixel_noise_of(target, view_index, ids, pixels) -> NoiseEstimate:
    """:func:`pixel_noise` on stacked arrays (view index, feature ids, pixels), for a grid target.

    Parameters
    ----------
    target : a planar grid target (``cols``, ``rows``; row-major ids)
    view_index : (N,) int
    ids : (N,) int
    pixels : (N, 2)

    Returns
    -------
    NoiseEstimate
    """
    cols, rows = getattr(target, "cols", None), getattr(target, "rows", None)
    if cols is None or rows is None:
        raise UncertaintyInputError(f"the model-free noise estimate needs a grid target (checkerboard, dots), "
                                    f"got {getattr(target, 'kind', type(target).__name__)}")
    view_index = np.asarray(view_index, int)
    ids = np.asarray(ids, int)
    pixels = np.asarray(pixels, float)
    # every view's grid in one (V, rows, cols, 2) array (NaN where a feature is missing), views
    # numbered 0.. in the order of their index values
    if view_index.size:
        order = np.zeros(int(view_index.max() - view_index.min()) + 1, bool)
        order[view_index - view_index.min()] = True
        slot = np.cumsum(order) - 1                                   # index value -> grid slot
        g = np.full((int(order.sum()), rows, cols, 2), np.nan)
        r, c = np.divmod(ids, cols)
        g[slot[view_index - view_index.min()], r, c] = pixels
    else:
        g = np.full((0, rows, cols, 2), np.nan)
    for k, deg in ((5, 4), (4, 3), (3, 2)):
        if cols < k or rows < k:
            continue
        P, dof = _patch_projector(k, deg)
        # the complete k×k windows of every grid (from the integral image of the found features),
        # then their pixels in one gather, (n, k², 2), corner order a (col) major
        S = np.zeros((g.shape[0], rows + 1, cols + 1))
        S[:, 1:, 1:] = np.isfinite(g).all(-1).cumsum(1).cumsum(2)
        full = (S[:, k:, k:] - S[:, :-k, k:] - S[:, k:, :-k] + S[:, :-k, :-k]) == k * k
        npatch = int(np.count_nonzero(full))
        if npatch:
            # a block of views at a time, every window's pixels as the columns of one (k², 2n) matrix
            # (corner j at row offset j % k, column offset j // k; windows in (view, row, col) order,
            # then x, y), from k² shifted slices of the grids; then one product, not n small ones
            rn, cn = rows - k + 1, cols - k + 1
            step = max(1, NOISE_BLOCK_WINDOWS // (rn * cn))
            X = np.empty((k * k, min(step, g.shape[0]), rn, cn, 2))
            ss = 0.0
            for v0 in range(0, g.shape[0], step):
                v1 = min(g.shape[0], v0 + step)
                Xb = X[:, :v1 - v0]
                for j in range(k * k):
                    Xb[j] = g[v0:v1, j % k:j % k + rn, j // k:j // k + cn]
                Xb = Xb.reshape(k * k, -1, 2)
                fb = full[v0:v1].reshape(-1)
                nb = int(np.count_nonzero(fb))
                if nb < Xb.shape[1]:
                    Xb = Xb[:, fb]
                res = P @ Xb.reshape(k * k, 2 * nb)
                ss += float(np.einsum("ij,ij->", res, res))
            total = 2 * dof * npatch
            return NoiseEstimate(float(np.sqrt(ss / total)), npatch, total, k, deg)
    raise UncertaintyInputError("no complete patch of neighbouring corners in any view: cannot measure the noise "
                                "without a model")


def pixel_noise(observations) -> NoiseEstimate:
    """Corner noise (px) measured without a camera model, from the smoothness of each view's grid.

    Over every complete 5×5 patch of neighbouring features (4×4, 3×3 on smaller boards) a bivariate
    polynomial of degree 4 (3, 2) in the grid indices is fitted to the pixel positions; the residual
    sum of squares over the residual degrees of freedom is the noise variance per coordinate. It
    needs no camera model (only a lens that is smooth over a few squares), so a wrong model cannot
    inflate it; it does not see errors that are smooth over the board (an unflat board, a smooth
    detector bias), which the cross-validation then shows.

    Parameters
    ----------
    observations : Observations of a planar grid target

    Returns
    -------
    NoiseEstimate
    """
    if not observations.views:
        raise UncertaintyInputError("no views to measure the noise on")
    vidx = np.concatenate([np.full(len(v), i) for i, v in enumerate(observations.views)])
    ids = np.concatenate([v.ids for v in observations.views])
    px = np.concatenate([v.pixels for v in observations.views])
    return pixel_noise_of(observations.target, vidx, ids, px)
