"""One parametrised suite over every registered camera model (DESIGN.md, example 8)."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from sightline.errors import ModelError, ShapeError
from sightline.models import MODELS, CameraModel, get_spec
from sightline.models.stages import OPENCV_DISTORTION_ORDER, OPENCV_TILTED_ORDER, Pinhole, RadTanDistortion

MODEL_NAMES = sorted(MODELS)
SIZE = (1280, 960)
SEEDS = range(4)

# realistic ranges of the parameters (uniform draws)
RANGES = {"k1": 0.4, "k2": 0.2, "p1": 0.003, "p2": 0.003, "k3": 0.1, "k4": 0.05, "k5": 0.02, "k6": 0.01,
          "tau_x": 0.1, "tau_y": 0.1, "alpha_s": 0.1, "beta_s": 0.1}   # tilts in radians
# models whose parameters of the same name mean something else: (low, high) per parameter
MODEL_RANGES = {
    # Kannala-Brandt coefficients of theta (radians), typical of fitted fisheye lenses
    "fisheye": {"k1": (-0.1, 0.1), "k2": (-0.03, 0.03), "k3": (-0.01, 0.01), "k4": (-0.003, 0.003)},
    # double sphere: EuRoC/TUM-VI lenses have xi ~ -0.2..0, alpha ~ 0.5..0.65
    "ds": {"xi": (-0.3, 0.6), "alpha": (0.3, 0.7)},
}


def draw_range(name, param):
    """(low, high) of a parameter's uniform draw."""
    if param in MODEL_RANGES.get(name, {}):
        return MODEL_RANGES[name][param]
    return -RANGES[param], RANGES[param]


def random_model(name, rng, skew=0.0):
    spec = get_spec(name)
    vals = {"fx": rng.uniform(300, 1500), "fy": rng.uniform(300, 1500),
            "cx": (SIZE[0] - 1) / 2 + rng.uniform(-30, 30), "cy": (SIZE[1] - 1) / 2 + rng.uniform(-30, 30),
            "skew": skew}
    # the perpendicular-plane polynomial (measured -> ideal) folds near r = 0.8 at the full ranges: use a third
    scale = 1.0 if isinstance(spec.distortion, RadTanDistortion) else 0.3
    for n in spec.projection.names + spec.distortion.names + spec.sensor.names:
        lo, hi = draw_range(name, n)
        vals[n] = scale * rng.uniform(lo, hi) if n not in MODEL_RANGES.get(name, {}) else rng.uniform(lo, hi)
    return CameraModel.create(name, SIZE, **{k: v for k, v in vals.items() if k in spec.param_names})


def random_pose(rng):
    rvec = rng.normal(size=3)
    rvec *= rng.uniform(0.05, 1.2) / np.linalg.norm(rvec)
    tvec = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(400, 900)])
    return rvec, tvec


def world_points_in_front(rng, rvec, tvec, n, max_radius):
    """World points whose camera-frame normalized radius is below ``max_radius``."""
    from sightline.geometry import matrix_from_rotvec

    R = matrix_from_rotvec(rvec)
    z = rng.uniform(300, 1200, n)
    rad = max_radius * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(0, 2 * np.pi, n)
    q = np.stack([rad * np.cos(ang) * z, rad * np.sin(ang) * z, z], -1)
    return (q - tvec) @ R          # R^T (q - t)


def monotonic_radius(model, r_max=3.0, n=30001):
    """Normalized radius where the radial map r·(1+k1r²+k2r⁴+k3r⁶)/(1+k4r²+k5r⁴+k6r⁶) stops increasing.

    Other distortion stages (fisheye, none) are monotonic over the ranges drawn here: ``r_max``."""
    if not isinstance(model.spec.distortion, RadTanDistortion):
        return r_max
    c = dict.fromkeys(OPENCV_DISTORTION_ORDER, 0.0)
    c.update({k: v for k, v in model.as_dict().items() if k in c})
    r = np.linspace(0, r_max, n)
    r2 = r * r
    num = 1 + c["k1"] * r2 + c["k2"] * r2**2 + c["k3"] * r2**3
    den = 1 + c["k4"] * r2 + c["k5"] * r2**2 + c["k6"] * r2**3
    g = r * num / den
    bad = (np.diff(g) <= 0) | (den[1:] <= 0)
    return r[np.argmax(bad)] if bad.any() else r_max


def central_difference(f, x, steps):
    x = np.asarray(x, float)
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, -1)


def assert_jacobian_close(J, J_fd, rtol=1e-6, what=""):
    """Column-wise relative comparison (scale: the column's largest entry)."""
    J = J.reshape(-1, J.shape[-1])
    J_fd = J_fd.reshape(-1, J_fd.shape[-1])
    scale = np.maximum(np.abs(J_fd).max(0), 1e-12)
    err = np.abs(J - J_fd).max(0) / scale
    assert np.all(err < rtol), f"{what}: relative column errors {err}"


def param_steps(model):
    steps = []
    for n, v in model.as_dict().items():
        if n in ("fx", "fy", "cx", "cy"):
            steps.append(1e-4 * max(abs(v), 1.0))
        else:                       # skew and distortion coefficients
            steps.append(1e-6)
    return np.array(steps)


# ---------------------------------------------------------------------------------------------- registry
def test_registry_is_consistent():
    assert {"pinhole", "opencv5", "opencv8"} <= set(MODELS)
    for name, spec in MODELS.items():
        assert spec.name == name
        assert spec.param_names[:5] == ("fx", "fy", "cx", "cy", "skew")
        assert len(set(spec.param_names)) == spec.n_params
        assert set(spec.default_fixed) <= set(spec.param_names)
        if spec.opencv_compatible:       # cv2.projectPoints reads the whole lens from the layout
            assert spec.opencv_layout in (OPENCV_DISTORTION_ORDER[:5], OPENCV_DISTORTION_ORDER, OPENCV_TILTED_ORDER)
            assert set(spec.distortion.names + spec.sensor.names) <= set(spec.opencv_layout)
            assert isinstance(spec.projection, Pinhole)
        # every parameter has a draw range, so the parametrised suite below covers the model
        for n in spec.projection.names + spec.distortion.names + spec.sensor.names:
            lo, hi = draw_range(name, n)
            assert lo < hi


def test_unknown_model_is_named():
    with pytest.raises(ModelError, match="unknown camera model 'fisheye9'; known: .*opencv5"):
        get_spec("fisheye9")
    with pytest.raises(ModelError, match="unknown camera model"):
        CameraModel("fisheye9", np.ones(5), SIZE)


# ---------------------------------------------------------------------------------------------- projection
@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("seed", SEEDS)
def test_project_matches_opencv(name, seed):
    spec = get_spec(name)
    if not spec.opencv_compatible:
        pytest.skip(f"{name} is not cv2.projectPoints-compatible")
    rng = np.random.default_rng(100 + seed)
    m = random_model(name, rng)
    rvec, tvec = random_pose(rng)
    r_ok = min(0.8 * monotonic_radius(m), 1.2)
    P = world_points_in_front(rng, rvec, tvec, 300, r_ok)
    ours = m.project(P, rvec, tvec)
    ref, _ = cv2.projectPoints(P, rvec, tvec, m.K, m.opencv_distortion())
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), rtol=0, atol=1e-9)
    # the same points given in the camera frame, no pose
    from sightline.geometry import matrix_from_rotvec

    q = P @ matrix_from_rotvec(rvec).T + tvec
    np.testing.assert_allclose(m.project(q), ours, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_skew_against_hand_formula(name):
    """cv2.projectPoints ignores skew; check u = fx x_d + s y_d + cx by hand (x_d from the zero-skew model)."""
    rng = np.random.default_rng(7)
    m0 = random_model(name, rng)
    s = 3.7
    m = m0.replace(skew=s)
    q = world_points_in_front(rng, np.zeros(3), np.zeros(3), 100, 0.6)
    uv0 = m0.project(q)
    fx, fy, cx, cy = (m0.get(k) for k in ("fx", "fy", "cx", "cy"))
    xd = (uv0[:, 0] - cx) / fx
    yd = (uv0[:, 1] - cy) / fy
    expected = np.stack([fx * xd + s * yd + cx, fy * yd + cy], -1)
    np.testing.assert_allclose(m.project(q), expected, rtol=0, atol=1e-9)
    assert np.allclose(m.K, [[fx, s, cx], [0, fy, cy], [0, 0, 1]])


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_distortion_formula_by_hand(name):
    """The radial-tangential (rational) formula written out, independent of OpenCV."""
    spec = get_spec(name)
    if spec.has_tilt or not isinstance(spec.distortion, RadTanDistortion) or not isinstance(spec.projection, Pinhole):
        pytest.skip("tilted models and other projections have their own hand formulas (test_scheimpflug.py, "
                    "test_fisheye.py)")
    rng = np.random.default_rng(11)
    m = random_model(name, rng)
    c = dict.fromkeys(OPENCV_DISTORTION_ORDER, 0.0)
    c.update({k: v for k, v in m.as_dict().items() if k in c})
    q = world_points_in_front(rng, np.zeros(3), np.zeros(3), 50, 0.7)
    x, y = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
    r2 = x * x + y * y
    rad = (1 + c["k1"] * r2 + c["k2"] * r2**2 + c["k3"] * r2**3) / (1 + c["k4"] * r2 + c["k5"] * r2**2 + c["k6"] * r2**3)
    xd = x * rad + 2 * c["p1"] * x * y + c["p2"] * (r2 + 2 * x * x)
    yd = y * rad + c["p1"] * (r2 + 2 * y * y) + 2 * c["p2"] * x * y
    expected = np.stack([m.get("fx") * xd + m.get("cx"), m.get("fy") * yd + m.get("cy")], -1)
    np.testing.assert_allclose(m.project(q), expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("seed", SEEDS)
def test_unproject_inverts_project(name, seed):
    rng = np.random.default_rng(200 + seed)
    m = random_model(name, rng, skew=rng.uniform(-2, 2))
    r_ok = 0.9 * monotonic_radius(m)
    q = world_points_in_front(rng, np.zeros(3), np.zeros(3), 2000, min(r_ok, 2.0))
    uv = m.project(q)
    w, h = m.image_size
    inside = np.all(np.isfinite(uv), -1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    assert inside.sum() >= 100, "the test drew too few points inside the image"
    rays = m.unproject(uv[inside])
    u = q[inside] / np.linalg.norm(q[inside], axis=1, keepdims=True)
    assert np.all(np.isfinite(rays))
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-14)
    assert np.all(rays[:, 2] > 0)
    assert np.abs(np.cross(u, rays)).max() < 1e-10
    # undistort_points gives the normalized coordinates of the same rays
    xn = m.undistort_points(uv[inside])
    np.testing.assert_allclose(xn, q[inside, :2] / q[inside, 2:], atol=1e-10)


@pytest.mark.parametrize("name", [n for n in MODEL_NAMES if "k1" in MODELS[n].param_names
                                  and isinstance(MODELS[n].distortion, RadTanDistortion)])
def test_unproject_beyond_the_fold_is_nan(name):
    """Strong barrel distortion: r(1 + k1 r²) peaks at r = 1/√(3|k1|); distorted radii beyond its maximum
    have no preimage, and unproject says so with NaN rather than a wrong ray."""
    m = CameraModel.create(name, SIZE, fx=800, fy=800, k1=-0.4)
    r_peak = 1 / np.sqrt(3 * 0.4)
    g_peak = r_peak * (1 - 0.4 * r_peak**2)
    cx, cy = m.get("cx"), m.get("cy")
    good = m.unproject([cx + 800 * 0.9 * g_peak, cy])
    assert np.all(np.isfinite(good))
    bad = m.unproject([[cx + 800 * 1.05 * g_peak, cy], [cx, cy + 800 * 1.2 * g_peak]])
    assert np.all(np.isnan(bad))


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_points_behind_the_camera_are_nan(name):
    """Pinhole projections see nothing at z <= 0; every projection sees neither the center nor the
    point straight behind it (wide projections see the rest of the half-space behind)."""
    m = random_model(name, np.random.default_rng(3))
    pinhole = isinstance(m.spec.projection, Pinhole)
    q = np.array([[0.1, 0.2, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]
                 + ([[0.1, 0.2, -1.0], [1.0, -1.0, -1e-9]] if pinhole else []))
    uv = m.project(q)
    assert np.all(np.isfinite(uv[0]))
    assert np.all(np.isnan(uv[1:]))
    uv2, J = m.project(q, jacobians=True)
    np.testing.assert_array_equal(np.isnan(uv2), np.isnan(uv))
    # with a pose: a camera turned around sees nothing of the same points (a wide one: not the point moved
    # straight behind it)
    if pinhole:
        uv3 = m.project(q[:1], rvec=[0.0, np.pi, 0.0], tvec=[0.0, 0.0, 0.0])
    else:
        uv3 = m.project([0.0, 0.0, 1.0], rvec=[0.0, 0.0, 0.0], tvec=[0.0, 0.0, -2.0])
    assert np.all(np.isnan(uv3))


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_project_broadcasts_and_keeps_shape(name):
    rng = np.random.default_rng(5)
    m = random_model(name, rng)
    rvec, tvec = random_pose(rng)
    P = world_points_in_front(rng, rvec, tvec, 12, 0.5).reshape(3, 4, 3)
    uv = m.project(P, rvec, tvec)
    assert uv.shape == (3, 4, 2)
    per_point = m.project(P, np.broadcast_to(rvec, P.shape), np.broadcast_to(tvec, P.shape))
    np.testing.assert_allclose(uv, per_point, atol=1e-12)
    uv_j, J = m.project(P, rvec, tvec, jacobians=True)
    np.testing.assert_allclose(uv_j, uv, atol=1e-12)
    assert J.points.shape == (3, 4, 2, 3) and J.pose.shape == (3, 4, 2, 6)
    assert J.intrinsics.shape == (3, 4, 2, m.spec.n_params)


# ---------------------------------------------------------------------------------------------- Jacobians
@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("seed", SEEDS[:3])
def test_jacobians_without_pose(name, seed):
    rng = np.random.default_rng(300 + seed)
    m = random_model(name, rng, skew=rng.uniform(-2, 2))
    q = world_points_in_front(rng, np.zeros(3), np.zeros(3), 40, 0.8)
    uv, J = m.project(q, jacobians=True)
    assert J.pose is None
    assert J.points.shape == (40, 2, 3) and J.intrinsics.shape == (40, 2, m.spec.n_params)
    # points: one 3D point at a time (each point's pixels depend only on it)
    for i in range(0, 40, 7):
        fd = central_difference(lambda x: m.project(x), q[i], 1e-5 * np.abs(q[i]).max() * np.ones(3))
        assert_jacobian_close(J.points[i], fd, what=f"d uv / d q, point {i}")
    fd = central_difference(lambda p: m.replace(p).project(q), m.params, param_steps(m))
    assert_jacobian_close(J.intrinsics, fd, what="d uv / d params")


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("seed", SEEDS[:3])
def test_jacobians_with_pose(name, seed):
    rng = np.random.default_rng(400 + seed)
    m = random_model(name, rng, skew=rng.uniform(-2, 2))
    rvec, tvec = random_pose(rng)
    P = world_points_in_front(rng, rvec, tvec, 40, 0.8)
    uv, J = m.project(P, rvec, tvec, jacobians=True)
    np.testing.assert_allclose(uv, m.project(P, rvec, tvec), atol=1e-12)
    pose = np.r_[rvec, tvec]
    fd = central_difference(lambda x: m.project(P, x[:3], x[3:]), pose, np.r_[np.full(3, 1e-6), np.full(3, 1e-4)])
    assert_jacobian_close(J.pose, fd, what="d uv / d pose")
    fd = central_difference(lambda p: m.replace(p).project(P, rvec, tvec), m.params, param_steps(m))
    assert_jacobian_close(J.intrinsics, fd, what="d uv / d params")
    for i in range(0, 40, 9):
        fd = central_difference(lambda x: m.project(x, rvec, tvec), P[i], np.full(3, 1e-3))
        assert_jacobian_close(J.points[i], fd, what=f"d uv / d P, point {i}")


@pytest.mark.parametrize("name", [n for n in MODEL_NAMES if MODELS[n].opencv_compatible])
def test_jacobians_match_opencv(name):
    """A second, independent reference: cv2.projectPoints' own Jacobian (rvec, tvec, fx, fy, cx, cy, dist)."""
    rng = np.random.default_rng(9)
    m = random_model(name, rng)
    rvec, tvec = random_pose(rng)
    P = world_points_in_front(rng, rvec, tvec, 30, 0.7)
    _, J = m.project(P, rvec, tvec, jacobians=True)
    dist = m.opencv_distortion()
    _, Jcv = cv2.projectPoints(P, rvec, tvec, m.K, dist)
    Jcv = Jcv.reshape(30, 2, -1)
    assert_jacobian_close(J.pose, Jcv[..., :6], rtol=1e-7, what="pose vs cv2")
    names = m.param_names
    for j, n in enumerate(("fx", "fy", "cx", "cy")):
        assert_jacobian_close(J.intrinsics[..., [names.index(n)]], Jcv[..., [6 + j]], rtol=1e-9, what=n)
    for j, n in enumerate(OPENCV_TILTED_ORDER[:len(dist)]):
        if n in names:
            assert_jacobian_close(J.intrinsics[..., [names.index(n)]], Jcv[..., [10 + j]], rtol=1e-7, what=n)


# ---------------------------------------------------------------------------------------------- values
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_json_round_trip(name):
    m = random_model(name, np.random.default_rng(12), skew=0.25)
    d = json.loads(json.dumps(m.to_dict()))
    assert d["model"] == name and d["image_size"] == list(SIZE)
    assert list(d["parameters"]) == list(m.param_names)
    back = CameraModel.from_dict(d)
    assert back == m and hash(back) == hash(m)
    assert back.params.tobytes() == m.params.tobytes()      # bit-exact floats through JSON


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_from_dict_rejects_bad_files(name):
    d = random_model(name, np.random.default_rng(13)).to_dict()
    missing = json.loads(json.dumps(d))
    del missing["parameters"]["fy"]
    with pytest.raises(ModelError, match=r"missing parameter\(s\) \['fy'\]"):
        CameraModel.from_dict(missing)
    extra = json.loads(json.dumps(d))
    extra["parameters"]["k9"] = 0.0
    with pytest.raises(ModelError, match=r"unknown parameter\(s\) \['k9'\]"):
        CameraModel.from_dict(extra)
    no_size = {k: v for k, v in d.items() if k != "image_size"}
    with pytest.raises(ModelError, match="malformed camera model.*image_size"):
        CameraModel.from_dict(no_size)
    with pytest.raises(ModelError, match="unknown camera model"):
        CameraModel.from_dict({**d, "model": "nope"})
    with pytest.raises(ModelError, match="finite"):
        CameraModel.from_dict({**d, "parameters": {**d["parameters"], "fx": float("nan")}})


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_immutability(name):
    m = random_model(name, np.random.default_rng(14))
    assert not m.params.flags.writeable
    with pytest.raises(ValueError):
        m.params[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.name = "pinhole"
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.params = np.zeros(m.spec.n_params)
    # the model owns a copy of what it was given
    src = np.array(m.params)
    m2 = CameraModel(name, src, SIZE)
    src[0] = -1.0
    assert m2.params[0] == m.params[0]


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_replace(name):
    m = random_model(name, np.random.default_rng(15))
    fx0 = m.get("fx")
    m2 = m.replace(fx=fx0 + 10, cy=1.0)
    assert m2.get("fx") == fx0 + 10 and m2.get("cy") == 1.0
    assert m.get("fx") == fx0                        # the original is untouched
    assert m2 != m and m2.replace(fx=fx0, cy=m.get("cy")) == m
    p = np.array(m.params) * 1.01
    assert np.array_equal(m.replace(p).params, p)
    assert m.replace(image_size=(640, 480)).image_size == (640, 480)
    with pytest.raises(ModelError, match="has no parameter 'k7'"):
        m.replace(k7=0.1)
    with pytest.raises(ModelError, match=rf"model '{name}' has {m.spec.n_params} parameters"):
        m.replace(np.ones(m.spec.n_params + 1))
    with pytest.raises(ModelError, match="has no parameter 'k7'"):
        m.get("k7")


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("other", MODEL_NAMES)
def test_convert(name, other):
    m = random_model(name, np.random.default_rng(16))
    if type(m.spec.distortion) is not type(get_spec(other).distortion) and \
            set(m.spec.distortion.names) & set(get_spec(other).param_names):
        with pytest.raises(ModelError, match="distortion models differ; fit one to the other"):
            m.convert(other)
        return
    c = m.convert(other)
    assert c.name == other and c.image_size == m.image_size
    for n in c.param_names:
        assert c.get(n) == (m.get(n) if n in m.param_names else 0.0)
    # converting to a superset with the same projection and back is lossless, and projects identically
    if set(m.param_names) <= set(c.param_names) and m.spec.projection == c.spec.projection:
        assert c.convert(name) == m
        q = world_points_in_front(np.random.default_rng(1), np.zeros(3), np.zeros(3), 20, 0.6)
        np.testing.assert_allclose(c.project(q), m.project(q), atol=1e-12)
    with pytest.raises(ModelError, match="unknown camera model"):
        m.convert("nope")


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_create_defaults_and_errors(name):
    m = CameraModel.create(name, (640, 480), fx=500, fy=510)
    assert m.get("cx") == 319.5 and m.get("cy") == 239.5
    assert all(m.get(n) == 0.0 for n in m.param_names[4:])
    if m.spec.opencv_layout:
        assert m.opencv_distortion().shape == ((14,) if "tau_x" in m.param_names else (4,) if name == "fisheye"
                                               else (8,) if "k4" in m.param_names else (5,))
    else:
        with pytest.raises(ModelError, match="no OpenCV distortion-coefficient vector"):
            m.opencv_distortion()
    with pytest.raises(ModelError, match=r"has no parameter\(s\) \['q1'\]"):
        CameraModel.create(name, (640, 480), fx=500, fy=500, q1=1.0)
    with pytest.raises(ModelError, match=r"has \d+ parameters \(fx fy cx cy skew.*\), got 3"):
        CameraModel(name, [1.0, 2.0, 3.0], (640, 480))
    with pytest.raises(ModelError, match="must be finite"):
        CameraModel(name, np.r_[np.inf, np.ones(m.spec.n_params - 1)], (640, 480))


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_bad_shapes_raise_shape_error(name):
    m = random_model(name, np.random.default_rng(17))
    with pytest.raises(ShapeError, match=r"points must be \(\.\.\., 3\), got \(4, 2\)"):
        m.project(np.ones((4, 2)))
    with pytest.raises(ShapeError, match=r"pixels must be \(\.\.\., 2\), got \(4, 3\)"):
        m.unproject(np.ones((4, 3)))
    # a ShapeError is a ValueError (no bare exceptions for bad input)
    assert issubclass(ShapeError, ValueError) and issubclass(ModelError, ValueError)
