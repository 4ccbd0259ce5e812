"""Camera files of other tools: mrcal ``.cameramodel``, Kalibr camchains, ROS camera_info, OpenCV YAML fisheye.

Every format round-trips (write -> read -> the same parameters to 1e-12 and the same pixels), is
read wherever a camera file goes (``read_camera`` dispatches on the suffix), refuses what it
cannot express, and a bad file is one ``error:`` line with exit code 2. Where Debian's
``python3-mrcal`` runs under ``/usr/bin/python3``, mrcal itself loads sightline's files and
projects within 1e-6 px of sightline, and sightline reads files mrcal wrote.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from sightline.cli import main
from sightline.errors import FileFormatError
from sightline.geometry import Pose
from sightline.io import ExportError, UnsupportedLensModelError, export_camera, read_camera, write_camera
from sightline.io.exports import ros_projection_matrix
from sightline.io.kalibr_file import read_kalibr_camchain, write_kalibr_camchain
from sightline.models import CameraModel

VALUES = {"k1": -0.21, "k2": 0.043, "p1": 1.3e-3, "p2": -7.1e-4, "k3": -4.4e-3, "k4": 0.012, "k5": -3.3e-3,
          "k6": 5.5e-4, "xi": -0.18, "alpha": 0.57}
FISHEYE = {"k1": 0.031, "k2": -0.0052, "k3": 7.4e-4, "k4": -6.1e-5}


def model(name: str) -> CameraModel:
    vals = dict(FISHEYE) if name == "fisheye" else {k: v for k, v in VALUES.items()}
    from sightline.models import MODELS

    names = MODELS[name].param_names
    return CameraModel.create(name, (640, 480), fx=412.345678901, fy=409.87654321, cx=321.123456789,
                              cy=238.987654321, **{k: v for k, v in vals.items() if k in names})


def points(m: CameraModel, n=200, seed=0):
    """Camera-frame points whose pixels fall inside the image."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform([0, 0], [m.image_size[0] - 1, m.image_size[1] - 1], (n, 2))
    rays = m.unproject(uv)
    rays = rays[np.isfinite(rays).all(-1)]
    return rays * rng.uniform(0.5, 3.0, (len(rays), 1))


#: format -> suffix, and the models each writes (name written -> name read back)
CASES = {
    "mrcal": (".cameramodel", {"pinhole": "pinhole", "radial1": "radtan4", "radial2": "radtan4",
                               "radtan4": "radtan4", "opencv5": "opencv5", "opencv8": "opencv8"}),
    "kalibr": (".yaml", {"pinhole": "pinhole", "radial1": "radtan4", "radial2": "radtan4", "radtan4": "radtan4",
                         "fisheye": "fisheye", "ds": "ds"}),
    "ros": (".yaml", {"pinhole": "opencv5", "radtan4": "opencv5", "opencv5": "opencv5", "opencv8": "opencv8",
                      "fisheye": "fisheye"}),
    "opencv-yaml": (".yaml", {"pinhole": "pinhole", "radtan4": "radtan4", "opencv5": "opencv5",
                              "opencv8": "opencv8", "fisheye": "fisheye"}),
}


@pytest.mark.parametrize("fmt,name", [(f, n) for f, (_, names) in CASES.items() for n in names])
def test_round_trip(tmp_path, fmt, name):
    suffix, names = CASES[fmt]
    m = model(name)
    path = export_camera(m, fmt, tmp_path / f"cam{suffix}")
    back = read_camera(path)
    assert back.model.name == names[name]
    assert back.extra["format"] == fmt
    assert back.model.image_size == m.image_size
    d, b = m.as_dict(), back.model.as_dict()
    for k, v in b.items():                            # shared parameters equal, the others 0
        assert abs(v - d.get(k, 0.0)) <= 1e-12 * max(1.0, abs(v)), (k, v, d.get(k))
    for k, v in d.items():
        assert k in b or v == 0.0
    q = points(m)
    np.testing.assert_allclose(back.model.project(q), m.project(q), rtol=0, atol=1e-9)


@pytest.mark.parametrize("fmt,name", [("mrcal", "fisheye"), ("mrcal", "ds"), ("mrcal", "scheimpflug"),
                                      ("mrcal", "opencv-tilted"), ("kalibr", "opencv8"), ("kalibr", "scheimpflug"),
                                      ("ros", "ds"), ("opencv-yaml", "ds")])
def test_refuses_what_the_format_cannot_express(tmp_path, fmt, name):
    from sightline.models import MODELS

    m = CameraModel(name, np.r_[model("pinhole").params, np.full(MODELS[name].n_params - 5, 0.01)],
                    (640, 480))
    with pytest.raises(ExportError):
        export_camera(m, fmt, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_kalibr_opencv5_with_k3_zero_is_radtan(tmp_path):
    m = model("opencv5").replace(k3=0.0)
    back = read_camera(export_camera(m, "kalibr", tmp_path / "camchain.yaml")).model
    assert back.name == "radtan4" and np.array_equal(back.project(points(m)), m.project(points(m)))
    with pytest.raises(ExportError, match="k3 = 0"):
        export_camera(model("opencv5"), "kalibr", tmp_path / "x.yaml")


def test_kalibr_chain_with_poses(tmp_path):
    left, right = model("ds"), model("fisheye")
    pose = Pose.from_rvec([0.01, -0.02, 0.005], [-120.0, 1.5, 0.25])        # cam1_from_cam0, mm
    path = write_kalibr_camchain(tmp_path / "camchain.yaml", [(left, None), (right, pose)])
    text = path.read_text()
    assert "T_cn_cnm1" in text and "-0.12" in text                          # metres in the file
    cams = read_kalibr_camchain(path)
    assert [c.name for c in cams] == ["cam0", "cam1"]
    assert cams[0].model == left and cams[1].model == right and cams[0].T_cn_cnm1 is None
    assert cams[1].T_cn_cnm1.allclose(pose, atol=1e-12)
    assert cams[1].rostopic == "/cam1/image_raw"


KALIBR_EXAMPLE = """\
cam0:
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  distortion_model: radtan
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
cam1:
  T_cn_cnm1:
  - [0.9999972564779, 0.0022312563, 0.0003760062, -0.1100738]
  - [-0.0022317118, 0.9999905, 0.0037684, 0.0003994]
  - [-0.0003677, -0.0037692, 0.9999928, -0.000853702]
  - [0.0, 0.0, 0.0, 1.0]
  camera_model: pinhole
  distortion_coeffs: [-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05]
  distortion_model: radtan
  intrinsics: [457.587, 456.134, 379.999, 255.238]
  resolution: [752, 480]
  rostopic: /cam1/image_raw
"""


def test_kalibr_reads_a_hand_written_camchain(tmp_path):
    p = tmp_path / "camchain-imucam.yaml"
    p.write_text(KALIBR_EXAMPLE)
    cf = read_camera(p)
    assert cf.model.name == "radtan4" and cf.model.get("fx") == 458.654 and cf.model.get("p2") == 1.76187114e-05
    assert cf.extra["cameras"] == ["cam0", "cam1"]
    cams = read_kalibr_camchain(p)
    assert cams[1].T_cn_cnm1.t[0] == pytest.approx(-110.0738)


def test_ros_camera_name_and_alpha(tmp_path):
    m = model("opencv5")
    text = export_camera(m, "ros", tmp_path / "a.yaml", camera_name="left cam").read_text()
    assert 'camera_name: "left cam"' in text
    assert read_camera(tmp_path / "a.yaml").extra["camera_name"] == "left cam"
    # default [K|0]
    np.testing.assert_array_equal(read_camera(tmp_path / "a.yaml").extra["projection_matrix"],
                                  np.hstack([m.K, np.zeros((3, 1))]))
    for alpha in (0.0, 0.5, 1.0):
        path = export_camera(m, "ros", tmp_path / f"b{alpha}.yaml", alpha=alpha)
        P = read_camera(path).extra["projection_matrix"]
        ncm, _ = cv2.getOptimalNewCameraMatrix(m.K, m.opencv_distortion(), m.image_size, alpha)
        np.testing.assert_array_equal(P, np.hstack([ncm, np.zeros((3, 1))]))
    assert ros_projection_matrix(m, 0.0)[0, 0] != ros_projection_matrix(m, 1.0)[0, 0]
    with pytest.raises(ExportError, match="alpha"):
        export_camera(m, "ros", tmp_path / "c.yaml", alpha=1.5)
    fe = model("fisheye")
    P = read_camera(export_camera(fe, "ros", tmp_path / "f.yaml", alpha=0.3)).extra["projection_matrix"]
    Kn = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(fe.K, fe.opencv_distortion().reshape(4, 1),
                                                                fe.image_size, np.eye(3), balance=0.3)
    np.testing.assert_array_equal(P[:, :3], Kn)


def test_opencv_yaml_fisheye_is_cv2_fisheye(tmp_path):
    m = model("fisheye")
    path = export_camera(m, "opencv-yaml", tmp_path / "fe.yaml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K, D, marker = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat(), \
        fs.getNode("distortion_model").string()
    fs.release()
    assert marker == "fisheye" and D.size == 4
    q = points(m)
    q = q[q[:, 2] > 0.05 * np.linalg.norm(q, axis=1)]
    uv, _ = cv2.fisheye.projectPoints(q.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D.reshape(4, 1))
    np.testing.assert_allclose(uv.reshape(-1, 2), m.project(q), atol=1e-9)
    # a third-party file: 4 coefficients with the marker but no sightline "model" node
    text = path.read_text().replace("\nmodel: fisheye\n", "\n")
    assert "distortion_model: fisheye" in text and "\nmodel:" not in text
    (tmp_path / "other.yaml").write_text(text)
    assert read_camera(tmp_path / "other.yaml").model == m


def test_camera_verbs_accept_foreign_files(tmp_path, capsys):
    m = model("opencv8")
    src = export_camera(m, "mrcal", tmp_path / "cam.cameramodel")
    rc = main(["export", str(src), "--format", "ros", "-o", str(tmp_path / "ros.yaml"), "--camera-name", "c1",
               "--alpha", "0.25"])
    assert rc == 0
    assert read_camera(tmp_path / "ros.yaml").model == m
    rc = main(["export", str(tmp_path / "ros.yaml"), "--format", "mrcal", "-o", str(tmp_path / "back.cameramodel")])
    assert rc == 0 and read_camera(tmp_path / "back.cameramodel").model == m
    rc = main(["export", str(src), "--format", "opencv-yaml", "--alpha", "0.5", "-o", str(tmp_path / "x.yaml")])
    assert rc == 2 and "--alpha applies to --format ros only" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------- bad files
MRCAL_OK = "{'lensmodel': 'LENSMODEL_OPENCV4', 'intrinsics': [400.0, 400.0, 320.0, 240.0, 0.1, 0.0, 0.0, 0.0], " \
           "'imagersize': [640, 480]}"
BAD = {
    "lensmodel_cahvor.cameramodel": (MRCAL_OK.replace("LENSMODEL_OPENCV4", "LENSMODEL_CAHVOR"),
                                     "mrcal lens model 'LENSMODEL_CAHVOR' has no sightline equivalent"),
    "lensmodel_typo.cameramodel": (MRCAL_OK.replace("LENSMODEL_OPENCV4", "LENSMODEL_OPENCV9"),
                                   "'LENSMODEL_OPENCV9' has no sightline equivalent"),
    "no_intrinsics.cameramodel": (MRCAL_OK.replace("'intrinsics'", "'intrinsix'"), "lacks 'intrinsics'"),
    "short.cameramodel": (MRCAL_OK.replace(", 0.1, 0.0, 0.0, 0.0]", "]"), "'intrinsics' must have 8 numbers"),
    "code.cameramodel": ("__import__('os').system('echo pwned')", "not a Python dict literal"),
    "omni.yaml": (KALIBR_EXAMPLE.replace("camera_model: pinhole", "camera_model: omni", 1),
                  "Kalibr model omni-radtan has no sightline equivalent"),
    "fov.yaml": (KALIBR_EXAMPLE.replace("distortion_model: radtan", "distortion_model: fov", 1),
                 "Kalibr model pinhole-fov has no sightline equivalent"),
    "noresolution.yaml": (KALIBR_EXAMPLE.replace("  resolution: [752, 480]\n", "", 1), "cam0 lacks 'resolution'"),
    "nopose.yaml": (KALIBR_EXAMPLE.split("  T_cn_cnm1:")[0] + "  camera_model: pinhole\n  intrinsics: [1.0, 1.0, 0.0, 0.0]\n"
                    "  distortion_model: none\n  distortion_coeffs: []\n  resolution: [10, 10]\n",
                    "cam1 lacks 'T_cn_cnm1'"),
    "ros_bad_model.yaml": ("image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                           "  data: [400, 0, 320, 0, 400, 240, 0, 0, 1]\ndistortion_model: plumb_bobb\n"
                           "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n",
                           "ROS distortion_model 'plumb_bobb' is not one sightline reads"),
    "neither.yaml": ("a: 1\n", "is neither an OpenCV FileStorage file"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_files_are_one_error_line(tmp_path, capsys, name):
    text, msg = BAD[name]
    p = tmp_path / name
    p.write_text(text)
    rc = main(["export", str(p), "--format", "opencv-yaml", "-o", str(tmp_path / "out.yaml")])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert msg in lines[0] and "Traceback" not in err
    assert not (tmp_path / "out.yaml").exists()
    with pytest.raises(FileFormatError):
        read_camera(p)


def test_unknown_models_are_a_named_error(tmp_path):
    p = tmp_path / "x.cameramodel"
    p.write_text(BAD["lensmodel_cahvor.cameramodel"][0])
    with pytest.raises(UnsupportedLensModelError):
        read_camera(p)
    p = tmp_path / "camchain.yaml"
    p.write_text(BAD["omni.yaml"][0])
    with pytest.raises(UnsupportedLensModelError):
        read_camera(p)


# ---------------------------------------------------------------------------------------- mrcal itself
SYSTEM_PYTHON = "/usr/bin/python3"


def _mrcal_available() -> str | None:
    if not Path(SYSTEM_PYTHON).exists():
        return f"{SYSTEM_PYTHON} not found (mrcal comes as Debian's python3-mrcal for the system Python)"
    r = subprocess.run([SYSTEM_PYTHON, "-c", "import mrcal"], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        return f"mrcal does not import under {SYSTEM_PYTHON} (apt-get install python3-mrcal): " \
               f"{r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}"
    return None


@pytest.fixture(scope="module")
def mrcal_python():
    why = _mrcal_available()
    if why:
        pytest.skip(why)
    return SYSTEM_PYTHON


MRCAL_PROJECT = """
import json, sys
import numpy as np
import mrcal
m = mrcal.cameramodel(sys.argv[1])
q = np.array(json.load(open(sys.argv[2])))
lens, intr = m.intrinsics()
print(json.dumps({"lensmodel": lens, "imagersize": [int(v) for v in m.imagersize()],
                  "pixels": mrcal.project(q, lens, intr).tolist()}))
"""


@pytest.mark.parametrize("name", ["pinhole", "radial2", "radtan4", "opencv5", "opencv8"])
def test_mrcal_loads_sightline_files_and_projects_the_same(tmp_path, mrcal_python, name):
    m = model(name)
    path = export_camera(m, "mrcal", tmp_path / f"{name}.cameramodel")
    q = points(m, 500, seed=4)
    (tmp_path / "q.json").write_text(json.dumps(q.tolist()))
    r = subprocess.run([mrcal_python, "-c", MRCAL_PROJECT, str(path), str(tmp_path / "q.json")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["imagersize"] == list(m.image_size)
    err = np.abs(np.array(out["pixels"]) - m.project(q)).max()
    print(f"{name}: max |mrcal - sightline| = {err:.3g} px over {len(q)} points")
    assert err <= 1e-6


MRCAL_WRITE = """
import sys
import numpy as np
import mrcal
lens, out = sys.argv[1], sys.argv[2]
n = mrcal.lensmodel_num_params(lens)
intr = np.array([431.25, 428.5, 317.75, 243.125, -0.25, 0.0625, 0.001, -0.002, 0.003, 0.01, -0.02, 0.005][:n])
m = mrcal.cameramodel(intrinsics=(lens, intr), imagersize=np.array([640, 480]),
                      extrinsics_rt_fromref=np.array([0.01, 0.02, 0.03, 1.0, 2.0, 3.0]))
m.write(out)
q = np.array([[0.1, -0.2, 1.0], [-0.5, 0.3, 2.0], [0.05, 0.02, 0.7]])
np.savetxt(out + ".uv", mrcal.project(q, lens, intr))
"""


@pytest.mark.parametrize("lens,name", [("LENSMODEL_PINHOLE", "pinhole"), ("LENSMODEL_OPENCV4", "radtan4"),
                                       ("LENSMODEL_OPENCV5", "opencv5"), ("LENSMODEL_OPENCV8", "opencv8")])
def test_sightline_reads_files_mrcal_wrote(tmp_path, mrcal_python, lens, name):
    out = tmp_path / "m.cameramodel"
    r = subprocess.run([mrcal_python, "-c", MRCAL_WRITE, lens, str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    cf = read_camera(out)
    assert cf.model.name == name and cf.model.image_size == (640, 480) and cf.model.get("fx") == 431.25
    q = np.array([[0.1, -0.2, 1.0], [-0.5, 0.3, 2.0], [0.05, 0.02, 0.7]])
    uv = np.loadtxt(str(out) + ".uv")
    assert np.abs(cf.model.project(q) - uv).max() <= 1e-6


def test_write_camera_json_from_a_cameramodel(tmp_path):
    m = model("opencv8")
    cf = read_camera(export_camera(m, "mrcal", tmp_path / "a.cameramodel"))
    write_camera(tmp_path / "a.json", cf.model)
    assert read_camera(tmp_path / "a.json").model == m
