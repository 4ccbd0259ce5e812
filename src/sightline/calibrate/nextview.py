"""Which board placement to capture next: the one that most lowers the worst projection uncertainty.

A candidate view (a board pose: where in the image, which tilt, which distance) is simulated
through the current solve without any new image: its corners are projected with the current
model, and the rows they would add to the normal equations give, exactly to first order, the
solve with that view added. With the Schur factors of :mod:`sightline.calibrate.uncertainty`
this is cheap: the per-view gain ``X_k`` and conditional covariance ``C_k`` of the existing views
depend only on their own rows and do not change; the intrinsics' information grows by the new
view's Schur complement ``U_n − W_n V_n⁻¹ W_nᵀ``; the new view brings its own ``X_n = V_n⁻¹ W_nᵀ``
and ``C_n = σ² V_n⁻¹`` and joins the mean of the boards. The projection uncertainty of the
augmented solve is evaluated over the image, and candidates are chosen greedily by the largest
(worst-cell) std that remains.

Candidates (:func:`candidate_poses`) are the board centred on a 3 × 3 grid of image positions,
fronto-parallel or tilted by 25° or 45° about eight axis directions in the sensor plane, at 0.6,
1 and 1.5 times the median depth of the calibration boards; a candidate is kept only if every
corner and the board's printed outline project inside the image (8 px margin), in front of the
camera, where the model maps one-to-one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sightline.calibrate.uncertainty import (SolveCovariance, UncertaintyInputError, _check_distance, _free_index,
                                             grid_pixels, projection_covariance, solve_covariance, std_of_covariance)
from sightline.errors import SightlineError

POSITIONS = (0.15, 0.5, 0.85)
TILTS_DEG = (0.0, 25.0, 45.0)
AXES_DEG = tuple(range(0, 360, 45))
DEPTH_FACTORS = (0.6, 1.0, 1.5)
MARGIN_PX = 8.0


@dataclass(frozen=True)
class Candidate:
    """A board placement.

    Parameters
    ----------
    rvec, tvec : (3,) ndarray
        ``R_cam_target`` (rotation vector) and ``t_cam_target``.
    pixel : (2,) ndarray
        Where the board's centre is in the image.
    tilt_deg, axis_deg : float
        Tilt of the board normal from the optical axis, and the direction of the tilt axis in the
        sensor plane (0 = image x).
    depth : float
        Depth (camera z) of the board centre, target units.
    """

    rvec: np.ndarray
    tvec: np.ndarray
    pixel: np.ndarray
    tilt_deg: float
    axis_deg: float
    depth: float

    def to_dict(self) -> dict:
        """JSON form.

        Returns
        -------
        dict
        """
        return {"pixel": [float(x) for x in self.pixel], "tilt_deg": self.tilt_deg, "tilt_axis_deg": self.axis_deg,
                "depth": float(self.depth), "R_cam_target": [float(x) for x in self.rvec],
                "t_cam_target": [float(x) for x in self.tvec]}


def _outline(target, per_edge=8):
    x0, x1, y0, y1 = target.extent
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    xs = np.concatenate([x0 + (x1 - x0) * s, np.full_like(s, x1), x1 - (x1 - x0) * s, np.full_like(s, x0)])
    ys = np.concatenate([np.full_like(s, y0), y0 + (y1 - y0) * s, np.full_like(s, y1), y1 - (y1 - y0) * s])
    return np.stack([xs, ys, np.zeros_like(xs)], -1)


def _visible(model, R, t, pts) -> bool:
    q = pts @ R.T + t
    if not np.all(q[:, 2] > 0):
        return False
    uv = model.project(q)
    w, h = model.image_size
    if not np.isfinite(uv).all() or uv.min() < -0.5 + MARGIN_PX or uv[:, 0].max() > w - 0.5 - MARGIN_PX \
            or uv[:, 1].max() > h - 0.5 - MARGIN_PX:
        return False
    ray = model.unproject(uv)
    cos = np.sum(ray * q / np.linalg.norm(q, axis=1, keepdims=True), axis=1)
    return bool(np.all(np.nan_to_num(cos, nan=-1.0) > 1 - 1e-9))


def candidate_poses(model, target, depth: float) -> list:
    """The candidate board placements of the module docstring.

    Parameters
    ----------
    model : CameraModel
    target : planar target (``points()``, ``extent``)
    depth : float
        Reference depth (target units), e.g. the median depth of the calibration boards.

    Returns
    -------
    list of Candidate
    """
    if not (np.isfinite(depth) and depth > 0):
        raise UncertaintyInputError(f"reference depth must be > 0, got {depth!r}")
    w, h = model.image_size
    x0, x1, y0, y1 = target.extent
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    check = np.concatenate([target.points(), _outline(target)])
    out = []
    for fy in POSITIONS:
        for fx in POSITIONS:
            pix = np.array([fx * (w - 1), fy * (h - 1)])
            ray = model.unproject(pix)
            if not (np.isfinite(ray).all() and ray[2] > 0):
                continue
            for f in DEPTH_FACTORS:
                d = depth * f
                for tilt in TILTS_DEG:
                    for ax in (AXES_DEG if tilt > 0 else (0,)):
                        a = np.radians(ax)
                        rot = Rotation.from_rotvec(np.radians(tilt) * np.array([np.cos(a), np.sin(a), 0.0]))
                        R = rot.as_matrix()
                        t = d * ray / ray[2] - R @ centre
                        if _visible(model, R, t, check):
                            out.append(Candidate(rot.as_rotvec(), t, pix, float(tilt), float(ax), float(d)))
    return out


def _view_blocks(sc: SolveCovariance, target, cand: Candidate):
    """U_n, W_n, V_n of one simulated view (unit weights), free intrinsics of ``sc``."""
    _, J = sc.model.project(target.points(), cand.rvec, cand.tvec, jacobians=True)
    G = J.intrinsics[..., _free_index(sc.model, sc.names)].reshape(-1, len(sc.names))
    Lp = J.pose.reshape(-1, 6)
    return G.T @ G, G.T @ Lp, Lp.T @ Lp


def augmented(sc: SolveCovariance, target, cands) -> SolveCovariance:
    """The solve with the candidate views added, to first order (module docstring).

    Parameters
    ----------
    sc : SolveCovariance
    target : the board of the candidates
    cands : sequence of Candidate

    Returns
    -------
    SolveCovariance
    """
    if not cands:
        return sc
    s2 = sc.sigma**2
    S = s2 * np.linalg.inv(sc.covariance)
    gains, conds = [sc.gain], [sc.conditional]
    for c in cands:
        U, W, V = _view_blocks(sc, target, c)
        Vi = np.linalg.inv(V)
        S = S + U - W @ Vi @ W.T
        gains.append((Vi @ W.T)[None])
        conds.append((s2 * Vi)[None])
    cov = s2 * np.linalg.inv(S)
    return SolveCovariance(sc.model, sc.names, 0.5 * (cov + cov.T),
                           np.vstack([sc.rvecs] + [c.rvec[None] for c in cands]),
                           np.vstack([sc.tvecs] + [c.tvec[None] for c in cands]),
                           np.concatenate(gains), np.concatenate(conds), sc.sigma, sc.noise_px)


@dataclass(frozen=True)
class Suggestion:
    """One suggested view and the uncertainty once it (and the earlier suggestions) are added.

    Parameters
    ----------
    candidate : Candidate
        The board placement to capture.
    max_px, median_px : float
        Worst-cell and median projection std over the image after adding it.
    """

    candidate: Candidate
    max_px: float
    median_px: float

    def to_dict(self) -> dict:
        """JSON form.

        Returns
        -------
        dict
        """
        return {**self.candidate.to_dict(), "max_px_after": self.max_px, "median_px_after": self.median_px}


def _score(sc, pix, distance):
    std = std_of_covariance(projection_covariance(sc, pix, distance), "worst")
    return float(std.max()), float(np.median(std))


def next_views(calibration, target, n: int = 3, distance=None, grid=(12, 9), candidates=None):
    """Greedily choose ``n`` board placements that most lower the worst projection std over the image.

    Parameters
    ----------
    calibration : CameraCalibration, CameraFile or SolveCovariance
    target : the board to place (planar target)
    n : int
        How many views to suggest (1..20).
    distance : float or None
        Range of the points of the uncertainty (None: infinity).
    grid : (W_cells, H_cells) where the uncertainty is evaluated.
    candidates : list of Candidate, optional
        Default: :func:`candidate_poses` at the median depth of the calibration's boards.

    Returns
    -------
    current : (max_px, median_px) now
    suggestions : list of Suggestion, in the order to capture them
    """
    d = _check_distance(distance)
    n = int(n)
    if not 1 <= n <= 20:
        raise UncertaintyInputError(f"number of suggested views must be 1..20, got {n}")
    sc = solve_covariance(calibration)
    if candidates is None:
        R = Rotation.from_rotvec(sc.rvecs).as_matrix()
        x0, x1, y0, y1 = target.extent
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        depth = float(np.median((R @ centre)[:, 2] + sc.tvecs[:, 2]))
        candidates = candidate_poses(sc.model, target, depth)
    if not candidates:
        raise SightlineError("no candidate placement of the board fits in the image")
    pix = grid_pixels(sc.model.image_size, grid).reshape(-1, 2)
    current = _score(sc, pix, d)
    chosen, out = [], []
    for _ in range(n):
        best = None
        for c in candidates:
            m, med = _score(augmented(sc, target, chosen + [c]), pix, d)
            if best is None or m < best[0] - 1e-12:
                best = (m, med, c)
        chosen.append(best[2])
        out.append(Suggestion(best[2], best[0], best[1]))
    return current, out
