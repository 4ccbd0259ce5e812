"""Cross-validation verdict and the difference of two calibrations (sightline.calibrate.crossval)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.calibrate.crossval import CalibrationMismatchError, cross_validate, diff, split_halves
from sightline.cli import main
from sightline.models import CameraModel
from sightline.synth import random_views, synthetic_observations
from sightline.targets import Checkerboard

TARGET = Checkerboard(9, 6, 30.0)
#: a lens outside radial1: opencv8 with k2, k3, a rational k4 and tangential terms
OPENCV8 = CameraModel.create("opencv8", (640, 480), fx=520.0, fy=522.0, cx=322.5, cy=236.0, k1=-0.3, k2=0.12,
                             p1=0.001, p2=-0.0008, k3=-0.02, k4=0.05, k5=0.0, k6=0.0)
OPENCV5 = CameraModel.create("opencv5", (640, 480), fx=520.0, fy=522.0, cx=322.5, cy=236.0, k1=-0.28, k2=0.09,
                             p1=0.0012, p2=-0.0008, k3=0.0)
LEFT = sorted((Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard")
              .glob("left*.jpg"))


def _obs(truth, n, seed, noise):
    return synthetic_observations(truth, TARGET, random_views(truth, TARGET, n, seed), noise=noise,
                                  seed=1000 + seed)[0]


def test_split_is_interleaved_and_deterministic():
    obs = _obs(OPENCV5, 11, 1, 0.1)
    a, b = split_halves(obs)
    assert [v.name for v in a.views] == [obs.views[i].name for i in range(0, 11, 2)]
    assert [v.name for v in b.views] == [obs.views[i].name for i in range(1, 11, 2)]


def test_diff_of_itself_and_of_a_changed_lens():
    cal = calibrate_camera(_obs(OPENCV5, 12, 2, 0.2), "opencv5", fix=("k3",))
    same = diff(cal, cal)
    assert same.diff_rms_px < 1e-9 and same.p_value > 0.5 and same.expected_rms_px > 0
    # a principal-point shift is (mostly) a rotation of the camera frame: the aligned diff absorbs it
    shifted = cal.model.replace(cx=cal.model.get("cx") + 3.0)
    from sightline.calibrate.uncertainty import solve_covariance

    sc = solve_covariance(cal)
    moved = type(sc)(shifted, sc.names, sc.covariance, sc.rvecs, sc.tvecs, sc.gain, sc.conditional, sc.sigma)
    assert diff(cal, moved).diff_rms_px < 0.5
    # a changed k1 is not a rotation
    bent = type(sc)(cal.model.replace(k1=cal.model.get("k1") + 0.02), sc.names, sc.covariance, sc.rvecs, sc.tvecs,
                    sc.gain, sc.conditional, sc.sigma)
    r = diff(cal, bent, distance=1000.0)
    assert r.diff_rms_px > 0.5 and r.p_value < 0.01 and r.ratio > r.ratio_threshold
    other = cal.model.replace(image_size=(800, 600))
    with pytest.raises(CalibrationMismatchError):
        diff(cal, type(sc)(other, sc.names, sc.covariance, sc.rvecs, sc.tvecs, sc.gain, sc.conditional, sc.sigma))


def test_expected_difference_is_calibrated():
    """With the right model, the halves' difference is what the noise predicts: mean(ratio²) ≈ 1 over seeds."""
    r2 = []
    for seed in range(8):
        cv = cross_validate(_obs(OPENCV5, 16, seed, 0.2), "opencv5", fix=("k3",), grid=(8, 6))
        assert cv.verdict == "consistent", cv.reason
        r2.append(cv.ratio**2)
    assert 0.4 < np.mean(r2) < 1.8, r2


def test_too_few_views():
    cv = cross_validate(_obs(OPENCV5, 8, 3, 0.2), "opencv5", fix=("k3",))
    assert cv.verdict == "too-few-views" and cv.diff_rms_px is None and "5" in cv.reason


@pytest.mark.slow
def test_wrong_model_is_found_over_seeds():
    """opencv8 truth: radial1 gives model-error, opencv8 consistent, over 20 seeds with at most one wrong verdict."""
    wrong = []
    for seed in range(20):
        obs = _obs(OPENCV8, 20, seed, 0.1)
        for model, expected in (("radial1", "model-error"), ("opencv8", "consistent")):
            v = cross_validate(obs, model, grid=(8, 6)).verdict
            if v != expected:
                wrong.append((seed, model, v))
    assert len(wrong) <= 1, wrong


@pytest.mark.skipif(len(LEFT) < 10, reason="shared OpenCV left images not found")
def test_opencv_left_images():
    from sightline.detect import detect_images

    obs = detect_images(LEFT, TARGET)
    good = cross_validate(obs, "opencv5", fix=("k3",))
    assert good.verdict == "consistent", good.reason
    bad = cross_validate(obs, "pinhole")
    assert bad.verdict == "model-error", bad.reason
    assert bad.ratio > 5 and bad.residual_sigma_ratio > 5


# ------------------------------------------------------------------------------------------ CLI
def test_cli_cross_validate_and_diff(tmp_path, capsys):
    from sightline.io import write_observations

    obs = _obs(OPENCV5, 12, 4, 0.2)
    p = tmp_path / "obs.json"
    write_observations(p, obs)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["calibrate", str(p), "--fix", "k3", "-o", str(a), "--cross-validate", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    cv = d["cross_validation"]
    assert set(cv) >= {"diff_rms_px", "expected_rms_px", "ratio", "verdict"}
    assert cv["verdict"] == "consistent"
    assert main(["calibrate", str(p), "--model", "radial1", "-o", str(b)]) == 0
    capsys.readouterr()
    assert main(["diff", str(a), str(b), "--json", "--plot", str(tmp_path / "d.png")]) == 0
    dd = json.loads(capsys.readouterr().out)
    assert dd["diff_rms_px"] > 0 and dd["expected_rms_px"] > 0 and (tmp_path / "d.png").exists()
    assert main(["calibrate", str(p), "--fix", "k3", "-o", str(a), "--cross-validate"]) == 0
    assert "cross-validation: consistent" in capsys.readouterr().out
    # mismatched cameras, bad distance: one error line, exit 2
    other = json.loads(b.read_text())
    other["image_size"] = [800, 600]
    c = tmp_path / "c.json"
    c.write_text(json.dumps(other))
    for args in (["diff", str(a), str(c)], ["diff", str(a), str(b), "--distance", "0"]):
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ")
