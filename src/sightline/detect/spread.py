"""A field of asymmetric light spreads for the corner fit: the real-image bias the symmetric model leaves.

The default corner model (:mod:`sightline.detect.subpixel`) blurs an X-junction with one centred
Gaussian. A real lens off its axis spreads light asymmetrically: a flare outwards (coma), and on some
cameras a tail upwards. A fit with a symmetric model then lands between the spread's core and its
centroid, at a place that depends on the window (docs/benchmarks.md §7). A :class:`SpreadField`
describes the spread as a mixture: a core plus components, each carrying a fraction of the light,
with its own extra Gaussian width and an offset from the *centroid* that may grow with the distance
from the image centre::

    PSF(x) = w_0 G(x − o_0; s) + Σ_k w_k G(x − o_k(p); sqrt(s² + 2 σ_k²)),
    o_k(p) = offset_k + radial_k (p − centre),   w_0 = 1 − Σ w_k,   o_0 = −Σ w_k o_k / w_0

(``s`` = √2 × the corner's own fitted blur, ``p`` the corner's position). Because the offsets are
measured from the centroid, the corner that :func:`sightline.detect.subpixel.refine_saddle` reports
with ``spread=`` is the PSF's centroid: the point a dot centroid gives, the same for every edge
orientation (the definition the PSF-linear judge of :mod:`sightline.detect.moment` measures). The
field is a property of the lens and camera, the same for every view; :func:`estimate_spread_field`
fits it to a set's corners by profile likelihood.

The renderer's coma (:func:`sightline.synth.psf.apply_coma`: a core ``(1 − w)`` moved inwards by
``coma · r / r_corner`` and a tail ``w`` of width ``σ_t`` moved outwards so that the centroid stays put)
is :func:`coma_field` exactly, up to the renderer's Gaussian core blur, which the fit's own blur takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import SightlineError


@dataclass(frozen=True)
class SpreadComponent:
    """One non-core part of a :class:`SpreadField`.

    Attributes
    ----------
    weight : float
        Fraction of the light (0 < weight; the components' weights sum to less than 1).
    sigma : float
        Extra Gaussian width (px) on top of the corner's fitted blur.
    offset : tuple of float
        Offset (px, x y) from the centroid, the same everywhere.
    radial : float
        Offset growing with the position: ``radial × (p − centre)`` more (px per px).
    """

    weight: float
    sigma: float
    offset: tuple[float, float] = (0.0, 0.0)
    radial: float = 0.0


@dataclass(frozen=True)
class SpreadField:
    """An asymmetric light spread over the image (module docstring).

    Attributes
    ----------
    components : tuple of SpreadComponent
        The parts beside the core.
    centre : tuple of float
        The point (px) the radial offsets grow from (the image centre).
    """

    components: tuple[SpreadComponent, ...]
    centre: tuple[float, float]

    def __post_init__(self):
        total = sum(c.weight for c in self.components)
        if not all(np.isfinite([c.weight, c.sigma, c.radial, *c.offset]).all() for c in self.components):
            raise SightlineError("a spread component has a non-finite weight, width or offset")
        if any(c.weight <= 0 or c.sigma < 0 for c in self.components) or total >= 1.0:
            raise SightlineError(f"spread components need weights > 0 summing below 1 and widths >= 0, got "
                                 f"{[(c.weight, c.sigma) for c in self.components]}")

    def parts(self, points: np.ndarray) -> list[tuple[float, float, np.ndarray]]:
        """``(weight, extra sigma, offsets (n, 2))`` of the core and every component at ``points`` (n, 2).

        Parameters
        ----------
        points : ndarray (n, 2)
            Corner positions (px).

        Returns
        -------
        list of tuple
            The core first; offsets from the centroid, so that the weighted offsets sum to zero.
        """
        p = np.asarray(points, float).reshape(-1, 2)
        u = p - np.asarray(self.centre, float)
        out = [(c.weight, c.sigma, np.asarray(c.offset, float) + c.radial * u) for c in self.components]
        w0 = 1.0 - sum(w for w, _, _ in out)
        o0 = -sum(w * o for w, _, o in out) / w0 if out else np.zeros_like(p)
        return [(w0, 0.0, o0)] + out

    def to_dict(self) -> dict:
        """JSON-ready form (``from_dict`` reads it back)."""
        return {"centre": list(map(float, self.centre)),
                "components": [{"weight": c.weight, "sigma": c.sigma, "offset": list(map(float, c.offset)),
                                "radial": c.radial} for c in self.components]}

    @classmethod
    def from_dict(cls, d: dict) -> "SpreadField":
        """The field of :meth:`to_dict`'s form."""
        return cls(tuple(SpreadComponent(float(c["weight"]), float(c["sigma"]), tuple(map(float, c["offset"])),
                                         float(c["radial"])) for c in d["components"]),
                   tuple(map(float, d["centre"])))


def coma_field(coma: float, image_size, tail_weight: float = 0.3, tail_sigma: float = 1.2) -> SpreadField:
    """The renderer's coma (:func:`sightline.synth.psf.apply_coma`) as a :class:`SpreadField`.

    Parameters
    ----------
    coma : float
        Inward displacement (px) of the core at the image corner.
    image_size : (int, int)
        Width, height (px).
    tail_weight, tail_sigma : float
        The renderer's tail fraction and width.

    Returns
    -------
    SpreadField
        One component: the tail, ``(1 − w) / w · coma / r_corner`` × (p − centre) out from the
        centroid (so the core is ``coma · r / r_corner`` in).
    """
    w, h = image_size
    cx, cy = (w - 1) / 2, (h - 1) / 2
    scale = coma / np.hypot(cx, cy)
    return SpreadField((SpreadComponent(tail_weight, tail_sigma, (0.0, 0.0), float(scale * (1 - tail_weight) / tail_weight)),),
                       (cx, cy))


def spread_model(params: np.ndarray, X: np.ndarray, Y: np.ndarray, parts, jac: bool = True, out=None):
    """The straight-edge corner model blurred by a spread's parts, and its Jacobian.

    Parameters
    ----------
    params : ndarray (n, 11)
        Corner parameters in the order of :data:`sightline.detect.subpixel.PARAMS` (the centre is the
        centroid; only the straight-edge ones are used).
    X, Y : ndarray (n, p)
        Pixel coordinates.
    parts : list of (weight, sigma, offsets (n, 2))
        :meth:`SpreadField.parts` at the corners.
    jac : bool
        Also return the Jacobian.
    out : ndarray (n, 7, p), optional
        Where to write the Jacobian.

    Returns
    -------
    m : ndarray (n, p)
        Model intensities.
    J : ndarray (n, 7, p) or None
        Rows in the order of :data:`sightline.detect.subpixel.STRAIGHT`.
    """
    from sightline.detect.subpixel import STRAIGHT, _straight_edges, _straight_model

    a, b = params[:, 7:8], params[:, 8:9]
    s2 = np.exp(2.0 * params[:, 6:7])
    zero = np.zeros_like(a)
    m = np.zeros(X.shape)
    J = None
    if jac:
        J = np.zeros((X.shape[0], len(STRAIGHT), X.shape[1])) if out is None else out
        J[:] = 0.0
    for w, sigma, o in parts:
        q = params.copy()
        q[:, :2] += o
        sk2 = s2 + 2.0 * sigma * sigma
        q[:, 6:7] = 0.5 * np.log(sk2)
        mk, Jk = _straight_model(_straight_edges(q, X, Y), zero, b, jac)
        m += w * mk
        if jac:
            J[:, :4] += w * Jk[:, :4]
            J[:, 4] += (w * s2 / sk2) * Jk[:, 4]
            J[:, 6] += w * Jk[:, 6]
    m += a
    if jac:
        J[:, 5] = 1.0
    return m, J


#: the families :func:`estimate_spread_field` fits: "flare" = one component whose offset grows with
#: the radius (coma); "flare+offset" adds one with a constant offset (a tail the same everywhere)
FAMILIES = ("flare", "flare+offset")


def _field_from(theta: np.ndarray, family: str, centre) -> SpreadField:
    """The field of the unconstrained parameter vector ``theta`` (see :func:`estimate_spread_field`)."""
    def weight(x):
        return 0.5 / (1.0 + np.exp(-x))
    comps = [SpreadComponent(float(weight(theta[0])), float(np.exp(theta[1])), (0.0, 0.0), float(theta[2]))]
    if family == "flare+offset":
        comps.append(SpreadComponent(float(weight(theta[3])), float(np.exp(theta[4])),
                                     (float(theta[5]), float(theta[6])), 0.0))
    return SpreadField(tuple(comps), tuple(centre))


def estimate_spread_field(corner_sets, image_size, family: str = "flare", max_evaluations: int = 300,
                          start: SpreadField | None = None) -> tuple[SpreadField, dict]:
    """Fit a :class:`SpreadField` to a set's corners by profile likelihood.

    Every corner is refined with the field (:func:`sightline.detect.subpixel.refine_saddle`,
    ``spread=``) and the field's parameters are chosen to minimise the sum of the fits' weighted
    squared residuals (Nelder–Mead over the family's parameters; each evaluation refits every
    corner). The field is the lens's, shared by all views: pass corners from several views, with
    windows wide enough to hold the spread (the default widened windows).

    Parameters
    ----------
    corner_sets : list of (image, corners (n, 2), dir_u (n, 2), dir_v (n, 2), half (n,))
        Views' corners, each with its image, edge directions and window half-widths.
    image_size : (int, int)
        Width, height (px); the radial offsets grow from its centre.
    family : str
        One of :data:`FAMILIES`.
    max_evaluations : int
        Nelder–Mead's evaluation budget.
    start : SpreadField, optional
        Starting field of the same family (default: 15 % of the light 1 px wider, 0.01 × the radius out).

    Returns
    -------
    field : SpreadField
    info : dict
        ``cost`` (the field's), ``cost_without`` (no spread), ``evaluations``, ``corners``.

    Raises
    ------
    SightlineError
        Unknown family, or no corners.
    """
    from scipy.optimize import minimize

    from sightline.detect.subpixel import refine_saddle

    if family not in FAMILIES:
        raise SightlineError(f"unknown spread family {family!r}; one of {', '.join(FAMILIES)}")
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

    if start is None:
        theta0 = [np.log(0.15 / 0.35), 0.0, 0.01] + ([np.log(0.1 / 0.4), 0.0, 0.0, 0.0]
                                                      if family == "flare+offset" else [])
    else:
        comps = start.components
        theta0 = []
        for c in comps:
            theta0 += [np.log(c.weight / (0.5 - c.weight)), np.log(max(c.sigma, 1e-3))]
            theta0 += [c.radial] if c is comps[0] else list(c.offset)
    theta0 = np.asarray(theta0, float)
    without = cost(None)
    res = minimize(lambda th: cost(_field_from(th, family, centre)), theta0, method="Nelder-Mead",
                   options={"maxfev": int(max_evaluations), "xatol": 1e-3, "fatol": 1e-6 * without})
    field = _field_from(res.x, family, centre)
    return field, {"cost": float(res.fun), "cost_without": without, "evaluations": int(res.nfev),
                   "corners": int(sum(len(s[1]) for s in sets))}
