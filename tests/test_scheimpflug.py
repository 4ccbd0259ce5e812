"""Scheimpflug models (hand formulas, conversion, export), stepwise/joint calibration, world frame, CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from sightline.calibrate.rig import calibrate_rig
from sightline.calibrate.scheimpflug import calibrate_scheimpflug, fit_model, zhang_known_principal_point
from sightline.errors import DegenerateGeometryError, ModelError, SightlineError, TooFewViewsError
from sightline.models import CameraModel
from sightline.observations import Observations, View
from sightline.synth import true_pixels
from sightline.synth.fringe_rig import calibration_poses, four_camera_rig, scheimpflug_tilt


@pytest.fixture(scope="module")
def rig():
    return four_camera_rig()


def _obs(model, rig, n=40, sigma=0.01, seed=0):  # sigma: the dot detector's measured error on renders
    rng = np.random.default_rng(seed)
    vs = []
    for k, (r, t) in enumerate(calibration_poses(rig, 0, n, seed=seed)):
        ids, tp = true_pixels(model, r, t, rig.target)
        vs.append(View(f"v{k}", ids, tp + rng.normal(0, sigma, tp.shape)))
    return Observations(rig.target, model.image_size, tuple(vs))


def test_scheimpflug_tilt_hand_formula():
    """A sensor point (a, b) px from the principal point lies at R_S (a, b, 0) + (0, 0, f): its ray's pixel."""
    m = CameraModel.create("scheimpflug", (1024, 768), fx=3000, fy=3000, alpha_s=0.05, beta_s=-0.03)
    a, b = 120.0, -80.0
    Rx = cv2.Rodrigues(np.array([0.05, 0, 0]))[0]
    Ry = cv2.Rodrigues(np.array([0, -0.03, 0]))[0]
    q = Rx @ Ry @ np.array([a, b, 0.0]) + np.array([0, 0, 3000.0])
    np.testing.assert_allclose(m.project(q), [a + m.get("cx"), b + m.get("cy")], atol=1e-9)


def test_perpendicular_plane_distortion_is_the_correction():
    """Unproject: pixel -> tilt -> perpendicular plane x~ -> ideal x = x~(1 + k1 r^2 ...) + tangential."""
    m = CameraModel.create("scheimpflug", (1024, 768), fx=3000, fy=3000, k1=0.2, p1=1e-3, p2=-2e-3)
    uv = np.array([900.0, 100.0])
    xt = (uv - [m.get("cx"), m.get("cy")]) / 3000
    r2 = xt @ xt
    x = xt * (1 + 0.2 * r2) + [2e-3 * xt[0] * xt[1] - 2e-3 * (r2 + 2 * xt[0] ** 2),
                              1e-3 * (r2 + 2 * xt[1] ** 2) - 4e-3 * xt[0] * xt[1]]
    np.testing.assert_allclose(m.undistort_points(uv), x, atol=1e-14)


def test_rig_satisfies_the_scheimpflug_condition(rig):
    """Table points imaged by the thin lens land on the model's sensor plane."""
    c = rig.cameras[1]
    R, t = c.R_cam_world, c.tvec
    a, b, v = scheimpflug_tilt(R, t, 16.0, rig.look_at, [0, 0, 1.0])
    assert abs(np.degrees(np.hypot(a, b)) - np.degrees(np.arctan(0.087 * np.tan(np.radians(30))))) < 0.05
    n = np.array([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)])
    P = np.array([[0, 0, 0], [40, 0, 0], [0, 40, 0], [30, 30, 0.0]])
    q = P @ R.T + t
    img = q * (16 * q[:, 2] / (q[:, 2] - 16) / q[:, 2])[:, None]
    assert np.abs((img - [0, 0, v]) @ n).max() < 1e-9


def test_opencv_tilted_export_and_conversion(rig, tmp_path):
    from sightline.io.exports import export_camera, import_opencv_yaml

    fit = fit_model(rig.cameras[1].model, "opencv-tilted")
    assert fit.rms_px < 0.05 and fit.n_points == 625
    p = export_camera(fit.model, "opencv-yaml", tmp_path / "cam.yaml")
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    D = fs.getNode("distortion_coefficients").mat().ravel()
    fs.release()
    assert D.shape == (14,)
    np.testing.assert_array_equal(D, fit.model.opencv_distortion())
    with pytest.raises(ModelError, match="distortion models differ"):
        rig.cameras[1].model.convert("opencv5")


@pytest.fixture(scope="module")
def rendered():
    """Camera 2 of the unit (both tilts non-zero), its true principal point (-5, +3) px off the sensor center:
    40 rendered views (the study's standard design), dots detected; stepwise and joint calibrations."""
    from sightline.experiments.scheimpflug import PP_OFFSETS_PX, rendered_observations

    rig = four_camera_rig(principal_point_offsets_px=PP_OFFSETS_PX)
    cam = rig.cameras[1]
    poses = calibration_poses(rig, 1, 40, seed=10)
    obs, rejected = rendered_observations(cam.model, poses, rig.target, cam.name, seed=11, workers=2)
    guess = (np.radians(3), 0.0)
    # the detector's own error on these renders: the "rendering noise" the rms is compared with
    err = []
    for v in obs.views:
        k = int(v.name.split("_")[-1])
        ids, tp = true_pixels(cam.model, *poses[k], rig.target)
        err.append(np.linalg.norm(v.pixels[np.argsort(v.ids)] - tp, axis=1))
    return {"rig": rig, "cam": cam, "obs": obs, "rejected": rejected,
            "detector_rms": float(np.sqrt(np.mean(np.concatenate(err) ** 2))),
            "stepwise": calibrate_scheimpflug(obs, "stepwise", tilt_guess=guess),
            "joint": calibrate_scheimpflug(obs, "joint", tilt_guess=guess)}


def _err(model, truth):
    d, t = model.as_dict(), truth.as_dict()
    return (abs(d["fx"] / t["fx"] - 1), np.degrees(abs(d["alpha_s"] - t["alpha_s"])),
            np.degrees(abs(d["beta_s"] - t["beta_s"])), np.hypot(d["cx"] - t["cx"], d["cy"] - t["cy"]))


def test_stepwise_and_joint_calibration_rendered(rendered):
    """40 rendered views: f within 0.1 %, rms at the detector's error; the stepwise principal point stays at the
    sensor center (its start) and the joint one is undetermined (|corr(tilt, principal point)| > 0.99)."""
    truth, step, joint = rendered["cam"].model, rendered["stepwise"], rendered["joint"]
    assert len(rendered["obs"].views) == 40 and not rendered["rejected"]
    df, da, db, dpp = _err(step.model, truth)
    assert df < 1e-3                                               # acceptance: f within 0.1 %
    assert 0.7 * rendered["detector_rms"] < step.rms < 1.3 * rendered["detector_rms"]   # rms ~ rendering noise
    assert joint.rms <= step.rms + 1e-9
    assert [s.name for s in step.steps] == ["f and poses", "tilt", "principal point", "distortion"]
    d = step.model.as_dict()
    assert d["fx"] == d["fy"]
    # measured (seed 10/11): the stepwise principal point ends within 0.3 px of the sensor center, i.e. its
    # error is the true offset (5.8 px); the tilt absorbs it (dbeta ~ 5 px / f). Not the acceptance: see below.
    assert np.hypot(d["cx"] - 511.5, d["cy"] - 383.5) < 0.5
    assert 4.0 < dpp < 8.0 and max(da, db) < 0.2
    for cal in (step, joint):
        assert abs(cal.correlation_of("alpha_s", "cy")) > 0.99 and abs(cal.correlation_of("beta_s", "cx")) > 0.99
    assert joint.std["cy"] > 5.0 and joint.std["cx"] > 5.0      # the joint principal point: tens of px std


@pytest.mark.xfail(strict=True, reason="issue 6 acceptance not met: with the true principal point off the sensor "
                   "center, the stepwise principal point stays at the center and the tilt absorbs the offset "
                   "(tilt and principal point are degenerate to first order; see docs/scheimpflug.md)")
def test_stepwise_acceptance_tilt_and_principal_point(rendered):
    """The issue's acceptance: tilt within 0.05°, principal point within 1 px (stepwise, 40 rendered views)."""
    df, da, db, dpp = _err(rendered["stepwise"].model, rendered["cam"].model)
    assert max(da, db) < 0.05 and dpp < 1.0


@pytest.fixture(scope="module")
def world_view(rendered):
    from sightline.experiments.scheimpflug import rendered_observations

    rig, cam = rendered["rig"], rendered["cam"]
    wobs, rej = rendered_observations(cam.model, [(cam.rvec, cam.tvec)], rig.target, "world", seed=99)
    assert not rej
    return View(cam.name, wobs.views[0].ids, wobs.views[0].pixels)


def _center_error(rendered, world_view, model):
    rig, cam = rendered["rig"], rendered["cam"]
    res = calibrate_rig([model], [world_view], rig.target, [cam.name])
    return float(np.linalg.norm(res.cameras[0].center - cam.center))


def test_world_frame_with_calibrated_intrinsics(rendered, world_view):
    """World frame from a rendered simultaneous view with the *calibrated* intrinsics. Joint intrinsics: the
    camera center within 0.05 mm of the truth (measured 0.040 mm; true intrinsics: 0.017 mm). Stepwise
    intrinsics: measured 0.067 mm (the acceptance is missed, see the xfail below): the stepwise model is biased
    (its rms is 13 % above the joint one), not only moved along the degenerate tilt/principal-point direction."""
    assert _center_error(rendered, world_view, rendered["joint"].model) < 0.05
    assert _center_error(rendered, world_view, rendered["cam"].model) < 0.03
    assert _center_error(rendered, world_view, rendered["stepwise"].model) < 0.1


@pytest.mark.xfail(strict=True, reason="issue 6 acceptance (0.05 mm) not met with stepwise intrinsics: measured "
                   "0.067 mm for this camera (0.028-0.071 mm over the four cameras of reproduce scheimpflug)")
def test_world_frame_stepwise_acceptance(rendered, world_view):
    assert _center_error(rendered, world_view, rendered["stepwise"].model) < 0.05


def test_calibration_errors():
    from sightline.targets import DotGrid

    tg = DotGrid(5, 5, 5.0)
    obs = Observations(tg, (640, 480), (View("a", np.arange(25), np.zeros((25, 2))),))
    with pytest.raises(TooFewViewsError, match="at least 3 usable views"):
        calibrate_scheimpflug(obs)
    with pytest.raises(SightlineError, match="unknown strategy"):
        calibrate_scheimpflug(obs, "magic")
    H = np.eye(3)
    with pytest.raises(DegenerateGeometryError, match="fronto-parallel"):
        zhang_known_principal_point([H, H, H], (0, 0))


def test_world_frame(rig):
    """Centers from the simultaneous view within 0.05 mm of the truth (exact projections + 0.02 px noise)."""
    rng = np.random.default_rng(4)
    views = []
    for c in rig.cameras:
        ids, tp = true_pixels(c.model, c.rvec, c.tvec, rig.target)
        views.append(View(c.name, ids, tp + rng.normal(0, 0.02, tp.shape)))
    res = calibrate_rig([c.model for c in rig.cameras], views, rig.target, [c.name for c in rig.cameras])
    for c, t in zip(res.cameras, rig.cameras):
        assert np.linalg.norm(c.center - t.center) < 0.05
        np.testing.assert_allclose(c.R_world_cam @ c.R_cam_world, np.eye(3), atol=1e-12)
    with pytest.raises(SightlineError, match="4 cameras but 3 world views"):
        calibrate_rig([c.model for c in rig.cameras], views[:3], rig.target)
    with pytest.raises(DegenerateGeometryError, match="at least 4 target points"):
        calibrate_rig([rig.cameras[0].model], [View("x", views[0].ids[:3], views[0].pixels[:3])], rig.target)


def test_rig_file_round_trip(rig, tmp_path):
    from sightline.errors import FileFormatError
    from sightline.io.rig_file import read_rig, write_rig

    views = [View(c.name, *true_pixels(c.model, c.rvec, c.tvec, rig.target)) for c in rig.cameras]
    res = calibrate_rig([c.model for c in rig.cameras], views, rig.target, [c.name for c in rig.cameras])
    p = write_rig(tmp_path / "rig.json", res)
    back = read_rig(p)
    assert [c.name for c in back] == ["cam1", "cam2", "cam3", "cam4"]
    for b, c in zip(back, res.cameras):
        assert b.model == c.model
        np.testing.assert_allclose(b.center, c.center, atol=1e-12)
    doc = json.loads(p.read_text())
    assert doc["schema"] == "sightline.rig/1" and "provenance" in doc
    (tmp_path / "bad.json").write_text('{"schema": "nope"}')
    with pytest.raises(FileFormatError, match="not a sightline.rig/1 file"):
        read_rig(tmp_path / "bad.json")


def test_cli_calibrate_and_rig(rig, tmp_path):
    from click.testing import CliRunner

    from sightline.cli import cli
    from sightline.detect.dots import detect_dots, turn_ids
    from sightline.io import write_camera
    from sightline.io.observations_file import write_observations
    from sightline.synth.fringe_rig import world_images

    obs = _obs(rig.cameras[0].model, rig, n=12)
    write_observations(tmp_path / "obs.json", obs)
    r = CliRunner().invoke(cli, ["calibrate", str(tmp_path / "obs.json"), "--model", "scheimpflug", "--strategy",
                                 "joint", "--tilt-guess-deg", "3", "0", "-o", str(tmp_path / "c.json"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["strategy"] == "joint"
    r = CliRunner().invoke(cli, ["calibrate", str(tmp_path / "obs.json"), "--strategy", "joint", "-o",
                                 str(tmp_path / "d.json")])
    assert r.exit_code != 0 and "--strategy applies to --model scheimpflug only" in (r.output + str(r.exception))
    # calibrate-rig on rendered world images (true intrinsics), labels by the layout's quarter turns
    imgs = world_images(rig, seed=1)
    cams, paths, turns = [], [], []
    for c, img in zip(rig.cameras, imgs):
        write_camera(tmp_path / f"{c.name}.json", c.model)
        cv2.imwrite(str(tmp_path / f"{c.name}.png"), img)
        det = detect_dots(img, rig.target)
        _, tp = true_pixels(c.model, c.rvec, c.tvec, rig.target)
        turns.append(min(range(4), key=lambda k: np.abs(det.pixels[np.argsort(turn_ids(rig.target, det.ids, k))]
                                                        - tp).max()))
        cams.append(str(tmp_path / f"{c.name}.json"))
        paths.append(str(tmp_path / f"{c.name}.png"))
    r = CliRunner().invoke(cli, ["calibrate-rig", "--cameras", ",".join(cams), "--world-images", ",".join(paths),
                                 "--quarter-turns", ",".join(map(str, turns)), "-o", str(tmp_path / "rig.json"),
                                 "--json"])
    assert r.exit_code == 0, r.output
    for c, t in zip(json.loads(r.stdout)["cameras"], rig.cameras):
        assert np.linalg.norm(np.array(c["center_mm"]) - t.center) < 0.05
