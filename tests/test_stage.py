"""Tomasi–Zhang stage centering: model, measurement, procedures (issue 4)."""

import numpy as np
import pytest

from sightline.errors import DegenerateGeometryError, SightlineError
from sightline.geometry import Pose
from sightline.stage import (Rig, aligned_near_edge, axis_from_poses, center_binary, center_least_squares,
                             fit_eccentricity, misalignment, paper_misalignment, paper_misalignment_atan,
                             MisalignmentMeter)
from sightline.synth.stage_rig import StageRig, paper_camera

D_NEAR, D_FAR = 175.0, 4500.0


def test_fig2_value_at_120_deg():
    # issue 4 acceptance: r = 0.1 mm gives 0.049 ± 0.002 deg at phi = 120 deg (d = 175, D = 4500, phi0 = 0)
    a_inf = np.degrees(paper_misalignment(0.1, np.radians(120), D_NEAR))
    a_exact = np.degrees(paper_misalignment(0.1, np.radians(120), D_NEAR, D_FAR))
    assert abs(a_inf - 0.049) < 0.002
    assert abs(a_exact - 0.049) < 0.002
    assert a_exact < a_inf                    # the far edge's own parallax reduces the angle
    phi = np.radians(np.arange(0, 361, 5))
    for r in (0.01, 0.03, 0.1, 0.3, 1.0):
        np.testing.assert_allclose(paper_misalignment(r, phi, D_NEAR), paper_misalignment_atan(r, phi, D_NEAR),
                                   atol=1e-9)
    # scales ~linearly with r for small r
    assert paper_misalignment(1.0, np.pi, D_NEAR) == pytest.approx(10 * paper_misalignment(0.1, np.pi, D_NEAR), rel=0.02)


@pytest.mark.parametrize("phi0", [0.0, 0.7, -2.0])
def test_paper_frame_matches_ours(phi0):
    r = 0.3
    e = r * np.array([np.cos(phi0), np.sin(phi0)])
    phi = np.radians(np.linspace(-150, 150, 13))
    H = e + np.array([0.0, D_FAR])
    G = aligned_near_edge(e, D_NEAR + e[1], H)
    ours = misalignment(e, -phi, G, H)             # the paper's phi is our -phi
    np.testing.assert_allclose(np.abs(ours), paper_misalignment(r, phi, D_NEAR, D_FAR, phi0=phi0), atol=1e-12)


def test_misalignment_jacobian():
    e = np.array([1.3, -2.1])
    phi = np.radians([-40, -10, 0, 25, 60])
    G, H = np.array([3.0, D_NEAR]), np.array([0.0, D_FAR])
    _, de, dg = misalignment(e, phi, G, H, jacobian=True)
    h = 1e-6
    for j in range(2):
        dp = np.zeros(2); dp[j] = h
        num = (misalignment(e + dp, phi, G, H) - misalignment(e - dp, phi, G, H)) / (2 * h)
        np.testing.assert_allclose(de[:, j], num, rtol=1e-6, atol=1e-12)
    num = (misalignment(e, phi, G + [h, 0], H) - misalignment(e, phi, G - [h, 0], H)) / (2 * h)
    np.testing.assert_allclose(dg, num, rtol=1e-6, atol=1e-12)


def test_fit_eccentricity_recovers_truth():
    rng = np.random.default_rng(1)
    e = np.array([2.0, -3.5])
    phi = np.radians(np.linspace(-35, 35, 7))
    G = np.array([0.7, D_NEAR])
    a = misalignment(e, phi, G, [0.0, D_FAR]) + rng.normal(0, 2e-6, len(phi))
    fit = fit_eccentricity(phi, a, D_NEAR, D_FAR)
    np.testing.assert_allclose(fit.eccentricity, e, atol=5 * fit.std.max() + 1e-3)
    assert np.all(fit.std > 0) and fit.std[0] > fit.std[1]      # lateral is the weak component
    np.testing.assert_allclose(fit.move, -fit.eccentricity)
    assert fit.near_x == pytest.approx(0.7, abs=0.05)


def test_fit_eccentricity_degenerate():
    with pytest.raises(DegenerateGeometryError, match="at ≥ 3 stage angles"):
        fit_eccentricity([0.0, 0.3], [0.0, 0.0], D_NEAR, D_FAR)
    with pytest.raises(DegenerateGeometryError, match="span"):
        fit_eccentricity(np.radians([0, 5, 10]), [0.0, 0.0, 0.0], D_NEAR, D_FAR)
    with pytest.raises(SightlineError, match="far distance"):
        paper_misalignment(0.1, 1.0, 175.0, 100.0)


def test_measured_misalignment_matches_model():
    rig = StageRig(mount_offset=(1.0, 0.0, -2.0), supersample=3, seed=2)
    meter = MisalignmentMeter(paper_camera())
    G, H = [rig.near_edge_x, rig.near_distance], [rig.far_edge_x, rig.far_distance]
    for deg in (-30.0, 0.0, 30.0):
        rig.rotate_to(np.radians(deg))
        m = meter.measure(rig.capture())
        pred = misalignment(rig.eccentricity, [np.radians(deg)], G, H)[0]
        assert abs(np.degrees(m.alpha - pred)) < 0.005
        assert m.far_azimuth == pytest.approx(-np.radians(deg), abs=np.radians(0.1))
    with pytest.raises(SightlineError, match="calibrated camera model or a focal length"):
        MisalignmentMeter()


def test_both_centering_procedures_end_below_0p1_mm():
    # issue 4 acceptance: from a few mm, both end below 0.1 mm; least squares needs fewer moves
    meter = MisalignmentMeter(paper_camera())
    runs = {}
    for name, fn in (("binary", center_binary), ("least_squares", center_least_squares)):
        rig = StageRig(mount_offset=(2.5, 0.0, -3.0), supersample=3, seed=5)
        assert isinstance(rig, Rig)
        assert np.hypot(*rig.eccentricity) > 3.0
        run = fn(rig, meter, D_NEAR, D_FAR)
        runs[name] = (run, float(np.hypot(*rig.eccentricity)))
    for name, (run, final) in runs.items():
        assert final < 0.1, (name, final)
    assert runs["least_squares"][0].moves < runs["binary"][0].moves
    assert runs["least_squares"][0].moves <= 2


def test_axis_from_poses_exact():
    rig = StageRig(mount_offset=(0.8, 0.0, 4.0))
    R_wb, T_wb = np.eye(3), np.array([-100.0, -80.0, 300.0])
    Rs = []
    for deg in (0, 5, 15, -5, -15):
        Rs.append(rig.board_pose(Pose(R_wb, T_wb), np.radians(deg)))
    ax = axis_from_poses(Rs)
    assert ax.magnitude == pytest.approx(np.hypot(0.8, 4.0), abs=1e-6)
    np.testing.assert_allclose(ax.eccentricity_camera[[0, 2]], [0.8, 4.0], atol=1e-6)
    assert abs(abs(ax.axis_direction[1]) - 1) < 1e-9
    with pytest.raises(DegenerateGeometryError, match="less than 1°"):
        axis_from_poses([Rs[0]] * 3)
