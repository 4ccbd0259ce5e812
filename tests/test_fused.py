"""The fused projection kernel equals the stage-by-stage composition for every model it serves."""

import numpy as np
import pytest

from sightline.models import MODELS, CameraModel
from sightline.models import fused

VALUES = dict(fx=530.0, fy=532.0, cx=320.0, cy=240.0, skew=0.7, k1=-0.29, k2=0.1, p1=0.001, p2=-0.0003,
              k3=0.02, k4=0.01, k5=-0.01, k6=0.003)


@pytest.mark.parametrize("name", [n for n, s in MODELS.items() if fused.supports(s)])
def test_fused_equals_staged(name):
    spec = MODELS[name]
    m = CameraModel.create(name, (640, 480), **{k: v for k, v in VALUES.items() if k in spec.param_names})
    rng = np.random.default_rng(3)
    q = np.c_[rng.uniform(-100, 100, (200, 2)), rng.uniform(300, 600, 200)]
    uv, J = m.project(q, jacobians=True)
    uv_s, dq_s, dp_s = m._project_staged(q, True)
    np.testing.assert_allclose(uv, uv_s, rtol=0, atol=1e-9)
    np.testing.assert_allclose(J.points, dq_s, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J.intrinsics, dp_s, rtol=1e-12, atol=1e-12)
    # without Jacobians, and for points behind the camera
    q[0, 2] = -1.0
    out = m.project(q)
    assert np.isnan(out[0]).all() and np.isfinite(out[1:]).all()
