"""Fringe projection: patterns, exact decoding, shadows, capture validation, correspondences, refine-rig,
projector calibration, CLI. Synthetic ground truth from sightline.synth.fringe is the oracle."""

import json

import numpy as np
import pytest

from sightline.detect.fringe import (CaptureError, PatternSet, decode, gray_decode_bits, gray_encode, response_curve,
                                     validate_frames)
from sightline.errors import DegenerateGeometryError, ImageReadError, SightlineError
from sightline.geometry import Pose
from sightline.measure.triangulate import correspondences, scan_cloud, triangulate
from sightline.synth import fringe as sf

CAM = (240, 200)
PROJ = (480, 320)


@pytest.fixture(scope="module")
def unit():
    return sf.demo_unit(CAM, PROJ)


@pytest.fixture(scope="module")
def patterns():
    return PatternSet(*PROJ, steps=4, period=16)


@pytest.fixture(scope="module")
def step_exact(unit, patterns):
    return sf.render_fringe(unit, sf.step_scene(5.0), patterns, dtype=np.float32)


@pytest.fixture(scope="module")
def step_noisy(unit, patterns):
    return sf.render_fringe(unit, sf.step_scene(5.0), patterns, noise=1.0, blur=0.8, seed=3)


# ------------------------------------------------------------------------------------------ patterns
def test_gray_code_round_trip():
    j = np.arange(300)
    g = gray_encode(j)
    assert np.all(np.unpackbits((g ^ (g >> 1)).astype(np.uint8)) >= 0)
    bits = [((g >> (8 - b)) & 1).astype(bool) for b in range(9)]
    np.testing.assert_array_equal(gray_decode_bits(bits), j)
    assert np.all(np.abs(np.diff(np.array(bits, int), axis=1)).sum(0) == 1)   # one bit flips per step


def test_pattern_set_frames_and_images(patterns):
    names = patterns.frame_names
    assert names[:2] == ("white", "black") and names[-1] == "gamma"
    assert sum(n.startswith("phase_x") for n in names) == 4 and sum(n.startswith("phase_y") for n in names) == 4
    # 480/16 = 30 periods -> 5 bits + 1 complementary; 320/16 = 20 -> 5 + 1
    assert patterns.gray_bits("x") == 6 and patterns.gray_bits("y") == 6
    img = patterns.image("phase_x_00")
    assert img.shape == (320, 480) and img.dtype == np.uint8 and img.max() >= 250
    assert np.array_equal(img[0], img[-1])                      # x fringes are constant along y
    # phase step k is a shift by k·P/N
    a = patterns.value("phase_x_01", np.arange(100.0), 0)
    b = patterns.value("phase_x_00", np.arange(100.0) - 4.0, 0)
    np.testing.assert_allclose(a, b, atol=1e-12)
    assert PatternSet.from_dict(json.loads(json.dumps(patterns.to_dict()))) == patterns


@pytest.mark.parametrize("kw, match", [({"steps": 2}, "at least 3 steps"), ({"period": 2}, "period"),
                                       ({"directions": ("z",)}, "directions")])
def test_pattern_set_rejects_bad_settings(kw, match):
    with pytest.raises(SightlineError, match=match):
        PatternSet(640, 480, **kw)


# ------------------------------------------------------------------------------------------ decoding
@pytest.mark.parametrize("steps, period", [(3, 16.0), (4, 16.0), (6, 20.0)])
def test_decoding_is_exact_on_noise_free_renders(unit, steps, period):
    ps = PatternSet(*PROJ, steps=steps, period=period, gamma_levels=0)
    r = sf.render_fringe(unit, sf.sphere_scene(8.0), ps, dtype=np.float64, cameras=[0, 1])
    for img, tr in zip(r.images, r.truth):
        d = decode(img, ps)
        both = d.mask & tr.lit
        assert both.sum() > 0.97 * tr.lit.sum()                 # (nearly) every lit pixel decodes
        assert np.abs(d.u[both] - tr.u[both]).max() < 0.01
        assert np.abs(d.v[both] - tr.v[both]).max() < 0.01
        assert d.u.dtype == np.float32


def test_shadows_are_masked_and_not_triangulated(unit, patterns, step_exact):
    total_shadow = 0
    decs = []
    for img, tr in zip(step_exact.images, step_exact.truth):
        d = decode(img, patterns)
        decs.append(d)
        total_shadow += tr.shadow.sum()
        assert not np.any(d.mask & tr.shadow)                   # no shadowed pixel is decoded
        assert not np.any(d.mask & ~tr.hit)
    assert total_shadow > 500                                   # the step block casts real shadows
    cloud, corr = scan_cloud(decs, unit.cameras, PROJ)
    # every triangulated cell is lit: its projector coordinate is seen lit by ≥ 2 cameras in the truth
    for k, tr in enumerate(step_exact.truth):
        px = corr.pixels[:, k]
        seen = np.isfinite(px[:, 0])
        ix = np.clip(np.rint(px[seen]).astype(int), 0, [CAM[0] - 1, CAM[1] - 1])
        assert tr.lit[ix[:, 1], ix[:, 0]].mean() > 0.99


def test_uint8_noisy_decoding_accuracy_and_quality(patterns, step_noisy):
    d = decode(step_noisy.images[0], patterns)
    tr = step_noisy.truth[0]
    both = d.mask & tr.lit
    err = np.hypot(d.u[both] - tr.u[both], d.v[both] - tr.v[both])
    assert np.median(err) < 0.05 and np.mean(err > 1) < 0.002   # no period jumps to speak of
    assert np.all(d.sigma_px[both] > 0) and np.isfinite(d.sigma_px[both]).all()
    assert d.reasons["valid"] == d.mask.sum()


def test_decode_reports_missing_frames(patterns, step_noisy):
    frames = dict(step_noisy.images[0])
    del frames["gray_y_02"]
    with pytest.raises(CaptureError, match="gray_y_02"):
        decode(frames, patterns)


def test_gamma_response_check(unit):
    ps = PatternSet(*PROJ, gamma_levels=12)
    r = sf.render_fringe(unit, sf.plane_scene(), ps, gamma=2.2, dtype=np.float32, cameras=[0], ambient=0.0)
    img = r.images[0]
    d = decode(img, ps, min_contrast=0.0)
    rc = response_curve(img["gamma"], img["white"], img["black"], d.u, ps)
    assert abs(rc.gamma - 2.2) < 0.05 and rc.max_deviation > 0.1
    r1 = sf.render_fringe(unit, sf.plane_scene(), ps, gamma=1.0, dtype=np.float32, cameras=[0], ambient=0.0)
    d1 = decode(r1.images[0], ps)
    rc1 = response_curve(r1.images[0]["gamma"], r1.images[0]["white"], r1.images[0]["black"], d1.u, ps)
    assert abs(rc1.gamma - 1.0) < 0.02 and rc1.max_deviation < 0.02


# ------------------------------------------------------------------------------------------ capture validation
def test_capture_validation_names_the_file(patterns, step_noisy, tmp_path):
    from sightline.io.capture import load_capture, write_capture

    frames = step_noisy.images[0]
    write_capture(tmp_path / "cap", {"cam0": frames}, patterns.to_dict())
    cap = load_capture(tmp_path / "cap", ["cam0"])
    labels = {k: str(v) for k, v in cap.paths["cam0"].items()}
    assert validate_frames(cap.frames["cam0"], patterns, labels=labels) == (CAM[1], CAM[0])
    # missing image
    (tmp_path / "cap" / "cam0" / "phase_y_03.png").unlink()
    with pytest.raises(ImageReadError, match=r"missing for camera cam0: .*phase_y_03\.png"):
        load_capture(tmp_path / "cap", ["cam0"])
    with pytest.raises(ImageReadError, match="no folder for camera 'cam7'"):
        load_capture(tmp_path / "cap", ["cam7"])
    good = dict(frames)
    bad = dict(good, phase_x_01=good["phase_x_01"][:-1])
    with pytest.raises(CaptureError, match=r"cam0/phase_x_01\.png: size .* differs"):
        validate_frames(bad, patterns, labels={"phase_x_01": "cam0/phase_x_01.png"})
    bad = dict(good, gray_x_02=np.full_like(good["white"], 255))
    with pytest.raises(CaptureError, match=r"gray_x_02.*saturated"):
        validate_frames(bad, patterns, camera="cam0")
    bad = dict(good, white=np.zeros_like(good["white"]))
    with pytest.raises(CaptureError, match=r"white: frame is black"):
        validate_frames(bad, patterns, camera="cam0")


# ------------------------------------------------------------------------------------------ correspondences
def test_noise_free_plane_triangulates_exactly(unit, patterns):
    r = sf.render_fringe(unit, sf.plane_scene(), patterns, dtype=np.float64)
    decs = [decode(i, patterns) for i in r.images]
    cloud, corr = scan_cloud(decs, unit.cameras, PROJ)
    assert len(cloud) > 20000 and cloud.n_cameras.max() == 4
    assert np.abs(cloud.points[:, 2]).max() < 1e-3              # on the plane z = 0 within 1 µm
    assert cloud.mean_residual < 1e-4                             # < 0.1 µm
    # the triangulated point is the projector ray's point: its projection is the cell center
    P = unit.projector
    q = P.project(cloud.points)
    assert np.abs(q - cloud.proj).max() < 0.01


def test_correspondences_need_two_cameras(unit, patterns, step_noisy):
    d = decode(step_noisy.images[0], patterns)
    with pytest.raises(DegenerateGeometryError, match="at least 2 cameras"):
        scan_cloud([d, d._replace() if hasattr(d, "_replace") else type(d)(
            **{**d.__dict__, "u": np.full_like(d.u, np.nan), "v": np.full_like(d.v, np.nan)})],
            unit.cameras[:2], PROJ)


# ------------------------------------------------------------------------------------------ refine-rig
def test_refine_rig_recovers_perturbed_extrinsics(unit, patterns, step_noisy):
    from sightline.calibrate.rig_refine import refine_rig

    decs = [decode(i, patterns) for i in step_noisy.images]
    corr = correspondences(decs, PROJ)
    rng = np.random.default_rng(0)
    bad = [c.with_pose(Pose.from_rvec(c.cam_from_world.rvec + (rng.normal(0, 3e-4, 3) if k else 0),
                                      c.cam_from_world.t + (rng.normal(0, 0.03, 3) if k else 0)))
           for k, c in enumerate(unit.cameras)]
    res = refine_rig(bad, corr.pixels, max_points=2000)
    truth = refine_rig(unit.cameras, corr.pixels, max_points=2000)
    assert res.before_mm["mean"] > 2 * res.after_mm["mean"]
    assert res.after_mm["mean"] < 1.05 * truth.before_mm["mean"]  # as good as the true extrinsics
    assert res.engine.converged and "cam0 extrinsics fixed" in res.gauge and "fixed (baseline" in res.gauge
    with pytest.raises(DegenerateGeometryError, match="at least 100 correspondences"):
        refine_rig(bad, corr.pixels[:50])


# ------------------------------------------------------------------------------------------ projector
def test_projector_calibration_recovers_the_projector(unit, patterns, step_exact):
    from sightline.calibrate.projector import calibrate_projector, decompose_projection, dlt

    decs = [decode(i, patterns) for i in step_exact.images]
    cloud, corr = scan_cloud(decs, unit.cameras, PROJ, max_residual=0.01)
    pc = calibrate_projector(cloud.points, cloud.proj, PROJ)
    assert pc.rms < 0.01
    P = unit.projector
    q = pc.projector.project(cloud.points)
    q_true = P.project(cloud.points)
    assert np.abs(q - q_true).max() < 0.05
    # DLT + RQ on exact pinhole data give the camera back
    from sightline.models import CameraModel

    m = CameraModel.create("pinhole", PROJ, fx=1000, fy=990, cx=250, cy=150, skew=2.0)
    X = np.random.default_rng(1).uniform([-20, -20, -10], [20, 20, 10], (60, 3))
    uv = m.project(X, P.cam_from_world.rvec, P.cam_from_world.t)
    K, R, t = decompose_projection(dlt(X, uv), X)
    np.testing.assert_allclose(K, m.K, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(t, P.cam_from_world.t, rtol=1e-6, atol=1e-6)
    with pytest.raises(DegenerateGeometryError, match="coplanar"):
        dlt(X * [1, 1, 0], uv)
    with pytest.raises(DegenerateGeometryError, match="at least 6"):
        dlt(X[:5], uv[:5])
    # the projector ray joins the bundle
    c2 = triangulate(corr, unit.cameras, projector=pc.projector)
    assert c2.uses_projector and c2.distances.shape[1] == 5 and c2.mean_residual < 1e-3


# ------------------------------------------------------------------------------------------ CLI and PLY
def test_cli_scan_refine_calibrate(tmp_path):
    from sightline.cli import main

    out = tmp_path / "sf"
    assert main(["synth", "fringe", "--out", str(out), "--camera-size", "200x160", "--projector", "400x256",
                 "--scene", "step"]) == 0
    ply = tmp_path / "cloud.ply"
    assert main(["scan", str(out / "rig.json"), str(out / "capture"), "-o", str(ply), "--ascii"]) == 0
    lines = ply.read_text().splitlines()
    end = lines.index("end_header")
    assert "property double residual" in lines and "property int n_cameras" in lines
    data = np.loadtxt(lines[end + 1:])
    assert data.shape[1] == 6 and data[:, 4].min() >= 2 and np.median(data[:, 3]) < 0.01 and data[:, 5].min() > 0
    assert main(["refine-rig", str(out / "rig.json"), str(out / "capture"), "-o", str(tmp_path / "r.json")]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["schema"] == "sightline.rig/1"
    assert main(["calibrate-projector", str(out / "rig.json"), str(out / "capture"), "-o",
                 str(tmp_path / "p.json")]) == 0
    assert main(["scan", str(tmp_path / "p.json"), str(out / "capture"), "-o", str(tmp_path / "c2.ply"),
                 "--with-projector"]) == 0
    assert main(["patterns", "--projector", "64x40", "--phase-steps", "3", "--out", str(tmp_path / "pat")]) == 0
    assert (tmp_path / "pat" / "phase_y_02.png").exists() and (tmp_path / "pat" / "patterns.json").exists()


def test_cli_bad_capture_one_line_error(tmp_path, capsys):
    from sightline.cli import main

    out = tmp_path / "sf"
    main(["synth", "fringe", "--out", str(out), "--camera-size", "120x100", "--projector", "256x160",
          "--noise", "0"])
    (out / "capture" / "cam2" / "gray_x_01.png").unlink()
    capsys.readouterr()
    assert main(["scan", str(out / "rig.json"), str(out / "capture"), "-o", str(tmp_path / "c.ply")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "cam2/gray_x_01.png" in err[0]
    assert main(["patterns", "--projector", "12", "--out", str(tmp_path / "p")]) == 2


# ------------------------------------------------------------------------------------------ fast kernels
@pytest.mark.parametrize("steps, period", [(3, 16.0), (4, 16.0), (6, 20.0)])
def test_opencv_decode_matches_numpy_path(unit, steps, period):
    """The OpenCV kernel (uint8 frames) against the numpy path, which is exact on noise-free renders."""
    import sightline.detect.fringe as fr

    ps = PatternSet(*PROJ, steps=steps, period=period, gamma_levels=0)
    r = sf.render_fringe(unit, sf.sphere_scene(8.0), ps, noise=1.0, blur=0.8, seed=1, cameras=[0, 1])
    need = [n for n in ps.frame_names if n.startswith(("phase_", "gray_"))]
    for img, tr in zip(r.images, r.truth):
        fast = decode(img, ps)
        H, W = img[need[0]].shape
        ref = fr._decode_numpy(img, ps, need, H, W, 255.0, 0.03, 0.1, 1.0)     # decode's defaults
        assert np.array_equal(fast.mask, ref.mask) and fast.reasons == ref.reasons
        assert fast.mask.sum() > 0.9 * tr.lit.sum()
        m = fast.mask
        assert np.abs(fast.u[m] - ref.u[m]).max() < 1e-3 and np.abs(fast.v[m] - ref.v[m]).max() < 1e-3
        assert np.isnan(fast.u[~m]).all() and np.isnan(fast.v[~m]).all()
        np.testing.assert_allclose(fast.sigma_px[m], ref.sigma_px[m], rtol=1e-5)


def test_opencv_phase_matches_arctan2():
    from sightline.detect.fringe import phase_cv

    rng = np.random.default_rng(5)
    S = rng.normal(0, 50, (200, 100)).astype(np.float32)
    C = rng.normal(0, 50, (200, 100)).astype(np.float32)
    S[0, :4], C[0, :4] = [0, 0, 1, -1], [1, -1, 0, 0]
    ref = np.arctan2(S.astype(float), C.astype(float))
    err = np.abs(np.angle(np.exp(1j * (phase_cv(S, C) - ref))))
    assert err.max() < 1e-6


def test_opencv_correspondences_match_numpy_path(unit, patterns, step_noisy):
    from fringe_reference import correspondences_reference, triangulate_reference

    decs = [decode(img, patterns) for img in step_noisy.images]
    fast = correspondences(decs, PROJ)
    ref = correspondences_reference(decs, PROJ)
    assert np.array_equal(fast.cells, ref.cells) and np.array_equal(fast.counts, ref.counts)
    assert np.array_equal(np.isnan(fast.pixels), np.isnan(ref.pixels))
    assert np.nanmax(np.abs(fast.pixels - ref.pixels)) < 1e-5
    a = triangulate(fast, unit.cameras)
    b = triangulate_reference(fast, unit.cameras)
    assert len(a) == len(b) and np.array_equal(a.n_cameras, b.n_cameras)
    assert np.abs(a.points - b.points).max() < 1e-5                      # 10 nm
    assert np.nanmax(np.abs(a.distances - b.distances)) < 1e-5                # 10 nm
    np.testing.assert_allclose(a.residual, b.residual, atol=1e-5)


def _warped_maps(rng, H=61, W=83, holes_v=True):
    """A smooth, slightly non-affine (u, v) projector map of an H × W camera with NaN holes (not the same
    holes in u and v when ``holes_v``), a few steep spots and one inf."""
    y, x = np.mgrid[0:H, 0:W].astype(float)
    u = 3.0 + 0.61 * x + 0.11 * y + 0.001 * x * y + rng.normal(0, 0.02, (H, W))   # ~3 pixels a projector px
    v = 2.0 - 0.08 * x + 0.57 * y + 0.0015 * x * x + rng.normal(0, 0.02, (H, W))
    holes = rng.random((H, W)) < 0.08
    holes[20:26, 30:41] = True                                             # a shadow
    u[holes] = np.nan
    v[holes | (holes_v & (rng.random((H, W)) < 0.02))] = np.nan
    u[5, 7] += 40.0                                                        # a glitch: steep gradient
    v[33, 60] = np.inf
    return u.astype(np.float32), v.astype(np.float32)


@pytest.mark.parametrize("kw", [{}, {"cell": 2.0}, {"min_pixels": 2}, {"cell": 0.75, "max_gradient": 2.0},
                                {"min_cameras": 3}])
def test_correspondences_kernel_matches_numpy_and_ignores_block_size(kw, monkeypatch):
    """The row-block kernel (gradients per block, np.add.at sums) against the numpy reference, on maps with
    holes (different in u and v), a glitch and an inf; and bit for bit the same whatever the block size
    (blocks of 1, 7 and all rows: the y gradient reads across block edges, the sums run in pixel order)."""
    import sightline.measure.correspondences as C
    from fringe_reference import correspondences_reference

    rng = np.random.default_rng(11)
    maps = [_warped_maps(rng, holes_v=k != 1) for k in range(3)]
    proj = (70, 60)
    with np.errstate(invalid="ignore"):                                   # the inf: inf − inf in the reference
        ref = correspondences_reference(maps, proj, **kw)
    outs = []
    for block in (C.CELL_BLOCK_PIXELS, 83, 7 * 83 + 5, 1 << 20):
        monkeypatch.setattr(C, "CELL_BLOCK_PIXELS", block)
        outs.append(correspondences(maps, proj, **kw))
    got = outs[0]
    assert len(got) > 300 and got.counts.max() >= 2
    assert np.array_equal(got.cells, ref.cells) and np.array_equal(got.counts, ref.counts)
    assert np.array_equal(got.proj, ref.proj)
    assert np.array_equal(np.isnan(got.pixels), np.isnan(ref.pixels))
    assert np.nanmax(np.abs(got.pixels - ref.pixels)) < 1e-4
    for o in outs[1:]:
        for f in ("cells", "proj", "pixels", "counts"):
            assert np.array_equal(getattr(o, f), getattr(got, f), equal_nan=True), f


def test_camera_by_camera_render_on_one_noise_stream_is_the_whole_render():
    """reproduce fringe renders and decodes a scan one camera at a time on one Generator (memory): the
    frames are exactly those of one render of all cameras."""
    from sightline.synth import fringe as sf
    from sightline.targets.fringe_patterns import PatternSet as PS

    unit = sf.demo_unit((48, 40), (64, 48))
    ps = PS(64, 48, 4, 8.0)
    scene = sf.step_scene(5.0)
    whole = sf.render_fringe(unit, scene, ps, noise=1.0, blur=0.8, seed=7)
    rng = np.random.default_rng(7)
    for ci in range(len(unit.cameras)):
        one = sf.render_fringe(unit, scene, ps, noise=1.0, blur=0.8, seed=rng, cameras=[ci])
        assert one.images[0].keys() == whole.images[ci].keys()
        for name, img in one.images[0].items():
            np.testing.assert_array_equal(img, whole.images[ci][name])
