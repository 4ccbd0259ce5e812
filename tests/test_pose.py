"""The Pose value type and the one posed-camera type."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sightline.errors import ShapeError, SightlineError
from sightline.geometry import Pose
from sightline.models import CameraModel, PosedCamera

vec3 = st.lists(st.floats(-3, 3, allow_nan=False), min_size=3, max_size=3)


@settings(max_examples=60, deadline=None)
@given(vec3, vec3, vec3, vec3)
def test_compose_inverse_apply_agree(r1, t1, r2, t2):
    a, b = Pose.from_rvec(r1, t1), Pose.from_rvec(r2, t2)
    P = np.array([[0.3, -1.0, 2.0], [5.0, 0.1, -0.7]])
    np.testing.assert_allclose((a @ b).apply(P), a.apply(b.apply(P)), atol=1e-12)
    np.testing.assert_allclose(a.inverse().apply(a.apply(P)), P, atol=1e-12)
    np.testing.assert_allclose((a @ a.inverse()).matrix, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(a.inverse().t, a.center, atol=1e-12)


def test_file_forms_round_trip():
    p = Pose.from_rvec([0.2, -0.1, 0.4], [10.0, -3.0, 500.0])
    for form in ("rvec", "matrix"):
        assert Pose.from_dict(p.to_dict(form)).allclose(p, 1e-12)
    assert Pose.from_vector(p.vector).allclose(p, 1e-12)
    assert Pose.from_matrix(p.matrix).allclose(p, 1e-12)
    old = {"R_cam_world": p.R.tolist(), "t_cam_world": list(p.t)}
    assert Pose.from_dict(old, rotation_keys=("R_cam_world",), translation_keys=("t_cam_world",)).allclose(p, 1e-12)
    assert Pose.from_center(p.R, p.center).allclose(p, 1e-9)


def test_pose_is_an_immutable_value():
    p = Pose.from_rvec([0.1, 0.0, 0.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        p.t[0] = 5.0
    assert p == Pose(p.R.copy(), p.t.copy())
    assert hash(p) == hash(Pose(p.R.copy(), p.t.copy()))


def test_bad_poses_are_named_errors():
    with pytest.raises(SightlineError, match="not a rotation"):
        Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ShapeError, match=r"t must have shape \(3,\)"):
        Pose(np.eye(3), [1.0, 2.0])
    with pytest.raises(SightlineError, match="finite"):
        Pose(np.eye(3), [np.nan, 0, 0])
    with pytest.raises(SightlineError, match="needs one of"):
        Pose.from_dict({"rvec": [0, 0, 0]})


def test_posed_camera_projects_and_casts_rays_through_the_same_points():
    model = CameraModel.create("opencv5", (640, 480), fx=500, fy=510, k1=-0.2, p1=0.001)
    pose = Pose.from_rvec([0.3, -0.2, 0.1], [20.0, -5.0, 300.0])
    cam = PosedCamera(model, pose, "cam1")
    rng = np.random.default_rng(0)
    P_cam = np.c_[rng.uniform(-40, 40, (20, 2)), rng.uniform(250, 350, 20)]
    P_world = pose.inverse().apply(P_cam)
    uv = cam.project(P_world)
    origin, d = cam.rays(uv)
    np.testing.assert_allclose(origin, pose.center)
    # every world point lies on its ray
    assert np.abs(np.cross(P_world - origin, d)).max() < 1e-9
    np.testing.assert_allclose(uv, model.project(P_world, pose.rvec, pose.t))
    with pytest.raises(SightlineError):
        PosedCamera(model, (pose.rvec, pose.t))
