"""Tomasi–Zhang validation, Heikkilä–Silvén route, CLI and reproduction (issue 4)."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from sightline.calibrate.heikkila import (calibrate_heikkila_3d, decompose_projection, dlt, paper_euler,
                                          rotation_validation)
from sightline.cli import cli
from sightline.errors import DegenerateGeometryError
from sightline.geometry import Pose, euler_from_matrix, matrix_from_euler
from sightline.experiments.tomasi_zhang import PANS_DEG, _validate, fig2_curves
from sightline.synth.stage_rig import StageRig, paper_camera
from sightline.targets import Checkerboard


def test_paper_euler_is_the_tomasi_zhang_convention():
    rng = np.random.default_rng(0)
    ang = rng.uniform(-0.6, 0.6, (20, 3))
    R = matrix_from_euler(ang, "tomasi-zhang")
    np.testing.assert_allclose(paper_euler(R), ang, atol=1e-12)
    np.testing.assert_allclose(euler_from_matrix(R, "tomasi-zhang"), ang, atol=1e-12)


def test_rotation_validation_on_exact_poses():
    rig = StageRig(mount_offset=(0.0, 0.0, 0.0))
    poses = [rig.board_pose(Pose(np.eye(3), [-135.0, -90.0, 290.0]), np.radians(p)) for p in PANS_DEG]
    v = rotation_validation(poses, PANS_DEG)
    assert v.center_spread < 1e-9 and v.pan_error < 1e-9
    np.testing.assert_allclose(v.euler_deg[:, [0, 2]], 0, atol=1e-9)


def test_dlt_and_heikkila_3d_recover_the_camera():
    cam = paper_camera()
    rng = np.random.default_rng(3)
    P = rng.uniform([-150, -100, 250], [150, 100, 450], (200, 3))          # non-coplanar, camera frame
    uv = cam.project(P)
    ok = (uv[:, 0] > 0) & (uv[:, 0] < 639) & (uv[:, 1] > 0) & (uv[:, 1] < 479)
    P, uv = P[ok], uv[ok] + rng.normal(0, 0.05, (ok.sum(), 2))
    K, R, t = decompose_projection(dlt(P, cam.replace(k1=0.0, k2=0.0).project(P)))
    np.testing.assert_allclose(K, cam.K, atol=1e-6)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-9)
    res = calibrate_heikkila_3d([(P, uv)], cam.image_size, model="radial2")
    for k in ("fx", "fy", "cx", "cy", "k1", "k2"):
        assert res.model.get(k) == pytest.approx(cam.get(k), abs=max(4 * res.std[k], 1e-3)), k
    with pytest.raises(DegenerateGeometryError, match="non-coplanar"):
        dlt(np.c_[P[:, :2], np.zeros(len(P))], uv)


@pytest.fixture(scope="module")
def board():
    return Checkerboard(10, 7, 30.0)


def test_validation_on_the_axis_meets_tables_2_3(board):
    # issue 4 acceptance: centers within 0.12 mm of their centroid, pan errors within 0.04 deg
    rig = StageRig(paper_camera(), mount_offset=(0.0, 0.0, 0.0), supersample=3, seed=11)
    val, cal = _validate(rig, board, "sightline")
    assert val["center_spread_mm"] < 0.12
    assert val["pan_error_deg"] < 0.04
    assert len(val["centers_mm"]) == 5 and len(val["pans_deg"]) == 5
    assert val["su"] == pytest.approx(1.0145, abs=0.002)
    assert val["f_mm"] == pytest.approx(5.4273, abs=0.01)


def test_eccentric_mount_is_detected_within_10_percent(board):
    rig = StageRig(paper_camera(), mount_offset=(0.0, 0.0, 5.0), supersample=3, seed=12)
    val, cal = _validate(rig, board, "sightline")
    assert val["center_spread_mm"] > 1.0                       # the centers no longer coincide
    assert abs(val["axis_fit"]["magnitude_mm"] - 5.0) < 0.5


def test_fig2_json_and_png_cli(tmp_path):
    f = fig2_curves()
    assert set(f["curves"]) == {"0.01", "0.03", "0.1", "0.3", "1"}
    assert abs(f["alpha_deg_at_120_r0.1"] - 0.049) < 0.002
    png, js = tmp_path / "fig2.png", tmp_path / "fig2.json"
    r = CliRunner().invoke(cli, ["misalignment-curves", "--out", str(png), "--json", str(js)])
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(js.read_text())
    assert abs(d["alpha_deg_at_120_r0.1"] - 0.049) < 0.002 and "provenance" in d


def test_fig2_cli_writes_both_files_or_neither(tmp_path, capsys):
    from sightline.cli import main

    bad = "/proc/sightline-test/x"              # /proc refuses new entries even for root
    png, js = tmp_path / "a.png", tmp_path / "a.json"
    assert main(["misalignment-curves", "--out", str(png), "--json", bad + ".json"]) == 2
    assert not png.exists()
    assert main(["misalignment-curves", "--out", bad + ".png", "--json", str(js)]) == 2
    assert not js.exists()
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("error: ") == 2


def test_center_cli_on_rendered_images(tmp_path, capsys):
    import cv2

    from sightline.io import write_camera

    rig = StageRig(mount_offset=(1.0, 0.0, -2.0), supersample=3, seed=4)
    paths, angles = [], [-35, -17.5, 0, 17.5, 35]
    for a in angles:
        rig.rotate_to(np.radians(a))
        p = tmp_path / f"c{len(paths)}.png"
        cv2.imwrite(str(p), rig.capture())
        paths.append(str(p))
    write_camera(tmp_path / "cam.json", paper_camera())
    args = ["center", *paths, "--angles", ",".join(map(str, angles)), "--near-distance", "175",
            "--far-distance", "4500", "--camera", str(tmp_path / "cam.json"), "--json"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["eccentricity_mm"]["lateral"] == pytest.approx(1.0, abs=0.1)
    assert d["eccentricity_mm"]["fore_aft"] == pytest.approx(-2.0, abs=0.05)
    assert d["move_mm"]["fore_aft"] == pytest.approx(2.0, abs=0.05)
    assert len(d["images"]) == 5 and d["std_mm"]["lateral"] > 0
    from sightline.cli import main

    rc = main(["center", *paths[:2], "--angles", "1", "--near-distance", "175", "--far-distance", "4500"])
    assert rc == 2
    assert "one angle per image" in capsys.readouterr().err
    # one unreadable image among good ones: a warning, that image and its angle dropped, the rest fitted
    bad = tmp_path / "corrupt.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    rc = main(["center", paths[0], str(bad), *paths[1:], "--angles", ",".join(map(str, [-35, 99] + angles[1:])),
               "--near-distance", "175", "--far-distance", "4500", "--camera", str(tmp_path / "cam.json"), "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "warning:" in out.err and "corrupt.png" in out.err
    d = json.loads(out.out)
    assert len(d["images"]) == 5 and all(im["angle_deg"] != 99 for im in d["images"])
    assert d["eccentricity_mm"]["fore_aft"] == pytest.approx(-2.0, abs=0.05)
