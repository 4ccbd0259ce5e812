"""Adding a model touches only models/, the registry and the tests: a projection defined here, registered, used.

The toy is Mei's unified projection (one parameter ξ: the unit sphere seen from (0, 0, −ξ); ξ = 0 is
the pinhole), followed by OpenCV's k1 k2 — nothing in sightline knows it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import test_models
from sightline.errors import ModelError
from sightline.geometry import matrix_from_rotvec
from sightline.models import MODELS, CameraModel, ModelSpec, Projection, get_spec, register, registered, unregister
from sightline.models.stages import RadTanDistortion

SIZE = (1280, 960)


@dataclass(frozen=True)
class Unified:
    """``x = (q_x, q_y) / (q_z + ξ |q|)``; visible where ``q_z + ξ |q| > 0`` (0 ≤ ξ ≤ 1)."""

    names: tuple[str, ...] = ("xi",)

    def forward(self, q, p):
        (xi,) = p
        q = np.asarray(q, float)
        d = np.linalg.norm(q, axis=-1)
        den = q[..., 2] + xi * d
        x = q[..., :2] / den[..., None]
        gden = xi * q / d[..., None]
        gden[..., 2] += 1.0
        J = -x[..., :, None] * gden[..., None, :] / den[..., None, None]
        J[..., 0, 0] += 1 / den
        J[..., 1, 1] += 1 / den
        Jp = (-x * (d / den)[..., None])[..., None]
        return x, J, Jp

    def visible(self, q, p):
        q = np.asarray(q, float)
        d = np.linalg.norm(q, axis=-1)
        return (q[..., 2] + p[0] * d > 0) & (d > 0)

    def inverse(self, x, p):
        (xi,) = p
        r2 = (x * x).sum(-1)
        eta = (xi + np.sqrt(1 + (1 - xi * xi) * r2)) / (1 + r2)
        return np.concatenate([x * eta[..., None], (eta - xi)[..., None]], axis=-1)


TOY = ModelSpec("toy-unified", "Mei's unified projection + k1 k2 (a test's own model)", RadTanDistortion(("k1", "k2")),
                projection=Unified(), opencv_compatible=False)


def rays_at_angles(rng, n, theta_max):
    th = rng.uniform(0, theta_max, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)


def fd(f, x, h):
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h[i]
        cols.append((f(x + e) - f(x - e)) / (2 * h[i]))
    return np.stack(cols, -1)


def rel_err(J, J_fd):
    J, J_fd = J.reshape(-1, J.shape[-1]), J_fd.reshape(-1, J_fd.shape[-1])
    return float((np.abs(J - J_fd).max(0) / np.maximum(np.abs(J_fd).max(0), 1e-12)).max())


def test_the_toy_satisfies_the_protocol():
    assert isinstance(Unified(), Projection)


def test_a_projection_from_a_test_file_registers_projects_and_unregisters():
    assert TOY.name not in MODELS
    with registered(TOY):
        assert get_spec("toy-unified") is TOY
        m = CameraModel.create("toy-unified", SIZE, fx=400.0, fy=402.0, cx=640.0, cy=480.0, xi=0.9, skew=0.2)
        assert m.param_names == ("fx", "fy", "cx", "cy", "skew", "xi", "k1", "k2")
        # round trip over a 300-degree field of view (xi = 0.9 sees up to acos(-0.9) = 154 degrees off axis)
        rng = np.random.default_rng(1)
        q = rays_at_angles(rng, 3000, np.radians(150))
        rays = m.unproject(m.project(q * 2.0))
        assert np.abs(rays - q).max() < 1e-10 and (q[:, 2] < 0).any()
        assert np.isnan(m.project([[0.0, 0.3, -0.95]])).all()             # outside its cone
        # with distortion, a pose, and every Jacobian against central differences
        m = m.replace(k1=-0.05, k2=0.005)
        q = rays_at_angles(rng, 30, np.radians(90)) * rng.uniform(1, 3, (30, 1))
        np.testing.assert_allclose(m.unproject(m.project(q)), q / np.linalg.norm(q, axis=1, keepdims=True),
                                   atol=1e-10)
        rvec, tvec = np.array([0.2, -0.1, 0.3]), np.array([0.1, 0.0, -0.2])
        P = (q - tvec) @ matrix_from_rotvec(rvec)
        _, J = m.project(P, rvec, tvec, jacobians=True)
        errs = [rel_err(J.intrinsics, fd(lambda p: m.replace(p).project(P, rvec, tvec), m.params.copy(),
                                         np.r_[1e-4 * m.params[:4], np.full(4, 1e-6)])),
                rel_err(J.pose, fd(lambda v: m.project(P, v[:3], v[3:]), np.r_[rvec, tvec], np.full(6, 1e-7)))]
        for i in range(0, 30, 5):
            errs.append(rel_err(J.points[i], fd(lambda x: m.project(x, rvec, tvec), P[i], np.full(3, 1e-6))))
        assert max(errs) < 1e-6, errs
        # camera files know it through the registry
        assert CameraModel.from_dict(m.to_dict()) == m
    assert TOY.name not in MODELS
    with pytest.raises(ModelError, match="unknown camera model 'toy-unified'"):
        CameraModel.create("toy-unified", SIZE, fx=1.0, fy=1.0)


GENERIC = ["test_unproject_inverts_project", "test_jacobians_without_pose", "test_jacobians_with_pose",
           "test_skew_against_hand_formula", "test_points_behind_the_camera_are_nan",
           "test_project_broadcasts_and_keeps_shape", "test_json_round_trip", "test_from_dict_rejects_bad_files",
           "test_replace", "test_create_defaults_and_errors", "test_bad_shapes_raise_shape_error"]


@pytest.mark.parametrize("test", GENERIC)
def test_the_generic_model_suite_runs_on_the_toy(test, monkeypatch):
    """The parametrised suite of tests/test_models.py needs nothing but a draw range for the new parameter."""
    monkeypatch.setitem(test_models.MODEL_RANGES, "toy-unified", {"xi": (0.0, 0.9)})
    with registered(TOY):
        fn = getattr(test_models, test)
        fn("toy-unified", 0) if "seed" in fn.__code__.co_varnames[:fn.__code__.co_argcount] else fn("toy-unified")


def test_register_checks_protocols_and_names():
    class NoVisible:
        names = ()

        def forward(self, q, p):
            return q[..., :2], None, None

        def inverse(self, x, p):
            return x

    with pytest.raises(ModelError, match="lacks the Projection protocol"):
        register(ModelSpec("x-bad", "no visible()", RadTanDistortion(()), projection=NoVisible()))
    with pytest.raises(ModelError, match="already registered"):
        register(ModelSpec("opencv5", "again", RadTanDistortion(())))
    with pytest.raises(ModelError, match="parameter names repeat"):
        register(ModelSpec("x-rep", "k1 twice", RadTanDistortion(("k1",)), projection=Unified(names=("k1",))))
    with pytest.raises(ModelError, match="opencv_layout lacks"):
        register(ModelSpec("x-cv", "unified is not OpenCV's", RadTanDistortion(("k1",)), projection=Unified(),
                           opencv_layout=("k1", "k2", "p1", "p2", "k3")))
    with pytest.raises(ModelError, match="neither parameters nor OpenCV coefficients"):
        register(ModelSpec("x-lay", "typo", RadTanDistortion(("k1",)), opencv_layout=("k1", "kk2")))
    assert not {"x-bad", "x-rep", "x-cv", "x-lay"} & set(MODELS)


def test_unregister():
    register(TOY)
    try:
        assert unregister("toy-unified") is TOY
    finally:
        MODELS.pop("toy-unified", None)
    assert "toy-unified" not in MODELS
    with pytest.raises(ModelError, match="unknown camera model"):
        unregister("toy-unified")
