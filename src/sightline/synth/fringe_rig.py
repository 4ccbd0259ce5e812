"""A simulated multi-camera fringe-projection unit with Scheimpflug cameras (paper 003, §2).

Four identical cameras stand on a circle around the object and look down at it obliquely; each
sensor is tilted so that the object plane (the table, world ``z = 0``) is in focus — the
Scheimpflug condition. The truth (camera models and poses) is a plain value,
:class:`FringeRig`, that the fringe-projection simulator extends with a projector.

Frames (docs/conventions.md). The world frame is the frame of the dot target lying on the table in
the simultaneous "world" view (paper §3.4): origin at dot 0, ``x`` along the dot columns, ``y``
along the rows, ``z`` *into* the table, so the cameras are at ``z < 0`` (``up = −z``). A camera's
pose is ``cam_from_world`` (``R_cam_world``, ``t_cam_world``): the cameras are
:class:`sightline.models.PosedCamera` objects.

Optics (the defaults, chosen to be like the paper's unit; the paper does not print its lenses):

* lens focal length 16 mm, working distance 200 mm from the lens to the target center along the
  optical axis, viewing angle 30° from the table normal, pixel pitch 5 µm, 1024 × 768 pixels;
* thin lens: the image distance is ``v = f u / (u − f)`` = 17.39 mm, i.e. the model's ``f`` (the
  distance of the perpendicular plane, in pixels) is ``v / pitch`` = 3478 px; magnification 0.087,
  field of view ≈ 59 × 44 mm;
* Scheimpflug: the thin lens images the object plane onto a plane through the image point of the
  target center; with the mirror image in front of the center of projection (the model's
  convention) the image of a plane point ``X`` at depth ``z`` lies at ``(v(z)/z) X``. The sensor is
  that plane, ``tan ψ = m tan θ`` (ψ ≈ 2.9° for θ = 30°); ``αS, βS`` are read off its normal;
* each camera is rolled about its optical axis by a small mounting angle (0°, 7°, −5°, 11°) so that
  both tilt angles are non-zero;
* lens distortion on the perpendicular plane: ``k1 = 0.12, k2 = -0.4, p1 = 2e-4, p2 = -1e-4``
  (measured → ideal; a few pixels at the image corners);
* target: 5 × 5 dots, pitch 5 mm, diameter 2.5 mm (paper 003, §3.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sightline.geometry.pose import Pose
from sightline.geometry.rotations import rotvec_from_matrix
from sightline.models import CameraModel, PosedCamera
from sightline.targets import DotGrid


@dataclass(frozen=True)
class Optics:
    """The lens and sensor of every camera of the unit (lengths in mm, angles in degrees)."""

    focal_length_mm: float = 16.0
    pixel_pitch_mm: float = 0.005
    image_size: tuple[int, int] = (1024, 768)
    working_distance_mm: float = 200.0       #: lens to target center along the optical axis
    view_angle_deg: float = 30.0             #: optical axis vs the table normal
    distortion: dict = field(default_factory=lambda: {"k1": 0.12, "k2": -0.4, "k3": 0.0, "p1": 2e-4, "p2": -1e-4})

    @property
    def image_distance_mm(self) -> float:
        """Thin-lens image distance ``v = f u / (u − f)`` for the working distance."""
        f, u = self.focal_length_mm, self.working_distance_mm
        return f * u / (u - f)

    @property
    def f_px(self) -> float:
        """The model's focal length: the image distance in pixels."""
        return self.image_distance_mm / self.pixel_pitch_mm

    def to_dict(self) -> dict:
        return {"focal_length_mm": self.focal_length_mm, "pixel_pitch_mm": self.pixel_pitch_mm,
                "image_size": list(self.image_size), "working_distance_mm": self.working_distance_mm,
                "view_angle_deg": self.view_angle_deg, "image_distance_mm": self.image_distance_mm,
                "f_px": self.f_px, "distortion": dict(self.distortion)}


@dataclass(frozen=True)
class FringeRig:
    """The truth of a simulated unit: cameras (models, poses), the target, the optics and the scene.

    ``look_at`` is the world point every optical axis passes through (the target center). A projector
    can be added by the fringe simulator as another field of a derived value (``dataclasses.replace``
    keeps the rest).
    """

    cameras: tuple[PosedCamera, ...]
    target: DotGrid
    optics: Optics
    look_at: np.ndarray
    extras: dict = field(default_factory=dict)

    def camera(self, name: str) -> PosedCamera:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(name)

    def with_extras(self, **extras) -> "FringeRig":
        """A copy with more scene parts (e.g. ``projector=...``)."""
        return replace(self, extras={**self.extras, **extras})

    def to_dict(self) -> dict:
        return {"cameras": [_camera_dict(c) for c in self.cameras], "target": self.target.to_dict(),
                "optics": self.optics.to_dict(), "look_at_mm": list(map(float, self.look_at))}


def _camera_dict(c: PosedCamera) -> dict:
    """One camera of :meth:`FringeRig.to_dict`: name, model, ``rvec``/``tvec`` of ``cam_from_world``, center."""
    p = c.cam_from_world
    return {"name": c.name, "camera": c.model.to_dict(), "rvec": list(map(float, p.rvec)),
            "tvec": list(map(float, p.t)), "center_mm": list(map(float, c.center))}


def scheimpflug_tilt(R_cam_world, t_cam_world, focal_length_mm: float, plane_point, plane_normal):
    """Sensor tilt that focuses a plane (thin lens), as the model's (αS, βS) and image distance.

    Parameters
    ----------
    R_cam_world : (3, 3); t_cam_world : (3,) mm.
    focal_length_mm : lens focal length.
    plane_point, plane_normal : (3,) the object plane in world coordinates (mm).

    Returns
    -------
    alpha_s, beta_s : radians, with ``R_S e3 = (sin β, −sin α cos β, cos α cos β)`` the sensor normal.
    v_mm : image distance of the plane's point on the optical axis (the model's ``f`` in mm).
    """
    R = np.asarray(R_cam_world, float)
    t = np.asarray(t_cam_world, float)
    p0 = R @ np.asarray(plane_point, float) + t
    n = R @ np.asarray(plane_normal, float)
    # plane points in the camera frame: on the optical axis and two more
    a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    z_axis = p0 @ n / n[2]                      # where the optical axis meets the plane
    pts = np.array([[0, 0, z_axis], [0, 0, z_axis] + 10 * a, [0, 0, z_axis] + 10 * b])
    f = focal_length_mm
    v = f * pts[:, 2] / (pts[:, 2] - f)
    img = pts * (v / pts[:, 2])[:, None]        # mirror image in front of the center of projection
    normal = np.cross(img[1] - img[0], img[2] - img[0])
    normal /= np.linalg.norm(normal)
    if normal[2] < 0:
        normal = -normal
    beta = np.arcsin(normal[0])
    alpha = np.arctan2(-normal[1], normal[2])
    return float(alpha), float(beta), float(v[0])


def four_camera_rig(optics: Optics | None = None, *, n_cameras: int = 4, rolls_deg=(0.0, 7.0, -5.0, 11.0),
                    azimuth0_deg: float = 45.0, target: DotGrid | None = None,
                    principal_point_offsets_px=None) -> FringeRig:
    """The four-camera Scheimpflug unit of paper 003 (see the module docstring for the optics).

    Parameters
    ----------
    optics : lens/sensor/geometry (default :class:`Optics`).
    n_cameras : cameras on the circle, evenly spaced in azimuth from ``azimuth0_deg``.
    rolls_deg : mounting roll of each camera about its optical axis (cycled), degrees.
    target : the dot target (default 5 × 5, pitch 5 mm, diameter 2.5 mm).
    principal_point_offsets_px : optional ``(dx, dy)`` per camera (cycled), px: the principal point moved off
        the sensor center (a real lens is never centered exactly; default: at the center).
    """
    optics = Optics() if optics is None else optics
    target = DotGrid(5, 5, 5.0, 2.5) if target is None else target
    xs = target.points()[:, 0]
    ys = target.points()[:, 1]
    look_at = np.array([(xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2, 0.0])
    theta = np.radians(optics.view_angle_deg)
    up = np.array([0.0, 0.0, -1.0])
    cams = []
    for i in range(n_cameras):
        phi = np.radians(azimuth0_deg + 360.0 * i / n_cameras)
        d = optics.working_distance_mm
        C = look_at + d * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), -np.cos(theta)])
        z = (look_at - C) / d
        x = np.cross(z, up)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R0 = np.stack([x, y, z])                # rows: camera axes in the world
        roll = np.radians(rolls_deg[i % len(rolls_deg)])
        c, s = np.cos(roll), np.sin(roll)
        Rz = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
        R = Rz @ R0
        t = -R @ C
        alpha, beta, v = scheimpflug_tilt(R, t, optics.focal_length_mm, look_at, [0.0, 0.0, 1.0])
        f_px = v / optics.pixel_pitch_mm
        model = CameraModel.create("scheimpflug", optics.image_size, fx=f_px, fy=f_px, alpha_s=alpha, beta_s=beta,
                                   **optics.distortion)
        if principal_point_offsets_px is not None:
            dx, dy = principal_point_offsets_px[i % len(principal_point_offsets_px)]
            model = model.replace(cx=model.get("cx") + float(dx), cy=model.get("cy") + float(dy))
        cams.append(PosedCamera(model, Pose.from_rvec(rotvec_from_matrix(R), t), f"cam{i + 1}"))
    return FringeRig(tuple(cams), target, optics, look_at)


def calibration_poses(rig: FringeRig, camera: int | str, n: int = 40, seed=0, *, tilt_range_deg=(5.0, 40.0),
                      depth_range=(0.9, 1.1), margin: float = 20.0, spread=(0.2, 0.4)):
    """Poses ``cam_from_target`` (a list of Pose) of the hand-held target for one camera's calibration.

    The target is placed around the working distance (``depth_range`` × it, along the optical axis)
    and tilted by ``tilt_range_deg`` against the optical axis, the whole target in view; ``spread``
    (the ``fill`` of :func:`random_views`, small = far from the image center) spreads the views over the image.
    """
    from sightline.synth.views import random_views

    cam = rig.cameras[camera] if isinstance(camera, int) else rig.camera(camera)
    d = rig.optics.working_distance_mm
    return random_views(cam.model, rig.target, n, seed, distance=(depth_range[0] * d, depth_range[1] * d),
                        tilt_range_deg=tilt_range_deg, margin=margin, fill=spread)


def render_views(model: CameraModel, poses, target, *, noise: float = 1.0, blur: float = 0.8, supersample: int = 3,
                 seed=0, crop: bool = False):
    """Render the target at each pose (a list of Pose ``cam_from_target``); returns a list of uint8 images (H, W).

    ``crop=True`` ray-traces only the target's bounding box (its projected outline plus a margin of
    ``8 + 4·blur`` px) and fills the rest with the background grey plus the same noise — the same
    image statistically (not bit for bit), several times faster for a small target.
    """
    from sightline.synth.render import render_target

    rng = np.random.default_rng(seed)
    if not crop:
        return [render_target(model, p, target, supersample=supersample, blur=blur, noise=noise, seed=rng)
                for p in poses]
    return [_render_cropped(model, p, target, supersample, blur, noise, rng) for p in poses]


def _render_cropped(model, cam_from_target, target, supersample, blur, noise, rng, black=0.1, white=0.9):
    """One :func:`render_views` image ray-traced inside the target's bounding box only (see there)."""
    from sightline.models.raytable import forget, ray_table
    from sightline.synth.render import render_target, sensor_response
    from sightline.synth.views import board_outline

    w, h = model.image_size
    q = cam_from_target.apply(board_outline(target, 32))
    uv = model.project(q) if np.all(q[:, 2] > 0) else np.full((1, 2), np.nan)
    if not np.all(np.isfinite(uv)):
        return render_target(model, cam_from_target, target, supersample=supersample, blur=blur, noise=noise, seed=rng)
    pad = 8 + int(np.ceil(4 * blur))
    x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int) - pad, 0)
    x1, y1 = np.minimum(np.ceil(uv.max(0)).astype(int) + pad + 1, [w, h])
    if x1 <= x0 or y1 <= y0:
        x0, y0, x1, y1 = 0, 0, 1, 1
    # pixel (u, v) of the crop is (u + x0, v + y0) of the image: shift the principal point (the last stage)
    sub = model.replace(cx=model.get("cx") - x0, cy=model.get("cy") - y0, image_size=(int(x1 - x0), int(y1 - y0)))
    ray_table(sub).keep_grids = False               # a model of this view alone: nothing would reuse its grids
    try:
        patch = render_target(sub, cam_from_target, target, supersample=supersample, blur=blur, noise=noise, seed=rng)
    finally:
        forget(sub)
    bg = 255.0 * (black + (white - black) * 1.0)
    img = sensor_response(np.full((h, w), bg), blur=0.0, noise=noise, rng=rng)   # the white frame, its noise
    img[y0:y1, x0:x1] = patch
    return img


def world_images(rig: FringeRig, *, noise: float = 1.0, blur: float = 0.8, supersample: int = 3, seed=0):
    """The simultaneous view (paper §3.4): the target on the table seen by every camera, one image each."""
    rng = np.random.default_rng(seed)
    return [render_views(c.model, [c.cam_from_world], rig.target, noise=noise, blur=blur, supersample=supersample,
                         seed=rng)[0] for c in rig.cameras]
