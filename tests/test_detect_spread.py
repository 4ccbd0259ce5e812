"""The corner fit with a field of asymmetric light spreads (``sightline.detect.spread``, docs/benchmarks.md §7).

On coma renders the renderer's own spread, given to the fit, removes the coma bias at every
window. :func:`estimate_spread_field` recovers that spread from the renders' corners, and the
field's parts keep the centroid in place. ``sightline detect --spread auto|FILE`` on real images.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from board_views import BOARD, rendered_views
from sightline.cli import main
from sightline.detect import detect_chessboard, detect_images
from sightline.detect.chessboard import _auto_half
from sightline.detect.spread import (_VP_STEPS, SpreadComponent, SpreadField, _Profile, _vp_theta, coma_field,
                                     estimate_spread_field, read_spread_field, write_spread_field)
from sightline.detect.subpixel import refine_saddle
from sightline.errors import SightlineError
from sightline.io import read_observations
from sightline.targets import Checkerboard

CENTRE = np.array([319.5, 239.5])
COMA = 1.2


@pytest.fixture(scope="module")
def coma_views():
    return rendered_views(3, coma=COMA)


def _radial_far(views, errors):
    truth = np.concatenate([v[1] for v in views])
    u = truth - CENTRE
    r = np.linalg.norm(u, axis=1)
    radial = np.sum(np.concatenate(errors) * u / r[:, None], axis=1)
    return float(np.nanmean(radial[r > 250]))


def test_the_renderers_field_removes_the_coma_bias_at_every_window(coma_views):
    field = coma_field(COMA, (640, 480))
    for w in (3, 5, 10):
        with_field, plain = [], []
        for img, truth, det, du, dv, grid in coma_views:
            half = _auto_half(grid, w)
            c, ok, _ = refine_saddle(img, det.pixels, du, dv, half=half, spread=field)
            assert ok.all()
            with_field.append(c - truth)
            c, ok, _ = refine_saddle(img, det.pixels, du, dv, half=half)
            plain.append(c - truth)
        assert abs(_radial_far(coma_views, with_field)) < 0.03
        assert _radial_far(coma_views, plain) < -0.15
        assert np.sqrt(np.mean(np.concatenate(with_field) ** 2)) < 0.025


def test_detect_chessboard_with_a_field(coma_views):
    field = coma_field(COMA, (640, 480))
    img, truth, det, *_ = coma_views[0]
    spread = detect_chessboard(img, BOARD, spread=field)
    assert np.array_equal(spread.ids, det.ids)
    err = np.linalg.norm(spread.pixels - truth, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.5 * np.sqrt(np.mean(np.linalg.norm(det.pixels - truth, axis=1) ** 2))


def test_estimate_recovers_the_renderers_field(coma_views):
    sets = [(img, det.pixels, du, dv, _auto_half(grid, 10)) for img, _, det, du, dv, grid in coma_views[:2]]
    field, info = estimate_spread_field(sets, (640, 480), max_evaluations=90, family="flare")
    truth = coma_field(COMA, (640, 480)).components[0]
    got = field.components[0]
    assert info["cost"] < 0.5 * info["cost_without"]
    assert abs(got.weight - truth.weight) < 0.06
    # the centroid's offset from the core, weight × radial rate, is what moves the corners
    assert abs(got.weight * got.radial - truth.weight * truth.radial) < 0.15 * truth.weight * truth.radial


#: the issue set's estimated coma as a render (core in at the image corner, tail weight, sigma, growth)
GROWING = (0.83, (0.134, 0.0, 0.0069))


def test_the_coma_family_recovers_a_tail_that_widens_and_removes_its_bias():
    views = rendered_views(3, coma=GROWING[0], coma_tail=GROWING[1])
    sets = [(img, det.pixels, du, dv, _auto_half(grid, 10)) for img, _, det, du, dv, grid in views[:1]]
    field, info = estimate_spread_field(sets, (640, 480), max_evaluations=160)
    truth = coma_field(GROWING[0], (640, 480), *GROWING[1]).components[0]
    got = field.components[0]
    assert info["cost"] < 0.6 * info["cost_without"]
    assert abs(got.weight * got.radial - truth.weight * truth.radial) < 0.15 * truth.weight * truth.radial
    assert 0.4 * truth.sigma_radial < got.sigma_radial < 1.6 * truth.sigma_radial
    for w in (3, 10):
        fitted, plain = [], []
        for img, t, det, du, dv, grid in views:
            half = _auto_half(grid, w)
            fitted.append(refine_saddle(img, det.pixels, du, dv, half=half, spread=field)[0] - t)
            plain.append(refine_saddle(img, det.pixels, du, dv, half=half)[0] - t)
        assert abs(_radial_far(views, fitted)) < 0.05
        assert _radial_far(views, plain) < -0.2


def test_parts_keep_the_centroid_and_the_file_form_round_trips():
    field = SpreadField((SpreadComponent(0.2, 1.0, (0.0, 0.0), 0.01), SpreadComponent(0.1, 0.5, (0.0, -2.0))),
                        (319.5, 239.5))
    parts = field.parts(np.array([[10.0, 20.0], [600.0, 400.0]]))
    assert abs(sum(w for w, _, _ in parts) - 1.0) < 1e-12
    assert np.allclose(sum(w * o for w, _, o in parts), 0.0)
    assert SpreadField.from_dict(field.to_dict()) == field


def test_a_growing_component_widens_with_the_radius_and_old_files_read(tmp_path):
    field = SpreadField((SpreadComponent(0.15, 0.2, (0.0, 0.0), 0.01, 0.005),), (319.5, 239.5))
    parts = field.parts(np.array([[319.5, 239.5], [619.5, 639.5]]))
    np.testing.assert_allclose(parts[1][1], [[0.2], [0.2 + 0.005 * 500.0]])
    assert np.allclose(sum(w * o for w, _, o in parts), 0.0)
    assert SpreadField.from_dict(field.to_dict()) == field
    assert read_spread_field(write_spread_field(tmp_path / "f.json", field)) == field
    more = SpreadField((SpreadComponent(0.0, 0.2, (0.0, 0.0), 0.01, 0.0, 0.5 / 400.0),), (319.5, 239.5))
    parts = more.parts(np.array([[319.5, 239.5], [619.5, 239.5]]))
    np.testing.assert_allclose(parts[1][0], [[0.0], [0.5 * 300.0 / 400.0]])
    np.testing.assert_allclose(parts[0][0] + parts[1][0], 1.0)
    beyond = more.parts(np.array([[319.5 + 2000.0, 239.5]]))          # constant beyond the image corner
    np.testing.assert_allclose(beyond[1][0], [[0.5 * more.reach / 400.0]])
    assert np.allclose(sum(w * o for w, _, o in parts), 0.0)
    assert read_spread_field(write_spread_field(tmp_path / "g.json", more)) == more
    with pytest.raises(SightlineError):                  # 0.1 + 1.0 of the light at the image corner
        SpreadField((SpreadComponent(0.1, 0.2), SpreadComponent(0.0, 0.2, (0.0, 0.0), 0.0, 0.0, 0.0025)),
                    (319.5, 239.5))
    old = tmp_path / "old.json"                          # a sightline.spread/1 file: no sigma_radial
    old.write_text(json.dumps({"schema": "sightline.spread/1", "centre": [319.5, 239.5], "components": [
        {"weight": 0.15, "sigma": 0.2, "offset": [0.0, 0.0], "radial": 0.01}]}))
    assert read_spread_field(old) == SpreadField((SpreadComponent(0.15, 0.2, (0.0, 0.0), 0.01),), (319.5, 239.5))


def test_bad_fields_and_options():
    with pytest.raises(SightlineError):
        SpreadField((SpreadComponent(0.1, 1.0, (0.0, 0.0), 0.01, -0.001),), (0.0, 0.0))
    with pytest.raises(SightlineError):
        estimate_spread_field([(np.zeros((5, 5)), np.zeros((1, 2)), np.ones((1, 2)), np.ones((1, 2)), np.ones(1))],
                              (5, 5), family="gaussian")
    with pytest.raises(SightlineError):
        SpreadField((SpreadComponent(0.6, 1.0), SpreadComponent(0.5, 1.0)), (0.0, 0.0))
    with pytest.raises(SightlineError):
        SpreadField((SpreadComponent(0.1, -1.0),), (0.0, 0.0))
    with pytest.raises(SightlineError):
        SpreadField((SpreadComponent(0.1, float("nan")),), (0.0, 0.0))
    with pytest.raises(SightlineError):
        refine_saddle(np.zeros((20, 20)), [[10.0, 10.0]], [[1.0, 0.0]], [[0.0, 1.0]], half=3, curvature=True,
                      spread=coma_field(1.0, (20, 20)))
    with pytest.raises(SightlineError):
        estimate_spread_field([], (640, 480))
    two = SpreadField((SpreadComponent(0.1, 1.0), SpreadComponent(0.1, 1.0)), (0.0, 0.0))
    with pytest.raises(SightlineError):
        estimate_spread_field([(np.zeros((5, 5)), np.zeros((1, 2)), np.ones((1, 2)), np.ones((1, 2)), np.ones(1))],
                              (5, 5), start=two)
    with pytest.raises(SightlineError, match="method"):
        estimate_spread_field([(np.zeros((5, 5)), np.zeros((1, 2)), np.ones((1, 2)), np.ones((1, 2)), np.ones(1))],
                              (5, 5), method="simplex")
    with pytest.raises(SightlineError, match="no corner"):     # nothing on a blank image is a corner
        estimate_spread_field([(np.zeros((40, 40)), np.array([[20.0, 20.0]]), np.ones((1, 2)),
                                np.array([[1.0, -1.0]]), np.full(1, 5))], (40, 40))


# ------------------------------------------------------------------ the Gauss–Newton estimate
@pytest.mark.parametrize("family, theta", [("coma", [0.1, 0.3, 0.004, 0.012, 0.05]), ("flare", [0.12, 0.5, 0.012])])
def test_the_profile_gradient_matches_central_differences(coma_views, family, theta):
    """Variable projection's J^T r is the profile cost's gradient (each side of the difference a refit)."""
    img, _, det, du, dv, grid = coma_views[0]
    problem = _Profile([(img, det.pixels, du, dv, _auto_half(grid, 10))], (319.5, 239.5), family)
    theta = np.array(theta)
    gradient = 2.0 * problem.jacobian(theta).T @ problem.residuals(theta)
    for k in range(len(theta)):
        h = np.zeros(len(theta))
        h[k] = 30 * _VP_STEPS[family][k]
        fd = (np.sum(problem.residuals(theta + h) ** 2) - np.sum(problem.residuals(theta - h) ** 2)) / (2 * h[k])
        assert abs(gradient[k] - fd) < 0.01 * abs(fd), (k, gradient[k], fd)


def test_gauss_newton_reaches_nelder_meads_cost_in_fewer_evaluations(coma_views):
    sets = [(img, det.pixels, du, dv, _auto_half(grid, 10)) for img, _, det, du, dv, grid in coma_views[:1]]
    gn, gn_info = estimate_spread_field(sets, (640, 480), max_evaluations=60, family="flare")
    nm, nm_info = estimate_spread_field(sets, (640, 480), max_evaluations=90, family="flare", method="nelder-mead")
    assert gn_info["evaluations"] + 2 * gn_info["jacobians"] < 0.7 * nm_info["evaluations"]
    # each method's own cost (Nelder–Mead's windows follow the corners, Gauss–Newton's stay put): the
    # fields, refitted the same way, give Gauss–Newton's the lower cost or within 0.1 %
    problem = _Profile(sets, (319.5, 239.5), "flare")
    costs = [np.sum(problem.residuals(_vp_theta(f.components[0], "flare", problem.reach)) ** 2) for f in (gn, nm)]
    assert costs[0] <= 1.001 * costs[1]
    truth = coma_field(COMA, (640, 480)).components[0]
    for f in (gn, nm):
        got = f.components[0]
        assert abs(got.weight * got.radial - truth.weight * truth.radial) < 0.15 * truth.weight * truth.radial


# ------------------------------------------------------------------ the command line
DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
LEFT = sorted(DATA.glob("left*.jpg"))[:4]


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


@pytest.mark.skipif(len(LEFT) != 4, reason=f"real stereo chessboard images not found in {DATA}")
def test_cli_spread_auto_then_from_its_file(tmp_path, capsys):
    # two views: the estimate's time is its Nelder–Mead over their corners
    field_file, a, b = tmp_path / "field.json", tmp_path / "auto.json", tmp_path / "file.json"
    rc, out, err = _run(["detect", *LEFT[:2], "--target", "checkerboard:9x6:30", "--spread", "auto", "--spread-out",
                         field_file, "-o", a, "--json"], capsys)
    assert rc == 0, err
    summary = json.loads(out)
    assert "spread:" in err and summary["views"] == 2
    field = read_spread_field(field_file)
    assert SpreadField.from_dict(summary["spread"]) == field
    assert json.loads(field_file.read_text())["estimate"]["views"]
    rc, _, err = _run(["detect", *LEFT[:2], "--target", "checkerboard:9x6:30", "--spread", field_file, "-o", b], capsys)
    assert rc == 0, err
    va, vb = read_observations(a).views, read_observations(b).views
    assert all(np.array_equal(x.pixels, y.pixels) for x, y in zip(va, vb))
    plain = detect_images(LEFT[:2], Checkerboard(9, 6, 30.0)).views
    assert any(not np.array_equal(x.pixels, y.pixels) for x, y in zip(va, plain))


@pytest.mark.skipif(len(LEFT) != 4, reason=f"real stereo chessboard images not found in {DATA}")
def test_cli_spread_bad_input(tmp_path, capsys):
    obs = tmp_path / "obs.json"
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": "sightline.observations/1"}')
    cases = [
        ["detect", *LEFT, "--target", "checkerboard:9x6:30", "--spread-out", tmp_path / "f.json", "-o", obs],
        ["detect", *LEFT, "--target", "checkerboard:9x6:30", "--spread", tmp_path / "missing.json", "-o", obs],
        ["detect", *LEFT, "--target", "checkerboard:9x6:30", "--spread", bad, "-o", obs],
        ["detect", *LEFT, "--target", "checkerboard:9x6:30", "--spread", "auto", "--refine", "opencv", "-o", obs],
    ]
    for argv in cases:
        rc, _, err = _run(argv, capsys)
        assert rc == 2 and err.strip().startswith("error:") and len(err.strip().splitlines()) == 1, (argv, err)
        assert not obs.exists()
    made = tmp_path / "made.json"
    assert _run(["detect", *LEFT, "--target", "checkerboard:9x6:30", "-o", made], capsys)[0] == 0
    rc, _, err = _run(["calibrate", made, "--spread", "auto", "-o", tmp_path / "cam.json"], capsys)
    assert rc == 2 and err.strip().startswith("error:") and not (tmp_path / "cam.json").exists()


def test_the_spread_models_jacobian_matches_central_differences():
    from sightline.detect.subpixel import STRAIGHT, _spread_model

    rng = np.random.default_rng(4)
    n = 3
    params = np.zeros((n, 11))
    params[:, :2] = rng.uniform(-0.5, 0.5, (n, 2))
    params[:, 2] = rng.uniform(-0.3, 0.3, n)
    params[:, 3] = np.pi / 2 + rng.uniform(-0.3, 0.3, n)
    params[:, 6] = np.log(np.sqrt(2.0) * rng.uniform(0.7, 1.3, n))
    params[:, 7], params[:, 8] = 120.0, 80.0
    yy, xx = np.mgrid[-5:6, -5:6].astype(float)
    X, Y = np.tile(xx.ravel(), (n, 1)), np.tile(yy.ravel(), (n, 1))
    field = SpreadField((SpreadComponent(0.2, 0.3, (0.1, -0.4), 0.004, 0.003), SpreadComponent(0.1, 0.8)),
                        (319.5, 239.5))
    parts = field.parts(rng.uniform(0, 640, (n, 2)))
    # a per-corner weight too (a weight that grows with the radius)
    w_grow = rng.uniform(0.05, 0.25, (n, 1))
    parts = [(parts[0][0] - w_grow, parts[0][1], parts[0][2])] + parts[1:] + [(w_grow, 0.5, np.zeros((n, 2)))]
    _, J = _spread_model(params, X, Y, parts)
    h = 1e-6
    for row, k in enumerate(STRAIGHT):
        up, down = params.copy(), params.copy()
        up[:, k] += h
        down[:, k] -= h
        numeric = (_spread_model(up, X, Y, parts, jac=False)[0] - _spread_model(down, X, Y, parts, jac=False)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, row], numeric, rtol=1e-5, atol=1e-5 * 80.0)
