"""Tests of sightline.io: native camera/observation files, exports, PLY."""

from __future__ import annotations

import ast
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import sightline.io as sio
from sightline.errors import FileFormatError, ShapeError, SightlineError
from sightline.io import (
    EXPORT_FORMATS,
    CameraView,
    ExportError,
    colmap_camera_line,
    export_camera,
    import_opencv_yaml,
    read_camera,
    read_observations,
    read_ply,
    write_camera,
    write_observations,
    write_ply,
)
from sightline.models import MODELS, CameraModel
from sightline.observations import Observations, View
from sightline.targets import Checkerboard

SMALL = {"k1": -0.21, "k2": 0.043, "p1": 1.3e-4, "p2": -2.7e-4, "k3": -0.0071, "k4": 0.011, "k5": -3.1e-3,
         "k6": 7.0e-4}


def sample_model(name: str, skew: float = 0.0) -> CameraModel:
    """A model of every registered kind with a distinct non-trivial value for each parameter."""
    names = MODELS[name].param_names
    values = {"fx": 812.345678901, "fy": 809.87654321, "cx": 321.123456789, "cy": 238.987654321, "skew": skew}
    values.update({k: v for k, v in SMALL.items() if k in names})
    extra = [n for n in names if n not in values]
    values.update({n: 0.001 * (i + 1) for i, n in enumerate(extra)})   # future models' extra parameters
    return CameraModel(name, np.array([values[n] for n in names]), (640, 480))


def opencv_exportable(name: str) -> bool:
    spec = MODELS[name]
    known = {"fx", "fy", "cx", "cy", "skew", *SMALL}
    return spec.opencv_compatible and not spec.has_tilt and set(spec.param_names) <= known


EXPORTABLE = [n for n in MODELS if opencv_exportable(n)]


# ================================================================================ camera JSON
@pytest.mark.parametrize("name", list(MODELS))
def test_camera_round_trip_every_model(tmp_path, name):
    model = sample_model(name, skew=0.25)
    std = {n: 0.01 * (i + 1) for i, n in enumerate(model.param_names)}
    views = [{"name": f"view_{i:03d}.png", "rvec": [0.1 * i, -0.2, 0.3], "tvec": [10.0, -20.0, 500.0 + i],
              "rms": 0.1 + 0.01 * i} for i in range(3)]
    cov = {"names": list(model.param_names[:3]), "matrix": np.diag([1.0, 2.0, 3.0]) + 0.1}
    extra = {"target": {"kind": "checkerboard", "cols": 9, "rows": 6, "square": 30.0, "unit": "mm"},
             "fixed": ["skew"], "settings": {"max_iter": 100, "loss": "linear"}}
    p = write_camera(tmp_path / "cam.json", model, std=std, rms=0.123, per_view=views, covariance=cov, extra=extra)
    cf = read_camera(p)
    assert cf.model == model                        # bit-exact parameters, name and image size
    assert cf.std == std
    assert cf.rms == 0.123
    assert [v.name for v in cf.views] == [v["name"] for v in views]
    for v, w in zip(cf.views, views):
        np.testing.assert_array_equal(v.R_cam_target, w["rvec"])
        np.testing.assert_array_equal(v.tvec, w["tvec"])
        assert v.rms_px == w["rms"]
    assert cf.covariance["names"] == tuple(cov["names"])
    np.testing.assert_array_equal(cf.covariance["matrix"], cov["matrix"])
    assert cf.extra == extra
    assert cf.provenance["software"].startswith("sightline ")
    assert set(cf.provenance) >= {"software", "command", "time"}
    # canonical layout
    doc = json.loads(p.read_text())
    assert list(doc)[:4] == ["schema", "model", "image_size", "parameters"]
    assert doc["schema"] == "sightline.camera/1"
    assert list(doc["parameters"]) == list(model.param_names)
    assert list(doc)[-1] == "provenance"
    assert doc["views"][0] == {"name": "view_000.png", "R_cam_target": [0.0, -0.2, 0.3],
                               "t_cam_target": [10.0, -20.0, 500.0], "rms_px": 0.1}
    assert p.read_text().startswith('{\n  "schema"')     # indented


def test_camera_writer_is_deterministic_without_provenance(tmp_path):
    m = sample_model("opencv5")
    a = write_camera(tmp_path / "a.json", m, std={"fx": 0.5}, provenance=False).read_text()
    b = write_camera(tmp_path / "b.json", m, std={"fx": 0.5}, provenance=False).read_text()
    assert a == b and "provenance" not in json.loads(a)
    c = write_camera(tmp_path / "c.json", m, provenance={"software": "x", "time": "t"})
    assert read_camera(c).provenance == {"software": "x", "time": "t"}


def test_camera_minimal_and_camera_view_objects(tmp_path):
    m = sample_model("pinhole")
    cf = read_camera(write_camera(tmp_path / "c.json", m))
    assert cf.std == {} and cf.rms is None and cf.views == () and cf.covariance is None and cf.extra == {}
    v = CameraView("a", [0, 0, 0.1], [1, 2, 3])
    cf = read_camera(write_camera(tmp_path / "c.json", m, per_view=[v]))
    assert cf.views[0].rms_px is None and cf.views[0].name == "a"
    np.testing.assert_array_equal(cf.views[0].t_cam_target, [1, 2, 3])


def test_camera_nonfinite_values_become_null(tmp_path):
    m = sample_model("opencv5")
    p = write_camera(tmp_path / "c.json", m, std={"fx": float("nan"), "k3": float("inf"), "fy": 1.0},
                     covariance={"names": ["fx"], "matrix": [[float("nan")]]})
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    cf = read_camera(p)
    assert math.isnan(cf.std["fx"]) and math.isnan(cf.std["k3"]) and cf.std["fy"] == 1.0
    assert math.isnan(cf.covariance["matrix"][0, 0])


def test_camera_reader_is_tolerant(tmp_path):
    m = sample_model("radtan4")
    # a bare CameraModel.to_dict()
    p = tmp_path / "bare.json"
    p.write_text(json.dumps(m.to_dict()))
    assert read_camera(p).model == m
    # unknown keys anywhere are ignored (and kept in extra / raw); rvec/tvec/rms spellings accepted
    d = m.to_dict() | {"schema": "sightline.camera/1", "comment": "hello", "future": {"a": 1},
                       "views": [{"name": "v", "rvec": [0, 0, 0], "tvec": [0, 0, 1], "rms": 0.5, "note": 1}]}
    p.write_text(json.dumps(d))
    cf = read_camera(p)
    assert cf.model == m and cf.extra == {"comment": "hello", "future": {"a": 1}}
    assert cf.views[0].rms == 0.5 and cf.raw["comment"] == "hello"
    # skew may be left out (0)
    d = m.to_dict()
    del d["parameters"]["skew"]
    p.write_text(json.dumps(d))
    assert read_camera(p).model == m.replace(skew=0.0)


def _bad(tmp_path, content, match, name="cam.json"):
    p = tmp_path / name
    p.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(FileFormatError, match=match):
        read_camera(p)


def test_camera_reader_errors(tmp_path):
    good = sample_model("opencv5").to_dict() | {"schema": "sightline.camera/1"}
    with pytest.raises(FileFormatError, match=r"camera file .*nope\.json not found"):
        read_camera(tmp_path / "nope.json")
    _bad(tmp_path, '{\n  "schema": "sightline.camera/1",\n  "model": \n}', r"is not valid JSON \(line 4")
    _bad(tmp_path, "[1, 2]", "expected a JSON object")
    _bad(tmp_path, good | {"schema": "sightline.camera/9"}, r"unknown schema 'sightline.camera/9'.*reads sightline.camera/1")
    _bad(tmp_path, good | {"schema": "acme/1"}, "unknown schema 'acme/1'")
    _bad(tmp_path, good | {"schema": "sightline.observations/1"}, "is an observations file")
    _bad(tmp_path, {"hello": 1}, "not a sightline camera file")
    _bad(tmp_path, good | {"model": "fisheye9"}, "unknown camera model 'fisheye9'; known: pinhole")
    d = json.loads(json.dumps(good))
    del d["parameters"]["k3"]
    _bad(tmp_path, d, r"cam\.json: model opencv5 needs parameter k3$")
    d = json.loads(json.dumps(good))
    d["parameters"]["k9"] = 0.0
    _bad(tmp_path, d, "model opencv5 has no parameter.*k9")
    d["parameters"] = {**good["parameters"], "fx": "800"}
    _bad(tmp_path, d, "parameter fx must be a number")
    _bad(tmp_path, good | {"image_size": [640]}, r"image_size.*\[width, height\]")
    _bad(tmp_path, good | {"views": [{"name": "v1", "R_cam_target": [0, 0], "t_cam_target": [0, 0, 1]}]},
         "view 'v1' R_cam_target must be a list of 3 numbers")
    _bad(tmp_path, good | {"views": [{"name": "v1"}]}, "view 'v1' needs R_cam_target and t_cam_target")
    _bad(tmp_path, good | {"covariance": {"names": ["fx", "fy"], "matrix": [[1.0]]}}, "covariance matrix must be 2x2")
    (tmp_path / "dir.json").mkdir()
    with pytest.raises(FileFormatError, match="is a folder"):
        read_camera(tmp_path / "dir.json")


def test_camera_writer_validates(tmp_path):
    m = sample_model("pinhole")
    with pytest.raises(SightlineError, match="std names parameter.*k1"):
        write_camera(tmp_path / "c.json", m, std={"k1": 0.1})
    with pytest.raises(ShapeError, match="R_cam_target must have 3 values"):
        write_camera(tmp_path / "c.json", m, per_view=[{"name": "a", "rvec": [0, 0], "tvec": [0, 0, 1]}])
    with pytest.raises(ShapeError, match="covariance matrix must be 2x2"):
        write_camera(tmp_path / "c.json", m, covariance={"names": ["fx", "fy"], "matrix": np.eye(3)})
    with pytest.raises(ValueError, match="extra may not set"):
        write_camera(tmp_path / "c.json", m, extra={"parameters": {}})
    assert not (tmp_path / "c.json").exists()


def test_view_entries_written_in_one_conversion_or_view_by_view():
    """The stacked conversion of the per-view poses gives what CameraView gives, view by view."""
    from sightline.io import camera_file

    def loop(views):
        return [camera_file._as_view(v).to_dict() for v in views]

    views = [{"name": f"v{i}", "rvec": [0.1 * i, -0.2, 3e-6], "tvec": [1, 2, 900.5], "rms": 0.25 + i}
             for i in range(4)]
    views[2]["rms"] = None
    views[3]["rms"] = float("nan")
    assert camera_file._view_documents(views) == loop(views)
    assert camera_file._view_documents([dict(v, name=7, rvec=np.array([True, False, True])) for v in views]) \
        == loop([dict(v, name=7, rvec=np.array([True, False, True])) for v in views])
    for other in ([dict(v, rvec=[["0.1"], ["0"], ["0"]]) for v in views],                # another shape
                  [{"name": "a", "R_cam_target": [0, 0, 0], "t_cam_target": [0, 0, 1]}],   # the file's spelling
                  [camera_file.CameraView("a", [0, 0, 0], [0, 0, 1])], [dict(views[0], tvec=None)], []):
        assert camera_file._view_documents(other) is None
    with pytest.raises(ShapeError, match="R_cam_target must have 3 values"):
        camera_file.camera_document(sample_model("pinhole"), per_view=[dict(views[0], rvec=[0.0, 1.0])])
    views_of = camera_file.camera_document(sample_model("pinhole"), per_view=iter(views[:1]), provenance=False)
    assert views_of["views"] == loop(views[:1])                          # an iterator: read once, both ways
    spelled = [{"name": "a", "R_cam_target": [0, 0, 0], "t_cam_target": [0, 0, 1]}]
    assert camera_file.camera_document(sample_model("pinhole"), per_view=iter(spelled),
                                       provenance=False)["views"] == loop(spelled)


def test_pose_covariance_block_written_in_one_conversion_or_view_by_view():
    """The stacked conversion of the pose-covariance views gives what the view-by-view loop gives;
    flat gains, non-finite values and bad shapes take the loop (and its message)."""
    from sightline.io import camera_file

    rng = np.random.default_rng(2)
    names = ["fx", "fy"]
    views = [{"name": f"v{i}", "rvec": [0.1, 0.0, 0.0], "tvec": [0.0, 0.0, 900.0]} for i in range(3)]
    cov = {"names": names, "matrix": [[1.0, 0.0], [0.0, 1.0]]}
    g, c = rng.normal(size=(3, 6, 2)), rng.normal(size=(3, 6, 6))

    def block(gains, conds):
        return {"intrinsics": names, "sigma_px": 0.3, "views": [{"gain": a, "conditional": b} for a, b in zip(gains, conds)]}

    want = [{"gain": a.tolist(), "conditional": b.tolist()} for a, b in zip(g, c)]
    assert camera_file._pose_covariance_views(block(g.tolist(), c.tolist())["views"], 2) == want
    for gains in (g.tolist(), g, [a.reshape(-1).tolist() for a in g]):       # lists, arrays, flat gains
        assert camera_file._pose_covariance_document(block(gains, c), views, cov)["views"] == want
    g[1, 2, 1] = np.nan
    doc = camera_file._pose_covariance_document(block(g, c), views, cov)
    assert doc["views"][1]["gain"][2] == [g[1, 2, 0], None] and doc["views"][0] == want[0]
    with pytest.raises(ShapeError, match="view 2: conditional must be 6x6"):
        camera_file._pose_covariance_document(block(g, [c[0], c[1], c[2, :5, :5]]), views, cov)


def _assert_no_temp_files(folder: Path):
    assert [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] == []


def test_camera_write_is_atomic(tmp_path, monkeypatch):
    p = write_camera(tmp_path / "cam.json", sample_model("opencv5"))
    before = p.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full (simulated)")

    # failure while the temporary file is being written (after data went out, before the rename)
    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="simulated"):
        write_camera(p, sample_model("pinhole"))
    monkeypatch.undo()
    assert p.read_bytes() == before
    _assert_no_temp_files(tmp_path)
    # failure while serialising
    from sightline.io import atomic

    monkeypatch.setattr(atomic, "_indented", boom)
    with pytest.raises(OSError, match="simulated"):
        write_camera(p, sample_model("pinhole"))
    monkeypatch.undo()
    assert p.read_bytes() == before
    _assert_no_temp_files(tmp_path)
    # failure at the rename
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="simulated"):
        export_camera(sample_model("opencv5"), "opencv-yaml", p)
    monkeypatch.undo()
    assert p.read_bytes() == before
    _assert_no_temp_files(tmp_path)
    assert read_camera(p).model == sample_model("opencv5")


# ================================================================================ observations
def sample_observations() -> Observations:
    target = Checkerboard(4, 3, 25.0)
    rng = np.random.default_rng(0)
    views = [View("left01.png", [0, 1, 2, 5], rng.uniform(0, [630, 470], (4, 2))),
             View("left02.png", np.arange(12), rng.uniform(0, [630, 470], (12, 2)))]
    return Observations(target, (640, 480), views, [("left03.png", "target not found")])


def test_observations_round_trip(tmp_path):
    obs = sample_observations()
    p = write_observations(tmp_path / "sub" / "obs.json", obs)
    d = json.loads(p.read_text())
    assert d["schema"] == "sightline.observations/1" and "software" in d["provenance"]
    back = read_observations(p)
    assert back.target == obs.target and back.image_size == obs.image_size and back.rejected == obs.rejected
    for a, b in zip(back.views, obs.views):
        assert a.name == b.name
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.pixels, b.pixels)
    _assert_no_temp_files(p.parent)


def test_observations_errors(tmp_path):
    with pytest.raises(FileFormatError, match=r"observations file .*missing\.json not found"):
        read_observations(tmp_path / "missing.json")
    p = tmp_path / "obs.json"
    p.write_text("{oops")
    with pytest.raises(FileFormatError, match=r"not valid JSON \(line 1"):
        read_observations(p)
    p.write_text(json.dumps({"schema": "sightline.camera/1"}))
    with pytest.raises(FileFormatError, match="is a camera file"):
        read_observations(p)
    p.write_text(json.dumps({"views": []}))
    with pytest.raises(FileFormatError, match="not a sightline observations file"):
        read_observations(p)
    d = sample_observations().to_dict()
    del d["views"][0]["pixels"]
    p.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match=r"obs\.json: malformed observations"):
        read_observations(p)
    d = sample_observations().to_dict()
    d["target"] = {"kind": "hexagons"}
    p.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match=r"obs\.json: .*unknown target kind"):
        read_observations(p)


# ================================================================================ OpenCV YAML
@pytest.mark.parametrize("name", EXPORTABLE)
def test_opencv_yaml_read_by_filestorage(tmp_path, name):
    model = sample_model(name)
    p = export_camera(model, "opencv-yaml", tmp_path / "cam.yaml")
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat()
    assert int(fs.getNode("image_width").real()) == 640 and int(fs.getNode("image_height").real()) == 480
    assert fs.getNode("model").string() == name
    assert fs.getNode("provenance").getNode("software").string().startswith("sightline")
    fs.release()
    np.testing.assert_array_equal(K, model.K)
    assert D.shape == (1, 8 if name == "opencv8" else 5)
    np.testing.assert_array_equal(D.ravel(), model.opencv_distortion())
    # OpenCV projects with what it read exactly as the model does
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.4, 0.4, (50, 2)), np.ones(50)])
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)
    np.testing.assert_allclose(uv.reshape(-1, 2), model.project(pts), atol=1e-9)
    # and the import round trip restores the model exactly
    assert import_opencv_yaml(p) == model
    _assert_no_temp_files(tmp_path)


def _write_fs(path, K=None, D=None, size=(640, 480), model=None):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if size is not None:
        fs.write("image_width", size[0])
        fs.write("image_height", size[1])
    if K is not None:
        fs.write("camera_matrix", np.asarray(K, float))
    if D is not None:
        fs.write("distortion_coefficients", np.asarray(D, float))
    if model is not None:
        fs.write("model", model)
    fs.release()
    return path


def test_import_opencv_yaml_by_coefficient_count(tmp_path):
    K = np.array([[800.0, 0, 320], [0, 810, 240], [0, 0, 1]])
    expect = {0: "pinhole", 4: "radtan4", 5: "opencv5", 8: "opencv8"}
    for n, name in expect.items():
        D = np.arange(1, n + 1, dtype=float).reshape(-1, 1) * 1e-3       # N x 1, as OpenCV's sample writes
        m = import_opencv_yaml(_write_fs(tmp_path / f"c{n}.yml", K, D if n else None))
        assert m.name == name and m.image_size == (640, 480)
        np.testing.assert_array_equal(m.K, K)
        np.testing.assert_array_equal(m.opencv_distortion()[:n], D.ravel())
    # a model node restores a smaller sightline model when the coefficients allow it
    m = import_opencv_yaml(_write_fs(tmp_path / "r2.yml", K, [[0.1, 0.01, 0, 0, 0]], model="radial2"))
    assert m.name == "radial2" and m.get("k2") == 0.01
    # ... and is ignored when they do not
    m = import_opencv_yaml(_write_fs(tmp_path / "r2b.yml", K, [[0.1, 0.01, 0.001, 0, 0]], model="radial2"))
    assert m.name == "opencv5"
    # skew in K is kept; XML works too
    Ks = K.copy()
    Ks[0, 1] = 0.5
    m = import_opencv_yaml(_write_fs(tmp_path / "s.xml", Ks, np.zeros((1, 5))))
    assert m.get("skew") == 0.5


def test_import_opencv_yaml_errors(tmp_path):
    K = np.eye(3)
    with pytest.raises(FileFormatError, match="tilted.*not supported yet"):
        import_opencv_yaml(_write_fs(tmp_path / "t.yml", K, np.zeros((1, 14))))
    with pytest.raises(FileFormatError, match="thin-prism.*not supported yet"):
        import_opencv_yaml(_write_fs(tmp_path / "p.yml", K, np.zeros((1, 12))))
    with pytest.raises(FileFormatError, match="6 distortion coefficients"):
        import_opencv_yaml(_write_fs(tmp_path / "6.yml", K, np.zeros((1, 6))))
    with pytest.raises(FileFormatError, match="no camera_matrix"):
        import_opencv_yaml(_write_fs(tmp_path / "k.yml", None, np.zeros((1, 5))))
    with pytest.raises(FileFormatError, match="camera_matrix must be a 3x3"):
        import_opencv_yaml(_write_fs(tmp_path / "k2.yml", np.eye(2), np.zeros((1, 5))))
    with pytest.raises(FileFormatError, match="no image_width"):
        import_opencv_yaml(_write_fs(tmp_path / "w.yml", K, np.zeros((1, 5)), size=None))
    with pytest.raises(FileFormatError, match="not found"):
        import_opencv_yaml(tmp_path / "absent.yml")
    (tmp_path / "junk.yml").write_text("this is: [not, opencv\n")
    with pytest.raises(FileFormatError, match="not an OpenCV FileStorage file"):
        import_opencv_yaml(tmp_path / "junk.yml")


# ================================================================================ refusals
@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
def test_exports_refuse_skew(tmp_path, fmt):
    with pytest.raises(ExportError, match=r"skew = 0\.25.*fixed at 0"):
        export_camera(sample_model("opencv5", skew=0.25), fmt, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_export_unknown_format(tmp_path):
    with pytest.raises(ExportError, match="unknown export format 'matlab'; choose one of opencv-yaml, ros, colmap"):
        export_camera(sample_model("opencv5"), "matlab", tmp_path / "x")
    assert issubclass(ExportError, SightlineError) and issubclass(ExportError, ValueError)
    assert EXPORT_FORMATS == ("opencv-yaml", "ros", "colmap", "mrcal", "kalibr")


def test_export_accepts_camera_file(tmp_path):
    cf = read_camera(write_camera(tmp_path / "c.json", sample_model("opencv5")))
    assert import_opencv_yaml(export_camera(cf, "opencv-yaml", tmp_path / "c.yaml")) == cf.model


# ================================================================================ ROS
ROS_KEYS = ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
            "distortion_coefficients", "rectification_matrix", "projection_matrix"]


@pytest.mark.parametrize("name", EXPORTABLE)
def test_ros_layout(tmp_path, name):
    model = sample_model(name)
    p = export_camera(model, "ros", tmp_path / "cam.yaml", camera_name="narrow_stereo")
    lines = p.read_text().splitlines()
    assert lines[0].startswith("# written by sightline")
    top = [ln.split(":")[0] for ln in lines[1:] if ln and not ln.startswith((" ", "#"))]
    assert top == ROS_KEYS
    body = "\n".join(lines[1:])
    assert "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\ncamera_matrix:\n  rows: 3\n  cols: 3\n" in body
    n = 8 if name == "opencv8" else 5
    dmodel = "rational_polynomial" if n == 8 else "plumb_bob"
    assert f"distortion_model: {dmodel}\ndistortion_coefficients:\n  rows: 1\n  cols: {n}\n  data: [" in body
    assert ("rectification_matrix:\n  rows: 3\n  cols: 3\n"
            "  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n") in body
    assert "projection_matrix:\n  rows: 3\n  cols: 4\n  data: [" in body
    # every number is a YAML float both YAML 1.1 and 1.2 readers agree on, exactly
    cm_line = [ln for ln in lines if ln.startswith("  data:")]
    vals = [float(v) for v in cm_line[0].split("[")[1].rstrip("]").split(",")]
    np.testing.assert_array_equal(np.reshape(vals, (3, 3)), model.K)
    dvals = [float(v) for v in cm_line[1].split("[")[1].rstrip("]").split(",")]
    np.testing.assert_array_equal(dvals, model.opencv_distortion())
    for tok in ", ".join(c.split("[")[1].rstrip("]") for c in cm_line).split(", "):
        assert "." in tok and ("e" not in tok or tok.split("e")[1][0] in "+-"), tok


def test_ros_parses_with_pyyaml(tmp_path):
    yaml = pytest.importorskip("yaml")
    for name in EXPORTABLE:
        model = sample_model(name)
        d = yaml.safe_load(export_camera(model, "ros", tmp_path / f"{name}.yaml", camera_name="cam 1").read_text())
        assert list(d) == ROS_KEYS
        assert d["image_width"] == 640 and d["image_height"] == 480 and d["camera_name"] == "cam 1"
        K = np.array(d["camera_matrix"]["data"]).reshape(3, 3)
        np.testing.assert_array_equal(K, model.K)
        D = d["distortion_coefficients"]
        assert D["rows"] == 1 and D["cols"] == len(D["data"])
        assert all(isinstance(v, float) for v in D["data"])     # 1.3e-04 must not read as a string
        np.testing.assert_array_equal(D["data"], model.opencv_distortion())
        assert d["distortion_model"] == ("rational_polynomial" if name == "opencv8" else "plumb_bob")
        np.testing.assert_array_equal(np.reshape(d["rectification_matrix"]["data"], (3, 3)), np.eye(3))
        P = np.reshape(d["projection_matrix"]["data"], (3, 4))
        np.testing.assert_array_equal(P, np.hstack([model.K, np.zeros((3, 1))]))


# ================================================================================ COLMAP
def _colmap(model):
    tok = colmap_camera_line(model, camera_id=7).split()
    return tok[0], tok[1], (int(tok[2]), int(tok[3])), [float(v) for v in tok[4:]]


def test_colmap_lines():
    d = SMALL
    f, fy, cx, cy = 812.345678901, 809.87654321, 321.123456789, 238.987654321
    X, Y = cx + 0.5, cy + 0.5          # COLMAP's corner origin
    m = sample_model("pinhole")
    assert _colmap(m) == ("7", "PINHOLE", (640, 480), [f, fy, X, Y])
    assert _colmap(sample_model("radial1")) == ("7", "OPENCV", (640, 480), [f, fy, X, Y, d["k1"], 0, 0, 0])
    assert _colmap(sample_model("radial1").replace(fy=f))[1:] == ("SIMPLE_RADIAL", (640, 480), [f, X, Y, d["k1"]])
    assert _colmap(sample_model("radial2"))[1:] == ("OPENCV", (640, 480), [f, fy, X, Y, d["k1"], d["k2"], 0, 0])
    assert _colmap(sample_model("radial2").replace(fy=f))[1:] == ("RADIAL", (640, 480), [f, X, Y, d["k1"], d["k2"]])
    assert _colmap(sample_model("radtan4"))[1:] == ("OPENCV", (640, 480),
                                                    [f, fy, X, Y, d["k1"], d["k2"], d["p1"], d["p2"]])
    m5 = sample_model("opencv5")
    assert _colmap(m5.replace(k3=0.0))[1:] == ("OPENCV", (640, 480), [f, fy, X, Y, d["k1"], d["k2"], d["p1"], d["p2"]])
    assert _colmap(m5)[1:] == ("FULL_OPENCV", (640, 480),
                               [f, fy, X, Y, d["k1"], d["k2"], d["p1"], d["p2"], d["k3"], 0, 0, 0])
    assert _colmap(sample_model("opencv8"))[1:] == (
        "FULL_OPENCV", (640, 480), [f, fy, X, Y] + [d[k] for k in ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")])


def test_colmap_shift_is_exact_half_pixel():
    m = CameraModel.create("pinhole", (101, 51), fx=100.0, fy=100.0)        # centre pixel (50, 25)
    assert colmap_camera_line(m) == "1 PINHOLE 101 51 100.0 100.0 50.5 25.5"   # = width/2, height/2


def test_colmap_file(tmp_path):
    p = export_camera(sample_model("radtan4"), "colmap", tmp_path / "cameras.txt")
    lines = p.read_text().splitlines()
    data = [ln for ln in lines if ln and not ln.startswith("#")]
    assert data == [colmap_camera_line(sample_model("radtan4"))]
    assert lines[0] == "# Camera list with one line of data per camera:"
    assert lines[1] == "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"


# ================================================================================ PLY
def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    pts = rng.normal(0, 100, (20, 3))
    p = write_ply(tmp_path / "cloud.ply", pts, comment="scan 1", binary=False)
    text = p.read_text()
    assert text.startswith("ply\nformat ascii 1.0\ncomment sightline")
    assert "comment scan 1\nelement vertex 20\nproperty double x\n" in text
    back, col = read_ply(p)
    np.testing.assert_array_equal(back, pts)
    assert col is None
    cols = rng.integers(0, 256, (20, 3))
    back, col = read_ply(write_ply(tmp_path / "c.ply", pts, cols))
    np.testing.assert_array_equal(back, pts)
    np.testing.assert_array_equal(col, cols)
    _, col = read_ply(write_ply(tmp_path / "f.ply", pts, np.full((20, 3), 0.5)))
    assert (col == 128).all()
    back, _ = read_ply(write_ply(tmp_path / "e.ply", np.zeros((0, 3))))
    assert back.shape == (0, 3)
    _assert_no_temp_files(tmp_path)


def test_ply_errors(tmp_path):
    with pytest.raises(ShapeError, match=r"points must be \(N, 3\)"):
        write_ply(tmp_path / "a.ply", np.zeros((4, 2)))
    with pytest.raises(ShapeError, match="colors must be"):
        write_ply(tmp_path / "a.ply", np.zeros((4, 3)), np.zeros((3, 3), int))
    with pytest.raises(ShapeError, match=r"float colors must lie in \[0, 1\]"):
        write_ply(tmp_path / "a.ply", np.zeros((1, 3)), [[2.0, 0.0, 0.0]])
    with pytest.raises(ShapeError, match="0..255"):
        write_ply(tmp_path / "a.ply", np.zeros((1, 3)), [[256, 0, 0]])
    pts = np.array([[0, 0, 1.0], [np.nan, 0, 0], [1, 2, 3]])
    with pytest.raises(ShapeError, match="1 of 3 points are not finite"):
        write_ply(tmp_path / "a.ply", pts)
    assert not (tmp_path / "a.ply").exists()
    back, col = read_ply(write_ply(tmp_path / "a.ply", pts, [[1, 2, 3], [4, 5, 6], [7, 8, 9]], skip_nonfinite=True))
    np.testing.assert_array_equal(back, pts[[0, 2]])
    np.testing.assert_array_equal(col, [[1, 2, 3], [7, 8, 9]])
    with pytest.raises(FileFormatError, match="not found"):
        read_ply(tmp_path / "none.ply")
    (tmp_path / "b.ply").write_text("ply\nformat binary_little_endian 1.0\nend_header\n")
    with pytest.raises(FileFormatError, match="lacks a vertex element"):
        read_ply(tmp_path / "b.ply")


# ================================================================================ layering
FORBIDDEN = ("synth", "detect", "report", "experiments", "cli", "calibrate")


def test_io_imports_respect_layering():
    root = Path(sio.__file__).parent
    for f in root.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module]
            for mod in mods:
                parts = mod.split(".")
                assert not (parts[0] == "sightline" and len(parts) > 1 and parts[1] in FORBIDDEN), (f.name, mod)


def test_import_io_does_not_load_cv2():
    code = "import sys, sightline.io; print('cv2' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_exports_refuse_models_outside_opencv(tmp_path, monkeypatch):
    import dataclasses

    from sightline.models.stages import IdentitySensor

    @dataclasses.dataclass(frozen=True)
    class FakeTilt(IdentitySensor):
        names: tuple = ("tau_x", "tau_y")

    base = MODELS["opencv5"]
    monkeypatch.setitem(MODELS, "x-tilt", dataclasses.replace(base, name="x-tilt", sensor=FakeTilt(), has_tilt=True))
    monkeypatch.setitem(MODELS, "x-nocv", dataclasses.replace(base, name="x-nocv", opencv_compatible=False))
    tilt = CameraModel("x-tilt", np.r_[sample_model("opencv5").params, 0.01, 0.02], (640, 480))
    nocv = CameraModel("x-nocv", sample_model("opencv5").params, (640, 480))
    for fmt in ("opencv-yaml", "ros", "colmap"):
        with pytest.raises(ExportError, match=f"x-tilt has parameter.* tau_x tau_y, which {fmt} cannot express"):
            export_camera(tilt, fmt, tmp_path / "out")
        with pytest.raises(ExportError, match=f"x-nocv has a projection OpenCV does not compute.*{fmt}"):
            export_camera(nocv, fmt, tmp_path / "out")
    for fmt in ("mrcal", "kalibr"):                  # they map model names: an unknown one is refused by name
        for m in (tilt, nocv):
            with pytest.raises(ExportError, match=f"model {m.name} cannot be written as"):
                export_camera(m, fmt, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_rig_file_projector_key_written_right_and_old_key_read(tmp_path):
    """The projector's pose is projector <- world: written as R_proj_world / t_proj_world; the older
    R_cam_world / t_cam_world spelling of the projector entry is still read."""
    from sightline.geometry import Pose
    from sightline.io.rig_file import read_projector, read_rig, write_rig
    from sightline.models import CameraModel, PosedCamera

    m = CameraModel.create("pinhole", (64, 48), fx=100, fy=100)
    cam = PosedCamera(m, Pose.from_rvec([0.1, -0.2, 0.05], [1.0, 2.0, 300.0]), "camA")
    proj = PosedCamera(m, Pose.from_rvec([0.0, 0.3, 0.0], [-5.0, 0.0, 250.0]), "projector")
    path = write_rig(tmp_path / "r.json", [cam], projector=proj)
    doc = json.loads(path.read_text())
    assert set(doc["projector"]) >= {"R_proj_world", "t_proj_world"} and "R_cam_world" not in doc["projector"]
    assert doc["cameras"][0]["R_cam_world"] == cam.cam_from_world.R.tolist()
    (back,) = read_rig(path)
    assert back.name == "camA" and back.cam_from_world.allclose(cam.cam_from_world, atol=1e-15)
    assert read_projector(path).cam_from_world.allclose(proj.cam_from_world, atol=1e-15)
    p = doc["projector"]
    p["R_cam_world"], p["t_cam_world"] = p.pop("R_proj_world"), p.pop("t_proj_world")
    (tmp_path / "old.json").write_text(json.dumps(doc))
    old = read_projector(tmp_path / "old.json")
    assert old.name == "projector" and old.cam_from_world.allclose(proj.cam_from_world, atol=1e-15)
    del doc["projector"]
    (tmp_path / "none.json").write_text(json.dumps(doc))
    assert read_projector(tmp_path / "none.json") is None


# ================================================================================ the vectorised observations reader
def _per_view(d):
    """Observations.from_dict with the vectorised path switched off (its per-view path for every view)."""
    import sightline.observations as so

    fast = so._views_fast
    so._views_fast = lambda vs: None
    try:
        return Observations.from_dict(d)
    finally:
        so._views_fast = fast


def _outcome(f, d):
    try:
        o = f(d)
    except SightlineError as exc:
        return type(exc).__name__, str(exc)
    return [(v.name, v.ids.tolist(), v.ids.dtype.str, v.pixels.tolist(), v.pixels.shape) for v in o.views]


@pytest.mark.parametrize("edit", [
    None,
    lambda d: d["views"][0].update(ids=[0, 1, 1, 5]),                     # repeated id
    lambda d: d["views"][0].update(ids=[0, 1, 2.5, 5]),                   # fractional id
    lambda d: d["views"][0].update(ids=[0, 1, 2, 99]),                    # outside the target
    lambda d: d["views"][1]["pixels"].__setitem__(3, [1.0, None]),        # null pixel
    lambda d: d["views"][1]["pixels"].__setitem__(3, "12"),               # a string, not a pair
    lambda d: d["views"][1]["pixels"].__setitem__(3, [1.0, 2.0, 3.0]),    # not a pair
    lambda d: d["views"][1]["pixels"].__setitem__(3, [1.0, "2.5"]),       # a number as text
    lambda d: d["views"][1]["pixels"].__setitem__(3, [True, 2.0]),        # a bool
    lambda d: d["views"][1]["pixels"].__setitem__(3, [5000.0, 2.0]),      # outside the image
    lambda d: d["views"][1]["pixels"].pop(),                              # one pixel short
    lambda d: d["views"][0].update(ids=[[0, 1], [2, 5]]),                 # nested ids (the per-view path flattens)
    lambda d: d["views"][0].update(ids=[], pixels=[]),                    # an empty view
    # equal counts (the whole board in every view): rising ids, falling ids, a repeat in falling ids
    lambda d: d["views"][0].update(ids=list(range(12)), pixels=d["views"][1]["pixels"]),
    lambda d: d["views"][0].update(ids=list(range(11, -1, -1)), pixels=d["views"][1]["pixels"]),
    lambda d: d["views"][0].update(ids=[11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 10], pixels=d["views"][1]["pixels"]),
    lambda d: d["views"][0].update(ids=[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 10], pixels=d["views"][1]["pixels"]),
])
def test_vectorised_views_match_the_per_view_path(edit):
    """Observations.from_dict gives the per-view path's views, or its error, on ordinary and odd documents."""
    d = json.loads(json.dumps(sample_observations().to_dict()))
    if edit is not None:
        edit(d)
    fast = _outcome(Observations.from_dict, d)
    slow = _outcome(_per_view, d)
    assert fast == slow
    if edit is None:            # the ordinary document takes the vectorised path
        from sightline.observations import _views_fast

        assert isinstance(fast, list) and len(fast) == 2 and _views_fast(d["views"]) is not None


def test_read_observations_json_fallback(tmp_path):
    """What orjson refuses but json reads (a NaN literal) still reads, and is then refused by validation as before."""
    d = sample_observations().to_dict()
    text = json.dumps(d).replace("[0, 1, 2, 5]", "[0, 1, 2, NaN]", 1)
    assert "NaN" in text
    p = tmp_path / "obs.json"
    p.write_text(text)
    with pytest.raises(FileFormatError, match="whole numbers"):
        read_observations(p)


def test_json_errors_from_bytes_are_json_s_own(tmp_path):
    """load_json hands orjson the file's bytes; what it refuses gets json's message on the text, as before."""
    from sightline.io._jsonfile import load_json, read_text

    cases = {"crlf.json": b'{\r\n  "schema": "x",\r\n  "a": [1, 2,]\r\n}\r\n',
             "cr.json": b'{\r  "schema": "x",\r  "a": [1, 2,]\r}',
             "bom.json": b'\xef\xbb\xbf{"schema": "x"}'}
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        try:
            json.loads(read_text(p, "test file"))
        except json.JSONDecodeError as exc:
            want = f"(line {exc.lineno}, column {exc.colno}: {exc.msg})"
        with pytest.raises(FileFormatError) as err:
            load_json(p, "test file")
        assert str(err.value) == f"{p} is not valid JSON {want}", name
    p = tmp_path / "latin1.json"
    p.write_bytes('{"name": "caf\xe9"}'.encode("latin-1"))
    with pytest.raises(FileFormatError, match="is not a UTF-8 text file"):
        load_json(p, "test file")
    p = tmp_path / "ok.json"
    p.write_bytes('{"name": "caf\xe9", "v": [1.5, -2e-3]}'.encode("utf-8"))
    assert load_json(p, "test file") == {"name": "caf\xe9", "v": [1.5, -2e-3]}


def test_json_text_is_json_dumps_indent_2_character_for_character():
    """The fast indenting writer gives exactly json.dumps(indent=2) of the finite-cleaned value."""
    import json
    import math

    from sightline.io import atomic

    rng = np.random.default_rng(5)
    docs = [
        {}, [], {"a": []}, {"a": {}}, [[], {}], 1, 1.5, "x", None, True, False, [1, 2.5, -0.0, 1e-05, 1e300],
        {"name": "é\u2028\"\\\n\t", "views": [{"R": [0.1, -2.0, 3e-9], "n": 3, "ok": True, "skip": None}] * 3},
        {"cov": rng.normal(size=(4, 6)).tolist(), "nan": [float("nan"), 1.0, float("inf"), -math.inf],
         "mixed": [1, 2.0, "s", [1.0, float("nan")], (3.0, 4.0), {"k": (1, 2)}]},
        {"np": np.arange(6.0).reshape(2, 3), "f32": np.float32(0.1), "i": np.int64(7), "b": np.bool_(True),
         "nanarr": np.array([np.nan, 1.0]), "empty": np.zeros((0, 3)), "bools": [True, False, 1.0]},
        {"int_key": {1: "a", "b": 2}},                         # a non-str key: json.dumps itself writes it
        [{"deep": [[[[0.5]]]]}],
        # every decade, where orjson's and Python's float texts differ (1e-5 .. 1e-9) and where they agree
        {"decades": [m * 10.0 ** e for e in range(-320, 309) for m in (1.0, -1.2345, 9.999999999999998)],
         "random": (rng.normal(size=(300, 7)) * 10.0 ** rng.uniform(-12, 18, size=(300, 1))).tolist(),
         "ints": [0, -1, 2**53 + 1, 2**63 - 1, -2**63], "big": [2**64, 1.0], "sub": [np.float64(1.5e-7), 2.0],
         "rows": [(1.0, 2e-6), (3, 4)], "words": ["e-5", "0.00001"], "tail": [1e-05, 10.00001, -0.000012]},
    ]
    for d in docs:
        want = json.dumps(atomic._finite(d), indent=2, default=atomic._default, allow_nan=False) + "\n"
        assert atomic.json_text(d) == want, d
        with pytest.MonkeyPatch.context() as mp:           # without orjson: each list's repr
            mp.setattr(atomic, "_ORJSON_DUMPS", None)
            assert atomic.json_text(d) == want, d
    with pytest.raises(TypeError):
        atomic.json_text({"x": object()})
