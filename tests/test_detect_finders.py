"""Finder chain (classic -> SB variants), per-view finder records in observation files, board-size
checks on real images, and ``jobs`` (parallel detection identical to serial)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import sightline.detect.chessboard as chessboard
from sightline.detect import detect_chessboard, detect_images
from sightline.errors import SightlineError, TargetNotFoundError
from sightline.io import read_observations, write_observations
from sightline.models import CameraModel
from sightline.synth import random_views, render_target
from sightline.targets import Checkerboard

DATA = Path(__file__).parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
LEFT = sorted(DATA.glob("left*.jpg"))
needs_real = pytest.mark.skipif(len(LEFT) != 13, reason=f"real stereo chessboard images not found in {DATA}")

CAMERA = CameraModel.create("opencv5", (400, 300), fx=380.0, fy=382.0, cx=201.0, cy=148.5, k1=-0.2, k2=0.05)
BOARD = Checkerboard(8, 5, 25.0)


@pytest.fixture(scope="module")
def image():
    pose, = random_views(CAMERA, BOARD, 1, seed=3, fill=(0.55, 0.7), margin=12.0)
    img = render_target(CAMERA, pose, BOARD, supersample=4, blur=1.0, dtype=np.float64)
    return np.clip(np.rint(img + np.random.default_rng(0).normal(0, 1.0, img.shape)), 0, 255).astype(np.uint8)


def test_a_grid_rejected_by_our_checks_falls_through_to_sb(image, monkeypatch):
    real = cv2.findChessboardCorners

    def shuffled(img, size, flags=0):      # a classic grid with a skipped square: two corners swapped
        ok, c = real(img, size, flags=flags)
        c = c.copy()
        c[[3, 4]] = c[[4, 3]]
        return ok, c

    monkeypatch.setattr(chessboard.cv2, "findChessboardCorners", shuffled)
    det = detect_chessboard(image, BOARD)
    assert det.finder == "sb" and len(det) == BOARD.n_features
    assert det.finder_rejections[0][0] == "classic" and "irregular" in det.finder_rejections[0][1]
    with pytest.raises(TargetNotFoundError, match="classic: corner grid is irregular"):
        detect_chessboard(image, BOARD, finder="classic")
    assert detect_chessboard(image, BOARD, finder="sb").finder_rejections == ()


def test_every_finder_reason_is_kept_when_all_fail(image):
    with pytest.raises(TargetNotFoundError) as exc:
        detect_chessboard(image, Checkerboard(8, 4, 25.0))
    assert "inside a larger board" in str(exc.value)


def test_observation_files_record_the_finder_and_old_files_still_read(image, tmp_path):
    for k in range(2):
        cv2.imwrite(str(tmp_path / f"v{k}.png"), image)
    obs = detect_images([tmp_path / "v0.png", tmp_path / "v1.png"], BOARD, finder="sb")
    assert obs.views[0].detection == {"finder": "sb", "refine": "sightline", "finder_rejections": []}
    path = write_observations(tmp_path / "obs.json", obs)
    back = read_observations(path)
    assert back.views[1].detection["finder"] == "sb"
    doc = json.loads(path.read_text())
    for v in doc["views"]:
        del v["detection"]                      # a file from before the finder was recorded
    (tmp_path / "old.json").write_text(json.dumps(doc))
    old = read_observations(tmp_path / "old.json")
    assert old.views[0].detection is None
    np.testing.assert_array_equal(old.views[0].pixels, obs.views[0].pixels)


@needs_real
def test_a_bigger_spec_than_the_board_is_rejected_not_invented():
    """checkerboard:9x7 on the 9x6 board: SB finds 9x7 on some views by running a row along the
    board's border (T-junctions, not X-junctions) on left01 and left03 (59 points before); they
    must be rejected. (Only those two: a view where no finder finds anything costs ~5 s of SB
    exhaustive search.)"""
    target = Checkerboard(9, 7, 30.0)
    for p in (DATA / "left01.jpg", DATA / "left03.jpg"):
        with pytest.raises(TargetNotFoundError, match="not found"):
            detect_chessboard(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), target)
    with pytest.raises(TargetNotFoundError):
        detect_images([DATA / "left01.jpg"], target)


@needs_real
def test_parallel_detection_equals_serial():
    target = Checkerboard(9, 6, 30.0)
    paths = LEFT[:4] + [DATA / "missing.jpg"]
    seen = []
    serial = detect_images(paths, target)
    par = detect_images(paths, target, jobs=2, progress=lambda i, n, name: seen.append((i, n)))
    assert sorted(seen) == [(i, 5) for i in range(1, 6)]
    assert [v.name for v in par.views] == [v.name for v in serial.views]
    for a, b in zip(serial.views, par.views):
        np.testing.assert_array_equal(a.pixels, b.pixels)
        assert a.detection == b.detection
    assert par.rejected == serial.rejected
    with pytest.raises(SightlineError, match="jobs must be"):
        detect_images(paths, target, jobs=0)


def test_the_cli_says_when_the_classic_finder_failed_on_most_views(image, tmp_path, monkeypatch, capsys):
    from sightline.cli import main

    real = cv2.findChessboardCorners

    def shuffled(img, size, flags=0):      # every classic grid irregular, as on the issue-12 set
        ok, c = real(img, size, flags=flags)
        c = c.copy()
        c[[3, 4]] = c[[4, 3]]
        return ok, c

    monkeypatch.setattr(chessboard.cv2, "findChessboardCorners", shuffled)
    files = []
    for k in range(3):
        files.append(tmp_path / f"v{k}.png")
        cv2.imwrite(str(files[-1]), image)
    spec = "checkerboard:8x5:25"
    assert main(["detect", *map(str, files), "--target", spec, "-o", str(tmp_path / "a.json")]) == 0
    err = capsys.readouterr().err
    assert "note: OpenCV's classic finder failed on 3 of 3 views" in err and "--finder sb" in err
    assert main(["detect", *map(str, files), "--target", spec, "--finder", "sb", "-o", str(tmp_path / "b.json")]) == 0
    assert "note:" not in capsys.readouterr().err
    monkeypatch.setattr(chessboard.cv2, "findChessboardCorners", real)
    assert main(["detect", *map(str, files), "--target", spec, "-o", str(tmp_path / "c.json")]) == 0
    assert "note:" not in capsys.readouterr().err
