"""The misalignment model of Tomasi & Zhang (METHODS.md §2), in the paper's frame and in ours.

Top view (the rotation axis is vertical). Two frames are used:

* **The paper's frame** (its Fig. 1): rotation axis ``A`` at the origin, ``x`` along the reference
  line (orthogonal to the sight line ``GH``), ``y`` toward the targets; the center of projection
  ``B = r (cos φ0, sin φ0)``; a stage rotation by ``φ`` (counter-clockwise, x toward y) moves it to
  ``C = r (cos(φ0 + φ), sin(φ0 + φ))``. The near edge ``G = B + (0, d)`` and the far edge
  ``H = B + (0, D)`` are aligned as seen from ``B``.
* **Ours** (the rig simulator and the procedure): world ``X`` right, ``Y`` down (along the rotation
  axis), ``Z`` forward; a top-view point is ``(X, Z)``. A stage angle ``φ`` rotates the camera by
  ``R_y(φ)``, which turns the optical axis ``Z`` toward ``+X`` (a pan to the right for positive
  ``φ``). The eccentricity ``e = (e_x, e_z)`` is the center of projection relative to the axis in
  the *stage* frame (lateral along the camera's ``x``, fore–aft along its optical axis); at stage
  angle ``φ`` the center is at ``C(φ) = R_y(φ) e``. The paper's ``φ`` is our ``−φ``.

The signed misalignment is ``α = az(G − C) − az(H − C)`` with ``az(X, Z) = atan2(X, Z)``, the
azimuth of a direction measured from the optical axis toward the camera's ``+x`` (right in the
image): positive when the near edge is seen to the right of the far one. It does not depend on the
camera's orientation, only on where its center is.
"""

from __future__ import annotations

import numpy as np

from sightline.errors import SightlineError
from sightline.geometry.arrays import checked


def _check_distances(d, D=None):
    d = np.asarray(d, float)
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise SightlineError(f"the near distance d must be a positive finite length (mm), got {d.tolist()}")
    if D is not None:
        D = np.asarray(D, float)
        if not np.all(np.isfinite(D)) or np.any(D <= d):
            raise SightlineError(f"the far distance D must be finite and larger than the near distance d, "
                                 f"got D={D.tolist()}, d={d.tolist()}")
    return d, D


@checked(r="array", phi="array", d="array")
def paper_misalignment(r, phi, d, D=None, phi0=0.0):
    """Unsigned misalignment angle α (rad) of the paper's Eqs. 1–2 (its frame, see the module).

    Parameters
    ----------
    r : float or array, mm
        Eccentricity |AB| of the center of projection from the rotation axis.
    phi : float or array, rad
        Stage rotation (counter-clockwise in the paper's top view).
    d : float, mm
        Distance from ``B`` to the near edge ``G``.
    D : float or None, mm
        Distance from ``B`` to the far edge ``H``. ``None`` (D → ∞): the paper's law-of-cosines form
        ``arccos((d² + d_c² − 2r²(1 − cos φ)) / (2 d d_c))`` with ``d_c = |CG|`` (``CH ∥ BH``).
        Finite: the exact angle at ``C`` between the rays to ``G`` and ``H``.
    phi0 : float, rad
        Initial angular position of ``B`` from the reference line.

    Returns
    -------
    alpha : array (broadcast of r, phi), rad, ≥ 0.
    """
    d, D = _check_distances(d, D)
    r = np.asarray(r, float)
    phi = np.asarray(phi, float)
    dx = r * (np.cos(phi0) - np.cos(phi0 + phi))
    c = d + r * (np.sin(phi0) - np.sin(phi0 + phi))
    if D is None:
        dc = np.hypot(dx, c)
        bc2 = 2.0 * r ** 2 * (1.0 - np.cos(phi))
        cosv = np.clip((d ** 2 + dc ** 2 - bc2) / (2.0 * d * dc), -1.0, 1.0)
        return np.arccos(cosv)
    cD = D + r * (np.sin(phi0) - np.sin(phi0 + phi))
    a_g = np.arctan2(dx, c)
    a_h = np.arctan2(dx, cD)
    return np.abs(a_g - a_h)


@checked(r="array", phi="array", d="array")
def paper_misalignment_atan(r, phi, d, phi0=0.0):
    """The same D → ∞ angle as ``atan2(|Δx|, c)`` (METHODS.md §2's equivalent form), rad."""
    d, _ = _check_distances(d)
    r = np.asarray(r, float)
    phi = np.asarray(phi, float)
    dx = r * (np.cos(phi0) - np.cos(phi0 + phi))
    c = d + r * (np.sin(phi0) - np.sin(phi0 + phi))
    return np.arctan2(np.abs(dx), c)


@checked(p="points2", phi="array")
def rotate_topview(p, phi):
    """``R_y(φ)`` applied to top-view points ``p`` (..., 2) = (X, Z): ``(X cos φ + Z sin φ, −X sin φ + Z cos φ)``."""
    p = np.asarray(p, float)
    phi = np.asarray(phi, float)
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * p[..., 0] + s * p[..., 1], -s * p[..., 0] + c * p[..., 1]], -1)


@checked(e="points2", phi="array")
def center_at(e, phi):
    """Top-view center of projection ``C(φ) = R_y(φ) e`` (..., 2), mm, for eccentricity ``e`` = (e_x, e_z)."""
    e = np.asarray(e, float)
    return rotate_topview(np.broadcast_to(e, np.broadcast_shapes(e.shape, np.shape(phi) + (2,))), phi)


@checked(e="vec2", phi="array", near="vec2", far="vec2")
def misalignment(e, phi, near, far, jacobian: bool = False):
    """Signed misalignment α (rad) in our frame: ``az(G − C(φ)) − az(H − C(φ))``.

    Parameters
    ----------
    e : (2,) mm
        Eccentricity (e_x lateral, e_z fore–aft) in the stage frame.
    phi : (n,) rad
        Stage angles.
    near, far : (2,) mm
        Top-view positions (X, Z) of the near edge G and the far edge H. ``far`` may have ``Z = inf``
        (a direction at infinity: ``az(H − C) = az(H)``, the paper's D → ∞ case).
    jacobian : bool
        Also return ``dα/de`` (n, 2) and ``dα/dG_X`` (n,).

    Returns
    -------
    alpha : (n,) rad [, d_alpha_de (n, 2), d_alpha_dgx (n,)]
    """
    phi = np.atleast_1d(np.asarray(phi, float))
    C = center_at(e, phi)
    G = np.asarray(near, float)
    H = np.asarray(far, float)
    g = G - C
    ag = np.arctan2(g[:, 0], g[:, 1])
    if np.isinf(H[1]):
        ah = np.full_like(ag, np.arctan2(H[0], 1.0) if np.isfinite(H[0]) else 0.0)
        h = None
    else:
        h = H - C
        ah = np.arctan2(h[:, 0], h[:, 1])
    alpha = ag - ah
    if not jacobian:
        return alpha
    # d az(P − C)/dC = (−P_Z', P_X') / |P − C|²  with (P_X', P_Z') = P − C
    ng = np.sum(g * g, -1)
    dag_dC = np.stack([-g[:, 1], g[:, 0]], -1) / ng[:, None]
    dah_dC = 0.0 if h is None else np.stack([-h[:, 1], h[:, 0]], -1) / np.sum(h * h, -1)[:, None]
    dadC = dag_dC - dah_dC
    c, s = np.cos(phi), np.sin(phi)
    # C = (c e_x + s e_z, −s e_x + c e_z)
    dCde = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)      # (n, 2 [C], 2 [e])
    dade = np.einsum("ni,nij->nj", dadC, dCde)
    dadgx = g[:, 1] / ng
    return alpha, dade, dadgx


@checked(e="vec2", d="number", far="vec2")
def aligned_near_edge(e, d, far):
    """Top-view near-edge position G at depth Z = d aligned with ``far`` as seen from ``C(0) = e``.

    What a user does by sliding the near card until its edge covers the far one in the image.
    """
    e = np.asarray(e, float)
    H = np.asarray(far, float)
    if np.isinf(H[1]):
        return np.array([e[0] + (d - e[1]) * np.tan(np.arctan2(H[0], 1.0) if np.isfinite(H[0]) else 0.0), d])
    lam = (d - e[1]) / (H[1] - e[1])
    return np.array([e[0] + lam * (H[0] - e[0]), d])


@checked(d="positive")
def sensitivity(d, D=None):
    """``k = 1/d − 1/D`` (1/mm): small-eccentricity gain, ``α ≈ α0 − k (e_x cos φ + e_z sin φ)``."""
    d, D = _check_distances(d, D)
    return float(1.0 / d - (0.0 if D is None else 1.0 / D))
