"""calibrate_stereo: simulation against truth (z-scores), the OpenCV stereo pair against cv2.stereoCalibrate,
view matching, weights, exports."""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np
import pytest

from sightline.calibrate.stereo import ViewMatchError, calibrate_stereo, match_views
from sightline.errors import SightlineError
from sightline.geometry import Pose, matrix_from_rotvec
from sightline.models import CameraModel
from sightline.observations import Observations, View
from sightline.targets import Checkerboard

SIZE = (1280, 960)
CAM_A = CameraModel.create("opencv5", SIZE, fx=900.0, fy=905.0, cx=645.0, cy=478.0, k1=-0.25, k2=0.08,
                           p1=1e-3, p2=-5e-4)
CAM_B = CameraModel.create("opencv5", SIZE, fx=1100.0, fy=1098.0, cx=630.0, cy=490.0, k1=-0.15, k2=0.05,
                           p1=-4e-4, p2=6e-4)
B_FROM_A = Pose.from_rvec([0.02, 0.22, 0.01], [-150.0, 3.0, 20.0])
BOARD = Checkerboard(9, 6, 30.0)
DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"


def simulate(seed, n_views=14, noise=0.2, weights=False):
    """Two cameras, a board in random poses (each view kept for a camera when the whole board is inside
    its image); B's points get per-point std in [0.5, 2] × noise when ``weights``."""
    rng = np.random.default_rng(seed)
    P = BOARD.points()
    centre = P.mean(0)
    views = {0: [], 1: []}
    stds = ({}, {})
    poses = []
    k = 0
    while len(poses) < n_views:
        rv = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.4, 0.4)]
        d = rng.uniform(500, 800)
        c = np.array([rng.uniform(-0.1, 0.1) * d, rng.uniform(-0.1, 0.1) * d, d])
        pose = Pose.from_rvec(rv, c - matrix_from_rotvec(rv) @ centre)
        seen = []
        for i, (cam, dev_from_a) in enumerate(((CAM_A, Pose.identity()), (CAM_B, B_FROM_A))):
            uv = cam.project((dev_from_a @ pose).apply(P))
            if np.all(np.isfinite(uv)) and np.all((uv > 5) & (uv < np.array(SIZE) - 6)):
                seen.append((i, uv))
        if len(seen) == 2 or (len(seen) == 1 and k % 4 == 0):   # a few views seen by one camera only
            name = f"view_{len(poses):02d}.png"
            for i, uv in seen:
                s = rng.uniform(0.5, 2.0, len(P)) * noise if (weights and i == 1) else np.full(len(P), noise)
                views[i].append(View(name, np.arange(len(P)), uv + s[:, None] * rng.standard_normal(uv.shape)))
                stds[i][name] = s
            poses.append(pose)
        k += 1
    obs = [Observations(BOARD, SIZE, tuple(views[i])) for i in (0, 1)]
    return obs, stds


def z_scores(res):
    z = []
    for dev, truth in zip(res.devices, (CAM_A, CAM_B)):
        for p in truth.param_names:
            if dev.std[p] > 0:
                z.append((dev.model.get(p) - truth.get(p)) / dev.std[p])
    p = res.poses[1]
    z += list((p.pose.vector - B_FROM_A.vector) / p.std)
    return np.array(z)


def test_simulation_z_scores_over_seeds():
    zs = []
    for seed in range(10):
        obs, _ = simulate(seed)
        res = calibrate_stereo(obs, names=["a", "b"], fix=("k3",))
        assert res.converged
        assert res.rms == pytest.approx(0.2 * np.sqrt(2), rel=0.15)
        zs.append(z_scores(res))
    z = np.concatenate(zs)
    assert z.size == 10 * (2 * 8 + 6)
    assert np.abs(z).max() <= 3                     # every parameter of every seed (measured max 2.66)
    assert 0.7 < np.std(z) < 1.3                    # the std are neither too small nor too large


def test_weighted_points_follow_their_std():
    zs = []
    for seed in range(10, 20):
        obs, stds = simulate(seed, weights=True)
        res = calibrate_stereo(obs, fix=("k3",), point_std=list(stds))
        zs.append(z_scores(res))
        assert res.sigma == pytest.approx(1.0, rel=0.1)     # the std given are the noise's: σ̂ ≈ 1
    z = np.concatenate(zs)
    assert np.abs(z).max() <= 3                     # measured max 2.55
    assert 0.7 < np.std(z) < 1.3


def test_views_seen_by_one_device_count():
    obs, _ = simulate(3)
    obs[1] = Observations(BOARD, SIZE, obs[1].views[2:])           # the first two views seen by camera a only
    res = calibrate_stereo(obs, fix=("k3",))
    only = set(v.name for v in obs[0].views) ^ set(v.name for v in obs[1].views)
    assert only                                       # the simulation has some
    assert len(res.view_names) == len(set(v.name for o in obs for v in o.views))
    assert res.devices[0].n_views == len(obs[0].views) and res.devices[1].n_views == len(obs[1].views)


def test_fixed_intrinsics_stay():
    obs, _ = simulate(4)
    res = calibrate_stereo(obs, intrinsics=[CAM_A, None], fix=("k3",))
    assert res.devices[0].model == CAM_A and all(v == 0 for v in res.devices[0].std.values())
    assert res.devices[1].std["fx"] > 0
    assert np.linalg.norm(res.poses[1].pose.t - B_FROM_A.t) < 5 * np.linalg.norm(res.poses[1].std[3:])


def test_match_views_by_number_and_errors():
    P = BOARD.points()
    v = lambda n: View(n, np.arange(6), np.full((6, 2), 10.0))          # noqa: E731
    a = Observations(BOARD, SIZE, (v("left01.jpg"), v("left02.jpg")))
    b = Observations(BOARD, SIZE, (v("right02.jpg"), v("right03.jpg")))
    keys, per = match_views([a, b])
    assert keys == ["1", "2", "3"] and per[0]["2"].name == "left02.jpg" and per[1]["2"].name == "right02.jpg"
    c = Observations(BOARD, SIZE, (v("x.png"), v("y.png")))
    with pytest.raises(ViewMatchError):
        match_views([a, c])
    assert len(P)


def _opencv_pair():
    from sightline.detect import detect_images

    t = Checkerboard(9, 6, 30.0)
    L = detect_images(sorted(glob.glob(str(DATA / "left*.jpg"))), t)
    R = detect_images(sorted(glob.glob(str(DATA / "right*.jpg"))), t)
    return L, R


@pytest.mark.skipif(not DATA.exists(), reason="shared OpenCV stereo images not present")
def test_opencv_pair_matches_cv2_stereo_calibrate_and_rectifies():
    import cv2

    L, R = _opencv_pair()
    res = calibrate_stereo([L, R], names=["left", "right"], fix=("k3",))
    keys, per = match_views([L, R])
    common = [k for k in keys if k in per[0] and k in per[1]]
    assert len(common) == len(keys)                  # every view in both: the same data as OpenCV's
    op = [L.target.points(per[0][k].ids).astype(np.float32) for k in common]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 1000, 1e-15)
    rms, K1, D1, K2, D2, Rc, Tc, _, _ = cv2.stereoCalibrate(
        op, [per[0][k].pixels.astype(np.float32) for k in common], [per[1][k].pixels.astype(np.float32) for k in common],
        None, None, None, None, L.image_size, flags=cv2.CALIB_FIX_K3, criteria=crit)
    assert res.rms == pytest.approx(rms, abs=1e-4)
    p = res.poses[1]
    assert np.all(np.abs(p.pose.rvec - cv2.Rodrigues(Rc)[0].ravel()) < p.std[:3])
    assert np.all(np.abs(p.pose.t - Tc.ravel()) < p.std[3:])
    for dev, K, D in zip(res.devices, (K1, K2), (D1, D2)):
        m = dev.model
        ours = np.r_[m.get("fx"), m.get("fy"), m.get("cx"), m.get("cy"), m.opencv_distortion()[:4]]
        theirs = np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], D.ravel()[:4]]
        s = np.array([dev.std[k] for k in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")])
        assert np.all(np.abs(ours - theirs) < s)
    # rectified row disparity at the corners
    from sightline.io.stereo_file import rectify

    rect = rectify(res.devices[0].model, res.devices[1].model, p.pose)
    dy = []
    for k in common:
        a = cv2.undistortPoints(per[0][k].pixels.reshape(-1, 1, 2), rect["K1"], rect["D1"], R=rect["R1"],
                                P=rect["P1"]).reshape(-1, 2)
        b = cv2.undistortPoints(per[1][k].pixels.reshape(-1, 1, 2), rect["K2"], rect["D2"], R=rect["R2"],
                                P=rect["P2"]).reshape(-1, 2)
        _, ia, ib = np.intersect1d(per[0][k].ids, per[1][k].ids, return_indices=True)
        dy.append(a[ia, 1] - b[ib, 1])
    assert np.sqrt(np.mean(np.concatenate(dy) ** 2)) <= 0.3


@pytest.mark.skipif(not DATA.exists(), reason="shared OpenCV stereo images not present")
def test_cli_rectify_reads_calibrate_stereo_output_on_the_real_pair(tmp_path):
    """issue 13 + 18 end to end on real images: detect -> calibrate-stereo -> rectify; the rectified
    images' corners lie on the same rows (row disparity <= 0.3 px rms)."""
    from sightline.cli import main
    from sightline.detect import detect_images
    from sightline.io import write_observations

    L, R = _opencv_pair()
    write_observations(tmp_path / "L.json", L)
    write_observations(tmp_path / "R.json", R)
    assert main(["calibrate-stereo", str(tmp_path / "L.json"), str(tmp_path / "R.json"), "--fix", "k3",
                 "-o", str(tmp_path / "stereo.json")]) == 0
    assert main(["rectify", str(tmp_path / "stereo.json"), str(DATA / "left01.jpg"), str(DATA / "right01.jpg"),
                 "--out", str(tmp_path / "rect")]) == 0
    t = Checkerboard(9, 6, 30.0)
    (a,), (b,) = (detect_images([tmp_path / "rect" / f], t).views for f in ("left01.jpg", "right01.jpg"))
    _, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    dy = a.pixels[ia, 1] - b.pixels[ib, 1]
    assert len(ia) == 54 and np.sqrt(np.mean(dy ** 2)) <= 0.3, np.sqrt(np.mean(dy ** 2))


def test_stereo_file_roundtrip_and_exports(tmp_path):
    import re

    import cv2

    from sightline.io.stereo_file import export_stereo, read_stereo, write_stereo

    obs, _ = simulate(5)
    res = calibrate_stereo(obs, names=["left", "right"], fix=("k3",))
    p = write_stereo(tmp_path / "stereo.json", res.to_dict())
    sf = read_stereo(p)
    assert sf.names == ("left", "right") and sf.models[1] == res.devices[1].model
    assert sf.poses[1].allclose(res.poses[1].pose, atol=1e-12)
    [y] = export_stereo(sf, "opencv-stereo", tmp_path / "stereo.yaml")
    fs = cv2.FileStorage(str(y), cv2.FILE_STORAGE_READ)
    T = fs.getNode("T").mat().ravel()
    R = fs.getNode("R").mat()
    E, F = fs.getNode("E").mat(), fs.getNode("F").mat()
    assert np.allclose(T, res.poses[1].pose.t) and np.allclose(R, res.poses[1].pose.R)
    # epipolar constraint on the exact projections of a 3D point in front of both cameras
    X = np.array([[100.0, 50.0, 900.0], [-200.0, 20.0, 700.0]])
    x1 = cv2.undistortPoints(CAM_A.project(X).reshape(-1, 1, 2), CAM_A.K, CAM_A.opencv_distortion(),
                             P=CAM_A.K).reshape(-1, 2)
    x2 = cv2.undistortPoints(CAM_B.project(B_FROM_A.apply(X)).reshape(-1, 1, 2), CAM_B.K, CAM_B.opencv_distortion(),
                             P=CAM_B.K).reshape(-1, 2)
    h = lambda a: np.c_[a, np.ones(len(a))]                     # noqa: E731
    assert np.all(np.abs(np.einsum("ni,ij,nj->n", h(x2), F, h(x1))) < 1e-2)
    for k in ("R1", "R2", "P1", "P2", "Q"):
        assert fs.getNode(k).mat() is not None
    assert np.linalg.norm(E) > 0
    left, right = export_stereo(sf, "ros-stereo", tmp_path / "ros")

    def matrix(text, key):
        m = re.search(key + r":\n  rows: (\d+)\n  cols: (\d+)\n  data: \[([^\]]*)\]", text)
        return np.array([float(v) for v in m.group(3).split(",")]).reshape(int(m.group(1)), int(m.group(2)))

    lt, rt = left.read_text(), right.read_text()
    assert "camera_name: left" in lt and "camera_name: right" in rt
    P2 = matrix(rt, "projection_matrix")
    assert P2.shape == (3, 4) and P2[0, 3] < 0
    assert np.allclose(matrix(lt, "rectification_matrix"), fs.getNode("R1").mat())


def simulate_correlated(seed, noise=0.2, fit=0.1):
    """Camera b's points made as a projector's are: b = π_b + A (a's error) + e_fit, with A a per-point 2×2
    (the local map a → b) and e_fit of std ``fit``; returns the observations and the 4×4 covariances."""
    from sightline.calibrate.procam import joint_covariance

    obs, _ = simulate(seed, noise=0.0)
    rng = np.random.default_rng(1000 + seed)
    a_views, b_views, covs = [], [], {}
    b_by_name = {v.name: v for v in obs[1].views}
    for va in obs[0].views:
        ea = noise * rng.standard_normal(va.pixels.shape)
        a_views.append(View(va.name, va.ids, va.pixels + ea))
        vb = b_by_name.get(va.name)
        if vb is None:
            continue
        n = len(vb)
        A = 1.2 * np.eye(2) + 0.2 * rng.standard_normal((n, 2, 2))
        eb = np.einsum("kij,kj->ki", A, ea[: n]) + fit * rng.standard_normal((n, 2))
        b_views.append(View(vb.name, vb.ids, vb.pixels + eb))
        covs[vb.name] = joint_covariance(np.full(n, noise), A, np.tile(fit**2 * np.eye(2), (n, 1, 1)))
    stds = ({v.name: np.full(len(v), noise) for v in a_views},
            {k: np.sqrt(0.5 * np.einsum("kii->k", c[:, 2:, 2:])) for k, c in covs.items()})
    return [Observations(BOARD, SIZE, tuple(a_views)), Observations(BOARD, SIZE, tuple(b_views))], stds, covs


def test_joint_covariance_of_shared_errors():
    """A point of b that carries a's error (as calibrate-procam's projector corners carry the camera corner's):
    whitened jointly (``joint``), every parameter within 3σ and σ̂ ≈ 1, and the relative pose is found better
    (and said to be) than with the points taken as independent (measured: its translation's error rms 0.18 vs
    0.34 mm along z, std 0.26 vs 0.48)."""
    zj, zi, sj, si = [], [], [], []
    for seed in range(6):
        obs, stds, covs = simulate_correlated(seed)
        assert all(np.array_equal(va.ids, vb.ids) for va, vb in zip(obs[0].views, obs[1].views))
        res = calibrate_stereo(obs, fix=("k3",), point_std=list(stds), joint=[(0, 1, covs)])
        assert res.sigma == pytest.approx(1.0, rel=0.1)
        zj.append(z_scores(res))
        ind = calibrate_stereo(obs, fix=("k3",), point_std=list(stds))
        zi.append(z_scores(ind))
        sj.append(res.poses[1].std)
        si.append(ind.poses[1].std)
        # the plain residuals are reported (the whitening undone)
        mb, pb = res.devices[1].model, res.poses[1].pose
        r = np.concatenate([v.pixels - mb.project((pb @ res.board_poses[res.view_names.index(v.name)])
                                                     .apply(BOARD.points(v.ids))) for v in obs[1].views])
        assert np.sqrt((r**2).sum(1).mean()) == pytest.approx(res.devices[1].rms, rel=1e-6)
    zj, zi = np.concatenate(zj), np.concatenate(zi)
    assert np.abs(zj).max() <= 3 and 0.7 < np.sqrt(np.mean(zj**2)) < 1.3
    assert np.abs(zi).max() <= 3                     # as independent points: honest too, only less precise
    assert np.all(np.mean(sj, 0)[3:] < 0.8 * np.mean(si, 0)[3:])


def test_joint_leaves_other_points_and_rejects_bad_covariances():
    obs, stds, covs = simulate_correlated(1)
    plain = calibrate_stereo(obs, fix=("k3",), point_std=list(stds))
    empty = calibrate_stereo(obs, fix=("k3",), point_std=list(stds), joint=[(0, 1, {})])
    assert empty.rms == plain.rms and empty.devices[1].std == plain.devices[1].std
    name = next(iter(covs))
    bad = {name: covs[name][:-1]}
    with pytest.raises(SightlineError, match="4, 4"):
        calibrate_stereo(obs, fix=("k3",), joint=[(0, 1, bad)])
    neg = {name: -covs[name]}
    with pytest.raises(SightlineError, match="positive definite"):
        calibrate_stereo(obs, fix=("k3",), joint=[(0, 1, neg)])
    with pytest.raises(SightlineError, match="different devices"):
        calibrate_stereo(obs, fix=("k3",), joint=[(1, 1, covs)])
