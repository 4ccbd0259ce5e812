"""A field of asymmetric light spreads for the corner fit: the real-image bias the symmetric model leaves.

The default corner model (:mod:`sightline.detect.subpixel`) blurs an X-junction with one centred
Gaussian. A real lens off its axis spreads light asymmetrically: a flare outwards (coma), and on some
cameras a tail upwards. A fit with a symmetric model then lands between the spread's core and its
centroid, at a place that depends on the window (docs/benchmarks.md §7). A :class:`SpreadField`
describes the spread as a mixture: a core plus components, each carrying a fraction of the light,
with its own extra Gaussian width and an offset from the *centroid* that may grow with the distance
from the image centre::

    PSF(x) = w_0 G(x − o_0; s) + Σ_k w_k(p) G(x − o_k(p); sqrt(s² + 2 σ_k(p)²)),
    o_k(p) = offset_k + radial_k (p − centre),   σ_k(p) = sigma_k + sigma_radial_k |p − centre|,
    w_k(p) = weight_k + weight_radial_k |p − centre|,   w_0 = 1 − Σ w_k,   o_0 = −Σ w_k o_k / w_0

(``s`` = √2 × the corner's own fitted blur, ``p`` the corner's position). Because the offsets are
measured from the centroid, the corner that :func:`sightline.detect.subpixel.refine_saddle` reports
with ``spread=`` is the PSF's centroid: the point a dot centroid gives, the same for every edge
orientation (the definition the PSF-linear judge of :mod:`sightline.detect.moment` measures). The
field is a property of the lens and camera, the same for every view; :func:`estimate_spread_field`
fits it to a set's corners by profile likelihood (variable projection and Gauss–Newton by default).

The renderer's coma (:func:`sightline.synth.psf.apply_coma`: a core ``(1 − w)`` moved inwards by
``coma · r / r_corner`` and a tail ``w`` of width ``σ_t`` moved outwards so that the centroid stays put)
is :func:`coma_field` exactly, up to the renderer's Gaussian core blur, which the fit's own blur takes;
with ``tail_growth`` (a tail that widens with the radius, as a real lens's comatic flare does) it is
``coma_field(..., tail_growth=)``, the form :func:`estimate_spread_field` fits by default.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sightline.errors import SightlineError


def _reach(centre) -> float:
    """The distance (px) from a field's centre to the pixel origin: the image corner's from an image's centre."""
    return float(np.hypot(*centre))


@dataclass(frozen=True)
class SpreadComponent:
    """One non-core part of a :class:`SpreadField`.

    Parameters
    ----------
    weight : float
        Fraction of the light (0 < weight; the components' weights sum to less than 1).
    sigma : float
        Extra Gaussian width (px) on top of the corner's fitted blur.
    offset : tuple of float
        Offset (px, x y) from the centroid, the same everywhere.
    radial : float
        Offset growing with the position: ``radial × (p − centre)`` more (px per px).
    sigma_radial : float
        Width growing with the distance from the centre: ``sigma_radial × |p − centre|`` more (px
        per px, ≥ 0). A lens's coma flare grows in length and in width with the field angle.
    weight_radial : float
        Fraction of the light growing with the distance from the centre: ``weight_radial × |p −
        centre|`` more (per px, ≥ 0; ``weight`` may then be 0), up to the image corner (the field's
        ``reach``) and constant beyond. A lens's comatic flare also gathers more of the light further
        off axis.
    """

    weight: float
    sigma: float
    offset: tuple[float, float] = (0.0, 0.0)
    radial: float = 0.0
    sigma_radial: float = 0.0
    weight_radial: float = 0.0


@dataclass(frozen=True)
class SpreadField:
    """An asymmetric light spread over the image (module docstring).

    Parameters
    ----------
    components : tuple of SpreadComponent
        The parts beside the core.
    centre : tuple of float
        The point (px) the radial offsets grow from (the image centre).
    """

    components: tuple[SpreadComponent, ...]
    centre: tuple[float, float]

    def __post_init__(self):
        if not all(np.isfinite([c.weight, c.sigma, c.radial, c.sigma_radial, c.weight_radial, *c.offset]).all()
                   for c in self.components):
            raise SightlineError("a spread component has a non-finite weight, width or offset")
        # the weights at the image's corner (the centre's distance from the pixel origin, for an image
        # centred on it): a weight that grows with the radius is largest there
        reach = self.reach
        total = sum(c.weight + c.weight_radial * reach for c in self.components)
        if any(c.weight < 0 or c.weight_radial < 0 or c.weight + c.weight_radial * reach <= 0 or c.sigma < 0
               or c.sigma_radial < 0 for c in self.components) or total >= 1.0:
            raise SightlineError(f"spread components need weights > 0 summing below 1 (at the image corner too) and "
                                 f"widths >= 0, got {[(c.weight, c.weight_radial, c.sigma) for c in self.components]}")

    @property
    def reach(self) -> float:
        """The distance (px) from the centre to the pixel origin: the image corner's, for a centred field."""
        return _reach(self.centre)

    def parts(self, points: np.ndarray) -> list[tuple[float, float | np.ndarray, np.ndarray]]:
        """``(weight, extra sigma, offsets (n, 2))`` of the core and every component at ``points`` (n, 2).

        The weight and the extra sigma are floats, or (n, 1) arrays for a component whose weight or
        width grows with the distance from the centre (``weight_radial``, ``sigma_radial`` > 0).

        Parameters
        ----------
        points : ndarray (n, 2)
            Corner positions (px).

        Returns
        -------
        list of tuple
            The core first; offsets from the centroid, so that the weighted offsets sum to zero.
        """
        u = np.asarray(points, float).reshape(-1, 2) - np.asarray(self.centre, float)
        return _component_parts(self.components, u, np.linalg.norm(u, axis=1)[:, None], self.reach)

    def to_dict(self) -> dict:
        """JSON-ready form (``from_dict`` reads it back).

        Returns
        -------
        dict
        """
        return {"centre": list(map(float, self.centre)),
                "components": [{"weight": c.weight, "sigma": c.sigma, "offset": list(map(float, c.offset)),
                                "radial": c.radial, "sigma_radial": c.sigma_radial, "weight_radial": c.weight_radial}
                               for c in self.components]}

    @classmethod
    def from_dict(cls, d: dict) -> "SpreadField":
        """The field of :meth:`to_dict`'s form.

        Parameters
        ----------
        d : dict
            ``centre`` and ``components`` (each ``weight``, ``sigma``, ``offset``, ``radial``, and
            optionally ``sigma_radial`` and ``weight_radial``, 0 where absent).

        Returns
        -------
        SpreadField
        """
        return cls(tuple(SpreadComponent(float(c["weight"]), float(c["sigma"]), tuple(map(float, c["offset"])),
                                         float(c["radial"]), float(c.get("sigma_radial", 0.0)),
                                         float(c.get("weight_radial", 0.0)))
                         for c in d["components"]),
                   tuple(map(float, d["centre"])))


def _component_parts(components, u: np.ndarray, r: np.ndarray, reach: float) -> list:
    """:meth:`SpreadField.parts` of ``components`` at corners ``u`` = p − centre (n, 2), ``r`` = |u| (n, 1),
    without the field's checks (the Gauss–Newton estimate's derivatives step a little outside them)."""
    # a weight that grows stops at the image corner (``reach``), where the field checked it
    out = [(c.weight + c.weight_radial * np.minimum(r, reach) if c.weight_radial else c.weight,
            c.sigma + c.sigma_radial * r if c.sigma_radial else c.sigma,
            np.asarray(c.offset, float) + c.radial * u) for c in components]
    w0 = 1.0 - sum(w for w, _, _ in out)
    o0 = -sum(w * o for w, _, o in out) / w0 if out else np.zeros_like(u)
    return [(w0, 0.0, o0)] + out


def coma_field(coma: float, image_size, tail_weight: float = 0.3, tail_sigma: float = 1.2,
               tail_growth: float = 0.0, centre_weight: float | None = None) -> SpreadField:
    """The renderer's coma (:func:`sightline.synth.psf.apply_coma`) as a :class:`SpreadField`.

    Parameters
    ----------
    coma : float
        Inward displacement (px) of the core at the image corner.
    image_size : (int, int)
        Width, height (px).
    tail_weight, tail_sigma : float
        The renderer's tail fraction and width.
    tail_growth : float
        The tail width's growth per px of radius (``apply_coma(tail_growth=)``).
    centre_weight : float, optional
        The tail's fraction at the centre, growing to ``tail_weight`` at the image corner
        (``apply_coma(centre_weight=)``).

    Returns
    -------
    SpreadField
        One component: the tail, ``(1 − w) / w · coma / r_corner`` × (p − centre) out from the
        centroid (so the core is ``coma · r / r_corner`` in).
    """
    w, h = image_size
    cx, cy = (w - 1) / 2, (h - 1) / 2
    scale = coma / _reach((cx, cy))
    radial = float(scale * (1 - tail_weight) / tail_weight)
    if centre_weight is not None:
        return SpreadField((SpreadComponent(centre_weight, tail_sigma, (0.0, 0.0), radial, tail_growth,
                                            (tail_weight - centre_weight) / _reach((cx, cy))),), (cx, cy))
    return SpreadField((SpreadComponent(tail_weight, tail_sigma, (0.0, 0.0), radial, tail_growth),), (cx, cy))


#: the one-component families :func:`estimate_spread_field` fits: ``"coma"`` a flare whose offset, width
#: and weight grow with the distance from the centre (weight, sigma, sigma_radial, radial, weight_radial),
#: ``"flare"`` one of constant width and weight (weight, sigma, radial)
FAMILIES = ("coma", "flare")
#: how :func:`estimate_spread_field` steps the field: ``"gauss-newton"`` (variable projection on fixed
#: windows, the default) or ``"nelder-mead"`` (the simplex on the refits' summed cost, windows re-centred)
METHODS = ("gauss-newton", "nelder-mead")


def _field_from(theta: np.ndarray, centre, family: str = "coma") -> SpreadField:
    """The field of the unconstrained parameters ``theta``: (logit of 2 × weight, log sigma, radial) for
    ``"flare"``; for ``"coma"`` (logit of 2 × the weight at the centre, sigma, sigma_radial, radial, the
    weight's growth from the centre to the image corner), the widths and the growth taken by their
    absolute values (a value of 0, where the issue-12 set's widths go, is then a point Nelder–Mead
    reaches: in log sigma it walked towards −∞ for 250 evaluations of its 400). Raises
    SightlineError where the weights reach 1 at the image corner."""
    weight = float(0.5 / (1.0 + np.exp(-theta[0])))
    if family == "flare":
        return SpreadField((SpreadComponent(weight, float(np.exp(theta[1])), (0.0, 0.0), float(theta[2])),),
                           tuple(centre))
    reach = _reach(centre)
    return SpreadField((SpreadComponent(weight, abs(float(theta[1])), (0.0, 0.0), float(theta[3]),
                                        abs(float(theta[2])), abs(float(theta[4])) / max(reach, 1e-12)),),
                       tuple(centre))


def _theta_from(component: SpreadComponent, family: str, centre) -> np.ndarray:
    """:func:`_field_from`'s ``theta`` of a one-component field's component."""
    logit = np.log(max(component.weight, 1e-9) / max(0.5 - component.weight, 1e-9))
    if family == "flare":
        return np.array([logit, np.log(max(component.sigma, 1e-3)), component.radial])
    return np.array([logit, component.sigma, component.sigma_radial, component.radial,
                     component.weight_radial * _reach(centre)])


def estimate_spread_field(corner_sets, image_size, max_evaluations: int = 500,
                          start: SpreadField | None = None, family: str = "coma",
                          method: str = "gauss-newton") -> tuple[SpreadField, dict]:
    """Fit a flare :class:`SpreadField` to a set's corners by profile likelihood.

    The field has one component beside the core, an off-axis flare: a fraction of the light,
    offset from the centroid by ``radial × (p − centre)`` and wider than the core. Family
    ``"coma"``: the fraction is ``weight + weight_radial × |p − centre|`` (at most half at the
    centre) and the extra width ``sigma + sigma_radial × |p − centre|``, a lens's comatic flare,
    which grows in length, in width and in the light it holds with the field (the renderer's
    ``apply_coma(tail_growth=, centre_weight=)`` is of this form). Family ``"flare"``: a
    constant fraction ``weight`` and width ``sigma`` (``apply_coma`` without growth). On the
    issue-12 set the coma family moves k1 across windows 3–10 by less than 0.5σ, against the flare's
    1.63σ (docs/benchmarks.md §7); on the shared sets it finds no growth and the flare's field.
    Every corner is refined with the field (:func:`sightline.detect.subpixel.refine_saddle`,
    ``spread=``) and the parameters are chosen to minimise the sum of the fits' weighted squared
    residuals. ``method="gauss-newton"`` (the default) places every window once, on the plain fit's
    corners, and steps the field by variable projection (:class:`_Profile`: each evaluation refits
    the corners from the best ones so far, the Jacobian needs no refit); ``"nelder-mead"`` is the
    simplex on the refits' cost with the windows re-centred, each evaluation a refit from the start
    (on the issue-12 set 13 s against 154 s for the same field in one run, docs/benchmarks.md §7).
    The field is the lens's, shared by all views: pass corners from several views, with windows
    wide enough to hold the spread (10 px or 0.4 × the spacing). A second component with a constant offset (an
    upward tail) was tried on the issue-12 set and left out: its estimate had two optima (a sharp
    copy of a quarter to a half of the light 0.6–1.1 px up, or 1.3 px down), and neither made the
    calibration more window-invariant; nor did an exponential upward tail, nor (with the
    Gauss–Newton estimate) a vertical widening of the blur (docs/benchmarks.md §7).

    Parameters
    ----------
    corner_sets : list of (image, corners (n, 2), dir_u (n, 2), dir_v (n, 2), half (n,))
        Views' corners, each with its image, edge directions and window half-widths.
    image_size : (int, int)
        Width, height (px); the radial offsets grow from its centre.
    max_evaluations : int
        The budget of cost evaluations (each a refit of every corner; Gauss–Newton's Jacobians
        come on top, each about two cost evaluations' time).
    start : SpreadField, optional
        Starting field, one component (default: 15 % of the light 1 px wider, 0.01 × the radius
        out; for ``"coma"`` also 0.002 px wider per px of radius and 5 % more of the light at the
        image corner). The first simplex steps 0.7 in the weight's logit, 0.4 in the log width,
        0.002 in the width's growth, 0.006 in the radial rate and 0.1 in the weight's growth to the
        corner (for ``"coma"``, 0.4 px in the width itself).
    family : {"coma", "flare"}
        The component's form (:data:`FAMILIES`).
    method : {"gauss-newton", "nelder-mead"}
        How the field is stepped (:data:`METHODS`).

    Returns
    -------
    field : SpreadField
    info : dict
        ``cost`` (the field's), ``cost_without`` (no spread), ``evaluations``, ``corners``;
        Gauss–Newton's also ``jacobians``.

    Raises
    ------
    SightlineError
        No corners, a start that is not one component, an unknown family or method.
    """
    from scipy.optimize import minimize

    from sightline.detect.subpixel import refine_saddle

    if family not in FAMILIES:
        raise SightlineError(f"spread family must be one of {', '.join(FAMILIES)}, got {family!r}")
    if method not in METHODS:
        raise SightlineError(f"spread estimate method must be one of {', '.join(METHODS)}, got {method!r}")
    if start is not None and len(start.components) != 1:
        raise SightlineError("the flare field has one component; start has "
                             f"{len(start.components)}")
    sets = [s for s in corner_sets if len(s[1])]
    if not sets:
        raise SightlineError("no corners to estimate a spread field from")
    w, h = image_size
    centre = ((w - 1) / 2, (h - 1) / 2)

    def cost(field):
        total = 0.0
        for img, c, du, dv, half in sets:
            _, ok, info = refine_saddle(img, c, du, dv, half=half, spread=field)
            total += float(np.sum(np.where(ok, info["cost"], 0.0)))
        return total

    first = start.components[0] if start is not None else \
        SpreadComponent(0.15, 1.0, (0.0, 0.0), 0.01, 0.002 if family == "coma" else 0.0,
                        0.05 / _reach(centre) if family == "coma" else 0.0)
    if method == "gauss-newton":
        return _estimate_gauss_newton(sets, centre, family, first, max_evaluations)
    theta0 = _theta_from(first, family, centre)
    without = cost(None)
    # the first simplex: steps of the parameters' natural sizes (Nelder–Mead's default, 5 % of each
    # value, hardly moves parameters that start at 0, such as an offset)
    steps = np.array([0.7, 0.4, 0.006] if family == "flare" else [0.7, 0.4, 0.002, 0.006, 0.1])
    simplex = np.vstack([theta0] + [theta0 + np.eye(len(theta0))[i] * steps[i] for i in range(len(theta0))])

    def objective(th):
        try:
            field = _field_from(th, centre, family)
        except SightlineError:                       # weights reaching 1 at the image corner
            return np.inf
        return cost(field)

    res = minimize(objective, theta0, method="Nelder-Mead",
                   options={"maxfev": int(max_evaluations), "xatol": 1e-3, "fatol": 1e-6 * without,
                            "initial_simplex": simplex})
    field = _field_from(res.x, centre, family)
    return field, {"cost": float(res.fun), "cost_without": without, "evaluations": int(res.nfev),
                   "corners": int(sum(len(s[1]) for s in sets))}


#: bounds of the Gauss–Newton estimate's parameters, per family, in the order of :func:`_vp_parts`'s
#: ``theta``: coma (weight at the centre, sigma, sigma_radial, radial, growth of the weight to the image
#: corner), flare (weight, sigma, radial). The weights stay below 0.49 each, so below 1 at the corner.
_VP_BOUNDS = {"coma": (np.array([1e-4, 0.0, 0.0, -0.2, 0.0]), np.array([0.49, 6.0, 0.05, 0.2, 0.49])),
              "flare": (np.array([1e-4, 0.01, -0.2]), np.array([0.49, 6.0, 0.2]))}
#: central-difference steps of the model's derivatives in ``theta`` (weights, widths, rates)
_VP_STEPS = {"coma": np.array([1e-4, 1e-3, 1e-5, 1e-5, 1e-4]), "flare": np.array([1e-4, 1e-3, 1e-5])}


def _vp_component(theta, family: str, reach: float) -> SpreadComponent:
    """The component of the Gauss–Newton estimate's ``theta`` (:data:`_VP_BOUNDS`' order)."""
    if family == "flare":
        return SpreadComponent(float(theta[0]), float(theta[1]), (0.0, 0.0), float(theta[2]))
    return SpreadComponent(float(theta[0]), float(theta[1]), (0.0, 0.0), float(theta[3]), float(theta[2]),
                           float(theta[4]) / max(reach, 1e-12))


def _vp_theta(component: SpreadComponent, family: str, reach: float) -> np.ndarray:
    """:func:`_vp_component`'s inverse, clipped into the bounds."""
    lo, hi = _VP_BOUNDS[family]
    th = np.array([component.weight, component.sigma, component.radial] if family == "flare" else
                  [component.weight, component.sigma, component.sigma_radial, component.radial,
                   component.weight_radial * reach])
    return np.clip(th, lo, hi)


def _vp_parts(theta, family: str, u: np.ndarray, r: np.ndarray, reach: float) -> list:
    """:meth:`SpreadField.parts` of ``theta`` at corners ``u`` = p − centre (n, 2), ``r`` = |u| (n, 1)."""
    return _component_parts((_vp_component(theta, family, reach),), u, r, reach)


class _Profile:
    """The profile least-squares problem of a field's parameters ``theta`` (:data:`_VP_BOUNDS`' order).

    Each view's windows are placed once, on the plain fit's corners, so that the summed cost is a smooth
    function of the field. At each ``theta`` every corner's own parameters are refitted (Levenberg–Marquardt
    from those of the best field so far: a few steps), giving the residuals. Their Jacobian in ``theta`` is
    variable projection's (Kaufman's form): the model's derivative at fixed corner parameters (central
    differences, no refit) with its part along the corner's own Jacobian removed, corner by corner. With
    the corners at their optimum, its gradient ``J^T r`` is the profile cost's exact gradient.

    Parameters
    ----------
    sets : list of (image, corners, dir_u, dir_v, half)
        As :func:`estimate_spread_field`'s ``corner_sets``.
    centre : (float, float)
        The field's centre.
    family : str
        One of :data:`FAMILIES`.
    """

    def __init__(self, sets, centre, family: str):
        from sightline.detect import subpixel as sp

        self.sp, self.family, self.reach = sp, family, _reach(centre)
        self.views = []
        for img, c, du, dv, half in sets:
            img = np.asarray(img)
            fitted, ok, info = sp.refine_saddle(img, c, du, dv, half=half)
            if not ok.any():
                continue
            halves = np.broadcast_to(np.asarray(half, dtype=int), (len(c),))[ok]
            at = fitted[ok]
            X, Y, vals, wts, _ = sp._gather(img, at, halves)
            lo, hi = sp._bounds(at, halves)
            u = at - np.asarray(centre, float)
            self.views.append({"X": X, "Y": Y, "vals": vals, "wts": wts, "sw": np.sqrt(wts), "lo": lo, "hi": hi,
                               "u": u, "r": np.linalg.norm(u, axis=1)[:, None], "params": info["params"][ok].copy()})
        if not self.views:
            raise SightlineError("no corner of the views could be fitted to estimate a spread field from")
        self.corners = int(sum(len(v["params"]) for v in self.views))
        self._at = None                       # theta of the latest fits, and those fits
        self._fits = None
        self.best_cost, self.best_theta, self._best_params = np.inf, None, None
        # the plain fit's cost on the same windows (one part: the whole light, no offset)
        self.cost_without = float(sum(np.sum(self._residual(v, v["params"], [(1.0, 0.0, 0.0 * v["u"])])[0] ** 2)
                                      for v in self.views))

    def _parts(self, theta, v):
        return _vp_parts(theta, self.family, v["u"], v["r"], self.reach)

    def _residual(self, v, params, parts, jac=False):
        m, J = self.sp._spread_model(params, v["X"], v["Y"], parts, jac)
        return (v["vals"] - m) * v["sw"], J

    def fits(self, theta):
        """Per view: (corner parameters, weighted residuals (n, p), model Jacobian (n, 7, p)) at ``theta``."""
        theta = np.asarray(theta, float)
        if self._at is not None and np.array_equal(theta, self._at):
            return self._fits
        fits = []
        for k, v in enumerate(self.views):
            parts = self._parts(theta, v)
            start = v["params"] if self._best_params is None else self._best_params[k]
            params, _ = self.sp._lm(start, v["X"], v["Y"], v["vals"], v["wts"], 30, 1e-5, v["lo"], v["hi"],
                                    self.sp.STRAIGHT, None, self.sp._spread_model_of(parts))
            fits.append((params, *self._residual(v, params, parts, jac=True)))
        cost = float(sum(np.sum(f[1] ** 2) for f in fits))
        self._at, self._fits = theta.copy(), fits
        if cost < self.best_cost:
            self.best_cost, self.best_theta, self._best_params = cost, theta.copy(), [f[0] for f in fits]
        return fits

    def residuals(self, theta) -> np.ndarray:
        """The weighted residuals of every corner's refit at ``theta``, flattened."""
        return np.concatenate([f[1].ravel() for f in self.fits(theta)])

    def jacobian(self, theta) -> np.ndarray:
        """d residuals / d theta (variable projection, Kaufman's form), (residuals, len(theta))."""
        theta = np.asarray(theta, float)
        steps = _VP_STEPS[self.family]
        cols = []
        for v, (params, _, J) in zip(self.views, self.fits(theta)):
            A = J * v["sw"][:, None, :]                                          # (n, 7, p), weighted
            D = np.empty((len(params), len(theta), A.shape[2]))
            for k in range(len(theta)):
                h = np.zeros(len(theta))
                h[k] = steps[k]
                up = self._residual(v, params, self._parts(theta + h, v))[0]
                down = self._residual(v, params, self._parts(theta - h, v))[0]
                D[:, k] = (up - down) / (2.0 * steps[k])
            G = np.matmul(A, A.transpose(0, 2, 1)) + 1e-12 * np.eye(A.shape[1])
            coef = np.linalg.solve(G, np.matmul(A, D.transpose(0, 2, 1)))          # (n, 7, K)
            D -= np.matmul(coef.transpose(0, 2, 1), A)
            cols.append(D.transpose(0, 2, 1).reshape(-1, len(theta)))
        return np.concatenate(cols)


def _estimate_gauss_newton(sets, centre, family: str, start: SpreadComponent, max_evaluations: int):
    """:func:`estimate_spread_field`'s ``method="gauss-newton"``: :class:`_Profile` stepped by
    ``scipy.optimize.least_squares`` (trust region within :data:`_VP_BOUNDS`)."""
    from scipy.optimize import least_squares

    problem = _Profile(sets, centre, family)
    res = least_squares(problem.residuals, _vp_theta(start, family, problem.reach), jac=problem.jacobian,
                        bounds=_VP_BOUNDS[family], method="trf", x_scale="jac", max_nfev=int(max_evaluations),
                        xtol=1e-6, ftol=1e-9)
    field = SpreadField((_vp_component(problem.best_theta, family, problem.reach),), tuple(centre))
    return field, {"cost": problem.best_cost, "cost_without": problem.cost_without, "evaluations": int(res.nfev),
                   "jacobians": int(res.njev), "corners": problem.corners}


#: the schema of a spread-field file (``sightline detect --spread-out``); ``/2`` added the components'
#: ``sigma_radial`` and ``weight_radial``
SCHEMA = "sightline.spread/2"
#: schemas :func:`read_spread_field` reads (a ``/1`` file's components have no ``sigma_radial`` or
#: ``weight_radial``: 0)
READ_SCHEMAS = ("sightline.spread/1", SCHEMA)


def estimate_spread_field_from_images(paths, target, observations, *, views: int = 5,
                                      max_evaluations: int = 500, family: str = "coma",
                                      method: str = "gauss-newton") -> tuple[SpreadField, dict]:
    """:func:`estimate_spread_field` on up to ``views`` of a detected set's images.

    Parameters
    ----------
    paths : list of path-like
        The image files the observations came from (views are matched by name, as
        :func:`sightline.detect.detect_images` names them).
    target : Checkerboard
        The board.
    observations : Observations
        The plain detection of those images (the views to draw from, their corners as the fit's
        start; ``image_size``).
    views : int
        How many views to use, spread evenly over the detected ones.
    max_evaluations : int
        The estimate's budget of cost evaluations.
    family : {"coma", "flare"}
        The field's form (:data:`FAMILIES`).
    method : {"gauss-newton", "nelder-mead"}
        How the field is stepped (:data:`METHODS`).

    Returns
    -------
    field : SpreadField
    info : dict
        :func:`estimate_spread_field`'s, and ``views`` (the names used).

    Raises
    ------
    SightlineError
        No detected view could be used.
    """
    sets, used = spread_corner_sets(paths, target, observations, views)
    field, info = estimate_spread_field(sets, observations.image_size, max_evaluations, family=family, method=method)
    return field, info | {"views": used}


def spread_corner_sets(paths, target, observations, views: int = 5) -> tuple[list, list[str]]:
    """The corner sets :func:`estimate_spread_field_from_images` estimates from: up to ``views`` views
    spread evenly over the detected ones, each with its image, grid corners, edge directions and
    windows (0.4 × the corner spacing, at most 10 px).

    Parameters
    ----------
    paths, target, observations, views
        As :func:`estimate_spread_field_from_images`.

    Returns
    -------
    sets : list of tuple
        :func:`estimate_spread_field`'s ``corner_sets``.
    names : list of str
        The views used.

    Raises
    ------
    SightlineError
        No detected view could be used.
    """
    from sightline.detect.chessboard import _auto_half, _view_grid
    from sightline.detect.each import pick_views, read_gray

    sets, used = [], []
    for view, path in pick_views(paths, observations, views):
        grid, du, dv, keep = _view_grid(target, view.ids, view.pixels)
        if keep.sum() >= 4:
            sets.append((read_gray(path), grid.reshape(-1, 2)[keep], du[keep], dv[keep], _auto_half(grid, 10)[keep]))
            used.append(view.name)
    if not sets:
        raise SightlineError("no detected view to estimate a spread field from")
    return sets, used


def write_spread_field(path, field: SpreadField, info: dict | None = None) -> Path:
    """Write ``field`` as JSON (schema :data:`SCHEMA`, atomically).

    Parameters
    ----------
    path : path-like
        Output file.
    field : SpreadField
        The field.
    info : dict, optional
        The estimate's figures, stored under ``"estimate"``.

    Returns
    -------
    Path
        The file written.
    """
    from sightline.io.atomic import atomic_write_json

    return atomic_write_json(path, {"schema": SCHEMA, **field.to_dict(), **({"estimate": info} if info else {})})


def read_spread_field(path) -> SpreadField:
    """Read a file of :func:`write_spread_field`.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    SpreadField

    Raises
    ------
    SightlineError
        Missing, unreadable, not JSON, another schema, or a field that is not valid.
    """
    import json

    try:
        d = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SightlineError(f"{path}: cannot read a spread field ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(d, dict) or d.get("schema") not in READ_SCHEMAS:
        raise SightlineError(f"{path}: not a spread-field file (schema {SCHEMA!r} expected)")
    try:
        return SpreadField.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise SightlineError(f"{path}: bad spread field ({exc.__class__.__name__}: {exc})") from None
