"""Projection uncertainty (sightline.calibrate.uncertainty): the factored covariance, Monte Carlo, file, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.calibrate import uncertainty as U
from sightline.calibrate.camera import _camera_problem
from sightline.calibrate.engine import _Layout
from sightline.cli import main
from sightline.geometry import Pose
from sightline.io import read_camera, write_camera
from sightline.models import CameraModel
from sightline.observations import Observations, View
from sightline.synth import random_views, synthetic_observations
from sightline.targets import Checkerboard

CAM = CameraModel.create("opencv5", (640, 480), fx=520.0, fy=522.0, cx=322.5, cy=236.0, k1=-0.28, k2=0.09,
                         p1=0.0012, p2=-0.0008, k3=0.0)
TARGET = Checkerboard(9, 6, 30.0)


def _scene(n_views=10, seed=3):
    poses = random_views(CAM, TARGET, n_views, seed)
    obs, truth = synthetic_observations(CAM, TARGET, poses, noise=0.0, seed=0)
    rv = np.array([t.cam_from_target.rvec for t in truth])
    tv = np.array([t.cam_from_target.t for t in truth])
    clean = np.stack([t.pixels for t in truth])
    return obs, rv, tv, clean


def _obs(clean):
    return Observations(TARGET, CAM.image_size, tuple(View(f"v{i:02d}", TARGET.ids, c) for i, c in enumerate(clean)))


@pytest.fixture(scope="module")
def noisy_cal():
    obs, rv, tv, clean = _scene()
    rng = np.random.default_rng(1)
    return calibrate_camera(_obs(clean + rng.normal(0, 0.3, clean.shape)), "opencv5", fix=("k3",))


def test_factored_covariance_is_the_full_inverse(noisy_cal):
    """gain/conditional rebuild σ̂² (JᵀJ)⁻¹ over intrinsics and every pose, cross terms included."""
    cal = noisy_cal
    vidx = cal.view_index
    P = np.array([p.vector for p in cal.poses])
    problem = _camera_problem(cal.model, TARGET.points(cal.feature_ids), cal.pixels, vidx, P[:, :3], P[:, 3:])
    masks, items = problem._resolve_fixed([f"camera.{p}" for p in cal.fixed], None)
    L = _Layout(problem, masks, items)
    _, J = problem.residuals({"camera": cal.model.params, "pose": P})
    Jd = L.sparse_jacobian(J).toarray()
    C = np.linalg.inv(Jd.T @ Jd) * cal.sigma**2
    sc = U.solve_covariance(cal)
    n, V = len(sc.names), sc.n_views
    full = np.zeros_like(C)
    full[:n, :n] = sc.covariance
    for k in range(V):
        a = n + 6 * k
        full[a:a + 6, :n] = -sc.gain[k] @ sc.covariance
        full[:n, a:a + 6] = full[a:a + 6, :n].T
        for j in range(V):
            b = n + 6 * j
            full[a:a + 6, b:b + 6] = sc.gain[k] @ sc.covariance @ sc.gain[j].T + (sc.conditional[k] if j == k else 0)
    scale = np.sqrt(np.outer(np.diag(C), np.diag(C)))
    assert np.max(np.abs(full - C) / scale) < 1e-6


def test_monte_carlo_matches_prediction():
    """60 re-calibrations with fresh noise: the spread of the fixed point's projection is the predicted one."""
    obs, rv, tv, clean = _scene()
    sigma = 0.3
    sc = U.solve_covariance(calibrate_camera(_obs(clean), "opencv5", fix=("k3",)))
    sc = U.SolveCovariance(sc.model, sc.names, sc.covariance, sc.rvecs, sc.tvecs, sc.gain, sc.conditional,
                           max(sc.sigma, 1e-300)).scaled(sigma)
    pix = U.grid_pixels(CAM.image_size, (4, 3)).reshape(-1, 2)
    pred = U.std_of_covariance(U.projection_covariance(sc, pix, None), "rms")
    pts = np.c_[CAM.unproject(pix), np.zeros(len(pix))]                 # directions: points at infinity
    rng = np.random.default_rng(2)
    Q = np.array([U.project_fixed_points(calibrate_camera(_obs(clean + rng.normal(0, sigma, clean.shape)), "opencv5",
                                                          fix=("k3",)), pts, rv, tv) for _ in range(60)])
    d = Q - Q.mean(0)
    mc = U.std_of_covariance(np.einsum("tni,tnj->nij", d, d) / (len(Q) - 1), "rms")
    ratio = mc / pred
    assert 0.85 < np.median(ratio) < 1.15, ratio
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
    # the intrinsics alone (camera frame held fixed, no pose coupling) would predict several times more
    _, _, Jg = U.projection_jacobians(sc, pix, None)
    intr = U.std_of_covariance(Jg @ sc.covariance @ np.swapaxes(Jg, 1, 2), "rms")
    assert np.median(mc / intr) < 0.6


def test_uncertainty_shape_stats_and_distance(noisy_cal):
    std, st = U.projection_uncertainty(noisy_cal, None, grid=(8, 6))
    assert std.shape == (6, 8) and np.all(std > 0)
    assert st["median_px"] <= st["p95_px"] <= st["max_px"] and st["distance"] is None
    # the corners of the image, far from the data, are less certain than the centre
    assert std[0, 0] > std[3, 4] and std[-1, -1] > std[3, 4]
    std_rms, _ = U.projection_uncertainty(noisy_cal, 1000.0, grid=(8, 6), how="rms")
    std_w, _ = U.projection_uncertainty(noisy_cal, 1000.0, grid=(8, 6), how="worst")
    assert np.all(std_rms <= std_w + 1e-12)
    s2, st2 = U.projection_uncertainty(noisy_cal, None, grid=(8, 6), sigma=2 * noisy_cal.sigma)
    np.testing.assert_allclose(s2, 2 * std, rtol=1e-9)
    for bad in (0.0, -5.0, "x"):
        with pytest.raises(U.UncertaintyInputError):
            U.projection_uncertainty(noisy_cal, bad)
    with pytest.raises(U.UncertaintyInputError):
        U.projection_uncertainty(noisy_cal, None, grid=(0, 3))


def test_camera_file_keeps_it(tmp_path, noisy_cal):
    cal = noisy_cal
    block = U.pose_covariance_block(cal, TARGET)
    assert block is not None and block["noise_px"] > 0
    per_view = [{"name": n, "rvec": p.rvec, "tvec": p.t} for n, p in zip(cal.view_names, cal.poses)]
    cov = {"names": list(cal.covariance_names), "matrix": cal.covariance}
    p = write_camera(tmp_path / "cam.json", cal.model, std=cal.std, per_view=per_view, covariance=cov,
                     pose_covariance=block)
    cf = read_camera(p)
    a, _ = U.projection_uncertainty(cal, 800.0, grid=(5, 4))
    b, _ = U.projection_uncertainty(cf, 800.0, grid=(5, 4))
    np.testing.assert_allclose(a, b, rtol=1e-9)
    # an older file (no pose_covariance) still reads, and says what is missing
    old = write_camera(tmp_path / "old.json", cal.model, std=cal.std, per_view=per_view, covariance=cov)
    cf_old = read_camera(old)
    assert cf_old.pose_covariance is None
    with pytest.raises(U.MissingCovarianceError, match="pose_covariance"):
        U.projection_uncertainty(cf_old, None)


def test_pixel_noise_is_model_free():
    obs, *_ = _scene(8)
    assert U.pixel_noise(obs).sigma_px < 0.01                    # exact projections through k1 = -0.28
    for s in (0.05, 0.3):
        o, _ = synthetic_observations(CAM, TARGET, random_views(CAM, TARGET, 8, 3), noise=s, seed=4)
        assert abs(U.pixel_noise(o).sigma_px / s - 1) < 0.08


def _noise_by_windows(cols, rows, view_index, ids, px):
    """The model-free noise by its definition: a least-squares polynomial fit to each complete window."""
    for k, deg in ((5, 4), (4, 3), (3, 2)):
        if cols < k or rows < k:
            continue
        a, b = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")         # row, column offsets
        A = np.stack([a.ravel()**i * b.ravel()**j for i in range(deg + 1) for j in range(deg + 1 - i)], 1)
        ss, n = 0.0, 0
        for v in np.unique(view_index):
            g = np.full((rows, cols, 2), np.nan)
            r, c = np.divmod(ids[view_index == v], cols)
            g[r, c] = px[view_index == v]
            for r0 in range(rows - k + 1):
                for c0 in range(cols - k + 1):
                    w = g[r0:r0 + k, c0:c0 + k].reshape(-1, 2)
                    if np.isfinite(w).all():
                        ss += float(np.sum((w - A @ np.linalg.lstsq(A, w, rcond=None)[0]) ** 2))
                        n += 1
        if n:
            return np.sqrt(ss / (2 * n * (k * k - A.shape[1]))), n, k


@pytest.mark.parametrize("cols, rows", [(9, 6), (4, 7), (3, 3)])
@pytest.mark.parametrize("block", [8192, 1])
def test_pixel_noise_of_is_the_window_fits(cols, rows, block, monkeypatch):
    """Incomplete views, gaps in the view numbers, smaller boards, one view per block: each complete
    window's own fit."""
    monkeypatch.setattr(U, "NOISE_BLOCK_WINDOWS", block)
    rng = np.random.default_rng(cols * rows)
    target = Checkerboard(cols, rows, 30.0)
    views, ids, px = [], [], []
    for v in (3, 4, 7, 11):
        keep = np.sort(rng.choice(cols * rows, cols * rows - (0 if v == 4 else 2), replace=False))
        r, c = np.divmod(keep, cols)
        pix = np.c_[40.0 * c + 3.0 * r * r, 35.0 * r - 0.5 * c * r] + rng.normal(scale=0.3, size=(len(keep), 2))
        views.append(np.full(len(keep), v))
        ids.append(keep)
        px.append(pix)
    vidx, ids, px = np.concatenate(views), np.concatenate(ids), np.concatenate(px)
    want, n, k = _noise_by_windows(cols, rows, vidx, ids, px)
    got = U.pixel_noise_of(target, vidx, ids, px)
    assert (got.patches, got.patch) == (n, k)
    assert got.sigma_px == pytest.approx(want, rel=1e-9)


# ------------------------------------------------------------------------------------------ CLI
def _calibrated_file(tmp_path):
    o, _ = synthetic_observations(CAM, TARGET, random_views(CAM, TARGET, 10, 5), noise=0.2, seed=6)
    from sightline.io import write_observations

    obs_path = tmp_path / "obs.json"
    write_observations(obs_path, o)
    cam_path = tmp_path / "cam.json"
    assert main(["calibrate", str(obs_path), "--fix", "k3", "-o", str(cam_path)]) == 0
    return obs_path, cam_path


def test_cli_uncertainty(tmp_path, capsys):
    _, cam = _calibrated_file(tmp_path)
    capsys.readouterr()
    png = tmp_path / "u.png"
    assert main(["uncertainty", str(cam), "--distance", "900", "--grid", "8x6", "--json", "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["distance"] == 900.0 and d["grid"] == [8, 6] and np.array(d["std_px"]).shape == (6, 8)
    assert 0 < d["median_px"] <= d["p95_px"] <= d["max_px"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["uncertainty", str(cam), "--noise", "measured"]) == 0
    assert "95th percentile" in capsys.readouterr().out


def test_cli_uncertainty_bad_input(tmp_path, capsys):
    _, cam = _calibrated_file(tmp_path)
    d = json.loads(cam.read_text())
    d.pop("pose_covariance")
    old = tmp_path / "old.json"
    old.write_text(json.dumps(d))
    capsys.readouterr()
    for args in (["uncertainty", str(old)], ["uncertainty", str(cam), "--distance", "0"],
                 ["uncertainty", str(cam), "--distance", "-3"], ["uncertainty", str(cam), "--grid", "ax2"]):
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ")


# ------------------------------------------------------------------------------------------ next view
def test_augmented_solve_is_the_solve_with_the_view_added():
    from sightline.calibrate.nextview import Candidate, augmented

    obs, rv, tv, clean = _scene(12, 4)

    def solve(n):
        sc = U.solve_covariance(calibrate_camera(_obs(clean[:n]), "opencv5", fix=("k3",)))
        return U.SolveCovariance(sc.model, sc.names, sc.covariance, sc.rvecs, sc.tvecs, sc.gain, sc.conditional,
                                 max(sc.sigma, 1e-300)).scaled(0.2)

    s8, s12 = solve(8), solve(12)
    aug = augmented(s8, TARGET, [Candidate(rv[k], tv[k], np.zeros(2), 0.0, 0.0, 0.0) for k in range(8, 12)])
    np.testing.assert_allclose(aug.covariance, s12.covariance, rtol=1e-6, atol=1e-9 * np.abs(s12.covariance).max())
    a, _ = U.projection_uncertainty(aug, None, (6, 4))
    b, _ = U.projection_uncertainty(s12, None, (6, 4))
    np.testing.assert_allclose(a, b, rtol=1e-6)


def test_next_views_beat_random_views():
    from sightline.calibrate.nextview import next_views

    pool = random_views(CAM, TARGET, 30, 7)
    centre = np.array([319.5, 239.5])
    near = np.argsort([np.linalg.norm(CAM.project(TARGET.points().mean(0), p.rvec, p.t) - centre) for p in pool])[:5]
    start = [pool[i] for i in near]
    o, _ = synthetic_observations(CAM, TARGET, start, noise=0.2, seed=8)
    cal = calibrate_camera(o, "opencv5", fix=("k3",))
    current, sug = next_views(cal, TARGET, 2, grid=(8, 6))
    assert len(sug) == 2 and sug[1].max_px < sug[0].max_px < current[0]

    def worst_after(extra, seed):
        oo, _ = synthetic_observations(CAM, TARGET, start + extra, noise=0.2, seed=seed)
        return U.projection_uncertainty(calibrate_camera(oo, "opencv5", fix=("k3",)), None, (8, 6), sigma=0.2)[1][
            "max_px"]

    suggested = worst_after([Pose.from_rvec(s.candidate.rvec, s.candidate.tvec) for s in sug], 9)
    randoms = [worst_after(random_views(CAM, TARGET, 2, 50 + k), 9) for k in range(4)]
    assert suggested < min(randoms), (suggested, randoms)


def test_cli_next_view(tmp_path, capsys):
    obs_path, cam = _calibrated_file(tmp_path)
    capsys.readouterr()
    assert main(["next-view", str(cam), str(obs_path), "-n", "1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["suggestions"]) == 1 and d["suggestions"][0]["max_px_after"] < d["current_max_px"]
    # observations of another image size: mismatched
    o, _ = synthetic_observations(CAM.replace(image_size=(800, 600)), TARGET,
                                  random_views(CAM.replace(image_size=(800, 600)), TARGET, 4, 1), seed=1)
    from sightline.io import write_observations

    other = write_observations(tmp_path / "other.json", o) or tmp_path / "other.json"
    assert main(["next-view", str(cam), str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
