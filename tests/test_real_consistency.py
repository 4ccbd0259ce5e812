"""Which corner set is right on the real stereo images, without ground truth (issue 12, REAL-DATA.md).

Our default fit and ``cv2.cornerSubPix`` (half-window 7) on the 13 OpenCV stereo pairs (9×6, 30 mm),
judged by ``benchmarks/bench_real_detect.py``'s :func:`consistency_study` (docs/benchmarks.md
section 7, "Real-image consistency"):

* mirror / 180° invariance: both are symmetric estimators (they move < 0.005 px; an asymmetry in the
  code would show here — ``findChessboardCornersSB``'s own corners move 0.1 px), and neither depends
  on its start point by more than 0.005 px rms;
* the stereo rig from 12 pairs, the 13th pair triangulated (leave-one-out): the board comes back
  30 mm a square with both, and flatter, more rigid and with smaller epipolar errors from ours;
* the calibration residual beyond the model-free corner noise (``sqrt(σ̂² − noise²)``) is the same
  for both: an effect the two share (the board or the lens model), not a detector bias of one.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).parents[1]
DATA = ROOT / ".." / "shared" / "data" / "opencv-stereo-chessboard"
needs_real = pytest.mark.skipif(len(sorted(DATA.glob("*.jpg"))) != 26,
                                reason=f"real stereo chessboard images not found in {DATA}")


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("bench_real_detect", ROOT / "benchmarks" / "bench_real_detect.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.consistency_study(("ours default", "cornerSubPix w7"))


@needs_real
def test_both_are_mirror_rotation_and_start_point_invariant(study):
    for m in ("ours default", "cornerSubPix w7"):
        for how in ("mirror", "rot180"):
            assert study[m][how]["n_images"] == 26
            assert study[m][how]["rms_px"] < 0.005, (m, how, study[m][how])
        # start ±0.7 px away: measured rms 0.0021 px ours (its window is re-centred only after a
        # 0.25 px move), 0.0001 px cornerSubPix; both far below the corner noise (≥ 0.047 px)
        assert study[m]["start_point"]["n"] >= 26 * 50
        assert study[m]["start_point"]["rms_px"] < 0.005, (m, study[m]["start_point"])


@needs_real
def test_stereo_leave_one_out_board_is_right_and_ours_tighter(study):
    ours, csp = study["ours default"]["stereo_loo"], study["cornerSubPix w7"]["stereo_loo"]
    for s in (ours, csp):  # the scale comes back: 30 mm squares within 0.02 mm on average
        assert abs(s["square_mean_mm"]) < 0.02, s
        assert s["rigid_rms_mm"] < 0.6 and s["epipolar_rms_px"] < 0.25, s
    # measured: rigid 0.33 vs 0.44 mm, plane 0.22 vs 0.33 mm, squares 0.13 vs 0.20 mm, epipolar 0.114 vs 0.156 px
    for key in ("rigid_rms_mm", "planarity_rms_mm", "square_rms_mm", "epipolar_rms_px"):
        assert ours[key] < 0.85 * csp[key], (key, ours[key], csp[key])
    # the square length's trend from the image centre outwards: the same within the errors
    tr = {m: study[m]["stereo_loo"]["square_mean_by_radius_mm"] for m in study}
    d = [(t["200-450"][0] - t["0-100"][0], np.hypot(t["200-450"][1], t["0-100"][1])) for t in tr.values()]
    assert abs(d[0][0] - d[1][0]) < 2 * np.hypot(d[0][1], d[1][1]), d


@needs_real
def test_the_systematic_residual_is_shared(study):
    for side in ("left", "right"):
        ex = [np.sqrt(study[m][f"crossval_{side}"]["sigma_px"] ** 2 - study[m][f"crossval_{side}"]["noise_px"] ** 2)
              for m in ("ours default", "cornerSubPix w7")]
        assert 0.8 < ex[0] / ex[1] < 1.25, (side, ex)
        # ours has the lower model-free noise (measured 0.047 vs 0.079 px left, 0.052 vs 0.091 px right)
        noise = [study[m][f"crossval_{side}"]["noise_px"] for m in ("ours default", "cornerSubPix w7")]
        assert noise[0] < 0.8 * noise[1], (side, noise)
