"""Calibration of a Scheimpflug (tilted-sensor) camera: paper 003's stepwise strategy and a joint solve.

The model is the registered ``scheimpflug`` model (:class:`sightline.models.stages.ScheimpflugTilt`,
:class:`~sightline.models.stages.PerpendicularPlaneDistortion`). The paper uses one focal length
``f`` in pixels (square pixels, no skew); so does this module by default: the engine's camera block
has the columns ``f cx cy k1 k2 k3 p1 p2 alpha_s beta_s`` and the model gets ``fx = fy = f``,
``skew = 0`` (``square_pixels=False`` frees ``fx`` and ``fy`` separately).

Procedure (paper 003, §3.3), every step one solve of the same engine :class:`Problem` with a
different ``fix`` list:

1. dot centers (``sightline.detect.dots``) — given here as :class:`Observations`;
2. initial values: Zhang's closed form specialised to a known principal point (the sensor
   center) and square pixels — one unknown ``1/f²`` from the two constraints of every homography —
   and each view's pose from its homography; distortion 0; tilt from the data sheet
   (``tilt_guess``);
3. free ``f, αS, βS`` and all poses;
4. free ``f, cx, cy`` and all poses;
5. free ``f, k1, k2, k3, p1, p2`` and all poses;
6. (ours, ``strategy="stepwise"``) free everything but the principal point: ``f``, the tilt, the
   distortion and all poses, the principal point held at its step-4 value.

``strategy="paper"`` stops after step 5, as the paper prints it. Step 3 fits the tilt with the
distortion still at zero, so the tilt absorbs part of the lens's (tangential) distortion and steps
4–5 cannot give it back: measured on the simulated unit, the effective principal point (below) ends
3.7–10.3 px off, the tilt up to 0.15° off where the held principal point is the true one, and the
rms 12–68 % above the optimum (docs/scheimpflug.md). Step 6 is the maximum-likelihood model *given* the
held principal point: it keeps the paper's separation (tilt and principal point are never free
together) and reaches the joint solve's rms.

Why the separation (:meth:`sightline.models.stages.ScheimpflugTilt.equivalent_pinhole`): without
distortion a tilted sensor projects *exactly* like an untilted pinhole with
``f' = f R33``, ``c' = c − f (R31, R32)`` in a rotated camera frame, which the poses absorb. The
data determine ``(f', c')`` well; how ``c'`` splits into tilt and principal point is fixed only by
the distortion center. The stepwise strategies hold the principal point at the sensor center (the
paper's assumption); where the true one is elsewhere the tilt error is the offset over ``f``.
:meth:`ScheimpflugCalibration.equivalent_pinhole` reports ``(f', c')`` with their std.

``strategy="joint"`` runs one solve with every parameter free from the same starting values.
All report the parameters' standard deviations and correlations from the covariance
``σ̂² (JᵀJ)⁻¹`` of the *full* parameter set at the final solution (for the stepwise result this is
the covariance the joint problem has there; the per-step covariances are kept as well, they are
smaller because they condition on the frozen parameters).

Residuals are image residuals in pixels (the engine's convention) rather than the paper's
differences on the perpendicular plane (its Eq. 5): with noise in the image the pixel residual is the
maximum-likelihood one; on the perpendicular plane the two differ by the local scale of the
tilt mapping (within ``cos``-terms of a few degrees).

:func:`fit_model` converts between camera models (the paper's and OpenCV's tilted one) by fitting
one to the other over the image through the same engine, and reports the residual.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline._docs import fill
from sightline.calibrate.engine import Block, EngineResult, Problem
from sightline.calibrate.result import EngineCovariance, poses_from_vectors
from sightline.calibrate.zhang import homography, pose_from_homography
from sightline.errors import DegenerateGeometryError, ModelError, SightlineError, TooFewViewsError
from sightline.geometry.pose import POSE_COLUMNS
from sightline.geometry.rotations import rotvec_from_matrix
from sightline.models import CameraModel, get_spec
from sightline.observations import Observations

TILT = ("alpha_s", "beta_s")
DISTORTION = ("k1", "k2", "k3", "p1", "p2")
STRATEGIES = ("stepwise", "paper", "joint")
MIN_POINTS_PER_VIEW = 6


def _columns(square_pixels: bool):
    return (("f",) if square_pixels else ("fx", "fy")) + ("cx", "cy") + DISTORTION + TILT


#: the paper's steps 3-5: (name, free camera columns besides f/fx/fy)
STEPS = (("tilt", TILT), ("principal point", ("cx", "cy")), ("distortion", DISTORTION))
#: our step 6 (strategy "stepwise"): everything but the principal point
REFINE_STEP = ("all but principal point", DISTORTION + TILT)


@dataclass(frozen=True)
class StepResult:
    """One engine solve of a strategy.

    Parameters
    ----------
    name : str
    free : tuple of str
        Free camera columns (poses are always free).
    parameters : dict
        Model parameters after the step.
    std : dict
        Their standard deviations within the step (0 where frozen).
    correlations : dict
        ``"a/b"`` -> correlation of free camera columns within the step.
    rms : float
        px.
    iterations : int
    """

    name: str
    free: tuple                 #: free camera columns (poses are always free)
    parameters: dict            #: model parameters after the step
    std: dict                   #: their standard deviations within the step (0 where frozen)
    correlations: dict          #: "a/b" -> correlation of free camera columns within the step
    rms: float
    iterations: int

    def to_dict(self) -> dict:
        """The JSON form.

        Returns
        -------
        dict
        """
        return {"name": self.name, "free": list(self.free), "parameters": self.parameters, "std": self.std,
                "correlations": self.correlations, "rms_px": self.rms, "iterations": self.iterations}


@fill
@dataclass(frozen=True)
class ScheimpflugCalibration(EngineCovariance):
    """The result of :func:`calibrate_scheimpflug` (a :class:`sightline.calibrate.result.CalibrationResult`).

    Parameters
    ----------
    model : CameraModel
        The calibrated ``scheimpflug`` model.
    strategy : str
    steps : tuple of StepResult
        Each engine solve of the strategy.
    std : dict
        Std of every model parameter, from the full covariance at the solution.
    correlation : ndarray
        Correlation matrix of the camera columns, named by ``correlation_names``.
    correlation_names : tuple of str
    %(poses_used_views)s
    rms : float
        px.
    per_view_rms : ndarray
        (V,) px.
    sigma : float
        σ̂ per residual coordinate, px.
    view_names : tuple of str
    rejected : tuple
        (name, reason) of views not used.
    initial : CameraModel
        The starting model (step 2).
    engine : EngineResult
        The engine's result of the full problem at the solution.
    """

    model: CameraModel
    strategy: str
    steps: tuple                #: StepResult of each solve
    std: dict                   #: std of every model parameter, from the full covariance at the solution
    correlation: np.ndarray     #: correlation matrix of the camera columns (full covariance at the solution)
    correlation_names: tuple
    poses: tuple                #: Pose cam_from_target of each used view (t in the target unit)
    rms: float                  #: px
    per_view_rms: np.ndarray
    sigma: float
    view_names: tuple
    rejected: tuple
    initial: CameraModel
    engine: EngineResult = field(repr=False, default=None)

    def correlation_of(self, a: str, b: str) -> float:
        """Correlation of two camera columns (``f``/``fx``, ``cx``, ``alpha_s`` …) at the solution.

        Parameters
        ----------
        a, b : str
            Column names.

        Returns
        -------
        float
        """
        n = self.correlation_names
        return float(self.correlation[n.index(a), n.index(b)])

    def equivalent_pinhole(self) -> dict:
        """The identifiable part of the model: the untilted pinhole ``(fx', fy', cx', cy')`` that projects
        exactly like the tilted sensor without distortion (:meth:`ScheimpflugTilt.equivalent_pinhole`),
        with its std from the full covariance at the solution.

        Returns
        -------
        dict
            ``{"parameters": {fx, fy, cx, cy}, "std": {...}}``.
        """
        vals, _, J = equivalent_pinhole(self.model)
        n = self.correlation_names
        C = self.engine.covariance if self.engine is not None else None
        std = [float("nan")] * 4
        if C is not None and C.shape[0] == len(n):
            A = np.zeros((6, len(n)))      # (fx, fy, cx, cy, αS, βS) from the solved columns
            fcols = ("f", "f") if "f" in n else ("fx", "fy")    # square pixels: fx = fy = f
            for r, c in enumerate(fcols + ("cx", "cy", "alpha_s", "beta_s")):
                A[r, n.index(c)] = 1.0
            G = J @ A
            std = list(map(float, np.sqrt(np.maximum(np.diag(G @ C @ G.T), 0.0))))
        keys = ("fx", "fy", "cx", "cy")
        return {"parameters": dict(zip(keys, map(float, vals))), "std": dict(zip(keys, std))}

    def to_dict(self) -> dict:
        """A JSON-ready summary.

        Returns
        -------
        dict
            Model, strategy, parameters with std, the equivalent pinhole, correlations, rms, the
            steps, the initial model, per-view rms and rejected views.
        """
        pairs = [("alpha_s", "cx"), ("alpha_s", "cy"), ("beta_s", "cx"), ("beta_s", "cy"), ("alpha_s", "beta_s")]
        fcol = self.correlation_names[0]
        pairs += [(fcol, "alpha_s"), (fcol, "cx"), (fcol, "k1")]
        return {
            "model": self.model.name, "strategy": self.strategy, "image_size": list(self.model.image_size),
            "parameters": self.model.as_dict(), "std": self.std, "equivalent_pinhole": self.equivalent_pinhole(),
            "correlations": {f"{a}/{b}": self.correlation_of(a, b) for a, b in pairs},
            "rms_px": self.rms, "sigma_px": self.sigma, "steps": [s.to_dict() for s in self.steps],
            "initial": self.initial.as_dict(),
            "views": [{"name": n, "rms_px": float(r)} for n, r in zip(self.view_names, self.per_view_rms)],
            "rejected": [{"name": n, "reason": r} for n, r in self.rejected],
        }


def equivalent_pinhole(model: CameraModel):
    """``(fx', fy', cx', cy')``, ``R_S`` and the Jacobian w.r.t. ``(fx, fy, cx, cy, αS, βS)`` of a ``scheimpflug``
    model's equivalent untilted pinhole (:meth:`sightline.models.stages.ScheimpflugTilt.equivalent_pinhole`).

    Parameters
    ----------
    model : CameraModel
        A ``scheimpflug`` model.

    Returns
    -------
    tuple
        ``(values (4,), R_S (3, 3), J (4, 6))``.
    """
    from sightline.models.stages import ScheimpflugTilt

    d = model.as_dict()
    return ScheimpflugTilt.equivalent_pinhole(d["fx"], d["fy"], d["cx"], d["cy"], d["alpha_s"], d["beta_s"])


# ---------------------------------------------------------------------------------------------- initial values
def zhang_known_principal_point(homographies, principal_point) -> float:
    """Zhang's closed form for ``f`` (px) with a known principal point, square pixels and zero skew.

    With ``H' = T H`` (``T`` moves the principal point to the origin) the image of the absolute conic
    is ``ω = diag(1, 1, f²)`` up to scale, and each view gives ``h1ᵀ ω⁻¹ h2 = 0`` and
    ``h1ᵀ ω⁻¹ h1 = h2ᵀ ω⁻¹ h2`` — two linear equations in ``w = 1/f²``: ``a w + b = 0``.

    Raises
    ------
    DegenerateGeometryError : the views do not determine ``f`` (all fronto-parallel).

    Parameters
    ----------
    homographies : sequence of (3, 3)
    principal_point : (cx, cy), px.

    Returns
    -------
    float
        f, px.
    """
    cx, cy = principal_point
    T = np.array([[1.0, 0, -cx], [0, 1.0, -cy], [0, 0, 1.0]])
    A, B = [], []
    for H in homographies:
        G = T @ np.asarray(H, float)
        G = G / np.linalg.norm(G[:, :2])
        h1, h2 = G[:, 0], G[:, 1]
        A += [h1[0] * h2[0] + h1[1] * h2[1], h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2]
        B += [h1[2] * h2[2], h1[2] ** 2 - h2[2] ** 2]
    A, B = np.array(A), np.array(B)
    w = -(A @ B) / max(A @ A, 1e-300)
    if not (w > 0) or np.abs(B).max() < 1e-9 * np.abs(A).max():
        raise DegenerateGeometryError("the views do not determine the focal length (are they all fronto-parallel?)")
    return float(1.0 / np.sqrt(w))


def initial_values(obs: Observations, views, tilt_guess=(0.0, 0.0)):
    """Step 2: (model, rvecs, tvecs) — f by Zhang with the principal point at the sensor center, poses
    from the homographies, distortion 0, the tilt from the data sheet (radians).

    Parameters
    ----------
    obs : Observations
    views : sequence of View
        The usable views.
    tilt_guess : (αS, βS), rad.

    Returns
    -------
    (CameraModel, ndarray, ndarray)
        The start model and the (V, 3) rotation vectors and (V, 3) translations of ``cam_from_target``
        (the engine's pose block).
    """
    w, h = obs.image_size
    pp = ((w - 1) / 2, (h - 1) / 2)
    Hs = [homography(obs.target.points(v.ids)[:, :2], v.pixels) for v in views]
    f = zhang_known_principal_point(Hs, pp)
    K = np.array([[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1.0]])
    poses = [pose_from_homography(K, H) for H in Hs]
    cam = CameraModel.create("scheimpflug", obs.image_size, fx=f, fy=f, cx=pp[0], cy=pp[1],
                             alpha_s=float(tilt_guess[0]), beta_s=float(tilt_guess[1]))
    return cam, rotvec_from_matrix(np.array([R for R, _ in poses])), np.array([t for _, t in poses])


# ---------------------------------------------------------------------------------------------- the problem
def _to_model(cam: CameraModel, vec, square_pixels: bool) -> CameraModel:
    d = dict(zip(_columns(square_pixels), vec))
    if square_pixels:
        d["fx"] = d["fy"] = d.pop("f")
    d["skew"] = 0.0
    return cam.replace(np.array([d[n] for n in cam.param_names]))


def _from_model(cam: CameraModel, square_pixels: bool) -> np.ndarray:
    d = cam.as_dict()
    if square_pixels:
        d["f"] = 0.5 * (d["fx"] + d["fy"])
    return np.array([d[n] for n in _columns(square_pixels)])


def _problem(cam: CameraModel, target_points, pixels, view_index, rvecs, tvecs, square_pixels: bool) -> Problem:
    names = cam.param_names
    cols = _columns(square_pixels)
    take = [names.index(n) for n in cols if n not in ("f",)]
    rows = np.repeat(view_index, 2)

    def residuals(vals):
        m = _to_model(cam, vals["camera"], square_pixels)
        pose = vals["pose"]
        uv, J = m.project(target_points, pose[view_index, :3], pose[view_index, 3:], jacobians=True)
        Ji = J.intrinsics
        if square_pixels:
            Jc = np.concatenate([(Ji[..., 0] + Ji[..., 1])[..., None], Ji[..., take]], axis=-1)
        else:
            Jc = Ji[..., take]
        r = (uv - pixels).reshape(-1)
        if not np.all(np.isfinite(r)):
            r = np.where(np.isfinite(r), r, 1e6)    # a point the trial model cannot project: a large residual
        return r, {"camera": Jc.reshape(-1, len(cols)), "pose": J.pose.reshape(-1, 6)}

    blocks = [Block("camera", _from_model(cam, square_pixels), cols),
              Block("pose", np.c_[rvecs, tvecs], POSE_COLUMNS, per_item=True)]
    return Problem(blocks, residuals, row_items={"pose": rows}, row_dim=2, groups=view_index)


def _correlations(res: EngineResult):
    names = [n.split(".", 1)[1] for n in res.covariance_names]
    C = res.covariance
    s = np.sqrt(np.maximum(np.diag(C), 1e-300))
    R = C / np.outer(s, s)
    out = {}
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            out[f"{names[i]}/{names[j]}"] = float(R[i, j])
    return names, R, out


def _step_result(name, free, res: EngineResult, cam, square_pixels) -> StepResult:
    m = _to_model(cam, res.values["camera"], square_pixels)
    std = dict(zip(_columns(square_pixels), map(float, res.std["camera"])))
    _, _, corr = _correlations(res)
    return StepResult(name, tuple(free), m.as_dict(), std, corr, float(res.rms), int(res.iterations))


def calibrate_scheimpflug(obs: Observations, strategy: str = "stepwise", tilt_guess=(0.0, 0.0),
                          square_pixels: bool = True, initial: CameraModel | None = None,
                          loss: str = "linear", loss_scale: float = 1.0) -> ScheimpflugCalibration:
    """Calibrate a Scheimpflug camera from planar-target observations.

    Parameters
    ----------
    obs : dot centers (or corners) of a planar target in several views.
    strategy : ``"stepwise"`` (paper 003's steps 3–5, then everything but the principal point),
        ``"paper"`` (steps 3–5 only) or ``"joint"`` (one solve, all free).
    tilt_guess : (αS, βS) from the data sheet, radians (the starting tilt).
    square_pixels : one focal length ``f`` (the paper's model) or ``fx``, ``fy``.
    initial : optional starting model (instead of step 2's closed form; poses still from Zhang).
    loss, loss_scale : the engine's robust loss.

    Raises
    ------
    SightlineError : unknown strategy.
    TooFewViewsError : fewer than 3 usable views.
    DegenerateGeometryError : the views do not determine the parameters.

    Returns
    -------
    ScheimpflugCalibration
    """
    if strategy not in STRATEGIES:
        raise SightlineError(f"unknown strategy {strategy!r}; known: {', '.join(STRATEGIES)}")
    views = [v for v in obs.views if len(v) >= MIN_POINTS_PER_VIEW]
    rejected = list(obs.rejected) + [(v.name, f"only {len(v)} features (need {MIN_POINTS_PER_VIEW})")
                                     for v in obs.views if len(v) < MIN_POINTS_PER_VIEW]
    if len(views) < 3:
        raise TooFewViewsError(f"Scheimpflug calibration needs at least 3 usable views, got {len(views)}")
    cam0, rvecs, tvecs = initial_values(obs, views, tilt_guess)
    if initial is not None:
        if initial.name != "scheimpflug":
            raise ModelError(f"the initial model must be a scheimpflug model, got {initial.name!r}")
        cam0 = initial
    sub = Observations(obs.target, obs.image_size, tuple(views))
    vidx, pts, px = sub.stacked()
    problem = _problem(cam0, pts, px, vidx, rvecs, tvecs, square_pixels)
    cols = _columns(square_pixels)
    fcols = cols[:1] if square_pixels else cols[:2]
    kw = dict(loss=loss, loss_scale=loss_scale)
    steps = []
    # always start by refining f and the poses from the closed form (the shared start of both strategies)
    res = problem.solve(fix=[f"camera.{c}" for c in cols if c not in fcols], **kw)
    steps.append(_step_result("f and poses", fcols, res, cam0, square_pixels))
    if strategy in ("stepwise", "paper"):
        for name, free in STEPS + ((REFINE_STEP,) if strategy == "stepwise" else ()):
            free_cols = fcols + free
            res = problem.solve(fix=[f"camera.{c}" for c in cols if c not in free_cols], values=res.values, **kw)
            steps.append(_step_result(name, free_cols, res, cam0, square_pixels))
        # the full covariance at the stepwise solution (no iteration: the joint problem evaluated there)
        final = problem.solve(values=res.values, max_iterations=0, **kw)
    else:
        final = problem.solve(values=res.values, **kw)
        steps.append(_step_result("joint", cols, final, cam0, square_pixels))
    if not np.all(np.isfinite(final.covariance)):
        raise DegenerateGeometryError("the calibration is undetermined (the covariance is not finite)")
    last = final if strategy == "joint" else res
    cam = _to_model(cam0, last.values["camera"], square_pixels)
    names, R, _ = _correlations(final)
    std_cols = dict(zip(cols, map(float, final.std["camera"])))
    std = {n: std_cols.get(n, std_cols.get("f", 0.0) if n in ("fx", "fy") else 0.0) for n in cam.param_names}
    pose = last.values["pose"]
    return ScheimpflugCalibration(
        model=cam, strategy=strategy, steps=tuple(steps), std=std, correlation=R, correlation_names=tuple(names),
        poses=poses_from_vectors(pose), rms=float(final.rms), per_view_rms=final.group_rms,
        sigma=float(final.sigma), view_names=tuple(v.name for v in views), rejected=tuple(rejected),
        initial=cam0, engine=final)


# ---------------------------------------------------------------------------------------------- model conversion
@dataclass(frozen=True)
class ModelFit:
    """The result of :func:`fit_model`: ``model`` reproduces ``source`` over the image to ``rms_px``.

    Parameters
    ----------
    model : CameraModel
        The fitted model, of the kind ``name`` given to :func:`fit_model`.
    source : CameraModel
        The model it reproduces.
    rms_px, max_px : float
        Rms and max pixel difference over the lattice.
    n_points : int
        Lattice points used.
    """

    model: CameraModel
    source: CameraModel
    rms_px: float
    max_px: float
    n_points: int

    def to_dict(self) -> dict:
        """The JSON form.

        Returns
        -------
        dict
        """
        return {"source": self.source.to_dict(), "model": self.model.to_dict(), "rms_px": self.rms_px,
                "max_px": self.max_px, "n_points": self.n_points}


def fit_model(source: CameraModel, name: str, grid: int = 25, fix=("skew",), margin: float = 0.0) -> ModelFit:
    """Fit a camera model of kind ``name`` to ``source`` over its image (the same camera frame).

    The source's rays through a ``grid × grid`` lattice of pixels (inset by ``margin`` px) are
    projected by the fitted model; the engine minimises the pixel differences over its parameters
    (``fix`` held at their starting values, which are the source's shared intrinsics, distortion 0,
    tilt 0). The residual left is the conversion's error.

    Raises
    ------
    ModelError : unknown model or parameter names in ``fix``.

    Parameters
    ----------
    source : CameraModel
    name : str
        Registered model name of the fit.
    grid : int
    fix : sequence of str
    margin : float
        px.

    Returns
    -------
    ModelFit
    """
    spec = get_spec(name)
    bad = [p for p in fix if p not in spec.param_names]
    if bad:
        raise ModelError(f"model {name!r} has no parameter(s) {', '.join(bad)}")
    w, h = source.image_size
    u, v = np.meshgrid(np.linspace(margin, w - 1 - margin, grid), np.linspace(margin, h - 1 - margin, grid))
    px = np.stack([u.ravel(), v.ravel()], -1)
    rays = source.unproject(px)
    ok = np.all(np.isfinite(rays), -1)
    px, rays = px[ok], rays[ok]
    d = source.as_dict()
    start = CameraModel.create(name, source.image_size, **{k: d[k] for k in ("fx", "fy", "cx", "cy", "skew")})

    def residuals(vals):
        uv, J = start.replace(vals["camera"]).project(rays, jacobians=True)
        r = (uv - px).reshape(-1)
        return np.where(np.isfinite(r), r, 1e6), {"camera": J.intrinsics.reshape(-1, spec.n_params)}

    problem = Problem([Block("camera", start.params, spec.param_names)], residuals, row_dim=2)
    res = problem.solve(fix=[f"camera.{p}" for p in fix], uncertainty=False)
    model = start.replace(res.values["camera"])
    err = np.linalg.norm(model.project(rays) - px, axis=-1)
    return ModelFit(model, source, float(np.sqrt(np.mean(err**2))), float(err.max()), int(len(px)))
