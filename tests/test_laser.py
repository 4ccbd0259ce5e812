"""Line-laser sensor: stripe detection, light plane (vanishing and fit), degenerate input, measurement, file, CLI."""

import dataclasses
import json

import numpy as np
import pytest

from sightline.calibrate.light_plane import (_normal_of, _tangent_basis, calibrate_light_plane, fit_plane,
                                             normal_from_directions)
from sightline.calibrate.vanishing import calibrate_vanishing, poses_from_vanishing_points, refine_poses
from sightline.calibrate.result import conforms
from sightline.cli import main
from sightline.detect.stripe import stripe_centers
from sightline.errors import DegenerateGeometryError, FileFormatError, TargetNotFoundError, TooFewViewsError
from sightline.geometry import Pose, line_through, matrix_from_rotvec
from sightline.io.laser_file import read_laser_sensor, write_laser_sensor
from sightline.measure.laser import LaserSensor, mark_distance, triangulate
from sightline.synth.laser import gauge_bar, render_scene_stripe, step_block
from test_laser_fixtures import CAM, NORMAL, OFFSET, RENDER, TARGET, stripe_data, target_data


def _true_stripe_line(rv, tv):
    m = matrix_from_rotvec(rv)[:, 2]
    g = np.cross(NORMAL, m)
    X0 = np.linalg.lstsq(np.stack([NORMAL, m]), np.array([-OFFSET, m @ tv]), rcond=None)[0]
    return line_through(CAM.project(X0 - 50 * g), CAM.project(X0 + 50 * g))


def test_stripe_centers_subpixel_on_target():
    poses, imgs, views = stripe_data()
    for pose, v in zip(poses, views):
        lt = _true_stripe_line(pose.rvec, pose.t)
        e = v.stripe @ lt[:2] + lt[2]
        assert np.sqrt(np.mean(e**2)) < 0.05 and len(v.stripe) > 100
        assert v.center_offset < 0.5


def test_no_stripe_is_rejected():
    with pytest.raises(TargetNotFoundError, match="no laser stripe"):
        stripe_centers(np.full((60, 80), 100, np.uint8))


def test_light_plane_from_rendered_images():
    """Acceptance: light-plane normal within 0.1° of the truth (vanishing method), offset close."""
    _, _, tviews = target_data()
    _, _, sviews = stripe_data()
    cam = calibrate_vanishing(tviews, TARGET, CAM.image_size).model
    poses = poses_from_vanishing_points(cam, [s.target for s in sviews], TARGET)
    poses, _ = refine_poses(cam, [s.target for s in sviews], TARGET, poses)
    for method in ("vanishing", "fit"):
        lp = calibrate_light_plane(cam, sviews, poses, TARGET, method=method)
        assert lp.plane.angle_deg(NORMAL) < 0.1, (method, lp.plane.angle_deg(NORMAL))
        assert abs(lp.plane.offset - OFFSET) < 0.01 * OFFSET
        assert lp.plane.normal_std_deg > 0 and lp.plane.offset_std > 0
        assert not lp.warnings
        assert conforms(lp) and lp.model is lp.plane and lp.rms == lp.rms_mm


def test_plane_jacobian_matches_central_differences():
    n0 = np.array([0.1, 0.9, -0.3])
    n0 /= np.linalg.norm(n0)
    e1, e2 = _tangent_basis(n0)
    ab = np.array([0.01, -0.02])
    _, J = _normal_of(n0, e1, e2, ab)
    h = 1e-6
    num = np.stack([(_normal_of(n0, e1, e2, ab + h * np.eye(2)[k])[0] - _normal_of(n0, e1, e2, ab - h * np.eye(2)[k])[0])
                    / (2 * h) for k in range(2)], -1)
    assert np.allclose(J, num, atol=1e-9)


def test_plane_fit_recovers_a_noisy_plane_within_its_std():
    rng = np.random.default_rng(0)
    u = np.cross(NORMAL, [1.0, 0, 0])
    w = np.cross(NORMAL, u)
    X = -OFFSET * NORMAL + rng.uniform(-50, 50, (400, 1)) * u + rng.uniform(-50, 50, (400, 1)) * w
    X += rng.normal(0, 0.05, (400, 1)) * NORMAL
    n, d, std3, cone, dstd, rms = fit_plane(X)
    assert np.degrees(np.arccos(abs(n @ NORMAL))) < 4 * cone and abs(d - OFFSET) < 4 * dstd
    assert 0.04 < rms < 0.06


def test_coincident_stripe_vanishing_points_are_an_error():
    g = np.array([1.0, 0.01, 0.2])
    with pytest.raises(DegenerateGeometryError, match="all stripe vanishing points coincide"):
        normal_from_directions([g, g * 1.0001, g + 1e-6])
    with pytest.raises(TooFewViewsError, match="at least 2 poses"):
        normal_from_directions([g])


def test_stripe_missing_center_and_plane_parallel_to_target_are_named():
    poses, _, views = stripe_data()
    off = dataclasses.replace(views[0], center_offset=7.5)
    lp = calibrate_light_plane(CAM, [off] + list(views[1:]), poses, TARGET)
    assert any(w.startswith("stripe_0.png: the stripe misses the circle center by 7.50 px") for w in lp.warnings)
    assert "stripe_0.png" not in lp.view_names
    # a pose whose target plane nearly contains the light plane: that view is left out, named
    rv_bad = None
    from sightline.geometry import rotvec_from_matrix

    z = -NORMAL                                  # target normal along the light-plane normal
    x = np.cross([0, 1.0, 0], z)
    x /= np.linalg.norm(x)
    rv_bad = rotvec_from_matrix(np.stack([x, np.cross(z, x), z], 1))
    bad = list(poses)
    bad[1] = Pose.from_rvec(rv_bad, poses[1].t)
    lp2 = calibrate_light_plane(CAM, views, bad, TARGET)
    assert any(n == "stripe_1.png" and "within" in r for n, r in lp2.rejected)


def test_measurement_of_marked_segments_and_triangulation():
    sensor = LaserSensor(CAM, NORMAL, OFFSET)
    # exact: a point on the plane projects and triangulates back
    X = -OFFSET * NORMAL + np.array([10.0, 0, 0]) - (np.array([10.0, 0, 0]) @ NORMAL) * NORMAL
    Xc = X + np.array([0, 0, 400.0]) - (np.array([0, 0, 400.0]) @ NORMAL) * NORMAL
    assert np.allclose(triangulate(sensor, CAM.project(Xc[None]))[0], Xc, atol=1e-9)
    face, truth = gauge_bar(NORMAL, OFFSET, [0, 0, 420.0], 100.0, tilt_deg=15)
    img = render_scene_stripe(CAM, [face], NORMAL, OFFSET, sheet_sigma=0.25, seed=3, **RENDER)
    L = mark_distance(sensor, img)
    assert abs(L - 100.0) < 0.1, L


def test_step_block_profile_has_its_steps():
    faces, edges = step_block(NORMAL, OFFSET, [0, 0, 420.0], steps=(30.0, 30.0, 30.0), heights=(0.0, 8.0, 16.0))
    img = render_scene_stripe(CAM, faces, NORMAL, OFFSET, sheet_sigma=0.25, seed=4, supersample=2)
    sd = stripe_centers(img)
    X = triangulate(LaserSensor(CAM, NORMAL, OFFSET), sd.points)
    R = faces[0].cam_from_face.R
    h = -(X - faces[0].cam_from_face.t) @ R[:, 2]            # height above the lowest tread
    for level in (0.0, 8.0, 16.0):
        assert np.sum(np.abs(h - level) < 0.1) > 20


def test_sensor_file_round_trip(tmp_path):
    s = LaserSensor(CAM, NORMAL, OFFSET, {"fx": 0.5}, {"normal": np.array([1e-4, 2e-4, 3e-4]), "normal_deg": 0.01,
                                                      "offset": 0.02, "method": "vanishing"}, "vanishing")
    p = write_laser_sensor(tmp_path / "s.json", s, views=[{"name": "a"}])
    r = read_laser_sensor(p)
    assert r.camera == CAM and np.allclose(r.normal, NORMAL) and np.isclose(r.offset, OFFSET)
    assert r.plane_std["offset"] == 0.02 and json.loads(p.read_text())["schema"] == "sightline.laser-sensor/1"
    (tmp_path / "bad.json").write_text('{"schema": "sightline.camera/1"}')
    with pytest.raises(FileFormatError, match="not a laser sensor file"):
        read_laser_sensor(tmp_path / "bad.json")


def test_cli_calibrate_and_measure(tmp_path, capsys):
    import cv2

    _, timgs, _ = target_data()
    _, simgs, _ = stripe_data()
    tp = [str(tmp_path / f"t{i}.png") for i in range(len(timgs))]
    sp = [str(tmp_path / f"s{i}.png") for i in range(len(simgs))]
    for p, im in zip(tp + sp, list(timgs) + list(simgs)):
        cv2.imwrite(p, im)
    out = tmp_path / "sensor.json"
    bad = tmp_path / "corrupt.png"                  # one corrupt image among good ones: warned, skipped (issue 15)
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"x" * 40)
    rc = main(["calibrate-laser", *tp, str(bad), "--target", "concentric:20,40,60:width=1.5", "--sigma", "1.5",
               "--stripe-images", ",".join(sp + [str(bad)]), "-o", str(out), "--json"])
    assert rc == 0
    cap = capsys.readouterr()
    assert cap.err.count("corrupt.png") == 2 and "skipped" in cap.err
    res = json.loads(cap.out)
    assert res["camera"]["method"] == "vanishing" and "linear" in res["camera"]
    sensor = read_laser_sensor(out)
    assert np.degrees(np.arccos(abs(sensor.normal @ NORMAL))) < 0.1
    face, _ = gauge_bar(NORMAL, OFFSET, [0, 0, 420.0], 100.0)
    g = tmp_path / "gauge.png"
    cv2.imwrite(str(g), render_scene_stripe(CAM, [face], NORMAL, OFFSET, sheet_sigma=0.25, seed=9, **RENDER))
    rc = main(["measure-laser", str(out), str(g), str(bad), "-o", str(tmp_path / "p.ply"), "--marks", "--json"])
    assert rc == 0
    cap = capsys.readouterr()
    assert "corrupt.png" in cap.err
    m = json.loads(cap.out)
    assert m["points"] > 100 and abs(m["images"][0]["mark_distance_mm"] - 100) < 0.15
    assert (tmp_path / "p.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    # bad input: one line, exit 2
    rc = main(["calibrate-laser", tp[0], "--target", "checkerboard:9x6:30", "--stripe-images", sp[0], "-o",
               str(out)])
    assert rc == 2 and "needs a concentric target" in capsys.readouterr().err
