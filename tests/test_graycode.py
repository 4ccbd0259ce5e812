"""Gray-code decoding (opencv-graycode layout): exact codes through a synthetic camera, masks, bad input, real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sightline.detect.graycode import (NOT_LIT, OUT_OF_RANGE, SATURATED, UNRELIABLE, VALID, CaptureLayoutError,
                                       decode_capture, decode_graycode, graycode_bits, graycode_frame_count,
                                       graycode_patterns)
from sightline.errors import ImageReadError, SightlineError

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "procam-graycode"
PROJ = (100, 60)


def camera_frames(proj=PROJ, shape=(90, 120), seed=0):
    """Frames as a camera sees them: projector pixel (col, row) = floor of an affine map of the camera pixel,
    contrast 30..200 grey levels plus noise; a dark band (unlit) and a saturated block."""
    rng = np.random.default_rng(seed)
    big = tuple(2 ** b for b in graycode_bits(proj))          # same bit counts; codes past the projector exist
    pats = graycode_patterns(big).astype(float) / 255
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    col = np.floor(0.8 * xx + 0.1 * yy + 5).astype(int)
    row = np.floor(0.05 * xx + 0.55 * yy + 3).astype(int)
    inside = (col < proj[0]) & (row < proj[1])
    lit = pats[:, row, col]
    gain = np.full((H, W), 170.0)
    gain[:, :10] = 20.0                                       # barely lit: white − black ≤ 40
    gain[:, 20:30] = 60.0                                     # lit, but the bits differ by only 60
    gain[60:70, 60:70] = 400.0                                # saturates the white (and lit pattern) frames there
    amb = 30.0
    img = amb + gain * lit + rng.normal(0, 1.0, lit.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8), col, row, inside


def test_frame_count_and_bits():
    assert graycode_bits((1024, 768)) == (10, 10) and graycode_frame_count((1024, 768)) == 42
    assert graycode_bits((1000, 700)) == (10, 10) and graycode_frame_count((3, 2)) == 2 * (2 + 1) + 2
    with pytest.raises(CaptureLayoutError):
        graycode_bits((0, 10))


def test_decode_exact_and_masks():
    frames, col, row, inside = camera_frames()
    m = decode_graycode(frames, PROJ)
    ok = m.mask
    assert ok.sum() > 0.6 * ok.size
    assert np.array_equal(m.column[ok], col[ok]) and np.array_equal(m.row[ok], row[ok])
    assert np.all(m.reason[:, :10] == NOT_LIT)
    assert np.all(m.reason[60:70, 60:70] == SATURATED)
    assert np.all(m.reason[~inside & (m.reason != NOT_LIT) & (m.reason != SATURATED) & (m.reason != UNRELIABLE)]
                  == OUT_OF_RANGE)
    assert (m.reason == OUT_OF_RANGE).any()
    assert np.isnan(m.column[~ok]).all()
    assert m.counts()["decoded"] == int(ok.sum())
    # a stricter white threshold marks more bits unreliable, never fewer
    strict = decode_graycode(frames, PROJ, white_threshold=70)
    assert np.all(strict.reason[:, 20:30] == UNRELIABLE) and np.all(m.reason[:, 20:30] != UNRELIABLE)
    q = m.quicklook()
    assert q["column"].shape == frames.shape[1:] + (3,) and q["mask"].dtype == np.uint8


def test_bad_input():
    frames, *_ = camera_frames()
    with pytest.raises(CaptureLayoutError, match="frames"):
        decode_graycode(frames[:-1], PROJ)
    with pytest.raises(CaptureLayoutError, match="frames"):       # codes of 100x60 cannot cover 300x60
        decode_graycode(frames, (300, 60))
    with pytest.raises(CaptureLayoutError, match="differ in size"):
        decode_graycode(list(frames[:-1]) + [frames[-1][:-1]], PROJ)
    with pytest.raises(SightlineError, match="threshold"):
        decode_graycode(frames, PROJ, black_threshold=300)
    with pytest.raises(SightlineError, match="threshold"):
        decode_graycode(frames, PROJ, white_threshold=-1)


def test_capture_folder(tmp_path):
    import cv2

    frames, col, row, _ = camera_frames()
    for i, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"graycode_{i:02d}.png"), f)
    m = decode_capture(tmp_path, "opencv-graycode", PROJ)
    assert np.array_equal(m.column[m.mask], col[m.mask])
    (tmp_path / f"graycode_{len(frames):02d}.png").write_bytes((tmp_path / "graycode_00.png").read_bytes())
    with pytest.raises(CaptureLayoutError, match="29 images.*needs 28"):
        decode_capture(tmp_path, "opencv-graycode", PROJ)
    with pytest.raises(ImageReadError):
        decode_capture(tmp_path / "nothing", "opencv-graycode", PROJ)
    with pytest.raises(SightlineError, match="layout"):
        decode_capture(tmp_path, "gray", PROJ)


@pytest.mark.skipif(not DATA.exists(), reason="procam-graycode data not present")
def test_real_capture_decodes_smoothly():
    m = decode_capture(DATA / "capture_0", "opencv-graycode", (1024, 768))
    ok = m.mask
    assert 0.3 < ok.mean() < 0.8
    assert 0 <= np.nanmin(m.column) and np.nanmax(m.column) <= 1023 and np.nanmax(m.row) <= 767
    # neighbouring decoded pixels differ by about one projector pixel (the codes vary smoothly)
    d = np.abs(np.diff(m.column, axis=1))
    assert np.nanmedian(d) <= 1.0 and np.nanmean(d > 5) < 0.01
    assert m.reason.max() <= OUT_OF_RANGE and (m.reason == VALID).sum() == ok.sum()


def test_sightline_layout(tmp_path):
    from sightline.detect.fringe import PatternSet
    from sightline.io.capture import write_capture

    ps = PatternSet(64, 48, steps=4, period=16.0, gamma_levels=0)
    # the camera sees the projector image itself at 1:1, dimmed and offset (column = x, row = y)
    frames = {n: (ps.image(n).astype(float) * 0.7 + 20) for n in ps.frame_names}
    write_capture(tmp_path, {"cam0": frames}, ps.to_dict())
    m = decode_capture(tmp_path, "sightline", (64, 48))
    yy, xx = np.mgrid[0:48, 0:64]
    ok = m.mask
    assert ok.mean() > 0.9 and m.layout == "sightline"
    assert np.abs(m.column[ok] - xx[ok]).max() < 0.3 and np.abs(m.row[ok] - yy[ok]).max() < 0.3
    with pytest.raises(CaptureLayoutError, match="64x48"):
        decode_capture(tmp_path, "sightline", (100, 48))
