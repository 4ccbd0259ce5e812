"""Chessboard detection: ids, ordering, sub-pixel accuracy against exact renders, real images,
and every way an image can be unusable.

Renders come from :mod:`sightline.synth` on a small (400×300) distorted camera so that the file
stays fast; the accuracy study over the full blur × noise grid is ``benchmarks/bench_detect.py``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from sightline.detect import ChessboardDetection, detect_chessboard, detect_images, refine_opencv, refine_saddle
from sightline.errors import ImageReadError, ShapeError, SightlineError, TargetNotFoundError, TargetSpecError
from sightline.models import CameraModel
from sightline.observations import Observations
from sightline.synth import random_views, render_target, true_pixels
from sightline.targets import Checkerboard

DATA = Path(__file__).parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
REAL = sorted(DATA.glob("left*.jpg")) + sorted(DATA.glob("right*.jpg"))
needs_real = pytest.mark.skipif(len(REAL) != 26, reason=f"real stereo chessboard images not found in {DATA}")

CAMERA = CameraModel.create("opencv5", (400, 300), fx=380.0, fy=382.0, cx=201.0, cy=148.5, k1=-0.2, k2=0.05)
BOARD = Checkerboard(8, 5, 25.0)   # cols + rows odd: the colours fix the 180° ambiguity
SUPERSAMPLE = 8                    # 4 leaves ~0.02 px of rendering error, more than our corner error


def _orientation(det: ChessboardDetection, cols: int) -> float:
    """Signed area of the id grid in the image (> 0: target x, y turn like image x right, y down)."""
    pos = dict(zip(det.ids.tolist(), det.pixels))
    areas = []
    for i in det.ids:
        r, c = divmod(int(i), cols)
        if (i + 1) in pos and (i + cols) in pos and c + 1 < cols:
            u, v = pos[i + 1] - pos[i], pos[i + cols] - pos[i]
            areas.append(u[0] * v[1] - u[1] * v[0])
    return float(np.mean(areas))


@pytest.fixture(scope="module")
def scene():
    """Two noise-free float renders (blur 1 px) of the 8×5 board, with their exact corners."""
    poses = random_views(CAMERA, BOARD, 2, seed=3, fill=(0.55, 0.7), margin=12.0)
    out = []
    for pose in poses:
        img = render_target(CAMERA, pose, BOARD, supersample=SUPERSAMPLE, blur=1.0, dtype=np.float64)
        ids, px = true_pixels(CAMERA, pose, BOARD)
        out.append((img, ids, px))
    return out


def _noisy(img, sigma, seed):
    rng = np.random.default_rng(seed)
    return np.clip(np.rint(img + rng.normal(0.0, sigma, img.shape)), 0, 255).astype(np.uint8)


def _errors(det, ids, px):
    truth = dict(zip(ids.tolist(), px))
    return det.pixels - np.array([truth[i] for i in det.ids])


# ------------------------------------------------------------------------------ renders with truth
def test_ids_match_truth_and_orientation_is_positive(scene):
    for img, ids, px in scene:
        det = detect_chessboard(_noisy(img, 1.0, 0), BOARD)
        assert len(ids) == BOARD.n_features
        np.testing.assert_array_equal(det.ids, np.arange(BOARD.n_features))
        assert np.abs(_errors(det, ids, px)).max() < 0.1
        assert _orientation(det, BOARD.cols) > 0
        assert det.refine == "sightline" and det.dropped_ids.size == 0


@pytest.mark.parametrize("noise", [0.0, 2.0, 4.0])
def test_beats_cornersubpix_against_truth(scene, noise):
    ours, cv, start = [], [], []
    for k, (img, ids, px) in enumerate(scene):
        g = _noisy(img, noise, 10 + k)
        ours.append(_errors(detect_chessboard(g, BOARD), ids, px))
        cv.append(_errors(detect_chessboard(g, BOARD, refine="opencv"), ids, px))
        start.append(_errors(detect_chessboard(g, BOARD, refine="none"), ids, px))
    ours, cv, start = (np.concatenate(e) for e in (ours, cv, start))
    rms = {k: np.sqrt(np.mean(np.sum(e ** 2, axis=1))) for k, e in (("ours", ours), ("cv", cv), ("none", start))}
    bias = {k: np.linalg.norm(e.mean(axis=0)) for k, e in (("ours", ours), ("cv", cv))}
    assert rms["ours"] < 0.6 * rms["cv"], rms
    assert rms["ours"] < 0.025, rms
    assert bias["ours"] < 0.006, bias
    assert bias["ours"] < bias["cv"] + 0.002, bias
    assert rms["none"] > rms["ours"]


def test_image_rotated_by_180_keeps_physical_ids(scene):
    img, ids, px = scene[0]
    g = _noisy(img, 0.5, 1)
    h, w = g.shape
    det = detect_chessboard(np.ascontiguousarray(g[::-1, ::-1]), BOARD)
    flipped = np.column_stack([w - 1 - px[:, 0], h - 1 - px[:, 1]])
    np.testing.assert_array_equal(det.ids, ids)
    assert np.abs(det.pixels - flipped).max() < 0.1


def test_classic_and_sb_finders_give_the_same_ids(scene):
    g = _noisy(scene[1][0], 1.0, 2)
    a = detect_chessboard(g, BOARD, finder="classic")
    b = detect_chessboard(g, BOARD, finder="sb")
    assert (a.finder, b.finder) == ("classic", "sb")
    np.testing.assert_array_equal(a.ids, b.ids)
    assert np.abs(a.pixels - b.pixels).max() < 0.01  # the same fit from two starts


def test_input_types_give_the_same_corners(scene):
    img = scene[0][0]
    g8 = _noisy(img, 1.0, 3)
    ref = detect_chessboard(g8, BOARD)
    variants = {
        "bgr": np.repeat(g8[..., None], 3, axis=2),
        "bgra": np.concatenate([np.repeat(g8[..., None], 3, axis=2), np.full(g8.shape + (1,), 255, np.uint8)], 2),
        "uint16": g8.astype(np.uint16) * 257,
        "float01": g8 / 255.0,
        "float32": g8.astype(np.float32),
        "hw1": g8[..., None],
    }
    for name, v in variants.items():
        det = detect_chessboard(v, BOARD)
        np.testing.assert_array_equal(det.ids, ref.ids, err_msg=name)
        np.testing.assert_allclose(det.pixels, ref.pixels, atol=1e-3, err_msg=name)  # LM stops differently


def test_refine_modes_and_quality_fields(scene):
    g = _noisy(scene[0][0], 1.0, 4)
    ours = detect_chessboard(g, BOARD)
    assert np.all(ours.contrast > 50) and np.all((ours.blur > 0.8) & (ours.blur < 1.5))
    assert np.all(ours.residual < 0.1 * ours.contrast)
    for mode in ("opencv", "none"):
        det = detect_chessboard(g, BOARD, refine=mode)
        assert det.refine == mode and len(det) == BOARD.n_features
        assert np.isnan(det.contrast).all() and np.isnan(det.blur).all()
    wide = detect_chessboard(g, BOARD, refine="opencv", window=7)
    assert not np.allclose(wide.pixels, detect_chessboard(g, BOARD, refine="opencv").pixels)
    assert len(detect_chessboard(g, BOARD, window=4)) == BOARD.n_features
    view = ours.to_view("a.png")
    assert view.name == "a.png" and len(view) == len(ours)
    with pytest.raises(AttributeError):
        ours.ids = None  # frozen
    assert not ours.pixels.flags.writeable


@pytest.mark.parametrize("kwargs, match", [
    ({"refine": "subpix"}, "refine must be one of"),
    ({"finder": "magic"}, "finder must be one of"),
    ({"window": 1}, "window must be"),
])
def test_bad_options(scene, kwargs, match):
    with pytest.raises(SightlineError, match=match):
        detect_chessboard(scene[0][0], BOARD, **kwargs)


def test_bad_images_and_targets():
    with pytest.raises(ShapeError, match="shape"):
        detect_chessboard(np.zeros((10, 10, 2)), BOARD)
    with pytest.raises(ShapeError, match="NaN"):
        detect_chessboard(np.full((50, 50), np.nan), BOARD)
    with pytest.raises(ShapeError, match="numeric"):
        detect_chessboard(np.zeros((50, 50), bool), BOARD)
    with pytest.raises(TargetSpecError, match="3x3"):
        detect_chessboard(np.zeros((50, 50)), Checkerboard(2, 5, 10.0))


# ------------------------------------------------------------------------------ not found / partial
def test_no_board_raises_one_clear_error():
    rng = np.random.default_rng(0)
    for img in (np.full((240, 320), 128, np.uint8), rng.integers(0, 256, (240, 320)).astype(np.uint8)):
        with pytest.raises(TargetNotFoundError, match=r"^chessboard with 8x5 inner corners not found"):
            detect_chessboard(img, BOARD)


def test_partial_board_is_rejected(scene):
    img, ids, px = scene[0]
    g = _noisy(img, 1.0, 5)
    cut = int(np.rint(px[:, 0].min() + 0.5 * (px[:, 0].max() - px[:, 0].min())))
    with pytest.raises(TargetNotFoundError, match="not found"):
        detect_chessboard(np.ascontiguousarray(g[:, :cut]), BOARD)


@pytest.mark.parametrize("cols, rows", [(7, 5), (8, 4), (6, 4), (5, 3)])
def test_smaller_spec_on_a_larger_board_is_rejected(scene, cols, rows):
    """OpenCV (findChessboardCornersSB) can match a smaller pattern inside the board: ids would be wrong."""
    g = _noisy(scene[0][0], 0.5, 6)
    with pytest.raises(TargetNotFoundError, match="not found"):
        detect_chessboard(g, Checkerboard(cols, rows, 25.0))


# ------------------------------------------------------------------------------ sub-pixel fit itself
def _ideal_corner(shape, c, angles, sigma, lo=40.0, hi=210.0, ss=8):
    """Supersampled X-junction at c (x, y) with edges at ``angles`` (rad), then Gaussian blur."""
    h, w = shape
    off = (np.arange(ss) + 0.5) / ss - 0.5
    ys = (np.arange(h)[:, None] + off).reshape(-1)
    xs = (np.arange(w)[:, None] + off).reshape(-1)
    X, Y = np.meshgrid(xs - c[0], ys - c[1])
    n1 = np.array([-np.sin(angles[0]), np.cos(angles[0])])
    n2 = np.array([-np.sin(angles[1]), np.cos(angles[1])])
    s = np.sign(X * n1[0] + Y * n1[1]) * np.sign(X * n2[0] + Y * n2[1])
    img = (lo + (hi - lo) * (s > 0)).reshape(h, ss, w, ss).mean(axis=(1, 3))
    return cv2.GaussianBlur(img, (0, 0), sigma) if sigma > 0 else img


def test_refine_saddle_on_ideal_corners_including_oblique_edges():
    rng = np.random.default_rng(7)
    for angles in ((0.1, 0.1 + np.pi / 2), (0.3, 1.2), (-0.5, 0.4)):  # 90°, 52°, 52°
        c = np.array([20.0, 19.0]) + rng.uniform(-0.5, 0.5, 2)
        img = _ideal_corner((40, 40), c, angles, 1.0)
        dirs = [np.array([np.cos(a), np.sin(a)]) for a in angles]
        start = c + rng.uniform(-1.5, 1.5, 2)
        fit, ok, info = refine_saddle(img, start[None], dirs[0][None], dirs[1][None], half=7)
        assert ok[0]
        assert np.linalg.norm(fit[0] - c) < 0.015  # model misfit + sampling: ~0.002-0.01 px
        assert abs(info["contrast"][0] - 85.0) < 5.0  # a product of erfs is exact only for 90° edges
        assert abs(info["sigma"][0] - np.hypot(1.0, np.sqrt(1 / 12))) < 0.1


def test_refine_saddle_shrinks_its_window_at_the_border_and_drops_what_cannot_fit():
    c = np.array([3.3, 20.2])
    img = _ideal_corner((40, 40), c, (0.05, 0.05 + np.pi / 2), 0.8)
    u, v = np.array([[1.0, 0.05]]), np.array([[-0.05, 1.0]])
    fit, ok, info = refine_saddle(img, c[None] + 0.3, u, v, half=7)
    assert ok[0] and info["radius"][0] == 3
    assert np.linalg.norm(fit[0] - c) < 0.05
    edge = _ideal_corner((40, 40), (1.2, 20.2), (0.05, 0.05 + np.pi / 2), 0.8)
    fit, ok, info = refine_saddle(edge, np.array([[1.0, 20.0]]), u, v, half=7)
    assert not ok[0] and info["radius"][0] == 1
    np.testing.assert_array_equal(fit[0], [1.0, 20.0])  # unrefined where the fit is refused


def test_refine_opencv_wrapper_matches_cornersubpix():
    img = _ideal_corner((40, 40), (20.3, 19.6), (0.2, 0.2 + np.pi / 2), 1.0).astype(np.float32)
    start = np.array([[21.0, 19.0]])
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)
    ref = cv2.cornerSubPix(img, start.astype(np.float32).reshape(-1, 1, 2), (5, 5), (-1, -1), crit)
    np.testing.assert_allclose(refine_opencv(img, start), ref.reshape(-1, 2), atol=1e-5)
    assert refine_opencv(img, np.zeros((0, 2))).shape == (0, 2)


# ------------------------------------------------------------------------------ real images
@needs_real
def test_real_images_all_54_corners_and_better_calibration():
    target = Checkerboard(9, 6, 30.0)
    for side in ("left", "right"):
        files = [p for p in REAL if p.name.startswith(side)]
        obj, ours, cv = [], [], []
        for p in files:
            g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            det = detect_chessboard(g, target)
            assert len(det) == 54, p.name
            assert _orientation(det, 9) > 0, p.name
            ref = detect_chessboard(g, target, refine="opencv")
            np.testing.assert_array_equal(det.ids, ref.ids)
            assert np.abs(det.pixels - ref.pixels).max() < 1.0
            obj.append(target.points(det.ids).astype(np.float32))
            ours.append(det.pixels.astype(np.float32))
            cv.append(ref.pixels.astype(np.float32))
        rms_ours = cv2.calibrateCamera(obj, ours, (640, 480), None, None)[0]
        rms_cv = cv2.calibrateCamera(obj, cv, (640, 480), None, None)[0]
        # an indirect accuracy check: our corners fit one camera model better than cornerSubPix's
        assert rms_ours < 0.9 * rms_cv, (side, rms_ours, rms_cv)


@needs_real
def test_detect_images_rejections_and_progress(tmp_path):
    target = Checkerboard(9, 6, 30.0)
    good = REAL[:3]
    corrupt = tmp_path / "corrupt.jpg"
    corrupt.write_bytes(good[0].read_bytes()[:200])
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 200, np.uint8))
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(good[1]), cv2.IMREAD_GRAYSCALE), (480, 360)))
    missing = tmp_path / "missing.jpg"
    calls = []
    paths = [good[0], missing, corrupt, blank, good[1], small, good[2]]
    obs = detect_images(paths, target, progress=lambda i, n, name: calls.append((i, n, name)))
    assert isinstance(obs, Observations)
    assert obs.image_size == (640, 480)
    assert [v.name for v in obs.views] == [good[0].name, good[1].name, good[2].name]
    assert all(len(v) == 54 for v in obs.views)
    reasons = dict(obs.rejected)
    assert reasons["missing.jpg"] == "file not found"
    assert reasons["corrupt.jpg"] == "unreadable or corrupt image"
    assert reasons["blank.png"].startswith("target not found")
    assert "480x360 differs from 640x480" in reasons["small.png"]
    assert calls == [(i + 1, len(paths), Path(p).name) for i, p in enumerate(paths)]
    # the file form round-trips
    again = Observations.from_dict(obs.to_dict())
    np.testing.assert_allclose(again.views[0].pixels, obs.views[0].pixels)


def test_detect_images_when_nothing_is_usable(tmp_path):
    target = Checkerboard(9, 6, 30.0)
    with pytest.raises(SightlineError, match="refine must be one of"):
        detect_images([tmp_path / "a.png"], target, refine="bogus")
    with pytest.raises(SightlineError, match="unknown detection option"):
        detect_images([tmp_path / "a.png"], target, windw=3)
    with pytest.raises(ImageReadError, match="no images given"):
        detect_images([], target)
    with pytest.raises(ImageReadError, match="none of the 2 images could be read"):
        detect_images([tmp_path / "a.png", tmp_path / "b.png"], target)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((120, 160), 90, np.uint8))
    with pytest.raises(TargetNotFoundError, match="not found in any of the 1 readable images"):
        detect_images([blank, tmp_path / "a.png"], target)


def test_detect_images_names_repeated_file_names_by_path(tmp_path, scene):
    g = _noisy(scene[0][0], 1.0, 8)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for d in ("a", "b"):
        cv2.imwrite(str(tmp_path / d / "view.png"), g)
    obs = detect_images([tmp_path / "a" / "view.png", tmp_path / "b" / "view.png"], BOARD, refine="none")
    assert [v.name for v in obs.views] == [str(tmp_path / "a" / "view.png"), str(tmp_path / "b" / "view.png")]
    assert obs.image_size == CAMERA.image_size


def test_refine_saddle_model_jacobian_matches_central_differences():
    from sightline.detect.subpixel import PARAMS, _model

    rng = np.random.default_rng(1)
    n, p = 4, 60
    params = np.column_stack([rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(0, 3, (n, 2)), rng.uniform(-0.03, 0.03, (n, 2)),
                              rng.uniform(-0.3, 0.3, n), np.full(n, 120.0), np.full(n, 60.0),
                              rng.uniform(-0.15, 0.15, (n, 2))])
    X, Y = rng.uniform(-6, 6, (n, p)), rng.uniform(-6, 6, (n, p))
    _, J = _model(params, X, Y, jac=True, skew=True)
    for k, name in enumerate(PARAMS):
        dp = np.zeros(len(PARAMS))
        dp[k] = 1e-6
        num = (_model(params + dp, X, Y, False, skew=True)[0] - _model(params - dp, X, Y, False, skew=True)[0]) / 2e-6
        # the erf approximation (1.5e-7) limits the agreement, not the algebra
        assert np.abs(num - J[:, k]).max() <= 1e-4 * np.abs(J[:, k]).max() + 1e-9, name


def test_refine_saddle_straight_model_matches_general_model_and_differences():
    """The default fit's fast model (stacked edges, folded factors) is the general one at zero curvature."""
    from sightline.detect.subpixel import STRAIGHT, _model, _model_straight

    rng = np.random.default_rng(2)
    n, p = 5, 70
    params = np.column_stack([rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(0, 3, (n, 2)), np.zeros((n, 2)),
                              rng.uniform(-0.3, 0.3, n), np.full(n, 120.0), np.full(n, 60.0), np.zeros((n, 2))])
    X, Y = rng.uniform(-6, 6, (n, p)), rng.uniform(-6, 6, (n, p))
    m, J = _model_straight(params, X, Y, True)
    m_gen, J_gen = _model(params, X, Y, jac=True, curvature=True)   # kappa = 0: the same model
    assert np.allclose(m, m_gen, rtol=0, atol=1e-9)
    # the general model's rows are parameters 0-8 (curvature included): pick the straight ones
    assert np.allclose(J, J_gen[:, STRAIGHT], rtol=0, atol=1e-9 * np.abs(J).max())
    for j, k in enumerate(STRAIGHT):
        dp = np.zeros(params.shape[1])
        dp[k] = 1e-6
        num = (_model_straight(params + dp, X, Y, False)[0] - _model_straight(params - dp, X, Y, False)[0]) / 2e-6
        assert np.abs(num - J[:, j]).max() <= 1e-4 * np.abs(J[:, j]).max() + 1e-9, k
    out = np.full_like(J, np.nan)
    assert _model_straight(params, X, Y, True, out)[1] is out and np.array_equal(out, J)


def test_refine_saddle_window_keeps_every_weighted_pixel():
    """The fit's window drops only pixels of weight 0: the weights' sum is the tapered disc's area."""
    from sightline.detect.subpixel import _gather

    rng = np.random.default_rng(3)
    img = rng.uniform(0, 255, (60, 80))
    centres = np.column_stack([rng.uniform(10, 70, 40), rng.uniform(10, 50, 40)])
    halves = rng.integers(2, 8, 40)
    X, Y, vals, wts, radius = _gather(img, centres, halves)
    assert X.shape[1] < (2 * halves.max() + 3) ** 2
    assert np.array_equal(vals, img[Y.astype(int), X.astype(int)])
    full = np.arange(-12, 13)
    gx, gy = np.meshgrid(full, full)
    for i in range(40):
        px, py = np.rint(centres[i]).astype(int)
        d = np.hypot(px + gx - centres[i, 0], py + gy - centres[i, 1])
        want = np.clip(radius[i] + 0.5 - d, 0, 1)
        assert abs(wts[i].sum() - want.sum()) < 1e-9
        assert np.count_nonzero(wts[i]) == np.count_nonzero(want)


def test_refine_saddle_with_curvature_on_a_bent_corner():
    c = np.array([20.2, 19.7])
    h = w = 40
    ss = 8
    off = (np.arange(ss) + 0.5) / ss - 0.5
    X, Y = np.meshgrid((np.arange(w)[:, None] + off).reshape(-1) - c[0], (np.arange(h)[:, None] + off).reshape(-1) - c[1])
    th = 0.3  # edges off the pixel axes (axis-aligned edges would be quantized by the supersampling)
    U, V = np.cos(th) * X + np.sin(th) * Y, -np.sin(th) * X + np.cos(th) * Y
    kappa = 0.02  # both edges bent (radius 50 px)
    s = np.sign(V + 0.5 * kappa * U ** 2) * np.sign(U + 0.5 * kappa * V ** 2)
    img = cv2.GaussianBlur((40.0 + 170.0 * (s > 0)).reshape(h, ss, w, ss).mean(axis=(1, 3)), (0, 0), 1.0)
    u, v = np.array([[np.cos(th), np.sin(th)]]), np.array([[-np.sin(th), np.cos(th)]])
    straight, ok0, _ = refine_saddle(img, c[None] + 0.4, u, v, half=7)
    bent, ok1, _ = refine_saddle(img, c[None] + 0.4, u, v, half=7, curvature=True)
    assert ok0[0] and ok1[0]
    assert np.linalg.norm(bent[0] - c) < 0.02
    assert np.linalg.norm(bent[0] - c) < 0.2 * np.linalg.norm(straight[0] - c)
