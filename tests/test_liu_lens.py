"""Liu with a real lens (issue 14): the lens, the summary over seeds (the simulation itself is in docs/laser.md)."""

import numpy as np

from sightline.experiments import liu, liu_lens


def test_lens_camera_distorts_like_a_real_lens():
    cam = liu_lens.lens_camera()
    assert cam.name == "opencv5" and tuple(cam.image_size) == liu.CAMERA["image_size"]
    assert 5.0 < liu_lens.corner_distortion_px() < 30.0


def test_summary_gap_and_its_standard_error():
    rng = np.random.default_rng(0)
    trials = []
    for _ in range(10):
        t = {k: {"mean_relative_error_pct": 0.02 + 0.01 * rng.standard_normal()} for k in liu_lens.LENS_METHODS}
        t["vanishing"]["mean_relative_error_pct"] += 0.1
        trials.append(t)
    s = liu_lens.summarize(trials)
    g = s["gap_pct"]["vanishing-standard"]
    assert s["seeds"] == 10 and len(g["per_seed"]) == 10
    assert abs(g["mean"] - 0.1) < 4 * g["sem"] + 1e-9 and g["sem"] > 0
    d = np.array(g["per_seed"])
    assert np.isclose(g["sem"], d.std(ddof=1) / np.sqrt(10))


def test_liu_result_keeps_its_keys_and_adds_the_lens():
    m = liu.LiuMethodResult("zhang", "fit", 0.01, (), {}, {}, {}, {}, 0.0, 0.0, ())
    t = {k: m for k in liu.METHODS}
    r = liu.LiuResult({"choices": {}}, (t,))
    assert "lens" not in r.to_dict()
    d = liu.LiuResult({"choices": {}}, (t,), {"routes": {}}).to_dict()
    assert d["lens"] == {"routes": {}} and set(liu.METHODS) <= set(d) and d["standard"]["model"] == "pinhole"
