"""Camera–projector calibration from Gray-code captures of a planar board (Moreno & Taubin 2012).

Per pose (one decoded capture, :class:`sightline.detect.graycode.GrayCodeMaps`):

1. the board's corners in the camera, detected in the white frame;
2. each corner's projector coordinates from a **local homography** camera → projector fitted to
   the decoded pixels in a square window around it (default 41 × 41 px), by normalised DLT and
   two rounds of rejecting pixels whose residual exceeds ``max(3 σ̂_robust, 1 px)``; the corner's
   std combines the fit's prediction covariance at the corner with the camera corner's own
   uncertainty carried through the homography's local scale;
3. then the joint solve of :func:`sightline.calibrate.stereo.calibrate_stereo` with the projector
   as the second device (image size = projector size). The projector point is the homography at the
   *detected* camera corner, so it carries that corner's error: ``p = H(c)``, ``δp = A δc + e_fit``
   with ``A = ∂H/∂c`` at the corner, and the four coordinates of a corner have the covariance

       Σ = [[σ_c² I, σ_c² Aᵀ], [σ_c² A, C_fit + σ_c² A Aᵀ]]

   (σ_c the camera corners' std, σ̂ of the camera-only calibration; ``C_fit`` the fit's prediction
   covariance): with ``correlated=True`` the solve whitens each corner's camera and projector
   residuals together with it (:meth:`ProcamObservations.joint_covariance`); by default they are
   independent points, each with its marginal std.

The reported rms (:attr:`ProcamCalibration.rms`) is the plain one over every camera and projector
corner, px — ``cv2.stereoCalibrate``'s definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate.camera import calibrate_camera
from sightline.calibrate.stereo import StereoCalibration, calibrate_stereo
from sightline.errors import SightlineError, TargetNotFoundError, TooFewViewsError
from sightline.observations import Observations, View

#: fewest decoded pixels a corner's window must hold for its homography
MIN_WINDOW_PIXELS = 40


@dataclass(frozen=True)
class ProcamPose:
    """What one pose contributed.

    Parameters
    ----------
    name : the pose (capture folder) name.
    board_decoded_fraction : fraction of the board's pixels (the inner corners' outline) that decoded.
    n_corners : camera corners found; ``n_projector`` of them got a projector point.
    n_projector : int
        How many of the ``n_corners`` camera corners were given a decoded projector position.
    median_std_px : median projector-corner std, px.
    fit_rms_px : median rms of the local homography fits, projector px.
    """

    name: str
    board_decoded_fraction: float
    n_corners: int
    n_projector: int
    median_std_px: float
    fit_rms_px: float

    def to_dict(self) -> dict:
        """JSON-ready."""
        return {"name": self.name, "board_decoded_fraction": self.board_decoded_fraction, "n_corners": self.n_corners,
                "n_projector": self.n_projector, "median_std_px": self.median_std_px, "fit_rms_px": self.fit_rms_px}


@dataclass(frozen=True)
class ProcamObservations:
    """Both devices' observations of the board, with the projector corners' std.

    Parameters
    ----------
    camera, projector : :class:`Observations` (views named by pose).
    projector_std : view name -> (n,) std of the projector corners, px (for the ``camera_sigma`` given).
    poses : per used pose, a :class:`ProcamPose`.
    skipped : (name, reason) of poses not used.
    fit_variance : view name -> (n,) variance of each projector corner from its homography fit alone, px².
    local_scale : view name -> (n,) projector px per camera px at each corner.
    fit_covariance : dict
        View name -> (n, 2, 2) covariance of each projector corner from its homography fit alone, px².
    jacobian : dict
        View name -> (n, 2, 2) ``∂ projector point / ∂ camera corner`` of each corner's homography.
    """

    camera: Observations
    projector: Observations
    projector_std: dict
    poses: tuple
    skipped: tuple
    fit_variance: dict = field(default_factory=dict)
    local_scale: dict = field(default_factory=dict)
    fit_covariance: dict = field(default_factory=dict)
    jacobian: dict = field(default_factory=dict)

    def with_camera_sigma(self, camera_sigma: float) -> "ProcamObservations":
        """The same observations with the projector std recomputed for a camera corner std ``camera_sigma`` (px).

        Parameters
        ----------
        camera_sigma : std of a camera corner, px.

        Returns
        -------
        ProcamObservations
        """
        std = {k: np.sqrt(self.fit_variance[k] + (self.local_scale[k] * camera_sigma) ** 2) for k in self.fit_variance}
        poses = tuple(ProcamPose(p.name, p.board_decoded_fraction, p.n_corners, p.n_projector,
                                 float(np.median(std[p.name])), p.fit_rms_px) for p in self.poses)
        return ProcamObservations(self.camera, self.projector, std, poses, self.skipped, self.fit_variance,
                                  self.local_scale, self.fit_covariance, self.jacobian)

    def joint_covariance(self, camera_sigma: float, shared_sigma: float | None = None,
                         projector_extra: float = 0.0) -> dict:
        """Per projector corner, the covariance of its camera corner and itself, for a camera corner std
        ``camera_sigma`` (px).

        Parameters
        ----------
        camera_sigma : float
            Std of a camera corner coordinate, px.
        shared_sigma : float, optional
            Std of the part of the camera corner's error the projector point shares (the detection error;
            default ``camera_sigma``), px.
        projector_extra : float
            Std of the projector points' own error beyond their fit's, px (:func:`joint_covariance`).

        Returns
        -------
        dict
            View name -> (n, 4, 4) covariances of ``(x_cam, y_cam, u_proj, v_proj)``, px² (the projector view's
            corner order), as :func:`joint_covariance` builds them; the ``joint`` of
            :func:`sightline.calibrate.stereo.calibrate_stereo` with the camera as device 0.
        """
        shared = camera_sigma if shared_sigma is None else shared_sigma
        return {k: joint_covariance(np.full(len(self.fit_covariance[k]), float(camera_sigma)), self.jacobian[k],
                                    self.fit_covariance[k], np.full(len(self.fit_covariance[k]), float(shared)),
                                    projector_extra)
                for k in self.fit_covariance}


@dataclass(frozen=True)
class ProcamCalibration:
    """The result of :func:`calibrate_procam`.

    Parameters
    ----------
    stereo : the joint solve (devices ``camera`` and ``projector``; the projector's pose is
        ``projector_from_camera``).
    observations : the :class:`ProcamObservations` it was solved from.
    camera_sigma_px : std given to the camera corners (σ̂ of the camera-only calibration).
    rms : plain rms over every camera and projector corner, px.
    settings : dict
        The options of the run (``window_px``, ``refine``, ``weighted``, ``projector_size``), written with
        the result.
    """

    stereo: StereoCalibration
    observations: ProcamObservations
    camera_sigma_px: float
    rms: float
    settings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready: the stereo result's keys plus ``poses`` per capture and the settings."""
        d = self.stereo.to_dict()
        d["captures"] = [p.to_dict() for p in self.observations.poses]
        d["skipped"] = [{"name": n, "reason": r} for n, r in self.observations.skipped]
        d["camera_sigma_px"] = self.camera_sigma_px
        d["settings"] = dict(self.settings)
        return d


def joint_covariance(camera_std, jacobian, fit_covariance, shared_std=None, projector_extra=0.0) -> np.ndarray:
    """The 4 × 4 covariance of a camera corner and the projector point its local homography gives it.

    With ``p = H(c)``: ``δp = A δc_s + e_fit``, ``δc_s`` the part of the camera corner's error that is in the
    detected position (not a misfit of the camera's model, which the projector point does not share), so
    ``Σ = [[s² I, s_s² Aᵀ], [s_s² A, C_fit + s_s² A Aᵀ]]``.

    Parameters
    ----------
    camera_std : (n,) std of each camera corner coordinate, px.
    jacobian : (n, 2, 2) ``A = ∂p/∂c`` at each corner.
    fit_covariance : (n, 2, 2) ``C_fit``, the homography fit's prediction covariance at the corner, px².
    shared_std : (n,), optional
        ``s_s`` ≤ ``s``, the std of the shared part (default ``camera_std``: all of it).
    projector_extra : float
        Std (px) of an error of the projector points of their own beyond ``C_fit`` (a misfit of the
        projector's model), added to the projector block as ``projector_extra² I``.

    Returns
    -------
    ndarray
        (n, 4, 4) covariances of ``(x_cam, y_cam, u_proj, v_proj)``, px².

    Raises
    ------
    SightlineError
        Shapes that do not agree.
    """
    s2 = np.asarray(camera_std, float).reshape(-1) ** 2
    ss2 = s2 if shared_std is None else np.minimum(np.asarray(shared_std, float).reshape(-1) ** 2, s2)
    A = np.asarray(jacobian, float)
    C = np.asarray(fit_covariance, float)
    n = len(s2)
    if A.shape != (n, 2, 2) or C.shape != (n, 2, 2) or ss2.shape != (n,):
        raise SightlineError(f"joint_covariance: need (n, 2, 2) jacobians and covariances for {n} std, got "
                             f"{A.shape} and {C.shape}")
    out = np.zeros((n, 4, 4))
    out[:, 0, 0] = out[:, 1, 1] = s2
    out[:, 2:, :2] = ss2[:, None, None] * A
    out[:, :2, 2:] = np.swapaxes(out[:, 2:, :2], 1, 2)
    out[:, 2:, 2:] = C + ss2[:, None, None] * (A @ np.swapaxes(A, 1, 2)) + float(projector_extra) ** 2 * np.eye(2)
    return out


# ------------------------------------------------------------------------------------------ homographies
def _dlt(src, dst):
    """Normalised DLT homography src → dst (both (n, 2)); returns H (3, 3) with H[2, 2] = 1."""
    ms, md = src.mean(0), dst.mean(0)
    ss = np.sqrt(2) / max(np.sqrt(((src - ms) ** 2).sum(1)).mean(), 1e-12)
    sd = np.sqrt(2) / max(np.sqrt(((dst - md) ** 2).sum(1)).mean(), 1e-12)
    Ts = np.array([[ss, 0, -ss * ms[0]], [0, ss, -ss * ms[1]], [0, 0, 1]])
    Td = np.array([[sd, 0, -sd * md[0]], [0, sd, -sd * md[1]], [0, 0, 1]])
    a = (src - ms) * ss
    b = (dst - md) * sd
    n = len(a)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = a, 1
    A[0::2, 6:8], A[0::2, 8] = -b[:, :1] * a, -b[:, 0]
    A[1::2, 3:5], A[1::2, 5] = a, 1
    A[1::2, 6:8], A[1::2, 8] = -b[:, 1:] * a, -b[:, 1]
    _, vec = np.linalg.eigh(A.T @ A)                 # normalised data: the 9×9 normal matrix is well conditioned
    Hn = vec[:, 0].reshape(3, 3)
    H = np.linalg.inv(Td) @ Hn @ Ts
    return H / H[2, 2]


def _apply(H, p):
    q = p @ H[:2, :2].T + H[:2, 2]
    w = p @ H[2, :2] + H[2, 2]
    return q / w[:, None]


def _param_jacobian(H, p):
    """d H(p) / d (h11 … h32) (8 params, h33 = 1): (n, 2, 8)."""
    w = p @ H[2, :2] + H[2, 2]
    q = _apply(H, p)
    n = len(p)
    J = np.zeros((n, 2, 8))
    ph = np.c_[p, np.ones(n)] / w[:, None]
    J[:, 0, 0:3] = ph
    J[:, 1, 3:6] = ph
    J[:, 0, 6:8] = -q[:, :1] * p / w[:, None]
    J[:, 1, 6:8] = -q[:, 1:] * p / w[:, None]
    return J


#: sub-code offsets over which the quantisation error of integer codes is averaged (a rank-1 lattice)
_OFFSETS = np.c_[np.arange(64) / 64, (np.arange(64) * 0.6180339887498949) % 1.0]


def _quantisation_covariance(H, src, J, B, g, quantised):
    """Covariance (2, 2) at the corner of the fit's response to code quantisation.

    A decoded integer code is ``round(q + c)`` of the true coordinate ``q``; the window's pixels sample the
    staircase at fixed places, so its error does not average out as independent noise would — when the
    code's gradient is aligned with the pixel grid (a projector row running along a camera row) the
    same few phases repeat and the fit is off by up to 1/6 code. The offset ``c`` of the codes relative
    to the true coordinates is unknown: averaged here over a lattice of offsets in [0, 1)², the fit
    linearised (``δp = g B Jᵀ e``).
    """
    q = _apply(H, src)                                           # the fitted (smooth) codes at the pixels
    G = g @ B @ J.T                                              # (2, 2n)
    qc = q + _OFFSETS[:, None, :] * quantised                    # (K, n, 2) offset codes
    e = np.rint(qc)
    e -= qc                                                      # round(q + c) − (q + c), in place
    if not quantised.all():
        e[..., ~quantised] = 0.0
    d = e.reshape(len(_OFFSETS), -1) @ G.T                       # (K, 2)
    return d.T @ d / len(d)


def local_homography(cam_xy, proj_xy, corner, reject: int = 2):
    """Fit a homography camera → projector to decoded pixels and map one corner through it.

    Parameters
    ----------
    cam_xy : (n, 2) camera pixels of the window's decoded pixels.
    proj_xy : (n, 2) their projector coordinates.
    corner : (2,) the camera corner.
    reject : rounds of outlier rejection.

    Returns
    -------
    (point (2,), cov (2, 2) of the fit's prediction at the corner, fit rms (px), local scale (projector px per
    camera px), pixels kept, jacobian (2, 2) ∂ point / ∂ corner) — or None when too few pixels remain.
    """
    keep = np.ones(len(cam_xy), bool)
    for it in range(reject + 1):
        if keep.sum() < MIN_WINDOW_PIXELS:
            return None
        src, dst = cam_xy[keep] - corner, proj_xy[keep]
        H = _dlt(src, dst)
        r = _apply(H, cam_xy - corner) - proj_xy
        e = np.sqrt((r**2).sum(1))
        if it == reject:
            break
        mad = 1.4826 * np.median(e[keep]) / np.sqrt(2 * np.log(2))      # Rayleigh median → σ per coordinate
        keep = e <= max(3 * mad * np.sqrt(2), 1.0)
    src = cam_xy[keep] - corner
    r = (_apply(H, src) - proj_xy[keep]).reshape(-1)
    n = int(keep.sum())
    dof = 2 * n - 8
    if dof <= 0:
        return None
    s2 = float(r @ r) / dof
    J = _param_jacobian(H, src).reshape(-1, 8)
    try:
        B = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    g = _param_jacobian(H, np.zeros((1, 2)))[0]
    quantised = np.all(proj_xy[keep] == np.round(proj_xy[keep]), axis=0)      # integer codes, per coordinate
    if quantised.any():
        cov = _quantisation_covariance(H, src, J, B, g, quantised)
        # codes flipped at stripe edges (noise on the bit decisions): the decoded codes that differ from the
        # fitted ones rounded, as independent errors; an unquantised coordinate's residual variance likewise
        q = _apply(H, src)
        d = proj_xy[keep] - np.where(quantised, np.round(q), q)
        s2uv = (d**2).sum(0) / np.where(quantised, n, dof / 2)
        Jw = J * np.tile(s2uv, n)[:, None]
        cov = cov + g @ B @ (J.T @ Jw) @ B @ g.T
    else:
        cov = s2 * (g @ B @ g.T)
    A = H[:2, :2] - np.outer(H[:2, 2], H[2, :2])          # d H(p)/dp at p = 0 (H[2, 2] = 1)
    scale = float(np.sqrt(abs(np.linalg.det(A))))
    return _apply(H, np.zeros((1, 2)))[0], cov, float(np.sqrt(s2)), scale, n, A


def _board_region(shape, corners):
    import cv2

    hull = cv2.convexHull(np.round(corners).astype(np.int32).reshape(-1, 1, 2))
    m = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(m, hull, 1)
    return m.astype(bool)


def procam_observations(captures, target, projector_size, window: int = 41, refine: str = "sightline",
                        camera_sigma: float = 0.1) -> ProcamObservations:
    """Camera and projector corners of every decoded pose.

    Parameters
    ----------
    captures : sequence of (name, :class:`GrayCodeMaps`).
    target : the :class:`Checkerboard`.
    projector_size : (width, height).
    window : side of the square window of decoded pixels around each corner (odd, px).
    refine : camera corner refinement (:func:`sightline.detect.detect_chessboard`).
    camera_sigma : std of a camera corner (px), carried into the projector corner's std.

    Returns
    -------
    ProcamObservations

    Raises
    ------
    SightlineError : a bad window or empty input; no pose with a board.
    """
    from sightline.detect.chessboard import detect_chessboard

    if not (isinstance(window, (int, np.integer)) and window >= 5 and window % 2 == 1):
        raise SightlineError(f"the homography window must be an odd number of pixels >= 5, got {window}")
    captures = list(captures)
    if not captures:
        raise SightlineError("no captures given")
    h = window // 2
    cam_views, proj_views, pstd, poses, skipped = [], [], {}, [], []
    fvar, fscale, fcov, fjac = {}, {}, {}, {}
    size = None
    W, Hp = (int(s) for s in projector_size)
    for name, maps in captures:
        img = maps.white
        if size is None:
            size = (img.shape[1], img.shape[0])
        elif (img.shape[1], img.shape[0]) != size:
            skipped.append((name, f"image size {img.shape[1]}x{img.shape[0]} differs from {size[0]}x{size[1]}"))
            continue
        try:
            det = detect_chessboard(img, target, refine)
        except TargetNotFoundError as exc:
            skipped.append((name, f"no board in the white frame ({exc})"))
            continue
        frac = maps.fraction(_board_region(img.shape, det.pixels))
        ok = maps.mask
        ids, pp, ss, fits, vv, sc, cc, aa = [], [], [], [], [], [], [], []
        for i, (x, y) in zip(det.ids, det.pixels):
            x0, y0 = int(round(x)), int(round(y))
            ys, xs = slice(max(y0 - h, 0), y0 + h + 1), slice(max(x0 - h, 0), x0 + h + 1)
            m = ok[ys, xs]
            if m.sum() < MIN_WINDOW_PIXELS:
                continue
            yy, xx = np.nonzero(m)
            cam_xy = np.c_[xx + xs.start, yy + ys.start].astype(float)
            proj_xy = np.c_[maps.column[ys, xs][m], maps.row[ys, xs][m]].astype(float)
            fit = local_homography(cam_xy, proj_xy, np.array([x, y]))
            if fit is None:
                continue
            p, cov, rms, scale, _, jac = fit
            if not (-1 < p[0] < W and -1 < p[1] < Hp):
                continue
            ids.append(i)
            pp.append(p)
            ss.append(np.sqrt(0.5 * np.trace(cov) + (scale * camera_sigma) ** 2))
            vv.append(0.5 * np.trace(cov))
            sc.append(scale)
            cc.append(cov)
            aa.append(jac)
            fits.append(rms)
        if len(ids) < 6:
            skipped.append((name, f"only {len(ids)} corners got projector coordinates (the board did not decode; "
                                  f"{frac:.0%} of its pixels decoded)"))
            continue
        cam_views.append(det.to_view(name))
        proj_views.append(View(name, np.array(ids), np.array(pp)))
        pstd[name] = np.array(ss)
        fvar[name], fscale[name] = np.array(vv), np.array(sc)
        fcov[name], fjac[name] = np.array(cc), np.array(aa)
        poses.append(ProcamPose(name, frac, len(det), len(ids), float(np.median(ss)), float(np.median(fits))))
    if not cam_views:
        raise TargetNotFoundError("no pose gave board corners in both camera and projector: "
                                  + "; ".join(f"{n}: {r}" for n, r in skipped))
    cam = Observations(target, size, tuple(cam_views))
    proj = Observations(target, (W, Hp), tuple(proj_views))
    return ProcamObservations(cam, proj, pstd, tuple(poses), tuple(skipped), fvar, fscale, fcov, fjac)


def calibrate_procam(captures, target, projector_size, model: str = "opencv5", projector_model: str | None = None,
                     fix=("k3",), projector_fix=None, window: int = 41, refine: str = "sightline",
                     intrinsics=None, initial=None, weighted: bool = True, warn=None,
                     observations: ProcamObservations | None = None, correlated: bool = False) -> ProcamCalibration:
    """Calibrate a camera and a projector from decoded Gray-code captures of a board.

    Parameters
    ----------
    captures : sequence of (name, :class:`GrayCodeMaps`), one per board pose.
    target : the :class:`Checkerboard`.
    projector_size : (width, height).
    model, projector_model : the two devices' models (projector default: ``model``).
    fix : parameters held fixed for the camera (and for the projector unless ``projector_fix`` is given).
    projector_fix : parameters held fixed for the projector.
    window : local homography window, px (odd).
    refine : camera corner refinement.
    intrinsics : optional (camera model or None, projector model or None) held fixed (with the camera's given,
        its corners are weighted with a std of 0.1 px, there being no camera-only fit to take σ̂ from).
    initial : optional (camera, projector) starting models (fixed parameters keep their values).
    weighted : weight the corners by their std (else every corner weighs the same).
    warn : optional callable(str) told about every skipped pose.
    observations : optional :class:`ProcamObservations` already extracted (``captures`` is then ignored).
    correlated : bool
        With ``weighted``: whiten each corner's camera and projector residuals together by their 4 × 4
        covariance (:meth:`ProcamObservations.joint_covariance`; the shared part of the camera error and the
        projector's extra error estimated from the residuals of the independent solve, two more solves);
        False (default): as independent points, each with its own (marginal) std. On the real procam-graycode
        captures the joint solve moves the camera's distortion by ~3σ and raises the rms (docs/stereo.md).

    Returns
    -------
    ProcamCalibration

    Raises
    ------
    TooFewViewsError : fewer than 3 usable poses (with free intrinsics).
    TargetNotFoundError : no pose with a board.
    """
    captures = list(captures)
    projector_model = projector_model or model
    projector_fix = fix if projector_fix is None else projector_fix
    # the camera corners' std: σ̂ of the camera alone
    warn = warn or (lambda msg: None)
    obs0 = observations or procam_observations(captures, target, projector_size, window, refine, camera_sigma=0.0)
    for name, reason in obs0.skipped:
        warn(f"{name}: {reason}; skipped")
    given = (None, None) if intrinsics is None else tuple(intrinsics)
    if given[0] is None:
        if obs0.camera.n_views < 3:
            raise TooFewViewsError(f"calibrating the camera needs at least 3 poses with a board, got "
                                   f"{obs0.camera.n_views}")
        cam_sigma = calibrate_camera(obs0.camera, model, fix=fix).sigma
    else:
        cam_sigma = 0.1
    obs = obs0.with_camera_sigma(cam_sigma)
    cstd = {v.name: np.full(len(v), cam_sigma) for v in obs.camera.views}
    args = dict(names=["camera", "projector"], model=[model, projector_model], fix=[tuple(fix), tuple(projector_fix)],
                intrinsics=list(given), point_std=[cstd, obs.projector_std] if weighted else None, initial=initial)
    res = calibrate_stereo([obs.camera, obs.projector], **args)
    shared = extra = None
    if weighted and correlated and obs.fit_covariance:
        # how much of the camera corners' error the projector points share: the detection error does, a misfit
        # of the camera's model does not; from the residuals of the solve with the two independent
        shared, _ = residual_components(res, obs, cam_sigma)
        res = calibrate_stereo([obs.camera, obs.projector], joint=[(0, 1, obs.joint_covariance(cam_sigma, shared))],
                               **args)
        # and how much the projector points err beyond their fit's std (a misfit of the projector's model)
        _, extra = residual_components(res, obs, cam_sigma, shared)
        if extra > 0:
            res = calibrate_stereo([obs.camera, obs.projector],
                                   joint=[(0, 1, obs.joint_covariance(cam_sigma, shared, extra))], **args)
    return ProcamCalibration(res, obs, float(cam_sigma), res.rms,
                             {"window_px": window, "refine": refine, "weighted": weighted,
                              "correlated": shared is not None, "shared_camera_sigma_px": shared,
                              "projector_extra_sigma_px": extra,
                              "projector_size": [int(s) for s in projector_size]})


def residual_components(stereo: StereoCalibration, observations: ProcamObservations, camera_sigma: float,
                        shared_sigma: float | None = None) -> tuple:
    """Two variance components from a solve's residuals: the std of the camera corners' error that their
    projector points share, and the std of the projector points' own error beyond their fit's.

    With ``r_c``, ``r_p`` a corner's camera and projector residuals and ``A`` its homography's Jacobian,
    ``E[r_pᵀ A r_c] = s_s² Σ ‖A‖²_F`` when the shared error has std ``s_s`` per coordinate (clipped to
    ``[0, camera_sigma]``); the projector's residual given the camera's, ``d = r_p − (s_s² / s²) A r_c``, has
    ``E ‖d‖² = tr C_fit + s_s² (1 − s_s² / s²) ‖A‖²_F + 2 e²``, whence the extra std ``e`` (clipped at 0; it
    uses ``shared_sigma`` for ``s_s`` when given). Residuals are a little smaller than the errors (the solve
    absorbs ``n_free`` of them); no correction is made for that.

    Parameters
    ----------
    stereo : StereoCalibration
        A solve of the camera (device 0) and the projector (device 1) on ``observations``.
    observations : ProcamObservations
    camera_sigma : float
        The camera corners' std, px (the upper bound).

    shared_sigma : float, optional
        ``s_s`` for the second component (default: the one estimated here).

    Returns
    -------
    (float, float)
        ``s_s`` and ``e``, px.
    """
    cam, prj = (d.model for d in stereo.devices)
    rel = stereo.poses[1].pose
    board = dict(zip(stereo.view_names, stereo.board_poses))
    cviews = {v.name: v for v in observations.camera.views}
    num = den = 0.0
    rows = []
    for pv in observations.projector.views:
        if pv.name not in board or pv.name not in cviews or pv.name not in observations.jacobian:
            continue
        cv = cviews[pv.name]
        at = {int(i): k for k, i in enumerate(cv.ids)}
        k = [at.get(int(i), -1) for i in pv.ids]
        ok = np.array(k) >= 0
        if not ok.any():
            continue
        P = observations.camera.target.points(pv.ids[ok])
        X = board[pv.name].apply(P)
        rc = cv.pixels[np.array(k)[ok]] - cam.project(X)
        rp = pv.pixels[ok] - prj.project(rel.apply(X))
        A = observations.jacobian[pv.name][ok]
        num += float(np.einsum("ki,kij,kj->", rp, A, rc))
        den += float(np.sum(A**2))
        rows.append((rc, rp, A, np.einsum("kii->k", observations.fit_covariance[pv.name][ok])))
    s2 = num / den if den > 0 else 0.0
    shared = float(np.sqrt(min(max(s2, 0.0), camera_sigma**2)))
    ss2 = (shared if shared_sigma is None else float(shared_sigma)) ** 2
    f = ss2 / camera_sigma**2 if camera_sigma > 0 else 0.0
    excess, count = 0.0, 0
    for rc, rp, A, trC in rows:
        d = rp - f * np.einsum("kij,kj->ki", A, rc)
        excess += float(np.sum(d**2) - np.sum(trC) - ss2 * (1 - f) * np.sum(A**2))
        count += len(d)
    extra = float(np.sqrt(max(excess / (2 * count), 0.0))) if count else 0.0
    return shared, extra
