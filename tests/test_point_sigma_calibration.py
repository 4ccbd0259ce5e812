"""Per-point std with the calibration's share (issue 16 item 4): the joint camera–projector covariance carried
to each triangulated point, against finite differences and against re-calibrations with fresh noise."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sightline.calibrate.stereo import calibrate_stereo
from sightline.geometry import Pose, matrix_from_rotvec
from sightline.measure.correspondences import Correspondences
from sightline.measure.triangulate import (POSE_COMPONENTS, calibration_point_covariance, cloud_sigma,
                                           triangulate)
from sightline.models import PosedCamera
from sightline.observations import Observations, View
from sightline.synth.procam import ProcamUnit

SC, SP = 0.1, 0.3                # std of a camera and of a projector corner, px


def _corners(unit, n, seed):
    """Board corners of n random poses in both devices (every corner inside both), exact."""
    rng = np.random.default_rng(seed)
    cam, prj, p2c = unit.camera, unit.projector, unit.projector_from_camera
    W, H = cam.image_size
    PW, PH = unit.projector_size
    P = unit.board.points()
    out = []
    while len(out) < n:
        rv = np.r_[rng.uniform(-0.45, 0.45, 2), rng.uniform(-0.3, 0.3)]
        d = rng.uniform(*unit.distance)
        c = np.array([rng.uniform(-0.06, 0.06) * d, rng.uniform(-0.05, 0.05) * d, d])
        R = matrix_from_rotvec(rv)
        Xc = (P - P.mean(0)) @ R.T + c
        uc, up = cam.project(Xc), prj.project(p2c.apply(Xc))
        if (np.all((uc > 30) & (uc < np.array((W, H)) - 30)) and np.all((up > 20) & (up < np.array((PW, PH)) - 20))):
            out.append((uc, up))
    return out


def _calibrate(unit, corners, rng):
    ids = np.arange(len(unit.board.points()))
    views = [[View(f"p{i}", ids, uc + SC * rng.standard_normal(uc.shape)) for i, (uc, _) in enumerate(corners)],
             [View(f"p{i}", ids, up + SP * rng.standard_normal(up.shape)) for i, (_, up) in enumerate(corners)]]
    obs = [Observations(unit.board, unit.camera.image_size, tuple(views[0])),
           Observations(unit.board, unit.projector_size, tuple(views[1]))]
    std = [{v.name: np.full(len(ids), s) for v in vs} for vs, s in zip(views, (SC, SP))]
    return calibrate_stereo(obs, names=["camera", "projector"], model="opencv5", fix=("k3",), point_std=std)


def _devices(res):
    return (PosedCamera(res.devices[0].model, Pose.identity(), "camera"),
            PosedCamera(res.devices[1].model, res.poses[1].pose, "projector"))


def _corr(pc, pp):
    return Correspondences(np.arange(len(pc)), pp, pc[:, None], np.ones((len(pc), 1), np.int32), 1.0)


POINTS = np.array([[0.0, 0.0, 480.0], [40.0, -30.0, 450.0], [-50.0, 40.0, 520.0], [60.0, 45.0, 560.0]])


@pytest.fixture(scope="module")
def unit_and_corners():
    unit = ProcamUnit()
    return unit, _corners(unit, 6, 1)


def test_calibration_jacobian_matches_finite_differences(unit_and_corners):
    unit, corners = unit_and_corners
    res = _calibrate(unit, corners, np.random.default_rng(0))
    cam, prj = _devices(res)
    corr = _corr(cam.project(POINTS), prj.project(POINTS))
    cloud = triangulate(corr, [cam], projector=prj, table=False)
    names = res.covariance_names
    P = len(names)
    # unit covariance per parameter: J e_j e_jᵀ Jᵀ gives column j of the Jacobian (up to sign) — use it whole
    rng = np.random.default_rng(3)
    A = rng.standard_normal((P, P))
    C = A @ A.T / P
    cov = calibration_point_covariance(cloud, [cam, prj], names, C)
    J = np.empty((len(POINTS), 3, P))
    for j, n in enumerate(names):
        dev, par = n.split(".", 1)
        pc = {"camera": cam, "projector": prj}[dev]
        h = 1e-6 * max(1.0, abs(pc.model.as_dict().get(par, 1.0)))
        X = []
        for s in (1, -1):
            if par.startswith("pose."):
                v = pc.cam_from_world.vector.copy()
                v[POSE_COMPONENTS.index(par[5:])] += s * h
                moved = pc.with_pose(Pose.from_vector(v))
            else:
                moved = pc.with_model(pc.model.replace(**{par: pc.model.as_dict()[par] + s * h}))
            c2, p2 = (moved, prj) if dev == "camera" else (cam, moved)
            X.append(triangulate(corr, [c2], projector=p2, table=False).points)
        J[:, :, j] = (X[0] - X[1]) / (2 * h)
    assert np.allclose(cov, J @ C @ np.swapaxes(J, 1, 2), rtol=1e-5, atol=1e-12)
    assert {n.split(".")[0] for n in names} == {"camera", "projector"}


def test_point_sigma_with_calibration_matches_recalibrations(unit_and_corners):
    unit, corners = unit_and_corners
    truth = (PosedCamera(unit.camera, Pose.identity(), "camera"),
             PosedCamera(unit.projector, unit.projector_from_camera, "projector"))
    pc, pp = truth[0].project(POINTS), truth[1].project(POINTS)
    pixel = 0.2                                                       # the scan's camera pixel noise
    first = _calibrate(unit, corners, np.random.default_rng(100))
    cam, prj = _devices(first)
    cloud = triangulate(_corr(pc, pp), [cam], projector=prj, table=False)
    cal = (first.covariance_names, first.covariance)
    sig, _ = cloud_sigma(cloud, [cam], pixel, projector=prj, calibration=cal)
    sig_pix, _ = cloud_sigma(cloud, [cam], pixel, projector=prj)
    T = 60
    rng = np.random.default_rng(7)
    X = []
    for k in range(T):
        c, p = _devices(_calibrate(unit, corners, np.random.default_rng(1000 + k)))
        X.append(triangulate(_corr(pc + pixel * rng.standard_normal(pc.shape), pp), [c], projector=p,
                             table=False).points)
    X = np.array(X)
    mc = np.sqrt(((X - X.mean(0)) ** 2).sum(-1).mean(0))
    ratio = mc / sig
    print(ratio, mc / sig_pix)
    assert abs(np.sqrt(np.mean(ratio ** 2)) - 1) < 0.15, ratio      # 60 trials: ~9 % sampling error per point
    assert np.all(np.abs(ratio - 1) < 0.25), ratio
    assert np.all(mc / sig_pix > 1.5)                                  # pixel noise alone is far too small here


def test_stereo_file_keeps_the_covariance(unit_and_corners, tmp_path):
    from sightline.io.rig_file import read_scan_covariance, read_scan_rig
    from sightline.io.stereo_file import read_stereo, write_stereo
    from sightline.errors import FileFormatError

    unit, corners = unit_and_corners
    res = _calibrate(unit, corners, np.random.default_rng(0))
    path = write_stereo(tmp_path / "procam.json", res.to_dict())
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    sf = read_stereo(path)
    assert sf.covariance_names == res.covariance_names
    assert np.allclose(sf.covariance, res.covariance, rtol=1e-12, atol=0)
    names, cov = read_scan_covariance(path)
    _, cams, proj = read_scan_rig(path)
    assert proj.name == "projector" and all(n.split(".")[0] in (cams[0].name, proj.name) for n in names)
    doc = json.loads(text)
    del doc["covariance"]                                             # an older file: no covariance, still read
    (tmp_path / "old.json").write_text(json.dumps(doc))
    assert read_scan_covariance(tmp_path / "old.json") is None and read_stereo(tmp_path / "old.json").covariance is None
    doc["covariance"] = {"names": ["camera.fx"], "matrix": [[1.0, 2.0]]}
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(FileFormatError):
        read_stereo(tmp_path / "bad.json")
