"""Rig scans with the projector's ray after ``calibrate-projector`` (issue 16 item 4): the projector's solve
covariance and its coupling to the rig's covariance (central differences of the whole projector solve), against
re-calibrations of the rig and the projector with fresh noise; the file and the scan carry it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sightline.calibrate.projector import calibrate_projector, projector_covariance
from sightline.errors import SightlineError
from sightline.measure.correspondences import Correspondences
from sightline.measure.triangulate import calibration_point_covariance, triangulate
from sightline.models import CameraModel, PosedCamera

from test_point_sigma_rig import _look_at

PSIZE = (800, 600)
SCAN = 0.2                       # std of a camera correspondence of the projector's calibration scan, px


def projector_scene(scene, n: int = 300, seed: int = 3):
    """A projector beside the rig's cameras and n scan points around the grid: (projector, points' pixels, coords)."""
    pm = CameraModel.create("opencv5", PSIZE, fx=1100, fy=1100, cx=400, cy=330, k1=0.03, k2=0.0, p1=0.0, p2=0.0,
                            k3=0.0)
    proj = PosedCamera(pm, _look_at((90.0, -60.0, -650.0)), "projector")
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-70, 70, n), rng.uniform(-70, 70, n), rng.uniform(-80, 40, n)]
    return proj, np.stack([c.project(X) for c in scene["cameras"]], 1), proj.project(X)


def _corr(pixels, proj):
    M, K = pixels.shape[:2]
    return Correspondences(np.arange(M), proj, pixels, np.ones((M, K), np.int32), 1.0)


def test_projector_covariance_matches_recalibrations(rig_recalibrations):
    # rig_scene(n_cameras=2, n_views=5), calibrate_once(scene, rng(100)) and 40 calibrate_once(scene,
    # rng(1000 + k), covariance=False) (conftest.py; test_point_sigma_rig.py's Monte Carlo shares them)
    scene, first, again = rig_recalibrations
    proj, px, q = projector_scene(scene)
    cams = list(first.cameras)
    noisy = px + SCAN * np.random.default_rng(200).standard_normal(px.shape)

    def points_of(cs, nz=noisy):
        return triangulate(_corr(nz, q), cs, table=False).points

    pc = calibrate_projector(points_of(cams), q, PSIZE)
    names, C = projector_covariance(cams, first.covariance, points_of, q, pc, PSIZE)
    P = len(first.covariance[0])
    assert names[:P] == tuple(first.covariance[0]) and all(n.startswith("projector.") for n in names[P:])
    assert np.allclose(C[:P, :P], first.covariance[1]) and np.all(np.linalg.eigvalsh(C) > -1e-9 * C.max())
    qt = proj.project(scene["points"])
    cl = triangulate(_corr(scene["pixels"], qt), cams, projector=pc.projector, table=False)
    sig = np.sqrt(np.trace(calibration_point_covariance(cl, cams + [pc.projector], names, C), axis1=1, axis2=2))
    T = 40
    Xs = []
    for k in range(T):
        r = again[k]
        nz = px + SCAN * np.random.default_rng(5000 + k).standard_normal(px.shape)
        p = calibrate_projector(points_of(r, nz), q, PSIZE).projector
        Xs.append(triangulate(_corr(scene["pixels"], qt), r, projector=p, table=False).points)
    Xs = np.array(Xs)
    mc = np.sqrt(((Xs - Xs.mean(0)) ** 2).sum(-1).mean(0))
    ratio = mc / sig
    print(ratio)
    assert abs(np.sqrt(np.mean(ratio ** 2)) - 1) < 0.15, ratio        # 40 trials: ~11 % sampling error per point
    assert np.all(np.abs(ratio - 1) < 0.3), ratio
    with pytest.raises(SightlineError):
        projector_covariance(cams, (names[:2], np.eye(3)), points_of, q, pc, PSIZE)
    with pytest.raises(SightlineError):
        projector_covariance(cams, first.covariance, lambda cs: points_of(cs)[:-1], q, pc, PSIZE)


def test_calibrate_projector_writes_the_covariance_and_scan_uses_it(tmp_path, capsys):
    from sightline.cli import main
    from sightline.io.rig_file import read_scan_covariance

    out = tmp_path / "sf"
    assert main(["synth", "fringe", "--out", str(out), "--camera-size", "200x160", "--projector", "400x256",
                 "--scene", "step"]) == 0
    rig = json.loads((out / "rig.json").read_text())
    cams = [c["name"] for c in rig["cameras"]]
    # a made-up diagonal rig covariance of two cameras, an intrinsic and a pose parameter (each name costs the
    # projector covariance two projector solves; test_projector_covariance_matches_recalibrations checks its figures)
    names = [f"{cams[0]}.fx", f"{cams[1]}.pose.rx"]
    std = np.array([0.5, 2e-4])
    rig["covariance"] = {"names": names, "matrix": np.diag(std ** 2).tolist()}
    (tmp_path / "rig.json").write_text(json.dumps(rig))
    capsys.readouterr()
    assert main(["calibrate-projector", str(tmp_path / "rig.json"), str(out / "capture"), "-o",
                 str(tmp_path / "p.json"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["calibration_covariance"] is True
    cn, cm = read_scan_covariance(tmp_path / "p.json")
    assert list(cn[:len(names)]) == names and any(n.startswith("projector.pose.") for n in cn)
    assert main(["scan", str(tmp_path / "p.json"), str(out / "capture"), "-o", str(tmp_path / "c.ply"),
                 "--with-projector", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["sigma_includes"] == ["pixel", "calibration"], s
    # without a covariance in the rig: none in the projector's file, the scan's pixel share only
    assert main(["calibrate-projector", str(out / "rig.json"), str(out / "capture"), "-o",
                 str(tmp_path / "p0.json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["calibration_covariance"] is False
    assert read_scan_covariance(tmp_path / "p0.json") is None
    rig["covariance"] = {"names": ["nocam.fx"], "matrix": [[1.0]]}       # names no camera of the rig: said, none
    (tmp_path / "bad.json").write_text(json.dumps(rig))
    assert main(["calibrate-projector", str(tmp_path / "bad.json"), str(out / "capture"), "-o",
                 str(tmp_path / "p1.json"), "--json"]) == 0
    o = capsys.readouterr()
    assert json.loads(o.out)["calibration_covariance"] is False and "gets none" in o.err
    assert read_scan_covariance(tmp_path / "p1.json") is None
