"""The real-image corner bias (issue 12): an off-axis asymmetric lens spread, reproduced by the
renderer (``render_target(coma=...)``) and measured on the shared real images; and the issue's
own set's difference (Bouguet's example, not in shared/data), reproduced by adding a camera tone
curve and an upward spread (``tone_gamma=``, ``vertical_tail=``).

On the real OpenCV stereo images, and on renders with the same coma, both sub-pixel methods sit
inwards of the blur's centroid, cornerSubPix about twice as far as ours, and a window too narrow
for the blur's tail moves the corner. The default fit widens its window to the blur's support
(``chessboard.SUPPORT_SIGMAS``), which makes it window-invariant on the shared sets — not on the
issue's set, where the tone curve and the upward spread remain (docs/benchmarks.md §7).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.detect import detect_chessboard
from sightline.detect.chessboard import _edge_directions
from sightline.detect.subpixel import refine_opencv, refine_saddle
from sightline.errors import SightlineError
from sightline.models import CameraModel
from sightline.observations import Observations
from sightline.synth import random_views, render_target, true_pixels
from sightline.synth.psf import apply_coma
from sightline.targets import Checkerboard

DATA = Path(__file__).parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
LEFT = sorted(DATA.glob("left*.jpg"))
needs_real = pytest.mark.skipif(len(LEFT) != 13, reason=f"real stereo chessboard images not found in {DATA}")

CAMERA = CameraModel.create("opencv5", (640, 480), fx=533.0, fy=533.0, cx=320.0, cy=240.0, k1=-0.29, k2=0.1)
BOARD = Checkerboard(9, 6, 30.0)
CENTRE = np.array([319.5, 239.5])


def _radial(err, px):
    u = px - CENTRE
    r = np.linalg.norm(u, axis=1)
    return np.sum(err * u / r[:, None], axis=1), r


@pytest.fixture(scope="module")
def coma_views():
    """Four renders with 0.6 px of coma at the image corner (the magnitude that matches the real set)."""
    out = []
    for k, pose in enumerate(random_views(CAMERA, BOARD, 4, seed=5, fill=(0.6, 0.8), margin=10.0)):
        img = render_target(CAMERA, pose, BOARD, supersample=6, blur=0.8, noise=1.0, seed=k, coma=0.6)
        out.append((img, *true_pixels(CAMERA, pose, BOARD)))
    return out


def test_apply_coma_keeps_the_centroid_and_rejects_bad_values():
    img = np.zeros((101, 141))
    img[90, 130] = 1.0                                   # a point far off-axis
    out = apply_coma(img, 0.8)
    yy, xx = np.mgrid[0:101, 0:141]
    c = np.array([(out * xx).sum(), (out * yy).sum()]) / out.sum()
    np.testing.assert_allclose(c, [130, 90], atol=0.03)
    peak = np.unravel_index(np.argmax(out), out.shape)
    assert peak[1] < 130 or peak[0] < 90                # the core sits inwards
    assert apply_coma(img, 0.0) is not None and np.array_equal(apply_coma(img, 0.0), img)
    with pytest.raises(SightlineError):
        apply_coma(img, -1.0)


def test_renderer_reproduces_the_real_effect_and_the_default_fit_is_window_invariant(coma_views):
    far, shift_raw, shift_default, ours, cv = [], [], [], [], []
    for img, ids, px in coma_views:
        grid = detect_chessboard(img, BOARD, refine="none").pixels
        du, dv = _edge_directions(grid.reshape(6, 9, 2))
        raw3 = refine_saddle(img, grid, du, dv, half=3)[0]
        raw10 = refine_saddle(img, grid, du, dv, half=10)[0]
        d3 = detect_chessboard(img, BOARD, window=3).pixels
        d10 = detect_chessboard(img, BOARD, window=10).pixels
        r_raw, r = _radial(raw3 - raw10, px)
        shift_raw.append(r_raw)
        shift_default.append(_radial(d3 - d10, px)[0])
        ours.append(_radial(detect_chessboard(img, BOARD).pixels - px, px)[0])
        cv.append(_radial(refine_opencv(img, grid, half=7) - px, px)[0])
        far.append(r > 200)
    far = np.concatenate(far)
    raw, default = np.concatenate(shift_raw)[far].mean(), np.concatenate(shift_default)[far].mean()
    ours, cv = np.concatenate(ours)[far].mean(), np.concatenate(cv)[far].mean()
    assert raw < -0.02                # the effect: a 3 px window sees only the core, inwards
    assert abs(default) < 0.4 * abs(raw) and abs(default) < 0.01
    assert cv < ours < 0              # both inwards of the centroid, cornerSubPix about twice as far
    assert abs(cv) > 1.5 * abs(ours)


@needs_real
def test_real_left_images_default_fit_is_window_invariant_and_near_cornersubpix():
    imgs = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in LEFT]

    def calib(refine, window):
        views = [detect_chessboard(g, BOARD, refine, window=window).to_view(p.name) for g, p in zip(imgs, LEFT)]
        return calibrate_camera(Observations(BOARD, (640, 480), tuple(views)), "opencv5", fix=("k3",))

    cals = [calib("sightline", w) for w in (3, 5, 10)]
    ref = calib("opencv", 7)
    for k in ("k1", "cx", "cy"):
        vals = [c.model.get(k) for c in cals]
        sigma = cals[-1].std[k]
        assert max(vals) - min(vals) < 0.5 * sigma, (k, vals, sigma)
        assert abs(cals[-1].model.get(k) - ref.model.get(k)) < 1.0 * sigma, k



@needs_real
def test_real_right_images_cornersubpix_moves_with_its_window_and_ours_does_not():
    """The criterion's reference is not window-invariant itself: over the half-widths both methods
    can use (3, 4, 5, 7; cornerSubPix's window is not capped, and at 10 it reaches the next corners
    of the issue set's squares), on the right images cornerSubPix moves cy by 1.5σ (of its own
    calibration at half-width 5), ours by 0.12σ (docs/benchmarks.md §7, ``--csp-windows``)."""
    right = sorted(DATA.glob("right*.jpg"))
    imgs = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in right]

    def moves(refine):
        cals = {w: calibrate_camera(Observations(BOARD, (640, 480), tuple(
            detect_chessboard(g, BOARD, refine, window=w).to_view(p.name) for g, p in zip(imgs, right))),
            "opencv5", fix=("k3",)) for w in (3, 4, 5, 7)}
        return {k: np.ptp([c.model.get(k) for c in cals.values()]) for k in ("k1", "cx", "cy")}, cals[5].std

    ours, ours_std = moves("sightline")
    csp, csp_std = moves("opencv")
    for k in ("k1", "cx", "cy"):       # measured 0.13 / 0.09 / 0.12 sigma
        assert ours[k] < 0.5 * ours_std[k], (k, ours[k], ours_std[k])
        assert ours[k] < csp[k], (k, ours[k], csp[k])
    assert csp["cy"] > 1.0 * csp_std["cy"], (csp["cy"], csp_std["cy"])     # measured 1.52 sigma (0.80 px)

def test_apply_vertical_tail_moves_light_up_and_keeps_its_total():
    from sightline.synth.psf import VERTICAL_TAIL_PX, apply_vertical_tail

    img = np.zeros((60, 20))
    img[40, 10] = 1.0
    out = apply_vertical_tail(img, 0.3)
    d = np.arange(1, int(np.ceil(5 * VERTICAL_TAIL_PX)) + 1)
    mean_d = np.sum(d * np.exp(-d / VERTICAL_TAIL_PX)) / np.sum(np.exp(-d / VERTICAL_TAIL_PX))
    assert out.sum() == pytest.approx(1.0)
    assert out[40, 10] == pytest.approx(0.7) and out[41:].sum() == pytest.approx(0.0, abs=1e-12)
    rows = np.arange(60)
    assert np.sum(out.sum(axis=1) * rows) == pytest.approx(40 - 0.3 * mean_d)   # the centroid moved up
    assert np.array_equal(apply_vertical_tail(img, 0.0), img)
    for bad in (-0.1, 1.0, np.nan):
        with pytest.raises(SightlineError):
            apply_vertical_tail(img, bad)


def test_tone_curve_maps_the_linear_render_and_keeps_a_symmetric_corner():
    cam = CameraModel.create("opencv5", (320, 240), fx=300.0, fy=300.0, cx=160.0, cy=120.0)
    board = Checkerboard(5, 4, 30.0)
    pose = random_views(cam, board, 1, seed=2, fill=(0.6, 0.8))[0]
    b = render_target(cam, pose, board, blur=0.8, seed=3, tone_gamma=1.8, dtype=np.float64)
    lin = render_target(cam, pose, board, blur=0.8, seed=3, dtype=np.float64)
    assert np.allclose(b, 255 * (lin / 255) ** (1 / 1.8))
    with pytest.raises(SightlineError):
        render_target(cam, pose, board, tone_gamma=0.0)
    # a tone curve alone leaves an X-junction point-symmetric: the corners stay where they were
    _, truth = true_pixels(cam, pose, board)
    det = detect_chessboard(render_target(cam, pose, board, blur=0.8, noise=0.5, seed=3, tone_gamma=1.8), board)
    assert np.abs(det.pixels - truth[det.ids]).max() < 0.03


def test_renderer_reproduces_the_issue_sets_difference():
    """Coma 1.2 px + tone curve 1.8 + a 30 % upward tail: ours − cornerSubPix as on Bouguet's set.

    The real set (docs/benchmarks.md §7, not in shared/data): radial +0.06 px at r < 100 px growing to
    +0.47 at 200–300, and −0.21 px in y everywhere.
    """
    cam = CameraModel.create("opencv5", (640, 480), fx=657.0, fy=657.0, cx=303.0, cy=242.6, k1=-0.254, k2=0.12)
    board = Checkerboard(13, 12, 30.0)
    centre = np.array([303.0, 242.6])
    rows = []
    for k, pose in enumerate(random_views(cam, board, 4, seed=3, fill=(0.6, 0.9), margin=8.0)):
        img = render_target(cam, pose, board, supersample=4, blur=0.8, noise=1.0, seed=k, coma=1.2,
                            vertical_tail=0.3, tone_gamma=1.8)
        seed = detect_chessboard(img, board, refine="none")
        ours = detect_chessboard(img, board)
        csp = refine_opencv(img, seed.pixels, half=5)[np.searchsorted(seed.ids, ours.ids)]
        rows.append(np.column_stack([csp, ours.pixels - csp]))
    a = np.concatenate(rows)
    u = a[:, :2] - centre
    r = np.linalg.norm(u, axis=1)
    radial = np.sum(a[:, 2:] * u, axis=1) / r
    assert -0.3 < a[:, 3].mean() < -0.15                      # real: −0.21
    assert 0.02 < radial[r < 100].mean() < 0.12               # real: +0.06
    assert 0.28 < radial[(r >= 200) & (r < 300)].mean() < 0.6  # real: +0.47


def test_interlaced_field_offset_render():
    """``render_target(field_offset=d)``: the odd rows are those of a camera whose rows sit d px lower
    (its principal point d px higher), the even rows those of the plain camera (docs/benchmarks.md §7)."""
    from sightline.synth import render_coverage

    cam = CameraModel.create("opencv5", (160, 120), fx=150.0, fy=150.0, cx=80.0, cy=60.0, k1=-0.2)
    pose = random_views(cam, BOARD, 1, seed=4, fill=(0.6, 0.8), margin=4.0)[0]
    d = -0.2
    interlaced = render_coverage(cam, pose, BOARD, supersample=3, field_offset=d)
    plain = render_coverage(cam, pose, BOARD, supersample=3)
    moved = render_coverage(CameraModel.create("opencv5", (160, 120), fx=150.0, fy=150.0, cx=80.0, cy=60.0 - d, k1=-0.2),
                            pose, BOARD, supersample=3)
    assert np.array_equal(interlaced[0::2], plain[0::2])
    assert np.abs(interlaced[1::2] - moved[1::2]).max() < 2e-3      # the ray tables' interpolation apart
    assert np.abs(interlaced[1::2] - plain[1::2]).max() > 0.05
    # with blur: each field is blurred as a whole image before the rows are interleaved
    opts = dict(supersample=3, blur=0.8, dtype=np.float64)
    blurred = render_target(cam, pose, BOARD, field_offset=d, **opts)
    moved_cam = CameraModel.create("opencv5", (160, 120), fx=150.0, fy=150.0, cx=80.0, cy=60.0 - d, k1=-0.2)
    assert np.array_equal(blurred[0::2], render_target(cam, pose, BOARD, **opts)[0::2])
    assert np.abs(blurred[1::2] - render_target(moved_cam, pose, BOARD, **opts)[1::2]).max() < 0.5   # grey levels
    with pytest.raises(SightlineError):
        render_coverage(cam, pose, BOARD, field_offset=1.5)


def test_apply_coma_tail_growth_widens_the_tail_off_axis_and_keeps_the_centroid():
    yy, xx = np.mgrid[0:201, 0:281]
    spreads = []
    for x, y in ((160, 110), (260, 185)):                # 20 px and 146 px from the centre (140, 100)
        img = np.zeros((201, 281))
        img[y, x] = 1.0
        out = apply_coma(img, 0.8, 0.3, 0.0, tail_growth=0.01)
        c = np.array([(out * xx).sum(), (out * yy).sum()]) / out.sum()
        np.testing.assert_allclose(c, [x, y], atol=0.03)
        spreads.append(np.sqrt((out * ((xx - c[0]) ** 2 + (yy - c[1]) ** 2)).sum() / out.sum()))
        flat = apply_coma(img, 0.8, 0.3, 0.0)
        assert np.abs(out - flat).max() > 1e-3
    assert spreads[1] > 3 * spreads[0]
    with pytest.raises(SightlineError):
        apply_coma(np.zeros((5, 5)), 0.5, tail_growth=-0.1)


def test_apply_coma_centre_weight_grows_the_tails_light_and_keeps_the_centroid():
    yy, xx = np.mgrid[0:201, 0:281]
    near_far = []
    for x, y in ((150, 105), (260, 185)):
        img = np.zeros((201, 281))
        img[y, x] = 1.0
        out = apply_coma(img, 1.0, 0.3, 0.5, centre_weight=0.0)
        c = np.array([(out * xx).sum(), (out * yy).sum()]) / out.sum()
        np.testing.assert_allclose(c, [x, y], atol=0.03)
        np.testing.assert_allclose(out.sum(), 1.0, atol=0.01)      # a remap that magnifies resamples a point
        near_far.append(out.max())                       # the core's share of the light, roughly
    assert near_far[0] > near_far[1] + 0.1               # more of it in the tail far off axis
    with pytest.raises(SightlineError):
        apply_coma(np.zeros((5, 5)), 0.5, centre_weight=1.5)


# ------------------------------------------------------------------ an anisotropic blur (the issue set's)
def _lsf_std(img, axis):
    """Std (px) of the line spread of a straight edge image along ``axis`` (0: across rows)."""
    profile = img.astype(float).mean(axis=1 - axis)
    lsf = np.clip(np.diff(profile), 0, None)        # a step's forward difference is its kernel
    x = np.arange(len(lsf))
    mu = (x * lsf).sum() / lsf.sum()
    return float(np.sqrt(((x - mu) ** 2 * lsf).sum() / lsf.sum()))


def test_an_anisotropic_blur_renders_each_axis_its_own_width():
    """``blur=(σx, σy)`` blurs the columns and the rows apart; a pair of equal widths is the scalar blur."""
    from sightline.synth.render import sensor_response

    step = np.zeros((64, 64))
    step[:, 32:] = 200.0                         # a vertical edge: its spread is horizontal
    rng = np.random.default_rng(0)
    img = sensor_response(step, blur=(0.7, 1.0), noise=0.0, rng=rng, dtype=np.float64)
    assert abs(_lsf_std(img, 1) - 0.7) < 0.03
    img = sensor_response(step.T.copy(), blur=(0.7, 1.0), noise=0.0, rng=rng, dtype=np.float64)
    assert abs(_lsf_std(img, 0) - 1.0) < 0.03
    same = sensor_response(step, blur=(0.8, 0.8), noise=0.0, rng=rng, dtype=np.float64)
    assert np.array_equal(same, sensor_response(step, blur=0.8, noise=0.0, rng=rng, dtype=np.float64))
    for bad in ((0.5, -1.0), (1.0, 2.0, 3.0), float("nan"), "1"):
        with pytest.raises(SightlineError, match="blur"):
            sensor_response(step, blur=bad, noise=0.0, rng=rng)


def test_an_anisotropic_blur_keeps_the_corners_at_every_window():
    """The issue set's blur is 1.4 × wider vertically (docs/benchmarks.md §7, ``--lsf-axes``). A blur that
    is anisotropic but symmetric keeps an X-junction point-symmetric, so the plain fit stays on the true
    corner at every window: it is not what moves the issue set's corners with the window."""
    camera = CameraModel.create("opencv5", (640, 480), fx=657.0, fy=657.0, cx=303.0, cy=242.6, k1=-0.254, k2=0.12)
    board = Checkerboard(13, 12, 30.0)
    errors = {3: [], 10: []}
    for k, pose in enumerate(random_views(camera, board, 3, seed=3, fill=(0.6, 0.9), margin=8.0)):
        img = render_target(camera, pose, board, supersample=6, blur=(0.7, 1.0), noise=1.0, seed=k)
        truth = true_pixels(camera, pose, board)[1]
        det = detect_chessboard(img, board)
        grid = det.pixels.reshape(board.rows, board.cols, 2)
        du, dv = _edge_directions(grid)
        for w in errors:
            fitted, ok, _ = refine_saddle(img, det.pixels, du, dv, half=w)
            errors[w].append((fitted - truth[det.ids])[ok])
    mean = {w: np.concatenate(e).mean(axis=0) for w, e in errors.items()}
    for w in errors:
        assert np.abs(mean[w]).max() < 0.01, (w, mean[w])
    assert np.abs(mean[10] - mean[3]).max() < 0.01


# ------------------------------------------------------------------ a tail in any direction
@pytest.mark.parametrize("angle", [0.0, 40.0, 90.0, 215.0])
def test_apply_tail_moves_the_centroid_along_its_direction_and_keeps_the_light(angle):
    from sightline.synth.psf import apply_tail, tail_mean_distance

    img = np.zeros((61, 61))
    img[30, 30] = 1.0
    out = apply_tail(img, 0.3, 2.0, angle)
    assert out.sum() == pytest.approx(1.0)
    assert out.min() > -1e-12 and 0.7 - 1e-12 < out[30, 30] < 0.7 + 0.3 * 0.5   # the source keeps the rest
    yy, xx = np.mgrid[0:61, 0:61]
    centroid = np.array([np.sum(out * xx), np.sum(out * yy)]) - 30.0
    a = np.radians(angle)
    assert np.allclose(centroid, 0.3 * tail_mean_distance(2.0) * np.array([np.sin(a), -np.cos(a)]), atol=1e-9)
    # the light lies on the source's side of the line through it perpendicular to the tail
    assert np.sum(out * ((xx - 30) * np.sin(a) - (yy - 30) * np.cos(a) < -0.75)) < 1e-12


def test_a_tail_in_the_render_moves_the_plain_fit_with_the_window_towards_it():
    """The issue set's per-view window shift follows the board's rotation (docs/benchmarks.md §7); a
    tail of fixed direction makes that class of effect in the renderer: wider windows see more of it."""
    from sightline.synth.psf import apply_tail

    camera = CameraModel.create("opencv5", (640, 480), fx=657.0, fy=657.0, cx=319.5, cy=239.5)
    board = Checkerboard(13, 12, 30.0)
    pose = random_views(camera, board, 1, seed=3, fill=(0.6, 0.9), margin=8.0)[0]
    shifts = {}
    for angle in (None, 0.0, 90.0):
        img = render_target(camera, pose, board, supersample=4, blur=0.8, noise=0.5, seed=0,
                            tail=None if angle is None else (0.3, 3.0, angle))
        det = detect_chessboard(img, board)
        grid = det.pixels.reshape(board.rows, board.cols, 2)
        du, dv = _edge_directions(grid)
        shifts[angle] = (refine_saddle(img, det.pixels, du, dv, half=10)[0]
                         - refine_saddle(img, det.pixels, du, dv, half=3)[0]).mean(axis=0)
    assert np.abs(shifts[None]).max() < 0.01                        # no tail: the window does not matter
    assert shifts[0.0][1] < -0.02 and abs(shifts[0.0][1]) > abs(shifts[0.0][0])      # up: towards −y
    assert shifts[90.0][0] > 0.03 and shifts[90.0][0] > abs(shifts[90.0][1])         # right: towards +x
    with pytest.raises(SightlineError, match="tail"):
        render_target(camera, pose, board, tail=(0.3, 3.0))
    for bad in ((1.0, 2.0, 0.0), (0.3, 0.0, 0.0), (0.3, 2.0, np.inf)):
        with pytest.raises(SightlineError, match="tail"):
            apply_tail(np.zeros((5, 5)), *bad)
