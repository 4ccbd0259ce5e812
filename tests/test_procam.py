"""Camera–projector calibration: local homographies against truth, skipped poses, the real procam-graycode set."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sightline.calibrate.procam import calibrate_procam, local_homography, procam_observations
from sightline.detect.graycode import GrayCodeMaps
from sightline.errors import TargetNotFoundError
from sightline.targets import Checkerboard

PROJ = (1024, 768)


def _h_apply(H, p):
    q = np.c_[p, np.ones(len(p))] @ H.T
    return q[:, :2] / q[:, 2:]


def test_local_homography_recovers_the_corner_within_its_std():
    rng = np.random.default_rng(0)
    z = []
    for _ in range(40):
        H = np.array([[0.55 + 0.05 * rng.standard_normal(), 0.05 * rng.standard_normal(), 400.0],
                      [0.05 * rng.standard_normal(), 0.55 + 0.05 * rng.standard_normal(), 300.0],
                      [1e-5 * rng.standard_normal(), 1e-5 * rng.standard_normal(), 1.0]])
        corner = rng.uniform(300, 700, 2)
        yy, xx = np.mgrid[-20:21, -20:21]
        cam = np.c_[xx.ravel(), yy.ravel()] + np.round(corner)
        proj = np.round(_h_apply(H, cam) + 0.3 * rng.standard_normal(cam.shape))   # integer codes, noisy edges
        bad = rng.random(len(cam)) < 0.03
        proj[bad] += rng.uniform(-50, 50, (bad.sum(), 2))                           # misdecoded pixels
        p, cov, rms, scale, n, A = local_homography(cam, proj, corner)
        truth = _h_apply(H, corner[None])[0]
        assert n < len(cam) and n > 0.9 * len(cam)          # the outliers were dropped
        assert scale == pytest.approx(np.sqrt(abs(np.linalg.det(H[:2, :2]))), rel=0.05)
        assert scale == pytest.approx(np.sqrt(abs(np.linalg.det(A))))
        z.append((p - truth) / np.sqrt(np.diag(cov)))
    z = np.concatenate(z)
    assert np.abs(z).max() < 4.5 and 0.5 < np.std(z) < 1.6


def _blank_pose(maps, rows=None, cols=None):
    """``maps`` with a uniform white frame (no board), cropped to its first ``rows`` × ``cols`` pixels."""
    c = (slice(rows), slice(cols))
    return GrayCodeMaps(maps.column[c], maps.row[c], maps.reason[c], np.full_like(maps.white[c], 128), maps.black[c],
                        maps.projector_size)


@pytest.fixture(scope="module")
def captures(procam_captures):
    return procam_captures                         # decoded once per session (conftest.py)


def test_pose_without_board_is_skipped_and_named(captures):
    target = Checkerboard(9, 7, 75.0)
    caps = list(captures[:2]) + [("blank", _blank_pose(captures[0][1]))]
    obs = procam_observations(caps, target, PROJ)
    assert [n for n, _ in obs.skipped] == ["blank"] and "no board" in obs.skipped[0][1]
    assert obs.camera.n_views == 2 and obs.projector.image_size == PROJ
    with pytest.raises(TargetNotFoundError):        # a small blank: the board search of a full frame takes 2 s
        procam_observations([("blank", _blank_pose(captures[0][1], 96, 128))], target, PROJ)


def test_real_captures_calibrate(captures, procam_calibration):
    target = Checkerboard(9, 7, 75.0)
    res, warned = procam_calibration               # calibrate_procam(captures, target, PROJ, warn=warned.append)
    assert not warned and len(res.observations.poses) == 5
    for p in res.observations.poses:
        assert p.n_projector == p.n_corners == 63 and p.board_decoded_fraction > 0.25
    cam, proj = res.stereo.devices
    assert res.rms < 0.3 and res.stereo.sigma == pytest.approx(1.0, abs=0.3)
    assert abs(proj.model.get("fx") - 1890) < 5 * proj.std["fx"] + 10
    assert abs(proj.model.get("cy") - 857) < 5 * proj.std["cy"] + 10
    assert proj.std["fx"] < 20 and cam.std["fx"] < 20
    # the fx the data support: holding the projector's fx at the published 3953 px costs several times the rms
    start = proj.model.replace(fx=3953.7, fy=3953.7 * proj.model.get("fy") / proj.model.get("fx"))
    held = calibrate_procam(captures, target, PROJ, observations=res.observations.with_camera_sigma(0.0),
                            initial=(None, start), projector_fix=("k3", "fx", "fy"))
    assert held.rms > 4 * res.rms


def test_real_captures_rerun_from_the_observation_files(procam_calibration, tmp_path, capsys):
    """The files calibrate-procam writes let calibrate-stereo rerun the same solve, the joint (--correlated) one
    included: its cross-covariance travels in the projector file (fit_covariance, jacobian, joint_with)."""
    from sightline.cli.stereo import _write_observations_with_std

    target = Checkerboard(9, 7, 75.0)
    # procam_observations(captures, target, PROJ, camera_sigma=0.0), as the session's calibration extracted them
    obs = procam_calibration[0].observations.with_camera_sigma(0.0)
    for correlated in (False, True):
        res = calibrate_procam([], target, PROJ, observations=obs, correlated=correlated)
        assert res.settings["correlated"] is correlated
        o = res.observations
        cam, proj = tmp_path / f"p{correlated}.camera.json", tmp_path / f"p{correlated}.projector.json"
        _write_observations_with_std(cam, o.camera, {v.name: [res.camera_sigma_px] * len(v) for v in o.camera.views})
        joint = None if not correlated else {
            "with": cam.name, "shared_sigma_px": res.settings["shared_camera_sigma_px"],
            "projector_extra_sigma_px": res.settings["projector_extra_sigma_px"],
            "fit_covariance": o.fit_covariance, "jacobian": o.jacobian}
        _write_observations_with_std(proj, o.projector, o.projector_std, joint)
        rc, out, err = _run(["calibrate-stereo", cam, proj, "--fix", "k3", "-o", tmp_path / "s.json", "--json"], capsys)
        assert rc == 0, err
        d = json.loads(out)
        assert d["rms_px"] == pytest.approx(res.rms, rel=1e-9)
        assert d["devices"][1]["std"]["fx"] == pytest.approx(res.stereo.devices[1].std["fx"], rel=1e-6)
    # without its partner file the correlated points are solved as independent ones, with a warning
    rc, out, err = _run(["calibrate-stereo", tmp_path / "pFalse.camera.json", proj, "--fix", "k3", "-o",
                         tmp_path / "s2.json"], capsys)
    assert rc == 0 and "solved as independent points" in err


# ------------------------------------------------------------------------------------------ command line
def _run(argv, capsys):
    from sightline.cli import main

    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def _error(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and lines[-1].startswith("error: "), err
    return lines[-1]


def _small_capture(folder, proj=(100, 60), shape=(50, 70), n_extra=0, odd_size=False):
    import cv2

    from sightline.detect.graycode import graycode_patterns

    folder.mkdir(parents=True, exist_ok=True)
    pats = graycode_patterns(proj)
    frames = [cv2.resize(p, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST) for p in pats]
    frames += frames[:n_extra]
    for i, f in enumerate(frames):
        if odd_size and i == 3:
            f = f[:-2]
        cv2.imwrite(str(folder / f"graycode_{i:02d}.png"), f // 2 + 20)
    return folder


def test_cli_decode_and_bad_input(tmp_path, capsys):
    cap = _small_capture(tmp_path / "cap")
    rc, out, err = _run(["decode", cap, "--layout", "opencv-graycode", "--projector", "100x60", "-o",
                         tmp_path / "m.npz", "--json"], capsys)
    assert rc == 0, err
    d = json.loads(out)
    assert d["decoded_fraction"] > 0.5 and len(d["quicklook"]) == 3
    z = np.load(tmp_path / "m.npz")
    assert z["column"].shape == (50, 70) and set(np.unique(z["reason"])) <= {0, 1, 2, 3, 4}
    bad = [
        (["--projector", "100x60"], _small_capture(tmp_path / "extra", n_extra=1), "28"),
        (["--projector", "100x60"], _small_capture(tmp_path / "odd", odd_size=True), "differ in size"),
        (["--projector", "300x60"], cap, "needs 32"),                        # codes that cannot cover 300 columns
        (["--projector", "100x60", "--black-threshold", "-3"], cap, "threshold"),
        (["--projector", "100x60", "--white-threshold", "1e6"], cap, "threshold"),
        (["--projector", "100"], cap, "WIDTHxHEIGHT"),
    ]
    for opts, folder, msg in bad:
        rc, out, err = _run(["decode", folder, "--layout", "opencv-graycode", "-o", tmp_path / "x.npz"] + opts, capsys)
        assert rc == 2 and msg in _error(err), (opts, err)
    assert not (tmp_path / "x.npz").exists()


def test_cli_calibrate_stereo_views_that_match_nothing(tmp_path, capsys):
    from sightline.io import write_observations
    from sightline.observations import Observations, View

    t = Checkerboard(9, 6, 30.0)
    v = lambda n: View(n, np.arange(6), np.full((6, 2), 10.0))          # noqa: E731
    write_observations(tmp_path / "a.json", Observations(t, (640, 480), (v("x.png"), v("y.png"), v("z.png"))))
    write_observations(tmp_path / "b.json", Observations(t, (640, 480), (v("p.png"), v("q.png"), v("r.png"))))
    rc, _, err = _run(["calibrate-stereo", tmp_path / "a.json", tmp_path / "b.json", "-o", tmp_path / "s.json"], capsys)
    assert rc == 2 and "match nothing" in _error(err)
    rc, _, err = _run(["calibrate-stereo", tmp_path / "a.json", "-o", tmp_path / "s.json"], capsys)
    assert rc == 2 and "at least 2" in _error(err)
    assert not (tmp_path / "s.json").exists()


def test_cli_calibrate_procam_no_board_is_an_error(tmp_path, capsys):
    cap = _small_capture(tmp_path / "cap")
    rc, _, err = _run(["calibrate-procam", cap, "--target", "checkerboard:9x7:75", "--projector", "100x60",
                       "-o", tmp_path / "p.json"], capsys)
    assert rc == 2 and "cap" in _error(err) and "no board" in _error(err)
    assert not (tmp_path / "p.json").exists()


def test_simulated_unit_against_truth():
    """calibrate-procam on the simulated camera + projector unit (sightline.synth.procam): every parameter within
    3 sigma of the truth and σ̂ ≈ 1 (the corner std are right) with the corners independent (default); whitened
    jointly with their 4 × 4 covariance (``correlated``) within 3.5 sigma. 3 seeds here; the 10-seed study is
    ``python benchmarks/bench_procam_sim.py 10 [--correlated]`` (docs/stereo.md)."""
    from sightline.detect.graycode import decode_graycode
    from sightline.synth.procam import ProcamUnit, simulate_procam

    unit = ProcamUnit()
    zs, zj = [], []
    for seed in range(3):
        caps, truth = simulate_procam(unit, seed=seed)
        assert len(caps) == len(truth) == 6 and len(caps[0][1]) == 2 * (9 + 9) + 2
        dec = [(n, decode_graycode(f, unit.projector_size, source=n)) for n, f in caps]
        res = calibrate_procam(dec, unit.board, unit.projector_size)
        assert res.stereo.sigma == pytest.approx(1.0, abs=0.25) and res.rms < 0.05
        for d, t in zip(res.stereo.devices, (unit.camera, unit.projector)):
            zs += [(d.model.get(k) - t.get(k)) / d.std[k] for k in t.param_names if d.std[k] > 0]
        p = res.stereo.poses[1]
        zs += list((p.pose.vector - unit.projector_from_camera.vector) / p.std)
        joint = calibrate_procam([], unit.board, unit.projector_size, observations=res.observations, correlated=True)
        # the cross-covariance is used: most of the camera corners' error is shared by their projector points
        # (nothing else is wrong in the simulation), and the solve differs from the independent one
        assert 0.8 * res.camera_sigma_px < joint.settings["shared_camera_sigma_px"] <= res.camera_sigma_px
        assert joint.stereo.sigma == pytest.approx(1.0, abs=0.25)
        assert joint.stereo.devices[1].std["fx"] != pytest.approx(res.stereo.devices[1].std["fx"], rel=0.02)
        for d, t in zip(joint.stereo.devices, (unit.camera, unit.projector)):
            zj += [(d.model.get(k) - t.get(k)) / d.std[k] for k in t.param_names if d.std[k] > 0]
        p = joint.stereo.poses[1]
        zj += list((p.pose.vector - unit.projector_from_camera.vector) / p.std)
    z, zj = np.array(zs), np.array(zj)
    assert z.size == zj.size == 3 * (2 * 8 + 6)
    assert np.abs(z).max() <= 3                                  # measured 2.62 (rms 1.15)
    # the joint mode is not within 3σ everywhere: seed 1's focal lengths at 3.04σ (docs/stereo.md, simulation)
    assert np.abs(zj).max() <= 3.5 and np.sqrt(np.mean(zj**2)) <= 1.5      # measured 3.04, rms 1.24


def test_joint_covariance_is_the_projector_point_given_the_camera_corner():
    """Σ of (camera corner, projector point = H(camera corner)): its conditional covariance of the projector point
    given the camera corner is the fit's alone; the cross block is s_s² A (Monte Carlo check)."""
    from sightline.calibrate.procam import joint_covariance

    rng = np.random.default_rng(3)
    A = np.array([[[0.6, 0.05], [-0.02, 0.7]]])
    C = np.array([[[4e-4, 1e-4], [1e-4, 2e-4]]])
    S = joint_covariance([0.02], A, C)[0]
    cond = S[2:, 2:] - S[2:, :2] @ np.linalg.inv(S[:2, :2]) @ S[:2, 2:]
    assert np.allclose(cond, C[0]) and np.allclose(S, S.T)
    ec = 0.02 * rng.standard_normal((200000, 2))
    ep = ec @ A[0].T + rng.multivariate_normal([0, 0], C[0], len(ec))
    assert np.allclose(np.cov(np.c_[ec, ep].T), S, atol=2e-5)
    half = joint_covariance([0.02], A, C, shared_std=[0.01], projector_extra=0.005)[0]
    assert np.allclose(half[2:, :2], 1e-4 * A[0]) and np.allclose(half[:2, :2], 4e-4 * np.eye(2))
    assert np.allclose(half[2:, 2:], C[0] + 1e-4 * A[0] @ A[0].T + 2.5e-5 * np.eye(2))
