"""A simulated camera + projector unit looking at a planar board in several poses (the oracle of calibrate-procam).

Per pose: the board's reflectance seen by the camera (anti-aliased, :func:`sightline.synth.render_coverage`),
the projector pixel that each camera pixel's ray meets on the board plane, and the frames the camera records
under the projector's Gray code in the ``opencv-graycode`` layout (column bits then row bits, most
significant first, each as the pattern and its inverse, then all white and all black): ambient + gain ×
reflectance × (projector pixel lit), blurred, plus Gaussian noise, 8-bit. Decode them with
:func:`sightline.detect.graycode.decode_graycode`; calibrate with
:func:`sightline.calibrate.procam.calibrate_procam` (``benchmarks/bench_procam_sim.py`` runs the study).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sightline.errors import SightlineError
from sightline.geometry import Pose, matrix_from_rotvec
from sightline.models import CameraModel
from sightline.models.raytable import ray_table
from sightline.synth.render import render_coverage
from sightline.targets import Checkerboard


def _default_camera():
    return CameraModel.create("opencv5", (800, 600), fx=1000.0, fy=1002.0, cx=405.0, cy=296.0, k1=-0.12, k2=0.1,
                              p1=4e-4, p2=-3e-4)


def _default_projector():
    return CameraModel.create("opencv5", (512, 384), fx=700.0, fy=703.0, cx=250.0, cy=300.0, k1=-0.05, k2=0.04,
                              p1=6e-4, p2=-2e-4)


@dataclass(frozen=True)
class ProcamUnit:
    """A camera, a projector (an inverse camera) and the board they look at.

    Parameters
    ----------
    camera : the camera's :class:`CameraModel`.
    projector : the projector's :class:`CameraModel` (its image size is the projector's resolution).
    projector_from_camera : :class:`Pose`, ``x_proj = R x_cam + t`` (mm).
    board : the :class:`Checkerboard` (mm).
    distance : (min, max) distance of the board's center from the camera, mm.
    """

    camera: CameraModel = field(default_factory=_default_camera)
    projector: CameraModel = field(default_factory=_default_projector)
    projector_from_camera: Pose = field(default_factory=lambda: Pose.from_rvec([0.12, -0.27, 0.01],
                                                                                [160.0, -10.0, 15.0]))
    board: Checkerboard = field(default_factory=lambda: Checkerboard(9, 7, 20.0))
    distance: tuple = (420.0, 560.0)

    @property
    def projector_size(self) -> tuple:
        """(width, height) of the projector, px."""
        return tuple(int(s) for s in self.projector.image_size)


def _bits(n: int) -> int:
    return max(1, int(np.ceil(np.log2(n))))


@dataclass(frozen=True)
class ProcamPoseTruth:
    """What one simulated pose really was.

    Parameters
    ----------
    name : ``pose_<i>``.
    camera_from_board : :class:`Pose`.
    camera_corners, projector_corners : (n, 2) the board's inner corners in each device, px.
    """

    name: str
    camera_from_board: Pose
    camera_corners: np.ndarray
    projector_corners: np.ndarray


def simulate_procam(unit: ProcamUnit | None = None, seed: int = 0, n_poses: int = 6, noise: float = 1.0,
                    blur: float = 0.7, ambient: float = 8.0, gain: float = 220.0, margin: tuple = (30, 20),
                    supersample: int = 8):
    """Render the unit's Gray-code captures of the board in ``n_poses`` random poses.

    Parameters
    ----------
    unit : the :class:`ProcamUnit` (default: an 800×600 camera, a 512×384 projector 160 mm to its
        side, a 9×7 × 20 mm board 420–560 mm away).
    seed : random seed (poses and noise).
    n_poses : poses kept (each with every corner inside both devices by ``margin`` px).
    noise : Gaussian noise std, grey levels.
    blur : Gaussian blur std of every frame but the black one, camera px.
    ambient, gain : grey level with the projector off, and the gain on reflectance × lit.
    margin : (camera, projector) px every corner keeps from the image borders.
    supersample : sub-samples per camera pixel and axis of the board's rendered reflectance
        (:func:`sightline.synth.render_coverage`, rotated grid: an edge's position quantised to
        1/supersample² px). 8 keeps the renderer's own corner error (~0.004 px) near the noise's
        (0.0025 px at ``noise`` 1); at 3 the quantisation alone gave corner errors of 0.01–0.03 px rms
        per pose, deterministic (the same without noise), unlike a camera, whose pixels integrate
        their area exactly.

    Returns
    -------
    captures : list of ``(name, frames)``, ``frames`` the ``2 (nc + nr) + 2`` uint8 (H, W) images.
    truth : list of :class:`ProcamPoseTruth`.

    Raises
    ------
    SightlineError : ``n_poses`` < 1 or no valid pose found in 10 000 draws.
    """
    import cv2

    unit = unit or ProcamUnit()
    if n_poses < 1:
        raise SightlineError(f"n_poses must be >= 1, got {n_poses}")
    cam, prj, P2C = unit.camera, unit.projector, unit.projector_from_camera
    W, H = cam.image_size
    PW, PH = unit.projector_size
    rng = np.random.default_rng(seed)
    rays = ray_table(cam).pixel_rays(1)[0]                # exact unproject of every pixel center (kept per camera)
    P = unit.board.points()
    centre = P.mean(0)
    nc, nr = _bits(PW), _bits(PH)
    caps, truth = [], []
    draws = 0
    while len(caps) < n_poses:
        draws += 1
        if draws > 10000:
            raise SightlineError("no board pose with every corner inside both devices in 10000 draws")
        rv = np.r_[rng.uniform(-0.45, 0.45, 2), rng.uniform(-0.3, 0.3)]
        d = rng.uniform(*unit.distance)
        c = np.array([rng.uniform(-0.06, 0.06) * d, rng.uniform(-0.05, 0.05) * d, d])
        R = matrix_from_rotvec(rv)
        t = c - R @ centre
        uv_c = cam.project(P, rv, t)
        uv_p = prj.project(P2C.apply(P @ R.T + t))
        mc, mp = margin
        if not (np.all(np.isfinite(uv_c)) and np.all((uv_c > mc) & (uv_c < np.array((W, H)) - mc))
                and np.all(np.isfinite(uv_p)) and np.all((uv_p > mp) & (uv_p < np.array((PW, PH)) - mp))):
            continue
        albedo = render_coverage(cam, Pose.from_rvec(rv, t), unit.board, supersample=supersample, background=0.0)
        n = R[:, 2]                                           # the board plane in the camera: n·X = n·t
        lam = (n @ t) / (rays @ n)
        X = rays * lam[..., None]
        uvp = prj.project(P2C.apply(X.reshape(-1, 3))).reshape(X.shape[:2] + (2,))
        ok = np.all(np.isfinite(uvp), -1) & (lam > 0)
        col = np.where(ok, np.floor(uvp[..., 0] + 0.5), -1).astype(int)
        row = np.where(ok, np.floor(uvp[..., 1] + 0.5), -1).astype(int)
        inside = (col >= 0) & (col < PW) & (row >= 0) & (row < PH)
        gc, gr = col ^ (col >> 1), row ^ (row >> 1)
        refl = 0.08 + 0.84 * albedo
        lit_grey = gain * refl                                # the same floats as gain * refl * 1 below
        lit_grey[~inside] = 0.0                               # lit & inside below: lit alone
        frames = []
        img, blurred, z = np.empty((3, H, W))                 # scratch of every shot of this pose

        def shot(lit, b=0.0):
            # ambient + gain * refl * (lit & inside), in place: ambient + (lit_grey * 1 or lit_grey * 0)
            np.multiply(lit, lit_grey, out=img)
            np.add(img, ambient, out=img)
            out = cv2.GaussianBlur(img, (0, 0), b, dst=blurred) if b else img
            out += np.multiply(rng.standard_normal(out=z), noise, out=z)
            np.rint(out, out=out)
            return np.clip(out, 0, 255, out=out).astype(np.uint8)

        for code, nb in ((gc, nc), (gr, nr)):
            for j in range(nb):
                bit = ((code >> (nb - 1 - j)) & 1).astype(bool)
                frames += [shot(bit, blur), shot(~bit, blur)]
        frames += [shot(np.ones_like(inside), blur), shot(np.zeros_like(inside))]
        name = f"pose_{len(caps)}"
        caps.append((name, frames))
        truth.append(ProcamPoseTruth(name, Pose(R, t), uv_c, uv_p))
    return caps, truth


__all__ = ["ProcamUnit", "ProcamPoseTruth", "simulate_procam"]
