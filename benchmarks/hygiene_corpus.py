"""A fresh bad-input corpus over every ``sightline`` verb (issue 15's "Done when").

Builds small valid inputs of every kind once, then runs every leaf verb of ``sightline --help``
(:data:`sightline.cli.VERB_MODULES`) in-process on cases of the kinds issue 15 lists and checks
the contract of each:

* bad input (missing / empty / corrupt / wrong-schema / wrong-type files, a folder where a file is
  meant and the reverse, NaN / Inf / negative / huge option values, an output that resolves to an
  input by another spelling, through a symlinked folder or inside an input folder, an output
  under a file, degenerate data): exit 2, exactly one stderr line starting ``error:`` (the last
  one) that names the file or option, no traceback, no ``libpng`` / OpenCV lines, every file that
  was there before with the same bytes and mtime, and no new file or folder;
* values that may be legal (zero, negative, huge) and degenerate data: exit 0, or the bad-input
  contract above; never exit 1 and never a traceback; a JSON output never holds NaN / Infinity;
* good runs (umask 022, ``SOURCE_DATE_EPOCH`` set): exit 0, every new file mode 0644 (folders
  0755), and a second run in a fresh copy of the same folder writes identical bytes.

The cases are generated from the verbs' click parameters (every typed numeric option) and a
table of each verb's input slots, so a new verb or option joins the corpus by a line in
:data:`VERBS`. ``tests/test_hygiene_corpus.py`` runs the CI-sized subset (``--size ci``).

Usage::

    PYTHONPATH=src python benchmarks/hygiene_corpus.py [--size full|ci] [--verb NAME ...] [--json out.json]
        [--list] [-v]

Prints one line per failing case and a summary ``N cases, F failures``; exit code 1 if any case fails.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import io
import json
import os
import shutil
import stat
import sys
import tempfile
import time
from pathlib import Path

EPOCH = "1700000000"
CHESS = "checkerboard:9x6:30"


# ---------------------------------------------------------------------------------------- fixtures
def build_fixtures(root) -> Path:
    """Write the valid inputs of every kind into ``root`` (a few seconds).

    Parameters
    ----------
    root : path-like
        An empty or missing folder.

    Returns
    -------
    Path
        ``root``.
    """
    import numpy as np

    from sightline.cli import main
    from sightline.geometry import Pose
    from sightline.io import write_camera, write_observations, write_ply
    from sightline.io.laser_file import laser_sensor_document
    from sightline.io.rig_file import write_rig
    from sightline.models import PosedCamera
    from sightline.models.laser import LaserSensor
    from sightline.synth import default_camera, default_target, synthetic_observations
    from sightline.synth.views import random_views
    from sightline.targets.fringe_patterns import PatternSet

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    cam, target = default_camera(), default_target()
    views = random_views(cam, target, 6, seed=11)
    obs, _ = synthetic_observations(cam, target, views, noise=0.1, seed=11)
    write_observations(root / "obs.json", obs)
    shifted = [Pose.from_rvec(v.rvec, np.asarray(v.t, float) + [-40.0, 0.0, 0.0]) for v in views]
    obs_r, _ = synthetic_observations(cam, target, shifted, noise=0.1, seed=12)
    write_observations(root / "obsR.json", obs_r)
    write_camera(root / "truth-cam.json", cam)
    R = np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]])
    write_rig(root / "rig.json", [PosedCamera(cam, Pose.identity(), "a"), PosedCamera(cam, Pose(R, [0, 0, 100.0]), "b")])
    sensor = LaserSensor(cam, np.array([0, 0.6, 0.8]), -300.0, {"fx": 0.5},
                         {"normal": np.zeros(3), "normal_deg": 0.01, "offset": 0.02, "method": "fit"}, "standard")
    (root / "sensor.json").write_text(json.dumps(laser_sensor_document(sensor), default=list))
    _lines_file(root / "lines.json")
    (root / "patterns.json").write_text(json.dumps(PatternSet(64, 32).to_dict()))
    write_ply(root / "cloud.ply", np.arange(12.0).reshape(4, 3))
    # Tsai's point file: three planes of a known camera, "xw yw zw Xf Yf" per line
    g = np.stack(np.meshgrid(np.arange(0, 50.0, 10), np.arange(0, 50.0, 10)), -1).reshape(-1, 2)
    pw = np.vstack([np.c_[g, np.full(len(g), z)] for z in (0.0, 20.0, 40.0)])
    uv = cam.project(pw, np.array([0.3, -0.2, 0.05]), np.array([-20.0, -20.0, 400.0]))
    (root / "points.txt").write_text("".join(f"{a:.4f} {b:.4f} {c:.4f} {u:.4f} {v:.4f}\n"
                                             for (a, b, c), (u, v) in zip(pw, uv)))
    # a small Gray-code capture (decode)
    import cv2

    from sightline.detect.graycode import graycode_patterns

    (root / "gc").mkdir(exist_ok=True)
    for i, p in enumerate(graycode_patterns((100, 60))):
        cv2.imwrite(str(root / "gc" / f"graycode_{i:02d}.png"),
                    cv2.resize(p, (70, 50), interpolation=cv2.INTER_NEAREST) // 2 + 20)
    quiet = contextlib.redirect_stderr(io.StringIO())
    with quiet, contextlib.redirect_stdout(io.StringIO()), _cwd(root):
        steps = [["synth", "checkerboard", "--out", "sc", "--views", "2", "--supersample", "1", "--seed", "3"],
                 ["calibrate", "obs.json", "--fix", "k3", "-o", "cam.json"],
                 ["calibrate", "obs.json", "--model", "radial2", "-o", "cam2.json"],
                 ["calibrate-stereo", "obs.json", "obsR.json", "--fix", "k3", "-o", "stereo.json"],
                 ["synth", "fringe", "--out", "sf", "--camera-size", "120x100", "--projector", "256x160",
                  "--scene", "step"]]
        for argv in steps:
            rc = main(argv)
            if rc != 0:
                raise RuntimeError(f"fixture step failed ({rc}): sightline {' '.join(argv)}")
    shutil.copy(root / "sc" / "view_000.png", root / "a.png")
    shutil.copy(root / "sc" / "view_001.png", root / "b.png")
    return root


def _lines_file(path):
    """An Echigo line-grid file: the paper's grid seen by the paper's camera (as tests/test_echigo.py)."""
    import numpy as np

    from sightline.experiments.echigo import CENTER, paper_pose
    from sightline.geometry import fit_line, intersect_lines
    from sightline.io.tsai_file import write_lines_file
    from sightline.targets import parse_target

    R, t, f, a = paper_pose()
    grid = parse_target("linegrid:xy=10x5,yz=10x5")

    def proj(P):
        q = np.asarray(P, float) @ R.T + t
        return np.stack([a * f * q[:, 0] / q[:, 2] + CENTER[0], f * q[:, 1] / q[:, 2] + CENTER[1]], -1)

    fams, fitted = {}, {}
    for ln in grid.lines():
        uv = proj(ln.p0 + (ln.p1 - ln.p0) * np.linspace(0, 1, 21)[:, None])
        fitted[ln.id] = fit_line(uv)
        fams.setdefault(ln.family, []).append((fitted[ln.id], uv.mean(0), (ln.p0, ln.p1)))
    families = [{"name": k, "direction": np.eye(3)["xyz".index(k)], "lines": [x[0] for x in v],
                 "midpoints": [x[1] for x in v], "world": [x[2] for x in v]} for k, v in fams.items()]
    Pw, pairs, _ = grid.intersections()
    h = np.array([intersect_lines(fitted[i], fitted[j]) for i, j in pairs])
    write_lines_file(path, families, Pw, h[:, :2] / h[:, 2:3], center=CENTER, aspect=a, image_size=(512, 480))


@contextlib.contextmanager
def _cwd(path):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


# ---------------------------------------------------------------------------------------- the verbs
#: verb -> (a good argv; {input token in argv: kind}; the outputs the good run writes; its cost: "cheap" runs
#: it twice in the CI corpus, "dear" only in the full corpus, None never (bad inputs only))
VERBS = {
    "demo": (["demo", "--out", "o", "--views", "3"], {}, ["o"], "dear"),
    "synth checkerboard": (["synth", "checkerboard", "--out", "o", "--views", "1", "--supersample", "1",
                            "--model", "cam.json"], {"cam.json": "camera"}, ["o"], "cheap"),
    "synth fringe": (["synth", "fringe", "--out", "o", "--camera-size", "80x64", "--projector", "128x80"], {},
                     ["o"], "dear"),
    "detect": (["detect", "a.png", "b.png", "--target", CHESS, "-o", "o.json"], {"a.png": "image"}, ["o.json"],
               "cheap"),
    "calibrate": (["calibrate", "obs.json", "--fix", "k3", "-o", "o.json"], {"obs.json": "observations"},
                  ["o.json"], "cheap"),
    "export": (["export", "cam.json", "--format", "opencv-yaml", "-o", "o.yaml"], {"cam.json": "camera"},
               ["o.yaml"], "cheap"),
    "reproduce": (["reproduce", "echigo", "--trials", "1", "--json", "o.json"], {}, ["o.json"], "dear"),
    "calibrate-lines": (["calibrate-lines", "lines.json", "--no-refine", "-o", "o.json"], {"lines.json": "lines"},
                        ["o.json"], "cheap"),
    "tsai": (["tsai", "points.txt", "--sensor", "640,640,0.01,0.01", "--center", "320,240"],
             {"points.txt": "points"}, [], None),
    "patterns": (["patterns", "--projector", "64x32", "--out", "o"], {}, ["o"], "cheap"),
    "scan": (["scan", "sf/rig.json", "sf/capture", "-o", "o.ply"], {"sf/rig.json": "rig", "sf/capture": "capture"},
             ["o.ply"], "cheap"),
    "refine-rig": (["refine-rig", "sf/rig.json", "sf/capture", "-o", "o.json", "--max-points", "200"],
                   {"sf/rig.json": "rig", "sf/capture": "capture"}, ["o.json"], "dear"),
    "calibrate-projector": (["calibrate-projector", "sf/rig.json", "sf/capture", "-o", "o.json"],
                            {"sf/rig.json": "rig", "sf/capture": "capture"}, ["o.json"], "dear"),
    "calibrate-rig": (["calibrate-rig", "--cameras", "cam.json", "--world-images", "a.png", "-o", "o.json"], {"cam.json": "camera", "a.png": "image"}, ["o.json"], None),
    "convert-model": (["convert-model", "cam.json", "--to", "radial2", "--grid", "8", "-o", "o.json"],
                      {"cam.json": "camera"}, ["o.json"], "cheap"),
    "center": (["center", "a.png", "b.png", "--angles", "0,10", "--near-distance", "100", "--far-distance", "1000"],
               {"a.png": "image"}, [], None),
    "misalignment-curves": (["misalignment-curves", "--out", "o.txt", "--json", "o.json"], {}, ["o.txt", "o.json"],
                            "cheap"),
    "calibrate-laser": (["calibrate-laser", "a.png", "--target", "concentric:20,40,60", "--stripe-images", "b.png",
                         "-o", "o.json"], {"a.png": "image", "b.png": "image"}, ["o.json"], None),
    "measure-laser": (["measure-laser", "sensor.json", "a.png", "-o", "o.ply"], {"sensor.json": "sensor",
                                                                                  "a.png": "image"}, ["o.ply"], None),
    "uncertainty": (["uncertainty", "cam.json", "--grid", "8x6", "--plot", "o.png"], {"cam.json": "camera"},
                    ["o.png"], "cheap"),
    "diff": (["diff", "cam.json", "cam2.json", "--grid", "8x6", "--json"], {"cam.json": "camera", "cam2.json": "camera"},
             [], "cheap"),
    "next-view": (["next-view", "cam.json", "obs.json", "-n", "1", "--json"], {"cam.json": "camera",
                                                                               "obs.json": "observations"}, [], "dear"),
    "calibrate-stereo": (["calibrate-stereo", "obs.json", "obsR.json", "--fix", "k3", "-o", "o.json"],
                         {"obs.json": "observations", "obsR.json": "observations"}, ["o.json"], "cheap"),
    "decode": (["decode", "gc", "--layout", "opencv-graycode", "--projector", "100x60", "-o", "o.npz"],
               {"gc": "graycode"}, ["o.npz"], "cheap"),
    "calibrate-procam": (["calibrate-procam", "gc", "--target", "checkerboard:9x7:75", "--projector", "100x60",
                          "-o", "o.json"], {"gc": "graycode"}, ["o.json"], None),
    "undistort": (["undistort", "cam.json", "a.png", "--out", "o"], {"cam.json": "camera", "a.png": "image"}, ["o"],
                  "cheap"),
    "rectify": (["rectify", "stereo.json", "a.png", "b.png", "--out", "o"], {"stereo.json": "stereo",
                                                                            "a.png": "image"}, ["o"], "cheap"),
    "calibrate-response": (["calibrate-response", "sf/capture", "-o", "o.json"], {"sf/capture": "capture"},
                           ["o.json"], "cheap"),
}

#: the output parameter of each verb's argv (the token after it is the output path)
OUTPUT_FLAGS = ("-o", "--out", "--json", "--plot")

#: options whose values are numbers but typed as text: (verb, option, whether "inf" is a meaning value)
TEXT_NUMBERS = [("uncertainty", "--distance", True), ("uncertainty", "--noise", False),
                ("uncertainty", "--grid", False), ("diff", "--distance", True), ("next-view", "--distance", True),
                ("diff", "--noise", False), ("diff", "--grid", False),
                ("center", "--angles", False), ("calibrate-rig", "--quarter-turns", False),
                ("decode", "--projector", False), ("calibrate-procam", "--projector", False)]


@dataclasses.dataclass
class Case:
    """One run of the corpus.

    Parameters
    ----------
    verb : str
        The verb (``"synth fringe"`` for a sub-command).
    kind : str
        What is bad (``"file:empty"``, ``"option:nan"``, ``"output:symlink"``, ``"good"`` ...).
    argv : list of str
        The command line, paths relative to the case's folder.
    expect : str
        ``"bad"`` (exit 2 and the contract), ``"any"`` (exit 0, or exit 2 and the contract),
        ``"skip"`` (a bad image among good ones: exit 0 with a warning naming it, or exit 2 and the
        contract) or ``"good"`` (exit 0, modes, identical bytes on a rerun).
    names : tuple of str
        The error line must contain one of them (empty: not checked).
    setup : callable or None
        ``setup(folder)`` makes the bad input in the case's folder after the fixtures are copied.
    """

    verb: str
    kind: str
    argv: list
    expect: str = "bad"
    names: tuple = ()
    setup: object = None

    @property
    def label(self) -> str:
        return f"{self.verb} [{self.kind}]"


# ---------------------------------------------------------------------------------------- bad files
PNG_HEADER = b"\x89PNG\r\n\x1a\n"


def _huge_png(path):
    """A PNG whose header claims 60000 x 60000 pixels (a decompression bomb's first bytes)."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", 60000, 60000, 8, 0, 0, 0, 0)
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))  # noqa: E731
    path.write_bytes(PNG_HEADER + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 1000)) + chunk(b"IEND", b""))


def _tiny_png(path):
    import cv2
    import numpy as np

    cv2.imwrite(str(path), np.full((1, 1), 128, np.uint8))


def _truncated(src):
    def make(path, ws):
        data = (ws / src).read_bytes()
        path.write_bytes(data[: len(data) // 2])
    return make


#: kind -> [(variant, maker(path, ws) or None for "missing", suffix)] -- each makes the bad thing at ``path``
def _file_variants(kind, token):
    suffix = Path(token).suffix or ".json"
    other = {"camera": "rig.json", "observations": "cam.json", "rig": "cam.json", "sensor": "cam.json",
             "lines": "obs.json", "stereo": "cam.json", "points": "cam.json", "image": "cam.json"}
    v = [("missing", None, suffix),
         ("empty", lambda p, ws: p.write_bytes(b""), suffix),
         ("binary-junk", lambda p, ws: p.write_bytes(bytes(range(256)) * 3), suffix),
         ("a-folder", lambda p, ws: p.mkdir(), suffix)]
    if kind in ("camera", "observations", "rig", "sensor", "lines", "stereo"):
        v += [("truncated", _truncated(token), suffix),
              ("json-list", lambda p, ws: p.write_text("[1, 2, 3]"), suffix),
              ("json-string", lambda p, ws: p.write_text('"camera"'), suffix),
              ("json-null", lambda p, ws: p.write_text("null"), suffix),
              ("wrong-schema", lambda p, ws, o=other[kind]: shutil.copy(ws / o, p), suffix),
              ("future-schema", _future_schema(token), suffix),
              ("nan-literal", _nan_literal(token), suffix),
              ("utf16", lambda p, ws, t=token: p.write_bytes((ws / t).read_text().encode("utf-16")), suffix)]
    if kind == "image":
        v += [("text-as-png", lambda p, ws: p.write_text("not an image\n"), ".png"),
              ("truncated-png", _truncated(token), ".png"),
              ("png-header-only", lambda p, ws: p.write_bytes(PNG_HEADER), ".png"),
              ("bomb-header", lambda p, ws: _huge_png(p), ".png"),
              ("json-as-png", lambda p, ws: shutil.copy(ws / "cam.json", p), ".png")]
    if kind == "points":
        v += [("text", lambda p, ws: p.write_text("a b c d e\n" * 10), ".txt"),
              ("four-columns", lambda p, ws: p.write_text("1 2 3 4\n" * 20), ".txt"),
              ("nan-rows", lambda p, ws, t=token: p.write_text((ws / t).read_text().replace("0.0000 ", "nan ", 3)),
               ".txt"),
              ("one-point", lambda p, ws, t=token: p.write_text((ws / t).read_text().splitlines()[0] + "\n"), ".txt"),
              ("same-point", lambda p, ws, t=token: p.write_text(((ws / t).read_text().splitlines()[0] + "\n") * 40),
               ".txt")]
    if kind in ("capture", "graycode"):
        v = [("missing", None, ""),
             ("empty-folder", lambda p, ws: p.mkdir(), ""),
             ("a-file", lambda p, ws: p.write_text("x"), ""),
             ("corrupt-frames", _corrupt_frames(token), ""),
             ("one-frame", _one_frame(token), "")]
        if kind == "capture":
            v += [("no-manifest", _drop(token, "patterns.json"), ""),
                  ("bad-manifest", _replace(token, "patterns.json", b'{"schema": "sightline.patterns/1", "period": -4}'),
                   "")]
    return v


def _future_schema(token):
    def make(path, ws):
        d = json.loads((ws / token).read_text())
        d["schema"] = str(d.get("schema", "sightline.x/1")).rsplit("/", 1)[0] + "/99"
        path.write_text(json.dumps(d))
    return make


def _nan_literal(token):
    """The file with its first number replaced by the (non-JSON) literal NaN, which Python's json reads."""
    import re

    def make(path, ws):
        text = (ws / token).read_text()
        path.write_text(re.sub(r"(?<=[\[ :])-?\d+\.\d+", "NaN", text, count=3))
    return make


def _copy_tree(token):
    def copy(path, ws):
        shutil.copytree(ws / token, path)
    return copy


def _corrupt_frames(token):
    def make(path, ws):
        _copy_tree(token)(path, ws)
        for f in sorted(path.rglob("*.png"))[::3]:
            f.write_bytes(PNG_HEADER + b"junk")
    return make


def _one_frame(token):
    def make(path, ws):
        _copy_tree(token)(path, ws)
        for f in sorted(path.rglob("*.png"))[1:]:
            f.unlink()
    return make


def _drop(token, name):
    def make(path, ws):
        _copy_tree(token)(path, ws)
        (path / name).unlink()
    return make


def _replace(token, name, data):
    def make(path, ws):
        _copy_tree(token)(path, ws)
        (path / name).write_bytes(data)
    return make


def _json_edit(token, edit):
    """A maker: the file ``token`` with ``edit(doc)`` applied."""
    def make(path, ws):
        d = json.loads((ws / token).read_text())
        edit(d)
        path.write_text(json.dumps(d))
    return make


def _set(*keys_value):
    *keys, value = keys_value

    def edit(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return edit


def _replaced(argv, token, new):
    return [new if a == token else a.replace(token, new) if "," in a and token in a.split(",") else a for a in argv]


#: file variants that are well-formed but degenerate data: the estimator's refusal need not name the file
DEGENERATE_VARIANTS = {"one-point", "same-point", "one-frame"}

#: verbs that skip an unreadable image among good ones with a warning (issue 15: "as they should")
SKIP_BAD_IMAGES = {"detect", "center", "calibrate-laser", "measure-laser"}


def file_cases(verb, argv, slots):
    """Bad-file cases of one verb: every slot, every variant of its kind."""
    out = []
    for token, kind in slots.items():
        for variant, make, suffix in _file_variants(kind, token):
            bad = f"bad-{variant}{suffix}"
            setup = None if make is None else (lambda ws, m=make, b=bad: m(ws / b, ws))
            expect = "skip" if kind == "image" and verb in SKIP_BAD_IMAGES else "bad"
            names = () if variant in DEGENERATE_VARIANTS else (bad,)
            out.append(Case(verb, f"{kind}:{variant}", _replaced(argv, token, bad), expect, names, setup))
    return out


def degenerate_cases():
    """Hand-written degenerate data: a named error, or a run that says what it did; never exit 1.

    An estimator's refusal (too few views, collinear points) need not name the file; a file's
    impossible value (a zero image size, a negative focal length) must.
    """
    def obs_views(n):
        return _json_edit("obs.json", lambda d: d.__setitem__("views", d["views"][:n]))

    def obs_same_view(d):
        d["views"] = [dict(d["views"][0], name=f"v{i}.png") for i in range(4)]

    def obs_collinear(d):
        for v in d["views"]:
            v["ids"], v["pixels"] = v["ids"][:9], v["pixels"][:9]

    def rig_negative_f(d):
        d["cameras"][0]["camera"]["parameters"]["fx"] = -900.0

    def rig_one_camera(d):
        d["cameras"] = d["cameras"][:1]

    def lines_parallel(d):
        for f in d["families"]:
            f["lines"] = [{"segment": [[0, 10], [600, 10]]}, {"segment": [[0, 100], [600, 100]]}]

    def lines_one_family(d):
        d["families"] = d["families"][:1]

    def cam_zero_size(d):
        d["image_size"] = [0, 0]

    def cam_negative_f(d):
        d["parameters"]["fx"] = -1.0

    def stereo_same_pose(d):
        for dev in d.get("devices", []):
            for k in ("R_dev_first", "t_dev_first", "R", "t"):
                dev.pop(k, None)

    def sensor_zero_normal(d):
        d["light_plane"]["normal"] = [0.0, 0.0, 0.0]

    C = Case
    return [
        C("calibrate", "degenerate:one-view", ["calibrate", "d.json", "-o", "o.json"], "any", (),
          lambda ws: obs_views(1)(ws / "d.json", ws)),
        C("calibrate", "degenerate:same-view-4x", ["calibrate", "d.json", "-o", "o.json"], "any", (),
          lambda ws: _json_edit("obs.json", obs_same_view)(ws / "d.json", ws)),
        C("calibrate", "degenerate:collinear-points", ["calibrate", "d.json", "-o", "o.json"], "any", (),
          lambda ws: _json_edit("obs.json", obs_collinear)(ws / "d.json", ws)),
        C("calibrate", "degenerate:no-views", ["calibrate", "d.json", "-o", "o.json"], "bad", ("d.json", "view"),
          lambda ws: obs_views(0)(ws / "d.json", ws)),
        C("calibrate-stereo", "degenerate:same-file-twice", ["calibrate-stereo", "obs.json", "obs.json", "-o",
                                                             "o.json"], "any", ("obs.json",)),
        C("scan", "degenerate:negative-focal", ["scan", "d.json", "sf/capture", "-o", "o.ply"], "bad", ("d.json", "fx"),
          lambda ws: _json_edit("sf/rig.json", rig_negative_f)(ws / "d.json", ws)),
        C("scan", "degenerate:one-camera", ["scan", "d.json", "sf/capture", "-o", "o.ply"], "any", ("d.json", "camera"),
          lambda ws: _json_edit("sf/rig.json", rig_one_camera)(ws / "d.json", ws)),
        C("calibrate-lines", "degenerate:parallel-families", ["calibrate-lines", "d.json", "-o", "o.json"], "any",
          ("d.json", "parallel", "line"), lambda ws: _json_edit("lines.json", lines_parallel)(ws / "d.json", ws)),
        C("calibrate-lines", "degenerate:one-family", ["calibrate-lines", "d.json", "-o", "o.json"], "any",
          ("d.json", "famil"), lambda ws: _json_edit("lines.json", lines_one_family)(ws / "d.json", ws)),
        C("export", "degenerate:zero-image-size", ["export", "d.json", "--format", "ros", "-o", "o.yaml"], "bad",
          ("d.json",), lambda ws: _json_edit("cam.json", cam_zero_size)(ws / "d.json", ws)),
        C("undistort", "degenerate:negative-focal", ["undistort", "d.json", "a.png", "--out", "o"], "bad",
          ("d.json",), lambda ws: _json_edit("cam.json", cam_negative_f)(ws / "d.json", ws)),
        C("uncertainty", "degenerate:no-covariance", ["uncertainty", "truth-cam.json", "--grid", "4x3"], "bad",
          ("truth-cam.json", "covariance")),
        C("diff", "degenerate:size-mismatch", ["diff", "cam.json", "d.json"], "bad", ("d.json", "size", "image"),
          lambda ws: _json_edit("cam.json", _set("image_size", [320, 240]))(ws / "d.json", ws)),
        C("rectify", "degenerate:images-swapped-size", ["rectify", "stereo.json", "a.png", "t.png", "--out", "o"],
          "bad", ("t.png", "size"), lambda ws: _tiny_png(ws / "t.png")),
        C("measure-laser", "degenerate:zero-normal", ["measure-laser", "d.json", "a.png", "-o", "o.ply"], "bad",
          ("d.json", "normal"), lambda ws: _json_edit("sensor.json", sensor_zero_normal)(ws / "d.json", ws)),
        C("tsai", "degenerate:coplanar-flag-on-3d", ["tsai", "points.txt", "--sensor", "640,640,0.01,0.01", "--center",
                                                    "320,240", "--coplanar"], "any", ("points.txt", "coplanar")),
        C("detect", "degenerate:blank-image", ["detect", "t.png", "--target", CHESS, "-o", "o.json"], "bad",
          (), lambda ws: _tiny_png(ws / "t.png")),
        C("center", "degenerate:angle-count", ["center", "a.png", "b.png", "--angles", "0", "--near-distance", "100",
                                               "--far-distance", "1000"], "bad", ("--angles", "angle")),
        C("calibrate-rig", "degenerate:count-mismatch", ["calibrate-rig", "--cameras", "cam.json,cam2.json",
                                                         "--world-images", "a.png", "-o", "o.json"], "bad",
          ("--cameras", "--world-images", "image", "camera")),
        C("synth checkerboard", "degenerate:line-target", ["synth", "checkerboard", "--out", "o", "--target",
                                                           "linegrid:xy=10x5,yz=10x5", "--views", "1"], "bad",
          ("--target", "target")),
    ]


# ---------------------------------------------------------------------------------------- options
NUMBER_JUNK = [("nan", "bad"), ("inf", "bad"), ("-inf", "bad"), ("1e999", "bad"), ("0x10", "bad"),
               ("-1", "any"), ("0", "any"), ("1e300", "any"), ("-1e300", "any")]


def _numeric_options(command):
    import click

    from sightline.cli._helpers import Integer, Number, Numbers, Size

    for p in command.params:
        if not isinstance(p, click.Option) or p.is_flag:
            continue
        t = p.type
        if isinstance(t, (Number, click.FloatRange)) or t is click.FLOAT:
            yield p.opts[-1] if p.opts[-1].startswith("--") else p.opts[0], "number"
        elif isinstance(t, (Integer, click.IntRange)) or t is click.INT:
            yield (p.opts[-1] if p.opts[-1].startswith("--") else p.opts[0]), "integer"
        elif isinstance(t, Numbers):
            yield p.opts[-1], "numbers"
        elif isinstance(t, Size):
            yield p.opts[-1], "size"


def _with_option(argv, option, value):
    if option in argv:
        i = argv.index(option)
        return argv[:i + 1] + [value] + argv[i + 2:]
    return [*argv, option, value]


def option_cases(verb, argv, command, size):
    out = []
    for option, kind in _numeric_options(command):
        if kind == "numbers":
            values = [("nan", "bad"), ("1,nan", "bad"), ("inf,inf", "bad"), ("1,,2", "bad"), ("-1,-1", "any")]
        elif kind == "size":
            values = [("0x0", "bad"), ("-8x8", "bad"), ("nanx8", "bad"), ("8x", "bad"), ("99999999x99999999", "bad"),
                      ("1x1", "any")]
        else:
            values = NUMBER_JUNK + ([("2.5", "bad"), ("99999999999999999999", "any")] if kind == "integer" else [])
        if size == "ci":
            values = values[:3]
        for value, expect in values:
            out.append(Case(verb, f"option:{option}={value}", _with_option(argv, option, value), expect, (option,)))
    for v, option, inf_ok in TEXT_NUMBERS:
        if v == verb:
            for value, expect in [("nan", "bad"), ("inf", "any" if inf_ok else "bad"), ("-1", "any"), ("1e300", "any"),
                                  ("x", "bad")][
                    : 3 if size == "ci" else None]:
                out.append(Case(verb, f"option:{option}={value}", _with_option(argv, option, value), expect,
                                (option,)))
    return out


# ---------------------------------------------------------------------------------------- outputs
def output_cases(verb, argv, slots):
    """Outputs that resolve to an input by another spelling, or that cannot be written."""
    idx = [i + 1 for i, a in enumerate(argv[:-1]) if a in OUTPUT_FLAGS and argv[i + 1] not in ("-",)
           and not argv[i + 1].startswith("-")]
    files = [t for t, k in slots.items() if k not in ("capture", "graycode")]
    dirs = [t for t, k in slots.items() if k in ("capture", "graycode")]
    out = []
    for i in idx:
        flag = argv[i - 1]

        def case(kind, path, setup=None, names=()):
            a = list(argv)
            a[i] = path
            out.append(Case(verb, f"output:{flag}:{kind}", a, "bad", names or (path, flag), setup))

        for t in files[:1]:
            case("dot-slash", f"./{t}")
            case("dotdot", f"sub/../{t}", lambda ws: (ws / "sub").mkdir())
            case("absolute", "ABS/" + t)
            case("symlink", "lnk", lambda ws, t=t: (ws / "lnk").symlink_to(t))
            case("symlinked-folder", f"ldir/{t}", lambda ws: (ws / "ldir").symlink_to("."))
            case("under-a-file", f"{t}/o.out", names=(t,))
        for t in dirs[:1]:
            first = next(p for p in sorted(Path(FIXTURES_DIR, t).rglob("*")) if p.is_file())
            case("inside-input-folder", str(first.relative_to(FIXTURES_DIR)))
        case("unwritable-place", "/proc/sightline-corpus/o.out", names=("/proc",))
    return out


# ---------------------------------------------------------------------------------------- running
FIXTURES_DIR: Path | None = None


def _leaf_commands():
    import click

    from sightline.cli import cli

    def walk(cmd, path):
        if isinstance(cmd, click.Group):
            for n, s in cmd.commands.items():
                yield from walk(s, path + [n])
        else:
            yield " ".join(path), cmd
    for n, c in cli.commands.items():
        yield from walk(c, [n])


def all_cases(size="full", verbs=None):
    """Every case of the corpus.

    Parameters
    ----------
    size : {"full", "ci"}
        ``"ci"``: the first variants of each kind only and the cheap good runs.
    verbs : list of str, optional
        Only these verbs.

    Returns
    -------
    list of Case
    """
    leaves = dict(_leaf_commands())
    missing = sorted(set(leaves) - set(VERBS))
    if missing:
        raise RuntimeError(f"verbs without a corpus entry (add them to VERBS): {missing}")
    cases = []
    for verb, command in leaves.items():
        if verbs and verb not in verbs:
            continue
        argv, slots, outputs, cost = VERBS[verb]
        fc = file_cases(verb, argv, slots)
        oc = option_cases(verb, argv, command, size)
        uc = output_cases(verb, argv, slots)
        if size == "ci":
            fc = [c for c in fc if c.kind.split(":")[1] in ("missing", "empty", "binary-junk", "wrong-schema",
                                                             "nan-literal", "truncated-png", "empty-folder",
                                                             "nan-rows")]
            uc = [c for c in uc if c.kind.split(":")[-1] in ("dotdot", "symlinked-folder", "inside-input-folder")]
        cases += fc + oc + uc
        if cost == "cheap" or (cost == "dear" and size == "full"):
            cases.append(Case(verb, "good", argv, "good"))
    cases += [c for c in degenerate_cases() if not verbs or c.verb in verbs]
    return cases


def _snapshot(ws):
    """Every entry under ``ws`` (relative path -> ``("file", sha256, mtime_ns, mode)``, ``("link", target)`` or
    ``("dir", mode)``), in ``os.walk`` order."""
    snap = {}
    top = os.fspath(ws)
    cut = len(os.path.join(top, ""))
    for root, dirs, files in os.walk(top):
        for name in dirs + files:
            full = os.path.join(root, name)
            st = os.lstat(full)
            rel = full[cut:]
            if stat.S_ISREG(st.st_mode):
                with open(full, "rb") as f:
                    digest = hashlib.sha256(f.read()).hexdigest()
                snap[rel] = ("file", digest, st.st_mtime_ns, stat.S_IMODE(st.st_mode))
            elif stat.S_ISLNK(st.st_mode):
                snap[rel] = ("link", os.readlink(full))
            else:
                snap[rel] = ("dir", stat.S_IMODE(st.st_mode))
    return snap


@contextlib.contextmanager
def _captured():
    """stdout / stderr of the in-process run, C-level writes to fd 2 (libpng) included."""
    out, err = io.StringIO(), io.StringIO()
    sys.stderr.flush()
    fd_file = tempfile.TemporaryFile()
    saved = os.dup(2)
    os.dup2(fd_file.fileno(), 2)
    box = {}
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            yield box
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        fd_file.seek(0)
        box["out"] = out.getvalue()
        box["err"] = err.getvalue() + fd_file.read().decode("utf-8", "replace")
        fd_file.close()


def _run(argv, ws):
    """(exit code or the escaped exception, stdout, stderr) of ``sightline ARGV`` run in ``ws``."""
    from sightline.cli import main
    from sightline.cli._helpers import set_verbosity

    old_argv, old_mask, old_epoch = sys.argv, os.umask(0o022), os.environ.get("SOURCE_DATE_EPOCH")
    sys.argv = ["sightline", *argv]
    os.environ["SOURCE_DATE_EPOCH"] = EPOCH
    try:
        with _cwd(ws), _captured() as box:
            try:
                rc = main(list(argv))
            except BaseException as exc:                      # noqa: BLE001 -- escaping main() is a failure
                rc = f"escaped {type(exc).__name__}: {exc}"
    finally:
        sys.argv = old_argv
        os.umask(old_mask)
        if old_epoch is None:
            os.environ.pop("SOURCE_DATE_EPOCH", None)
        else:
            os.environ["SOURCE_DATE_EPOCH"] = old_epoch
        set_verbosity(0)
    return rc, box["out"], box["err"]


#: (fixtures, scratch folder) -> the scratch folder's snapshot after the last case ran in it (see :func:`_prepared`)
_LEFT: dict = {}


def _prepared(case, ws):
    """``(argv, snapshot before the run)`` of ``case`` in ``ws``, a copy of the fixtures made as :func:`_prepare` does.

    What the previous case left in ``ws`` is put back to the fixtures' state in place where it can be (what it
    added removed, what it changed or removed linked again, folder modes set back) instead of a new copy, and
    the result is checked: its snapshot must be that of a new copy (:func:`_snapshot` of the fixtures folder,
    which a copy of hard links and copied folder modes reproduces), else the folder is copied anew. A case that
    left everything as it was needs nothing at all. (Removing and making the folders is most of a new copy's
    cost: a ``rmdir`` takes milliseconds on a journalled disk.)
    """
    key = (str(FIXTURES_DIR), str(ws))
    left = _LEFT.pop(key, None)
    pristine = _fixture_snapshot()
    if left is not None and ws.is_dir():
        try:
            if left != pristine:
                _restore(ws, pristine, left)
                left = _snapshot(ws)
        except OSError:
            left = None
        if left == pristine:
            argv = _argv_and_setup(case, ws)
            return argv, (pristine if case.setup is None else _snapshot(ws))
    argv = _prepare(case, ws)
    return argv, _snapshot(ws)


#: :func:`_snapshot` of the fixtures folder, taken once per :func:`build_fixtures` (run_corpus empties it)
_FIXTURE_SNAPSHOT: dict = {}


def _fixture_snapshot():
    """:func:`_snapshot` of the fixtures folder (that of every new copy of it)."""
    if "fixtures" not in _FIXTURE_SNAPSHOT:
        _FIXTURE_SNAPSHOT["fixtures"] = _snapshot(FIXTURES_DIR)
    return _FIXTURE_SNAPSHOT["fixtures"]


def _restore(ws, pristine, left):
    """Put ``ws`` (whose snapshot is ``left``) back to the fixtures' state ``pristine`` in place."""
    for rel, v in pristine.items():                     # folder modes first: removing needs them writable
        if v[0] == "dir" and left.get(rel, v)[0] == "dir" and left.get(rel, v) != v:
            os.chmod(ws / rel, v[1])
    gone = []
    for rel, v in left.items():                         # os.walk order: a folder before its entries
        if pristine.get(rel) == v or any(rel.startswith(g) for g in gone):
            continue
        path = ws / rel
        if v[0] == "dir" and not os.path.islink(path):
            if pristine.get(rel, ("",))[0] == "dir":
                continue
            shutil.rmtree(path)
            gone.append(rel + os.sep)
        else:
            os.unlink(path)
    for rel, v in pristine.items():                     # parents before children again
        path = ws / rel
        if os.path.lexists(path) and left.get(rel) == v and not any(rel.startswith(g) for g in gone):
            continue
        if v[0] == "dir":
            if not os.path.isdir(path):
                os.mkdir(path)
            os.chmod(path, v[1])
        elif v[0] == "file":
            os.link(Path(FIXTURES_DIR, rel), path)
        else:
            os.symlink(v[1], path)


def _prepare(case, ws):
    if ws.exists():
        shutil.rmtree(ws)
    # hard links: cheap, and an input a verb modified in place would show in the fixtures too (and fail its case)
    shutil.copytree(FIXTURES_DIR, ws, symlinks=True, copy_function=os.link)
    return _argv_and_setup(case, ws)


def _argv_and_setup(case, ws):
    """``case``'s command line in the fixtures' copy ``ws`` (``ABS/`` arguments made absolute), after its setup ran."""
    argv = [str(ws / a[4:]) if a.startswith("ABS/") else a for a in case.argv]
    if case.setup is not None:
        case.setup(ws)
    return argv


def _check_bad(case, rc, err, before, after, may_succeed):
    problems = []
    if rc == 0 and may_succeed:
        changed = [k for k, v in before.items() if after.get(k) != v]
        if changed:
            problems.append(f"an input changed on success: {changed[:3]}")
        return problems
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    if rc != 2:
        problems.append(f"exit {rc}, not 2")
    if "Traceback" in err:
        problems.append("a traceback")
    if len(errors) != 1 or lines[-1:] != errors:
        problems.append(f"{len(errors)} error lines (the last line: {lines[-1:]!r})")
    if any(ln.lstrip().startswith(("libpng", "[ WARN", "OpenCV", "Warning:", "warnings.warn")) for ln in lines):
        problems.append("a library's stderr line leaked")
    named = err if case.expect == "skip" else errors[0] if errors else ""
    if errors and case.names and case.expect != "any" and not any(n in named for n in case.names):
        problems.append(f"the error names none of {list(case.names)}")
    changed = [k for k, v in before.items() if after.get(k) != v]
    if changed:
        problems.append(f"input(s) changed or removed: {changed[:3]}")
    new = [k for k in after if k not in before]                  # an empty folder counts too
    if new:
        problems.append(f"output written for bad input: {new[:3]}")
    if problems and errors:
        problems.append(f"[{errors[0][:160]}]")
    return problems


def _new_files(ws, before, snapshot):
    """The entries of ``snapshot`` (that of ``ws``) not in ``before``: kind, bytes of a file, mode."""
    out = {}
    for rel, v in snapshot.items():
        if rel not in before:
            p = ws / rel
            out[rel] = (v[0], p.read_bytes() if v[0] == "file" else None, stat.S_IMODE(p.lstat().st_mode))
    return out


def run_case(case, work):
    """Run one case; the list of its contract failures (empty: clean).

    Parameters
    ----------
    case : Case
    work : Path
        A scratch folder (the case's copy of the fixtures goes in ``work / "ws"``).

    Returns
    -------
    list of str
    """
    ws = Path(work) / "ws"
    argv, before = _prepared(case, ws)
    rc, out, err = _run(argv, ws)
    if isinstance(rc, str):
        return [rc]
    after = _snapshot(ws)
    _LEFT[(str(FIXTURES_DIR), str(ws))] = after
    if case.expect != "good":
        problems = _check_bad(case, rc, err, before, after, case.expect in ("any", "skip"))
        if rc == 0 and case.expect == "skip" and not any(n in err for n in case.names):
            problems.append(f"exit 0 without a warning naming {list(case.names)}")
        if rc == 0:
            for rel in after:
                if rel not in before and rel.endswith(".json"):
                    text = (ws / rel).read_text()
                    if "NaN" in text or "Infinity" in text:
                        problems.append(f"{rel}: NaN/Infinity written")
        return problems
    if rc != 0:
        return [f"good run: exit {rc}: {err.strip().splitlines()[-1:] if err.strip() else ''}"]
    first = _new_files(ws, before, after)
    problems = [f"{rel}: mode {oct(m)}" for rel, (k, _, m) in first.items()
                if (k == "file" and m != 0o644) or (k == "dir" and m != 0o755)]
    changed = [k for k, v in before.items() if after.get(k) != v]
    if changed:
        problems.append(f"input(s) changed: {changed[:3]}")
    argv, before = _prepared(case, ws)
    rc2, out2, err2 = _run(argv, ws)
    left = _snapshot(ws)
    _LEFT[(str(FIXTURES_DIR), str(ws))] = left
    second = _new_files(ws, before, left)
    if rc2 != 0:
        problems.append(f"second run: exit {rc2}")
    elif set(first) != set(second):
        problems.append(f"second run wrote other files: {sorted(set(first) ^ set(second))[:3]}")
    else:
        diff = [rel for rel in first if first[rel][1] != second[rel][1]]
        if diff:
            problems.append(f"not identical bytes on a rerun: {diff[:3]}")
    if out != out2 and "--json" in case.argv:
        problems.append("stdout JSON differs on a rerun")
    return problems


def run_corpus(size="full", verbs=None, work=None, verbose=False, log=print):
    """Build the fixtures, run every case, return ``(cases, failures)``.

    Parameters
    ----------
    size : {"full", "ci"}
    verbs : list of str, optional
    work : path-like, optional
        Scratch folder (default: a temporary one, removed afterwards).
    verbose : bool
        Print every case, not only the failing ones.
    log : callable
        Where the lines go.

    Returns
    -------
    cases : list of Case
    failures : list of (Case, list of str)
    """
    global FIXTURES_DIR
    tmp = None
    if work is None:
        tmp = tempfile.TemporaryDirectory(prefix="sightline-corpus-")
        work = tmp.name
    work = Path(work)
    try:
        FIXTURES_DIR = build_fixtures(work / "fixtures")
        _LEFT.clear()                                # the copies left and the fixtures' snapshot are of
        _FIXTURE_SNAPSHOT.clear()                    # the fixtures just rebuilt (the same path with --work)
        cases = all_cases(size, verbs)
        failures = []
        for c in cases:
            t0 = time.perf_counter()
            problems = run_case(c, work)
            if problems:
                failures.append((c, problems))
                log(f"FAIL {c.label}: sightline {' '.join(c.argv)}\n     " + "; ".join(problems))
            elif verbose:
                log(f"ok   {c.label} ({time.perf_counter() - t0:.2f} s)")
        return cases, failures
    finally:
        if tmp is not None:
            tmp.cleanup()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", choices=["full", "ci"], default="full")
    ap.add_argument("--verb", action="append", help="only this verb (repeat)")
    ap.add_argument("--json", help="write the summary and the failures to this file")
    ap.add_argument("--work", help="scratch folder (kept)")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args(argv)
    if a.list:
        global FIXTURES_DIR
        with tempfile.TemporaryDirectory() as d:
            FIXTURES_DIR = build_fixtures(d)
            for c in all_cases(a.size, a.verb):
                print(c.label, "::", " ".join(c.argv))
        return 0
    t0 = time.perf_counter()
    cases, failures = run_corpus(a.size, a.verb, a.work, a.verbose)
    kinds = {}
    for c in cases:
        kinds[c.kind.split(":")[0]] = kinds.get(c.kind.split(":")[0], 0) + 1
    verbs = sorted({c.verb for c in cases})
    print(f"{len(cases)} cases over {len(verbs)} verbs ({', '.join(f'{k} {n}' for k, n in sorted(kinds.items()))}), "
          f"{len(failures)} failures, {time.perf_counter() - t0:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps({"cases": len(cases), "verbs": verbs, "kinds": kinds,
                                            "failures": [{"case": c.label, "argv": c.argv, "problems": p}
                                                         for c, p in failures]}, indent=2))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
