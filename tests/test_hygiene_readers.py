"""Property tests for the remaining input readers of issue 15: Tsai's point files and capture folders.

* :func:`sightline.io.tsai_file.read_tsai_points` on generated text (numbers, NaN / Inf, words,
  wrong column counts, comments, blank lines, binary junk): finite (N, 3) and (N, 2) arrays, or a
  one-line :class:`~sightline.errors.FileFormatError` naming the file (and the line);
* Gray-code capture folders (``decode``'s input) with frames missing, duplicated, corrupt,
  truncated, resized or replaced by a folder: a decoded map or a named error;
* fringe capture folders (``scan``'s input) with frames, camera folders or the manifest broken:
  ``sightline scan`` exits 0, or 2 with one ``error:`` line, no output and the capture untouched.

Small: tiny images, at most 25 examples each.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from sightline.cli import main
from sightline.errors import FileFormatError, SightlineError

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])

# ---------------------------------------------------------------------------------------- Tsai point files
NUMBER = st.floats(-1e4, 1e4, allow_nan=False).map(lambda v: f"{v:.6g}")
TOKEN = NUMBER | st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "x", "1,2", "--", "0x10", "1e", "·"])
LINE = (st.lists(NUMBER, min_size=5, max_size=5).map(" ".join)                       # a good line
        | st.lists(TOKEN, min_size=0, max_size=7).map(" ".join)                       # anything
        | st.sampled_from(["", "   ", "# a comment", "1 2 3 4 5 # trailing comment", "\t1\t2\t3\t4\t5"]))


@FAST
@given(lines=st.lists(LINE, max_size=12), junk=st.binary(max_size=40) | st.just(b""))
def test_tsai_point_reader_finite_arrays_or_file_format_error(tmp_path, lines, junk):
    p = tmp_path / "points.dat"
    p.write_bytes("\n".join(lines).encode() + (b"\n" + junk if junk else b""))
    try:
        world, pixels = _read_points(p)
    except FileFormatError as exc:
        msg = str(exc)
        assert str(p) in msg and "\n" not in msg, msg
        return
    assert world.ndim == 2 and world.shape[1] == 3 and pixels.shape == (len(world), 2) and len(world) >= 1
    assert np.all(np.isfinite(world)) and np.all(np.isfinite(pixels))


def _read_points(p):
    from sightline.io.tsai_file import read_tsai_points

    return read_tsai_points(p)


@FAST
@given(rows=st.lists(st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=5, max_size=5), min_size=1, max_size=8))
def test_tsai_point_reader_round_trip(tmp_path, rows):
    p = tmp_path / "points.dat"
    p.write_text("# xw yw zw Xf Yf\n" + "".join(" ".join(repr(v) for v in r) + "\n" for r in rows))
    world, pixels = _read_points(p)
    np.testing.assert_array_equal(np.c_[world, pixels], np.array(rows))


def test_tsai_point_reader_names_the_line(tmp_path):
    p = tmp_path / "points.dat"
    p.write_text("1 2 3 4 5\n1 2 3 nan 5\n")
    with pytest.raises(FileFormatError, match=r"points.dat:2: non-finite"):
        _read_points(p)
    for bad in ("", "# only a comment\n"):
        p.write_text(bad)
        with pytest.raises(FileFormatError, match="no points"):
            _read_points(p)


# ---------------------------------------------------------------------------------------- Gray-code folders
PROJECTOR = (40, 24)


@pytest.fixture(scope="module")
def graycode_folder(tmp_path_factory):
    import cv2

    from sightline.detect.graycode import graycode_patterns

    d = tmp_path_factory.mktemp("gc")
    for i, pat in enumerate(graycode_patterns(PROJECTOR)):
        cv2.imwrite(str(d / f"frame_{i:02d}.png"), cv2.resize(pat, (30, 20), interpolation=cv2.INTER_NEAREST) // 2 + 30)
    return d


EDITS = st.sampled_from(["delete", "duplicate", "junk", "truncate", "empty", "resize", "folder", "text", "keep"])


def _break_frames(folder, edits, rng_index):
    import cv2

    files = sorted(folder.glob("*.png"))
    for k, edit in enumerate(edits):
        f = files[(rng_index + 7 * k) % len(files)]
        if not f.exists() and edit != "folder":
            continue
        if edit == "delete":
            f.unlink()
        elif edit == "duplicate":
            shutil.copy(f, folder / f"zz_extra_{k}.png")
        elif edit == "junk":
            f.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(50)))
        elif edit == "truncate":
            f.write_bytes(f.read_bytes()[:30])
        elif edit == "empty":
            f.write_bytes(b"")
        elif edit == "resize":
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(str(f), cv2.resize(img, (img.shape[1] + 3, img.shape[0])))
        elif edit == "folder":
            (folder / f"zz_dir_{k}.png").mkdir(exist_ok=True)
        elif edit == "text":
            f.write_text("not an image")


@FAST
@given(edits=st.lists(EDITS, min_size=1, max_size=3), index=st.integers(0, 100))
def test_graycode_folder_decodes_or_raises_a_named_error(graycode_folder, tmp_path, edits, index):
    from sightline.detect.graycode import decode_capture

    folder = tmp_path / f"cap{index}-{'-'.join(edits)}"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(graycode_folder, folder)
    _break_frames(folder, edits, index)
    try:
        maps = decode_capture(folder, "opencv-graycode", PROJECTOR)
    except SightlineError as exc:
        assert "\n" not in str(exc), str(exc)
        return
    assert maps.column.shape == (20, 30) or maps.column.ndim == 2


# ---------------------------------------------------------------------------------------- fringe captures (scan)
@pytest.fixture(scope="module")
def fringe_capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("sf")
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["synth", "fringe", "--out", str(d / "sf"), "--camera-size", "64x48", "--projector", "128x80",
                   "--scene", "step"])
    assert rc == 0
    return d / "sf"


CAPTURE_EDITS = st.sampled_from(["delete", "junk", "truncate", "resize", "text", "drop-camera", "manifest-junk",
                                 "manifest-frames", "manifest-period", "empty-camera", "keep"])


def _digest(root):
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(Path(root).rglob("*")) if p.is_file()}


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(edits=st.lists(CAPTURE_EDITS, min_size=1, max_size=2), index=st.integers(0, 1000))
def test_scan_on_a_broken_capture_keeps_the_contract(fringe_capture, tmp_path, edits, index):
    cap = tmp_path / f"cap{index}"
    if cap.exists():
        shutil.rmtree(cap)
    shutil.copytree(fringe_capture / "capture", cap)
    for k, edit in enumerate(edits):
        cams = sorted(p for p in cap.iterdir() if p.is_dir())
        if edit.startswith("manifest"):
            m = cap / "patterns.json"
            if edit == "manifest-junk":
                m.write_bytes(b"{\"schema\": ")
            else:
                try:
                    doc = json.loads(m.read_text())
                except ValueError:                             # an earlier edit (manifest-junk) broke it already
                    continue
                if edit == "manifest-frames":
                    doc["frames"] = doc.get("frames", [])[:2]
                else:
                    doc["period"] = -1
                m.write_text(json.dumps(doc))
            continue
        if not cams:
            continue
        cam = cams[(index + k) % len(cams)]
        if edit == "drop-camera":
            shutil.rmtree(cam)
            continue
        if edit == "empty-camera":
            for f in cam.iterdir():
                f.unlink()
            continue
        _break_frames(cam, [edit], index + k)
    out = tmp_path / f"o{index}.ply"
    if out.exists():                                           # tmp_path is shared by the examples
        out.unlink()
    before = _digest(cap)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["scan", str(fringe_capture / "rig.json"), str(cap), "-o", str(out)])
    text = err.getvalue()
    assert "Traceback" not in text
    assert _digest(cap) == before                              # the capture is never modified
    assert rc in (0, 2), (rc, text)
    if rc == 2:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        assert [ln for ln in lines if ln.startswith("error:")] == lines[-1:], text
        assert not out.exists()
