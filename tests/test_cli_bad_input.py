"""Bad input never gives a traceback: one ``error:`` line, exit code 2, no partial output (CLI.md).

Fast: observations come straight from projection (no rendering), images are tiny synthetic files.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from sightline.cli import main
from sightline.errors import FileFormatError, OutputWriteError, ShapeError, TargetSpecError
from sightline.io import atomic_write_json, read_camera, read_observations, write_camera, write_observations
from sightline.observations import Observations, View
from sightline.synth import default_camera, default_target, synthetic_observations
from sightline.synth.views import random_views
from sightline.targets import Checkerboard, target_from_dict

UNWRITABLE = "/proc/sightline-test/x.json"     # /proc refuses new entries even for root


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def one_error_line(err: str) -> str:
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) >= 1 and lines[-1].startswith("error: "), err
    assert not any(l.startswith("error: ") for l in lines[:-1]), err
    return lines[-1]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_input")
    cam, target = default_camera(), default_target()
    obs, _ = synthetic_observations(cam, target, random_views(cam, target, 5, seed=3), noise=0.1, seed=3)
    write_observations(d / "obs.json", obs)
    write_camera(d / "cam.json", cam)
    return d


# ------------------------------------------------------------------------------ unwritable output
@pytest.mark.parametrize("verb", ["calibrate", "export", "convert-model"])
def test_unwritable_output_is_exit_2(files, tmp_path, capsys, verb):
    argv = {"calibrate": ["calibrate", files / "obs.json", "--fix", "k3", "-o", UNWRITABLE],
            "export": ["export", files / "cam.json", "--format", "opencv-yaml", "-o", UNWRITABLE],
            "convert-model": ["convert-model", files / "cam.json", "--to", "radial2", "--grid", "5",
                              "-o", UNWRITABLE]}[verb]
    rc, _, err = run(argv, capsys)
    assert rc == 2
    assert one_error_line(err) .startswith(f"error: cannot write {UNWRITABLE}")   # the path asked for, not a temp file


def test_output_below_a_file(files, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    rc, _, err = run(["export", files / "cam.json", "--format", "ros", "-o", tmp_path / "afile" / "x.yaml"], capsys)
    assert rc == 2 and "a file is in the way" in one_error_line(err)


def test_unwritable_output_folder_is_exit_2(capsys):
    rc, _, err = run(["synth", "checkerboard", "--out", "/proc/sightline-test", "--views", "1"], capsys)
    assert rc == 2
    one_error_line(err)


def test_atomic_write_names_the_target_and_stays_an_oserror(tmp_path):
    with pytest.raises(OutputWriteError, match="cannot write /proc/") as exc:
        atomic_write_json(UNWRITABLE, {"a": 1})
    assert isinstance(exc.value, OSError)       # callers catching OSError keep working


def test_report_folder_checked_before_the_camera_file(files, tmp_path, capsys):
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", files / "obs.json", "--fix", "k3", "-o", out, "--report", "/proc/sightline-rep"],
                     capsys)
    assert rc == 2 and "cannot create folder /proc/sightline-rep" in one_error_line(err)
    assert not out.exists()


# ------------------------------------------------------------------------------ calibrate
def test_every_intrinsic_fixed_writes_a_readable_file(files, tmp_path, capsys):
    """Poses only: the covariance over the (zero) free intrinsics is 0x0, written as [] and read back."""
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", files / "obs.json", "--model", "pinhole", "--fix", "fx,fy,cx,cy,skew", "-o", out],
                     capsys)
    assert rc == 0, err
    cf = read_camera(out)
    assert cf.covariance["matrix"].shape == (0, 0)
    assert len(cf.views) == 5


def _obs_doc(files):
    return json.loads((files / "obs.json").read_text())


@pytest.mark.parametrize("change, message", [
    (lambda d: d.__setitem__("image_size", [640]), "image_size must be"),
    (lambda d: d.__setitem__("image_size", [-640, 0]), "image_size must be"),
    (lambda d: d.__setitem__("image_size", None), "image_size must be"),
    (lambda d: d["views"][0]["pixels"][0].__setitem__(0, float("nan")), "finite"),
    (lambda d: d["views"][0]["ids"].__setitem__(0, 1000), r"outside the target's 0\.\.53"),
    (lambda d: d["views"][0]["ids"].__setitem__(0, -5), "outside the target"),
    (lambda d: d["views"][0]["ids"].__setitem__(0, 0.5), "whole numbers"),
    (lambda d: d.__setitem__("image_size", [64, 48]), r"pixel\(s\) outside the 64x48 image"),
    (lambda d: d["views"][0]["pixels"][0].__setitem__(1, -20.0), r"1 pixel\(s\) outside the"),
    (lambda d: d.__delitem__("target"), "missing key 'target'"),
    (lambda d: d["target"].__setitem__("square", -3), "positive length"),
    (lambda d: d["target"].__setitem__("cols", 1), "at least 2x2"),
])
def test_malformed_observations(files, tmp_path, capsys, change, message):
    d = _obs_doc(files)
    d["views"][0]["ids"] = list(d["views"][0]["ids"])
    change(d)
    p = tmp_path / "obs.json"
    p.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match=message):
        read_observations(p)
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", p, "-o", out], capsys)
    assert rc == 2 and str(p) in one_error_line(err)
    assert not out.exists()


def test_targets_and_views_validate_themselves():
    with pytest.raises(TargetSpecError, match="at least 2x2"):
        Checkerboard(1, 6, 30.0)
    with pytest.raises(TargetSpecError, match="positive length"):
        target_from_dict({"kind": "dots", "cols": 5, "rows": 5, "pitch": 0.0})
    with pytest.raises(ShapeError, match="finite"):
        View("v", [0, 1], [[0.0, 1.0], [np.inf, 2.0]])
    with pytest.raises(ShapeError, match="outside the target"):
        Observations(Checkerboard(3, 3, 1.0), (64, 48), [View("v", [0, 9], [[0.0, 1.0], [1.0, 2.0]])])
    assert len(View("v", [], []).pixels) == 0          # a view with no features is still a view


# ------------------------------------------------------------------------------ calibrate-rig, center
@pytest.fixture(scope="module")
def small_images(tmp_path_factory):
    d = tmp_path_factory.mktemp("small_images")
    for name, (w, h) in {"a.png": (640, 480), "b.png": (640, 480), "c.png": (320, 240)}.items():
        cv2.imwrite(str(d / name), np.full((h, w), 128, np.uint8))
    return d


@pytest.mark.parametrize("extra, message", [
    (["--cameras", "", "--world-images", ""], "names no camera file"),
    (["--quarter-turns", "x,1"], "--quarter-turns takes whole numbers"),
    (["--names", "left"], "--names has 1 entries for 2 cameras"),
    (["--names", "left,left"], "camera names repeat"),
])
def test_calibrate_rig_bad_lists(files, small_images, tmp_path, capsys, extra, message):
    argv = ["calibrate-rig", "--cameras", f"{files / 'cam.json'},{files / 'cam.json'}",
            "--world-images", f"{small_images / 'a.png'},{small_images / 'b.png'}", "-o", tmp_path / "rig.json"]
    for i in range(0, len(extra), 2):                     # later options override earlier ones
        argv += extra[i:i + 2]
    rc, _, err = run(argv, capsys)
    assert rc == 2 and message in one_error_line(err)
    assert not (tmp_path / "rig.json").exists()


def test_calibrate_rig_image_of_another_size(files, small_images, tmp_path, capsys):
    rc, _, err = run(["calibrate-rig", "--cameras", files / "cam.json", "--world-images", small_images / "c.png",
                      "-o", tmp_path / "rig.json"], capsys)
    assert rc == 2 and "is 320x240 but camera" in one_error_line(err)


def test_calibrate_rig_library_checks_names():
    from sightline.calibrate.rig import calibrate_rig
    from sightline.errors import SightlineError

    with pytest.raises(SightlineError, match="at least one camera"):
        calibrate_rig([], [], default_target())
    cam = default_camera()
    v = View("v", [0, 1], [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(SightlineError, match="1 names for 2 cameras"):
        calibrate_rig([cam, cam], [v, v], default_target(), names=["a"])


CENTER = ["--near-distance", "175", "--far-distance", "4500"]


@pytest.mark.parametrize("args, message", [
    (["a.png", "b.png", "b.png", "--angles", "x,1,2"], "--angles takes numbers"),
    (["a.png", "b.png", "b.png", "--angles", "0,10,20", "--near-rows", "1.5,3"], "0 <= LO < HI <= 1"),
    (["a.png", "b.png", "b.png", "--angles", "0,10,20", "--far-rows", "0.4,0.1"], "0 <= LO < HI <= 1"),
    (["a.png", "b.png", "c.png", "--angles", "0,10,20"], "the images differ in size"),
    (["a.png", "b.png", "b.png", "--angles", "0,10,20", "--camera", "BIG"], "calibrated at 1280x960"),
])
def test_center_bad_input(files, small_images, tmp_path, capsys, args, message):
    big = tmp_path / "big.json"
    write_camera(big, default_camera().replace(image_size=(1280, 960)))
    argv = ["center"] + [small_images / a if a.endswith(".png") else (big if a == "BIG" else a) for a in args] + CENTER
    rc, _, err = run(argv, capsys)
    assert rc == 2 and message in one_error_line(err)


# ------------------------------------------------------------------------------ detect
def test_detect_folder_as_image_is_named(small_images, tmp_path, capsys):
    (tmp_path / "folder.png").mkdir()
    out = tmp_path / "obs.json"
    rc, _, err = run(["detect", tmp_path / "folder.png", "--target", "checkerboard:9x6:30", "-o", out], capsys)
    assert rc == 2 and "a folder, not an image file" in one_error_line(err)
    assert not out.exists()


def test_options_scheimpflug_would_ignore_are_errors(files, tmp_path, capsys):
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", files / "obs.json", "--model", "scheimpflug", "--fix", "k3", "--loss", "huber",
                      "-o", out], capsys)
    assert rc == 2 and "--fix, --loss do not apply to --model scheimpflug" in one_error_line(err)
    rc, _, err = run(["calibrate", files / "obs.json", "--tilt-guess-deg", "2", "0", "-o", out], capsys)
    assert rc == 2 and "--tilt-guess-deg applies to --model scheimpflug only" in one_error_line(err)
    assert not out.exists()


@pytest.mark.parametrize("fx", [0.0, -600.0])
def test_camera_file_with_a_non_positive_focal_length(files, tmp_path, capsys, fx):
    d = json.loads((files / "cam.json").read_text())
    d["parameters"]["fx"] = fx
    p = tmp_path / "cam.json"
    p.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match="fx must be a positive focal length"):
        read_camera(p)
    rc, _, err = run(["convert-model", p, "--to", "radial2", "-o", tmp_path / "out.json"], capsys)
    assert rc == 2 and err.count("\n") == 1            # one line, no RuntimeWarning spam


def test_calibrate_several_json_inputs(files, tmp_path, capsys):
    # several observations files are a batch now (one camera each, docs/dask.md): the same file twice
    # would write one camera file twice; a .json among images is still refused
    rc, _, err = run(["calibrate", files / "obs.json", files / "obs.json", "-o", tmp_path / "c.json"], capsys)
    assert rc == 2 and "observations files' names repeat" in one_error_line(err)
    rc, _, err = run(["calibrate", files / "obs.json", tmp_path / "a.png", "-o", tmp_path / "c.json"], capsys)
    assert rc == 2 and "observations files (.json) or images, not both" in one_error_line(err)


def test_unreadable_images_among_good_ones_give_one_clean_warning_each(tmp_path, capsys):
    """Chessboard and dot-grid detection list the same reasons, without the path twice."""
    from sightline.detect import detect_images
    from sightline.targets import parse_target

    (tmp_path / "junk.png").write_text("not an image")
    (tmp_path / "folder.png").mkdir()
    paths = [tmp_path / "junk.png", tmp_path / "folder.png", tmp_path / "missing.png"]
    for spec in ("checkerboard:9x6:30", "dots:5x5:5:2.5"):
        with pytest.raises(Exception, match=r"none of the 3 images could be read \(first: junk.png: unreadable or "
                                            r"corrupt image\)$"):
            detect_images(paths, parse_target(spec))
    from sightline.detect.images import rejection_reason
    from sightline.errors import ImageReadError

    reasons = [rejection_reason(p, ImageReadError(f"{p}: unreadable or corrupt image")) for p in paths]
    assert reasons == ["unreadable or corrupt image", "a folder, not an image file", "file not found"]
