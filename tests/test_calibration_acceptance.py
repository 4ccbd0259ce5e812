"""Issue 2 acceptance: synthetic images (honest standard deviations) and the real images (Bouguet)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.detect import detect_images
from sightline.synth import default_camera, default_target, random_views
from sightline.synth.fringe_rig import render_views
from sightline.targets import Checkerboard

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
N_SEEDS = 20
VIEWS = 8


def _detected_seed(seed, n_views):
    """One synthetic image set as ``render_dataset(…, seed=seed, noise=0.5, blur=0.7, supersample=3)`` makes it (its
    poses, its per-view noise seeds), each view ray-traced inside the board's bounding box only (``render_views``
    with ``crop=True``: the same rendering, background plus noise elsewhere; 2.4 times faster), written as PNG
    and detected with ``detect_images``: the observations."""
    import tempfile

    import cv2

    truth, target = default_camera(), default_target()
    poses = random_views(truth, target, n_views, np.random.default_rng([seed, 0]))
    noise_seeds = np.random.SeedSequence([seed, 1]).spawn(len(poses))
    with tempfile.TemporaryDirectory() as tmp:
        for i, pose in enumerate(poses):
            img = render_views(truth, [pose], target, noise=0.5, blur=0.7, supersample=3,
                               seed=np.random.default_rng(noise_seeds[i]), crop=True)[0]
            assert cv2.imwrite(str(Path(tmp) / f"view_{i:03d}.png"), img)
        return detect_images(sorted(Path(tmp).glob("view_*.png")), target)


@pytest.fixture(scope="module")
def synthetic_runs(render_cache):
    """Render N_SEEDS image sets (noise 0.5 grey levels, blur 0.7 px), detect, calibrate."""
    truth = default_camera()
    runs = []
    for seed in range(N_SEEDS):
        obs = render_cache(f"acceptance-seed{seed}", _detected_seed, seed=100 + seed, n_views=VIEWS)
        runs.append(calibrate_camera(obs, "opencv5", fix=("k3",)))
    return truth, runs


@pytest.mark.slow
def test_standard_deviations_are_honest(synthetic_runs):
    truth, runs = synthetic_runs
    z = np.array([[(r.model.get(p) - truth.get(p)) / r.std[p] for p in ("fx", "fy", "cx", "cy")] for r in runs])
    within3 = np.mean(np.abs(z) < 3)
    assert within3 >= 0.95, f"only {within3:.0%} of (seed, parameter) within 3 std; z = {np.round(z, 2)}"
    assert np.all(np.abs(z) < 5), f"z = {np.round(z, 2)}"
    # and not absurdly pessimistic either: the spread of z is of order one
    assert 0.3 < np.sqrt(np.mean(z**2)) < 2.0


@pytest.mark.slow
def test_synthetic_rms_matches_the_noise(synthetic_runs):
    _, runs = synthetic_runs
    for r in runs:
        assert len(r.view_names) == VIEWS
        assert r.rms < 0.2  # corner noise from 0.5 grey-level image noise is a few hundredths of a pixel


def _reference():
    return json.loads((DATA / "REFERENCE.json").read_text())["references"][0]


@pytest.mark.skipif(not DATA.exists(), reason="shared data folder ../shared/data is absent")
@pytest.mark.parametrize("side", ["left", "right"])
def test_real_images_match_bouguet(side):
    obs = detect_images(sorted(DATA.glob(f"{side}*.jpg")), Checkerboard(9, 6, 30.0))
    assert len(obs.views) == 13 and not obs.rejected
    cal = calibrate_camera(obs, "opencv5", fix=("k3",))
    ref = _reference()[f"mono_{side}"]
    published = dict(zip(("fx", "fy", "cx", "cy"), ref["fc"] + ref["cc"]))
    for p, v in published.items():
        assert abs(cal.model.get(p) - v) < 3 * cal.std[p], (p, cal.model.get(p), v, cal.std[p])
    assert cal.rms <= 0.25
    # distortion agrees with Bouguet's within his (3-sigma) uncertainty too
    for i, p in enumerate(("k1", "k2")):
        assert abs(cal.model.get(p) - ref["kc"][i]) < max(ref["kc_err"][i], 3 * cal.std[p])
