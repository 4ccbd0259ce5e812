"""Per-feature weights in observations: read and written, used by the engine and in the covariance."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sightline.calibrate import calibrate_camera
from sightline.errors import FileFormatError
from sightline.io import read_observations, write_observations
from sightline.observations import Observations, View
from sightline.synth import default_camera, default_target, synthetic_observations
from sightline.synth.views import random_views


@pytest.fixture(scope="module")
def data():
    cam, target = default_camera(), default_target()
    obs, _ = synthetic_observations(cam, target, random_views(cam, target, 12, seed=5), noise=0.1, seed=5)
    return cam, obs


def _corrupt(obs, seed=0, frac=0.2, shift=3.0):
    """Push a random subset of points (per view) ``shift`` px away from the image center: a biased detector."""
    rng = np.random.default_rng(seed)
    center = (np.asarray(obs.image_size, float) - 1) / 2
    views, masks = [], []
    for v in obs.views:
        bad = rng.random(len(v)) < frac
        px = v.pixels.copy()
        d = px[bad] - center
        px[bad] += shift * d / np.linalg.norm(d, axis=1, keepdims=True)
        views.append(View(v.name, v.ids, px))
        masks.append(bad)
    return Observations(obs.target, obs.image_size, tuple(views)), masks


def _weighted(obs, masks, w_bad):
    return Observations(obs.target, obs.image_size,
                        tuple(View(v.name, v.ids, v.pixels, np.where(m, w_bad, 1.0)) for v, m in zip(obs.views, masks)))


def test_weights_file_round_trip_and_validation(tmp_path, data):
    _, obs = data
    w = [np.linspace(0.5, 2.0, len(v)) for v in obs.views]
    wobs = Observations(obs.target, obs.image_size, tuple(View(v.name, v.ids, v.pixels, x) for v, x in zip(obs.views, w)))
    back = read_observations(write_observations(tmp_path / "o.json", wobs))
    for a, b in zip(back.views, wobs.views):
        np.testing.assert_array_equal(a.weights, b.weights)
    assert read_observations(write_observations(tmp_path / "p.json", obs)).views[0].weights is None
    assert "weights" not in json.loads((tmp_path / "p.json").read_text())["views"][0]
    doc = json.loads((tmp_path / "o.json").read_text())
    for bad, msg in (([1.0], "weights for"), ([0.0] * len(obs.views[0]), "> 0"), (["x"] * len(obs.views[0]), "numbers")):
        doc["views"][0]["weights"] = bad
        (tmp_path / "bad.json").write_text(json.dumps(doc))
        with pytest.raises(FileFormatError, match=msg):
            read_observations(tmp_path / "bad.json")


def test_down_weighting_a_corrupted_subset_restores_the_estimate(data):
    cam, obs = data
    clean = calibrate_camera(obs, "opencv5")
    bad_obs, masks = _corrupt(obs)
    biased = calibrate_camera(bad_obs, "opencv5")
    fixed = calibrate_camera(_weighted(bad_obs, masks, 1e-8), "opencv5")
    for name in ("fx", "fy", "cx", "cy", "k1"):
        truth = cam.get(name)
        z_biased = abs(biased.model.get(name) - truth) / fixed.std[name]     # in units of the good fit's std
        z_fixed = abs(fixed.model.get(name) - truth) / fixed.std[name]
        print(f"{name}: unweighted {z_biased:.1f} sigma off, down-weighted {z_fixed:.2f} sigma")
        assert z_fixed < 3
    assert max(abs(biased.model.get(n) - cam.get(n)) / fixed.std[n] for n in ("fx", "fy", "k1")) > 10
    # down-weighting to 1e-8 is removing the points
    kept = Observations(obs.target, obs.image_size,
                        tuple(View(v.name, v.ids[~m], v.pixels[~m]) for v, m in zip(bad_obs.views, masks)))
    removed = calibrate_camera(kept, "opencv5")
    for n in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"):
        assert abs(fixed.model.get(n) - removed.model.get(n)) < 1e-3 * removed.std[n]   # to the solver's tolerance
        # σ̂² = Σ w r² / (m − n_free) still counts the down-weighted rows in m (weights are relative
        # 1/σ², the textbook weighted estimate): the std differ by exactly that degrees-of-freedom factor
        n_free = 9 + 6 * len(obs.views)
        m_all, m_kept = 2 * sum(map(len, obs.views)), 2 * sum(map(len, kept.views))
        dof = np.sqrt((m_kept - n_free) / (m_all - n_free))
        assert fixed.std[n] == pytest.approx(removed.std[n] * dof, rel=1e-3)
    assert fixed.rms > clean.rms                         # rms in pixels over every point, the shifted ones too


def test_uniform_weights_change_nothing_and_weights_enter_the_covariance(data):
    cam, obs = data
    ref = calibrate_camera(obs, "opencv5")
    w = Observations(obs.target, obs.image_size, tuple(View(v.name, v.ids, v.pixels, np.full(len(v), 4.0))
                                                       for v in obs.views))
    same = calibrate_camera(w, "opencv5")
    np.testing.assert_allclose(same.model.params, ref.model.params, rtol=0, atol=1e-9 * np.abs(ref.model.params).max())
    np.testing.assert_allclose(same.covariance, ref.covariance, rtol=1e-6)     # σ̂² (JᵀWJ)⁻¹ is scale-free
    assert same.rms == pytest.approx(ref.rms, rel=1e-9)
    # heteroscedastic noise: weights 1/σ² give the textbook covariance (weights relative, σ̂ absorbs scale)
    rng = np.random.default_rng(9)
    sig = [rng.choice([0.05, 0.5], len(v)) for v in obs.views]
    exact = synthetic_observations(cam, obs.target, list(ref.poses), noise=0.0)[0]
    noisy = Observations(obs.target, obs.image_size,
                         tuple(View(v.name, v.ids, v.pixels + rng.normal(0, 1, v.pixels.shape) * s[:, None],
                                    1.0 / s**2) for v, s in zip(exact.views, sig)))
    unweighted = Observations(obs.target, obs.image_size, tuple(View(v.name, v.ids, v.pixels) for v in noisy.views))
    a, b = calibrate_camera(noisy, "opencv5"), calibrate_camera(unweighted, "opencv5")
    assert a.sigma == pytest.approx(1.0, rel=0.1)        # weighted residuals are unit-variance
    assert all(a.std[n] < b.std[n] for n in ("fx", "fy", "cx", "cy"))
