"""Shared rendered data for the laser-sensor tests (cached; no tests here).

A 640×480 pinhole camera, ``concentric:20,40,60:width=1.5``, a light plane through (0, -120, 0) mm
crossing the optical axis near 400 mm; 7 target views, 4 stripe views, rendered with 3×3
anti-aliasing, blur 0.7 px and noise 1 gray level.
"""

from functools import lru_cache

import numpy as np

from sightline.models import CameraModel
from sightline.targets import parse_target

CAM = CameraModel.create("pinhole", (640, 480), fx=800.0, fy=802.0, cx=322.5, cy=236.0)
SPEC = "concentric:20,40,60:width=1.5"
TARGET = parse_target(SPEC)
_n = np.array([0.02, 0.958, -0.287])
NORMAL = _n / np.linalg.norm(_n)
OFFSET = float(-NORMAL @ np.array([0.0, -120.0, 0.0]))
RENDER = dict(supersample=3, blur=0.7, noise=1.0)


@lru_cache(maxsize=1)
def target_data():
    """(target poses, images, views) of 7 tilted target views."""
    from sightline.detect.concentric import detect_concentric
    from sightline.synth import random_views, render_target

    poses = random_views(CAM, TARGET, 7, 11, tilt_range_deg=(30, 50), fill=(0.55, 0.7))
    imgs, views = [], []
    for i, pose in enumerate(poses):
        img = render_target(CAM, pose, TARGET, seed=i, **RENDER)
        imgs.append(img)
        views.append(detect_concentric(img, TARGET, sigma=1.5).view(f"target_{i}.png"))
    return poses, imgs, views


@lru_cache(maxsize=1)
def stripe_data():
    """(stripe poses, images, StripeViews) of 4 laser-on views with the stripe through the center."""
    from sightline.detect.stripe import detect_stripe_view
    from sightline.synth.laser import poses_with_stripe_through_center, render_target_stripe

    poses = poses_with_stripe_through_center(CAM, TARGET, NORMAL, OFFSET, 4, 5, depth=(330, 450), tilt_deg=(25, 45))
    imgs, views = [], []
    for i, pose in enumerate(poses):
        img = render_target_stripe(CAM, pose, TARGET, NORMAL, OFFSET, sheet_sigma=0.25, seed=50 + i, **RENDER)
        imgs.append(img)
        views.append(detect_stripe_view(img, TARGET, f"stripe_{i}.png", sigma=1.5))
    return poses, imgs, views
