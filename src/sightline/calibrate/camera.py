"""Intrinsic calibration of one camera from views of a planar target.

The route: per-view homographies → Zhang's closed form (K, poses; distortion 0) → the engine,
first with the distortion frozen, then with every free parameter of the chosen model. Parameters
in ``fix`` (plus the model's defaults, e.g. ``skew``) stay at their initial values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate import engine
from sightline.calibrate.engine import Block, EngineResult, Problem
from sightline.calibrate.zhang import homographies, poses_from_homographies, wide_angle_start, zhang_intrinsics
from sightline.errors import DegenerateGeometryError, ModelError, TooFewViewsError
from sightline.geometry.rotations import matrix_from_rotvec, rotvec_from_matrix, so3_left_jacobian
from sightline.models import CameraModel, get_spec
from sightline.models.raytable import is_pinhole
from sightline.observations import Observations

POSE_COLUMNS = ("rx", "ry", "rz", "tx", "ty", "tz")
#: a view needs this many features to take part in a calibration
MIN_POINTS_PER_VIEW = 6


@dataclass(frozen=True)
class CameraCalibration:
    """The result of :func:`calibrate_camera`."""

    model: CameraModel            #: the calibrated model
    std: dict                     #: parameter name -> standard deviation (0 for fixed ones)
    covariance: np.ndarray        #: covariance of the free intrinsic parameters
    covariance_names: tuple       #: their names
    rvecs: np.ndarray             #: (V, 3) R_cam_target of each used view, as rotation vectors
    tvecs: np.ndarray             #: (V, 3) t_cam_target
    pose_std: np.ndarray          #: (V, 6) standard deviations of (rvec, tvec)
    view_names: tuple             #: names of the used views
    rms: float                    #: sqrt(mean over points of |residual|²), px (cv2.calibrateCamera's rms)
    per_view_rms: np.ndarray      #: (V,) px
    residuals: np.ndarray         #: (N, 2) projected − observed, px
    view_index: np.ndarray        #: (N,) view of each residual
    pixels: np.ndarray            #: (N, 2) the observations
    fixed: tuple                  #: parameters held fixed
    rejected: tuple               #: (name, reason) of views not used
    sigma: float                  #: σ̂ per residual coordinate, px
    iterations: int
    converged: bool
    initial: CameraModel          #: the closed-form starting model
    engine: EngineResult = field(repr=False, default=None)
    feature_ids: np.ndarray = field(repr=False, default=None)  #: (N,) target feature id of each residual
    #: (2,) the board's parabolic warp ``(w_x, w_y)`` (target unit) when solved (``board_warp=True``), else None
    board_warp: np.ndarray = field(repr=False, default=None)
    board_warp_std: np.ndarray = field(repr=False, default=None)  #: (2,) its standard deviations

    def summary(self) -> dict:
        """A JSON-ready summary (parameters with std, rms, per-view rms)."""
        return {
            "model": self.model.name,
            "image_size": list(self.model.image_size),
            "parameters": self.model.as_dict(),
            "std": {k: float(v) for k, v in self.std.items()},
            "fixed": list(self.fixed),
            "rms_px": self.rms,
            "views": [{"name": n, "rms_px": float(r)} for n, r in zip(self.view_names, self.per_view_rms)],
            "rejected": [{"name": n, "reason": r} for n, r in self.rejected],
            "converged": self.converged,
            "iterations": self.iterations,
        } | ({} if self.board_warp is None else {
            "board_warp": {"x": float(self.board_warp[0]), "y": float(self.board_warp[1]),
                           "std": {"x": float(self.board_warp_std[0]), "y": float(self.board_warp_std[1])}}})


def _usable_views(obs: Observations):
    used, rejected = [], list(obs.rejected)
    for v in obs.views:
        if len(v) < MIN_POINTS_PER_VIEW:
            rejected.append((v.name, f"only {len(v)} features (need {MIN_POINTS_PER_VIEW})"))
            continue
        used.append(v)
    return used, rejected


#: the guess a wide-angle model starts from (before the 1-D focal search): parameter values
WIDE_GUESS = {"fisheye": {}, "ds": {"xi": 0.0, "alpha": 0.5}}


def initial_model(obs: Observations, model: str = "opencv5", views=None):
    """Closed-form starting values: Zhang's K (distortion 0) and per-view poses.

    Wide projections (``fisheye``, ``ds``: any model whose projection is not the pinhole) start
    from :func:`sightline.calibrate.zhang.wide_angle_start`: the pixels unwarped with an equidistant
    (``fisheye``) or ξ = 0, α = ½ (``ds``) guess centred in the image, its focal length found by a
    1-D search.

    Parameters
    ----------
    obs : Observations
        The detections.
    model : str
        A registered model name.
    views : sequence of View, optional
        The views to use (default all).

    Returns
    -------
    cam : CameraModel
        The starting model (distortion 0 / the wide guess).
    rvecs, tvecs : (V, 3) arrays
        Per-view ``R_cam_target`` (rotation vectors) and ``t_cam_target``.
    """
    views = obs.views if views is None else views
    if not is_pinhole(CameraModel.create(model, obs.image_size, fx=1.0, fy=1.0, cx=0.0, cy=0.0)):
        w, h = obs.image_size
        extra = WIDE_GUESS.get(model, {})

        def guess(f):
            return CameraModel.create(model, obs.image_size, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, **extra)

        f, Rs, tvecs = wide_angle_start(guess, [obs.target.points(v.ids)[:, :2] for v in views],
                                        [v.pixels for v in views])
        return guess(f), rotvec_from_matrix(Rs), tvecs
    Hs = homographies([obs.target.points(v.ids)[:, :2] for v in views], [v.pixels for v in views])
    K = zhang_intrinsics(Hs, obs.image_size, zero_skew=True)
    Rs, tvecs = poses_from_homographies(K, Hs)
    cam = CameraModel.create(model, obs.image_size, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
    rvecs = rotvec_from_matrix(Rs)
    return cam, rvecs, tvecs


#: columns of the board-warp block (:meth:`sightline.targets.planar.Checkerboard.warp_basis`)
WARP_COLUMNS = ("x", "y")


def _camera_problem(cam: CameraModel, target_points, pixels, view_index, rvecs, tvecs, warp_basis=None) -> Problem:
    rows = np.repeat(view_index, 2)
    names = cam.param_names
    P = len(names)
    N = len(view_index)
    V = len(rvecs)
    counts = np.bincount(view_index, minlength=V)
    # points grouped by view with equal counts (the usual case): per-view products by reshaping,
    # otherwise by gathering each point's view
    grouped = N > 0 and np.all(counts == counts[0]) and np.all(np.diff(view_index) >= 0)
    c = int(counts[0]) if grouped else 0

    flat_points = target_points

    def residuals(vals):
        m = cam.replace(vals["camera"])
        pose = vals["pose"]
        target_points = flat_points
        if warp_basis is not None:                               # the board's parabolic warp, along z
            target_points = flat_points.copy()
            target_points[:, 2] += warp_basis @ vals["warp"]
        # rotation matrices and SO(3) left Jacobians once per view (not once per point); the pose
        # Jacobian is chained here: dq/dr = -[R p]x J_l(r), and a row g of d uv/dq gives
        # g (-[R p]x) = (R p) x g.
        R = matrix_from_rotvec(pose[:, :3])
        Jl = so3_left_jacobian(pose[:, :3])
        if grouped:
            Rp = (target_points.reshape(V, c, 3) @ np.swapaxes(R, 1, 2)).reshape(N, 3)
            q = (Rp.reshape(V, c, 3) + pose[:, None, 3:]).reshape(N, 3)
        else:
            Rp = np.einsum("nij,nj->ni", R[view_index], target_points)
            q = Rp + pose[view_index, 3:]
        uv, J = m.project(q, jacobians=True)
        dq = J.points                                            # (N, 2, 3)
        a = Rp[:, None, :]
        cr = np.stack([a[..., 1] * dq[..., 2] - a[..., 2] * dq[..., 1], a[..., 2] * dq[..., 0] - a[..., 0] * dq[..., 2],
                       a[..., 0] * dq[..., 1] - a[..., 1] * dq[..., 0]], axis=-1)  # (R p) x g, row by row
        J_pose = np.empty((N, 2, 6))
        J_pose[:, :, :3] = (cr.reshape(V, 2 * c, 3) @ Jl).reshape(N, 2, 3) if grouped else cr @ Jl[view_index]
        J_pose[:, :, 3:] = dq
        jac = {"camera": J.intrinsics.reshape(-1, P), "pose": J_pose.reshape(-1, 6)}
        if warp_basis is not None:                               # d uv / d z_board = dq R e_z
            dz = np.einsum("nij,nj->ni", dq, R[view_index][:, :, 2])
            jac["warp"] = (dz[:, :, None] * warp_basis[:, None, :]).reshape(-1, 2)
        return (uv - pixels).reshape(-1), jac

    blocks = [Block("camera", cam.params, names), Block("pose", np.c_[rvecs, tvecs], POSE_COLUMNS, per_item=True)]
    if warp_basis is not None:
        blocks.append(Block("warp", np.zeros(2), WARP_COLUMNS))
    return Problem(blocks, residuals, row_items={"pose": rows}, row_dim=2, groups=view_index)


def _warp_folded(res: EngineResult, keep) -> EngineResult:
    """The engine result with the board warp folded into the pose gains (for the pose covariance).

    Each pose moves as ``δL_k = −X_c δc − X_w δw + e_k``. Writing the warp as its regression on the
    intrinsics plus an independent part, ``δw = A δc + η`` (``A = Σ_wc Σ_cc⁻¹``, ``Cov η = Σ_ww −
    A Σ_cw``), gives the gain ``X_c + X_w A`` on the intrinsics alone and adds ``X_w Cov(η) X_wᵀ`` to
    each pose's conditional covariance: exact per view; the correlation that η induces between
    views is not kept.
    """
    import dataclasses

    if "pose" not in res.item_gain:
        return res
    drop = [i for i in range(len(res.covariance_names)) if i not in keep]
    S = res.covariance
    Scc, Swc, Sww = S[np.ix_(keep, keep)], S[np.ix_(drop, keep)], S[np.ix_(drop, drop)]
    A = np.linalg.lstsq(Scc, Swc.T, rcond=None)[0].T                     # (w, c)
    Seta = Sww - A @ Swc.T
    X = res.item_gain["pose"]
    Xc, Xw = X[..., keep], X[..., drop]
    gain = dict(res.item_gain, pose=Xc + Xw @ A)
    cond = dict(res.item_conditional, pose=res.item_conditional["pose"] + Xw @ Seta @ np.swapaxes(Xw, -1, -2))
    return dataclasses.replace(res, item_gain=gain, item_conditional=cond)


def calibrate_camera(obs: Observations, model: str = "opencv5", fix=(), free=(), loss: str = "linear",
                     loss_scale: float = 1.0, initial: CameraModel | None = None,
                     solver: str = "lm", board_warp: bool = False) -> CameraCalibration:
    """Calibrate one camera from planar-target observations.

    Parameters
    ----------
    obs : detections of a planar target in several views.
    model : registered model name (``pinhole``, ``opencv5``, ...).
    fix : parameter names held at their initial value (in addition to the model's defaults).
    free : model defaults to release (e.g. ``("skew",)``).
    loss : ``linear`` or a robust loss (``huber``, ``cauchy``, ``soft_l1``) with scale ``loss_scale`` px.
    loss_scale : the robust loss's scale, px.
    initial : optional starting model (else Zhang's closed form).
    solver : the engine's solver (``lm``).
    board_warp : also solve mrcal's two-parameter parabolic board warp (``z = w_x (1 − x_n²) +
        w_y (1 − y_n²)``, :meth:`~sightline.targets.planar.Checkerboard.warp_basis`), jointly, from
        zero; reported in ``board_warp`` / ``board_warp_std``. Off by default (a flat board).

    Returns
    -------
    CameraCalibration

    Raises
    ------
    TooFewViewsError : fewer than 3 usable views.
    DegenerateGeometryError : views that do not determine the intrinsics (all parallel, ...).
    """
    with engine.blas_threads():
        return _calibrate_camera(obs, model, fix, free, loss, loss_scale, initial, solver, board_warp)


def _calibrate_camera(obs, model, fix, free, loss, loss_scale, initial, solver, board_warp=False):
    spec = get_spec(model)
    bad = [p for p in list(fix) + list(free) if p not in spec.param_names]
    if bad:
        raise ModelError(f"model {model!r} has no parameter(s) {', '.join(bad)}; it has {' '.join(spec.param_names)}")
    fixed = tuple(p for p in spec.param_names if (p in fix) or (p in spec.default_fixed and p not in free))
    views, rejected = _usable_views(obs)
    if len(views) < 3:
        raise TooFewViewsError(f"calibration needs at least 3 usable views, got {len(views)}"
                               + (f" ({len(rejected)} rejected)" if rejected else ""))
    cam0, rvecs, tvecs = initial_model(obs, model, views)
    if initial is not None:
        cam0 = initial.convert(model) if initial.name != model else initial
    sub = Observations(obs.target, obs.image_size, tuple(views))
    vidx, pts, px = sub.stacked()
    basis = None
    if board_warp:
        if not hasattr(obs.target, "warp_basis"):
            raise ModelError(f"--board-warp needs a grid target, not {type(obs.target).__name__}")
        basis = obs.target.warp_basis(np.concatenate([v.ids for v in views]))
    problem = _camera_problem(cam0, pts, px, vidx, rvecs, tvecs, basis)
    # from Zhang's start the full model converges directly (as OpenCV's does); a distortion-free
    # warm-up solve was tried and only cost iterations. Everything free that is not fixed; ftol 1e-10
    # converges the parameters to ~1e-5 of their std.
    res = problem.solve(fix=[f"camera.{p}" for p in fixed], loss=loss,
                        loss_scale=loss_scale, solver=solver, ftol=1e-10)
    cam = cam0.replace(res.values["camera"])
    if not np.all(np.isfinite(res.covariance)) or (res.n_free and res.sigma != res.sigma):
        raise DegenerateGeometryError("the calibration is undetermined (too few points for the free parameters)")
    std = dict(zip(cam.param_names, map(float, res.std["camera"])))
    pose = res.values["pose"]
    keep = [i for i, n in enumerate(res.covariance_names) if n.startswith("camera.")]  # the intrinsics' marginal
    if basis is not None:
        res = _warp_folded(res, keep)
    return CameraCalibration(
        model=cam, std=std, covariance=res.covariance[np.ix_(keep, keep)],
        covariance_names=tuple(res.covariance_names[i].split(".", 1)[1] for i in keep),
        rvecs=pose[:, :3].copy(), tvecs=pose[:, 3:].copy(), pose_std=res.std["pose"].copy(),
        view_names=tuple(v.name for v in views), rms=res.rms, per_view_rms=res.group_rms,
        residuals=res.residuals.reshape(-1, 2), view_index=vidx, pixels=px, fixed=fixed,
        rejected=tuple(rejected), sigma=res.sigma, iterations=res.iterations,
        converged=res.converged, initial=cam0, engine=res,
        feature_ids=np.concatenate([v.ids for v in views]),
        board_warp=None if basis is None else res.values["warp"].copy(),
        board_warp_std=None if basis is None else res.std["warp"].copy())
