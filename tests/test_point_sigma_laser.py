"""Per-point std of laser profiles with the calibration's share (issue 16 item 4): camera intrinsics and light
plane, jointly, against finite differences and against re-calibrations of the sensor with fresh feature noise."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.calibrate.light_plane import calibrate_sensor
from sightline.detect.stripe import StripeView, fit_stripe_line
from sightline.geometry import matrix_from_rotvec
from sightline.measure.laser import calibration_point_jacobian, point_sigma
from sightline.models.laser import LaserSensor
from sightline.observations import View

FEATURE_PX = 0.1                 # std of a target feature, a stripe crossing and a stripe center, px


def laser_scene():
    """The laser tests' sensor (tests/test_laser_fixtures.py: pinhole 640x480, concentric 20/40/60 mm) and poses."""
    from sightline.synth import random_views
    from sightline.synth.laser import poses_with_stripe_through_center
    from test_laser_fixtures import CAM, NORMAL, OFFSET, TARGET

    tposes = random_views(CAM, TARGET, 7, 11, tilt_range_deg=(30, 50), fill=(0.55, 0.7))
    sposes = poses_with_stripe_through_center(CAM, TARGET, NORMAL, OFFSET, 4, 5, depth=(330, 450), tilt_deg=(25, 45))
    return CAM, TARGET, NORMAL, OFFSET, [(p.rvec, p.t) for p in tposes], [(p.rvec, p.t) for p in sposes]


def _stripe_view(cam, target, normal, offset, rv, tv, rng, name, sigma):
    """A StripeView as the detector would give it, from exact projections plus Gaussian noise."""
    R = matrix_from_rotvec(rv)
    tv = np.asarray(tv, float)
    ids = np.arange(target.n_features)
    feats = cam.project(target.points(ids), rv, tv) + sigma * rng.standard_normal((len(ids), 2))
    ab = (R.T @ normal)[:2]                                    # the sheet on the target plane: ab · p = c
    c = -(normal @ tv + offset)
    k = float(ab @ ab)
    p0, u = c * ab / k, np.array([-ab[1], ab[0]]) / np.sqrt(k)
    rmax = max(target.radii)
    s = np.linspace(-rmax, rmax, 240)
    stripe = cam.project(np.c_[p0 + s[:, None] * u, np.zeros(len(s))], rv, tv)
    stripe = stripe + sigma * rng.standard_normal(stripe.shape)
    cross = []
    for r in target.radii:
        h = np.sqrt(r * r - p0 @ p0 + (p0 @ u) ** 2)
        pts = np.array([p0 + (-(p0 @ u) + h) * u, p0 + (-(p0 @ u) - h) * u])
        q = cam.project(np.c_[pts, np.zeros(2)], rv, tv) + sigma * rng.standard_normal((2, 2))
        cross.append(q if q[0, 0] >= q[1, 0] else q[::-1])
    line, inl, rms = fit_stripe_line(stripe)
    o = feats[0]
    off = abs(line[:2] @ o + line[2]) / np.linalg.norm(line[:2])
    sdir = np.array([line[1], -line[0]]) / np.linalg.norm(line[:2])
    outer = 1 + 4 * (target.n_circles - 1)
    ang = []
    for a, b in ((outer, outer + 1), (outer + 2, outer + 3)):
        dd = feats[a] - feats[b]
        ang.append(np.degrees(np.arccos(min(1.0, abs(dd @ sdir) / np.linalg.norm(dd)))))
    return StripeView(name, View(name, ids, feats), o, np.zeros((target.n_circles, 3, 3)), stripe[inl], line,
                      float(rms), np.array(cross), float(off), float(min(ang)))


def calibrate_once(scene, rng, sigma=FEATURE_PX, covariance=True, camera="vanishing", plane="vanishing"):
    cam, target, normal, offset, tposes, sposes = scene
    ids = np.arange(target.n_features)
    tviews = [View(f"t{i}", ids, cam.project(target.points(ids), rv, tv) + sigma * rng.standard_normal((len(ids), 2)))
              for i, (rv, tv) in enumerate(tposes)]
    sviews = [_stripe_view(cam, target, normal, offset, rv, tv, rng, f"s{i}", sigma) for i, (rv, tv) in enumerate(sposes)]
    sc = calibrate_sensor(tviews, sviews, target, cam.image_size, covariance=covariance, camera=camera, plane=plane)
    return LaserSensor(sc.camera, sc.light.plane.normal, sc.light.plane.offset), sc


PIXELS = np.array([[80.0, 250.0], [320.0, 240.0], [560.0, 230.0], [200.0, 300.0]])


@pytest.fixture(scope="module")
def scene():
    return laser_scene()


def test_laser_calibration_jacobian_matches_finite_differences(scene):
    sensor, sc = calibrate_once(scene, np.random.default_rng(0))
    names, C = sc.sensor_covariance
    assert names[-4:] == ("plane.nx", "plane.ny", "plane.nz", "plane.d") and np.all(np.isfinite(C))
    px = PIXELS
    X = sensor.points(px)
    J = calibration_point_jacobian(sensor, X, names)
    for j, nm in enumerate(names):
        kind, p = nm.split(".")
        h = 1e-6
        Xs = []
        for s in (1, -1):
            if kind == "camera":
                v = sensor.camera.as_dict()[p]
                hh = h * max(1.0, abs(v))
                moved = LaserSensor(sensor.camera.replace(**{p: v + s * hh}), sensor.normal, sensor.offset)
            else:
                hh = h
                n, d = np.array(sensor.normal, float), float(sensor.offset)
                if p == "d":
                    d += s * hh
                else:
                    n["xyz".index(p[1])] += s * hh
                moved = LaserSensor(sensor.camera, n, d)        # the un-normalised plane: n · X + d = 0
            Xs.append(moved.points(px))
        assert np.allclose(J[:, :, j], (Xs[0] - Xs[1]) / (2 * hh), rtol=1e-4, atol=1e-6), nm


def test_laser_point_sigma_with_calibration_matches_recalibrations(scene):
    sensor, sc = calibrate_once(scene, np.random.default_rng(100))
    pixel = 0.1
    sig, _ = point_sigma(sensor, sensor.points(PIXELS), pixel, sc.sensor_covariance)
    sig_pix, _ = point_sigma(sensor, sensor.points(PIXELS), pixel)
    T = 60
    rng = np.random.default_rng(9)
    X = np.array([calibrate_once(scene, np.random.default_rng(1000 + k), covariance=False)[0].points(
        PIXELS + pixel * rng.standard_normal(PIXELS.shape)) for k in range(T)])
    mc = np.sqrt(((X - X.mean(0)) ** 2).sum(-1).mean(0))
    ratio = mc / sig
    assert abs(np.sqrt(np.mean(ratio ** 2)) - 1) < 0.15, ratio      # 60 trials: ~9 % sampling error per point
    assert np.all(np.abs(ratio - 1) < 0.25), ratio
    assert np.all(mc / sig_pix > 1.5)


def test_measure_laser_writes_each_points_sigma(scene, tmp_path, capsys):
    import json

    import cv2

    from sightline.cli import main
    from sightline.io.laser_file import write_laser_sensor
    from sightline.io.ply import read_ply_vertices
    from sightline.synth.laser import gauge_bar, render_scene_stripe
    from test_laser_fixtures import RENDER

    cam, _, normal, offset = scene[:4]
    sensor, sc = calibrate_once(scene, np.random.default_rng(5))
    names, C = sc.sensor_covariance
    path = tmp_path / "sensor.json"
    write_laser_sensor(path, sensor, extra={"covariance": {"names": list(names), "matrix": C.tolist()},
                                            "stripe_sigma_px": 0.12})
    face, _ = gauge_bar(normal, offset, [0, 0, 420.0], 100.0)
    img = tmp_path / "gauge.png"
    cv2.imwrite(str(img), render_scene_stripe(cam, [face], normal, offset, sheet_sigma=0.25, seed=9, **RENDER))
    assert main(["measure-laser", str(path), str(img), "-o", str(tmp_path / "p.ply"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sigma_includes"] == ["pixel", "calibration"] and out["pixel_sigma"] == 0.12
    v = read_ply_vertices(tmp_path / "p.ply")
    X, sig = np.c_[v["x"], v["y"], v["z"]], v["sigma"]
    assert len(sig) == out["points"] > 100 and np.all(sig > 0)
    assert np.allclose(sig, point_sigma(sensor, X, 0.12, (names, C))[0], rtol=1e-5)
    assert np.allclose(v["sigma_pixel"], point_sigma(sensor, X, 0.12)[0], rtol=1e-5)
    assert np.all(v["sigma_pixel"] < sig)
    assert out["median_sigma_mm"] == pytest.approx(float(np.median(sig)), rel=1e-5)
    # an older sensor file (no covariance, no stripe noise): pixel noise only, 0.1 px
    write_laser_sensor(path, sensor)
    assert main(["measure-laser", str(path), str(img), "-o", str(tmp_path / "q.ply"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sigma_includes"] == ["pixel"] and out["pixel_sigma"] == 0.1
    assert "sigma_pixel" not in read_ply_vertices(tmp_path / "q.ply")
    # a malformed covariance: one error line, exit 2
    write_laser_sensor(path, sensor, extra={"covariance": {"names": ["camera.fx"], "matrix": [[1.0, 0.0]]}})
    assert main(["measure-laser", str(path), str(img), "-o", str(tmp_path / "r.ply")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "covariance" in err and err.count("\n") == 1
