"""Camera-model files for other tools: OpenCV FileStorage YAML, ROS camera_info YAML, COLMAP, mrcal, Kalibr.

Every exporter keeps OpenCV's parameter meaning and order (``k1 k2 p1 p2 k3 [k4 k5 k6]``) and is
exact: numbers are written with enough digits to read back bit for bit. A model the format
cannot express is refused with an :class:`ExportError` rather than approximated:

* a non-zero ``skew`` (OpenCV's ``projectPoints``, ROS's ``image_geometry`` and COLMAP all ignore
  or lack it): calibrate with ``skew`` fixed at 0 (the default);
* a model with parameters outside the OpenCV radial–tangential–rational set (a tilted sensor,
  say) or flagged as not OpenCV-compatible.

OpenCV's fisheye model (sightline ``fisheye``) is written to OpenCV YAML (4 coefficients and a
``distortion_model: fisheye`` node) and ROS (``distortion_model: equidistant``); mrcal
``.cameramodel`` files are in :mod:`sightline.io.mrcal_file`, Kalibr camchains in
:mod:`sightline.io.kalibr_file` (docs/interop.md has every mapping).

``cv2`` is imported only when an OpenCV file is written or read, so ``import sightline.io`` stays
light (the CLI's ``--help`` must not pay for it).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sightline._docs import fill
from sightline.errors import FileFormatError, SightlineError
from sightline.io._interop import (ExportError, UnsupportedLensModelError, _camera_model, _num,  # noqa: F401
                                   _provenance_line, _release_with_provenance, _require_keys)
from sightline.io._jsonfile import read_text
from sightline.io.atomic import atomic_write_text
from sightline.models import MODELS, CameraModel
from sightline.models.stages import OPENCV_DISTORTION_ORDER
from sightline.geometry.arrays import checked

#: the formats :func:`export_camera` writes
EXPORT_FORMATS = ("opencv-yaml", "ros", "colmap", "mrcal", "kalibr")

_INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "skew")


# ------------------------------------------------------------------------------------------ helpers
def _check_exportable(model: CameraModel, fmt: str) -> None:
    spec = model.spec
    if spec.opencv_fisheye_compatible and fmt in ("opencv-yaml", "ros"):     # cv2.fisheye's 4-vector
        if model.get("skew") != 0.0:
            raise ExportError(f"model has skew = {model.get('skew'):g}, which {fmt} cannot express for a fisheye; "
                              f"calibrate with skew fixed at 0 (the default)")
        return
    other = [n for n in model.param_names if n not in _INTRINSIC_NAMES and n not in OPENCV_DISTORTION_ORDER]
    if fmt == "opencv-yaml" and model.name == "opencv-tilted":   # OpenCV's own tilt: the 14-coefficient vector
        other, tilt_ok = [], True
    else:
        tilt_ok = False
    if other or not spec.opencv_compatible or (spec.has_tilt and not tilt_ok):
        what = f"parameter(s) {' '.join(other)}" if other else "a projection OpenCV does not compute"
        raise ExportError(f"model {model.name} has {what}, which {fmt} cannot express; "
                          f"export an OpenCV-compatible model (e.g. opencv5 or opencv8)")
    skew = model.get("skew")
    if skew != 0.0:
        raise ExportError(f"model has skew = {skew:g}, which {fmt} cannot express (OpenCV, ROS and COLMAP "
                          f"ignore or lack it); calibrate with skew fixed at 0 (the default)")


# ------------------------------------------------------------------------------------------ OpenCV
def opencv_yaml_text(model: CameraModel) -> str:
    """The OpenCV FileStorage YAML document :func:`export_camera` writes for ``"opencv-yaml"``.

    Written through ``cv2.FileStorage`` (in memory), so OpenCV reads it by construction: nodes
    ``image_width``, ``image_height``, ``camera_matrix`` (3×3), ``distortion_coefficients``
    (1×N, OpenCV order ``k1 k2 p1 p2 k3 [k4 k5 k6]``; N = 5, or 8 for rational models), then
    ``model`` (the sightline model name, so :func:`import_opencv_yaml` restores it exactly) and a
    ``provenance`` map. The ``fisheye`` model writes ``cv2.fisheye``'s 1×4 ``k1 k2 k3 k4`` and a
    ``distortion_model: fisheye`` node (read back as ``fisheye``).

    Parameters
    ----------
    model : CameraModel
        An OpenCV-compatible model (or ``fisheye``) with ``skew == 0``.

    Returns
    -------
    str
        The YAML text.
    """
    import cv2

    model = _camera_model(model)
    _check_exportable(model, "opencv-yaml")
    fs = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", int(model.image_size[0]))
    fs.write("image_height", int(model.image_size[1]))
    fs.write("camera_matrix", np.ascontiguousarray(model.K, dtype=np.float64))
    fs.write("distortion_coefficients", np.ascontiguousarray(model.opencv_distortion().reshape(1, -1), np.float64))
    if model.spec.opencv_fisheye_compatible:
        fs.write("distortion_model", "fisheye")
    fs.write("model", model.name)
    return _release_with_provenance(fs)


@checked(path="path")
@fill
def import_opencv_yaml(path) -> CameraModel:
    """Read a camera model from an OpenCV FileStorage file (YAML, XML or JSON).

    Reads ``camera_matrix`` (3×3), ``distortion_coefficients`` (any 1×N or N×1; absent means
    none), ``image_width`` and ``image_height`` — the nodes of OpenCV's calibration sample and of
    :func:`export_camera`. If a ``model`` node names a registered sightline model that holds every
    non-zero coefficient, that model is used; otherwise the coefficient count decides: 0 →
    ``pinhole``, 4 → ``radtan4``, 5 → ``opencv5``, 8 → ``opencv8``. A non-zero ``K[0, 1]`` becomes
    ``skew``. A ``distortion_model`` node ``fisheye`` (or ``equidistant``), or ``model: fisheye``,
    makes 4 coefficients ``cv2.fisheye``'s ``k1 k2 k3 k4`` (sightline ``fisheye``).

    %(path_in)s

    Returns
    -------
    CameraModel

    Raises
    ------
    FileFormatError
        The file is missing or unreadable, lacks a node, or has 12 (thin prism) or 14 (tilted
        sensor) coefficients, which are not supported yet.
    """
    import cv2

    path = Path(path)
    text = read_text(path, "OpenCV camera file")
    try:
        # in memory: OpenCV neither prints parse errors for files it cannot open nor sees odd paths
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
        ok, why = fs.isOpened(), ""
    except (cv2.error, SystemError) as exc:          # cv2 5.x wraps parse errors in SystemError
        m = re.search(r"'\((\d+)\): ([^'\n]*)", str(exc.__cause__ or exc))
        ok, why = False, f" (line {m.group(1)}: {m.group(2).strip()})" if m else ""
    if not ok:
        raise FileFormatError(f"{path} is not an OpenCV FileStorage file (YAML, XML or JSON){why}")
    try:
        def node(name):
            n = fs.getNode(name)
            return None if n.empty() or n.isNone() else n

        k_node = node("camera_matrix")
        if k_node is None:
            raise FileFormatError(f"{path} has no camera_matrix node")
        K = k_node.mat()
        if K is None or K.shape != (3, 3):
            raise FileFormatError(f"{path}: camera_matrix must be a 3x3 matrix, got "
                                  f"{'nothing' if K is None else 'x'.join(map(str, K.shape))}")
        K = K.astype(float)
        if not (K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1):
            raise FileFormatError(f"{path}: camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
        d_node = node("distortion_coefficients")
        D = np.zeros(0) if d_node is None else d_node.mat()
        D = np.zeros(0) if D is None else np.asarray(D, float).reshape(-1)
        sizes = []
        for key in ("image_width", "image_height"):
            n = node(key)
            if n is None or not n.isInt() and not n.isReal():
                raise FileFormatError(f"{path} has no {key}; OpenCV camera files need image_width and image_height")
            sizes.append(int(n.real()))
        name_node = node("model")
        named = name_node.string() if name_node is not None and name_node.isString() else None
        dm_node = node("distortion_model")
        dmodel = dm_node.string() if dm_node is not None and dm_node.isString() else None
    finally:
        fs.release()

    n = D.size
    if dmodel in ("fisheye", "equidistant") or named == "fisheye":
        return _fisheye_model(K, D, sizes, path)
    if dmodel is not None and dmodel not in ("plumb_bob", "rational_polynomial", "radtan", "opencv"):
        raise UnsupportedLensModelError(f"{path}: distortion_model {dmodel!r} is not one sightline reads "
                                        f"(fisheye, equidistant, plumb_bob, rational_polynomial)")
    if n == 12:
        raise FileFormatError(f"{path}: 12 distortion coefficients (OpenCV's thin-prism model) are not supported yet")
    if n == 14:
        raise FileFormatError(f"{path}: 14 distortion coefficients (OpenCV's tilted/thin-prism model) are not "
                              f"supported yet")
    by_count = {0: "pinhole", 4: "radtan4", 5: "opencv5", 8: "opencv8"}
    if n not in by_count:
        raise FileFormatError(f"{path}: {n} distortion coefficients; OpenCV uses 4, 5, 8, 12 or 14")
    values = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "skew": K[0, 1]}
    values.update(zip(OPENCV_DISTORTION_ORDER, D))
    name = by_count[n]
    if named in MODELS and named != name:
        holds = set(MODELS[named].param_names)
        if all(v == 0 or k in holds for k, v in values.items()):
            name = named
    try:
        return CameraModel(name, np.array([float(values.get(p, 0.0)) for p in MODELS[name].param_names]),
                           (sizes[0], sizes[1]))
    except SightlineError as exc:
        raise FileFormatError(f"{path}: {exc}") from None


def _fisheye_model(K, D, size, path) -> CameraModel:
    if D.size != 4:
        raise FileFormatError(f"{path}: a fisheye (equidistant) camera has 4 distortion coefficients k1 k2 k3 k4, "
                              f"got {D.size}")
    values = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "skew": K[0, 1]}
    values.update(zip(("k1", "k2", "k3", "k4"), D))
    try:
        return CameraModel("fisheye", np.array([float(values[p]) for p in MODELS["fisheye"].param_names]),
                           (int(size[0]), int(size[1])))
    except SightlineError as exc:
        raise FileFormatError(f"{path}: {exc}") from None


# ------------------------------------------------------------------------------------------ ROS
_PLAIN_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_./-]*$")


def ros_projection_matrix(model: CameraModel, alpha: float | None = None) -> np.ndarray:
    """The 3×4 ``projection_matrix`` of a monocular ROS ``camera_info``.

    Parameters
    ----------
    model : CameraModel
        An OpenCV-compatible model or ``fisheye``.
    alpha : float or None
        None: ``[K | 0]`` (the rectified image keeps ``K``). A number in [0, 1]: ``[K' | 0]`` with
        ``K' = cv2.getOptimalNewCameraMatrix(K, D, size, alpha)`` as ROS's own calibrator
        (``camera_calibration``) computes it — 0 keeps only valid pixels, 1 keeps every source
        pixel; for ``fisheye`` ``K' = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K,
        D, size, I, balance=alpha)``.

    Returns
    -------
    (3, 4) ndarray
    """
    model = _camera_model(model)
    K = model.K
    if alpha is None:
        return np.hstack([K, np.zeros((3, 1))])
    alpha = float(alpha)
    if not 0.0 <= alpha <= 1.0:
        raise ExportError(f"alpha must be in [0, 1] (0: only valid pixels, 1: every source pixel), got {alpha:g}")
    import cv2

    D = model.opencv_distortion().astype(np.float64)
    size = tuple(int(s) for s in model.image_size)
    if model.spec.opencv_fisheye_compatible:
        Kn = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D.reshape(4, 1), size, np.eye(3),
                                                                    balance=alpha)
    else:
        Kn, _ = cv2.getOptimalNewCameraMatrix(K, D, size, alpha)
    return np.hstack([np.asarray(Kn, float), np.zeros((3, 1))])


def ros_yaml_text(model: CameraModel, camera_name: str = "camera", alpha: float | None = None) -> str:
    """The ROS ``camera_info`` YAML of ``model``, laid out as ``camera_calibration_parsers`` writes it.

    Keys in ROS's order: ``image_width``, ``image_height``, ``camera_name``, ``camera_matrix``,
    ``distortion_model`` (``plumb_bob`` with 5 coefficients, ``rational_polynomial`` with 8,
    ``equidistant`` with ``cv2.fisheye``'s 4 for ``fisheye``), ``distortion_coefficients`` (1×N),
    ``rectification_matrix`` (identity) and ``projection_matrix`` (see
    :func:`ros_projection_matrix`: ``[K | 0]`` by default, or from ``alpha``).
    Matrices are ``{rows, cols, data}`` maps with ``data`` a flow list in row-major order. ROS
    shares OpenCV's pixel convention, so no shift is applied. A provenance comment comes first.

    Parameters
    ----------
    model : CameraModel
        An OpenCV-compatible model (or ``fisheye``) with ``skew == 0``.
    camera_name : str, default "camera"
        ROS's ``camera_name``.
    alpha : float or None
        The free scaling of the projection matrix (None: ``[K | 0]``).

    Returns
    -------
    str
    """
    model = _camera_model(model)
    _check_exportable(model, "ros")
    D = model.opencv_distortion()
    if model.spec.opencv_fisheye_compatible:
        dmodel = "equidistant"
    else:
        dmodel = "plumb_bob" if D.size <= 5 else "rational_polynomial"
    K = model.K
    P = ros_projection_matrix(model, alpha)
    name = camera_name if _PLAIN_NAME.match(camera_name) else '"' + camera_name.replace("\\", "\\\\").replace('"', '\\"') + '"'

    def matrix(key, m):
        m = np.atleast_2d(m)
        return (f"{key}:\n  rows: {m.shape[0]}\n  cols: {m.shape[1]}\n"
                f"  data: [{', '.join(_num(v) for v in m.reshape(-1))}]\n")

    return (f"# {_provenance_line()}\n"
            f"image_width: {int(model.image_size[0])}\n"
            f"image_height: {int(model.image_size[1])}\n"
            f"camera_name: {name}\n"
            + matrix("camera_matrix", K)
            + f"distortion_model: {dmodel}\n"
            + matrix("distortion_coefficients", D.reshape(1, -1))
            + matrix("rectification_matrix", np.eye(3))
            + matrix("projection_matrix", P))


#: ROS distortion_model -> (sightline model, coefficient names in the file's order)
ROS_DISTORTION_MODELS = {"plumb_bob": ("opencv5", OPENCV_DISTORTION_ORDER[:5]),
                         "rational_polynomial": ("opencv8", OPENCV_DISTORTION_ORDER),
                         "equidistant": ("fisheye", ("k1", "k2", "k3", "k4"))}


@fill
def is_ros_document(doc) -> bool:
    """Whether a decoded YAML document looks like a ROS ``camera_info`` file.

    %(yaml_document_test)s
    """
    return isinstance(doc, dict) and "camera_matrix" in doc and "distortion_model" in doc


@fill
def ros_from_document(doc, path="<camera_info>") -> tuple[CameraModel, dict]:
    """The camera model of a decoded ROS ``camera_info`` YAML, and its other entries.

    ``plumb_bob`` (5 coefficients; ROS also writes 4 or 0) reads as ``opencv5``,
    ``rational_polynomial`` (8) as ``opencv8``, ``equidistant`` (4) as ``fisheye``.

    %(yaml_document_path)s

    Returns
    -------
    model : CameraModel
    info : dict
        ``camera_name`` (str or None), ``projection_matrix`` and ``rectification_matrix`` (arrays).

    Raises
    ------
    UnsupportedLensModelError
        An unknown ``distortion_model``.
    FileFormatError
        A key is missing or malformed.
    """
    _require_keys(doc, ("image_width", "image_height", "camera_matrix", "distortion_model", "distortion_coefficients"),
                  f"{path} is not a ROS camera_info YAML", f"{path}: ROS camera_info lacks")

    def matrix(key, rows, cols=None):
        m = doc.get(key)
        data = m.get("data") if isinstance(m, dict) else None
        if not isinstance(data, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                 for x in data):
            raise FileFormatError(f"{path}: '{key}' must be a map with rows, cols and a list of numbers 'data'")
        a = np.array(data, float)
        if cols is not None and a.size != rows * cols:
            raise FileFormatError(f"{path}: '{key}' must have {rows * cols} numbers, got {a.size}")
        return a if cols is None else a.reshape(rows, cols)

    dmodel = doc["distortion_model"]
    if dmodel not in ROS_DISTORTION_MODELS:
        raise UnsupportedLensModelError(f"{path}: ROS distortion_model {dmodel!r} is not one sightline reads "
                                        f"({', '.join(ROS_DISTORTION_MODELS)})")
    name, order = ROS_DISTORTION_MODELS[dmodel]
    K = matrix("camera_matrix", 3, 3)
    D = matrix("distortion_coefficients", 1)
    if name == "opencv5" and D.size in (0, 4):
        D = np.concatenate([D, np.zeros(5 - D.size)])
    if D.size != len(order):
        raise FileFormatError(f"{path}: distortion_model {dmodel} takes {len(order)} coefficients, got {D.size}")
    sizes = []
    for key in ("image_width", "image_height"):
        v = doc[key]
        if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
            raise FileFormatError(f"{path}: '{key}' must be a positive integer, got {v!r}")
        sizes.append(v)
    if not (K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1 and K[0, 0] > 0 and K[1, 1] > 0):
        raise FileFormatError(f"{path}: camera_matrix must be [fx, s, cx, 0, fy, cy, 0, 0, 1], got {K.ravel().tolist()}")
    values = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "skew": K[0, 1]}
    values.update(zip(order, D))
    try:
        model = CameraModel(name, np.array([float(values.get(p, 0.0)) for p in MODELS[name].param_names]),
                            (sizes[0], sizes[1]))
    except SightlineError as exc:
        raise FileFormatError(f"{path}: {exc}") from None
    cname = doc.get("camera_name")
    info = {"camera_name": None if cname is None else str(cname),
            "projection_matrix": matrix("projection_matrix", 3, 4) if "projection_matrix" in doc else None,
            "rectification_matrix": matrix("rectification_matrix", 3, 3) if "rectification_matrix" in doc else None}
    return model, info


@checked(path="path")
@fill
def import_ros_yaml(path) -> CameraModel:
    """Read the camera model of a ROS ``camera_info`` YAML file (see :func:`ros_from_document`).

    %(path_in)s

    Returns
    -------
    CameraModel
    """
    from sightline.io._yaml_subset import loads

    return ros_from_document(loads(read_text(path, "ROS camera_info file"), str(path)), path)[0]


# ------------------------------------------------------------------------------------------ COLMAP
def colmap_camera_line(model: CameraModel, camera_id: int = 1) -> str:
    """The COLMAP ``cameras.txt`` line ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`` of ``model``.

    Pixel convention: COLMAP puts the image origin at the top-left *corner* of the image (the
    center of the top-left pixel is (0.5, 0.5)); sightline and OpenCV put it at the *center* of
    the top-left pixel. The principal point is therefore shifted on export:
    ``cx_colmap = cx + 0.5``, ``cy_colmap = cy + 0.5``; focal lengths and distortion are unchanged
    (COLMAP's distortion acts on normalized coordinates exactly as OpenCV's).

    Model mapping (the smallest COLMAP model that is exact):

    ===========================  ========================================================
    sightline                    COLMAP
    ===========================  ========================================================
    pinhole                      ``PINHOLE fx fy cx cy``
    radial1, fx == fy            ``SIMPLE_RADIAL f cx cy k1``
    radial2, fx == fy            ``RADIAL f cx cy k1 k2``
    radial1/radial2, fx != fy    ``OPENCV fx fy cx cy k1 k2 0 0`` (absent terms 0)
    radtan4; opencv5 with k3 = 0 ``OPENCV fx fy cx cy k1 k2 p1 p2``
    opencv5 with k3 != 0         ``FULL_OPENCV ... k1 k2 p1 p2 k3 0 0 0``
    opencv8                      ``FULL_OPENCV fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6``
    ===========================  ========================================================

    Parameters
    ----------
    model : CameraModel
        An OpenCV-compatible model with ``skew == 0``.
    camera_id : int, default 1
        COLMAP's camera id.

    Returns
    -------
    str
        One line, no newline.
    """
    model = _camera_model(model)
    _check_exportable(model, "colmap")
    d = model.as_dict()
    names = set(model.param_names)
    c = {k: d.get(k, 0.0) for k in OPENCV_DISTORTION_ORDER}
    fx, fy = d["fx"], d["fy"]
    cx, cy = d["cx"] + 0.5, d["cy"] + 0.5
    dist = names & set(OPENCV_DISTORTION_ORDER)
    if not dist:
        kind, params = "PINHOLE", [fx, fy, cx, cy]
    elif dist <= {"k1"} and fx == fy:
        kind, params = "SIMPLE_RADIAL", [fx, cx, cy, c["k1"]]
    elif dist <= {"k1", "k2"} and fx == fy:
        kind, params = "RADIAL", [fx, cx, cy, c["k1"], c["k2"]]
    elif dist & {"k4", "k5", "k6"} or c["k3"] != 0:
        kind, params = "FULL_OPENCV", [fx, fy, cx, cy] + [c[k] for k in OPENCV_DISTORTION_ORDER]
    else:
        kind, params = "OPENCV", [fx, fy, cx, cy, c["k1"], c["k2"], c["p1"], c["p2"]]
    w, h = model.image_size
    return " ".join([str(int(camera_id)), kind, str(int(w)), str(int(h))] + [repr(float(p)) for p in params])


def colmap_cameras_text(model: CameraModel, camera_id: int = 1) -> str:
    """A complete COLMAP ``cameras.txt`` with one camera (header comments, then the line).

    Parameters
    ----------
    model : CameraModel
    camera_id : int

    Returns
    -------
    str
    """
    return ("# Camera list with one line of data per camera:\n"
            "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
            "# Number of cameras: 1\n"
            f"# {_provenance_line()}; principal point shifted by +0.5 px to COLMAP's corner origin\n"
            f"{colmap_camera_line(model, camera_id)}\n")


# ------------------------------------------------------------------------------------------ entry
@fill
def export_camera(model: CameraModel, fmt: str, path, *, camera_name: str = "camera", camera_id: int = 1,
                  alpha: float | None = None) -> Path:
    """Write ``model`` in another tool's format, atomically.

    Parameters
    ----------
    model : CameraModel
        The model (a :class:`sightline.io.CameraFile` works too). It must be OpenCV-compatible
        and have ``skew == 0``.
    fmt : {"opencv-yaml", "ros", "colmap", "mrcal", "kalibr"}
        ``opencv-yaml``: OpenCV FileStorage YAML (see :func:`opencv_yaml_text`);
        ``ros``: ROS camera_info YAML (see :func:`ros_yaml_text`);
        ``colmap``: COLMAP ``cameras.txt`` (see :func:`colmap_camera_line` for the model mapping
        and the +0.5 px principal-point shift to COLMAP's pixel convention);
        ``mrcal``: an mrcal ``.cameramodel`` (:mod:`sightline.io.mrcal_file`);
        ``kalibr``: a Kalibr camchain YAML with one camera (:mod:`sightline.io.kalibr_file`).
    path : str or os.PathLike
        Where to write; missing folders are created.
    camera_name : str, default "camera"
        ROS ``camera_name``.
    camera_id : int, default 1
        COLMAP camera id.
    alpha : float, optional
        ROS: the projection matrix from ``cv2.getOptimalNewCameraMatrix`` with this free scaling
        (see :func:`ros_projection_matrix`); default ``[K | 0]``.

    %(returns_path_written)s

    Raises
    ------
    ExportError
        Unknown format, or a model the format cannot express (non-zero skew, tilt, ...).
    """
    model = _camera_model(model)
    if alpha is not None and fmt != "ros":
        raise ExportError(f"alpha applies to the ros format only, not {fmt}")
    if fmt == "opencv-yaml":
        text = opencv_yaml_text(model)
    elif fmt == "ros":
        text = ros_yaml_text(model, camera_name, alpha)
    elif fmt == "mrcal":
        from sightline.io.mrcal_file import mrcal_text

        text = mrcal_text(model)
    elif fmt == "kalibr":
        from sightline.io.kalibr_file import kalibr_text

        text = kalibr_text(model)
    elif fmt == "colmap":
        text = colmap_cameras_text(model, camera_id)
    else:
        raise ExportError(f"unknown export format {fmt!r}; choose one of {', '.join(EXPORT_FORMATS)}")
    return atomic_write_text(path, text)
