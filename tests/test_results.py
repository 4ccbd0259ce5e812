"""The common result protocol: every calibration result is frozen, conforms and writes JSON; the io writers."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.calibrate.heikkila import calibrate_heikkila_3d
from sightline.calibrate.result import CalibrationResult, conforms, pose_vectors, poses_from_vectors
from sightline.geometry import Pose
from sightline.io import read_camera
from sightline.io.results import view_entries, write_calibration
from sightline.observations import Observations, View
from sightline.synth import default_camera, default_target, random_views, true_pixels


@pytest.fixture(scope="module")
def obs():
    cam, tg = default_camera(), default_target()
    rng = np.random.default_rng(5)
    views = []
    for i, pose in enumerate(random_views(cam, tg, 6, 3)):
        ids, px = true_pixels(cam, pose, tg)
        views.append(View(f"v{i}", ids, px + rng.normal(0, 0.1, px.shape)))
    return Observations(tg, cam.image_size, tuple(views))


@pytest.fixture(scope="module")
def cal(obs):
    return calibrate_camera(obs, "opencv5", fix=("k3",))


def _check(result):
    assert conforms(result) and isinstance(result, CalibrationResult)
    assert dataclasses.is_dataclass(result)
    f = dataclasses.fields(result)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(result, f, None)
    json.dumps(result.to_dict())                       # JSON-ready
    assert np.isfinite(result.rms) and len(np.atleast_1d(result.per_view_rms)) >= 1


def test_camera_calibration_conforms_and_holds_poses(obs, cal):
    _check(cal)
    assert cal.engine is not None and cal.covariance.shape[0] == len(cal.covariance_names)
    assert len(cal.poses) == len(obs.views) and all(isinstance(p, Pose) for p in cal.poses)
    # the poses are the engine's pose block, exactly (rotation vectors kept bit for bit)
    np.testing.assert_array_equal(pose_vectors(cal.poses), cal.engine.values["pose"])
    # and they map the target into the camera: the projection of view 0 lands on its pixels
    v = obs.views[0]
    uv = cal.model.project(cal.poses[0].apply(obs.target.points(v.ids)))
    assert np.sqrt(np.mean(np.sum((uv - v.pixels) ** 2, 1))) < 0.3


def test_heikkila_3d_conforms():
    cam = default_camera()
    rng = np.random.default_rng(1)
    P = rng.uniform([-150, -100, 400], [150, 100, 700], (150, 3))
    res = calibrate_heikkila_3d([(P, cam.project(P) + rng.normal(0, 0.05, (150, 2)))], cam.image_size,
                                model="radtan4")
    _check(res)
    # the points are given in the camera frame: the pose is the identity, within 5 of its std
    assert len(res.poses) == 1
    z = res.poses[0].vector / res.engine.std["pose"][0]
    assert np.all(np.abs(z) < 5), z


def test_pose_vectors_round_trip_exactly():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(50, 3))
    r *= rng.uniform(0, np.pi, (50, 1)) / np.linalg.norm(r, axis=1, keepdims=True)      # canonical: |r| ≤ π
    V = np.c_[r, rng.normal(0, 100, (50, 3))]
    np.testing.assert_array_equal(pose_vectors(poses_from_vectors(V)), V)
    # beyond π too the rotation vector given is kept (the engine's parameters, as they were solved), and
    # the rotation is the same as the canonical vector's
    p = poses_from_vectors([[0, 0, 4.0, 1, 2, 3]])[0]
    np.testing.assert_array_equal(p.rvec, [0, 0, 4.0])
    q = poses_from_vectors([[0, 0, 4.0 - 2 * np.pi, 1, 2, 3]])[0]
    np.testing.assert_allclose(p.R, q.R, atol=1e-12)


def test_write_calibration_writes_the_poses_exactly(tmp_path, obs, cal):
    path = write_calibration(tmp_path / "c.json", cal, obs.target, provenance=False)
    cf = read_camera(path)
    assert cf.model == cal.model and [v.name for v in cf.views] == list(cal.view_names)
    for v, p in zip(cf.views, cal.poses):
        np.testing.assert_array_equal(v.R_cam_target, p.rvec)
        np.testing.assert_array_equal(v.t_cam_target, p.t)
    doc = json.loads(path.read_text())
    assert "provenance" not in doc and doc["fixed"] == list(cal.fixed) and doc["converged"] == cal.converged
    assert [e["name"] for e in view_entries(cal)] == list(cal.view_names)
