"""Centering procedures that drive a rotation-stage rig, and the eccentricity from calibrated poses.

A rig is anything with the :class:`Rig` interface — a motorized real rig, a person at a manual rig
behind a small adapter, or the simulator :class:`sightline.synth.stage_rig.StageRig`. Two
procedures:

* :func:`center_binary` — the paper's: rotate, read the sign of the misalignment, move the
  translation stage by a step against it, halve the step, repeat. Per round three images at
  ``−φ, 0, +φ``; the responses ``s_z = α(+φ) − α(−φ) ≈ −2k e_z sin φ`` and
  ``s_x = α(+φ) + α(−φ) − 2α(0) ≈ 2k e_x (1 − cos φ)`` (``k = 1/d − 1/D``) give the signs of the
  fore–aft and lateral components; differencing against ``α(0)`` means the near card never has
  to be re-aligned after a move.
* :func:`center_least_squares` — the better one: images at several angles, the eccentricity vector
  fitted to the misalignments (:func:`fit_eccentricity`, exact model, engine), one move by ``−ê``,
  repeated only while the fitted eccentricity is above the tolerance.

Signs: the translation stage's axes are the stage frame's ``x`` (lateral, the camera's ``x``) and
``z`` (fore–aft, the optical axis); ``move(dx, dz)`` moves the center of projection by ``(dx, dz)``
in that frame (see :mod:`sightline.stage.model` for the frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from sightline.errors import DegenerateGeometryError, SightlineError
from sightline.stage.model import misalignment, sensitivity
from sightline.geometry.arrays import checked, has


@runtime_checkable
class Rig(Protocol):
    """What a centering procedure needs from a rig."""

    def rotate_to(self, angle: float) -> None:
        """Turn the rotation stage to ``angle`` (rad, from the reference position)."""

    def move(self, dx: float, dz: float) -> None:
        """Move the translation stage by ``(dx, dz)`` mm (lateral, fore–aft) in the stage frame."""

    def capture(self):
        """An image (H, W) of the near and far edges at the current position."""


@dataclass(frozen=True)
class EccentricityFit:
    """Least-squares eccentricity from misalignments at several stage angles.

    eccentricity : (2,) mm, (e_x lateral, e_z fore–aft) in the stage frame.
    std : (2,) mm. covariance : (2, 2) mm².
    near_x : mm, fitted lateral position of the near edge (nuisance).
    residual_rms : rad. sigma : rad per measurement.
    move : (2,) mm, the translation that removes it (``−eccentricity``).
    """

    eccentricity: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    near_x: float
    residual_rms: float
    sigma: float
    move: np.ndarray

    @property
    def magnitude(self) -> float:
        return float(np.hypot(*self.eccentricity))

    def to_dict(self) -> dict:
        return {"eccentricity_mm": self.eccentricity.tolist(), "std_mm": self.std.tolist(),
                "magnitude_mm": self.magnitude, "move_mm": self.move.tolist(),
                "residual_rms_deg": float(np.degrees(self.residual_rms))}


@checked(angles="nonempty", alphas="nonempty", near_distance="positive", weights="array?")
def fit_eccentricity(angles, alphas, near_distance: float, far_distance: float | None, weights=None) -> EccentricityFit:
    """Fit the eccentricity (e_x, e_z) and the near edge's lateral position to measured misalignments.

    Model (:func:`sightline.stage.model.misalignment`): the far edge straight ahead of the axis at
    ``(0, D)`` (``D = None``: at infinity), the near edge at ``(g_x, d)``; ``α_i = az(G − C(φ_i)) −
    az(H − C(φ_i))``. Linear start from ``α ≈ a0 − k (e_x cos φ + e_z sin φ)``, then the engine
    on the exact model (residuals in mrad).

    Parameters
    ----------
    angles : (n,) rad, stage angles (at least 3, spanning at least 20°).
    alphas : (n,) rad, signed misalignments.
    near_distance, far_distance : mm, distances of the near and far edges from the axis.
    weights : (n,) optional 1/σ of each misalignment (rad⁻¹).

    Raises
    ------
    DegenerateGeometryError : too few angles, or too narrow a span to separate e_x from the
        near edge's position.
    """
    from sightline.calibrate.engine import Block, Problem

    phi = np.asarray(angles, float).ravel()
    a = np.asarray(alphas, float).ravel()
    if len(phi) != len(a):
        raise SightlineError(f"got {len(phi)} angles and {len(a)} misalignments")
    if len(phi) < 3:
        raise DegenerateGeometryError(f"the eccentricity fit needs misalignments at ≥ 3 stage angles, got {len(phi)}")
    if np.ptp(phi) < np.radians(20):
        raise DegenerateGeometryError(f"the stage angles span {np.degrees(np.ptp(phi)):.1f}° (< 20°): the lateral "
                                      "eccentricity cannot be told from the near card's position")
    d = float(near_distance)
    D = None if far_distance is None else float(far_distance)
    k = sensitivity(d, D)
    w = np.ones_like(a) if weights is None else np.asarray(weights, float).ravel()
    A = np.c_[np.ones_like(phi), -k * np.cos(phi), -k * np.sin(phi)]
    sol = np.linalg.lstsq(A * w[:, None], a * w, rcond=None)[0]
    a0, ex, ez = sol
    far = np.array([0.0, np.inf if D is None else D])
    gx0 = d * (a0 + (0 if D is None else 0.0))

    def residuals(vals):
        ex_, ez_, gx = vals["p"]
        al, dade, dadg = misalignment([ex_, ez_], phi, [gx, d], far, jacobian=True)
        r = (al - a) * w * 1e3
        J = np.c_[dade, dadg] * (w * 1e3)[:, None]
        return r, {"p": J}

    res = Problem([Block("p", [ex, ez, gx0], ("e_x", "e_z", "g_x"))], residuals).solve()
    e = np.array(res.values["p"][:2])
    cov = np.asarray(res.covariance)[:2, :2]
    # σ̂²(JᵀJ)⁻¹ even with weights: the per-image scatter of the edge rows under-states the error
    # (edge-location systematics that change with the angle), the misfit between angles does not
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    rr = np.asarray(res.residuals) / w / 1e3
    return EccentricityFit(eccentricity=e, std=std, covariance=cov, near_x=float(res.values["p"][2]),
                           residual_rms=float(np.sqrt(np.mean(rr ** 2))), sigma=float(res.sigma / 1e3),
                           move=-e)


@dataclass
class _RunLog:
    """The mutable record a procedure keeps while it runs; :meth:`freeze` gives the result."""

    procedure: str
    moves: int = 0
    images: int = 0
    rounds: list = field(default_factory=list)
    estimate: np.ndarray | None = None

    def freeze(self) -> "CenteringRun":
        return CenteringRun(self.procedure, self.moves, self.images, tuple(self.rounds), self.estimate)


@dataclass(frozen=True)
class CenteringRun:
    """What a centering procedure did.

    Parameters
    ----------
    procedure : str
        ``"binary"`` or ``"least_squares"``.
    moves : int
        Translation-stage moves made (a move may change both axes).
    images : int
        Images taken.
    rounds : tuple of dict
        Per round: angles, misalignments, the move made, fitted e where any.
    estimate : ndarray or None
        Final estimate of the remaining eccentricity (mm) where the procedure gives one.
    """

    procedure: str
    moves: int = 0
    images: int = 0
    rounds: tuple = ()
    estimate: np.ndarray | None = None

    def to_dict(self) -> dict:
        """The JSON form.

        Returns
        -------
        dict
        """
        return {"procedure": self.procedure, "moves": self.moves, "images": self.images,
                "estimate_mm": None if self.estimate is None else np.asarray(self.estimate).tolist(),
                "rounds": list(self.rounds)}


def _shoot(rig: Rig, meter, angles, run: _RunLog):
    out = []
    for phi in angles:
        rig.rotate_to(float(phi))
        out.append(meter.measure(rig.capture()))
        run.images += 1
    rig.rotate_to(0.0)
    return out


@checked(rig=has("rotate_to", "move", "capture", what="rig (rotate_to, move, capture)"), meter=has("measure", what="misalignment meter"), near_distance="positive")
def center_binary(rig: Rig, meter, near_distance: float, far_distance: float | None, *,
                  angle: float = np.radians(35.0), initial_step: float = 4.0, tolerance: float = 0.03,
                  threshold: float = np.radians(2e-4), max_rounds: int = 12) -> CenteringRun:
    """The paper's binary-search centering.

    Parameters
    ----------
    rig : :class:`Rig`.
    meter : :class:`sightline.stage.measure.MisalignmentMeter`.
    near_distance, far_distance : mm.
    angle : rad, the test rotation ``±φ``.
    initial_step : mm, the first move on each axis (half the largest eccentricity expected; the
        search converges from any start within ``2 · initial_step`` per axis).
    tolerance : mm, stop once the step is below it.
    threshold : rad, a response smaller than this counts as zero (that axis is left alone).
    max_rounds : int.

    Returns
    -------
    CenteringRun
        The moves, images and rounds.
    """
    if not (initial_step > 0 and tolerance > 0):
        raise SightlineError("initial_step and tolerance must be positive lengths (mm)")
    run = _RunLog("binary")
    step = float(initial_step)
    for _ in range(max_rounds):
        m_minus, m0, m_plus = _shoot(rig, meter, [-angle, 0.0, angle], run)
        s_z = m_plus.alpha - m_minus.alpha
        s_x = m_plus.alpha + m_minus.alpha - 2 * m0.alpha
        # e_z ∝ −s_z, e_x ∝ +s_x: move against the eccentricity
        dz = step * np.sign(s_z) if abs(s_z) > threshold else 0.0
        dx = -step * np.sign(s_x) if abs(s_x) > threshold else 0.0
        rnd = {"step_mm": step, "alpha_deg": [float(np.degrees(m.alpha)) for m in (m_minus, m0, m_plus)],
               "response_x_deg": float(np.degrees(s_x)), "response_z_deg": float(np.degrees(s_z)),
               "move_mm": [float(dx), float(dz)]}
        run.rounds.append(rnd)
        if dx == 0.0 and dz == 0.0:
            break
        rig.move(dx, dz)
        run.moves += 1
        step /= 2
        if step < tolerance:
            break
    return run.freeze()


@checked(rig=has("rotate_to", "move", "capture", what="rig (rotate_to, move, capture)"), meter=has("measure", what="misalignment meter"), near_distance="positive")
def center_least_squares(rig: Rig, meter, near_distance: float, far_distance: float | None, *,
                         angles=np.radians([-35.0, -17.5, 0.0, 17.5, 35.0]), tolerance: float = 0.05,
                         max_moves: int = 4) -> CenteringRun:
    """Least-squares centering: fit ``ê`` to misalignments at several angles, move by ``−ê``, repeat
    until ``|ê|`` is below ``tolerance`` (mm) or no component is significant (within 2σ of zero), or
    after ``max_moves`` moves.

    Parameters
    ----------
    rig : :class:`Rig`.
    meter : :class:`sightline.stage.measure.MisalignmentMeter`.
    near_distance, far_distance : mm.
    angles : rad, the stage angles of each round.
    tolerance : mm.
    max_moves : int.

    Returns
    -------
    CenteringRun
        The moves, images and rounds (with the final estimate).
    """
    run = _RunLog("least_squares")
    angles = np.asarray(angles, float)
    for _ in range(max_moves + 1):
        ms = _shoot(rig, meter, angles, run)
        al = np.array([m.alpha for m in ms])
        sd = np.array([max(m.std, 1e-7) for m in ms])
        fit = fit_eccentricity(angles, al, near_distance, far_distance, weights=1.0 / sd)
        rnd = {"alpha_deg": np.degrees(al).tolist(), "fit": fit.to_dict()}
        run.rounds.append(rnd)
        run.estimate = fit.eccentricity
        insignificant = bool(np.all(np.abs(fit.eccentricity) < 2 * fit.std))
        rnd["significant"] = not insignificant
        if fit.magnitude < tolerance or insignificant or run.moves >= max_moves:
            rnd["move_mm"] = [0.0, 0.0]
            break
        rig.move(*fit.move)
        rnd["move_mm"] = fit.move.tolist()
        run.moves += 1
    return run.freeze()


@dataclass(frozen=True)
class AxisFromPoses:
    """The rotation axis and the eccentricity of the center of projection from calibrated poses.

    axis_point : (3,) a point of the axis, target frame, mm. axis_direction : (3,) unit.
    eccentricity_target : (3,) ``C_1 − A`` without its component along the axis, target frame, mm.
    eccentricity_camera : (3,) the same in camera 1's frame (x lateral, z fore–aft), mm.
    magnitude : mm. std : mm (from the scatter of the centers about the fitted circle).
    residual_rms : mm, rms of ``C_k − (A + S_k (C_1 − A))``.
    """

    axis_point: np.ndarray
    axis_direction: np.ndarray
    eccentricity_target: np.ndarray
    eccentricity_camera: np.ndarray
    magnitude: float
    std: float
    residual_rms: float

    def to_dict(self) -> dict:
        return {"axis_point_mm": self.axis_point.tolist(), "axis_direction": self.axis_direction.tolist(),
                "eccentricity_camera_mm": self.eccentricity_camera.tolist(), "magnitude_mm": self.magnitude,
                "std_mm": self.std, "residual_rms_mm": self.residual_rms}


@checked(poses=(list, tuple))
def axis_from_poses(poses) -> AxisFromPoses:
    """Fit the rotation axis to camera poses taken at several stage angles about a fixed axis.

    Camera k's center is ``C_k = −R_kᵀ t_k`` and its orientation in the target frame changes by
    ``S_k = R_kᵀ R_1``, so ``C_k = A + S_k (C_1 − A)``: ``(I − S_k) A = C_k − S_k C_1``, linear in
    the axis point ``A`` (rank 2; the minimum-norm solution is taken, its component along the axis
    is arbitrary). The axis direction is the mean rotation axis of the ``S_k``.

    Parameters
    ----------
    poses : sequence of Pose
        ``cam_from_target`` of each view (t in mm); n ≥ 3, the first is the reference.

    Returns
    -------
    AxisFromPoses
        The axis and the eccentricity of the center of projection.
    """
    from sightline.geometry import Pose, rotvec_from_matrix

    poses = list(poses)
    if len(poses) < 3 or not all(isinstance(p, Pose) for p in poses):
        raise SightlineError(f"the axis fit needs ≥ 3 poses (Pose values), got {len(poses)}")
    R = np.array([p.R for p in poses])
    t = np.array([p.t for p in poses])
    C = -np.einsum("nji,nj->ni", R, t)
    S = np.einsum("nji,jk->nik", R, R[0])                  # R_kᵀ R_1
    rv = rotvec_from_matrix(S[1:])
    ang = np.linalg.norm(rv, axis=1)
    if ang.max() < np.radians(1.0):
        raise DegenerateGeometryError("the poses differ by less than 1° of rotation: no axis to fit")
    # orient all rotation vectors alike before averaging
    ref = rv[np.argmax(ang)]
    rv = rv * np.sign(rv @ ref)[:, None]
    axis = rv.sum(0)
    axis /= np.linalg.norm(axis)
    M = np.concatenate([np.eye(3) - S[k] for k in range(1, len(R))])
    b = np.concatenate([C[k] - S[k] @ C[0] for k in range(1, len(R))])
    A, *_ = np.linalg.lstsq(M, b, rcond=1e-6)
    res = M @ A - b
    e = C[0] - A
    e = e - axis * (axis @ e)
    dof = max(len(b) - 2, 1)
    s2 = float(res @ res / dof)
    cov = s2 * np.linalg.pinv(M.T @ M, rcond=1e-6)
    std = float(np.sqrt(max(np.trace(cov), 0.0)))
    return AxisFromPoses(axis_point=A, axis_direction=axis, eccentricity_target=e,
                         eccentricity_camera=R[0] @ e, magnitude=float(np.linalg.norm(e)), std=std,
                         residual_rms=float(np.sqrt(np.mean(res.reshape(-1, 3) ** 2) * 3)))
