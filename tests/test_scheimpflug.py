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
    for k, pose in enumerate(calibration_poses(rig, 0, n, seed=seed)):
        ids, tp = true_pixels(model, pose, rig.target)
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


@pytest.mark.parametrize("fx,fy,alpha,beta", [(3000.0, 3000.0, 0.05, -0.03), (3478.0, 3478.0, 0.0502, 0.0),
                                                (2500.0, 2600.0, -0.12, 0.2), (4000.0, 4000.0, 0.0, 0.35)])
def test_tilt_without_distortion_is_exactly_a_rotated_pinhole(fx, fy, alpha, beta):
    """Without distortion the tilted sensor projects *exactly* like an untilted pinhole (fx R33, fy R33,
    cx - fx R31, cy - fy R32) in the camera frame rotated by R_S^T: the tilt alone is not observable (the
    poses absorb the rotation); this is why tilt and principal point are inseparable without distortion."""
    from sightline.models.stages import ScheimpflugTilt

    m = CameraModel.create("scheimpflug", (1024, 768), fx=fx, fy=fy, cx=530.0, cy=370.0, alpha_s=alpha, beta_s=beta)
    (fxe, fye, cxe, cye), R, J = ScheimpflugTilt.equivalent_pinhole(fx, fy, 530.0, 370.0, alpha, beta)
    pin = CameraModel.create("pinhole", (1024, 768), fx=fxe, fy=fye, cx=cxe, cy=cye)
    P = np.random.default_rng(1).uniform([-40, -30, 150], [40, 30, 260], (500, 3))
    np.testing.assert_allclose(m.project(P), pin.project(P @ R), atol=1e-9)   # rows: R_S^T P
    # the Jacobian of (fx', fy', cx', cy') w.r.t. (fx, fy, cx, cy, alpha_s, beta_s) against central differences
    x0 = np.array([fx, fy, 530.0, 370.0, alpha, beta])
    for k in range(6):
        h = 1e-6 * max(1.0, abs(x0[k]))
        up, dn = x0.copy(), x0.copy()
        up[k] += h
        dn[k] -= h
        fd = (ScheimpflugTilt.equivalent_pinhole(*up)[0] - ScheimpflugTilt.equivalent_pinhole(*dn)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-6, atol=1e-6 * max(fx, fy))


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
    R, t = c.cam_from_world.R, c.cam_from_world.t
    a, b, v = scheimpflug_tilt(R, t, 16.0, rig.look_at, [0, 0, 1.0])
    assert abs(np.degrees(np.hypot(a, b)) - np.degrees(np.arctan(0.087 * np.tan(np.radians(30))))) < 0.05
    n = np.array([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)])
    P = np.array([[0, 0, 0], [40, 0, 0], [0, 40, 0], [30, 30, 0.0]])
    q = P @ R.T + t
    img = q * (16 * q[:, 2] / (q[:, 2] - 16) / q[:, 2])[:, None]
    assert np.abs((img - [0, 0, v]) @ n).max() < 1e-9


def test_opencv_tilted_export_and_conversion(rig, tmp_path):
    from sightline.io.exports import export_camera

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


#: sub-samples per pixel and axis of the rendered views here. The study renders at 6 (experiments.scheimpflug's
#: SUPERSAMPLE); 4 takes half the time and every assertion below keeps its margin (measured at 6 -> 4: detector
#: error 0.0049 -> 0.0070 px, stepwise rms 0.84 -> 0.90 of it, f error 4e-5 -> 1e-5 (joint 1e-4 -> 3e-4, bound
#: 1e-3), step / joint rms 1.0002 -> 1.0013 (bound 1.01), paper / step rms 1.67 -> 1.32 (bound 1.03), equivalent
#: pinhole 0.30 -> 0.14 px (bound 1.5), centered tilt 0.0046 -> 0.0021 deg (bound 0.05), world centers 0.017 ->
#: 0.007 mm (bound 0.05), the paper's 0.056 -> 0.051 mm (bound 0.1); the xfail still fails, on the 5.8 px offset)
RENDER_SUPERSAMPLE = 4


def _render_views(principal_point_offsets_px):
    """Camera 2 of the unit (both tilts non-zero, principal point offset ``principal_point_offsets_px``): 40
    rendered views (the study's standard design, RENDER_SUPERSAMPLE), dots detected; the poses rendered."""
    from sightline.experiments.scheimpflug import rendered_observations

    rig = four_camera_rig(principal_point_offsets_px=principal_point_offsets_px)
    cam = rig.cameras[1]
    poses = calibration_poses(rig, 1, 40, seed=10)
    obs, rejected = rendered_observations(cam.model, poses, rig.target, cam.name, seed=11, workers=2,
                                          supersample=RENDER_SUPERSAMPLE)
    return {"poses": poses, "obs": obs, "rejected": rejected}


def _render_world_view(principal_point_offsets_px):
    """The rendered simultaneous (world) view of camera 2, dots detected."""
    from sightline.experiments.scheimpflug import rendered_observations

    rig = four_camera_rig(principal_point_offsets_px=principal_point_offsets_px)
    cam = rig.cameras[1]
    wobs, wrej = rendered_observations(cam.model, [cam.cam_from_world], rig.target, "world", seed=99,
                                       supersample=RENDER_SUPERSAMPLE)
    assert not wrej
    return View(cam.name, wobs.views[0].ids, wobs.views[0].pixels)


def _shifted(obs, shift):
    """``obs`` with every pixel moved by ``shift`` (px): the views of a camera whose principal point is moved by
    ``shift``, the principal point being the model's last stage (test_principal_point_move_is_an_image_shift)."""
    views = tuple(View(v.name, v.ids, v.pixels + shift) for v in obs.views)
    return Observations(obs.target, obs.image_size, views, obs.rejected)


def _case(rig, views, world_view):
    """Every strategy's calibration of camera 2 of ``rig`` from ``views`` (rendered through the camera of
    ``views["rig"]`` at ``views["poses"]``; moved to this camera's principal point when it differs)."""
    cam, src = rig.cameras[1], views["rig"].cameras[1]
    shift = np.array([cam.model.get("cx") - src.model.get("cx"), cam.model.get("cy") - src.model.get("cy")])
    obs, poses = _shifted(views["obs"], shift), views["poses"]
    guess = (np.radians(3), 0.0)
    # the detector's own error on these renders: the "rendering noise" the rms is compared with
    err = []
    for v in obs.views:
        k = int(v.name.split("_")[-1])
        ids, tp = true_pixels(cam.model, poses[k], rig.target)
        assert len(ids) == 25                                       # the whole target in view of this camera too
        err.append(np.linalg.norm(v.pixels[np.argsort(v.ids)] - tp, axis=1))
    return {"rig": rig, "cam": cam, "obs": obs, "rejected": views["rejected"], "world_view": world_view,
            "detector_rms": float(np.sqrt(np.mean(np.concatenate(err) ** 2))),
            **{s: calibrate_scheimpflug(obs, s, tilt_guess=guess) for s in ("stepwise", "paper", "joint")}}


@pytest.fixture(scope="module")
def rendered_views(render_cache):
    """The 40 calibration views, rendered once for both cases below (true principal point (-5, +3) px off)."""
    from sightline.experiments.scheimpflug import PP_OFFSETS_PX

    views = render_cache("scheimpflug-cam2-views", _render_views, principal_point_offsets_px=PP_OFFSETS_PX)
    return {**views, "rig": four_camera_rig(principal_point_offsets_px=PP_OFFSETS_PX)}


@pytest.fixture(scope="module")
def rendered(rendered_views, render_cache):
    """The true principal point (-5, +3) px off the sensor center, as a real lens's."""
    from sightline.experiments.scheimpflug import PP_OFFSETS_PX

    world = render_cache("scheimpflug-cam2-world", _render_world_view, principal_point_offsets_px=PP_OFFSETS_PX)
    return _case(four_camera_rig(principal_point_offsets_px=PP_OFFSETS_PX), rendered_views, world)


@pytest.fixture(scope="module")
def rendered_centered(rendered_views, render_cache):
    """The true principal point at the sensor center: the paper's assumption holds. The same 40 poses and
    images as ``rendered``, seen by this camera (each image 5 px right, 3 px up)."""
    world = render_cache("scheimpflug-cam2-world-centered", _render_world_view, principal_point_offsets_px=None)
    return _case(four_camera_rig(), rendered_views, world)


def test_principal_point_move_is_an_image_shift():
    """The premise of ``rendered_centered``: moving the principal point by (5, -3) px renders the same view
    5 px right and 3 px up, and the detector finds its dots moved by just that (measured: < 1e-7 px)."""
    from sightline.experiments.scheimpflug import PP_OFFSETS_PX, rendered_observations

    rig = four_camera_rig(principal_point_offsets_px=PP_OFFSETS_PX)
    pose, tg, off = calibration_poses(rig, 1, 40, seed=10)[0], rig.target, rig.cameras[1].model
    cen = four_camera_rig().cameras[1].model
    shift = np.array([cen.get("cx") - off.get("cx"), cen.get("cy") - off.get("cy")])
    assert np.abs(shift).max() > 2
    (ia, pa), (ib, pb) = true_pixels(off, pose, tg), true_pixels(cen, pose, tg)
    np.testing.assert_array_equal(ia, ib)
    np.testing.assert_allclose(pb, pa + shift, atol=1e-9)
    a = rendered_observations(off, [pose], tg, "a", seed=3, supersample=2)[0].views[0]
    b = rendered_observations(cen, [pose], tg, "b", seed=3, supersample=2)[0].views[0]
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_allclose(b.pixels, a.pixels + shift, atol=1e-6)


def _err(model, truth):
    d, t = model.as_dict(), truth.as_dict()
    return (abs(d["fx"] / t["fx"] - 1), np.degrees(abs(d["alpha_s"] - t["alpha_s"])),
            np.degrees(abs(d["beta_s"] - t["beta_s"])), np.hypot(d["cx"] - t["cx"], d["cy"] - t["cy"]))


def _equivalent_err(cal, truth):
    """(|df'|/f', |dc'| px) of the equivalent untilted pinhole, the part of the model the data determine."""
    from sightline.calibrate.scheimpflug import equivalent_pinhole

    e = np.array(list(cal.equivalent_pinhole()["parameters"].values()))
    et = equivalent_pinhole(truth)[0]
    return abs(e[0] / et[0] - 1), float(np.hypot(*(e[2:] - et[2:])))


def _center_error(case, model):
    rig, cam = case["rig"], case["cam"]
    res = calibrate_rig([model], [case["world_view"]], rig.target, [cam.name])
    return float(np.linalg.norm(res.cameras[0].center - cam.center))


def test_stepwise_and_joint_calibration_rendered(rendered):
    """40 rendered views, true principal point 5.8 px off center: f within 0.1 %, rms at the detector's error;
    the stepwise principal point stays at the sensor center (where it is held) and the joint one is
    undetermined (|corr(tilt, principal point)| > 0.99); the equivalent pinhole is determined by all."""
    truth, step, paper, joint = rendered["cam"].model, rendered["stepwise"], rendered["paper"], rendered["joint"]
    assert len(rendered["obs"].views) == 40 and not rendered["rejected"]
    for cal in (step, paper, joint):
        assert _err(cal.model, truth)[0] < 1e-3                          # acceptance: f within 0.1 %
        assert abs(cal.correlation_of("alpha_s", "cy")) > 0.99 and abs(cal.correlation_of("beta_s", "cx")) > 0.99
    assert 0.7 * rendered["detector_rms"] < step.rms < 1.3 * rendered["detector_rms"]   # rms ~ rendering noise
    assert joint.rms <= step.rms + 1e-9 and step.rms < 1.01 * joint.rms  # step 6 reaches the optimum
    assert paper.rms > 1.03 * step.rms                                   # the paper's steps alone stop short
    assert [s.name for s in step.steps] == ["f and poses", "tilt", "principal point", "distortion",
                                            "all but principal point"]
    assert [s.name for s in paper.steps] == ["f and poses", "tilt", "principal point", "distortion"]
    d = step.model.as_dict()
    assert d["fx"] == d["fy"]
    # the stepwise principal point stays at the sensor center (steps 4-6 do not move it along the invariance),
    # so its error is the true offset (5.8 px) and the tilt absorbs it (offset / f ~ 0.1 deg)
    assert np.hypot(d["cx"] - 511.5, d["cy"] - 383.5) < 0.5
    dpp = _err(step.model, truth)[3]
    assert 4.0 < dpp < 8.0 and max(_err(step.model, truth)[1:3]) < 0.2
    assert joint.std["cy"] > 5.0 and joint.std["cx"] > 5.0      # the joint principal point: 7-8 px std
    # what the data do determine: the equivalent pinhole, within 1.5 px / 0.02 % (the paper's steps: biased)
    for cal in (step, joint):
        df, dc = _equivalent_err(cal, truth)
        assert df < 2e-4 and dc < 1.5, (cal.strategy, df, dc)
        eq = cal.equivalent_pinhole()
        assert eq["std"]["cx"] < 1.0 < joint.std["cx"]          # well determined, unlike cx itself
    assert _equivalent_err(paper, truth)[1] > 3.0


def test_stepwise_acceptance_principal_point_at_center(rendered_centered):
    """The issue's acceptance where the paper's assumption holds (true principal point at the sensor center):
    stepwise tilt within 0.05 deg, principal point within 1 px, f within 0.1 %, rms at the detector's error; the
    camera center in the world frame within 0.05 mm. The paper's steps alone miss the tilt (~0.17 deg). Measured:
    tilt 0.002 / 0.0006 deg, f 2e-5, rms 0.90 x the detector's error, world center 0.007 mm."""
    case = rendered_centered
    truth, step = case["cam"].model, case["stepwise"]
    assert len(case["obs"].views) == 40 and not case["rejected"]
    df, da, db, dpp = _err(step.model, truth)
    assert df < 1e-3 and max(da, db) < 0.05 and dpp < 1.0
    assert 0.7 * case["detector_rms"] < step.rms < 1.3 * case["detector_rms"]
    assert _center_error(case, step.model) < 0.05
    assert max(_err(case["paper"].model, truth)[1:3]) > 0.05


@pytest.mark.xfail(strict=True, reason="issue 6 acceptance not reachable when the true principal point is off the "
                   "sensor center: without distortion tilt + principal point is exactly a rotated pinhole "
                   "(test_tilt_without_distortion_is_exactly_a_rotated_pinhole), so only the weak distortion center "
                   "separates them; the stepwise error is the offset (5.8 px), the joint std 7-8 px")
def test_stepwise_acceptance_tilt_and_principal_point(rendered):
    """The issue's acceptance: tilt within 0.05°, principal point within 1 px (stepwise, 40 rendered views)."""
    df, da, db, dpp = _err(rendered["stepwise"].model, rendered["cam"].model)
    assert max(da, db) < 0.05 and dpp < 1.0


def test_world_frame_with_calibrated_intrinsics(rendered):
    """World frame from a rendered simultaneous view with the *calibrated* intrinsics, true principal point off
    center: the camera center within 0.05 mm of the truth with the stepwise and the joint intrinsics (the
    invariance is a rotation about the center of projection, which the world pose absorbs). Measured: 0.007 mm
    for both, 0.003 mm with the true intrinsics, 0.051 mm with the paper's steps alone (bound 0.1)."""
    assert _center_error(rendered, rendered["stepwise"].model) < 0.05
    assert _center_error(rendered, rendered["joint"].model) < 0.05
    assert _center_error(rendered, rendered["cam"].model) < 0.03
    assert _center_error(rendered, rendered["paper"].model) < 0.1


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
        ids, tp = true_pixels(c.model, c.cam_from_world, rig.target)
        views.append(View(c.name, ids, tp + rng.normal(0, 0.02, tp.shape)))
    res = calibrate_rig([c.model for c in rig.cameras], views, rig.target, [c.name for c in rig.cameras])
    for c, t in zip(res.cameras, rig.cameras):
        assert np.linalg.norm(c.center - t.center) < 0.05
        np.testing.assert_allclose(c.world_from_cam.R @ c.cam_from_world.R, np.eye(3), atol=1e-12)
    with pytest.raises(SightlineError, match="4 cameras but 3 world views"):
        calibrate_rig([c.model for c in rig.cameras], views[:3], rig.target)
    with pytest.raises(DegenerateGeometryError, match="at least 4 target points"):
        calibrate_rig([rig.cameras[0].model], [View("x", views[0].ids[:3], views[0].pixels[:3])], rig.target)


def test_rig_file_round_trip(rig, tmp_path):
    from sightline.errors import FileFormatError
    from sightline.io.rig_file import read_rig, write_rig

    views = [View(c.name, *true_pixels(c.model, c.cam_from_world, rig.target)) for c in rig.cameras]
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
    r = CliRunner().invoke(cli, ["calibrate", str(tmp_path / "obs.json"), "--model", "scheimpflug", "--strategy",
                                 "paper", "-o", str(tmp_path / "p.json")])
    assert r.exit_code == 0, r.output
    assert "scheimpflug (paper)" in r.stdout and "equivalent untilted pinhole" in r.stdout
    saved = json.loads((tmp_path / "p.json").read_text())
    assert set(saved["scheimpflug"]["equivalent_pinhole"]["parameters"]) == {"fx", "fy", "cx", "cy"}
    r = CliRunner().invoke(cli, ["calibrate", str(tmp_path / "obs.json"), "--strategy", "joint", "-o",
                                 str(tmp_path / "d.json")])
    assert r.exit_code != 0 and "--strategy applies to --model scheimpflug only" in (r.output + str(r.exception))
    # calibrate-rig on rendered world images (true intrinsics), labels by the layout's quarter turns
    imgs = world_images(rig, seed=1)
    cams, paths, turns = [], [], []
    for c, img in zip(rig.cameras, imgs):
        write_camera(tmp_path / f"{c.name}.json", c.model,     # a covariance: the rig file gets the joint one
                     covariance={"names": list(c.model.param_names[:2]), "matrix": [[0.25, 0.0], [0.0, 0.16]]})
        cv2.imwrite(str(tmp_path / f"{c.name}.png"), img)
        det = detect_dots(img, rig.target)
        _, tp = true_pixels(c.model, c.cam_from_world, rig.target)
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
    assert json.loads(r.stdout)["calibration_covariance"]
    cov = json.loads((tmp_path / "rig.json").read_text())["covariance"]
    assert len(cov["names"]) == 8 * len(rig.cameras) and cov["names"][2] == f"{rig.cameras[0].name}.pose.rx"
