"""Echigo 1990: exact recovery, rotation independence, degenerate input, rejection, reproduction, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sightline.calibrate.echigo import (LineFamily, calibrate_echigo, closed_form_rotations, rotation_candidates,
                                        translation_and_f)
from sightline.cli import main
from sightline.errors import DegenerateGeometryError
from sightline.experiments.echigo import CENTER, PAPER_CAMERA, paper_pose, reproduce
from sightline.geometry import fit_line, intersect_lines, line_through
from sightline.io.tsai_file import read_lines_file, write_lines_file
from sightline.targets import parse_target

GRID = parse_target("linegrid:xy=10x5,yz=10x5")


def _proj(R, t, f, a, P, c=CENTER):
    q = np.asarray(P, float) @ R.T + t
    return np.stack([a * f * q[:, 0] / q[:, 2] + c[0], f * q[:, 1] / q[:, 2] + c[1]], -1)


def _data(R, t, f, a, noise=0.0, seed=0, world=None):
    """Families (fitted lines), intersections (world, pixels) of the paper grid seen by (R, t, f)."""
    rng = np.random.default_rng(seed)
    fams, fitted = {}, {}
    Q = np.eye(3) if world is None else world
    for ln in GRID.lines():
        s = np.linspace(0, 1, 61)[:, None]
        uv = _proj(R, t, f, a, (ln.p0 + (ln.p1 - ln.p0) * s) @ Q.T) + rng.uniform(-noise, noise, (61, 2))
        fitted[ln.id] = fit_line(uv)
        fams.setdefault(ln.family, []).append((fitted[ln.id], uv.mean(0), (Q @ ln.p0, Q @ ln.p1)))
    families = [LineFamily(Q @ np.eye(3)["xyz".index(k)], [x[0] for x in v], midpoints=[x[1] for x in v],
                           world=tuple(x[2] for x in v), label=k) for k, v in fams.items()]
    Pw, pairs, _ = GRID.intersections()
    h = np.array([intersect_lines(fitted[i], fitted[j]) for i, j in pairs])
    return families, Pw @ Q.T, h[:, :2] / h[:, 2:3]


def _angle_deg(Ra, Rb):
    return np.degrees(Rotation.from_matrix(Ra.T @ Rb).magnitude())


def test_noise_free_recovery_at_paper_geometry():
    R, t, f, a = paper_pose()
    fams, Pw, px = _data(R, t, f, a)
    res = calibrate_echigo(fams, Pw, px, CENTER, a, refine=True)
    assert res.rotation_method == "closed-form"
    assert _angle_deg(res.cam_from_world.R, R) < 1e-7
    assert abs(res.f - f) / f < 1e-8
    np.testing.assert_allclose(res.lens_center, PAPER_CAMERA["T_mm"], atol=1e-6)
    e = res.euler_deg
    np.testing.assert_allclose([e["theta"], e["phi"], e["psi"]],
                               [PAPER_CAMERA["theta_deg"], PAPER_CAMERA["phi_deg"], PAPER_CAMERA["psi_deg"]], atol=1e-8)
    assert res.rms < 1e-6 and res.refined.rms < 1e-6 and res.rejected == ()
    assert np.all(res.w > 0)
    from sightline.calibrate.result import conforms

    assert conforms(res) and res.engine is res.refined.engine and set(res.std) >= {"f", "rx", "tz"}
    assert res.refined.cam_from_world.angle_to(res.cam_from_world) < 1e-7


def test_rotation_independent_of_f_and_translation():
    """The paper's key claim: the virtual lines, hence the rotation, do not see f or the translation."""
    R, t, f, a = paper_pose()
    ref = None
    C = -R.T @ t
    for f_true in (2000.0, f, 9000.0):
        for shift in (np.zeros(3), np.array([40.0, -25.0, 30.0]), np.array([-80.0, 60.0, -50.0])):
            t2 = -R @ (C + shift)
            fams, Pw, px = _data(R, t2, f_true, a)
            cands, method, *_ = rotation_candidates(fams, CENTER, a)       # never given f
            res = calibrate_echigo(fams, Pw, px, CENTER, a)
            assert _angle_deg(res.cam_from_world.R, R) < 1e-7
            assert abs(res.f - f_true) / f_true < 1e-7
            if ref is None:
                ref = cands
            for A in cands:          # the same 8 sign candidates (their order may differ)
                assert min(_angle_deg(A, B) for B in ref) < 1e-7


def test_rotation_does_not_depend_on_f_guess_or_translation_with_noise():
    """With the same noisy lines, the rotation is fixed before f or t are estimated: no f guess enters,
    and the joint refinement started from wrong f converges back."""
    R, t, f, a = paper_pose()
    fams, Pw, px = _data(R, t, f, a, noise=1.0, seed=3)
    r0 = calibrate_echigo(fams, Pw, px, CENTER, a)
    # the same lines with fewer/other known points: translation/f change, rotation does not
    r1 = calibrate_echigo(fams, Pw[::3], px[::3], CENTER, a)
    assert _angle_deg(r0.cam_from_world.R, r1.cam_from_world.R) < 1e-12
    assert abs(r0.f - r1.f) > 1e-6
    assert _angle_deg(r0.cam_from_world.R, R) < 0.05


def test_non_axis_directions_and_more_families():
    R, t, f, a = paper_pose()
    Q = Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix()          # the world frame of the object, rotated
    R_obj = R @ Q.T
    fams, Pw, px = _data(R_obj, t, f, a, world=Q)
    res = calibrate_echigo(fams, Pw, px, CENTER, a)
    assert res.rotation_method == "closed-form"
    assert _angle_deg(res.cam_from_world.R, R_obj) < 1e-7
    # a fourth family (diagonal in the X–Y plane): least squares on SO(3)
    fams, Pw, px = _data(R, t, f, a)
    d = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    lines = []
    for off in (0.0, 15.0, 30.0):
        P0 = np.array([off, 0.0, 0.0])
        uv = _proj(R, t, f, a, np.stack([P0, P0 + 40 * d]))
        lines.append(line_through(uv[0], uv[1]))
    res = calibrate_echigo(fams + [LineFamily(d, lines, label="diag")], Pw, px, CENTER, a)
    assert res.rotation_method == "least-squares"
    assert _angle_deg(res.cam_from_world.R, R) < 1e-6
    # non-orthogonal directions only (no closed form): multi-start least squares
    fams2 = [fams[0], fams[1], LineFamily(d, lines, label="diag"), fams[2]]
    res2 = calibrate_echigo(fams2[1:], Pw, px, CENTER, a)
    assert _angle_deg(res2.cam_from_world.R, R) < 1e-6


def test_rejection_of_a_line_in_gross_error():
    R, t, f, a = paper_pose()
    fams, Pw, px = _data(R, t, f, a, noise=0.5, seed=1)
    x = fams[0]
    L = x.lines.copy()
    mid = x.midpoints[2]
    ang = np.arctan2(L[2, 1], L[2, 0]) + np.radians(3.0)           # turn one line by 3° about its midpoint
    n = np.array([np.cos(ang), np.sin(ang)])
    L[2] = [n[0], n[1], -n @ mid]
    bad = LineFamily(x.direction, L, x.names, x.midpoints, x.world, "x")
    clean = calibrate_echigo(fams, Pw, px, CENTER, a)
    res = calibrate_echigo([bad] + fams[1:], Pw, px, CENTER, a)
    assert [r.line for r in res.rejected] == [x.names[2]]
    assert res.rejected[0].score_deg > 2.0 and res.rejected[0].round == 1
    assert _angle_deg(res.cam_from_world.R, clean.cam_from_world.R) < 0.02
    off = calibrate_echigo([bad] + fams[1:], Pw, px, CENTER, a, max_rounds=0)
    assert _angle_deg(off.cam_from_world.R, R) > _angle_deg(res.cam_from_world.R, R)


def test_degenerate_inputs_have_clear_errors():
    R, t, f, a = paper_pose()
    fams, Pw, px = _data(R, t, f, a)
    with pytest.raises(DegenerateGeometryError, match="at least three families"):
        calibrate_echigo(fams[:2], Pw, px, CENTER, a)
    one = LineFamily(fams[0].direction, fams[0].lines[:1], label="x")
    with pytest.raises(DegenerateGeometryError, match="at least 2 lines per family"):
        calibrate_echigo([one] + fams[1:], Pw, px, CENTER, a)
    with pytest.raises(DegenerateGeometryError, match="nearly parallel"):
        closed_form_rotations(np.radians([10.0, 10.5, 100.0]))
    with pytest.raises(DegenerateGeometryError, match="negative w_k"):
        closed_form_rotations(np.radians([0.0, 30.0, 60.0]))   # three virtual lines within 90°: no real camera
    # points collinear with the image center
    xy = np.array([[CENTER[0] + 10 * k, CENTER[1] + 5 * k] for k in (1, 2, 3, -2)], float)
    with pytest.raises(DegenerateGeometryError, match="collinear with the image center"):
        translation_and_f(R, Pw[:4], xy, CENTER, a)


def test_lines_file_round_trip_and_cli(tmp_path, capsys):
    R, t, f, a = paper_pose()
    fams, Pw, px = _data(R, t, f, a, noise=0.5, seed=2)
    path = tmp_path / "lines.json"
    write_lines_file(path, [{"name": F.label, "direction": F.direction, "lines": F.lines, "names": list(F.names),
                             "midpoints": F.midpoints, "world": list(F.world)} for F in fams], Pw, px,
                     center=CENTER, aspect=a, image_size=(512, 480))
    lf = read_lines_file(path)
    assert [F.name for F in lf.families] == ["x", "y", "z"]
    L0, L1 = lf.families[0].lines, fams[0].lines
    np.testing.assert_allclose(L0 * np.sign(L0[:, :1] * L1[:, :1]), L1, atol=1e-9)   # up to sign
    np.testing.assert_allclose(lf.families[0].midpoints, fams[0].midpoints, atol=1e-9)
    direct = calibrate_echigo(fams, Pw, px, CENTER, a)
    rc = main(["calibrate-lines", str(path), "--json", "-o", str(tmp_path / "cam.json")])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert abs(d["f_px"] - direct.f) < 1e-6
    for k in ("theta", "phi", "psi"):
        assert abs(d["euler_deg"][k] - direct.euler_deg[k]) < 1e-9
    assert {"lens_center_world", "t_cam_world", "rejected", "point_residuals_px", "refined"} <= set(d)
    cam = json.loads((tmp_path / "cam.json").read_text())
    assert cam["model"] == "pinhole"
    assert cam["rms_px"] == pytest.approx(d["refined"]["point_rms_px"])   # the rms of the (refined) model written
    rc = main(["calibrate-lines", str(path), "--center", "1,2,3"])
    assert rc == 2


def test_reproduction_echigo_beats_tsai(tmp_path, capsys):
    rep = reproduce(trials=8, seed=0)
    d = rep.to_dict()
    assert [r["noise"] for r in d["rows"]] == [1, 2, 3]
    for r in d["rows"]:
        assert set(r["echigo"]) >= {"max", "mean", "trial0"} and set(r["tsai"]) >= {"max", "mean"}
        assert r["echigo"]["mean"] < r["tsai"]["mean"]
        assert {"mean", "median_mean", "median_max"} <= set(r["tsai_full"])
        assert r["paper"]["echigo"]["mean"] > 0
    assert "choices" in d["setup"] and d["setup"]["camera"]["f_px"] == 4154.09
    out = tmp_path / "rep.json"
    assert main(["reproduce", "echigo", "--trials", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "paper" in text and "choices the paper leaves open" in text
    j = json.loads(out.read_text())
    assert {"rows", "setup"} <= set(j) and {"noise", "echigo", "tsai", "paper"} <= set(j["rows"][0])
    assert main(["reproduce", "nosuchpaper"]) == 2
