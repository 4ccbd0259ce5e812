"""Rotation-stage rig simulator: a camera on a translation stage on a rotation stage (Tomasi & Zhang).

World frame (mm): ``X`` right, ``Y`` down along the rotation axis, ``Z`` forward; the axis passes
through the origin. A stage angle ``φ`` rotates everything on the stage by ``R_y(φ)`` (optical
axis toward ``+X`` for ``φ > 0``). On the stage sits a translation stage (position ``(s_x, s_z)``
in the stage frame) and on it the camera, mounted so that its center of projection is at
``mount_offset`` from the axis when the translation stage is at zero, with orientation
``R_stage_cam`` (identity: the camera's ``y`` along the axis, its optical axis along the stage's
``z``). So at angle ``φ`` the camera center is ``C = R_y(φ) (mount_offset + (s_x, 0, s_z))`` and
``R_world_cam = R_y(φ) R_stage_cam``. The eccentricity is the (X, Z) part of
``mount_offset + (s_x, 0, s_z)``.

Scene of the centering images: a far wall at ``Z = far_distance`` (black for ``X < far_edge_x``,
white right of it) and a near card in the plane ``Z = near_distance``, ``X`` within
``near_edge_x ± card_width / 2``, ``Y`` from ``card_top`` to ``card_bottom`` (below the camera, so
it covers the lower part of the image), black left of ``near_edge_x``, white right. By default the
near edge is placed where it covers the far edge as seen from the initial center (what the user
does by sliding the card).

Rendering reuses :func:`sightline.synth.render.render_target` unchanged (supersampled rays through
the model's ``unproject``, blur, noise, quantization): the wall is the rendered plane, and because
every ray through the camera center meets the wall at one point, the wall's ``color(x, y)`` can
trace the ray back from the center and return the near card's reflectance where the card occludes
the wall. The validation board is rendered as any planar target, at its pose relative to the
current camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sightline.errors import SightlineError
from sightline.geometry import Pose, matrix_from_rotvec, rotvec_from_matrix
from sightline.models import CameraModel
from sightline.synth.render import render_target

#: the paper's camera: 640×480, f = 5.4273 mm, su = 1.0145, (uc, vc) = (317.69, 231.10) px,
#: k1 = −0.0067 mm⁻², k2 = 0.0001 mm⁻⁴ (its calibration result, r in mm on the sensor)
PAPER_F_MM = 5.4273
PAPER_SU = 1.0145
PAPER_CENTER_PX = (317.6943, 231.1014)
PAPER_K_MM = (-0.0067, 0.0001)
#: our choice: 13.75 µm square cells (a 2/3" 8.8 × 6.6 mm sensor read as 640 × 480, as the paper says)
PAPER_PIXEL_PITCH_MM = 8.8 / 640


def paper_camera(pixel_pitch_mm: float = PAPER_PIXEL_PITCH_MM) -> CameraModel:
    """The paper's camera as a ``radial2`` model.

    The paper's Eq. 12 scales the horizontal image coordinate by ``su``: ``fx = su · f / pitch``,
    ``fy = f / pitch``. Its radial coefficients act on the image-plane radius in mm, so in
    normalized coordinates ``k1 = k1_mm f²``, ``k2 = k2_mm f⁴``.
    With the default pitch: fx ≈ 400.44 px, fy ≈ 394.71 px, k1 ≈ −0.197, k2 ≈ 0.087 (about −11 %
    radial displacement in the image corners: strong barrel distortion).
    """
    f = PAPER_F_MM / pixel_pitch_mm
    return CameraModel.create("radial2", (640, 480), fx=PAPER_SU * f, fy=f, cx=PAPER_CENTER_PX[0],
                              cy=PAPER_CENTER_PX[1], k1=PAPER_K_MM[0] * PAPER_F_MM ** 2,
                              k2=PAPER_K_MM[1] * PAPER_F_MM ** 4)


def _ry(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass
class _EdgeScene:
    """The wall as a renderable 'target' whose color traces rays back to the near card."""

    center: np.ndarray          # camera center in the wall frame (wall at z = 0)
    far_edge_x: float
    near_z: float               # near card plane, wall frame (negative)
    near_edge_x: float
    card_x: tuple
    card_y: tuple

    def color(self, x, y):
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        C = self.center
        lam = (self.near_z - C[2]) / (0.0 - C[2])        # along C → (x, y, 0)
        qx = C[0] + lam * (x - C[0])
        qy = C[1] + lam * (y - C[1])
        on_card = (qx >= self.card_x[0]) & (qx <= self.card_x[1]) & (qy >= self.card_y[0]) & (qy <= self.card_y[1])
        wall = (x >= self.far_edge_x).astype(float)
        card = (qx >= self.near_edge_x).astype(float)
        return np.where(on_card, card, wall)


class StageRig:
    """Simulated rotation-stage rig; implements :class:`sightline.stage.Rig`.

    Parameters
    ----------
    camera : CameraModel (default :func:`paper_camera`).
    mount_offset : (3,) mm, center of projection relative to the axis at translation-stage zero, stage
        frame (x lateral, y down, z fore–aft). Its (x, z) part is the initial eccentricity.
    R_stage_cam : (3, 3) camera orientation on the stage (default identity).
    near_distance, far_distance : mm, planes of the near card and the far wall (Z from the axis).
    far_edge_x : mm, the far edge's X.
    near_edge_x : mm or None (None: aligned with the far edge as seen from the initial center).
    card_width, card_top, card_bottom : mm, the near card's extent (Y down; top below the camera).
    blur, noise, supersample : photometry of rendered images (px, gray levels, sub-samples per axis).
    seed : noise seed (each capture draws fresh noise from one generator).
    """

    def __init__(self, camera: CameraModel | None = None, mount_offset=(0.0, 0.0, 0.0), R_stage_cam=None,
                 near_distance: float = 175.0, far_distance: float = 4500.0, far_edge_x: float = 0.0,
                 near_edge_x: float | None = None, card_width: float = 400.0, card_top: float = 12.0,
                 card_bottom: float = 400.0, blur: float = 0.7, noise: float = 1.0, supersample: int = 4,
                 seed=0):
        self.camera = paper_camera() if camera is None else camera
        self.mount_offset = np.asarray(mount_offset, float).reshape(3)
        self.R_stage_cam = np.eye(3) if R_stage_cam is None else np.asarray(R_stage_cam, float)
        if not (0 < near_distance < far_distance):
            raise SightlineError(f"need 0 < near_distance < far_distance, got {near_distance}, {far_distance}")
        self.near_distance = float(near_distance)
        self.far_distance = float(far_distance)
        self.far_edge_x = float(far_edge_x)
        self.stage_position = np.zeros(2)
        self.angle = 0.0
        if near_edge_x is None:
            C = self.center_world()
            lam = (self.near_distance - C[2]) / (self.far_distance - C[2])
            near_edge_x = C[0] + lam * (self.far_edge_x - C[0])
        self.near_edge_x = float(near_edge_x)
        self.card_width = float(card_width)
        self.card_y = (float(card_top), float(card_bottom))
        self.blur, self.noise, self.supersample = float(blur), float(noise), int(supersample)
        self.rng = np.random.default_rng(seed)
        self.log: list = []

    # --- the Rig interface -------------------------------------------------------------------
    def rotate_to(self, angle: float) -> None:
        self.angle = float(angle)

    def move(self, dx: float, dz: float) -> None:
        self.stage_position = self.stage_position + np.array([dx, dz], float)
        self.log.append(("move", float(dx), float(dz)))

    def capture(self) -> np.ndarray:
        """The centering image at the current angle and position (uint8, H × W)."""
        R_cw, C = self._rotation_and_center()
        wall_origin = np.array([0.0, 0.0, self.far_distance])
        scene = _EdgeScene(center=C - wall_origin, far_edge_x=self.far_edge_x,
                           near_z=self.near_distance - self.far_distance, near_edge_x=self.near_edge_x,
                           card_x=(self.near_edge_x - self.card_width / 2, self.near_edge_x + self.card_width / 2),
                           card_y=self.card_y)
        return render_target(self.camera, Pose.from_rvec(rotvec_from_matrix(R_cw), R_cw @ (wall_origin - C)), scene,
                             supersample=self.supersample, blur=self.blur, noise=self.noise, seed=self.rng)

    # --- truth --------------------------------------------------------------------------------
    @property
    def eccentricity(self) -> np.ndarray:
        """(2,) mm: true (e_x, e_z) of the center of projection from the axis, stage frame."""
        return self.mount_offset[[0, 2]] + self.stage_position

    def center_world(self, angle: float | None = None) -> np.ndarray:
        phi = self.angle if angle is None else float(angle)
        p = self.mount_offset + np.array([self.stage_position[0], 0.0, self.stage_position[1]])
        return _ry(phi) @ p

    def _rotation_and_center(self, angle: float | None = None):
        """``(R_cam_world, C_world)`` at ``angle`` (default: the current one)."""
        phi = self.angle if angle is None else float(angle)
        R_wc = _ry(phi) @ self.R_stage_cam
        return R_wc.T, self.center_world(phi)

    def pose_cam_world(self, angle: float | None = None) -> Pose:
        """The camera's pose ``cam_from_world`` at ``angle``.

        Parameters
        ----------
        angle : float, optional
            Stage angle, rad (default: the current one).

        Returns
        -------
        Pose
            ``cam_from_world`` (its :attr:`~sightline.geometry.Pose.center` is the center of projection).
        """
        R_cw, C = self._rotation_and_center(angle)
        return Pose(R_cw, -R_cw @ C)

    def board_pose(self, world_from_board: Pose, angle: float | None = None) -> Pose:
        """The pose ``cam_from_board`` of a board fixed in the world, seen from the camera at ``angle``.

        Parameters
        ----------
        world_from_board : Pose
            The board's pose in the world (mm), e.g. :func:`board_facing_camera`.
        angle : float, optional
            Stage angle, rad (default: the current one).

        Returns
        -------
        Pose
            ``cam_from_board`` (built from its rotation vector, which it keeps exactly).
        """
        if not isinstance(world_from_board, Pose):
            raise SightlineError(f"world_from_board must be a Pose, got {type(world_from_board).__name__}")
        R_cw, C = self._rotation_and_center(angle)
        return Pose.from_rvec(rotvec_from_matrix(R_cw @ world_from_board.R), R_cw @ (world_from_board.t - C))

    def render_board(self, target, world_from_board: Pose, angle: float | None = None, **photometry):
        """Image of a planar target fixed in the world, seen from the camera at ``angle``.

        Parameters
        ----------
        target : the planar target.
        world_from_board : Pose
            The board's pose in the world (mm).
        angle : float, optional
            Stage angle, rad (default: the current one).
        **photometry : overrides of the rig's supersample, blur, noise, seed and of :func:`render_target`'s options.

        Returns
        -------
        ndarray
            The image.
        """
        cam_from_board = self.board_pose(world_from_board, angle)
        kw = dict(supersample=self.supersample, blur=self.blur, noise=self.noise, seed=self.rng)
        kw.update(photometry)
        return render_target(self.camera, cam_from_board, target, **kw)


def board_facing_camera(target, distance: float, tilt=(0.0, 0.0, 0.0)) -> Pose:
    """World pose of a board centered on the optical axis at ``distance``.

    The board's plane faces the camera at stage angle 0 (its z along world +Z), its center on the
    Z axis; ``tilt`` is a rotation vector (rad) applied about the board's center.

    Parameters
    ----------
    target : the checkerboard (``cols``, ``rows``, ``square``).
    distance : float
        Distance of the board's center along world +Z, mm.
    tilt : (3,) rotation vector, rad.

    Returns
    -------
    Pose
        ``world_from_board``.
    """
    cols, rows = target.cols, target.rows
    center_b = np.array([(cols - 1) * target.square / 2, (rows - 1) * target.square / 2, 0.0])
    R = matrix_from_rotvec(np.asarray(tilt, float))
    T = np.array([0.0, 0.0, float(distance)]) - R @ center_b
    return Pose(R, T)
