"""The native camera file, ``"schema": "sightline.camera/1"``.

Layout (keys in this order; optional ones are left out when there is nothing to say)::

    {"schema": "sightline.camera/1",
     "model": "opencv5",
     "image_size": [640, 480],
     "parameters": {"fx": 800.0, "fy": 800.0, "cx": 319.5, ...},     # in the model's order
     "std": {"fx": 0.21, ...},                                        # 1-sigma, same units
     "rms_px": 0.12,
     "views": [{"name": "view_000.png", "R_cam_target": [rx, ry, rz],
                "t_cam_target": [tx, ty, tz], "rms_px": 0.11}, ...],
     "covariance": {"names": ["fx", ...], "matrix": [[...], ...]},
     "pose_covariance": {"form": "gain-conditional/1", "names": ["rx", ..., "tz"],
                         "intrinsics": ["fx", ...], "sigma_px": 0.11, "noise_px": 0.05,
                         "views": [{"gain": [[...6 x n]], "conditional": [[...6 x 6]]}, ...]},
     ...extra keys (target, fixed parameters, settings)...,
     "provenance": {"software": "sightline 0.1.0", "command": "...", "time": "..."}}

Conventions: pixel (0, 0) is the center of the top-left pixel; a view's pose maps target
points into the camera, ``X_cam = R(R_cam_target) X_target + t_cam_target``, with the rotation
stored as a rotation vector (radians) and ``t`` in the target's length unit (mm by default).
``pose_covariance`` (optional; files of older versions lack it) is how the poses' uncertainty is
coupled to the intrinsics, per view, as :mod:`sightline.calibrate.uncertainty` defines it: to
first order ``δpose_k = −gain_k δintrinsics + e_k`` with ``Cov(e_k) = conditional_k`` (6×6; mm and
rad), the ``e_k`` independent; with ``covariance`` it is the full covariance of intrinsics and poses.
JSON has no NaN: a non-finite standard deviation, rms or covariance entry (an unobservable
parameter) is written as ``null`` and read back as NaN.

The writer is canonical (fixed key order, parameters in the model's order, floats written
exactly, indented, atomic). The reader is tolerant: it ignores keys it does not know, accepts a
bare :meth:`sightline.models.CameraModel.to_dict` (no ``schema``), accepts ``rvec``/``tvec``/``rms``
as spellings of the pose and rms keys, and lets a missing ``skew`` default to 0. Anything else
that is wrong raises :class:`sightline.errors.FileFormatError` with the file name and what to fix.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sightline.errors import FileFormatError, ModelError, ShapeError
from sightline.geometry.pose import POSE_COLUMNS
from sightline.io._jsonfile import collector_paused, finite_or_none, finite_rows, load_json, none_to_nan
from sightline.io.atomic import atomic_write_json
from sightline.io.atomic import provenance as _provenance
from sightline.models import MODELS, CameraModel
from sightline.geometry.arrays import checked, real_array

SCHEMA = "sightline.camera/1"

#: top-level keys the writer owns; ``extra`` may not override them
RESERVED_KEYS = ("schema", "model", "image_size", "parameters", "std", "rms_px", "views", "covariance",
                 "provenance", "pose_covariance")

#: parameters a file may leave out, with the value they then take
_OPTIONAL_PARAMS = {"skew": 0.0}


@dataclass(frozen=True, eq=False)
class CameraView:
    """The pose of the target in one calibration view, and that view's rms.

    Parameters
    ----------
    name : str
        The view's (image) name.
    R_cam_target : (3,) ndarray
        Rotation vector (radians) of the rotation from the target frame to the camera frame.
    t_cam_target : (3,) ndarray
        Position of the target origin in the camera frame, in the target's unit (mm).
    rms_px : float or None
        Root-mean-square reprojection error of the view in pixels (None if unknown).
    """

    name: str
    R_cam_target: np.ndarray
    t_cam_target: np.ndarray
    rms_px: float | None = None

    def __post_init__(self):
        for key in ("R_cam_target", "t_cam_target"):
            a = np.array(real_array(getattr(self, key), f"view {self.name!r}: {key}")).reshape(-1)
            if a.shape != (3,):
                raise ShapeError(f"view {self.name!r}: {key} must have 3 values, got {a.size}")
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        object.__setattr__(self, "name", str(self.name))
        if self.rms_px is not None:
            object.__setattr__(self, "rms_px", float(self.rms_px))

    @property
    def rvec(self) -> np.ndarray:
        """Alias of :attr:`R_cam_target` (a rotation vector)."""
        return self.R_cam_target

    @property
    def tvec(self) -> np.ndarray:
        """Alias of :attr:`t_cam_target`."""
        return self.t_cam_target

    @property
    def rms(self) -> float | None:
        """Alias of :attr:`rms_px`."""
        return self.rms_px

    def to_dict(self) -> dict:
        """The file form of the view.

        Returns
        -------
        dict
            ``{"name", "R_cam_target", "t_cam_target"[, "rms_px"]}``.
        """
        d = {"name": self.name, "R_cam_target": self.R_cam_target.tolist(), "t_cam_target": self.t_cam_target.tolist()}
        if self.rms_px is not None:
            d["rms_px"] = finite_or_none(self.rms_px)
        return d


@dataclass(frozen=True, eq=False)
class CameraFile:
    """What :func:`read_camera` returns.

    Parameters
    ----------
    model : CameraModel
        The camera model.
    std : dict[str, float]
        Standard deviations by parameter name (NaN where the file says ``null``); empty if none.
    rms : float or None
        Overall rms reprojection error in pixels.
    views : tuple[CameraView, ...]
        Per-view poses and rms; empty if none.
    covariance : dict or None
        ``{"names": tuple[str, ...], "matrix": (n, n) ndarray}`` or None.
    provenance : dict or None
        The file's provenance entry.
    extra : dict
        Top-level keys other than those above (target, fixed parameters, settings, ...).
    raw : dict
        The whole decoded JSON document.
    path : Path or None
        The file that was read.
    pose_covariance : dict or None
        ``{"form", "names", "intrinsics": tuple, "sigma_px": float, "noise_px": float or None,
        "gain": (V, 6, n) ndarray, "conditional": (V, 6, 6) ndarray}`` or None (an older file).
    """

    model: CameraModel
    std: dict = field(default_factory=dict)
    rms: float | None = None
    views: tuple = ()
    covariance: dict | None = None
    provenance: dict | None = None
    extra: dict = field(default_factory=dict)
    raw: dict = field(default_factory=dict)
    path: Path | None = None
    pose_covariance: dict | None = None


# ------------------------------------------------------------------------------------------ writing
def _as_view(v) -> CameraView:
    if isinstance(v, CameraView):
        return v
    if not isinstance(v, dict):
        raise ShapeError(f"per_view entries must be dicts with name, rvec, tvec[, rms]; got {type(v).__name__}")

    def pick(*keys, required=True):
        for k in keys:
            if k in v and v[k] is not None:
                return v[k]
        if required:
            raise ShapeError(f"per_view entry {v.get('name', '?')!r} lacks {' / '.join(keys)}")
        return None

    return CameraView(str(pick("name")), pick("rvec", "R_cam_target"), pick("tvec", "t_cam_target"),
                      pick("rms", "rms_px", required=False))


_VIEW_KEYS = frozenset(("name", "rvec", "tvec", "rms"))


def _view_documents(views: list):
    """The file form of ``per_view`` entries (a list) as :func:`sightline.io.results.view_entries` makes them (dicts of
    ``name``, ``rvec``, ``tvec``, ``rms``), each pose converted once for all views; or None for any other
    form (other spellings, CameraView objects, a missing or None value, a pose of another shape), which
    :class:`CameraView` then checks view by view."""
    if not views or not all(type(v) is dict and v.keys() == _VIEW_KEYS for v in views):
        return None
    if any(v["name"] is None or v["rvec"] is None or v["tvec"] is None for v in views):
        return None
    try:
        R = np.asarray([v["rvec"] for v in views])
        t = np.asarray([v["tvec"] for v in views])
    except (TypeError, ValueError):
        return None
    if R.shape != (len(views), 3) or t.shape != R.shape or R.dtype.kind not in "biuf" or t.dtype.kind not in "biuf":
        return None
    out = []
    for v, r, tv in zip(views, R.astype(float).tolist(), t.astype(float).tolist()):
        d = {"name": str(v["name"]), "R_cam_target": r, "t_cam_target": tv}
        if v["rms"] is not None:
            d["rms_px"] = finite_or_none(float(v["rms"]))
        out.append(d)
    return out


def camera_document(model: CameraModel, *, std=None, rms=None, per_view=None, covariance=None, extra=None,
                    provenance=True, pose_covariance=None) -> dict:
    """The canonical JSON document :func:`write_camera` writes (see the module docs for the layout).

    Parameters are those of :func:`write_camera`.

    Parameters
    ----------
    model : CameraModel
        The model whose name, image size and parameter values head the document.
    std, rms, per_view, covariance, extra, provenance, pose_covariance
        As in :func:`write_camera` (``std`` keys must be parameters of ``model``; ``covariance`` must be
        square over its names; ``extra`` may not reuse a reserved key).

    Raises
    ------
    ModelError
        ``model`` is not a :class:`CameraModel`, or ``std`` names a parameter it lacks.
    ShapeError
        A malformed ``per_view`` entry, ``covariance`` or ``pose_covariance``.
    ValueError
        ``extra`` sets one of the file's own keys.

    Returns
    -------
    dict
        A JSON-serialisable dict (only Python floats, ints, strings, lists, dicts and None).
    """
    if not isinstance(model, CameraModel):
        raise ModelError(f"expected a CameraModel, got {type(model).__name__}")
    names = model.param_names
    doc = {"schema": SCHEMA, "model": model.name, "image_size": [int(s) for s in model.image_size],
           "parameters": model.as_dict()}
    if std:
        unknown = [k for k in std if k not in names]
        if unknown:
            raise ModelError(f"std names parameter(s) {unknown} that model {model.name!r} lacks; "
                             f"it has {' '.join(names)}")
        doc["std"] = {k: finite_or_none(std[k]) for k in names if k in std}
    if rms is not None:
        doc["rms_px"] = finite_or_none(rms)
    if per_view is not None:
        per_view = list(per_view)                   # read once (an iterator too), by either way below
        doc["views"] = _view_documents(per_view)
        if doc["views"] is None:                    # view by view, with the message naming a bad one
            doc["views"] = [_as_view(v).to_dict() for v in per_view]
    if covariance is not None:
        try:
            cnames = [str(n) for n in covariance["names"]]
            mat = np.asarray(covariance["matrix"], dtype=float)
        except (KeyError, TypeError) as exc:
            raise ShapeError(f"covariance must be {{'names': [...], 'matrix': [[...]]}}: missing {exc}") from None
        if not cnames and mat.size == 0:            # every intrinsic fixed: [] is the 0x0 matrix
            mat = mat.reshape(0, 0)
        if mat.shape != (len(cnames), len(cnames)):
            raise ShapeError(f"covariance matrix must be {len(cnames)}x{len(cnames)} for its {len(cnames)} names, "
                             f"got shape {mat.shape}")
        doc["covariance"] = {"names": cnames,
                             "matrix": finite_rows(mat)}
    if pose_covariance is not None:
        doc["pose_covariance"] = _pose_covariance_document(pose_covariance, doc.get("views"), doc.get("covariance"))
    if extra:
        clash = [k for k in extra if k in RESERVED_KEYS]
        if clash:
            raise ValueError(f"extra may not set the camera file's own key(s) {clash}")
        doc.update(extra)
    if provenance is True:
        doc["provenance"] = _provenance()
    elif isinstance(provenance, dict):
        doc["provenance"] = dict(provenance)
    return doc


def write_camera(path, model: CameraModel, *, std=None, rms=None, per_view=None, covariance=None, extra=None,
                 provenance=True, pose_covariance=None) -> Path:
    """Write a ``sightline.camera/1`` file, atomically (temporary file + rename).

    Parameters
    ----------
    path : str or os.PathLike
        Where to write; missing folders are created.
    model : CameraModel
        The camera model.
    std : dict[str, float], optional
        1-sigma standard deviations by parameter name (a subset of ``model.param_names``).
    rms : float, optional
        Overall rms reprojection error in pixels.
    per_view : sequence, optional
        One entry per view: a dict ``{"name", "rvec", "tvec", "rms"}`` (``rvec`` the rotation
        vector of ``R_cam_target``, ``tvec`` = ``t_cam_target``; ``rms`` optional; the spellings
        ``R_cam_target``/``t_cam_target``/``rms_px`` work too) or a :class:`CameraView`.
    covariance : dict, optional
        ``{"names": [...], "matrix": [[...]]}``, an (n, n) matrix over the named parameters.
    extra : dict, optional
        More top-level keys (target, fixed parameters, calibration settings); JSON-serialisable
        (numpy arrays are fine). They may not override the file's own keys.
    provenance : bool or dict, default True
        True adds a fresh provenance entry (version, command line, time); a dict is written as
        given; False writes none.
    pose_covariance : dict, optional
        ``{"names": 6 pose columns, "intrinsics": [...], "sigma_px", "noise_px", "views": [{"gain": 6×n,
        "conditional": 6×6}, ...]}`` (:meth:`sightline.calibrate.uncertainty.SolveCovariance.to_dict`),
        one entry per view of ``per_view`` and over the names of ``covariance``.

    Returns
    -------
    Path
        The path written.

    Examples
    --------
    >>> import tempfile, os
    >>> from sightline.models import CameraModel
    >>> cam = CameraModel.create("pinhole", (640, 480), fx=800.0, fy=800.0)
    >>> p = os.path.join(tempfile.mkdtemp(), "camera.json")
    >>> _ = write_camera(p, cam, rms=0.1)
    >>> read_camera(p).model == cam
    True
    """
    # the document and its text (tens of thousands of small lists at hundreds of views) hold no
    # reference cycles: the cycle collector, which would scan them again and again, is paused meanwhile
    with collector_paused():
        doc = camera_document(model, std=std, rms=rms, per_view=per_view, covariance=covariance, extra=extra,
                              provenance=provenance, pose_covariance=pose_covariance)
        return atomic_write_json(path, doc)


def _pose_covariance_views(entries, n):
    """The ``views`` of a pose-covariance block in one conversion each way (what the loop of
    :func:`_pose_covariance_document` makes of them), or None where that loop must look view by view:
    entries of other shapes (a flat gain among them), a non-finite value, nothing to convert."""
    if not n or not entries:
        return None
    try:
        G = np.asarray([e["gain"] for e in entries], float)
        C = np.asarray([e["conditional"] for e in entries], float)
    except (KeyError, TypeError, ValueError):
        return None
    if G.shape != (len(entries), 6, n) or C.shape != (len(entries), 6, 6) \
            or not (np.isfinite(G).all() and np.isfinite(C).all()):
        return None
    return [{"gain": g, "conditional": c} for g, c in zip(G.tolist(), C.tolist())]


def _pose_covariance_document(pc, views, covariance) -> dict:
    """Check and normalise a ``pose_covariance`` block for writing."""
    try:
        inames = [str(n) for n in pc["intrinsics"]]
        entries = list(pc["views"])
        sigma = pc["sigma_px"]
    except (KeyError, TypeError) as exc:
        raise ShapeError(f"pose_covariance must have intrinsics, sigma_px and views: missing {exc}") from None
    if covariance is None or list(covariance["names"]) != inames:
        raise ShapeError("pose_covariance needs the covariance of the same intrinsics "
                         f"({inames}) in the file")
    if views is None or len(views) != len(entries):
        raise ShapeError(f"pose_covariance has {len(entries)} views; the file must have as many poses "
                         f"(got {0 if views is None else len(views)})")
    n = len(inames)
    out = _pose_covariance_views(entries, n)
    if out is None:                                 # view by view, with the message naming a bad one
        out = []
        for i, e in enumerate(entries):
            g = np.asarray(e["gain"], float).reshape(6, n) if n else np.zeros((6, 0))
            c = np.asarray(e["conditional"], float)
            if c.shape != (6, 6):
                raise ShapeError(f"pose_covariance view {i}: conditional must be 6x6, got {c.shape}")
            out.append({"gain": finite_rows(g), "conditional": finite_rows(c)})
    noise = pc.get("noise_px")
    return {"form": str(pc.get("form", "gain-conditional/1")), "names": list(POSE_COLUMNS), "intrinsics": inames,
            "sigma_px": finite_or_none(float(sigma)), "noise_px": None if noise is None else finite_or_none(float(noise)),
            "views": out}


# ------------------------------------------------------------------------------------------ reading
def _number(x, where: str, path) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise FileFormatError(f"{path}: {where} must be a number, got {x!r}")
    return float(x)


def _vector3(x, where: str, path) -> np.ndarray:
    if not isinstance(x, (list, tuple)) or len(x) != 3:
        raise FileFormatError(f"{path}: {where} must be a list of 3 numbers, got {x!r}")
    return np.array([_number(v, where, path) for v in x])


def _model_from(d: dict, path) -> CameraModel:
    name = d.get("model")
    if not isinstance(name, str):
        raise FileFormatError(f"{path}: \"model\" must be a model name such as \"opencv5\", got {name!r}")
    if name not in MODELS:
        raise FileFormatError(f"{path}: unknown camera model {name!r}; known: {', '.join(MODELS)}")
    names = MODELS[name].param_names
    size = d.get("image_size")
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, (int, float)) and not isinstance(s, bool) and s > 0 and float(s).is_integer()
                       for s in size)):
        raise FileFormatError(f"{path}: \"image_size\" must be [width, height] in pixels, got {size!r}")
    params = d.get("parameters")
    if not isinstance(params, dict):
        raise FileFormatError(f"{path}: \"parameters\" must be an object of name: value pairs, got {params!r}")
    unknown = [k for k in params if k not in names]
    if unknown:
        raise FileFormatError(f"{path}: model {name} has no parameter(s) {', '.join(unknown)} "
                              f"(it has {' '.join(names)}); is \"model\" right?")
    values = []
    for n in names:
        if n not in params:
            if n in _OPTIONAL_PARAMS:
                values.append(_OPTIONAL_PARAMS[n])
                continue
            raise FileFormatError(f"{path}: model {name} needs parameter {n}")
        values.append(_number(params[n], f"parameter {n}", path))
    for n in ("fx", "fy"):                           # a zero or negative focal length projects nothing sensible
        if n in names and not values[names.index(n)] > 0:
            raise FileFormatError(f"{path}: {n} must be a positive focal length in pixels, "
                                  f"got {values[names.index(n)]:g}")
    try:
        return CameraModel(name, np.array(values), (int(size[0]), int(size[1])))
    except ModelError as exc:
        raise FileFormatError(f"{path}: {exc}") from None


def _views_from(views, path) -> tuple:
    if not isinstance(views, list):
        raise FileFormatError(f"{path}: \"views\" must be a list, got {type(views).__name__}")
    out = []
    for i, v in enumerate(views):
        if not isinstance(v, dict):
            raise FileFormatError(f"{path}: views[{i}] must be an object, got {v!r}")
        name = str(v.get("name", f"view {i}"))
        r = v.get("R_cam_target", v.get("rvec"))
        t = v.get("t_cam_target", v.get("tvec"))
        if r is None or t is None:
            raise FileFormatError(f"{path}: view {name!r} needs R_cam_target and t_cam_target")
        rms_key = "rms_px" if "rms_px" in v else "rms" if "rms" in v else None
        if rms_key is None:
            rms = None                                   # not given
        elif v[rms_key] is None:
            rms = float("nan")                           # written as null: not finite
        else:
            rms = _number(v[rms_key], f"view {name!r} rms_px", path)
        out.append(CameraView(name, _vector3(r, f"view {name!r} R_cam_target", path),
                              _vector3(t, f"view {name!r} t_cam_target", path), rms))
    return tuple(out)


def _covariance_from(c, path) -> dict:
    if not isinstance(c, dict) or "names" not in c or "matrix" not in c:
        raise FileFormatError(f"{path}: \"covariance\" must be {{\"names\": [...], \"matrix\": [[...]]}}")
    names = tuple(str(n) for n in c["names"])
    try:
        mat = np.array([[none_to_nan(x) for x in row] for row in c["matrix"]], dtype=float)
    except (TypeError, ValueError):
        raise FileFormatError(f"{path}: covariance matrix must be a list of rows of numbers") from None
    if not names and mat.size == 0:                  # written by a calibration with every intrinsic fixed
        mat = mat.reshape(0, 0)
    if mat.shape != (len(names), len(names)):
        raise FileFormatError(f"{path}: covariance matrix must be {len(names)}x{len(names)} for its names, "
                              f"got {'x'.join(map(str, mat.shape))}")
    return {"names": names, "matrix": mat}


def _pose_covariance_from(c, n_views, path) -> dict:
    bad = FileFormatError(f"{path}: \"pose_covariance\" must be {{\"intrinsics\": [...], \"sigma_px\": s, "
                          f"\"views\": [{{\"gain\": 6 x n, \"conditional\": 6 x 6}}, ...]}}")
    if not isinstance(c, dict) or not isinstance(c.get("views"), list) or not isinstance(c.get("intrinsics"), list):
        raise bad
    names = tuple(str(n) for n in c["intrinsics"])
    n = len(names)
    if len(c["views"]) != n_views:
        raise FileFormatError(f"{path}: \"pose_covariance\" has {len(c['views'])} views but \"views\" has {n_views}")
    try:
        gain = np.array([[[none_to_nan(x) for x in row] for row in v["gain"]] for v in c["views"]], dtype=float)
        cond = np.array([[[none_to_nan(x) for x in row] for row in v["conditional"]] for v in c["views"]], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise bad from None
    gain = gain.reshape(n_views, 6, n) if gain.size == 6 * n * n_views else gain
    if gain.shape != (n_views, 6, n) or cond.shape != (n_views, 6, 6):
        raise FileFormatError(f"{path}: \"pose_covariance\": each view needs a 6x{n} gain and a 6x6 conditional")
    sigma = c.get("sigma_px")
    noise = c.get("noise_px")
    return {"form": str(c.get("form", "")), "names": tuple(str(x) for x in c.get("names", POSE_COLUMNS)),
            "intrinsics": names, "sigma_px": none_to_nan(None if sigma is None else _number(sigma, "sigma_px", path)),
            "noise_px": None if noise is None else _number(noise, "noise_px", path), "gain": gain,
            "conditional": cond}


@checked(d="dict")
def camera_from_document(d: dict, path="<camera>") -> CameraFile:
    """Decode a camera document (the parsed JSON of a camera file); see :func:`read_camera`.

    Parameters
    ----------
    d : dict
        The parsed document.
    path : str
        The file's name, for messages.

    Returns
    -------
    CameraFile
    """
    if "schema" in d:
        schema = d["schema"]
        if schema != SCHEMA:
            if isinstance(schema, str) and schema.startswith("sightline.observations"):
                raise FileFormatError(f"{path} is an observations file ({schema}), not a camera file")
            if isinstance(schema, str) and schema.startswith("sightline.camera/"):
                raise FileFormatError(f"{path}: unknown schema {schema!r}; this sightline reads {SCHEMA} "
                                      f"(a newer sightline wrote it?)")
            raise FileFormatError(f"{path}: unknown schema {schema!r}; expected {SCHEMA}")
    elif "model" not in d or "parameters" not in d:
        raise FileFormatError(f"{path} is not a sightline camera file (no \"schema\": \"{SCHEMA}\", "
                              f"and no \"model\" with \"parameters\")")
    model = _model_from(d, path)
    std = d.get("std") or {}
    if not isinstance(std, dict):
        raise FileFormatError(f"{path}: \"std\" must be an object of name: value pairs")
    std = {str(k): none_to_nan(None if v is None else _number(v, f"std of {k}", path)) for k, v in std.items()}
    rms_key = "rms_px" if "rms_px" in d else "rms" if "rms" in d else None
    if rms_key is None:
        rms = None
    else:
        rms = none_to_nan(None if d[rms_key] is None else _number(d[rms_key], "rms_px", path))
    views = _views_from(d["views"], path) if d.get("views") is not None else ()
    cov = _covariance_from(d["covariance"], path) if d.get("covariance") is not None else None
    prov = d.get("provenance") if isinstance(d.get("provenance"), dict) else None
    pose_cov = (_pose_covariance_from(d["pose_covariance"], len(views), path)
                if d.get("pose_covariance") is not None else None)
    extra = {k: v for k, v in d.items() if k not in RESERVED_KEYS and k != "rms"}
    return CameraFile(model=model, std=std, rms=rms, views=views, covariance=cov, provenance=prov, extra=extra,
                      raw=d, path=Path(path) if not str(path).startswith("<") else None, pose_covariance=pose_cov)


@checked(path="path")
def read_camera(path) -> CameraFile:
    """Read a camera file (``sightline.camera/1``, or a bare ``CameraModel.to_dict()``), or another tool's.

    The file's suffix decides (this is the one place camera files are read, so every verb that
    takes one accepts them all): ``.cameramodel`` is an mrcal model
    (:func:`sightline.io.mrcal_file.read_mrcal`); ``.yaml``/``.yml``/``.xml`` is an OpenCV
    FileStorage file (``%YAML:1.0`` header or ``!!opencv-matrix`` nodes, or XML:
    :func:`sightline.io.exports.import_opencv_yaml`), a Kalibr camchain (a ``cam0`` map: its
    first camera, :mod:`sightline.io.kalibr_file`) or a ROS ``camera_info``
    (:func:`sightline.io.exports.ros_from_document`); anything else is sightline JSON. A foreign
    file gives a :class:`CameraFile` with only ``model``, ``path``, ``raw`` and ``extra``
    (``{"format": ...}`` and what the format adds, such as ROS's ``camera_name``).

    Parameters
    ----------
    path : str or os.PathLike
        The camera file.

    Returns
    -------
    CameraFile
        The model with its standard deviations, rms, per-view poses, covariance, provenance and
        any other keys (``extra``).

    Raises
    ------
    FileFormatError
        The file is missing, not JSON, of another schema, names an unknown model, lacks a
        parameter, or has a malformed entry; the message names the file and the problem.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".cameramodel":
        from sightline.io.mrcal_file import mrcal_from_document, read_mrcal_document

        raw = read_mrcal_document(path)
        return CameraFile(model=mrcal_from_document(raw, path), raw=raw, extra={"format": "mrcal"}, path=Path(path))
    if suffix in (".yaml", ".yml", ".xml"):
        return _read_yaml_camera(path)
    return camera_from_document(load_json(path, "camera file"), path)


def _read_yaml_camera(path) -> CameraFile:
    from sightline.io._jsonfile import read_text
    from sightline.io._yaml_subset import loads
    from sightline.io.exports import import_opencv_yaml, is_ros_document, ros_from_document
    from sightline.io.kalibr_file import is_kalibr_document, kalibr_from_document

    path = Path(path)
    text = read_text(path, "camera file")
    if path.suffix.lower() == ".xml" or text.lstrip().startswith("%YAML:1.0") or "!!opencv-matrix" in text:
        return CameraFile(model=import_opencv_yaml(path), extra={"format": "opencv-yaml"}, path=path)
    doc = loads(text, str(path))
    if is_kalibr_document(doc):
        cams = kalibr_from_document(doc, path)
        return CameraFile(model=cams[0].model, raw=doc, path=path,
                          extra={"format": "kalibr", "cameras": [c.name for c in cams]})
    if is_ros_document(doc):
        model, info = ros_from_document(doc, path)
        return CameraFile(model=model, raw=doc, path=path, extra={"format": "ros", **info})
    raise FileFormatError(f"{path} is neither an OpenCV FileStorage file, a Kalibr camchain (cam0 with "
                          f"camera_model) nor a ROS camera_info (camera_matrix, distortion_model)")
