"""Intrinsic calibration of one camera from views of a planar target.

The route: per-view homographies → Zhang's closed form (K, poses; distortion 0) → the engine,
first with the distortion frozen, then with every free parameter of the chosen model. Parameters
in ``fix`` (plus the model's defaults, e.g. ``skew``) stay at their initial values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline._docs import fill
from sightline.calibrate import engine
from sightline.calibrate.engine import Block, EngineResult, Problem
from sightline.calibrate.result import poses_from_vectors
from sightline.calibrate.zhang import homographies, poses_from_homographies, wide_angle_start, zhang_intrinsics
from sightline.errors import DegenerateGeometryError, ModelError, TooFewViewsError
from sightline.geometry.pose import POSE_COLUMNS
from sightline.geometry.rotations import matrix_from_rotvec, rotvec_from_matrix, so3_left_jacobian
from sightline.models import CameraModel, fused, get_spec
from sightline.models.raytable import is_pinhole
from sightline.observations import Observations
from sightline.geometry.arrays import checked

#: a view needs this many features to take part in a calibration
MIN_POINTS_PER_VIEW = 6


@fill
@dataclass(frozen=True)
class CameraCalibration:
    """The result of :func:`calibrate_camera` (a :class:`sightline.calibrate.result.CalibrationResult`).

    Parameters
    ----------
    %(calibrated_model_std)s
    covariance : ndarray
        Covariance of the free intrinsic parameters, named by ``covariance_names``.
    covariance_names : tuple of str
    %(poses_used_views)s
    pose_std : ndarray
        (V, 6) standard deviations of each pose's ``(rvec, t)``.
    view_names : tuple of str
    rms : float
        sqrt(mean over points of |residual|²), px (cv2.calibrateCamera's rms).
    per_view_rms : ndarray
        (V,) px.
    residuals, view_index, pixels : ndarray
        (N, 2) projected − observed px, (N,) view of each residual, (N, 2) the observations.
    fixed : tuple of str
    rejected : tuple
        (name, reason) of views not used.
    sigma : float
        σ̂ per residual coordinate, px.
    iterations : int
    converged : bool
    initial : CameraModel
        The closed-form starting model.
    engine : EngineResult
        The engine's result of the solve.
    feature_ids : ndarray
        (N,) the target feature id behind each row of ``residuals``.
    board_warp, board_warp_std : ndarray or None
        (2,) mrcal's parabolic board warp (x, y) in the target's unit and its 1-sigma std; None unless
        :func:`calibrate_camera` was asked for ``board_warp``.
    """

    model: CameraModel            #: the calibrated model
    std: dict                     #: parameter name -> standard deviation (0 for fixed ones)
    covariance: np.ndarray        #: covariance of the free intrinsic parameters
    covariance_names: tuple       #: their names
    poses: tuple                  #: Pose cam_from_target of each used view
    pose_std: np.ndarray          #: (V, 6) standard deviations of (rvec, tvec)
    view_names: tuple             #: names of the used views
    rms: float                    #: sqrt(mean over points of |residual|²), px (cv2.calibrateCamera's rms)
    per_view_rms: np.ndarray      #: (V,) px
    residuals: np.ndarray         #: (N, 2) projected − observed, px
    view_index: np.ndarray        #: (N,) view of each residual
    pixels: np.ndarray            #: (N, 2) the observations
    fixed: tuple                  #: parameters held fixed
    rejected: tuple               #: (name, reason) of views not used
    sigma: float                  #: σ̂ per residual coordinate, px (of sqrt(w)-weighted residuals with weights)
    iterations: int
    converged: bool
    initial: CameraModel          #: the closed-form starting model
    engine: EngineResult = field(repr=False, default=None)
    feature_ids: np.ndarray = field(repr=False, default=None)  #: (N,) target feature id of each residual
    board_warp: np.ndarray | None = None       #: (2,) mrcal's parabolic warp (x, y), target unit; None if not solved
    board_warp_std: np.ndarray | None = None   #: (2,) its standard deviations

    def to_dict(self) -> dict:
        """A JSON-ready summary.

        Returns
        -------
        dict
            Model name, image size, parameters with std, fixed ones, rms, per-view rms, rejected
            views, convergence.
        """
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
        }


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


@checked(obs="observations", model="str")
def initial_model(obs: Observations, model: str = "opencv5", views=None):
    """Closed-form starting values: Zhang's K (distortion 0) and per-view poses.

    Wide projections (``fisheye``, ``ds``: any model whose projection is not the pinhole) start
    from :func:`sightline.calibrate.zhang.wide_angle_start`: the pixels unwarped with an equidistant
    (``fisheye``) or ξ = 0, α = ½ (``ds``) guess centred in the image, its focal length found by a
    1-D search.

    Parameters
    ----------
    obs : Observations
        Planar-target detections.
    model : str
        Registered model name of the starting model.
    views : sequence of views, optional
        The views to use (default: all of ``obs``).

    Returns
    -------
    (CameraModel, ndarray, ndarray)
        The starting model and the (V, 3) rotation vectors and (V, 3) translations of
        ``cam_from_target`` (the engine's pose block columns).
    """
    views = obs.views if views is None else views
    if not is_pinhole(CameraModel.create(model, obs.image_size, fx=1.0, fy=1.0, cx=0.0, cy=0.0)):
        w, h = obs.image_size
        extra = WIDE_GUESS.get(model, {})

        def guess(f):
            return CameraModel.create(model, obs.image_size, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, **extra)

        f, Rs, tvecs = wide_angle_start(guess, _target_points(obs.target, views),
                                        [v.pixels for v in views])
        return guess(f), rotvec_from_matrix(Rs), tvecs
    Hs = homographies(_target_points(obs.target, views), [v.pixels for v in views])
    K = zhang_intrinsics(Hs, obs.image_size, zero_skew=True)
    Rs, tvecs = poses_from_homographies(K, Hs)
    cam = CameraModel.create(model, obs.image_size, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
    rvecs = rotvec_from_matrix(Rs)
    return cam, rvecs, tvecs


def _target_points(target, views):
    """Each view's target (x, y), from one ``target.points`` call over all views' ids."""
    counts = [len(v) for v in views]
    xy = target.points(np.concatenate([v.ids for v in views]) if views else np.zeros(0, int))[:, :2]
    return np.split(xy, np.cumsum(counts)[:-1]) if views else []


def board_warp_basis(target, ids) -> np.ndarray:
    """mrcal's two-parameter parabolic board warp: ``z = w_x 4 x_r (1 − x_r) + w_y 4 y_r (1 − y_r)``.

    ``x_r, y_r`` run from 0 to 1 across the target's features (``i / (W − 1)`` on a grid), so
    ``w_x``, ``w_y`` are the deflections at the middle of the board (mrcal's ``calobject_warp``).

    Parameters
    ----------
    target : planar target
        Its ``points(ids)``.
    ids : (N,) int
        Feature ids.

    Returns
    -------
    (N, 2) ndarray
        The z offset of each feature per unit of ``w_x`` and ``w_y``.
    """
    allp = target.points(np.asarray(target.ids, int))
    lo, span = allp[:, :2].min(0), np.ptp(allp[:, :2], axis=0)
    r = (target.points(np.asarray(ids, int))[:, :2] - lo) / np.where(span > 0, span, 1.0)
    return 4.0 * r * (1.0 - r)


def _camera_problem(cam: CameraModel, target_points, pixels, view_index, rvecs, tvecs, weights=None,
                    warp_basis=None) -> Problem:
    rows = np.repeat(view_index, 2)
    sw = None if weights is None else np.repeat(np.sqrt(np.asarray(weights, float)), 2)   # per residual row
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
    gram = {}
    if grouped and warp_basis is None and fused.supports(cam.spec):
        gram = {"gram": _fused_gram(cam, target_points, pixels, V, c, sw),
                "gram_columns": {"camera": slice(0, P), "pose": slice(P, P + 6)}}

    def residuals(vals):
        m = cam.replace(vals["camera"])
        pose = vals["pose"]
        target_points = flat_points
        if warp_basis is not None:                             # the board bowed along z (mrcal's warp)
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
        cr = _cross_rows(Rp, dq, np.empty((N, 2, 3)))
        J_pose = np.empty((N, 2, 6))
        J_pose[:, :, :3] = (cr.reshape(V, 2 * c, 3) @ Jl).reshape(N, 2, 3) if grouped else cr @ Jl[view_index]
        J_pose[:, :, 3:] = dq
        r, Jc, Jp = (uv - pixels).reshape(-1), J.intrinsics.reshape(-1, P), J_pose.reshape(-1, 6)
        jac = {"camera": Jc, "pose": Jp}
        if warp_basis is not None:                             # d uv / d w = (d uv/dq) R e_z basis
            Rz = R[:, :, 2][view_index]                        # (N, 3)
            jac["warp"] = (np.einsum("nij,nj->ni", dq, Rz)[:, :, None] * warp_basis[:, None, :]).reshape(-1, 2)
        if sw is not None:                                     # weighted least squares: rows times sqrt(w)
            r = r * sw
            jac = {k: v * sw[:, None] for k, v in jac.items()}
        return r, jac

    return Problem(_camera_blocks(cam, rvecs, tvecs, warp_basis), residuals, row_items={"pose": rows}, row_dim=2,
                   groups=view_index, **gram)


def _cross_rows(Rp, dq, out):
    """``(R p) × g`` for every row ``g`` of ``d uv/d q`` (the rotation part of the pose chain), into ``out``.

    Parameters
    ----------
    Rp : (N, 3) rotated target points
    dq : (N, 2, 3) Jacobians of the pixels by the camera-frame point
    out : (N, 2, 3) array written

    Returns
    -------
    (N, 2, 3) ndarray
        ``out``.
    """
    e = Rp[:, None, :]
    for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.subtract(e[..., i] * dq[..., j], e[..., j] * dq[..., i], out=out[..., k])
    return out


def _camera_blocks(cam, rvecs, tvecs, warp_basis):
    blocks = [Block("camera", cam.params, cam.param_names),
              Block("pose", np.c_[rvecs, tvecs], POSE_COLUMNS, per_item=True)]
    if warp_basis is not None:
        blocks.append(Block("warp", np.zeros(2), ("warp_x", "warp_y")))
    return blocks


#: the engine's Levenberg–Marquardt settings for the calibration (:meth:`sightline.calibrate.engine.Problem.solve`).
#: From Zhang's start every step of the solve is accepted, so it starts almost undamped (λ 1e-6 of the
#: normal matrix's diagonal, not the engine's 1e-3: 11 → 8 evaluations at 640 views), and it stops when the
#: step it is about to take predicts a decrease below 1e-14 of the cost (the point is converged: no trial
#: evaluation to confirm it); the cost-change test is then only a backstop.
LM_SETTINGS = {"damping": 1e-6, "decrement_tol": 1e-14, "ftol": 1e-14}

#: points per pass of the fused Gram function: its temporaries (a few dozen (n,) arrays) and its rows
#: of the Jacobian stay in the core's cache (2 MB here) instead of streaming through memory
CHUNK_POINTS = 4096


def _fused_gram(cam, target_points, pixels, V, c, sw):
    """The engine's ``gram`` function of :func:`_camera_problem` (fused models, points grouped by view).

    The same residuals, Jacobians and pose chain as the problem's residual function (bit for bit),
    computed a few views at a time (:data:`CHUNK_POINTS`) into one small array of rows
    ``[d uv/d camera | d uv/d pose | r]`` that is reused for every chunk; of each view's rows only
    their Gram matrix is kept (:class:`sightline.calibrate.engine.ItemGram`), so no (2N, ·)
    Jacobian goes through memory.

    Returns
    -------
    callable
        ``f(values) -> (r (2N,), (V, P + 7, P + 7) Gram matrices)``.
    """
    spec = cam.spec
    P = len(cam.param_names)
    N = V * c
    T = P + 7                                   # [camera | pose (rvec, t) | residual]
    tp = np.ascontiguousarray(target_points).reshape(V, c, 3)
    sw2 = None if sw is None else sw.reshape(N, 2)
    step = max(1, CHUNK_POINTS // c)
    rows = np.empty((min(step, V) * c, 2, T))   # one chunk's rows, reused
    crs = np.empty((min(step, V) * c, 2, 3))

    def gram(vals):
        params = cam.replace(vals["camera"]).params
        pose = vals["pose"]
        R = matrix_from_rotvec(pose[:, :3])
        Rt = np.swapaxes(R, 1, 2)
        Jl = so3_left_jacobian(pose[:, :3])
        G = np.empty((V, T, T))
        r = np.empty(2 * N)
        for v0 in range(0, V, step):
            v1 = min(V, v0 + step)
            a, b = v0 * c, v1 * c
            Bc = rows[:b - a]
            Rp = (tp[v0:v1] @ Rt[v0:v1]).reshape(b - a, 3)
            q = (Rp.reshape(v1 - v0, c, 3) + pose[v0:v1, None, 3:]).reshape(b - a, 3)
            dqc = Bc[:, :, P + 3:P + 6]             # d uv/dq is the translation part of the pose rows
            uv = fused.project_camera_points(spec, params, q, True, out=(None, dqc, Bc[:, :, :P]))[0]
            np.subtract(uv, pixels[a:b], out=Bc[:, :, -1])
            cr = _cross_rows(Rp, dqc, crs[:b - a])
            np.matmul(cr.reshape(v1 - v0, 2 * c, 3), Jl[v0:v1], out=Bc[:, :, P:P + 3].reshape(v1 - v0, 2 * c, 3))
            if sw2 is not None:                 # weighted least squares: rows times sqrt(w)
                Bc *= sw2[a:b, :, None]
            r[2 * a:2 * b] = Bc[:, :, -1].reshape(-1)
            A = Bc.reshape(v1 - v0, 2 * c, T)
            np.matmul(np.swapaxes(A, 1, 2), A, out=G[v0:v1])
        return r, G

    return gram


def _warp_folded(res: EngineResult, keep) -> EngineResult:
    """The engine result with the board warp folded into the pose gains (for the pose covariance).

    Each pose moves as ``δL_k = −X_c δc − X_w δw + e_k``. Writing the warp as its regression on the
    intrinsics plus an independent part, ``δw = A δc + η`` (``A = Σ_wc Σ_cc⁻¹``, ``Cov η = Σ_ww −
    A Σ_cw``), gives the gain ``X_c + X_w A`` on the intrinsics alone and adds ``X_w Cov(η) X_wᵀ`` to
    each pose's conditional covariance: exact per view; the correlation that η induces between
    views is not kept.

    Parameters
    ----------
    res : EngineResult
        The joint solve (intrinsics, poses, warp).
    keep : list of int
        Indices of the intrinsics in ``res.covariance_names``.

    Returns
    -------
    EngineResult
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
    loss_scale : float, default 1.0
        Residual size (px) where the robust loss starts to down-weight a point; no effect with ``linear``.
    initial : optional starting model (else Zhang's closed form).
    solver : the engine's solver (``lm`` or ``scipy``).
    board_warp : also solve mrcal's two-parameter parabolic warp of the board (:func:`board_warp_basis`),
        jointly with everything else; off by default. The result's ``board_warp`` and ``board_warp_std``.

    Per-feature weights of the views (``View.weights``) scale each residual by ``sqrt(w)``: the
    estimate is the weighted least-squares one and the covariance ``σ̂² (Jᵀ W J)⁻¹``; residuals
    and rms stay in pixels.

    Returns
    -------
    CameraCalibration
        The model, its uncertainty, the per-view poses and the fit.

    Raises
    ------
    TooFewViewsError : fewer than 3 usable views.
    DegenerateGeometryError : views that do not determine the intrinsics (all parallel, ...).
    """
    _check_arguments(obs, model, fix, free, loss, loss_scale, initial)
    with engine.blas_threads():
        return _calibrate_camera(obs, model, fix, free, loss, loss_scale, initial, solver, board_warp)


def _check_arguments(obs, model, fix, free, loss, loss_scale, initial):
    """The public edge of :func:`calibrate_camera`: sightline's named errors for bad arguments."""
    import math

    from sightline.errors import SightlineError

    if not isinstance(obs, Observations):
        raise SightlineError(f"calibrate_camera needs an Observations (sightline.io.read_observations or "
                             f"sightline.detect.detect_images), got {type(obs).__name__}")
    if not isinstance(model, str):
        raise ModelError(f"model must be a model name (str), got {type(model).__name__}")
    for what, names in (("fix", fix), ("free", free)):
        if isinstance(names, str) or not all(isinstance(n, str) for n in (names or ())):
            raise ModelError(f"{what} must be a list of parameter names, e.g. ['k3'], got {names!r:.60}")
    if not isinstance(loss, str):
        raise SightlineError(f"loss must be a name (linear, huber, cauchy, soft_l1), got {loss!r:.40}")
    if isinstance(loss_scale, bool) or not isinstance(loss_scale, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(loss_scale) and loss_scale > 0):
        raise SightlineError(f"loss_scale must be a finite number > 0 (px), got {loss_scale!r}")
    if initial is not None and not isinstance(initial, CameraModel):
        raise ModelError(f"initial must be a CameraModel, got {type(initial).__name__}")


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
    # the used views (all of obs's, usually: then obs itself, not a copy that checks them again)
    sub = obs if len(views) == len(obs.views) else Observations(obs.target, obs.image_size, tuple(views))
    ids = np.concatenate([v.ids for v in views])          # sub.stacked(), one target.points call for all views
    vidx = np.repeat(np.arange(len(views)), [len(v) for v in views])
    pts = obs.target.points(ids)
    px = np.concatenate([v.pixels for v in views])
    weights = sub.stacked_weights()
    basis = board_warp_basis(obs.target, ids) if board_warp else None
    problem = _camera_problem(cam0, pts, px, vidx, rvecs, tvecs, weights, basis)
    # from Zhang's start the full model converges directly (as OpenCV's does); a distortion-free
    # warm-up solve was tried and only cost iterations. Everything free that is not fixed.
    res = problem.solve(fix=[f"camera.{p}" for p in fixed], loss=loss,
                        loss_scale=loss_scale, solver=solver, **LM_SETTINGS)
    cam = cam0.replace(res.values["camera"])
    if not np.all(np.isfinite(res.covariance)) or (res.n_free and res.sigma != res.sigma):
        raise DegenerateGeometryError("the calibration is undetermined (too few points for the free parameters)")
    std = dict(zip(cam.param_names, map(float, res.std["camera"])))
    pose = res.values["pose"]
    resid, rms, per_view_rms = res.residuals.reshape(-1, 2), res.rms, res.group_rms
    if weights is not None:                           # report pixels, not weighted residuals
        resid = resid / np.sqrt(weights)[:, None]
        rms = float(np.sqrt(np.mean(np.sum(resid**2, axis=1))))
        per_view_rms = np.array([np.sqrt(np.mean(np.sum(resid[vidx == i]**2, axis=1))) for i in range(len(views))])
    cov, cov_names = res.covariance, res.covariance_names
    if board_warp:                                    # the camera file's covariance is over intrinsics only
        keep = [i for i, n in enumerate(cov_names) if n.startswith("camera.")]
        cov, cov_names = cov[np.ix_(keep, keep)], tuple(cov_names[i] for i in keep)
        res = _warp_folded(res, keep)                # pose gains over the intrinsics alone, like the covariance
    return CameraCalibration(
        model=cam, std=std, covariance=cov,
        covariance_names=tuple(n.split(".", 1)[1] for n in cov_names),
        poses=poses_from_vectors(pose), pose_std=res.std["pose"].copy(),
        view_names=tuple(v.name for v in views), rms=rms, per_view_rms=per_view_rms,
        residuals=resid, view_index=vidx, pixels=px, fixed=fixed,
        rejected=tuple(rejected), sigma=res.sigma, iterations=res.iterations,
        converged=res.converged, initial=cam0, engine=res,
        feature_ids=ids,
        board_warp=res.values["warp"].copy() if board_warp else None,
        board_warp_std=res.std["warp"].copy() if board_warp else None)
