"""mrcal's two-parameter parabolic board warp, solved jointly with the camera (``board_warp=True``)."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.calibrate.camera import board_warp_basis
from sightline.observations import Observations, View
from sightline.synth import default_camera, default_target
from sightline.synth.views import random_views

NAMES = ("fx", "fy", "cx", "cy", "k1", "k2")


def warped_observations(cam, target, warp, n_views=12, noise=0.1, seed=3):
    rng = np.random.default_rng(seed)
    ids = np.asarray(target.ids, int)
    P = target.points(ids).copy()
    P[:, 2] += board_warp_basis(target, ids) @ np.asarray(warp, float)
    views = []
    for i, pose in enumerate(random_views(cam, target, n_views, seed=seed)):
        uv = cam.project(P, pose.rvec, pose.t)
        views.append(View(f"v{i}", ids, uv + rng.normal(0, noise, uv.shape)))
    return Observations(target, cam.image_size, tuple(views))


def test_basis_is_mrcal_s_parabola():
    t = default_target()                                   # 9 x 6 corners
    b = board_warp_basis(t, t.ids)
    cols = np.asarray(t.ids) % t.cols
    rows = np.asarray(t.ids) // t.cols
    np.testing.assert_allclose(b[:, 0], 4 * cols / (t.cols - 1) * (1 - cols / (t.cols - 1)))
    np.testing.assert_allclose(b[:, 1], 4 * rows / (t.rows - 1) * (1 - rows / (t.rows - 1)))


@pytest.mark.parametrize("warp", [(0.0, 0.0), (1.5, -0.8)])
def test_board_warp_is_recovered_within_3_sigma(warp):
    cam, target = default_camera(), default_target()
    obs = warped_observations(cam, target, warp)
    cal = calibrate_camera(obs, "opencv5", fix=["k3"], board_warp=True)
    z = (cal.board_warp - np.asarray(warp)) / cal.board_warp_std
    print(f"warp {warp}: solved {cal.board_warp.round(4).tolist()} +- {cal.board_warp_std.round(4).tolist()} mm, "
          f"z {z.round(2).tolist()}, rms {cal.rms:.4f}")
    assert np.all(np.abs(z) < 3) and np.all(cal.board_warp_std > 0)
    for n in NAMES:
        assert abs(cal.model.get(n) - cam.get(n)) < 3 * cal.std[n], n
    assert cal.covariance_names == tuple(n for n in cal.model.param_names if n not in cal.fixed)
    flat = calibrate_camera(obs, "opencv5", fix=["k3"])
    if warp != (0.0, 0.0):                                 # ignoring the warp biases the camera
        assert flat.rms > 1.2 * cal.rms
        assert max(abs(flat.model.get(n) - cam.get(n)) / cal.std[n] for n in NAMES) > 3
    else:                                                  # off by default: the flat fit is the same camera
        assert flat.board_warp is None
        assert all(abs(flat.model.get(n) - cal.model.get(n)) < cal.std[n] for n in NAMES)


# ---------------------------------------------------------------------------------------- beside mrcal
MRCAL_SOLVE = r"""
import json, sys
import numpy as np
import mrcal
d = json.load(open(sys.argv[1]))
obs = np.array(d["pixels"])                                  # (Nframes, H, W, 2)
obs = np.concatenate([obs, np.ones(obs.shape[:-1] + (1,))], -1)
Nf = obs.shape[0]
intr = np.array([d["intrinsics"]], float)
frames = np.array(d["frames_rt_toref"], float)
warp = np.zeros(2)
idx = np.zeros((Nf, 3), np.int32)
idx[:, 0] = np.arange(Nf)
idx[:, 2] = -1
stats = mrcal.optimize(intr, np.zeros((0, 6)), frames, None, obs, idx, None, None, "LENSMODEL_OPENCV4",
                       np.array([d["image_size"]], np.int32), calobject_warp=warp,
                       do_optimize_intrinsics_core=True, do_optimize_intrinsics_distortions=True,
                       do_optimize_extrinsics=False, do_optimize_frames=True, do_optimize_calobject_warp=True,
                       calibration_object_spacing=d["spacing"], do_apply_outlier_rejection=False,
                       do_apply_regularization=False, verbose=False)
print(json.dumps({"warp": warp.tolist(), "intrinsics": intr[0].tolist(), "rms": float(stats["rms_reproj_error__pixels"])}))
"""


def test_board_warp_agrees_with_mrcal(tmp_path):
    import json
    import subprocess
    from pathlib import Path

    py = "/usr/bin/python3"
    if not Path(py).exists():
        pytest.skip(f"{py} not found (mrcal comes as Debian's python3-mrcal for the system Python)")
    r = subprocess.run([py, "-c", "import mrcal"], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        pytest.skip(f"mrcal does not import under {py} (apt-get install python3-mrcal)")
    cam = default_camera().convert("radtan4")               # k3 = 0: mrcal's LENSMODEL_OPENCV4 exactly
    target = default_target()
    warp = (1.5, -0.8)
    obs = warped_observations(cam, target, warp)
    cal = calibrate_camera(obs, "radtan4", board_warp=True)
    # the same observations, as mrcal's (Nframes, H, W, 2) grid; sightline's start (its flat fit) for mrcal
    flat = calibrate_camera(obs, "radtan4")
    grid = np.array([v.pixels.reshape(target.rows, target.cols, 2) for v in obs.views])
    assert all(np.array_equal(v.ids, np.arange(target.n_features)) for v in obs.views)
    doc = {"pixels": grid.tolist(), "image_size": list(cam.image_size), "spacing": target.square,
           "intrinsics": [flat.model.get(n) for n in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")],
           "frames_rt_toref": [p.vector.tolist() for p in flat.poses]}
    (tmp_path / "in.json").write_text(json.dumps(doc))
    r = subprocess.run([py, "-c", MRCAL_SOLVE, str(tmp_path / "in.json")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    dw = (np.array(out["warp"]) - cal.board_warp) / cal.board_warp_std
    print(f"mrcal warp {np.round(out['warp'], 5).tolist()}, sightline {cal.board_warp.round(5).tolist()} "
          f"+- {cal.board_warp_std.round(4).tolist()}: difference {np.abs(dw).max():.2g} sigma; "
          f"rms mrcal {out['rms']:.5f} sightline {cal.rms:.5f}")
    assert np.all(np.abs(dw) < 1)
    names = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")
    di = [(a - cal.model.get(n)) / cal.std[n] for a, n in zip(out["intrinsics"], names)]
    print(f"intrinsics: largest difference {max(abs(x) for x in di):.2g} sigma")
    assert max(abs(x) for x in di) < 1


def test_cli_board_warp_writes_the_camera_file_key(tmp_path, capsys):
    """``calibrate --board-warp``: the warp with its std on stdout and as an additive camera-file key."""
    import json

    from sightline.cli import main
    from sightline.io import write_observations

    cam, target = default_camera(), default_target()
    warp = np.array([0.8, -0.5])
    obs_path = tmp_path / "obs.json"
    write_observations(obs_path, warped_observations(cam, target, warp, noise=0.2))
    out = tmp_path / "cam.json"
    assert main(["calibrate", str(obs_path), "--board-warp", "-o", str(out)]) == 0
    assert "board warp x =" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert set(doc["board_warp"]) == {"x", "y", "std"}
    for k, w in zip("xy", warp):
        assert abs(doc["board_warp"][k] - w) <= 3 * doc["board_warp"]["std"][k]
    assert main(["calibrate", str(obs_path), "-o", str(tmp_path / "flat.json")]) == 0
    assert "board_warp" not in json.loads((tmp_path / "flat.json").read_text())


def test_pose_covariance_with_board_warp_is_over_the_intrinsics():
    """The warp is folded into the pose gains, so the pose covariance matches the intrinsics' covariance."""
    from sightline.calibrate.uncertainty import pose_covariance_block, solve_covariance

    cam, target = default_camera(), default_target()
    cal = calibrate_camera(warped_observations(cam, target, np.array([0.8, -0.5])), "opencv5", board_warp=True)
    sc = solve_covariance(cal)
    assert sc.gain.shape[-1] == len(cal.covariance_names) == sc.covariance.shape[0]
    assert pose_covariance_block(cal, target) is not None
