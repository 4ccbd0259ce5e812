"""mrcal's two-parameter parabolic board warp, solved jointly with the camera (``board_warp=True``)."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.calibrate.camera import board_warp_basis
from sightline.observations import Observations, View
from sightline.synth import default_camera, default_target
from sightline.synth.views import random_views

NAMES = ("fx", "fy", "cx", "cy", "k1", "k2")


def warped_observations(cam, target, warp, n_views=12, noise=0.1, seed=3):
    rng = np.random.default_rng(seed)
    ids = np.asarray(target.ids, int)
    P = target.points(ids).copy()
    P[:, 2] += board_warp_basis(target, ids) @ np.asarray(warp, float)
    views = []
    for i, (r, t) in enumerate(random_views(cam, target, n_views, seed=seed)):
        uv = cam.project(P, r, t)
        views.append(View(f"v{i}", ids, uv + rng.normal(0, noise, uv.shape)))
    return Observations(target, cam.image_size, tuple(views))


def test_basis_is_mrcal_s_parabola():
    t = default_target()                                   # 9 x 6 corners
    b = board_warp_basis(t, t.ids)
    cols = np.asarray(t.ids) % t.cols
    rows = np.asarray(t.ids) // t.cols
    np.testing.assert_allclose(b[:, 0], 4 * cols / (t.cols - 1) * (1 - cols / (t.cols - 1)))
    np.testing.assert_allclose(b[:, 1], 4 * rows / (t.rows - 1) * (1 - rows / (t.rows - 1)))


@pytest.mark.parametrize("warp", [(0.0, 0.0), (1.5, -0.8)])
def test_board_warp_is_recovered_within_3_sigma(warp):
    cam, target = default_camera(), default_target()
    obs = warped_observations(cam, target, warp)
    cal = calibrate_camera(obs, "opencv5", fix=["k3"], board_warp=True)
    z = (cal.board_warp - np.asarray(warp)) / cal.board_warp_std
    print(f"warp {warp}: solved {cal.board_warp.round(4).tolist()} +- {cal.board_warp_std.round(4).tolist()} mm, "
          f"z {z.round(2).tolist()}, rms {cal.rms:.4f}")
    assert np.all(np.abs(z) < 3) and np.all(cal.board_warp_std > 0)
    for n in NAMES:
        assert abs(cal.model.get(n) - cam.get(n)) < 3 * cal.std[n], n
    assert cal.covariance_names == tuple(n for n in cal.model.param_names if n not in cal.fixed)
    flat = calibrate_camera(obs, "opencv5", fix=["k3"])
    if warp != (0.0, 0.0):                                 # ignoring the warp biases the camera
        assert flat.rms > 1.2 * cal.rms
        assert max(abs(flat.model.get(n) - cam.get(n)) / cal.std[n] for n in NAMES) > 3
    else:                                                  # off by default: the flat fit is the same camera
        assert flat.board_warp is None
        assert all(abs(flat.model.get(n) - cal.model.get(n)) < cal.std[n] for n in NAMES)
