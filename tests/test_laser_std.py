"""The laser sensor's std is honest (issue 14): per-view covariance of the camera and the light plane."""

import numpy as np
import pytest

from sightline.calibrate.light_plane import (calibrate_sensor, fit_plane, plane_cluster_covariance,
                                             view_cluster_covariance)
from sightline.calibrate.vanishing import calibrate_vanishing
from sightline.errors import TooFewViewsError
from sightline.experiments import liu_std
from sightline.observations import View
from sightline.synth import random_views, synthetic_observations
from test_laser_fixtures import CAM, NORMAL, OFFSET, TARGET, stripe_data, target_data

KEYS = ("fx", "fy", "cx", "cy")


def _monte_carlo(shared_px, trials=30):
    """RMS z (engine std, per-view std) of fx, fy, cx, cy over trials with a per-view shared error.

    Every view's features get a random affine error ``[1, x, y] A_v`` (``A_v`` ~ N(0, shared_px)), the
    same for all features of the view (a pose-dependent systematic detection error), plus 0.01 px noise.
    """
    poses = random_views(CAM, TARGET, 12, 3, tilt_range_deg=(30, 50), fill=(0.55, 0.7))
    obs, _ = synthetic_observations(CAM, TARGET, poses)
    rng = np.random.default_rng(1)
    t = CAM.as_dict()
    zi, zj = [], []
    c = np.array([CAM.get("cx"), CAM.get("cy")])
    for _ in range(trials):
        views = []
        for v in obs.views:
            x = np.c_[np.ones(len(v.pixels)), (v.pixels - c) / 300.0]
            views.append(View(v.name, v.ids, v.pixels + x @ rng.normal(0, shared_px, (3, 2))
                              + rng.normal(0, 0.01, v.pixels.shape)))
        cal = calibrate_vanishing(views, TARGET, CAM.image_size)
        free = [k for k in cal.model.param_names if cal.std.get(k, 0) > 0]
        used = [v for v in views if v.name in cal.view_names]
        C = view_cluster_covariance(cal.model, used, cal.poses, TARGET, free)
        e = np.array([cal.model.get(k) - t[k] for k in KEYS])
        zi.append(e / np.array([cal.std[k] for k in KEYS]))
        zj.append(e / np.sqrt(np.diag(C))[[free.index(k) for k in KEYS]])
    return float(np.sqrt(np.mean(np.square(zi)))), float(np.sqrt(np.mean(np.square(zj))))


def test_per_view_std_is_honest_where_the_engine_std_is_not():
    """Errors shared within a view: the engine's std is far too small, the per-view one is not."""
    iid, per_view = _monte_carlo(0.15)
    assert iid > 1.6, iid                    # measured 2.3
    assert 0.75 < per_view < 1.35, per_view  # measured 1.08


def test_per_view_std_matches_the_engine_for_independent_errors():
    iid, per_view = _monte_carlo(0.0, trials=15)
    assert 0.7 < iid < 1.4 and 0.7 < per_view < 1.4, (iid, per_view)


def test_view_cluster_covariance_iid_kind_is_the_engines():
    _, _, tviews = target_data()
    cal = calibrate_vanishing(tviews, TARGET, CAM.image_size)
    free = [k for k in cal.model.param_names if cal.std.get(k, 0) > 0]
    used = [v for v in tviews if v.name in cal.view_names]
    C = view_cluster_covariance(cal.model, used, cal.poses, TARGET, free, kind="iid")
    assert np.allclose(np.sqrt(np.diag(C)), [cal.std[k] for k in free], rtol=1e-3)
    with pytest.raises(TooFewViewsError):
        view_cluster_covariance(cal.model, used[:4], cal.poses[:4], TARGET, free)


def test_sensor_std_is_the_per_view_one_and_the_plane_carries_the_camera():
    _, _, tviews = target_data()
    _, _, sviews = stripe_data()
    for cam_m, plane_m in (("vanishing", "vanishing"), ("zhang", "fit")):
        sc = calibrate_sensor(tviews, sviews, TARGET, CAM.image_size, camera=cam_m, plane=plane_m)
        assert set(sc.camera_std) == set(sc.camera_std_iid)
        assert any(abs(sc.camera_std[k] - sc.camera_std_iid[k]) > 1e-6 for k in KEYS)
        assert sc.camera_covariance.shape == (len(sc.camera_covariance_names),) * 2
        pl = sc.light.plane
        C = pl.covariance
        assert C.shape == (4, 4) and np.allclose(C, C.T)
        assert np.linalg.matrix_rank(C, tol=1e-9 * np.abs(C).max()) == 3     # unit normal: nothing along n
        assert abs(pl.normal @ C[:3, :3] @ pl.normal) < 1e-6 * np.trace(C[:3, :3])
        assert np.isclose(pl.offset_std, np.sqrt(C[3, 3]))
        assert np.isclose(pl.normal_std_deg, np.degrees(np.sqrt(np.trace(C[:3, :3]))))
        d = pl.to_dict()
        assert len(d["covariance"]) == 4 and {"normal_std", "normal_std_deg", "offset_std"} <= set(d)
        assert type(pl).from_dict(d).offset_std == pl.offset_std


def test_plane_cluster_covariance_sees_a_shared_pose_error():
    """Points of each view share a tilt of their view: the per-view std covers the spread, the pointwise one not."""
    rng = np.random.default_rng(2)
    u = np.cross(NORMAL, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(NORMAL, u)
    errs, sd_iid, sd_cl = [], [], []
    for _ in range(40):
        views = []
        for _ in range(8):
            a, b = rng.uniform(-60, 60, (2, 200))
            X = -OFFSET * NORMAL + a[:, None] * u + b[:, None] * w
            X += (rng.normal(0, 0.05) + rng.normal(0, 1e-3) * a + rng.normal(0, 0.01, 200))[:, None] * NORMAL
            views.append(X)
        n, d, _, _, dstd, _ = fit_plane(np.concatenate(views))
        C = plane_cluster_covariance(views, n, d)
        errs.append(d - OFFSET)
        sd_iid.append(dstd)
        sd_cl.append(np.sqrt(C[3, 3]))
    z_iid = np.sqrt(np.mean(np.square(np.array(errs) / sd_iid)))
    z_cl = np.sqrt(np.mean(np.square(np.array(errs) / sd_cl)))
    assert z_iid > 3 and 0.7 < z_cl < 1.4, (z_iid, z_cl)
    with pytest.raises(TooFewViewsError):
        plane_cluster_covariance(views[:3], n, d)


def test_std_check_summary():
    z = {"camera": dict.fromkeys(KEYS, 1.0), "camera_iid": dict.fromkeys(KEYS, 1.5),
         "plane": {"normal_1": -1.0, "normal_2": 1.0, "offset": 1.0}}
    s = liu_std.summarize([{r: z for r in liu_std.ROUTES}] * 2)
    assert s["honest"] and s["seeds"] == 2
    assert s["vanishing"]["camera_iid"]["rms_z"] == pytest.approx(1.5)
    z2 = dict(z, plane={"normal_1": 2.0, "normal_2": 2.0, "offset": 2.0})
    assert not liu_std.summarize([{r: z2 for r in liu_std.ROUTES}])["honest"]


def test_std_check_simulation_renders_and_detects():
    """The std check's own simulation end to end at its smallest (the path `reproduce liu` runs)."""
    labels = []
    tv, sv = liu_std.simulate(0, 2, labels.append)
    assert [v.name for v in tv] == ["target_00", "target_01"] and len(sv) == 2
    assert labels[0] == "seed 0: target image 1/2" and labels[-1] == "seed 0: stripe image 2/2"
    assert all(len(v.ids) > 0 and np.isfinite(v.pixels).all() for v in tv)
