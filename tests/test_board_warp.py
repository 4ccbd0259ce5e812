"""The board warp (mrcal's two-parameter parabolic ``calobject_warp``), solved jointly with the intrinsics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sightline.calibrate.camera import _camera_problem, calibrate_camera, initial_model
from sightline.cli import main
from sightline.io import write_observations
from sightline.models import CameraModel
from sightline.observations import Observations, View
from sightline.synth.views import random_views
from sightline.targets.planar import Checkerboard

TARGET = Checkerboard(10, 7, 30.0)
CAMERA = CameraModel.create("opencv5", (1280, 960), fx=1000.0, fy=1002.0, cx=645.0, cy=478.0, k1=-0.2, k2=0.08)
WARP = np.array([1.2, -0.8])          # mm at the middle of a 270 × 180 mm corner grid


def warped_observations(warp, seed=2, n=20, noise=0.3):
    rng = np.random.default_rng(seed + 100)
    views = []
    for i, (rv, tv) in enumerate(random_views(CAMERA, TARGET, n, seed=seed)):
        uv = CAMERA.project(TARGET.warped_points(warp), rv, tv)
        views.append(View(f"v{i:02d}.png", TARGET.ids, uv + rng.normal(0, noise, uv.shape)))
    return Observations(TARGET, CAMERA.image_size, tuple(views))


def test_warp_basis_is_mrcals_parabola():
    b = TARGET.warp_basis()
    r, c = np.divmod(TARGET.ids, TARGET.cols)
    xr, yr = c / (TARGET.cols - 1), r / (TARGET.rows - 1)
    assert np.allclose(b, np.stack([4 * xr * (1 - xr), 4 * yr * (1 - yr)], -1), atol=1e-15)
    P = TARGET.warped_points(WARP)
    assert np.allclose(P[:, :2], TARGET.points()[:, :2]) and P[0, 2] == 0
    assert np.allclose(P[:, 2], b @ WARP)


def test_warp_jacobian_matches_finite_differences():
    obs = warped_observations(WARP, n=4)
    cam, rv, tv = initial_model(obs, "opencv5")
    vidx, pts, px = obs.stacked()
    prob = _camera_problem(cam, pts, px, vidx, rv, tv, TARGET.warp_basis(np.concatenate([v.ids for v in obs.views])))
    vals = {b.name: b.value for b in prob.blocks.values()}
    vals["warp"] = np.array([0.3, -0.2])
    _, J = prob.residuals(vals)
    for k in range(2):
        h = np.zeros(2)
        h[k] = 1e-6
        rp, _ = prob.residuals(dict(vals, warp=vals["warp"] + h))
        rm, _ = prob.residuals(dict(vals, warp=vals["warp"] - h))
        assert np.allclose(J["warp"][:, k], (rp - rm) / 2e-6, atol=1e-6)


def test_warp_recovered_and_intrinsics_unbiased_only_with_it():
    obs = warped_observations(WARP)
    flat = calibrate_camera(obs, "opencv5")
    warped = calibrate_camera(obs, "opencv5", board_warp=True)
    assert flat.board_warp is None and "board_warp" not in flat.summary()
    names = ("fx", "fy", "cx", "cy", "k1", "k2")
    z_flat = np.array([(flat.model.get(k) - CAMERA.get(k)) / flat.std[k] for k in names])
    z_warp = np.array([(warped.model.get(k) - CAMERA.get(k)) / warped.std[k] for k in names])
    assert np.max(np.abs(z_flat)) > 4              # a warped board biases the flat-board calibration
    assert np.max(np.abs(z_warp)) < 3              # ... and solving the warp removes the bias
    assert np.all(np.abs(warped.board_warp - WARP) <= 3 * warped.board_warp_std)
    assert np.all(warped.board_warp_std > 0) and warped.rms < flat.rms
    assert warped.covariance.shape == flat.covariance.shape
    s = warped.summary()["board_warp"]
    assert s["x"] == pytest.approx(warped.board_warp[0]) and s["std"]["y"] == pytest.approx(warped.board_warp_std[1])


def test_flat_board_gives_zero_warp_within_3_sigma():
    cal = calibrate_camera(warped_observations(np.zeros(2), seed=5), "opencv5", board_warp=True)
    assert np.all(np.abs(cal.board_warp) <= 3 * cal.board_warp_std)


def test_cli_board_warp_writes_the_camera_file_key(tmp_path, capsys):
    obs_path = tmp_path / "obs.json"
    write_observations(obs_path, warped_observations(WARP, n=12))
    out = tmp_path / "cam.json"
    assert main(["calibrate", str(obs_path), "--board-warp", "-o", str(out)]) == 0
    assert "board warp x =" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert set(doc["board_warp"]) == {"x", "y", "std"}
    assert abs(doc["board_warp"]["x"] - WARP[0]) <= 3 * doc["board_warp"]["std"]["x"]
    assert main(["calibrate", str(obs_path), "-o", str(tmp_path / "flat.json")]) == 0
    assert "board_warp" not in json.loads((tmp_path / "flat.json").read_text())
