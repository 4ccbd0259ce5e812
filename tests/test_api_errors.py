"""The public API raises only sightline's named errors for bad arguments (issue 15).

Two sweeps over what the packages export (``__all__`` of every ``sightline`` subpackage):

* every exported function and class, every required argument given the same bad value (None, a
  string, a complex number, an empty array, a NaN array of the wrong shape, -1, NaN, a complex
  array);
* a table of good calls to the main functions and methods, each argument in turn replaced by
  each bad value.

A call may succeed (a bad value that happens to be legal, such as -1 for an offset) or raise a
:class:`sightline.errors.SightlineError` -- a ``ValueError``; :class:`~sightline.errors.ArgumentError`
is also a ``TypeError``, :class:`~sightline.errors.OutputWriteError` an ``OSError`` -- and nothing
else: no IndexError, AttributeError, numpy broadcast error, cv2.error or ComplexWarning.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import warnings

import numpy as np
import pytest

import sightline
from sightline.errors import ArgumentError, SightlineError

BAD = {"None": None, "str": "abc", "complex": 1 + 2j, "empty": np.array([]), "nan-cube": np.full((2, 2, 2), np.nan),
       "neg": -1, "nan": float("nan"), "complex-array": np.ones((4, 3)) + 1j}


def _exported():
    out = []
    for info in pkgutil.iter_modules(sightline.__path__):
        if info.name in ("cli", "__main__"):
            continue
        mod = importlib.import_module(f"sightline.{info.name}")
        mods = [mod]
        if not hasattr(mod, "__all__") and hasattr(mod, "__path__"):
            # a package that exports nothing itself (measure, report): its public modules' __all__
            mods = [importlib.import_module(f"{mod.__name__}.{m.name}") for m in pkgutil.iter_modules(mod.__path__)
                    if not m.name.startswith("_")]
        seen = {id(o) for _, o in out}
        for m in mods:
            for name in getattr(m, "__all__", ()):
                obj = getattr(m, name)
                if callable(obj) and not (inspect.isclass(obj) and issubclass(obj, BaseException)) \
                        and id(obj) not in seen:
                    seen.add(id(obj))
                    out.append((f"{m.__name__}.{name}", obj))
    return out


EXPORTED = _exported()


def _required(obj):
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    return [p for p in sig.parameters.values()
            if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]


def _call(f, *a, **k):
    """Call; return the exception if it is not a named one (None otherwise)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", np.exceptions.ComplexWarning)
        warnings.filterwarnings("ignore", category=RuntimeWarning)
        try:
            f(*a, **k)
        except SightlineError:
            return None
        except Exception as exc:                # noqa: BLE001 -- what the test is looking for
            return exc
    return None


def test_the_sweep_covers_the_packages():
    names = {n for n, _ in EXPORTED}
    assert len(names) > 100
    for pkg in ("calibrate", "detect", "geometry", "io", "measure", "models", "report", "stage", "synth", "targets"):
        assert any(n.startswith(f"sightline.{pkg}.") for n in names), pkg
    assert issubclass(ArgumentError, TypeError) and issubclass(SightlineError, ValueError)


@pytest.mark.parametrize("name,obj", EXPORTED, ids=[n for n, _ in EXPORTED])
def test_every_export_with_bad_arguments(name, obj, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                 # a writer given the path "abc" writes it here
    req = _required(obj)
    if not req:
        pytest.skip("no required positional arguments")
    bad = {k: e for k, v in BAD.items() if (e := _call(obj, *[v] * len(req))) is not None}
    assert not bad, {k: f"{type(e).__name__}: {e}"[:120] for k, e in bad.items()}


# ---------------------------------------------------------------------------------------- one bad argument
def _good_calls():
    from sightline.calibrate import calibrate_camera, homography
    from sightline.geometry import (Pose, closest_point_to_rays, fit_line, intersect_lines, line_through,
                                    matrix_from_rotvec, ray_plane_intersection)
    from sightline.io import write_ply
    from sightline.models import CameraModel, PosedCamera
    from sightline.synth import default_camera, default_target, random_views, synthetic_observations
    from sightline.targets import Checkerboard, parse_target

    cam, target = default_camera(), default_target()
    views = random_views(cam, target, 4, seed=1)
    obs, _ = synthetic_observations(cam, target, views, noise=0.1, seed=1)
    pts = target.points()
    pose = views[0]
    uv = cam.project(pts, pose.rvec, pose.t)
    posed = PosedCamera(cam, pose, "c")
    measure = _measure_calls(cam)
    return measure + [
        ("CameraModel.create", lambda name, size, fx: CameraModel.create(name, size, fx=fx, fy=500.0),
         dict(name="opencv5", size=(640, 480), fx=500.0)),
        ("CameraModel.project", cam.project, dict(points=pts, rvec=pose.rvec, tvec=pose.t)),
        ("CameraModel.unproject", cam.unproject, dict(pixels=uv)),
        ("Pose.from_rvec", Pose.from_rvec, dict(rvec=pose.rvec, t=pose.t)),
        ("Pose.apply", pose.apply, dict(points=pts)),
        ("Pose.compose", pose.compose, dict(other=pose)),
        ("PosedCamera", PosedCamera, dict(model=cam, cam_from_world=pose, name="c")),
        ("PosedCamera.project", posed.project, dict(points_world=pts)),
        ("PosedCamera.rays", posed.rays, dict(pixels=uv)),
        ("Checkerboard", Checkerboard, dict(cols=9, rows=6, square=30.0)),
        ("parse_target", parse_target, dict(spec="checkerboard:9x6:30")),
        ("synthetic_observations", lambda model, target, poses, noise: synthetic_observations(
            model, target, poses, noise=noise, seed=1), dict(model=cam, target=target, poses=views, noise=0.1)),
        ("random_views", lambda model, target, n: random_views(model, target, n, seed=2),
         dict(model=cam, target=target, n=2)),
        ("calibrate_camera", lambda obs, loss_scale: calibrate_camera(obs, fix=("k3",), loss="cauchy",
                                                                      loss_scale=loss_scale),
         dict(obs=obs, loss_scale=1.0)),
        ("homography", homography, dict(src=pts[:, :2], dst=uv)),
        ("fit_line", fit_line, dict(points=uv[:9])),
        ("line_through", line_through, dict(p=uv[0], q=uv[5])),
        ("intersect_lines", intersect_lines, dict(l1=[1.0, 0, -3], l2=[0, 1.0, -4])),
        ("matrix_from_rotvec", matrix_from_rotvec, dict(rvec=pose.rvec)),
        ("ray_plane_intersection", ray_plane_intersection,
         dict(origins=np.zeros((2, 3)), directions=[[0, 0, 1.0], [0.1, 0, 1]], normal=[0, 0, 1.0], offset=-5.0)),
        ("closest_point_to_rays", closest_point_to_rays,
         dict(origins=[[0, 0, 0.0], [1, 0, 0]], directions=[[0, 0, 1.0], [-0.1, 0, 1]])),
        ("write_ply", lambda points: write_ply("/nonexistent-dir-sightline/x.ply", points), dict(points=pts)),
    ]


def _measure_calls(cam):
    """Good calls to the measure entries (a laser sensor, two posed cameras, their cloud, decoded maps)."""
    from sightline.geometry import Pose
    from sightline.measure import correspondences as co, laser, rectify, triangulate as tri
    from sightline.models import PosedCamera
    from sightline.models.laser import LaserSensor

    sensor = LaserSensor(cam, np.array([0, 0.6, 0.8]), -200.0)
    px = np.array([[300.0, 200], [320, 240]])
    X = sensor.points(px)
    cams = [PosedCamera(cam, Pose(np.eye(3), np.zeros(3)), "a"), PosedCamera(cam, Pose.from_rvec([0, 0.1, 0],
                                                                                                  [-50, 0, 0]), "b")]
    W = np.array([[0, 0, 500.0], [10, 5, 520], [-20, 8, 480]])
    pix = np.stack([c.project(W) for c in cams], 1)
    corr = co.Correspondences(np.arange(3), np.zeros((3, 2)), pix, np.ones((3, 2), np.int32), 1.0)
    cloud = tri.triangulate(corr, cams)
    u = np.tile(np.arange(8.0), (8, 1))
    return [
        ("laser.triangulate", laser.triangulate, dict(sensor=sensor, pixels=px)),
        ("laser.point_sigma", laser.point_sigma, dict(sensor=sensor, points=X, pixel_std=0.1)),
        ("laser.calibration_point_covariance", laser.calibration_point_covariance,
         dict(sensor=sensor, points=X, names=["plane.d"], covariance=[[1.0]])),
        ("rectify.optimal_pinhole", rectify.optimal_pinhole, dict(model=cam, alpha=0.5)),
        ("triangulate.triangulate", tri.triangulate, dict(corr=corr, cameras=cams)),
        ("triangulate.cloud_sigma", tri.cloud_sigma, dict(cloud=cloud, cameras=cams, pixel_std=0.1)),
        ("triangulate.calibration_point_covariance", tri.calibration_point_covariance,
         dict(cloud=cloud, devices=cams, names=["a.fx"], covariance=[[1.0]])),
        ("triangulate.fit_plane", tri.fit_plane, dict(points=W)),
        ("correspondences", co.correspondences, dict(maps=[(u, u.T), (u, u.T)], projector_size=(8, 8))),
        ("camera_rays", tri.camera_rays, dict(model=cam, pixels=px)),
    ]


GOOD = _good_calls()


@pytest.mark.parametrize("name,f,kwargs", GOOD, ids=[g[0] for g in GOOD])
def test_one_bad_argument_at_a_time(name, f, kwargs):
    if name != "write_ply":
        assert _call(f, **kwargs) is None                     # the good call is good
    problems = {}
    for arg in kwargs:
        for label, value in BAD.items():
            exc = _call(f, **{**kwargs, arg: value})
            if exc is not None:
                problems[f"{arg}={label}"] = f"{type(exc).__name__}: {exc}"[:100]
    assert not problems, problems


def test_named_errors_name_the_argument():
    from sightline.geometry import matrix_from_rotvec
    from sightline.models import CameraModel

    with pytest.raises(ArgumentError) as exc:
        CameraModel.create("opencv5", (640, 480), fx=None, fy=500)
    assert isinstance(exc.value, TypeError)
    with pytest.raises(SightlineError, match="rvec"):
        matrix_from_rotvec("abc")
    with pytest.raises(SightlineError, match="rvec must be"):
        matrix_from_rotvec(np.zeros(2))
