"""The realistic fringe renderer and the error-budget experiment (issue 14), on tiny units."""

import numpy as np
import pytest

from sightline.detect.fringe import PatternSet, decode
from sightline.errors import SightlineError
from sightline.synth import fringe as sf
from sightline.synth import fringe_realism as fr


@pytest.fixture(scope="module")
def small():
    return sf.demo_unit((120, 96), (480, 320)), PatternSet(480, 320, 4, 16.0), sf.step_scene(5.0)


def test_no_source_is_the_ideal_renderer(small):
    unit, ps, scene = small
    a = sf.render_fringe(unit, scene, ps, noise=0, blur=0.8, dtype=np.float32, cameras=[0])
    b = fr.render_realistic(unit, scene, ps, fr.ErrorSources(noise_grey=0), dtype=np.float32, cameras=[0])
    assert max(np.abs(a.images[0][n] - b.images[0][n]).max() for n in ps.frame_names) < 1e-3


def test_sources_change_the_phase_as_physics_says(small):
    unit, ps, scene = small
    base = fr.ErrorSources(noise_grey=0)

    def err(src):
        r = fr.render_realistic(unit, scene, ps, src, dtype=np.float32, cameras=[0])
        d = decode(r.images[0], ps)
        ok = d.mask & np.isfinite(r.truth[0].u)
        return np.sqrt(np.mean((d.u - r.truth[0].u)[ok] ** 2))

    e0 = err(base)
    assert err(fr.one_source("projector_gamma", base)) > 1.2 * e0       # γ: a periodic phase error
    assert abs(err(fr.one_source("vignetting", base)) - e0) < 0.02 * e0  # a gain: the phase ignores it
    with pytest.raises(SightlineError):
        fr.one_source("thermal")
    with pytest.raises(SightlineError):
        fr.ErrorSources(scatter_um=-1)


def test_tiny_error_budget_experiment(capsys):
    from sightline.cli import main
    from sightline.experiments import fringe_realistic as F
    from sightline.synth.fringe_rig import Optics

    r = F.reproduce(optics=Optics(image_size=(200, 150), pixel_pitch_mm=0.0256), budget=False, compensation=False)
    d = r.to_dict()
    assert {"before", "after"} <= set(d["residual_um"]) and {"none", "all"} <= set(d["error_budget_um"])
    b = d["error_budget_um"]
    assert b["all"]["before"] > b["none"]["before"] > 0 and b["all"]["excess_before"] > 0
    up = d["sensitivity_um"]
    assert up["lens_residual_upper"]["before"] > b["none"]["before"]
    assert d["setup"]["sources"]["lens_residual_px"] == fr.LENS_RESIDUAL_PX
    assert "realistic fringe unit" in F.format_table(r)
    assert main(["reproduce", "echigo", "--realistic"]) == 2


def test_lens_residual_field_is_smooth_sized_and_beyond_the_model(small):
    unit, _, _ = small
    model = unit.cameras[0].model
    f = fr.lens_residual_field(model, 0.04, (0, 0))
    assert f.rms() == pytest.approx(0.04, rel=1e-9)
    G = fr._image_grid(model.image_size, 40)
    d = f(G)
    # what a calibration could absorb (every model parameter, a rotation, a translation) is not in it
    A = fr.absorbable_basis(model, G)
    a, *_ = np.linalg.lstsq(A, d.reshape(-1), rcond=1e-10)
    left = np.sqrt(np.mean(np.sum((d.reshape(-1) - A @ a).reshape(-1, 2) ** 2, -1)))
    assert left > 0.9 * np.sqrt(np.mean(np.sum(d ** 2, -1)))
    # p + δ(p) and its inverse; one field per camera, the same for the same seed
    assert np.abs(f.source(f.apply(G)) - G).max() < 1e-8
    g = fr.lens_residual_field(model, 0.04, (0, 1))
    assert np.abs(f(G) - g(G)).max() > 0.01
    fr._kept_field.cache_clear()                     # drawn again, not the kept object
    assert np.array_equal(fr.lens_residual_field(model, 0.04, (0, 0)).coef, f.coef)
    assert fr.camera_lens_field(fr.IDEAL, model, 0) is None
    assert fr.lens_residual_field(model, 0.0).rms() == 0.0
    with pytest.raises(SightlineError):
        fr.lens_residual_field(model, -0.1)


def test_render_through_the_lens_field_moves_what_each_pixel_sees(small):
    unit, ps, scene = small
    cam = unit.cameras[0]
    src = fr.ErrorSources(noise_grey=0, lens_residual_px=1.5)
    r = fr.render_realistic(unit, scene, ps, src, dtype=np.float32, cameras=[0], frames=["white"])
    t = r.truth[0]
    H, W = t.hit.shape
    pix = np.stack(np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float)), -1)
    field = fr.camera_lens_field(src, cam.model, 0)
    q = field.source(pix)                           # inside the image (the renderer clips the rest)
    ok = t.hit & (q[..., 0] >= 0) & (q[..., 1] >= 0) & (q[..., 0] <= W - 1) & (q[..., 1] <= H - 1)
    assert ok.mean() > 0.5
    p = cam.project(t.points[ok])                   # where the calibrated model puts the seen point
    assert np.abs(p - q[ok]).max() < 1e-4           # the real pixel is p + δ(p)
    assert np.abs(p - pix[ok]).max() > 0.5          # and not the model's own pixel


def test_shot_noise_follows_the_full_well(small):
    unit, ps, scene = small
    src = fr.ErrorSources(noise_grey=0, full_well_e=10000.0)
    clean = fr.render_realistic(unit, scene, ps, fr.ErrorSources(noise_grey=0), dtype=np.float32, cameras=[0],
                                frames=["white"]).images[0]["white"]
    a, b = (fr.render_realistic(unit, scene, ps, src, dtype=np.float32, cameras=[0], frames=["white"],
                                seed=s).images[0]["white"] for s in (1, 2))
    ok = (clean > 20) & (clean < 250)
    ratio = np.mean((a - b)[ok] ** 2) / 2 / np.mean(clean[ok] * 255.0 / 10000.0)
    assert ratio == pytest.approx(1.0, abs=0.05)
    assert fr.one_source("sensor_noise").noise_grey == pytest.approx(fr.READ_NOISE_GREY)


def test_systematic_residual_rms_finds_a_field_under_noise():
    from sightline.experiments.fringe_realistic import systematic_residual_rms

    rng = np.random.default_rng(3)
    model = sf.demo_unit((640, 480), (480, 320)).cameras[0].model
    f = fr.lens_residual_field(model.replace(image_size=(640, 480)), 0.05, 1)
    px = rng.uniform([0, 0], [639, 479], (1200, 2))
    vi = np.repeat(np.arange(20), 60)
    noisy = f(px) + rng.normal(0, 0.12, px.shape)      # per-corner noise 0.17 px vector rms, as a real set
    truth = np.sqrt(np.mean(np.sum(f(px) ** 2, 1)))
    assert systematic_residual_rms(noisy, px, vi, (640, 480)) == pytest.approx(truth, rel=0.25)
    assert systematic_residual_rms(rng.normal(0, 0.12, px.shape), px, vi, (640, 480)) < 0.02
    with pytest.raises(SightlineError):
        systematic_residual_rms(noisy, px, np.zeros(len(px)), (640, 480))


def test_the_lens_residual_magnitude_is_the_real_left_sets():
    """LENS_RESIDUAL_PX is what OpenCV's left chessboard set leaves beyond opencv5 (0.04 of its 0.16 px)."""
    import glob
    import pathlib

    from sightline.experiments.fringe_realistic import real_set_residual_field
    from sightline.targets import Checkerboard

    d = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
    paths = sorted(glob.glob(str(d / "left*.jpg")))
    if not paths:
        pytest.skip("shared/data/opencv-stereo-chessboard is absent")
    r = real_set_residual_field(paths, Checkerboard(9, 6, 30.0))
    assert r["rms_px"] == pytest.approx(fr.LENS_RESIDUAL_UPPER_PX, abs=0.005)
    assert r["systematic_px"] == pytest.approx(fr.LENS_RESIDUAL_PX, abs=0.005)
