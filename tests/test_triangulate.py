"""Batched closed-form ray triangulation against the single-point geometry version; Jacobians of rig refinement."""

import numpy as np
import pytest

from sightline.geometry import closest_point_to_rays
from sightline.measure.triangulate import RayTable, closest_points_to_rays
from sightline.models import CameraModel, PosedCamera


def test_batch_matches_single_point_version():
    rng = np.random.default_rng(0)
    M, K = 200, 4
    C = rng.normal(0, 100, (M, K, 3))
    X = rng.normal(0, 10, (M, 3))
    D = X[:, None, :] - C + rng.normal(0, 0.05, (M, K, 3))
    D[::7, 3] = np.nan                                      # some bundles with 3 rays
    Xb, dist, n = closest_points_to_rays(C, D)
    for m in range(0, M, 13):
        ok = np.isfinite(D[m, :, 0])
        Xs, ds = closest_point_to_rays(C[m, ok], D[m, ok])
        np.testing.assert_allclose(Xb[m], Xs, rtol=0, atol=1e-9)
        np.testing.assert_allclose(dist[m, ok], ds, rtol=0, atol=1e-9)
        assert n[m] == ok.sum()
    assert np.isnan(dist[::7, 3]).all()


def test_exact_rays_meet_at_the_point_and_weights():
    rng = np.random.default_rng(1)
    X = rng.normal(0, 5, (50, 3))
    C = np.array([[100.0, 0, -300], [-100, 0, -300], [0, 100, -300]])
    D = X[:, None, :] - C[None]
    Xb, dist, _ = closest_points_to_rays(C, D)
    np.testing.assert_allclose(Xb, X, atol=1e-9)
    assert np.nanmax(dist) < 1e-9
    w = np.ones((50, 3))
    w[:, 2] = 0
    Xw, dw, _ = closest_points_to_rays(C, D + rng.normal(0, 1e-3, D.shape), w)
    assert np.isnan(dw[:, 2]).all()
    Xs, _ = closest_point_to_rays(C[:2], (D + 0)[0, :2])
    assert np.isfinite(Xw).all()


def test_degenerate_bundles_give_nan():
    C = np.zeros((3, 2, 3))
    C[:, 1, 0] = 1.0
    D = np.tile([0.0, 0.0, 1.0], (3, 2, 1))                 # parallel rays
    D[1, 1] = [np.nan] * 3                                    # a single ray
    X, dist, n = closest_points_to_rays(C, D)
    assert np.isnan(X).all() and (n == 0).all()


def test_shape_errors():
    from sightline.errors import ShapeError

    with pytest.raises(ShapeError, match="directions must be"):
        closest_points_to_rays(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ShapeError, match="do not match"):
        closest_points_to_rays(np.zeros((4, 3, 3)), np.zeros((2, 3, 3)))


def test_ray_table_matches_exact_unprojection():
    m = CameraModel.create("opencv5", (200, 160), fx=800, fy=800, k1=-0.2, k2=0.1, p1=1e-3, p2=-5e-4)
    t = RayTable(m)
    rng = np.random.default_rng(3)
    px = rng.uniform([0, 0], [199, 159], (500, 2))
    r_exact = m.unproject(px)
    r_tab = t.rays(px)
    ang_px = np.linalg.norm(r_exact - r_tab, axis=1) * 800
    assert ang_px.max() < 1e-3
    assert np.isnan(t.rays(np.array([[-1.0, 5.0]]))).all()


def test_rig_refine_jacobian_matches_central_differences():
    """The analytic residual Jacobian of refine_rig's problem (through the engine's residual function)."""
    from sightline.calibrate import rig_refine as rr
    from sightline.calibrate.engine import Problem

    captured = {}
    orig = Problem.__init__

    def spy(self, blocks, residuals, **kw):
        captured["blocks"], captured["fn"] = blocks, residuals
        orig(self, blocks, residuals, **kw)

    rng = np.random.default_rng(4)
    cams = []
    for k in range(3):
        m = CameraModel.create("pinhole", (400, 400), fx=1000, fy=1000)
        C = np.array([80.0 * np.cos(2 * k), 80.0 * np.sin(2 * k), -300.0])
        from sightline.synth.fringe import look_at

        cams.append(PosedCamera(m, look_at(C, (0, 0, 0))))
    X = rng.normal(0, 10, (120, 3)) * [1, 1, 0.2]
    pix = np.stack([c.project(X) for c in cams], 1) + rng.normal(0, 0.1, (120, 3, 2))
    Problem.__init__ = spy
    try:
        rr.refine_rig(cams, pix, min_points=100)
    finally:
        Problem.__init__ = orig
    vals = {b.name: b.value.copy() for b in captured["blocks"]}
    vals["extrinsics"] = vals["extrinsics"] + rng.normal(0, 1e-3, vals["extrinsics"].shape)
    r0, J = captured["fn"](vals)
    h = 1e-6
    for name in ("extrinsics", "points"):
        v = vals[name]
        for j in range(v.shape[-1]):
            if name == "points":
                dv = np.zeros_like(v)
                dv[:, j] = h
                rp, _ = captured["fn"]({**vals, name: v + dv})
                rm, _ = captured["fn"]({**vals, name: v - dv})
                np.testing.assert_allclose((rp - rm) / (2 * h), J[name][:, j], atol=1e-6)
            else:
                dv = np.zeros_like(v)
                dv[j] = h
                rp, _ = captured["fn"]({**vals, name: v + dv})
                rm, _ = captured["fn"]({**vals, name: v - dv})
                np.testing.assert_allclose((rp - rm) / (2 * h), J[name][:, j], atol=1e-5)


def test_phase_polynomial_matches_arctan2():
    from sightline.detect.fringe import phase_2pi

    rng = np.random.default_rng(5)
    S = rng.normal(0, 50, 20000).astype(np.float32)
    C = rng.normal(0, 50, 20000).astype(np.float32)
    S[:4], C[:4] = [0, 0, 1, -1], [1, -1, 0, 0]
    ref = np.mod(np.arctan2(S.astype(float), C.astype(float)), 2 * np.pi)
    err = np.abs(np.angle(np.exp(1j * (phase_2pi(S, C) - ref))))
    assert err.max() < 1e-6
    assert ((phase_2pi(S, C) >= 0) & (phase_2pi(S, C) < 2 * np.pi + 1e-6)).all()


def test_fast_bundle_matches_general_path_and_float32_close():
    """Chunked table path (and the float32 numpy reference) vs closest_points_to_rays on exact rays."""
    from fringe_reference import triangulate_reference

    from sightline.measure.triangulate import Correspondences, triangulate
    from sightline.synth.fringe import demo_unit

    unit = demo_unit((160, 120), (320, 200))
    rng = np.random.default_rng(2)
    X = rng.uniform([-5, -5, -3], [5, 5, 3], (400, 3))
    pix = np.stack([np.asarray(c.project(X)) for c in unit.cameras], 1)
    pix[::7, 1] = np.nan                                        # a missing ray now and then
    corr = Correspondences(np.arange(len(X)), np.zeros((len(X), 2)), pix, np.ones(pix.shape[:2], np.int32), 1.0)
    exact = triangulate(corr, unit.cameras, table=False)
    fast = triangulate(corr, unit.cameras)
    f32 = triangulate_reference(corr, unit.cameras, np.float32)         # the numpy kernel in float32
    assert len(fast) == len(exact) == len(f32)
    assert np.abs(fast.points - exact.points).max() < 1e-5      # table (1e-4 px) vs exact rays
    assert np.abs(f32.points - fast.points).max() < 1e-3
    assert np.array_equal(fast.n_cameras, exact.n_cameras)
    assert np.nanmax(np.abs(fast.distances - exact.distances)) < 1e-5


def test_ray_table_from_coarse_spline_is_checked():
    mild = RayTable(CameraModel.create("opencv5", (300, 200), fx=2000, fy=2000, k1=-0.05, k2=0.01))
    assert mild.method == "spline" and mild.max_error_px < 1e-4
    # strong distortion at a short focal length: the spline misses 1e-4 px -> exact per-pixel table (bilinear
    # between pixel centers is then the only error, recorded)
    wild = RayTable(CameraModel.create("opencv5", (300, 200), fx=700, fy=700, k1=-0.3, k2=0.1))
    assert wild.method == "exact" and wild.max_error_px < 1e-3


def test_ray_table_serves_the_renderers_and_is_cached():
    """One cached table per model: exact pixel rays (fringe simulator), the spline field (target renderer)."""
    from sightline.models.raytable import camera_rays, clear_cache, ray_table

    clear_cache()
    m = CameraModel.create("opencv5", (40, 30), fx=60, fy=60, k1=-0.1, k2=0.02)
    t = ray_table(m)
    assert ray_table(CameraModel.create("opencv5", (40, 30), fx=60, fy=60, k1=-0.1, k2=0.02)) is t
    r = t.pixel_rays(2)
    assert r.shape == (4, 30, 40, 3) and not r.flags.writeable and t.pixel_rays(2) is r
    U, V = np.meshgrid(np.arange(40.0) + 0.25, np.arange(30.0) - 0.25)
    np.testing.assert_array_equal(r[1], m.unproject(np.stack([U, V], -1)))        # dy = -1/4, dx = +1/4
    x, y, z = t.grid(np.arange(40.0), np.arange(30.0))
    assert z == 1.0                                                    # a pinhole-like lens: normalized x, y
    ex = m.undistort_points(np.stack(np.meshgrid(np.arange(40.0), np.arange(30.0)), -1))
    assert np.abs(x - ex[..., 0]).max() * 60 < 1e-4 and np.abs(y - ex[..., 1]).max() * 60 < 1e-4
    px = np.array([[3.3, 4.7], [20.5, 10.25], [39.5, 1.0]])            # the last one is off the image
    r = camera_rays(m, px)
    np.testing.assert_allclose(r[:2], m.unproject(px[:2]), atol=10 * t.max_error_px / 60)
    assert np.isnan(r[2]).all()
    clear_cache()


def test_correspondences_refuse_maps_too_small_for_gradients():
    from sightline.errors import ShapeError
    from sightline.measure.correspondences import correspondences

    u = np.zeros((2, 10), np.float32)
    with pytest.raises(ShapeError, match="at least 3 x 3"):
        correspondences([(u, u), (u, u)], (16, 16))


def test_row_blocks_give_the_same_numbers(monkeypatch):
    """closest_points_to_rays and triangulate's general path in row blocks: bit for bit the one-block result;
    the fast path's in-place row drop equals the boolean gather."""
    from sightline.geometry import rays
    from sightline.measure import triangulate as T
    from sightline.measure.correspondences import Correspondences
    from sightline.synth.fringe import demo_unit

    rng = np.random.default_rng(3)
    M, K = 3000, 4
    C = rng.normal(0, 100, (M, K, 3))
    D = rng.normal(0, 1, (M, K, 3))
    D[rng.random((M, K)) < 0.3] = np.nan
    W = rng.uniform(0, 2, (M, K))
    monkeypatch.setattr(rays, "RAYS_CHUNK", 1 << 20)
    whole = [rays.closest_points_to_rays(C, D, W), rays.closest_points_to_rays(C[0], D)]
    monkeypatch.setattr(rays, "RAYS_CHUNK", 700)
    blocks = [rays.closest_points_to_rays(C, D, W), rays.closest_points_to_rays(C[0], D)]
    for a, b in zip(whole, blocks):
        for x, y in zip(a, b):
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)

    unit = demo_unit((64, 48), (80, 60))
    cams = list(unit.cameras)
    X = np.c_[rng.uniform(-8, 8, (M, 2)), rng.uniform(-2, 0, M)]
    pix = np.stack([c.project(X) for c in cams], 1) + rng.normal(0, 0.05, (M, K, 2))
    pix[rng.random((M, K)) < 0.4] = np.nan                 # some bundles keep < 2 rays: they fail
    corr = Correspondences(np.arange(M), unit.projector.project(X), pix, np.isfinite(pix[..., 0]).astype(np.int32), 1.0)
    clouds = []
    for chunk in (1 << 20, 500):
        monkeypatch.setattr(T, "TRIANGULATE_CHUNK", chunk)
        clouds.append([T.triangulate(corr, cams, projector=unit.projector), T.triangulate(corr, cams, table=False)])
    fast = T.triangulate(corr, cams)
    Xf, dist, cnt, res = T._bundle_cv(pix, cams)
    ok = np.isfinite(res)
    assert 0 < (~ok).sum() < M and len(fast) == ok.sum()
    for got, want in zip((fast.points, fast.residual, fast.n_cameras, fast.distances, fast.proj),
                         (Xf[ok], res[ok], cnt[ok], dist[ok], corr.proj[ok])):
        assert np.array_equal(got, want, equal_nan=True)
    for a, b in zip(*clouds):
        for f in ("points", "residual", "n_cameras", "distances", "proj"):
            x, y = getattr(a, f), getattr(b, f)
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), f
    many = np.arange(10000.0).reshape(-1, 2)
    bad = np.zeros(len(many), bool)
    bad[::1] = True
    bad[:3] = False
    assert np.array_equal(T._drop_rows(bad, many.copy())[0], many[~bad])   # many bad rows: the gather


def test_bundle_solve_is_solve_symmetric_3x3_bit_for_bit():
    """The camera kernel's in-buffer solve (off-diagonals never negated, reused buffers) gives exactly
    solve_symmetric_3x3's numbers, ill-conditioned and too-few-ray bundles (NaN) included."""
    from sightline.geometry.rays import solve_symmetric_3x3
    from sightline.measure import triangulate as T

    rng = np.random.default_rng(4)
    n = 5000
    D = rng.normal(size=(n, 4, 3))
    D[:100, 1] = D[:100, 0] * (1 + 1e-9)                  # nearly parallel pairs
    w = (rng.random((n, 4)) < 0.8).astype(float)
    s = w / (D * D).sum(-1)
    C = rng.normal(0, 50, (4, 3))
    S = [(s * D[..., i] * D[..., j]).sum(1)[:, None] for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
    dc = (D * C).sum(-1)
    Bp = [(s * D[..., i] * dc).sum(1)[:, None] for i in range(3)]
    sw = w.sum(1)[:, None]
    WC = (C.T @ w.T).reshape(3, n, 1)
    got = T._solve_normal(S, sw, WC, Bp, 1e10)
    want = solve_symmetric_3x3(sw - S[0], -S[1], -S[2], sw - S[3], -S[4], sw - S[5], WC[0] - Bp[0], WC[1] - Bp[1],
                               WC[2] - Bp[2], sw >= 2, 1e10, np.float64)
    assert 0 < (~want[3]).sum() < n
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
