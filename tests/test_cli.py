"""The command line: verbs, files, and bad input (one-line error, exit code 2, no partial output)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sightline.cli import main
from sightline.synth import default_camera, default_target, render_dataset
from sightline.synth.views import fronto_parallel_views

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_render")
    render_dataset(d, default_camera(), default_target(), 6, seed=11, noise=0.5, blur=0.7, supersample=3)
    return d


def test_help_is_fast_and_lists_verbs():
    out = subprocess.run([sys.executable, "-m", "sightline", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for verb in ("demo", "synth", "detect", "calibrate", "export"):
        assert verb in out.stdout


def test_detect_then_calibrate_json(rendered, tmp_path, capsys):
    obs = tmp_path / "obs.json"
    rc, _, _ = run(["detect", *sorted(rendered.glob("view_*.png")), "--target", "checkerboard:9x6:30", "-o", obs],
                   capsys)
    assert rc == 0 and json.loads(obs.read_text())["schema"] == "sightline.observations/1"
    cam = tmp_path / "cam.json"
    rc, out, _ = run(["calibrate", obs, "--model", "opencv5", "--fix", "k3", "-o", cam, "--json"], capsys)
    assert rc == 0
    d = json.loads(out)  # stdout is JSON only
    assert d["rms_px"] < 0.3
    assert abs(d["parameters"]["fx"] - default_camera().get("fx")) < 5 * d["std"]["fx"] + 0.5
    doc = json.loads(cam.read_text())
    assert doc["schema"] == "sightline.camera/1" and "provenance" in doc


def test_calibrate_images_report_and_exports(rendered, tmp_path, capsys):
    cam = tmp_path / "cam.json"
    rep = tmp_path / "report"
    rc, out, _ = run(["calibrate", *sorted(rendered.glob("view_*.png")), "--target", "checkerboard:9x6:30",
                      "-o", cam, "--report", rep], capsys)
    assert rc == 0 and "fx" in out
    for name in ("residual_scatter.png", "per_view_rms.png", "residual_vectors.png"):
        assert cv2.imread(str(rep / name)) is not None
    yml = tmp_path / "cam.yml"
    rc, _, _ = run(["export", cam, "--format", "opencv-yaml", "-o", yml], capsys)
    assert rc == 0
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat().ravel()
    fs.release()
    model = json.loads(cam.read_text())
    assert K[0, 0] == pytest.approx(model["parameters"]["fx"], rel=1e-12)
    assert dist[0] == pytest.approx(model["parameters"]["k1"], rel=1e-12)
    for fmt, name in (("ros", "ros.yaml"), ("colmap", "cameras.txt")):
        rc, _, _ = run(["export", cam, "--format", fmt, "-o", tmp_path / name], capsys)
        assert rc == 0 and (tmp_path / name).stat().st_size > 0


def _assert_bad(rc, err, output: Path, match: str):
    assert rc == 2
    lines = [line for line in err.strip().splitlines() if line.startswith("error:")]
    assert len(lines) == 1, err
    assert match in lines[0], err
    assert not output.exists()
    assert not list(output.parent.glob(f".{output.name}*"))  # no temporary left behind


def test_missing_files(tmp_path, capsys):
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", tmp_path / "nope1.jpg", tmp_path / "nope2.jpg", "--target",
                      "checkerboard:9x6:30", "-o", out], capsys)
    _assert_bad(rc, err, out, "none of the 2 images could be read (first: nope1.jpg: file not found)")


def test_missing_camera_file_for_export(tmp_path, capsys):
    out = tmp_path / "x.yml"
    rc, _, err = run(["export", tmp_path / "missing.json", "--format", "opencv-yaml", "-o", out], capsys)
    _assert_bad(rc, err, out, "not found")


def test_wrong_target_spec(rendered, tmp_path, capsys):
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", *sorted(rendered.glob("*.png")), "--target", "checkerboard:9by6:30", "-o", out],
                     capsys)
    _assert_bad(rc, err, out, "COLSxROWS")


def test_unknown_model(rendered, tmp_path, capsys):
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", *sorted(rendered.glob("*.png")), "--target", "checkerboard:9x6:30",
                      "--model", "fisheye99", "-o", out], capsys)
    _assert_bad(rc, err, out, "unknown camera model")


def test_one_corrupt_and_one_blank_image_among_good_ones(rendered, tmp_path, capsys):
    imgs = sorted(rendered.glob("view_*.png"))
    d = tmp_path / "imgs"
    d.mkdir()
    for p in imgs:
        shutil.copy(p, d / p.name)
    (d / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 50)
    cv2.imwrite(str(d / "blank.png"), np.full((480, 640), 200, np.uint8))
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", *sorted(d.glob("*.png")), "--target", "checkerboard:9x6:30", "-o", out], capsys)
    assert rc == 0, err
    assert "corrupt.png" in err and "blank.png" in err and "warning:" in err
    doc = json.loads(out.read_text())
    assert len(doc["views"]) == len(imgs)
    assert {r["name"] for r in doc["rejected"]} == {"corrupt.png", "blank.png"}


def test_no_board_anywhere(tmp_path, capsys):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"b{i}.png"), np.full((480, 640), 100 + 20 * i, np.uint8))
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", *sorted(tmp_path.glob("b*.png")), "--target", "checkerboard:9x6:30", "-o", out],
                     capsys)
    _assert_bad(rc, err, out, "chessboard with 9x6 inner corners not found in any of the 3 readable images")


def test_fewer_than_three_views(rendered, tmp_path, capsys):
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", *sorted(rendered.glob("view_*.png"))[:2], "--target", "checkerboard:9x6:30",
                      "-o", out], capsys)
    _assert_bad(rc, err, out, "at least 3")


def test_all_views_parallel(tmp_path, capsys):
    cam, target = default_camera(), default_target()
    views = fronto_parallel_views(cam, target, 5)
    render_dataset(tmp_path / "par", cam, target, len(views), seed=2, noise=0.5, blur=0.7, supersample=3,
                   views=views)
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", *sorted((tmp_path / "par").glob("view_*.png")), "--target",
                      "checkerboard:9x6:30", "-o", out], capsys)
    _assert_bad(rc, err, out, "parallel")


def test_malformed_observations_file(tmp_path, capsys):
    bad = tmp_path / "obs.json"
    bad.write_text('{"schema": "sightline.observations/1", "views": [')
    out = tmp_path / "cam.json"
    rc, _, err = run(["calibrate", bad, "-o", out], capsys)
    _assert_bad(rc, err, out, "obs.json is not valid JSON")


def test_usage_error_is_one_line(capsys, tmp_path):
    rc, _, err = run(["calibrate", "--bogus"], capsys)
    assert rc == 2 and err.strip().startswith("error:") and len(err.strip().splitlines()) == 1


@pytest.mark.skipif(not DATA.exists(), reason="shared data folder ../shared/data is absent")
def test_readme_calibrate_command_on_real_images(tmp_path, capsys):
    out = tmp_path / "left.json"
    rc, out_text, err = run(["calibrate", *sorted(DATA.glob("left*.jpg")), "--target", "checkerboard:9x6:30",
                             "--model", "opencv5", "-o", out, "--json"], capsys)
    assert rc == 0, err
    d = json.loads(out_text)
    assert len(d["views"]) == 13 and d["rms_px"] < 0.3
    yml = tmp_path / "left.yml"
    assert run(["export", out, "--format", "opencv-yaml", "-o", yml], capsys)[0] == 0
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    assert fs.getNode("image_width").real() == 640
    fs.release()


def test_demo_small(tmp_path, capsys):
    rc, out, err = run(["demo", "--out", tmp_path / "demo", "--views", "6", "--json"], capsys)
    assert rc == 0, err
    d = json.loads(out)
    names = {r["name"] for r in d["rows"]}
    assert {"fx", "fy", "cx", "cy", "k1", "k2"} <= names
    assert (tmp_path / "demo" / "camera.json").exists()
