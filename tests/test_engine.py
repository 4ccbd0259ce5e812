"""The refinement engine on a synthetic camera calibration (9×6 board, 15 views, σ = 0.2 px)."""

from __future__ import annotations

import numpy as np
import pytest

from sightline.calibrate.camera import _camera_problem
from sightline.calibrate.engine import Block, Problem, _Layout
from sightline.errors import DegenerateGeometryError, SightlineError
from sightline.geometry import Pose

SKEW = ("camera.skew",)
INTRINSIC = ("fx", "fy", "cx", "cy")


def start_values(scene, rng):
    """Truth perturbed: 3 % on the focal lengths, 10 px on the center, distortion 0, poses off a little."""
    cam = scene.camera
    p = cam.as_dict()
    start = cam.replace(fx=p["fx"] * 1.03, fy=p["fy"] * 0.97, cx=p["cx"] + 10, cy=p["cy"] - 10,
                        **{k: 0.0 for k in cam.param_names[5:]})
    rv = scene.rvecs + rng.normal(scale=0.02, size=scene.rvecs.shape)
    tv = scene.tvecs + rng.normal(scale=5.0, size=scene.tvecs.shape)
    return start, rv, tv


def camera_problem(scene, seed=0, pixels=None):
    start, rv, tv = start_values(scene, np.random.default_rng(seed + 1000))
    px = scene.pixels if pixels is None else pixels
    return _camera_problem(start, scene.points, px, scene.view_index, rv, tv)


@pytest.fixture(scope="module")
def scene():
    from conftest import make_scene

    return make_scene(0)


@pytest.fixture(scope="module")
def lm_result(scene):
    return camera_problem(scene).solve(fix=SKEW)


def test_lm_converges_near_the_truth(scene, lm_result):
    r = lm_result
    assert r.converged, r.message
    assert r.free[:4] == ("camera.fx", "camera.fy", "camera.cx", "camera.cy")
    assert "camera.skew" not in r.free
    assert r.n_free == 9 + 6 * 15
    # residual statistics match the simulated noise
    assert r.sigma == pytest.approx(0.2, rel=0.1)
    assert r.rms == pytest.approx(0.2 * np.sqrt(2), rel=0.1)
    assert r.group_rms.shape == (15,)
    assert r.cost == pytest.approx(0.5 * np.sum(r.residuals**2))
    truth = scene.camera.params
    est, std = r.values["camera"], r.std["camera"]
    free = np.array([n != "skew" for n in scene.camera.param_names])
    z = (est - truth)[free] / std[free]
    assert np.all(np.abs(z) < 5), z
    assert r.std["camera"][4] == 0.0 and r.values["camera"][4] == 0.0
    # every pose component within 5 of its own std of the truth (measured: max |z| 1.8) ...
    zp = (r.values["pose"] - np.c_[scene.rvecs, scene.tvecs]) / r.std["pose"]
    assert np.all(np.abs(zp) < 5), np.abs(zp).max()
    # ... and, as rigid motions, each pose within 0.3° and 2.5 mm of the truth (measured: 0.12°, 1.0 mm),
    # closer than the start was (the start is ≥ 0.8° and ≥ 3.6 mm off for every view)
    _, rv0, tv0 = start_values(scene, np.random.default_rng(1000))
    for v, rt, tt, r0, t0 in zip(r.values["pose"], scene.rvecs, scene.tvecs, rv0, tv0):
        pe, truth, start = Pose.from_vector(v), Pose.from_rvec(rt, tt), Pose.from_rvec(r0, t0)
        assert np.degrees(pe.angle_to(truth)) < 0.3 < np.degrees(start.angle_to(truth))
        assert np.linalg.norm(pe.t - truth.t) < 2.5 < np.linalg.norm(start.t - truth.t)
    assert r.value_of("camera", "fx") == est[0] and r.std_of("camera", "fx") == std[0]


def test_lm_and_scipy_agree(scene, lm_result):
    a = lm_result
    b = camera_problem(scene).solve(fix=SKEW, solver="scipy")
    assert b.converged, b.message
    sa, sb = a.std["camera"], b.std["camera"]
    # the same minimum: parameter differences tiny against the uncertainty and relative to the value
    diff = np.abs(a.values["camera"] - b.values["camera"])
    assert np.all(diff <= 1e-6 * np.abs(a.values["camera"]) + 1e-4 * sa), diff / np.maximum(sa, 1e-300)
    assert np.all(np.abs(a.values["pose"] - b.values["pose"]) <= 1e-4 * a.std["pose"] + 1e-12)
    np.testing.assert_allclose(sb, sa, rtol=1e-5)
    np.testing.assert_allclose(b.std["pose"], a.std["pose"], rtol=1e-5)
    assert b.cost == pytest.approx(a.cost, rel=1e-9)


def test_fix_by_block_column_and_by_unique_name(scene):
    p = camera_problem(scene)
    k3_0 = 0.0123
    vals = {"camera": p.blocks["camera"].value.copy(), "pose": p.blocks["pose"].value}
    i = scene.camera.param_names.index("k3")
    vals["camera"][i] = k3_0
    r1 = p.solve(fix=SKEW + ("camera.k3",), values=vals)
    r2 = p.solve(fix=("skew", "k3"), values=vals)
    for r in (r1, r2):
        assert r.values["camera"][i] == k3_0                   # exactly, not approximately
        assert r.std["camera"][i] == 0.0
        assert "camera.k3" not in r.free and "camera.k3" not in r.covariance_names
        assert r.n_free == 8 + 6 * 15
        assert r.covariance.shape == (8, 8)
    np.testing.assert_array_equal(r1.values["camera"], r2.values["camera"])
    # the other parameters moved
    assert r1.values["camera"][0] != vals["camera"][0]


def test_fix_whole_block_and_fixed_items(scene):
    p = camera_problem(scene)
    pose0 = p.blocks["pose"].value.copy()
    cam0 = p.blocks["camera"].value.copy()
    r = p.solve(fix=SKEW, fixed_items={"pose": [0, 3]})
    np.testing.assert_array_equal(r.values["pose"][[0, 3]], pose0[[0, 3]])
    assert np.all(r.std["pose"][[0, 3]] == 0) and np.all(r.std["pose"][[1, 2]] > 0)
    assert np.all(r.values["pose"][[1, 2]] != pose0[[1, 2]])
    assert r.n_free == 9 + 6 * 13
    assert not any(n.startswith(("pose[0].", "pose[3].")) for n in r.free)
    r = p.solve(fix=SKEW + ("pose",))
    np.testing.assert_array_equal(r.values["pose"], pose0)
    assert r.n_free == 9 and np.all(r.std["pose"] == 0)
    r = p.solve(fix=("camera", "pose"))
    assert r.n_free == 0 and r.iterations == 0
    np.testing.assert_array_equal(r.values["camera"], cam0)


def test_bad_fix_names_and_options(scene):
    p = camera_problem(scene)
    with pytest.raises(SightlineError, match=r"cannot fix 'k9': no such parameter \(known: camera.fx, "):
        p.solve(fix=("k9",))
    with pytest.raises(SightlineError, match="cannot fix 'camera.k9': no such parameter"):
        p.solve(fix=("camera.k9",))
    with pytest.raises(SightlineError, match="unknown loss 'l3'"):
        p.solve(loss="l3")
    with pytest.raises(SightlineError, match="unknown solver 'gn'; known: lm, scipy"):
        p.solve(solver="gn")
    with pytest.raises(SightlineError, match="unknown block 'cam'"):
        p.solve(values={"cam": np.zeros(10)})

    def res(v):
        return np.r_[v["a"] - 1, v["b"] - 2], {"a": np.eye(4)[:, :2], "b": np.eye(4)[:, 2:]}

    q = Problem([Block("a", [0.0, 0.0], ("x", "y")), Block("b", [0.0, 0.0], ("x", "z"))], res)
    with pytest.raises(SightlineError, match=r"cannot fix 'x': ambiguous between blocks \['a', 'b'\]; use block.column"):
        q.solve(fix=("x",))
    r = q.solve(fix=("a.x", "z"))
    np.testing.assert_allclose(r.values["a"], [0.0, 1.0])
    np.testing.assert_allclose(r.values["b"], [2.0, 0.0])
    with pytest.raises(SightlineError, match="block names must be unique"):
        Problem([Block("a", [0.0], ("x",)), Block("a", [0.0], ("y",))], res)
    with pytest.raises(SightlineError, match="per-item block 'p' needs row_items"):
        Problem([Block("p", np.zeros((2, 3)), ("u", "v", "w"), per_item=True)], res)
    with pytest.raises(SightlineError, match="3 values for 2 columns"):
        Block("c", [1.0, 2.0, 3.0], ("x", "y"))


def test_damping_options_and_the_predicted_decrease_stop(scene, lm_result):
    """A start almost undamped and the stop on the predicted decrease reach the same minimum in fewer
    evaluations; the stopping point is the last one evaluated (no trial of the step it did not take)."""
    p = camera_problem(scene)
    calls = []
    inner = p.gram or p.residuals

    def counted(v):
        calls.append(1)
        return inner(v)

    if p.gram is not None:
        p.gram = counted
    else:
        p.residuals = counted
    r = p.solve(fix=SKEW, damping=1e-6, decrement_tol=1e-14, ftol=1e-15)
    assert r.converged and r.message == "predicted decrease below tolerance"
    assert len(calls) == r.iterations + 1                  # the start and one per step taken
    assert r.iterations < lm_result.iterations
    ref = lm_result
    for b in ("camera", "pose"):
        np.testing.assert_allclose(r.values[b], ref.values[b], rtol=1e-7, atol=1e-6 * np.abs(ref.std[b]).max())
        np.testing.assert_allclose(r.std[b], ref.std[b], rtol=1e-6)
    assert r.cost <= ref.cost * (1 + 1e-12)
    again = camera_problem(scene).solve(fix=SKEW, damping=1e-3, damping_shrink=1 / 3, decrement_tol=0.0)
    np.testing.assert_array_equal(again.values["camera"], ref.values["camera"])   # the defaults
    assert again.iterations == ref.iterations
    for kw, msg in ((dict(damping=0.0), "damping must be a finite number > 0"),
                    (dict(damping=float("nan")), "damping must be"),
                    (dict(damping_shrink=1.5), r"damping_shrink must be a finite number in \(0, 1\]"),
                    (dict(decrement_tol=-1.0), "decrement_tol must be a finite number >= 0"),
                    (dict(damping="1e-3"), "damping must be a finite number > 0, got '1e-3'")):
        with pytest.raises(SightlineError, match=msg):
            p.solve(**kw)


def split_pose_problem(scene, seed=0):
    """The same calibration with the pose split into two per-item blocks (rotation, translation): the
    engine cannot use its one-block Schur complement and takes the general sparse path."""
    base = camera_problem(scene, seed)
    P = len(scene.camera.param_names)
    rows = np.repeat(scene.view_index, 2)
    cam = base.blocks["camera"]
    pose0 = base.blocks["pose"].value

    def residuals(v):
        r, J = base.residuals({"camera": v["camera"], "pose": np.c_[v["rot"], v["trans"]]})
        return r, {"camera": J["camera"], "rot": J["pose"][:, :3], "trans": J["pose"][:, 3:]}

    blocks = [Block("camera", cam.value, cam.columns),
              Block("rot", pose0[:, :3], ("rx", "ry", "rz"), per_item=True),
              Block("trans", pose0[:, 3:], ("tx", "ty", "tz"), per_item=True)]
    assert P == len(cam.columns)
    return Problem(blocks, residuals, row_items={"rot": rows, "trans": rows}, row_dim=2, groups=scene.view_index)


def test_sparse_path_equals_schur_path(scene, lm_result):
    q = split_pose_problem(scene)
    masks, items = q._resolve_fixed(SKEW, None)
    assert not _Layout(q, masks, items).schur
    single = camera_problem(scene)
    masks, items = single._resolve_fixed(SKEW, None)
    assert _Layout(single, masks, items).schur
    r = q.solve(fix=SKEW)
    a = lm_result
    assert r.converged, r.message
    np.testing.assert_allclose(r.values["camera"], a.values["camera"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.c_[r.values["rot"], r.values["trans"]], a.values["pose"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(r.std["camera"], a.std["camera"], rtol=1e-7)
    np.testing.assert_allclose(np.c_[r.std["rot"], r.std["trans"]], a.std["pose"], rtol=1e-7)
    np.testing.assert_allclose(r.covariance, a.covariance, rtol=1e-6, atol=1e-12 * np.abs(a.covariance).max())
    # per-item covariances: the 6×6 pose blocks' rotation and translation diagonals
    np.testing.assert_allclose(r.item_covariance["rot"], a.item_covariance["pose"][:, :3, :3], rtol=1e-6)
    np.testing.assert_allclose(r.item_covariance["trans"], a.item_covariance["pose"][:, 3:, 3:], rtol=1e-6)
    # fixing a column of one per-item block and one item of the other, on the sparse path
    r2 = q.solve(fix=SKEW + ("trans.tz",), fixed_items={"rot": [2]})
    assert r2.converged
    np.testing.assert_array_equal(r2.values["rot"][2], q.blocks["rot"].value[2])
    np.testing.assert_array_equal(r2.values["trans"][:, 2], q.blocks["trans"].value[:, 2])
    assert r2.n_free == 9 + 3 * 14 + 2 * 15
    # the same freezing expressed on the single pose block gives the same answer by the Schur path
    r3 = single.solve(fix=SKEW + ("pose.tz",))
    r4 = q.solve(fix=SKEW + ("trans.tz",))
    np.testing.assert_allclose(r4.values["camera"], r3.values["camera"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r4.std["camera"], r3.std["camera"], rtol=1e-7)


def test_robust_loss_downweights_gross_outliers(scene):
    rng = np.random.default_rng(5)
    px = scene.pixels.copy()
    n = len(px)
    bad = rng.choice(n, size=n // 20, replace=False)
    px[bad] += rng.choice([-1, 1], size=(len(bad), 2)) * rng.uniform(10, 40, size=(len(bad), 2))
    p = camera_problem(scene, pixels=px)
    lin = p.solve(fix=SKEW)
    hub = p.solve(fix=SKEW, loss="huber", loss_scale=0.5)
    clean = camera_problem(scene).solve(fix=SKEW)
    truth = scene.camera.params
    idx = [scene.camera.param_names.index(k) for k in INTRINSIC]
    err_lin = np.abs(lin.values["camera"][idx] - truth[idx])
    err_hub = np.abs(hub.values["camera"][idx] - truth[idx])
    # huber gets within a few clean-data standard deviations; linear loss is pulled far away
    assert np.all(err_hub < 4 * clean.std["camera"][idx] + 0.3), err_hub
    assert np.linalg.norm(err_hub) < 0.2 * np.linalg.norm(err_lin), (err_hub, err_lin)
    # the outliers keep their large residuals under the robust fit
    res = np.linalg.norm(hub.residuals.reshape(-1, 2), axis=1)
    assert np.median(res[bad]) > 10 and np.median(np.delete(res, bad)) < 0.5


@pytest.mark.parametrize("loss", ["soft_l1", "cauchy"])
def test_other_robust_losses_run(scene, loss):
    r = camera_problem(scene).solve(fix=SKEW, loss=loss, loss_scale=1.0)
    assert r.converged
    np.testing.assert_allclose(r.values["camera"][:4], scene.camera.params[:4], rtol=5e-3)


def test_covariance_is_honest_over_seeds():
    """(estimate − truth)/std over 40 independent noise draws: unit RMS within sampling error (χ²₄₀ bounds)."""
    from conftest import make_scene

    zs = []
    cov_checked = False
    for seed in range(40):
        sc = make_scene(seed + 50, n_views=10)
        r = camera_problem(sc, seed).solve(fix=SKEW)
        assert r.converged
        idx = [sc.camera.param_names.index(k) for k in INTRINSIC]
        zs.append((r.values["camera"][idx] - sc.camera.params[idx]) / r.std["camera"][idx])
        if not cov_checked:
            C = r.covariance
            np.testing.assert_allclose(C, C.T, rtol=0, atol=1e-12 * np.abs(C).max())
            assert np.linalg.eigvalsh(C).min() > 0
            assert np.linalg.eigvalsh(r.item_covariance["pose"]).min() > 0
            np.testing.assert_allclose(np.sqrt(np.diag(C)), r.std["camera"][r.std["camera"] > 0], rtol=1e-12)
            cov_checked = True
    z = np.array(zs)
    rms = np.sqrt((z**2).mean(0))
    assert np.all((rms > 0.7) & (rms < 1.4)), dict(zip(INTRINSIC, rms))
    assert np.all(np.abs(z.mean(0)) < 0.6), z.mean(0)      # no bias beyond sampling error (1/√40 ≈ 0.16)


def test_layout_jacobian_matches_finite_differences():
    """The engine's assembled sparse Jacobian vs central differences of the packed residual function."""
    from conftest import make_scene
    from sightline.targets import Checkerboard

    sc = make_scene(3, n_views=3, target=Checkerboard(4, 3, 40.0))
    p = camera_problem(sc)
    vals = {n: b.value.copy() for n, b in p.blocks.items()}
    vals["camera"][5:] = [-0.2, 0.05, 1e-3, -1e-3, 0.01]
    for fix, fixed_items in [((), None), (SKEW + ("k2", "pose.tz"), {"pose": [1]})]:
        masks, items = p._resolve_fixed(fix, fixed_items)
        L = _Layout(p, masks, items)
        x0 = L.pack(vals)
        _, J = p.residuals(vals)
        Js = L.sparse_jacobian(J).toarray()
        assert Js.shape == (2 * len(sc.points), L.n_free)
        steps = 1e-6 * np.maximum(np.abs(x0), 1.0)
        fd = np.empty_like(Js)
        for i, h in enumerate(steps):
            e = np.zeros_like(x0)
            e[i] = h
            fd[:, i] = (p.residuals(L.unpack(vals, x0 + e))[0] - p.residuals(L.unpack(vals, x0 - e))[0]) / (2 * h)
        scale = np.maximum(np.abs(fd).max(0), 1e-12)
        err = np.abs(Js - fd).max(0) / scale
        assert err.max() < 1e-6, (L.free_names(), err)
        # zero structure: a pose column only touches its own view's rows
        names = L.free_names()
        for j, nm in enumerate(names):
            if nm.startswith("pose["):
                k = int(nm[5:nm.index("]")])
                rows = np.repeat(sc.view_index, 2) != k
                assert np.all(Js[rows, j] == 0)


def test_nonfinite_residuals_raise_degenerate():
    def res(v):
        with np.errstate(invalid="ignore"):
            return np.array([np.log(v["a"][0])]), {"a": np.array([[1 / v["a"][0]]])}

    p = Problem([Block("a", [-1.0], ("x",))], res)
    with pytest.raises(DegenerateGeometryError, match="non-finite"):
        p.solve()


def test_global_only_problem_linear_least_squares():
    """Sparse path with no per-item block: a linear problem is solved exactly, with the textbook covariance."""
    rng = np.random.default_rng(2)
    A = rng.normal(size=(50, 3))
    y = A @ [1.0, -2.0, 0.5] + rng.normal(scale=0.1, size=50)

    def res(v):
        return A @ v["b"] - y, {"b": A}

    r = Problem([Block("b", np.zeros(3), ("x", "y", "z"))], res).solve()
    x_ls, *_ = np.linalg.lstsq(A, y, rcond=None)
    np.testing.assert_allclose(r.values["b"], x_ls, rtol=1e-10)
    s2 = np.sum((A @ x_ls - y) ** 2) / (50 - 3)
    np.testing.assert_allclose(r.covariance, s2 * np.linalg.inv(A.T @ A), rtol=1e-8)
    rs = Problem([Block("b", np.zeros(3), ("x", "y", "z"))], res).solve(solver="scipy")
    np.testing.assert_allclose(rs.values["b"], x_ls, rtol=1e-8)


def test_gram_path_equals_the_jacobian_path(scene, lm_result):
    # the camera problem's gram function (fused models, points grouped by view) gives each view's
    # [J r]ᵀ[J r] of the residual function's own rows, and the solve through it the same answer
    from sightline.calibrate import camera as camera_module

    p = camera_problem(scene)
    assert p.gram is not None and set(p.gram_columns) == {"camera", "pose"}
    vals = {n: b.value for n, b in p.blocks.items()}
    r, J = p.residuals(vals)
    rg, G = p.gram(vals)
    np.testing.assert_array_equal(rg, r)
    A = np.concatenate([J["camera"], J["pose"], r[:, None]], axis=1).reshape(len(vals["pose"]), -1, G.shape[-1])
    np.testing.assert_allclose(G, np.swapaxes(A, 1, 2) @ A, rtol=1e-13, atol=1e-9 * np.abs(G).max())
    generic = Problem(list(p.blocks.values()), p.residuals, row_items=p.row_items, row_dim=2, groups=p.groups)
    b = generic.solve(fix=SKEW)
    a = lm_result
    assert a.iterations == b.iterations
    np.testing.assert_allclose(a.values["camera"], b.values["camera"], rtol=1e-12)
    np.testing.assert_allclose(a.std["camera"], b.std["camera"], rtol=1e-9)
    np.testing.assert_allclose(a.values["pose"], b.values["pose"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.item_gain["pose"], b.item_gain["pose"], rtol=1e-8, atol=1e-14)
    # chunks of a few views give the same Gram matrices as one chunk
    old = camera_module.CHUNK_POINTS
    try:
        camera_module.CHUNK_POINTS = 100
        np.testing.assert_array_equal(camera_problem(scene).gram(vals)[1], G)
    finally:
        camera_module.CHUNK_POINTS = old
    # where the gram path does not apply (a robust loss, fixed items), the residual function is used
    masks, items = p._resolve_fixed(SKEW, {"pose": [1]})
    assert not p._gram_usable(_Layout(p, masks, items), "linear")
    masks, items = p._resolve_fixed(SKEW, None)
    assert p._gram_usable(_Layout(p, masks, items), "linear")
    assert not p._gram_usable(_Layout(p, masks, items), "huber")


def test_gram_path_with_weights_equals_the_jacobian_path(scene):
    # per-feature weights scale each chunk's rows by sqrt(w) before their Gram matrices are formed
    start, rv, tv = start_values(scene, np.random.default_rng(1000))
    w = np.random.default_rng(3).uniform(0.5, 2.0, len(scene.view_index))
    p = _camera_problem(start, scene.points, scene.pixels, scene.view_index, rv, tv, weights=w)
    generic = Problem(list(p.blocks.values()), p.residuals, row_items=p.row_items, row_dim=2, groups=p.groups)
    a, b = p.solve(fix=SKEW), generic.solve(fix=SKEW)
    assert a.iterations == b.iterations
    # the two paths sum the products in different orders; over the 11 damped steps from this start
    # the rounding differences stay below 1e-8 of a standard deviation
    assert np.all(np.abs(a.values["camera"] - b.values["camera"]) <= 1e-8 * b.std["camera"])
    np.testing.assert_allclose(a.std["camera"], b.std["camera"], rtol=1e-9)
    np.testing.assert_allclose(a.std["pose"], b.std["pose"], rtol=1e-9)
