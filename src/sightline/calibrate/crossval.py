"""Cross-validation of a calibration, and the difference of two calibrations.

**The comparison** (:func:`diff`), as mrcal's ``show-projection-diff`` does it: the two cameras'
frames are each defined only by their own solve, so the pixels of a grid over the image are
unprojected by camera A to points at range ``d`` (directions, at infinity), the rigid motion
``T`` (a rotation, and at a finite range a translation) that maps them to where camera B
projects them back onto the same pixels is fitted by least squares in pixels, and the difference
is what remains: ``D(q) = project_B(T · unproject_A(q)) − q``, ``diff_rms_px = sqrt(mean |D|²)``.

**The prediction.** To first order ``D = (I − P)(G_B δg_B − H_A G_A δg_A)``: ``G`` is the effect of
a camera's free intrinsics on the projection of a fixed point, ``H_A`` carries A's through the
unprojection and the alignment, and ``(I − P)`` removes whatever the fitted motion absorbs (``P``
projects onto the span of the motion's Jacobian). With the two independent intrinsic covariances
``Σ_A``, ``Σ_B`` (the poses marginalised), ``C · diff_rms² = |D|²`` is distributed as ``Σ λ_i χ²₁``
with ``λ`` the eigenvalues of the covariance of ``D``; ``expected_rms_px = sqrt(Σ λ / C)`` and the
p-value of the observed difference comes from that distribution (drawn with a fixed seed).

**Cross-validation** (:func:`cross_validate`): the usable views are split into two interleaved
halves (even and odd positions: each half spans the whole capture), each is calibrated with the
same settings, and the two are compared as above. The covariances are scaled with the pixel
noise measured **without a model** (:func:`sightline.calibrate.uncertainty.pixel_noise`), not with
the fits' σ̂: a wrong model inflates σ̂ and would then look consistent with itself.

**The verdict** uses the cross-validation difference only: ``model-error`` when its p-value is
below :data:`ALPHA` (the difference is larger than the noise can explain), ``consistent``
otherwise, ``too-few-views`` when a half has fewer than :data:`MIN_VIEWS_PER_HALF` usable views or
does not calibrate. The residual structure is reported beside it, as evidence, not folded into
the verdict: ``residual_sigma_ratio`` (the full fit's σ̂ over the measured noise; 1 for a right
model and white noise) and ``neighbour_correlation`` (the mean correlation of the residual vectors
of neighbouring corners of a view; ≈ 0 for white noise, near 1 for an unmodelled smooth effect).
Both also flag errors the cross-validation cannot see — an unflat board or a smooth detector bias
that every view shares — which is why they are not the verdict.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.calibrate.camera import MIN_POINTS_PER_VIEW, calibrate_camera
from sightline.calibrate.uncertainty import (MissingCovarianceError, UncertaintyInputError, _check_distance,
                                             _free_index, grid_pixels, pixel_noise, solve_covariance)
from sightline.errors import DegenerateGeometryError, SightlineError, TooFewViewsError
from sightline.observations import Observations

#: a half needs this many usable views, else the verdict is ``too-few-views``
MIN_VIEWS_PER_HALF = 5
#: significance level of the cross-validation test
ALPHA = 0.01
#: draws of the null distribution of the difference (fixed seed: the verdict is deterministic)
NULL_DRAWS = 20000

VERDICTS = ("consistent", "model-error", "too-few-views")
#: residual evidence above these is reported as a warning (not folded into the verdict)
WARN_SIGMA_RATIO = 1.3
WARN_NEIGHBOUR_CORRELATION = 0.15


class CalibrationMismatchError(SightlineError):
    """Two calibrations (or a camera and observations) that cannot be compared."""


@dataclass(frozen=True, eq=False)
class DiffResult:
    """The comparison of two calibrations (:func:`diff`).

    Parameters
    ----------
    diff_rms_px : float
        rms over the grid of the aligned projection difference, px.
    diff : (H_cells, W_cells) ndarray
        |D| per grid cell, px.
    pixels : (H_cells, W_cells, 2) ndarray
        The cell centres.
    rotation : (3,) ndarray
        The fitted rotation from A's camera frame to B's (rotation vector, rad).
    translation : (3,) ndarray
        The fitted translation (target units; 0 at infinity).
    distance : float or None
        Range of the compared points (None: infinity).
    expected_rms_px : float or None
        What the two covariances predict for ``diff_rms_px`` (None without covariances).
    p_value : float or None
        Probability under the noise alone of a difference at least this large.
    ratio : float or None
        ``diff_rms_px / expected_rms_px``.
    ratio_threshold : float or None
        The ratio above which the p-value falls below :data:`ALPHA`.
    noise_px : tuple or None
        The pixel noise each camera's covariance was scaled with.
    valid_fraction : float
        Fraction of the grid cells both models map one-to-one (a model that folds inside the image,
        typically an over-fitted one, loses cells; the rest are compared).
    """

    diff_rms_px: float
    diff: np.ndarray
    pixels: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    distance: float | None
    expected_rms_px: float | None = None
    p_value: float | None = None
    ratio: float | None = None
    ratio_threshold: float | None = None
    noise_px: tuple | None = None
    valid_fraction: float = 1.0

    def to_dict(self) -> dict:
        """A JSON-ready summary (no per-cell arrays).

        Returns
        -------
        dict
        """
        return {"diff_rms_px": self.diff_rms_px, "diff_max_px": float(np.nanmax(self.diff)),
                "expected_rms_px": self.expected_rms_px, "ratio": self.ratio, "p_value": self.p_value,
                "ratio_threshold": self.ratio_threshold, "distance": self.distance,
                "rotation_deg": float(np.degrees(np.linalg.norm(self.rotation))),
                "translation": [float(x) for x in self.translation],
                "noise_px": None if self.noise_px is None else [None if x is None else float(x) for x in self.noise_px],
                "grid": [int(self.diff.shape[1]), int(self.diff.shape[0])], "valid_fraction": self.valid_fraction}


def _model_of(c):
    return c.model


def _valid_cells(model_a, model_b, pixels) -> np.ndarray:
    """Cells both cameras map one-to-one: A unprojects them and B projects the ray back near the pixel."""
    v = model_a.unproject(pixels)
    ok = np.isfinite(v).all(axis=1)
    with np.errstate(invalid="ignore"):
        ok &= np.isfinite(model_a.project(np.where(ok[:, None], v, 1.0))).all(axis=1)
        back = model_b.unproject(pixels)
        ok &= np.isfinite(back).all(axis=1)
    return ok


def _align(model_a, model_b, pixels, d, iterations: int = 20):
    """Fit (rvec, t) mapping A's unprojected points onto B's pixels; returns rvec, t, D, J_pose at the solution."""
    finite = np.isfinite(d)
    v = model_a.unproject(pixels)
    p = v * d if finite else v
    x = np.zeros(6)
    ncol = 6 if finite else 3
    for _ in range(iterations):
        uv, J = model_b.project(p, x[:3], x[3:], jacobians=True)
        r = (uv - pixels).reshape(-1)
        if not np.isfinite(r).all():
            raise CalibrationMismatchError("the two cameras do not see the same field (points fall outside B)")
        A = J.pose[..., :ncol].reshape(-1, ncol)
        step = np.linalg.lstsq(A, -r, rcond=1e-10)[0]
        x[:ncol] += step
        if np.abs(step).max() < 1e-12:
            break
    uv, J = model_b.project(p, x[:3], x[3:], jacobians=True)
    return x[:3], x[3:], uv - pixels, J, p


def _sqrt_psd(C) -> np.ndarray:
    """A square root L (L Lᵀ = C) of a covariance, negative rounding-level eigenvalues clipped to 0."""
    if C.size == 0:
        return np.zeros((0, 0))
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    return V * np.sqrt(np.maximum(w, 0.0))


def _null_quantiles(lam, observed_sq, seed=0):
    """P(Σ λ z² >= observed) and the (1 − ALPHA) quantile of Σ λ z², by drawing (fixed seed)."""
    lam = lam[lam > 1e-14 * max(lam.max(), 1e-300)]
    rng = np.random.default_rng(seed)
    draws = (rng.standard_normal((NULL_DRAWS, len(lam))) ** 2) @ lam
    p = float((np.sum(draws >= observed_sq) + 1) / (NULL_DRAWS + 1))
    return p, float(np.quantile(draws, 1 - ALPHA))


def diff(cal_a, cal_b, distance=None, grid=(16, 12), noise_px=None) -> DiffResult:
    """Compare two calibrations of one camera over the image (see the module docstring).

    Parameters
    ----------
    cal_a, cal_b : CameraCalibration, CameraFile or SolveCovariance
        The two calibrations (same image size). Without covariances only the difference is given.
    distance : float or None
        Range (target units) of the compared points; None or inf: at infinity (rotation only).
    grid : (W_cells, H_cells)
    noise_px : float, (float, float) or None
        Pixel noise to scale each covariance with (e.g. measured by
        :func:`~sightline.calibrate.uncertainty.pixel_noise`); None: each file's measured noise if it
        has one, else its fit's σ̂.

    Returns
    -------
    DiffResult

    Raises
    ------
    CalibrationMismatchError
        Different image sizes or fields of view that do not overlap.
    UncertaintyInputError
        ``distance`` <= 0 or a bad grid.
    """
    d = _check_distance(distance)
    ma, mb = _model_of(cal_a), _model_of(cal_b)
    if tuple(ma.image_size) != tuple(mb.image_size):
        raise CalibrationMismatchError(f"the calibrations have different image sizes {tuple(ma.image_size)} and "
                                       f"{tuple(mb.image_size)}")
    px = grid_pixels(ma.image_size, grid)
    ok = _valid_cells(ma, mb, px.reshape(-1, 2))
    if ok.mean() < 0.5:
        raise CalibrationMismatchError(f"the two models map only {100 * ok.mean():.0f} % of the image one-to-one "
                                       "(a model folds inside the image); they cannot be compared")
    q = px.reshape(-1, 2)[ok]
    rvec, t, D, J, p = _align(ma, mb, q, d)
    mag = np.linalg.norm(D, axis=1)
    rms = float(np.sqrt(np.mean(mag**2)))
    grid_mag = np.full(len(ok), np.nan)
    grid_mag[ok] = mag
    res = dict(diff_rms_px=rms, diff=grid_mag.reshape(px.shape[:2]), pixels=px, rotation=rvec, translation=t,
               distance=None if not np.isfinite(d) else d, valid_fraction=float(ok.mean()))
    try:
        sa, sb = solve_covariance(cal_a), solve_covariance(cal_b)
    except MissingCovarianceError:
        return DiffResult(**res)
    if noise_px is None:
        na = sa.noise_px if sa.noise_px is not None else sa.sigma
        nb = sb.noise_px if sb.noise_px is not None else sb.sigma
    else:
        na, nb = (noise_px, noise_px) if np.isscalar(noise_px) else tuple(noise_px)
    sa, sb = sa.scaled(na), sb.scaled(nb)
    ncol = 6 if np.isfinite(d) else 3
    C = len(q)
    # B: its intrinsics at the aligned point; A: through the unprojection (fixed range) and the rotation
    _, JB = mb.project(p, rvec, t, jacobians=True)
    GB = JB.intrinsics[..., _free_index(mb, sb.names)]                       # (C, 2, nB)
    _, JA = ma.project(p, jacobians=True)
    GA = JA.intrinsics[..., _free_index(ma, sa.names)]                       # (C, 2, nA)
    H = JB.points @ np.linalg.pinv(JA.points)                                # (C, 2, 2): dD / d(A's pixel)
    FA = -(H @ GA).reshape(2 * C, -1)
    FB = GB.reshape(2 * C, -1)
    T = J.pose[..., :ncol].reshape(2 * C, ncol)
    U, s, _ = np.linalg.svd(T, full_matrices=False)
    U = U[:, s > 1e-10 * s.max()]

    def resid(F):
        return F - U @ (U.T @ F)

    F = np.concatenate([resid(FA) @ _sqrt_psd(sa.covariance), resid(FB) @ _sqrt_psd(sb.covariance)],
                       axis=1)                                               # D ≈ F z, z ~ N(0, I)
    lam = np.linalg.svd(F, compute_uv=False) ** 2
    expected = float(np.sqrt(lam.sum() / C))
    p_value, q99 = _null_quantiles(lam, C * rms**2)
    res.update(expected_rms_px=expected, p_value=p_value, ratio=rms / expected if expected > 0 else float("inf"),
               ratio_threshold=float(np.sqrt(q99 / C)) / expected if expected > 0 else None, noise_px=(na, nb))
    return DiffResult(**res)


# ------------------------------------------------------------------------------------------ residual structure
def residual_structure(calibration, target) -> dict:
    """Evidence of model error in a fit's residuals.

    Parameters
    ----------
    calibration : CameraCalibration
        With ``feature_ids`` (this sightline's results have them).
    target : planar grid target (``cols``)

    Returns
    -------
    dict
        ``neighbour_correlation``: mean over views of ``Σ r_i·r_j / Σ |r|²`` over pairs of grid
        neighbours (row and column), residual vectors ``r`` taken relative to the view's mean;
        ≈ 0 (slightly negative) for white noise, towards 1 for a smooth unmodelled effect.
        ``pairs``: how many neighbour pairs entered.
    """
    ids = getattr(calibration, "feature_ids", None)
    cols = getattr(target, "cols", None)
    if ids is None or cols is None:
        return {"neighbour_correlation": None, "pairs": 0}
    r = np.asarray(calibration.residuals, float)
    vidx = np.asarray(calibration.view_index)
    num = den = 0.0
    pairs = 0
    for v in np.unique(vidx):
        sel = vidx == v
        rv = r[sel] - r[sel].mean(0)
        key = {int(i): k for k, i in enumerate(ids[sel])}
        for i, k in key.items():
            for j in ((i + 1) if (i + 1) % cols else None, i + cols):
                if j is not None and j in key:
                    num += float(rv[k] @ rv[key[j]])
                    pairs += 1
        den += float(np.sum(rv * rv))
    corr = (num / pairs) / (den / len(r)) if pairs and den > 0 else None     # E[r_i·r_j] / E[|r|²]
    return {"neighbour_correlation": None if corr is None else float(corr), "pairs": int(pairs)}


# ------------------------------------------------------------------------------------------ cross-validation
@dataclass(frozen=True, eq=False)
class CrossValidation:
    """The result of :func:`cross_validate`.

    Parameters
    ----------
    verdict : str
        ``consistent``, ``model-error`` or ``too-few-views``.
    diff_rms_px, expected_rms_px, ratio : float or None
        The halves' aligned difference, what the noise predicts, their ratio.
    p_value, ratio_threshold : float or None
        See :class:`DiffResult`.
    noise_px : float
        The measured (model-free) pixel noise the prediction used.
    sigma_px : float or None
        The full fit's σ̂.
    residual_sigma_ratio : float or None
        ``sigma_px / noise_px``.
    neighbour_correlation : float or None
        See :func:`residual_structure`.
    halves : tuple of tuple of str
        The view names of the two halves.
    reason : str
        One sentence on why the verdict.
    diff : DiffResult or None
    warnings : tuple of str
        Residual evidence of an unmodelled effect (σ̂ above :data:`WARN_SIGMA_RATIO` × the measured
        noise, neighbour correlation above :data:`WARN_NEIGHBOUR_CORRELATION`).
    """

    verdict: str
    diff_rms_px: float | None
    expected_rms_px: float | None
    ratio: float | None
    p_value: float | None
    ratio_threshold: float | None
    noise_px: float | None
    sigma_px: float | None
    residual_sigma_ratio: float | None
    neighbour_correlation: float | None
    halves: tuple
    reason: str
    diff: DiffResult | None = field(default=None, repr=False)
    warnings: tuple = ()

    def to_dict(self) -> dict:
        """The JSON form (``cross_validation`` key of ``calibrate --cross-validate --json``).

        Returns
        -------
        dict
        """
        return {"diff_rms_px": self.diff_rms_px, "expected_rms_px": self.expected_rms_px, "ratio": self.ratio,
                "verdict": self.verdict, "p_value": self.p_value, "ratio_threshold": self.ratio_threshold,
                "noise_px": self.noise_px, "noise_source": "grid smoothness (model-free)",
                "sigma_px": self.sigma_px, "residual_sigma_ratio": self.residual_sigma_ratio,
                "neighbour_correlation": self.neighbour_correlation, "reason": self.reason,
                "warnings": list(self.warnings), "halves": [list(h) for h in self.halves]}


def split_halves(obs: Observations):
    """The two interleaved halves (even / odd positions) of the usable views.

    Parameters
    ----------
    obs : Observations

    Returns
    -------
    (Observations, Observations)
    """
    views = [v for v in obs.views if len(v) >= MIN_POINTS_PER_VIEW]
    return (Observations(obs.target, obs.image_size, tuple(views[0::2])),
            Observations(obs.target, obs.image_size, tuple(views[1::2])))


def cross_validate(obs: Observations, model: str = "opencv5", fix=(), free=(), loss: str = "linear",
                   loss_scale: float = 1.0, distance=None, grid=(16, 12), noise_px: float | None = None,
                   full=None) -> CrossValidation:
    """Calibrate two halves of the views and test their difference against the noise (module docstring).

    Parameters
    ----------
    obs : Observations of a planar grid target.
    model, fix, free, loss, loss_scale : as for :func:`sightline.calibrate.calibrate_camera`.
    distance : float or None
        Range of the compared points (target units); None: at infinity.
    grid : (W_cells, H_cells) of the comparison.
    noise_px : float, optional
        Pixel noise to predict with; default: measured on ``obs`` by
        :func:`~sightline.calibrate.uncertainty.pixel_noise`.
    full : CameraCalibration, optional
        The calibration on all views (for the residual evidence); calibrated here if not given.

    Returns
    -------
    CrossValidation
    """
    _check_distance(distance)
    noise = float(pixel_noise(obs).sigma_px) if noise_px is None else float(noise_px)
    if not (np.isfinite(noise) and noise > 0):
        raise UncertaintyInputError(f"pixel noise must be > 0 px, got {noise!r}")
    a, b = split_halves(obs)
    halves = (tuple(v.name for v in a.views), tuple(v.name for v in b.views))
    sigma = rs = corr = None
    try:
        if full is None:
            full = calibrate_camera(obs, model, fix=fix, free=free, loss=loss, loss_scale=loss_scale)
        sigma = float(full.sigma)
        rs = sigma / noise
        corr = residual_structure(full, obs.target)["neighbour_correlation"]
    except (TooFewViewsError, DegenerateGeometryError):
        full = None

    warnings = []
    if rs is not None and rs > WARN_SIGMA_RATIO:
        warnings.append(f"the fit's residual std ({sigma:.3g} px) is {rs:.2g}x the measured corner noise "
                        f"({noise:.3g} px)")
    if corr is not None and corr > WARN_NEIGHBOUR_CORRELATION:
        warnings.append(f"residuals of neighbouring corners are correlated ({corr:.2f}): an unmodelled smooth effect "
                        "(lens model, unflat board, detector bias); one that all views share does not show in the "
                        "cross-validation")
    warnings = tuple(warnings)

    def few(why):
        return CrossValidation("too-few-views", None, None, None, None, None, noise, sigma, rs, corr, halves, why,
                               warnings=warnings)

    if min(a.n_views, b.n_views) < MIN_VIEWS_PER_HALF:
        return few(f"the halves have {a.n_views} and {b.n_views} usable views; cross-validation needs "
                   f"{MIN_VIEWS_PER_HALF} in each ({2 * MIN_VIEWS_PER_HALF} in all)")
    try:
        ca = calibrate_camera(a, model, fix=fix, free=free, loss=loss, loss_scale=loss_scale)
        cb = calibrate_camera(b, model, fix=fix, free=free, loss=loss, loss_scale=loss_scale)
        dr = diff(ca, cb, distance, grid, noise_px=noise)
    except (TooFewViewsError, DegenerateGeometryError, MissingCovarianceError) as exc:
        return few(f"a half does not calibrate on its own: {exc}")
    except CalibrationMismatchError as exc:
        return CrossValidation("model-error", None, None, None, None, None, noise, sigma, rs, corr, halves,
                               f"the halves' models cannot be compared: {exc}", warnings=warnings)
    if dr.p_value < ALPHA:
        verdict = "model-error"
        why = (f"the halves differ by {dr.diff_rms_px:.3g} px rms where the measured noise "
               f"({noise:.3g} px) predicts {dr.expected_rms_px:.3g} px (p = {dr.p_value:.2g} < {ALPHA})")
    else:
        verdict = "consistent"
        why = (f"the halves differ by {dr.diff_rms_px:.3g} px rms, as the measured noise ({noise:.3g} px) "
               f"predicts ({dr.expected_rms_px:.3g} px; p = {dr.p_value:.2g})")
    return CrossValidation(verdict, dr.diff_rms_px, dr.expected_rms_px, dr.ratio, dr.p_value, dr.ratio_threshold,
                           noise, sigma, rs, corr, halves, why, dr, warnings)
