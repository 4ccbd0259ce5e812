"""Line grid target, renderer and detector; the full image pipeline at the paper's geometry."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sightline.calibrate.echigo import calibrate_echigo, families_from_dicts, hypothesis_score, pinhole_model
from sightline.cli import main
from sightline.detect.lines import detect_linegrid, fit_grid_lines, ridge_points
from sightline.errors import DegenerateGeometryError, TargetSpecError
from sightline.experiments.echigo import CENTER, IMAGE_SIZE, paper_pose
from sightline.geometry import Pose, rotvec_from_matrix
from sightline.synth.linegrid import render_linegrid, true_lines
from sightline.targets import parse_target
from sightline.targets.linegrid import LineGrid

SPEC = "linegrid:xy=10x5,yz=10x5+5:70"     # the paper's line counts, faces offset so the object is not symmetric


def test_spec_parsing_and_round_trip():
    g = parse_target("linegrid:xy=10x5,yz=10x5")
    assert isinstance(g, LineGrid) and g.families == ("x", "y", "z")
    assert g.face("xy").positions == (10, 20, 30, 40, 50) and g.face("xy").size == 60 and g.width == 1
    assert len(g.lines()) == 20 and len(g.intersections()[0]) == 50
    assert parse_target(g.spec()) == g
    h = parse_target("linegrid:xy=1cmx4+5mm,yz=10x4,xz=10x4:80:2")
    assert h.face("xy").positions == (15, 25, 35, 45) and h.face("xz").size == 80 and h.width == 2
    assert LineGrid.from_dict(h.to_dict()) == h
    P, pairs, faces = g.intersections()
    assert np.all(P[np.array(faces) == "xy"][:, 2] == 0) and np.all(P[np.array(faces) == "yz"][:, 0] == 0)
    for bad, msg in (("linegrid:", "line-grid spec"), ("linegrid:xy=10x5", "needs all three"),
                     ("linegrid:xy=10x1,yz=10x5", "at least 2 lines"), ("linegrid:ab=10x5", "bad face"),
                     ("linegrid:xy=10x5,yz=10x5:40", "do not fit"), ("linegrid:xy=10x5,yz=10x5::12", "smaller than")):
        with pytest.raises(TargetSpecError, match=msg):
            parse_target(bad)


def test_ridge_points_are_sub_pixel_on_a_rendered_line():
    # one dark line of width 4 px at a known sub-pixel position and slope
    h, w = 120, 160
    y, x = np.mgrid[0:h, 0:w].astype(float)
    ang = np.radians(17.0)
    n = np.array([-np.sin(ang), np.cos(ang)])
    c = -(n @ np.array([80.3, 60.45]))
    ss = 8
    acc = np.zeros((h, w))
    for dy in (np.arange(ss) + 0.5) / ss - 0.5:
        for dx in (np.arange(ss) + 0.5) / ss - 0.5:
            d = n[0] * (x + dx) + n[1] * (y + dy) + c
            acc += np.abs(d) <= 2.0
    img = np.rint(255 * (0.9 - 0.8 * acc / ss**2)).astype(np.uint8)
    pts, nrm, pix = ridge_points(img, sigma=1.5)
    lines = fit_grid_lines(pts, nrm, pix)
    assert len(lines) == 1
    l = lines[0].line * np.sign(lines[0].line[1] * n[1])
    assert abs(np.degrees(np.arctan2(l[1], l[0]) - np.arctan2(n[1], n[0]))) < 0.02
    assert abs(l[:2] @ np.array([80.3, 60.45]) + l[2]) < 0.02


@pytest.fixture(scope="module")
def rendered():
    R, t, f, a = paper_pose()
    cam = pinhole_model(f, a, CENTER, IMAGE_SIZE)
    g = parse_target(SPEC)
    cam_from_world = Pose.from_rvec(rotvec_from_matrix(R), t)
    imgs = [render_linegrid(cam, cam_from_world, g, blur=0.8, noise=2.0, seed=1),
            render_linegrid(cam, cam_from_world, g, blur=0.8, noise=2.0, seed=2)]
    return R, t, f, a, cam, g, imgs


def test_image_pipeline_recovers_rotation_and_f(rendered):
    """Acceptance: rotation within 0.1° and f within 0.5 % from rendered, noisy, blurred images."""
    R, t, f, a, cam, g, imgs = rendered
    for img in imgs:
        det = detect_linegrid(img, g, hypothesis_score(CENTER, a))
        assert len(det.lines) == 20 and len(det.pixels) == 50
        assert {det.family_of[l.id] for l in det.lines} == {"x", "y", "z"}
        res = calibrate_echigo(families_from_dicts(det.family_data(g)), det.points_world, det.pixels, CENTER, a, refine=True)
        rot_err = np.degrees(Rotation.from_matrix(res.cam_from_world.R.T @ R).magnitude())
        assert rot_err < 0.1, rot_err
        assert abs(res.f - f) / f < 0.005, (res.f, f)
        assert np.degrees(Rotation.from_matrix(res.refined.cam_from_world.R.T @ R).magnitude()) < 0.1
        # intersections for Tsai: close to the true projections
        truth = cam.project(det.points_world @ R.T + t)
        assert np.max(np.hypot(*(det.pixels - truth).T)) < 0.15
        # lines against the exact image lines
        tl = true_lines(cam, Pose.from_rvec(rotvec_from_matrix(R), t), g)
        for l in det.lines:
            assert abs(tl[det.grid_line_of[l.id]] @ np.r_[l.midpoint, 1.0]) < 0.1


def test_symmetric_object_is_an_error(rendered):
    R, t, f, a, cam, _, _ = rendered
    g = parse_target("linegrid:xy=10x5,yz=10x5")
    img = render_linegrid(cam, Pose.from_rvec(rotvec_from_matrix(R), t), g, supersample=2)
    with pytest.raises(DegenerateGeometryError, match="symmetric"):
        detect_linegrid(img, g, hypothesis_score(CENTER, a))


def test_cli_calibrate_lines_from_image(rendered, tmp_path, capsys):
    R, t, f, a, cam, g, imgs = rendered
    p = tmp_path / "grid.png"
    cv2.imwrite(str(p), imgs[0])
    rc = main(["calibrate-lines", str(p), "--target", SPEC, "--center", f"{CENTER[0]},{CENTER[1]}",
               "--aspect", str(a), "--json", "-o", str(tmp_path / "cam.json")])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert abs(d["f_px"] - f) / f < 0.005 and d["lines"] == 20 and d["points"] == 50
    assert (tmp_path / "cam.json").is_file()
    assert main(["calibrate-lines", str(p), "--center", "1,1"]) == 2                      # no --target
    assert main(["calibrate-lines", str(p), "--target", "checkerboard:9x6:30"]) == 2
