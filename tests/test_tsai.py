"""Tsai 1987 with Willson's model: the published test data, synthetic recovery, Jacobians, files, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sightline.calibrate.tsai import (PARAMS, TsaiCamera, TsaiSensor, _problem, _rot_and_derivatives, calibrate_tsai,
                                      camera_from_parameters, pixel_errors)
from sightline.cli import main
from sightline.errors import DegenerateGeometryError, FileFormatError
from sightline.geometry import Pose
from sightline.io.tsai_file import read_tsai_parameters, read_tsai_points

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "tsai-willson"
SENSOR = TsaiSensor(576, 576, 0.023, 0.023, 0.023, 0.023)
needs_data = pytest.mark.skipif(not (DATA / "cc_cd.dat").is_file(), reason="Willson's test data not available")


@needs_data
@pytest.mark.parametrize("points, params", [("cc_cd.dat", "cc_cpcc.dat"), ("ncc_cd.dat", "ncc_cpcc.dat")])
def test_full_optimisation_matches_published(points, params):
    P, px = read_tsai_points(DATA / points)
    pub = read_tsai_parameters(DATA / params)
    ref = json.loads((DATA / "REFERENCE.json").read_text())["camera_constants_photometrics_star_I"]
    res = calibrate_tsai(P, px, SENSOR, (ref["Cx_nominal"], ref["Cy_nominal"]), 1.0, optimize="full")
    pub_cam = camera_from_parameters(pub, SENSOR)
    _, pub_rms, _, _ = pixel_errors(pub_cam, P, px)
    from sightline.calibrate.result import conforms

    assert conforms(res) and res.model is res.camera and res.engine is not None and res.rejected == ()
    assert res.camera.cam_from_world.allclose(Pose(res.camera.R, res.camera.T), atol=0)
    # acceptance: an rms no worse than the published parameters' (ours is lower by 4e-6 / 3e-5 px) ...
    assert res.rms <= pub_rms + 1e-9, (res.rms, pub_rms)
    # ... and every free parameter within half its own std of the published value (measured: at most 0.19 std
    # on cc_cd, 0.43 std on ncc_cd, both for f and Tz; the f–Tz valley), not merely close in relative terms
    z = {k: abs(v - pub[k]) / res.std[k] for k, v in res.camera.as_dict().items() if res.std.get(k, 0) > 0}
    assert set(z) >= {"f", "kappa1", "Tx", "Ty", "Tz", "Rx", "Ry", "Rz", "Cx", "Cy"}, z
    assert max(z.values()) < 0.5, z
    # the published point is not at the minimum of Willson's own objective: ours is lower
    r_pub, _ = _problem(pub_cam, P, px).residuals({"tsai": pub_cam.vector()})
    assert res.rms_undistorted_mm <= np.sqrt(np.sum(r_pub**2) / len(P)) + 1e-12
    assert res.converged


@needs_data
def test_engine_solvers_agree_and_published_start_converges_to_same_point():
    P, px = read_tsai_points(DATA / "cc_cd.dat")
    a = calibrate_tsai(P, px, SENSOR, (258, 204), optimize="full", solver="lm")
    b = calibrate_tsai(P, px, SENSOR, (258, 204), optimize="full", solver="scipy")
    np.testing.assert_allclose(a.camera.vector(), b.camera.vector(), rtol=1e-7)
    pub_cam = camera_from_parameters(read_tsai_parameters(DATA / "cc_cpcc.dat"), SENSOR)
    res = _problem(pub_cam, P, px).solve(fix=["sx"])
    np.testing.assert_allclose(res.values["tsai"], a.camera.vector(), rtol=1e-6)


def test_rpy_matches_willson_formulas():
    Rx, Ry, Rz = 0.3, -0.2, 1.1
    sa, ca, sb, cb, sg, cg = np.sin(Rx), np.cos(Rx), np.sin(Ry), np.cos(Ry), np.sin(Rz), np.cos(Rz)
    W = np.array([[cb * cg, cg * sa * sb - ca * sg, sa * sg + ca * cg * sb],
                  [cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - cg * sa],
                  [-sb, cb * sa, ca * cb]])
    R, dR = _rot_and_derivatives(Rx, Ry, Rz)
    np.testing.assert_allclose(R, W, atol=1e-15)
    from sightline.geometry import matrix_from_euler
    np.testing.assert_allclose(matrix_from_euler([Rx, Ry, Rz], "tsai"), W, atol=1e-15)
    for i, h in enumerate(np.eye(3) * 1e-6):
        num = (_rot_and_derivatives(*(np.array([Rx, Ry, Rz]) + h))[0]
               - _rot_and_derivatives(*(np.array([Rx, Ry, Rz]) - h))[0]) / 2e-6
        np.testing.assert_allclose(dR[i], num, atol=1e-8)


def _synthetic(coplanar, noise=0.0, seed=0):
    cam = TsaiCamera(SENSOR, 262.0, 212.0, 1.0 if coplanar else 1.0002, 70.0 if not coplanar else 270.0, -6e-4,
                     -100.0, -85.0, 2000.0 if not coplanar else 6600.0, np.radians(30), np.radians(1), np.radians(2))
    g = np.arange(10, 200, 20.0)
    X, Y = np.meshgrid(g, g)
    zs = [0.0] if coplanar else [0.0, 20.0, 40.0]
    P = np.concatenate([np.c_[X.ravel(), Y.ravel(), np.full(X.size, z)] for z in zs])
    px = cam.project(P) + np.random.default_rng(seed).normal(0, noise, (len(P), 2))
    return cam, P, px


@pytest.mark.parametrize("coplanar", [True, False])
def test_noise_free_recovery(coplanar):
    cam, P, px = _synthetic(coplanar)
    res = calibrate_tsai(P, px, SENSOR, (258.0, 204.0), 1.0, optimize="full")
    np.testing.assert_allclose(res.camera.vector(), cam.vector(), rtol=1e-6, atol=1e-9)
    assert res.rms < 1e-6


def test_full_with_fixed_center_keeps_the_center_and_fits_the_rest():
    cam, P, px = _synthetic(True, noise=0.2, seed=3)
    basic = calibrate_tsai(P, px, SENSOR, (262.0, 212.0), 1.0, optimize="basic")
    full = calibrate_tsai(P, px, SENSOR, (262.0, 212.0), 1.0, optimize="full", fix_center=True)
    assert (full.camera.Cx, full.camera.Cy) == (262.0, 212.0)
    assert full.std["Cx"] == 0.0 and full.std["Rx"] > 0
    assert full.rms < basic.rms


def test_jacobian_against_central_differences():
    cam, P, px = _synthetic(False, noise=0.05)
    cam = cam.with_vector(cam.vector() * (1 + 1e-3))
    prob = _problem(cam, P, px)
    x = cam.vector()
    _, J = prob.residuals({"tsai": x})
    for i, name in enumerate(PARAMS):
        h = 1e-6 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        num = (prob.residuals({"tsai": xp})[0] - prob.residuals({"tsai": xm})[0]) / (2 * h)
        np.testing.assert_allclose(J["tsai"][:, i], num, rtol=1e-5, atol=1e-9 * max(1, np.abs(num).max()),
                                   err_msg=name)


def test_project_inverts_willson_distortion():
    cam, P, px = _synthetic(False)
    Xd = SENSOR.dpx * (px[:, 0] - cam.Cx) / cam.sx
    Yd = SENSOR.dpy * (px[:, 1] - cam.Cy)
    fac = 1 + cam.kappa1 * (Xd**2 + Yd**2)
    np.testing.assert_allclose(np.c_[Xd * fac, Yd * fac], cam.undistorted_sensor(P), atol=1e-12)


def test_degenerate_inputs(tmp_path):
    cam, P, px = _synthetic(False)
    with pytest.raises(DegenerateGeometryError, match="z = 0"):
        calibrate_tsai(P, px, SENSOR, (258, 204), coplanar=True)
    with pytest.raises(DegenerateGeometryError, match="needs more than"):
        calibrate_tsai(P[:5], px[:5], SENSOR, (258, 204))
    with pytest.raises(DegenerateGeometryError, match="rank deficient"):
        calibrate_tsai(P[:8], px[:8], SENSOR, (258, 204))   # one row of the grid: collinear
    Q = P[:100].copy()
    with pytest.raises(DegenerateGeometryError, match="coplanar"):
        calibrate_tsai(Q, px[:100], SENSOR, (258, 204), coplanar=False)
    bad = tmp_path / "bad.dat"
    bad.write_text("1 2 3 4\n")
    with pytest.raises(FileFormatError, match="expected 5 numbers"):
        read_tsai_points(bad)


@needs_data
def test_cli_tsai_json(capsys):
    rc = main(["tsai", str(DATA / "ncc_cd.dat"), "--sensor", "576,576,0.023,0.023,0.023,0.023",
               "--center", "258,204", "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("f", "kappa1", "Tx", "Ty", "Tz", "Rx", "Ry", "Rz", "Cx", "Cy", "sx", "rms"):
        assert k in d
    assert d["rms"] < 0.0895 + 1e-4
    rc = main(["tsai", str(DATA / "ncc_cd.dat"), "--sensor", "576,576", "--center", "258,204"])
    assert rc == 2
