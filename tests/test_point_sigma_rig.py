"""Per-point std of multi-camera rig scans with the calibration's share (issue 16 item 4): each camera's
intrinsics covariance (its camera file) and its world pose solved with those intrinsics held
(``calibrate-rig``), carried to the triangulated points; the pose's gain on the intrinsics against finite
differences, and the sigma against re-calibrations with fresh noise (feature-level: exact projections + noise).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from sightline.calibrate.camera import calibrate_camera
from sightline.calibrate.rig import calibrate_rig, world_pose, world_pose_covariance
from sightline.errors import FileFormatError, SightlineError
from sightline.geometry import Pose
from sightline.io.rig_file import read_rig, read_scan_covariance, write_rig
from sightline.measure.correspondences import Correspondences
from sightline.measure.triangulate import calibration_point_covariance, cloud_sigma, triangulate
from sightline.models import CameraModel, PosedCamera
from sightline.observations import Observations, View
from sightline.synth.views import random_views
from sightline.targets import parse_target

SIGMA_CAL = 0.2                  # std of a board corner in the intrinsic calibrations, px
SIGMA_WORLD = 0.2                # std of a dot center in the simultaneous world view, px


def _look_at(center, at=(0.0, 0.0, 0.0), up=(0.0, -1.0, 0.0)) -> Pose:
    """``cam_from_world`` of a camera at ``center`` looking at ``at`` (world y up in the image)."""
    c = np.asarray(center, float)
    z = np.asarray(at, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up, float), z)
    x /= np.linalg.norm(x)
    return Pose.from_center(np.array([x, np.cross(z, x), z]), c)


def rig_scene(n_cameras: int = 3, n_views: int = 6, seed: int = 1):
    """A small rig: opencv5 640×480 cameras 600–700 mm from a 7×7 dot grid (the world), spread 350 mm.

    Returns
    -------
    dict : ``cameras`` (true :class:`PosedCamera`), ``board`` (the intrinsics' checkerboard), ``board_views``
        (per camera the exact corner pixels of its calibration views), ``grid`` (dot grid), ``grid_pixels``
        (per camera the exact dot pixels of the world view), ``points`` (world test points) and ``pixels``
        ((M, K, 2) their exact pixels).
    """
    xs = np.linspace(-175.0, 175.0, n_cameras)
    cams = []
    for i, x in enumerate(xs):
        m = CameraModel.create("opencv5", (640, 480), fx=820.0 + 15 * i, fy=822.0 + 15 * i, cx=322.0 - 3 * i,
                               cy=238.0 + 2 * i, k1=-0.12 + 0.02 * i, k2=0.08, p1=4e-4, p2=-3e-4, k3=0.0)
        cams.append(PosedCamera(m, _look_at((x, 40.0 * (i % 2), -620.0 - 30 * i)), f"cam{i + 1}"))
    board = parse_target("checkerboard:8x6:20")
    grid = parse_target("dots:7x7:20:8")
    P = board.points()
    board_views = [[c.model.project(P, v.rvec, v.t) for v in random_views(c.model, board, n_views, seed + 10 * i)]
                   for i, c in enumerate(cams)]
    gp = [c.project(grid.points()) for c in cams]
    g = np.linspace(-1.0, 1.0, 3)
    gx, gy = np.meshgrid(g, g)
    X = np.c_[50 * gx.ravel(), 50 * gy.ravel(), 40 * gx.ravel() - 30 * gy.ravel() - 20]
    return {"cameras": cams, "board": board, "board_views": board_views, "grid": grid, "grid_pixels": gp,
            "points": X, "pixels": np.stack([c.project(X) for c in cams], 1)}


def calibrate_once(scene, rng, covariance: bool = True):
    """Re-calibrate every camera's intrinsics (opencv5, k3 fixed) and re-solve the rig, with fresh noise.

    Returns
    -------
    :class:`sightline.calibrate.rig.RigCalibration` (with the joint covariance when ``covariance``).
    """
    board, grid = scene["board"], scene["grid"]
    ids = np.arange(len(board.points()))
    models, covs, views = [], [], []
    for cam, bv, gp in zip(scene["cameras"], scene["board_views"], scene["grid_pixels"]):
        obs = Observations(board, cam.model.image_size,
                           tuple(View(f"v{k}", ids, u + SIGMA_CAL * rng.standard_normal(u.shape))
                                 for k, u in enumerate(bv)))
        res = calibrate_camera(obs, "opencv5", fix=("k3",))
        models.append(res.model)
        covs.append((res.covariance_names, res.covariance))
        views.append(View("world", np.arange(len(gp)), gp + SIGMA_WORLD * rng.standard_normal(gp.shape)))
    return calibrate_rig(models, views, grid, [c.name for c in scene["cameras"]],
                         covariances=covs if covariance else None)


def refine_correspondences(scene, n: int, seed: int = 3):
    """(n, K, 2) exact pixels of n random points around the grid, for ``refine_rig`` (feature level)."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-70, 70, n), rng.uniform(-70, 70, n), rng.uniform(-80, 40, n)]
    return np.stack([c.project(X) for c in scene["cameras"]], 1)


def corr(pixels):
    """Correspondences of the (M, K, 2) camera pixels (every camera sees every point)."""
    M, K = pixels.shape[:2]
    return Correspondences(np.arange(M), np.zeros((M, 2)), pixels, np.ones((M, K), np.int32), 1.0)


def point_sigma_calibration(rig, pixels):
    """The calibration share of each point's std (world units) predicted from ``rig.covariance``."""
    cloud = triangulate(corr(pixels), list(rig.cameras), table=False)
    C = calibration_point_covariance(cloud, list(rig.cameras), *rig.covariance)
    return np.sqrt(np.trace(C, axis1=1, axis2=2)), cloud


@pytest.fixture(scope="module")
def scene():
    return rig_scene(n_cameras=2, n_views=5)


def test_pose_gain_matches_finite_differences(scene):
    rng = np.random.default_rng(0)
    rig = calibrate_once(scene, rng)
    cam = rig.cameras[0]
    model = cam.model
    names = tuple(n.split(".", 1)[1] for n in rig.covariance[0] if n.startswith("cam1.") and ".pose." not in n)
    P = scene["grid"].points()
    # pixels on the estimated camera's own projection (zero residual): there the Gauss-Newton gain is the
    # exact derivative of the solved pose (with noisy pixels it differs by the residuals' second-order term)
    px = model.project(P, cam.cam_from_world.rvec, cam.cam_from_world.t)
    r, t, *_ = world_pose(model, P, px)
    pose = Pose.from_rvec(r, t)
    S = np.diag(np.ones(len(names)))
    _, _, G, cond = world_pose_covariance(model, P, px, pose, (names, S))
    Gfd = np.empty_like(G)
    for j, n in enumerate(names):
        h = 1e-5 * max(1.0, abs(model.get(n)))
        out = []
        for s in (1, -1):
            m = model.replace(**{n: model.get(n) + s * h})
            rr, tt, *_ = world_pose(m, P, px)
            out.append(Pose.from_rvec(rr, tt).vector)
        Gfd[:, j] = (out[0] - out[1]) / (2 * h)
    np.testing.assert_allclose(G, Gfd, rtol=1e-4, atol=1e-6 * np.abs(G).max())
    noisy = px + SIGMA_WORLD * rng.standard_normal(px.shape)
    _, C, G2, cond = world_pose_covariance(model, P, noisy, Pose.from_rvec(*world_pose(model, P, noisy)[:2]),
                                           (names, S))
    assert np.all(np.linalg.eigvalsh(cond) > 0) and np.all(np.linalg.eigvalsh(C) > -1e-12)
    np.testing.assert_allclose(C[len(names):, :len(names)], G2 @ S)


def test_rig_sigma_matches_monte_carlo(rig_recalibrations):
    # calibrate_once(scene, rng(100)) and 40 calibrate_once(scene, rng(1000 + k), covariance=False) (conftest.py)
    scene, rig, again = rig_recalibrations
    names, C = rig.covariance
    assert len(names) == len(C) and np.allclose(C, C.T)
    pred, cloud = point_sigma_calibration(rig, scene["pixels"])
    X = np.array([triangulate(corr(scene["pixels"]), cams, table=False).points for cams in again])
    mc = np.sqrt(((X - X.mean(0)) ** 2).sum(-1).mean(0))
    ratio = mc / pred
    assert 0.85 < np.sqrt(np.mean(mc ** 2) / np.mean(pred ** 2)) < 1.15, ratio
    assert np.all((ratio > 0.75) & (ratio < 1.25)), ratio
    # without the pose's coupling to its own intrinsics (the marginal blocks alone) far too large: the pose
    # solve on the world view undoes most of an intrinsic error near the grid
    pose = np.array([".pose." in n for n in names])
    s_unc = np.sqrt(np.trace(calibration_point_covariance(cloud, list(rig.cameras), names,
                                                          np.where(pose[:, None] != pose[None], 0.0, C)),
                             axis1=1, axis2=2))
    assert np.all(s_unc > 5 * mc)


def test_rig_file_round_trip_and_scan_sigma(scene, tmp_path):
    rig = calibrate_once(scene, np.random.default_rng(5))
    p = write_rig(tmp_path / "rig.json", rig)
    doc = json.loads(p.read_text())
    assert "NaN" not in p.read_text() and len(doc["covariance"]["names"]) == len(rig.covariance[0])
    names, C = read_scan_covariance(p)
    assert names == rig.covariance[0] and np.array_equal(C, rig.covariance[1])
    cams = read_rig(p)
    cloud = triangulate(corr(scene["pixels"]), cams, table=False)
    s_file = cloud_sigma(cloud, cams, 0.0, calibration=(names, C))[0]
    s_lib = point_sigma_calibration(rig, scene["pixels"])[0]
    np.testing.assert_allclose(s_file, s_lib, rtol=1e-6)
    # an older rig file (no covariance) reads as before; a malformed one is a named error
    del doc["covariance"]
    (tmp_path / "old.json").write_text(json.dumps(doc))
    assert read_scan_covariance(tmp_path / "old.json") is None
    doc["covariance"] = {"names": ["cam1.fx"], "matrix": [[1.0, 2.0]]}
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(FileFormatError):
        read_scan_covariance(tmp_path / "bad.json")


def test_rig_covariance_bad_input(scene):
    board_cams = [c.model for c in scene["cameras"]]
    views = [View("world", np.arange(len(g)), g) for g in scene["grid_pixels"]]
    with pytest.raises(SightlineError):
        calibrate_rig(board_cams, views, scene["grid"], covariances=[(("nope",), [[1.0]])] * len(views))
    with pytest.raises(SightlineError):
        calibrate_rig(board_cams, views, scene["grid"], covariances=[(("fx",), [[np.nan]])] * len(views))
    with pytest.raises(SightlineError):
        calibrate_rig(board_cams, views, scene["grid"], covariances=[None])
    assert calibrate_rig(board_cams, views, scene["grid"], covariances=[None] * len(views)).covariance is None


def test_cli_scan_of_a_rig_file_with_covariance(tmp_path, capsys):
    from sightline.cli import main
    from sightline.io.ply import read_ply_vertices

    out = tmp_path / "sf"
    assert main(["synth", "fringe", "--out", str(out), "--camera-size", "120x100", "--projector", "256x160",
                 "--scene", "step"]) == 0
    doc = json.loads((out / "rig.json").read_text())
    comps = ("fx", "cx", "pose.rx", "pose.ry", "pose.rz", "pose.tx", "pose.ty", "pose.tz")
    names = [f"{c['name']}.{p}" for c in doc["cameras"] for p in comps]
    C = np.diag(np.tile([0.5, 0.3, 1e-6, 1e-6, 1e-6, 0.01, 0.01, 0.01], len(doc["cameras"])))
    doc["covariance"] = {"names": names, "matrix": C.tolist()}
    (tmp_path / "rig.json").write_text(json.dumps(doc))
    capsys.readouterr()
    ply = tmp_path / "c.ply"
    assert main(["scan", str(tmp_path / "rig.json"), str(out / "capture"), "-o", str(ply), "--pixel-sigma", "0.1",
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["sigma_includes"] == ["pixel", "calibration"] and s["median_sigma_calibration_um"] > 0
    V = read_ply_vertices(ply)
    sig, pix = V["sigma"], V["sigma_pixel"]
    assert np.all(sig > pix) and 1000 * np.median(sig) == pytest.approx(s["median_sigma_um"])
    # refine-rig carries the covariance through its re-solve; the refined rig's scan has the calibration share
    assert main(["refine-rig", str(tmp_path / "rig.json"), str(out / "capture"), "-o", str(tmp_path / "r.json"),
                 "--max-points", "200", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["calibration_covariance"]
    rn, rC = read_scan_covariance(tmp_path / "r.json")
    assert set(rn) == set(names) and np.all(np.linalg.eigvalsh(rC) > -1e-12)
    # the gauge camera (the first) is held at the input's pose: its block is the input's
    g = [n for n in names if n.startswith(doc["cameras"][0]["name"] + ".")]
    ir, ii = [rn.index(n) for n in g], [names.index(n) for n in g]
    np.testing.assert_allclose(rC[np.ix_(ir, ir)], C[np.ix_(ii, ii)], rtol=1e-6, atol=1e-15)
    moved = [rn.index(n) for n in names if n.startswith(doc["cameras"][1]["name"] + ".pose.")]
    assert np.all(np.diag(rC)[moved] != C.diagonal()[[names.index(rn[i]) for i in moved]])
    assert main(["scan", str(tmp_path / "r.json"), str(out / "capture"), "-o", str(tmp_path / "r.ply"),
                 "--pixel-sigma", "0.1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sigma_includes"] == ["pixel", "calibration"]
    # the old file (no covariance): the pixel share, as before
    assert main(["scan", str(out / "rig.json"), str(out / "capture"), "-o", str(tmp_path / "o.ply"),
                 "--pixel-sigma", "0.1", "--json"]) == 0
    s0 = json.loads(capsys.readouterr().out)
    assert s0["sigma_includes"] == ["pixel"] and "median_sigma_calibration_um" not in s0
    np.testing.assert_allclose(read_ply_vertices(tmp_path / "o.ply")["sigma"], pix)
