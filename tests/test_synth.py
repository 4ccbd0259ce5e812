"""The synthetic oracle: rendered geometry agrees with the exact ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sightline.errors import FileFormatError, ModelError, ShapeError, SightlineError
from sightline.geometry import Pose
from sightline.models import MODELS, CameraModel
from sightline.synth import (board_in_view, default_camera, default_target, fronto_parallel_views, load_truth,
                             random_views, render_coverage, render_dataset, render_target, sample_offsets,
                             synthetic_observations, true_pixels)
from sightline.targets import Checkerboard, DotGrid


@pytest.fixture(scope="module")
def cam():
    return default_camera()


@pytest.fixture(scope="module")
def board():
    return default_target()


def test_sample_offsets_centered():
    reg = sample_offsets(4, "regular")
    assert reg.shape == (16, 2)
    np.testing.assert_allclose(np.unique(reg[:, 0]), [-0.375, -0.125, 0.125, 0.375])
    rot = sample_offsets(4)
    assert len(np.unique(rot[:, 0])) == 16 and len(np.unique(rot[:, 1])) == 16   # n-rooks
    for off in (reg, rot):
        np.testing.assert_allclose(off.mean(0), 0.0, atol=1e-15)
        np.testing.assert_allclose(np.sort(off, axis=0), np.sort(-off, axis=0), atol=1e-15)  # point symmetric
        assert np.all(np.abs(off) < 0.5)
    np.testing.assert_allclose(sample_offsets(1), [[0.0, 0.0]])
    with pytest.raises(SightlineError, match="sampling"):
        sample_offsets(4, "random")


def _exact_area_coverage(fx, fy, cx, cy, tvec, board, size):
    """Exact pixel-area coverage of a fronto-parallel board seen by a pinhole camera (separable)."""
    def fractions(n_pix, a, o, n):
        lo, hi = np.arange(n_pix) - 0.5, np.arange(n_pix) + 0.5
        even, odd = np.zeros(n_pix), np.zeros(n_pix)
        for i in range(-1, n):
            f = np.clip(np.minimum(hi, o + (i + 1) * a) - np.maximum(lo, o + i * a), 0, None)
            (even if i % 2 == 0 else odd)[:] += f
        return even, odd
    ex, ox = fractions(size[0], fx * board.square / tvec[2], fx * tvec[0] / tvec[2] + cx, board.cols)
    ey, oy = fractions(size[1], fy * board.square / tvec[2], fy * tvec[1] / tvec[2] + cy, board.rows)
    return 1.0 - (ey[:, None] * ex[None, :] + oy[:, None] * ox[None, :])


@pytest.mark.parametrize("sampling, mean_tol", [("rotated", 1e-3), ("regular", 3e-3)])
def test_coverage_matches_exact_pixel_area(sampling, mean_tol):
    """Fronto-parallel pinhole: rendered coverage vs the analytic pixel-area integral."""
    fx, fy, cx, cy = 500.0, 520.0, 97.3, 71.8
    cam = CameraModel.create("pinhole", (200, 150), fx=fx, fy=fy, cx=cx, cy=cy)
    board = Checkerboard(5, 4, 10.0)
    tvec = np.array([-21.37, -16.11, 400.0])
    exact = _exact_area_coverage(fx, fy, cx, cy, tvec, board, cam.image_size)
    c = render_coverage(cam, Pose.from_rvec(np.zeros(3), tvec), board, supersample=4, sampling=sampling)
    d = c - exact
    assert abs(d.mean()) < 1e-4                  # no net shift of dark area
    assert np.abs(d).mean() < mean_tol
    assert np.abs(d).max() < 0.25


def test_dot_centroids_match_projection_exactly():
    """Pinhole, fronto-parallel: each dot's darkness centroid is its projected center (pixel-center origin)."""
    cam = CameraModel.create("pinhole", (200, 160), fx=400.0, fy=400.0, cx=97.3, cy=81.6)
    dots = DotGrid(4, 3, 10.0, 5.0)
    pose = Pose.from_rvec(np.zeros(3), [-14.2, -9.7, 200.0])
    c = render_coverage(cam, pose, dots, supersample=8)
    ids, px = true_pixels(cam, pose, dots)
    assert len(ids) == 12
    half = 0.5 * 10.0 * 400.0 / 200.0            # half the pitch in px
    vv, uu = np.mgrid[0:160, 0:200]
    for u0, v0 in px:
        win = (np.abs(uu - u0) < half) & (np.abs(vv - v0) < half)
        wgt = (1.0 - c) * win
        cu, cv = (wgt * uu).sum() / wgt.sum(), (wgt * vv).sum() / wgt.sum()
        assert abs(cu - u0) < 0.01 and abs(cv - v0) < 0.01


def _match(found, truth):
    """Reorder detected corners to the truth order (nearest neighbour), and the matched distances."""
    d = np.linalg.norm(found[:, None] - truth[None], axis=-1)
    j = d.argmin(0)
    return found[j], d[j, np.arange(len(truth))]


def test_checker_corners_agree_with_opencv(cam, board):
    """A clean render's corners, found by OpenCV, agree with the truth (distorted camera, tilted boards).

    cv2.cornerSubPix itself is biased on tilted boards by a few hundredths of a pixel (0.03 px rms
    and 0.09 px max remain at supersample 16), hence the tolerances.
    """
    errs = []
    for pose in random_views(cam, board, 3, seed=11, fill=(0.5, 0.7)):
        img = render_target(cam, pose, board, blur=1.0, seed=0)
        ok, corners = cv2.findChessboardCornersSB(img, (board.cols, board.rows))
        assert ok
        corners = cv2.cornerSubPix(img, corners.astype(np.float32), (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)).reshape(-1, 2)
        ids, px = true_pixels(cam, pose, board)
        assert len(ids) == board.n_features
        _, d = _match(corners.astype(float), px)
        errs.append(d)
    errs = np.concatenate(errs)
    assert errs.max() < 0.15, errs.max()
    assert np.sqrt(np.mean(errs ** 2)) < 0.07


def test_render_is_reproducible(cam, board):
    pose = random_views(cam, board, 1, seed=3)[0]
    a = render_target(cam, pose, board, noise=2.0, blur=0.8, gradient=0.1, seed=5, supersample=2)
    b = render_target(cam, pose, board, noise=2.0, blur=0.8, gradient=0.1, seed=5, supersample=2)
    c = render_target(cam, pose, board, noise=2.0, blur=0.8, gradient=0.1, seed=6, supersample=2)
    assert a.shape == (480, 640) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)


def test_views_reproducible_in_view_and_spread(cam, board):
    views = random_views(cam, board, 12, seed=42)
    again = random_views(cam, board, 12, seed=42)
    other = random_views(cam, board, 12, seed=43)
    assert all(isinstance(p, Pose) for p in views)
    for p1, p2 in zip(views, again):
        np.testing.assert_array_equal(p1.rvec, p2.rvec)
        np.testing.assert_array_equal(p1.t, p2.t)
    assert not np.allclose(views[0].t, other[0].t)
    normals = []
    for pose in views:
        assert pose.t[2] > 0
        assert board_in_view(cam, pose, board, margin=16)
        ids, _ = true_pixels(cam, pose, board, margin=16)
        assert len(ids) == board.n_features
        normals.append(Rotation.from_rotvec(pose.rvec).as_matrix()[:, 2])
    normals = np.array(normals)
    tilt = np.degrees(np.arccos(np.clip(normals[:, 2], -1, 1)))
    assert np.all((tilt >= 10 - 1e-9) & (tilt <= 45 + 1e-9))
    pair = np.degrees(np.arccos(np.clip(normals @ normals.T, -1, 1)))
    assert pair.max() > 40                      # not all parallel
    assert np.median(pair[np.triu_indices(12, 1)]) > 20
    az = np.sort(np.arctan2(normals[:, 1], normals[:, 0]))
    gaps = np.diff(np.concatenate([az, az[:1] + 2 * np.pi]))
    assert np.degrees(gaps.max()) < 90         # tilt directions go all round


def test_pose_render_equals_rotation_matrix_path(cam, board):
    """A view renders from its Pose exactly as from ``matrix_from_rotvec(rvec)`` (images and truth bit for bit)."""
    from sightline.geometry import matrix_from_rotvec

    for pose in random_views(cam, board, 2, seed=5):
        np.testing.assert_array_equal(pose.R, matrix_from_rotvec(pose.rvec))
        by_matrix = Pose(matrix_from_rotvec(pose.rvec), pose.t)
        np.testing.assert_array_equal(render_target(cam, pose, board, supersample=2, noise=1.0, seed=1),
                                      render_target(cam, by_matrix, board, supersample=2, noise=1.0, seed=1))
        for a, b in zip(true_pixels(cam, pose, board), true_pixels(cam, by_matrix, board)):
            np.testing.assert_array_equal(a, b)


def test_views_impossible_raises(cam, board):
    with pytest.raises(SightlineError, match="could not place"):
        random_views(cam, board, 1, seed=0, distance=100.0, max_tries=20)


def test_fronto_parallel_views(cam, board):
    views = fronto_parallel_views(cam, board, 6)
    assert len(views) == 6
    ts = np.array([p.t for p in views])
    for pose in views:
        np.testing.assert_array_equal(pose.rvec, 0.0)
        assert board_in_view(cam, pose, board, margin=16)
    assert len(np.unique(ts.round(6), axis=0)) == 6
    again = fronto_parallel_views(cam, board, 6)
    np.testing.assert_array_equal(ts, np.array([p.t for p in again]))


def _distorted(name, size=(160, 120)):
    vals = dict(fx=150.0, fy=151.0, cx=81.0, cy=58.5, k1=-0.2, k2=0.05, p1=1e-3, p2=-5e-4, k3=-0.01,
                k4=0.05, k5=0.01, k6=0.002)
    names = MODELS[name].param_names
    return CameraModel.create(name, size, **{k: v for k, v in vals.items() if k in names})


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_model_renders_without_holes(name):
    """A board larger than the view: every sub-sample hits it (no background), truth pixels inside."""
    cam = _distorted(name)
    big = Checkerboard(40, 30, 10.0)
    pose = Pose.from_rvec([0.15, -0.1, 0.05], [-200.0, -150.0, 300.0])
    c = render_coverage(cam, pose, big, supersample=3, background=-1.0)
    assert c.min() >= 0.0 and c.max() <= 1.0
    assert 0.3 < c.mean() < 0.7                  # half black, half white
    ids, px = true_pixels(cam, pose, big)
    assert len(ids) > 50
    assert np.all((px >= -0.5) & (px <= np.array(cam.image_size) - 0.5))


def test_spline_rays_match_exact_unprojection(monkeypatch):
    cam = _distorted("opencv8", (96, 72))
    board = Checkerboard(7, 5, 8.0)
    pose = Pose.from_rvec([0.3, 0.2, 0.1], [-25.0, -18.0, 90.0])
    from sightline.models import raytable

    raytable.clear_cache()
    fast = render_coverage(cam, pose, board, supersample=3)
    assert raytable.ray_table(cam).field.spline is not None
    raytable.clear_cache()
    monkeypatch.setattr(raytable, "FIELD_TOLERANCE_PX", -1.0)   # forces exact per-ray unproject
    exact = render_coverage(cam, pose, board, supersample=3)
    assert raytable.ray_table(cam).field.spline is None
    raytable.clear_cache()
    assert np.abs(fast - exact).max() <= 1 / 9 + 1e-12     # at most one sub-sample flips at an edge
    assert np.mean(fast != exact) < 1e-3


def test_board_behind_or_back_side_is_background(cam, board):
    c = render_coverage(cam, Pose.from_rvec(np.zeros(3), [0.0, 0.0, -500.0]), board, supersample=1, background=0.25)
    assert np.all(c == 0.25)
    flipped = Pose.from_rvec(Rotation.from_euler("y", 180, degrees=True).as_rotvec(), [0.0, 0.0, 500.0])  # sees the back
    c = render_coverage(cam, flipped, board, supersample=1, background=0.25)
    assert np.all(c == 0.25)
    ids, px = true_pixels(cam, flipped, board)
    assert len(ids) == 0 and px.shape == (0, 2)


def test_true_pixels_partial_view(cam, board):
    pose = Pose.from_rvec(np.zeros(3), [150.0, 0.0, 600.0])        # board runs off the right edge
    ids, px = true_pixels(cam, pose, board)
    assert 0 < len(ids) < board.n_features
    assert np.all(px[:, 0] <= 639.5) and np.all(px >= -0.5)
    full = cam.project(board.points(ids), pose.rvec, pose.t)
    np.testing.assert_allclose(px, full)


def _flat(cam, **kw):
    """A view of plain white (the board far out of the image)."""
    return render_target(cam, Pose.from_rvec(np.zeros(3), [5000.0, 0.0, 500.0]), default_target(), supersample=1, **kw)


def test_noise_level(cam):
    img = _flat(cam, noise=3.0, seed=1, dtype=np.float64)
    assert abs(img.mean() - 0.9 * 255) < 0.1
    assert abs(img.std() - 3.0) < 0.05
    img8 = _flat(cam, noise=3.0, seed=1).astype(float)
    assert abs(img8.std() - np.sqrt(9 + 1 / 12)) < 0.05        # plus quantization noise
    assert _flat(cam, noise=0.0).std() == 0


def test_gradient_amplitude_and_blur(cam):
    img = _flat(cam, gradient=0.2, seed=4, dtype=np.float64)
    lo, hi = img.min() / (0.9 * 255), img.max() / (0.9 * 255)
    assert abs(lo - 0.9) < 1e-9 and abs(hi - 1.1) < 1e-9
    pose = Pose.from_rvec(np.zeros(3), [-120.0, -75.0, 600.0])
    sharp = render_target(cam, pose, default_target(), supersample=2, dtype=np.float64)
    soft = render_target(cam, pose, default_target(), supersample=2, blur=1.5, dtype=np.float64)
    assert abs(sharp.mean() - soft.mean()) < 0.05
    assert np.abs(np.diff(soft, axis=1)).max() < 0.6 * np.abs(np.diff(sharp, axis=1)).max()


def test_bad_render_arguments(cam, board):
    with pytest.raises(SightlineError, match="noise"):
        render_target(cam, Pose.from_rvec(np.zeros(3), [0, 0, 500.0]), board, noise=-1)
    with pytest.raises(SightlineError, match="supersample"):
        render_target(cam, Pose.from_rvec(np.zeros(3), [0, 0, 500.0]), board, supersample=0)
    with pytest.raises(SightlineError, match="must be a Pose"):
        render_target(cam, (np.zeros(3), np.array([0, 0, 500.0])), board)
    with pytest.raises(ShapeError, match=r"shape \(3,\)"):
        Pose.from_rvec(np.zeros(2), [0, 0, 500.0])


def test_dataset_round_trip(tmp_path, cam, board):
    seen = []
    path = render_dataset(tmp_path / "set", cam, board, 2, seed=9, noise=1.0, blur=0.5, supersample=2,
                          progress=lambda i, n: seen.append((i, n)))
    assert path == tmp_path / "set" / "truth.json"
    assert seen == [(1, 2), (2, 2)]
    assert sorted(p.name for p in (tmp_path / "set").iterdir()) == ["truth.json", "view_000.png", "view_001.png"]
    model, target, views = load_truth(path)
    assert model == cam and target == board
    again = load_truth(tmp_path / "set")                    # the folder works too
    assert [v.name for v in again[2]] == ["view_000.png", "view_001.png"]
    poses = random_views(cam, board, 2, np.random.default_rng([9, 0]))
    for v, pose in zip(views, poses):
        img = cv2.imread(str(tmp_path / "set" / v.name), cv2.IMREAD_UNCHANGED)
        assert img.shape == (480, 640) and img.dtype == np.uint8
        np.testing.assert_array_equal(v.cam_from_target.rvec, pose.rvec)      # the file keeps the numbers
        np.testing.assert_array_equal(v.cam_from_target.t, pose.t)
        ids, px = true_pixels(model, v.cam_from_target, target)
        np.testing.assert_array_equal(v.ids, ids)
        np.testing.assert_allclose(v.pixels, px)
        assert v.to_view().name == v.name
    again_path = render_dataset(tmp_path / "set2", cam, board, 2, seed=9, noise=1.0, blur=0.5, supersample=2)
    for name in ("view_000.png", "view_001.png"):
        np.testing.assert_array_equal(cv2.imread(str(tmp_path / "set" / name)),
                                      cv2.imread(str(again_path.parent / name)))


def test_load_truth_rejects_bad_files(tmp_path):
    with pytest.raises(FileFormatError, match="no ground-truth"):
        load_truth(tmp_path / "missing.json")
    p = tmp_path / "t.json"
    p.write_text('{"schema": "sightline.observations/1"}')
    with pytest.raises(FileFormatError, match="sightline.truth/1"):
        load_truth(p)
    p.write_text('{"schema": "sightline.truth/1", "camera": {}}')
    with pytest.raises(ModelError, match="malformed camera model"):
        load_truth(p)
    p.write_text("not json")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        load_truth(p)


def test_load_truth_names_a_bad_view_pose(tmp_path, cam, board):
    import json

    view = {"name": "view_000.png", "rvec": [0.0, 0.1], "tvec": [0.0, 0.0, 500.0], "ids": [], "pixels": []}
    p = tmp_path / "truth.json"
    p.write_text(json.dumps({"schema": "sightline.truth/1", "camera": cam.to_dict(), "target": board.to_dict(),
                             "views": [view]}))
    with pytest.raises(FileFormatError, match="view 'view_000.png'.*rotation vector"):
        load_truth(p)
    view["rvec"] = [0.0, 0.1, 0.2]
    p.write_text(json.dumps({"schema": "sightline.truth/1", "camera": cam.to_dict(), "target": board.to_dict(),
                             "views": [view]}))
    (v,) = load_truth(p)[2]
    np.testing.assert_array_equal(v.cam_from_target.rvec, [0.0, 0.1, 0.2])


def test_synthetic_observations(cam, board):
    poses = random_views(cam, board, 3, seed=1)
    obs, truth = synthetic_observations(cam, board, poses, noise=0.2, seed=0)
    assert obs.n_views == 3 and obs.image_size == (640, 480)
    d = np.concatenate([o.pixels - t.pixels for o, t in zip(obs.views, truth)])
    assert 0.15 < d.std() < 0.25


def test_grid_cache_keeps_one_table_and_cropped_renders_keep_none():
    """RayTable.grid results are kept for the last table rendered only; clear_grids drops them (and the pixel
    rays) but keeps the tables; a cropped render leaves neither its one-off table nor grids behind."""
    from sightline.models import raytable
    from sightline.synth.fringe_rig import four_camera_rig, render_views

    raytable.clear_cache()
    a = _distorted("opencv5", (64, 48))
    b = a.replace(fx=a.get("fx") * 1.01)
    board = Checkerboard(7, 5, 8.0)
    pose = Pose.from_rvec([0.3, 0.2, 0.1], [-25.0, -18.0, 90.0])
    img_a = render_coverage(a, pose, board, supersample=2)
    kept = set(k[0] for k in raytable._GRID_CACHE)
    assert kept == {raytable.ray_table(a)._serial}
    render_coverage(b, pose, board, supersample=2)
    assert set(k[0] for k in raytable._GRID_CACHE) == {raytable.ray_table(b)._serial}
    assert raytable._GRID_BYTES[0] == sum(v[1] for v in raytable._GRID_CACHE.values())
    np.testing.assert_array_equal(render_coverage(a, pose, board, supersample=2), img_a)   # rebuilt: the same
    raytable.ray_table(a).pixel_rays(1)
    raytable.clear_grids()
    assert not raytable._GRID_CACHE and raytable._GRID_BYTES[0] == 0 and not raytable.ray_table(a)._grids
    assert len(raytable._TABLES) == 2
    rig = four_camera_rig()
    cam = rig.cameras[0]
    n = len(raytable._TABLES)
    img = render_views(cam.model, [cam.cam_from_world], rig.target, supersample=2, seed=1, crop=True)[0]
    assert img.shape == (cam.model.image_size[1], cam.model.image_size[0])
    assert len(raytable._TABLES) == n and not raytable._GRID_CACHE
    raytable.forget(a)
    assert len(raytable._TABLES) == n - 1
    raytable.clear_cache()
