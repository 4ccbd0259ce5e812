"""Concentric-circle target (Liu 2018): spec, geometry, rendering and detection against truth."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sightline.detect.concentric import detect_concentric, fit_conic, line_conic_intersections, sampson_distance
from sightline.errors import TargetNotFoundError, TargetSpecError
from sightline.geometry import Pose
from sightline.models import CameraModel
from sightline.synth import render_target
from sightline.targets import parse_target, target_from_dict
from sightline.targets.concentric import ConcentricTarget

CAM = CameraModel.create("pinhole", (640, 480), fx=800.0, fy=802.0, cx=322.5, cy=236.0)
SPEC = "concentric:20,40,60:width=1.5"


def test_spec_and_points():
    t = parse_target(SPEC)
    assert isinstance(t, ConcentricTarget)
    assert t.radii == (20.0, 40.0, 60.0) and t.line_width == 1.5 and t.diameter_extent == 60.0
    assert t.n_features == 13
    P = t.points()
    assert np.allclose(P[0], 0) and np.allclose(P[1 + 4 * 2 + 0], [60, 0, 0]) and np.allclose(P[1 + 4 + 3], [0, -40, 0])
    assert target_from_dict(t.to_dict()) == t
    assert parse_target(t.spec()) == t
    t2 = parse_target("concentric:3cm,1cm:80")
    assert t2.radii == (10.0, 30.0) and t2.diameter_extent == 80.0


@pytest.mark.parametrize("spec, match", [
    ("concentric:", "concentric spec is"),
    ("concentric:20,20", "distinct positive radii"),
    ("concentric:20,40:width=25", "line width"),
    ("concentric:20,40:30", "must reach the largest circle"),
    ("concentric:20,x", "radius must be a positive length"),
])
def test_bad_specs(spec, match):
    with pytest.raises(TargetSpecError, match=match):
        parse_target(spec)


def test_color_draws_rings_and_diameters():
    t = parse_target(SPEC)
    assert t.color(np.array([40.0]), np.array([0.3]))[0] == 0.0       # ring ∩ diameter
    assert t.color(np.array([0.0]), np.array([30.0]))[0] == 0.0       # y diameter
    assert t.color(np.array([20.0 * np.cos(1)]), np.array([20.0 * np.sin(1)]))[0] == 0.0
    assert t.color(np.array([30.0]), np.array([10.0]))[0] == 1.0
    assert t.color(np.array([70.0]), np.array([0.0]))[0] == 1.0       # beyond the diameters


def test_conic_fit_and_line_intersection_exact():
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    pts = np.stack([100 + 30 * np.cos(th), 50 + 12 * np.sin(th)], -1)
    C = fit_conic(pts)
    assert np.abs(sampson_distance(C, pts)).max() < 1e-9
    ab = line_conic_intersections(np.array([0.0, 1.0, -50.0]), C, np.array([100.0, 50.0]), np.array([1.0, 0.0]))
    assert np.allclose(ab, [[70, 50], [130, 50]], atol=1e-9)


def _quarter_turn_error(t, det, rvec, tvec):
    """Max pixel error of the detected features against the truth, over the 4 labellings."""
    from sightline.geometry import matrix_from_rotvec

    R = matrix_from_rotvec(rvec)
    errs = []
    for q in range(4):
        Rq = Rotation.from_rotvec([0, 0, q * np.pi / 2]).as_matrix()
        uv = CAM.project(t.points(det.ids) @ Rq.T @ R.T + tvec)
        errs.append(np.abs(uv - det.pixels).max())
    return min(errs)


def test_detection_on_rendered_images():
    t = parse_target(SPEC)
    for k, (rv, tv) in enumerate([([0.5, 0.2, 0.3], [-10, 5, 420]), ([-0.3, 0.6, -1.2], [15, -10, 450])]):
        img = render_target(CAM, Pose.from_rvec(rv, tv), t, supersample=3, blur=0.7, noise=1.0, seed=k)
        det = detect_concentric(img, t, sigma=1.5)
        assert len(det.ids) == t.n_features
        assert _quarter_turn_error(t, det, np.array(rv), np.array(tv, float)) < 0.15
        # the labelling is a right-handed frame seen from the front
        dx, dy = det.directions
        assert dx[0] > 0 and dx[0] * dy[1] - dx[1] * dy[0] > 0


def test_no_target_is_a_clear_error():
    with pytest.raises(TargetNotFoundError, match="no dark lines|concentric target|diameter"):
        detect_concentric(np.full((120, 160), 200, np.uint8), parse_target(SPEC))
