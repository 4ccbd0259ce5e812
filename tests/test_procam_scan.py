"""One camera + projector scanning (issue 18 item 4): the real procam-graycode board scans as a plane; bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sightline.geometry import Pose
from sightline.measure.correspondences import cell_centroids
from sightline.measure.triangulate import column_surface_points, fit_plane, procam_cloud
from sightline.models import CameraModel, PosedCamera

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "procam-graycode"
PROJ = (1024, 768)


def _run(argv, capsys):
    from sightline.cli import main

    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def _unit():
    cam = PosedCamera(CameraModel.create("opencv5", (320, 240), fx=400, fy=400, cx=160, cy=120, k1=-0.1), Pose.identity(),
                      "camera")
    R = Pose.from_rvec([0.0, -0.25, 0.0], [0, 0, 0]).R
    proj_pose = Pose(R, -R @ np.array([120.0, 5.0, 0.0]))          # projector 120 mm to the right
    proj = PosedCamera(CameraModel.create("opencv5", (256, 192), fx=300, fy=300, cx=128, cy=150, k1=0.05), proj_pose,
                       "projector")
    return cam, proj


def _plane_maps(cam, proj, z=500.0):
    """Exact projector maps of a fronto-parallel plane at depth z."""
    ys, xs = np.mgrid[0:240, 0:320].astype(float)
    pix = np.stack([xs.ravel(), ys.ravel()], 1)
    d = cam.model.unproject(pix)
    X = d / d[:, 2:] * z
    q = proj.project(X)
    ok = (q[:, 0] >= 0) & (q[:, 0] <= 255) & (q[:, 1] >= 0) & (q[:, 1] <= 191)
    u = np.where(ok, q[:, 0], np.nan).reshape(240, 320)
    v = np.where(ok, q[:, 1], np.nan).reshape(240, 320)
    return u, v, X


def test_column_surface_and_two_ray_points_lie_on_the_plane():
    cam, proj = _unit()
    u, v, X = _plane_maps(cam, proj)
    ok = np.isfinite(u).ravel()
    ys, xs = np.nonzero(np.isfinite(u))
    P = column_surface_points(cam, proj, np.stack([xs, ys], 1).astype(float), u[ys, xs])
    assert np.isfinite(P).all() and np.abs(P - X[ok]).max() < 1e-6           # exact, distortion included
    cloud, corr = procam_cloud((u, v), cam, proj)                         # sub-pixel maps: related regions
    assert len(cloud) > 1000 and np.abs(cloud.points[:, 2] - 500).max() < 0.05
    cu, cv = np.floor(u + 0.5), np.floor(v + 0.5)                         # integer codes: centroids
    cloud_i, corr_i = procam_cloud((cu, cv), cam, proj)
    assert len(cloud_i) == len(corr_i) and corr_i.pixels.shape[1] == 1
    # depth per projector px here z²/(f_p b) = 6.9 mm; a 1–2 camera px patch's centroid is off by ≲ 0.3 projector px
    dz = cloud_i.points[:, 2] - 500
    assert np.sqrt(np.mean(dz ** 2)) < 2.0 and abs(np.mean(dz)) < 0.2             # measured 1.12 and small
    cc = cell_centroids(cu, cv, (256, 192))
    assert np.all(cc.counts >= 1) and cc.proj.min() >= 0
    n, off, dist, rms = fit_plane(cloud_i.points)
    assert abs(abs(n[2]) - 1) < 1e-3 and rms < 2.0


@pytest.mark.skipif(not DATA.exists(), reason="procam-graycode data not present")
def test_real_pose_scans_as_a_plane(tmp_path, capsys, procam_captures, procam_calibration):
    from sightline.calibrate.procam import _board_region
    from sightline.io.ply import read_ply
    from sightline.io.stereo_file import write_stereo

    caps = procam_captures                                # the five captures decoded, as decode_capture gives them
    res = procam_calibration[0]                           # calibrate_procam(caps, Checkerboard(9, 7, 75.0), PROJ)
    path = write_stereo(tmp_path / "procam.json", res.to_dict())
    rc, out, err = _run(["scan", path, DATA / "capture_0", "--min-cameras", "1", "-o", tmp_path / "s.ply", "--json"],
                        capsys)
    assert rc == 0, err
    s = json.loads(out)
    assert s["mode"] == "two-ray" and s["points"] > 100000
    assert 0.1 < s["pixel_sigma"] < 1.0                  # measured 0.36 px (robust, from the two-ray gaps of the whole scan)
    assert b"property double sigma" in (tmp_path / "s.ply").read_bytes()[:1000]
    ply = read_ply(tmp_path / "s.ply")
    pts = ply[0] if isinstance(ply, tuple) else ply.points
    # the points seen inside the board's corner outline: a plane, where the calibration put the board
    cam = PosedCamera(res.stereo.devices[0].model, Pose.identity(), "camera")
    region = _board_region(caps[0][1].column.shape, res.observations.camera.views[0].pixels)
    px = np.rint(cam.project(np.asarray(pts, float))).astype(int)
    inside = region[px[:, 1].clip(0, 1023), px[:, 0].clip(0, 1279)]
    pts = np.asarray(pts, float)[inside]
    nrm, off, dist, rms = fit_plane(pts)
    bp = res.stereo.board_poses[0]
    assert rms < 1.5                                      # measured 1.04 (75 per square; 0.5–1.0 over the 5 poses)
    assert abs(np.mean((pts - bp.t) @ bp.R[:, 2])) < 0.5      # measured 0.008
    assert np.degrees(np.arccos(abs(nrm @ bp.R[:, 2]))) < 1.0
    rc, out, err = _run(["scan", path, DATA / "capture_0", "-o", tmp_path / "x.ply"], capsys)
    assert rc == 2 and "--min-cameras 1" in err
    # column-only: the decoded column's quantisation and the file's covariance (docs/uncertainty.md)
    rc, out, err = _run(["scan", path, DATA / "capture_0", "--min-cameras", "1", "--columns-only", "-o",
                         tmp_path / "c.ply", "--json"], capsys)
    assert rc == 0, err
    c = json.loads(out)
    assert c["mode"] == "column-surface" and c["sigma_includes"] == ["pixel", "calibration"]
    assert c["column_sigma"]["how"] == "quantisation" and np.isclose(c["column_sigma"]["median"], 12 ** -0.5)
    # measured 28.9 (calibration 18.5): the nearly vertical baseline triangulates columns poorly
    assert 10 < c["median_sigma_calibration_um"] / 1000 < c["median_sigma_um"] / 1000 < 60
    from sightline.io.ply import read_ply_vertices

    v = read_ply_vertices(tmp_path / "c.ply")
    assert len(v["sigma"]) == c["points"] and np.all(v["sigma_pixel"] <= v["sigma"])


def test_scan_one_camera_bad_input(tmp_path, capsys):
    from sightline.io.rig_file import write_rig

    cam, _ = _unit()
    write_rig(tmp_path / "rig.json", [cam])
    (tmp_path / "cap").mkdir()
    rc, out, err = _run(["scan", tmp_path / "rig.json", tmp_path / "cap", "--min-cameras", "1", "-o",
                         tmp_path / "x.ply"], capsys)
    assert rc == 2 and "no projector" in err.strip().splitlines()[-1]
