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


def _fake_result(err):
    return liu.LiuMethodResult("zhang", "fit", err, (liu.SegmentMeasurement(100.0, 100.0 + err, err),),
                               dict.fromkeys(("fx", "fy", "cx", "cy"), 0.0), dict.fromkeys(("fx", "fy", "cx", "cy"), 0.0),
                               dict.fromkeys(("fx", "fy", "cx", "cy"), 0.1), {"normal_std_deg": 0.001}, 0.0, 0.0, ())


def test_reproduce_wires_the_lens_study_and_the_std_check(monkeypatch):
    """reproduce(): the lens study over lens_seeds seeds and the std check reach the JSON and the table."""
    from sightline.experiments import liu_std

    calls = {}

    def fake_trial(seed, progress, base, total, cam=None, methods=None, render=None):
        calls.setdefault("trial", []).append((seed, cam is not None))
        return {k: _fake_result(0.01 + seed * 1e-6) for k in (methods or liu.METHODS)}

    def fake_std(seeds, n_views, seed, progress, base, total):
        calls["std"] = (seeds, n_views, seed)
        z = {"camera": dict.fromkeys(("fx", "fy", "cx", "cy"), 1.0), "camera_iid": dict.fromkeys(("fx",), 1.3),
             "plane": {"normal_1": 1.0, "normal_2": -1.0, "offset": 1.0}}
        out = liu_std.summarize([{r: z for r in liu_std.ROUTES}] * seeds)
        out.update(n_views=n_views, first_seed=seed, per_seed=[])
        return out

    monkeypatch.setattr(liu, "_trial", fake_trial)
    monkeypatch.setattr(liu_lens, "_trial", fake_trial)
    monkeypatch.setattr(liu_std, "std_check", fake_std)
    r = liu.reproduce(trials=1, seed=3, lens_seeds=4, std_seeds=6)
    assert calls["trial"] == [(3, False), (3, True), (1003, True), (2003, True), (3003, True)]
    assert calls["std"] == (6, liu_std.N_VIEWS, 3)
    d = r.to_dict()
    st = d["lens"]["study"]
    assert st["seeds"] == 4 and set(st["routes"]) == set(liu.LENS_METHODS)
    assert set(d["lens"]["routes"]) == set(liu.LENS_METHODS)          # the seed's own trial, as before
    assert "vanishing-standard" in st["gap_pct"] and d["std_check"]["honest"]
    table = liu.format_table(r)
    assert "over 4 seeds" in table and "std check" in table and "-> honest" in table
    r1 = liu.reproduce(trials=1, seed=0, lens=False, std_seeds=0).to_dict()
    assert "lens" not in r1 and "std_check" not in r1


def test_cli_passes_the_lens_and_std_seeds(monkeypatch, capsys):
    from sightline.cli import main

    got = {}

    def fake(trials=1, seed=0, progress=None, lens=True, lens_seeds=10, std_seeds=6):
        got.update(lens_seeds=lens_seeds, std_seeds=std_seeds)
        return liu.LiuResult({"choices": {}}, ({k: _fake_result(0.01) for k in liu.METHODS},))

    monkeypatch.setattr(liu, "reproduce", fake)
    assert main(["reproduce", "liu", "--lens-seeds", "2", "--std-seeds", "0", "--json", "-"]) == 0
    assert got == {"lens_seeds": 2, "std_seeds": 0}
    capsys.readouterr()
    assert main(["reproduce", "echigo", "--lens-seeds", "2"]) == 2
    assert "apply to 'reproduce liu' only" in capsys.readouterr().err


def test_laser_renders_reuse_exact_rays():
    """The cached sub-sample rays give the same image as unprojecting every pixel (through a lens)."""
    from sightline.models import CameraModel
    from sightline.synth import laser

    cam = CameraModel.create("opencv5", (96, 72), fx=120.0, fy=121.0, cx=47.5, cy=36.0, **liu.LENS)
    n, d = liu._laser()
    face, _ = laser.gauge_bar(n, d, np.array([0.0, 0.0, 150.0]), 30.0, tilt_deg=10.0, mark_width=3.0)
    a = laser.render_scene_stripe(cam, [face], n, d, sheet_sigma=0.3, supersample=2, noise=1.0, seed=4)
    assert laser._RAYS[0] == cam and (0.0, 0.0) in laser._RAYS[1]
    offs = list(laser._RAYS[1])
    orig = laser._frame_rays
    try:
        laser._frame_rays = lambda m, dx, dy: m.unproject(np.stack(np.meshgrid(
            np.arange(m.image_size[0], dtype=float) + dx, np.arange(m.image_size[1], dtype=float) + dy), -1)
            .reshape(-1, 2))
        b = laser.render_scene_stripe(cam, [face], n, d, sheet_sigma=0.3, supersample=2, noise=1.0, seed=4)
    finally:
        laser._frame_rays = orig
    assert np.array_equal(a, b) and a.max() > a.min() and len(offs) >= 5
