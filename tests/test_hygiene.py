"""Reliability and output hygiene across every verb (issue 15): the means to keep it fixed.

Property-based (hypothesis) tests per file reader and per verb's numeric options feed malformed
files and values and assert the contract: exit code 2, exactly one ``error:`` line naming the file
or the option, no traceback, no output written, the inputs untouched. Plus the output guard
(an output that is an input is refused; symlinks written through; umask modes; stale temporary
files cleaned; all-or-nothing writes), Ctrl-C = exit 130, SOURCE_DATE_EPOCH, strict JSON, binary
PLY, the verbs' help and the public API's named errors.

Fast: main() runs in-process, the files are tiny, each property has at most 25 examples.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import os
import stat
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from sightline.cli import main
from sightline.errors import FileFormatError, OutputIsInputError, SightlineError
from sightline.io import atomic_write_json, read_camera, read_observations, read_ply, write_camera, write_ply
from sightline.io.atomic import provenance
from sightline.io.capture import read_manifest
from sightline.io.laser_file import laser_sensor_document, read_laser_sensor
from sightline.io.outputs import TMP_PREFIX, clean_stale, deferred, protect_inputs, write_bytes
from sightline.io.ply import read_ply_vertices
from sightline.io.rig_file import read_rig, write_rig
from sightline.io.tsai_file import LINES_SCHEMA, read_lines_file
from sightline.models import MODELS, CameraModel, PosedCamera
from sightline.models.laser import LaserSensor
from sightline.geometry import Pose
from sightline.synth import default_camera, default_target, synthetic_observations
from sightline.synth.views import random_views
from sightline.targets.fringe_patterns import PatternSet

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------- helpers
def invoke(argv):
    """(exit code, stdout, stderr) of ``sightline ARGV`` in-process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def digest(paths):
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths if Path(p).is_file()}


def assert_bad_input(rc, err, names=()):
    """Exit 2, one ``error:`` line (the last), no traceback; the error names one of ``names``."""
    assert "Traceback" not in err, err
    lines = [l for l in err.splitlines() if l.strip()]
    errors = [l for l in lines if l.startswith("error:")]
    assert rc == 2, (rc, err)
    assert len(errors) == 1 and lines[-1] == errors[0], err
    assert not any(l.startswith(("libpng", "[ WARN", "OpenCV")) for l in lines), err
    if names:
        assert any(str(n) in errors[0] for n in names), (names, errors[0])
    return errors[0]


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """Valid input files of every kind, small."""
    d = tmp_path_factory.mktemp("hygiene")
    cam, target = default_camera(), default_target()
    obs, _ = synthetic_observations(cam, target, random_views(cam, target, 4, seed=3), noise=0.1, seed=3)
    from sightline.io import write_observations

    write_observations(d / "obs.json", obs)
    write_camera(d / "cam.json", cam)
    R = np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]])
    write_rig(d / "rig.json", [PosedCamera(cam, Pose.identity(), "a"), PosedCamera(cam, Pose(R, [0, 0, 100.0]), "b")])
    sensor = LaserSensor(cam, np.array([0, 0.6, 0.8]), -300.0, {"fx": 0.5},
                         {"normal": np.zeros(3), "normal_deg": 0.01, "offset": 0.02, "method": "fit"}, "standard")
    (d / "sensor.json").write_text(json.dumps(laser_sensor_document(sensor), default=list))
    lines = {"schema": LINES_SCHEMA, "center": [319.5, 239.5], "aspect": 1.0, "image_size": [640, 480],
             "families": [{"name": "x", "direction": [1, 0, 0],
                           "lines": [{"line": [0.0, 1.0, -100.0], "world": [[0, 0, 0], [1, 0, 0]]},
                                     {"segment": [[0, 10], [100, 12]]}, {"points": [[0, 50], [50, 51], [90, 52]]}]}],
             "points": [{"world": [0, 0, 0], "pixel": [10.0, 20.0]}]}
    (d / "lines.json").write_text(json.dumps(lines))
    (d / "patterns.json").write_text(json.dumps(PatternSet(64, 32).to_dict()))
    write_ply(d / "cloud.ply", np.arange(12.0).reshape(4, 3), properties={"residual": np.ones(4)})
    return d


# ---------------------------------------------------------------------------------------- malformed files
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-10 ** 12, 10 ** 12) | st.floats(allow_nan=False, allow_infinity=False)
    | st.sampled_from([-1.0, 0.0, 1e308, -1e308]) | st.text(max_size=6),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=5), kids, max_size=3),
    max_leaves=8)
NONFINITE = st.sampled_from([float("nan"), float("inf"), float("-inf")])


def _paths(doc, prefix=()):
    """Every key path of a JSON document."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:4]):
            out += _paths(v, prefix + (i,))
    return out


@st.composite
def mutated(draw, doc):
    """``doc`` with one value replaced (by any JSON value, or NaN / infinity) or one key deleted."""
    doc = copy.deepcopy(doc)
    paths = _paths(doc)
    path = draw(st.sampled_from(paths))
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    how = draw(st.sampled_from(["replace", "replace", "nonfinite", "delete"]))
    if how == "delete" and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = draw(NONFINITE) if how == "nonfinite" else draw(JSON_VALUES)
    return doc


def _reader_property(reader, good_file, tmp, data):
    doc = json.loads(Path(good_file).read_text())
    bad = data.draw(mutated(doc))
    p = tmp / f"m-{Path(good_file).name}"
    p.write_text(json.dumps(bad))
    try:
        reader(p)
    except FileFormatError as exc:                       # named error naming the file, one line
        assert str(p) in str(exc) and "\n" not in str(exc), str(exc)


@pytest.mark.parametrize("kind,reader", [
    ("cam.json", read_camera), ("obs.json", read_observations), ("rig.json", read_rig),
    ("sensor.json", read_laser_sensor), ("lines.json", read_lines_file), ("patterns.json", read_manifest)])
@FAST
@given(data=st.data())
def test_reader_raises_only_file_format_error(good, tmp_path, kind, reader, data):
    """A mutated file either reads or raises FileFormatError naming it (never another exception)."""
    _reader_property(reader, good / kind, tmp_path, data)


@FAST
@given(junk=st.binary(max_size=200), fmt=st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian",
                                                          "binary_middle"]),
       n=st.integers(-2, 10), props=st.lists(st.sampled_from(["float x", "double y", "uchar z", "list uchar int v",
                                                              "int q", "bogus w"]), max_size=4))
def test_ply_reader_raises_only_file_format_error(tmp_path, junk, fmt, n, props):
    p = tmp_path / "m.ply"
    head = "\n".join(["ply", f"format {fmt} 1.0", f"element vertex {n}"] + [f"property {x}" for x in props]
                     + ["end_header"]) + "\n"
    p.write_bytes(head.encode() + junk)
    try:
        v = read_ply_vertices(p)
        assert {"x", "y", "z"} <= set(v)
    except FileFormatError as exc:
        assert str(p) in str(exc)


def test_ply_binary_default_and_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.normal(0, 100, (50, 3))
    res, ncam = rng.random(50), rng.integers(2, 5, 50)
    pb = write_ply(tmp_path / "b.ply", pts, properties={"residual": res, "n_cameras": ncam})
    pa = write_ply(tmp_path / "a.ply", pts, properties={"residual": res, "n_cameras": ncam}, binary=False)
    assert pb.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    assert pb.stat().st_size < 0.6 * pa.stat().st_size
    vb, va = read_ply_vertices(pb), read_ply_vertices(pa)
    np.testing.assert_array_equal(read_ply(pb)[0], pts)
    np.testing.assert_array_equal(vb["n_cameras"], ncam)
    np.testing.assert_allclose(va["residual"], vb["residual"], rtol=1e-8)
    # a big-endian float file from another tool
    rec = np.zeros(3, dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    rec["x"] = [1, 2, 3]
    rec["red"] = [10, 20, 30]
    (tmp_path / "be.ply").write_bytes(b"ply\nformat binary_big_endian 1.0\ncomment other tool\nelement vertex 3\n"
                                      b"property float x\nproperty float y\nproperty float z\nproperty uchar red\n"
                                      b"property uchar green\nproperty uchar blue\nelement face 0\n"
                                      b"property list uchar int vertex_indices\nend_header\n" + rec.tobytes())
    P, C = read_ply(tmp_path / "be.ply")
    np.testing.assert_array_equal(P[:, 0], [1, 2, 3])
    np.testing.assert_array_equal(C[:, 0], [10, 20, 30])


# ---------------------------------------------------------------------------------------- the named cases
def _write(p, doc):
    p.write_text(json.dumps(doc))
    return p


def _edit(good_file, tmp, edit, name="bad.json"):
    doc = json.loads(Path(good_file).read_text())
    edit(doc)
    return _write(tmp / name, doc)


@pytest.mark.parametrize("edit,key", [
    (lambda d: d["cameras"][1]["camera"]["parameters"].update(fx=-500.0), "fx"),
    (lambda d: d["cameras"][1].update(name="a"), "twice"),
    (lambda d: d["cameras"][0]["t_cam_world"].__setitem__(0, None), "camera 'a'"),
    (lambda d: d.update(cameras=[]), "cameras"),
])
def test_rig_file_cases(good, tmp_path, edit, key):
    p = _edit(good / "rig.json", tmp_path, edit)
    with pytest.raises(FileFormatError, match=key) as e:
        read_rig(p)
    assert str(p) in str(e.value)
    rc, _, err = invoke(["scan", p, tmp_path, "-o", tmp_path / "x.ply"])
    assert_bad_input(rc, err, [p.name])
    assert not (tmp_path / "x.ply").exists()


@pytest.mark.parametrize("edit,key", [
    (lambda d: d["light_plane"].update(normal_std="x"), "normal_std"),
    (lambda d: d["light_plane"].update(offset_std="x"), "offset_std"),
    (lambda d: d.update(camera_std=[1, 2]), "camera_std"),
    (lambda d: d["light_plane"].update(offset="1"), "offset"),
    (lambda d: d["camera"]["parameters"].update(fx=-1), "fx"),
])
def test_laser_sensor_cases(good, tmp_path, edit, key):
    p = _edit(good / "sensor.json", tmp_path, edit)
    rc, _, err = invoke(["measure-laser", p, good / "cloud.ply", "-o", tmp_path / "x.ply"])
    line = assert_bad_input(rc, err, [p.name])
    assert key in line
    assert not (tmp_path / "x.ply").exists()


@pytest.mark.parametrize("edit,key", [
    (lambda d: d.update(aspect="1"), "aspect"), (lambda d: d.update(image_size="640x480"), "image_size"),
    (lambda d: d.update(image_size=[-640, 480]), "image_size"),
    (lambda d: d["families"][0].update(lines=3), "lines"),
    (lambda d: d["families"][0]["lines"][0].update(world="abc"), "world"),
    (lambda d: d["families"][0]["lines"][2].update(points=[[0, float("nan")], [1, 2]]), "points"),
    (lambda d: d["points"][0].update(pixel=[1, "2"]), "pixel"),
])
def test_lines_file_cases(good, tmp_path, edit, key):
    p = _edit(good / "lines.json", tmp_path, edit)
    rc, _, err = invoke(["calibrate-lines", p, "-o", tmp_path / "cam.json"])
    line = assert_bad_input(rc, err, [p.name])
    assert key in line
    assert not (tmp_path / "cam.json").exists()


def test_nonfinite_camera_message_is_one_line_naming_file_and_parameter(good, tmp_path):
    doc = json.loads((good / "cam.json").read_text())
    text = json.dumps(doc).replace('"k1": ', '"k1": 1e999, "_k1": ', 1)
    (tmp_path / "c.json").write_text(text)
    rc, _, err = invoke(["export", tmp_path / "c.json", "--format", "ros", "-o", tmp_path / "o.yaml"])
    line = assert_bad_input(rc, err, ["c.json"])
    assert "k1" in line


# ---------------------------------------------------------------------------------------- numeric options
OPTION_CASES = [   # (argv before the option, option, values that must be refused)
    (["calibrate", "obs.json", "-o", "o.json", "--loss", "cauchy"], "--loss-scale", ["0", "-1", "1e7"]),
    (["calibrate", "obs.json", "-o", "o.json", "--tilt-guess-deg", "0"], "--tilt-guess-deg", ["91"]),
    (["scan", "rig.json", ".", "-o", "o.ply"], "--max-residual", ["-1"]),
    (["scan", "rig.json", ".", "-o", "o.ply"], "--cell", ["0"]),
    (["scan", "rig.json", ".", "-o", "o.ply"], "--min-modulation", ["2"]),
    (["calibrate-projector", "rig.json", ".", "-o", "o.json"], "--max-residual", ["-1"]),
    (["calibrate-lines", "lines.json"], "--threshold", ["-1"]),
    (["calibrate-lines", "lines.json"], "--center", ["1", "1,2,3", "nan,nan"]),
    (["calibrate-lines", "lines.json"], "--aspect", ["0"]),
    (["calibrate-lines", "lines.json"], "--sigma", ["0"]),
    (["tsai", "p.txt", "--sensor", "1,2,3,4"], "--center", ["nan,nan", "inf,1"]),
    (["tsai", "p.txt", "--center", "1,2"], "--sensor", ["1,2,3", "1,2,3,nan", "1,2,3,-4"]),
    (["tsai", "p.txt", "--center", "1,2", "--sensor", "1,2,3,4"], "--sx", ["0"]),
    (["calibrate-laser", "t.png", "--target", "concentric:25,50", "--stripe-images", "s.png", "-o", "o.json"],
     "--sigma", ["0"]),
    (["patterns", "--out", "d"], "--period", ["1"]),
    (["patterns", "--out", "d"], "--projector", ["0x0", "100000x100000", "axb"]),
    (["synth", "checkerboard", "--out", "d"], "--seed", ["-1", "2.5", "99999999999"]),
    (["synth", "checkerboard", "--out", "d"], "--noise", ["-1"]),
    (["synth", "checkerboard", "--out", "d"], "--blur", ["-1"]),
    (["synth", "fringe", "--out", "d"], "--seed", ["-1"]),
    (["synth", "fringe", "--out", "d"], "--camera-size", ["0x0", "100000x100000"]),
    (["synth", "fringe", "--out", "d"], "--noise", ["-1"]),
    (["refine-rig", "rig.json", ".", "-o", "o.json"], "--seed", ["-1"]),
    (["reproduce", "echigo"], "--seed", ["-1"]),
    (["demo", "--out", "d"], "--seed", ["-1"]),
    (["center", "a.png", "--angles", "0", "--far-distance", "10"], "--near-distance", ["0", "-5"]),
    (["center", "a.png", "--angles", "0", "--near-distance", "10"], "--far-distance", ["-1"]),
    (["center", "a.png", "--angles", "0", "--near-distance", "1", "--far-distance", "10"], "--focal-px", ["0"]),
]


@pytest.mark.parametrize("prefix,option,bad", OPTION_CASES, ids=[f"{c[0][0]}{c[1]}" for c in OPTION_CASES])
@FAST
@given(junk=st.sampled_from(["nan", "inf", "-inf", "NaN", "+Infinity", "1e999", "-1e999", "abc", "", " ", "1,x"])
       | st.text(alphabet="abcdfghijk!@#$%_", min_size=1, max_size=4))
def test_numeric_options_refused_by_the_parser(tmp_path, prefix, option, bad, junk):
    """Every refused value: exit 2, one line ``error: OPTION: expected ..., got ...``, nothing written."""
    before = set(tmp_path.iterdir())
    for value in [*bad, junk]:
        cwd = os.getcwd()
        os.chdir(tmp_path)
        try:
            rc, _, err = invoke([*prefix, option, value] if option != "--tilt-guess-deg" else [*prefix, value])
        finally:
            os.chdir(cwd)
        if option == "--tilt-guess-deg":
            line = assert_bad_input(rc, err, ["--tilt-guess-deg"])
        else:
            line = assert_bad_input(rc, err, [option])
            assert line.startswith(f"error: {option}: expected "), line
    assert set(tmp_path.iterdir()) == before


def test_nonfinite_json_never_written(tmp_path):
    p = atomic_write_json(tmp_path / "a.json", {"a": float("nan"), "b": [float("inf"), 1.0],
                                               "c": np.array([np.nan, 2.0]), "d": np.float64("-inf")})
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [None, 1.0], "c": [None, 2.0], "d": None}


# ---------------------------------------------------------------------------------------- the output guard
GUARD_CASES = [   # (argv, the input it names as output); the guard refuses before reading anything
    ["detect", "in.png", "--target", "checkerboard:9x6:30", "-o", "in.png"],
    ["calibrate", "obs.json", "-o", "obs.json"],
    ["calibrate", "obs.json", "-o", "link.json"],          # a symlink to the input
    ["calibrate", "obs.json", "-o", "hard.json"],          # a hard link of the input
    ["export", "cam.json", "--format", "ros", "-o", "cam.json"],
    ["convert-model", "cam.json", "--to", "radial2", "-o", "cam.json"],
    ["calibrate-lines", "lines.json", "-o", "lines.json"],
    ["calibrate-laser", "in.png", "--target", "concentric:25,50", "--stripe-images", "s.png,in2.png", "-o", "in2.png"],
    ["measure-laser", "sensor.json", "in.png", "-o", "sensor.json"],
    ["scan", "rig.json", "cap", "-o", "rig.json"],
    ["scan", "rig.json", "cap", "-o", "cap/a/f0.png"],     # a file inside an input folder
    ["refine-rig", "rig.json", "cap", "-o", "rig.json"],
    ["calibrate-projector", "rig.json", "cap", "-o", "./rig.json"],
    ["calibrate-rig", "--cameras", "cam.json", "--world-images", "in.png", "-o", "in.png"],
    ["misalignment-curves", "--out", "f.out", "--json", "f.out"],
    ["uncertainty", "cam.json", "--plot", "cam.json"],
    ["diff", "cam.json", "cam2.json", "--plot", "cam2.json"],
]


@pytest.mark.parametrize("argv", GUARD_CASES, ids=[" ".join(a[:1] + a[-1:]) for a in GUARD_CASES])
def test_output_that_is_an_input_is_refused(tmp_path, argv):
    for name in ("in.png", "in2.png", "s.png", "obs.json", "cam.json", "cam2.json", "lines.json", "sensor.json",
                 "rig.json", "cap/a/f0.png", "f.out"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(os.urandom(64))
    (tmp_path / "link.json").symlink_to("obs.json")
    os.link(tmp_path / "obs.json", tmp_path / "hard.json")
    files = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    before = digest(files)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        rc, _, err = invoke(argv)
    finally:
        os.chdir(cwd)
    line = assert_bad_input(rc, err)
    assert "is also" in line and argv[-1] in line, line
    assert digest(files) == before
    assert sorted(p for p in tmp_path.rglob("*") if p.is_file()) == files
    assert (tmp_path / "link.json").is_symlink()


def test_writes_into_an_output_folder_cannot_replace_an_input(tmp_path):
    (tmp_path / "a.json").write_text("{}")
    with protect_inputs([tmp_path / "a.json"]):
        with pytest.raises(OutputIsInputError, match="is also an input"):
            write_bytes(tmp_path / "." / "a.json", b"x")
    assert (tmp_path / "a.json").read_text() == "{}"
    write_bytes(tmp_path / "a.json", b"x")                    # outside the block: allowed
    assert (tmp_path / "a.json").read_text() == "x"


def test_symlink_written_through_and_modes_from_umask(tmp_path):
    old = os.umask(0o022)
    try:
        p = write_bytes(tmp_path / "new.json", b"1")
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
        os.chmod(p, 0o640)
        write_bytes(p, b"2")
        assert stat.S_IMODE(p.stat().st_mode) == 0o640 and p.read_bytes() == b"2"
        os.umask(0o077)
        assert stat.S_IMODE(write_bytes(tmp_path / "private", b"").stat().st_mode) == 0o600
    finally:
        os.umask(old)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "target.json").write_bytes(b"old")
    (tmp_path / "link.json").symlink_to("sub/target.json")
    write_bytes(tmp_path / "link.json", b"new")
    assert (tmp_path / "link.json").is_symlink()
    assert (tmp_path / "sub" / "target.json").read_bytes() == b"new"
    assert not [p for p in tmp_path.rglob(f"{TMP_PREFIX}*")]


def test_stale_temporary_files_cleaned_on_the_next_write(tmp_path):
    dead = tmp_path / f"{TMP_PREFIX}999999999-x.json.abc.tmp"      # no such process
    fresh_dead = tmp_path / f"{TMP_PREFIX}999999998-x.json.def.tmp"
    alive = tmp_path / f"{TMP_PREFIX}{os.getpid()}-x.json.ghi.tmp"
    other = tmp_path / ".x.json.jkl.tmp"                              # not ours: left alone
    for p in (dead, fresh_dead, alive, other):
        p.write_bytes(b"half")
    old = time.time() - 3600
    for p in (dead, alive, other):
        os.utime(p, (old, old))
    write_bytes(tmp_path / "x.json", b"{}")
    assert not dead.exists() and fresh_dead.exists() and alive.exists() and other.exists()
    assert clean_stale(tmp_path, max_age_s=0) == [fresh_dead]


def test_deferred_writes_all_or_nothing(tmp_path):
    (tmp_path / "cam.json").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with deferred():
            write_bytes(tmp_path / "cam.json", b"new")
            write_bytes(tmp_path / "report.png", b"png")
            raise KeyboardInterrupt
    assert (tmp_path / "cam.json").read_text() == "old" and not (tmp_path / "report.png").exists()
    assert not list(tmp_path.glob(f"{TMP_PREFIX}*"))
    with deferred():
        write_bytes(tmp_path / "cam.json", b"new")
        assert (tmp_path / "cam.json").read_text() == "old"       # nothing replaced before the end
    assert (tmp_path / "cam.json").read_text() == "new"


def test_ctrl_c_is_exit_130_and_no_output(good, tmp_path, monkeypatch):
    import sightline.io

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sightline.io, "export_camera", interrupted)
    rc, _, err = invoke(["export", good / "cam.json", "--format", "ros", "-o", tmp_path / "o.yaml"])
    assert rc == 130 and err.strip() == "error: interrupted"
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------------------------- reproducible output
def test_source_date_epoch_gives_identical_bytes(good, tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert provenance()["time"] == "2023-11-14T22:13:20+00:00"
    texts = []
    for name in ("a.json", "b.json"):
        argv = ["calibrate", str(good / "obs.json"), "--fix", "k3", "-o", str(tmp_path / name)]
        monkeypatch.setattr("sys.argv", ["sightline", *argv])
        rc, _, err = invoke(argv)
        assert rc == 0, err
        texts.append((tmp_path / name).read_text())
    # the recorded command line names the output path (documented): identical apart from it
    assert texts[0].replace("a.json", "b.json") == texts[1]
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == 0o666 & ~_umask()


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


# ---------------------------------------------------------------------------------------- images, partial failure
def test_corrupt_image_one_line_no_libpng(tmp_path, capfd):
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"x" * 40)
    rc = main(["detect", str(tmp_path / "bad.png"), "--target", "checkerboard:9x6:30", "-o", str(tmp_path / "o.json")])
    err = capfd.readouterr().err
    assert_bad_input(rc, err, ["bad.png"])
    assert "libpng" not in err and not (tmp_path / "o.json").exists()


# (one corrupt image among good ones in calibrate-laser / measure-laser: tests/test_laser.py)


# ---------------------------------------------------------------------------------------- help
def test_help_of_every_verb_and_summaries_fit():
    import click

    from sightline.cli import cli

    rc, out, err = invoke(["--help"])
    assert rc == 0
    listed = out.split("Commands:")[1]
    assert "..." not in listed, listed
    for name, cmd in cli.commands.items():
        subs = [[name, s] for s in cmd.commands] if isinstance(cmd, click.Group) else [[name]]
        for argv in subs:
            rc, out, err = invoke([*argv, "--help"])
            assert rc == 0, (argv, err)
    rc, out, _ = invoke(["calibrate", "--help"])
    flat = " ".join(out.split())
    assert all(m in flat for m in MODELS), flat


# ---------------------------------------------------------------------------------------- the public API
def test_public_api_named_errors(good):
    from sightline.calibrate import calibrate_camera
    from sightline.detect import detect_images

    m = CameraModel.create("opencv5", (640, 480), fx=500, fy=500)
    obs = read_observations(good / "obs.json")
    cases = [lambda: CameraModel.create("opencv5", (640, 480), fx=-1, fy=500),
             lambda: CameraModel.create("pinhole", (640, 480), fx=500, fy=0),
             lambda: CameraModel.create("opencv5", (0, 480), fx=1, fy=1),
             lambda: m.project(None), lambda: m.project("abc"),
             lambda: m.project(np.zeros((4, 3)), rvec=np.zeros(2)),
             lambda: m.project(np.zeros((4, 3)), rvec=np.zeros((3, 3))),
             lambda: m.project(np.ones((4, 3)) + 1j),
             lambda: calibrate_camera([]), lambda: calibrate_camera(None),
             lambda: calibrate_camera(obs, loss="cauchy", loss_scale=-1),
             lambda: calibrate_camera(obs, loss_scale=float("nan")),
             lambda: calibrate_camera(obs, fix="k3")]
    for case in cases:
        with pytest.raises(SightlineError):
            case()
    with pytest.raises(SightlineError, match="parameters must be finite, got k1 = nan$"):
        CameraModel("radial1", [500, 500, 320, 240, 0, np.nan], (640, 480))
    # a single path is one image, not its characters
    res = None
    try:
        res = detect_images(str(good / "missing.png"), default_target())
    except SightlineError as exc:
        assert "missing.png" in str(exc) and "1 images" in str(exc) or "no images" not in str(exc)
    assert res is None


# ---------------------------------------------------------------------------------------- malformed files, per verb
VERB_FILES = [   # (the file mutated, argv with FILE and OUT in place)
    ("cam.json", ["export", "FILE", "--format", "opencv-yaml", "-o", "OUT"]),
    ("cam.json", ["synth", "checkerboard", "--model", "FILE", "--views", "1", "--supersample", "1", "--out", "OUT"]),
    ("sensor.json", ["measure-laser", "FILE", "missing.png", "-o", "OUT"]),
    ("rig.json", ["scan", "FILE", "missing-capture", "-o", "OUT"]),
    ("lines.json", ["calibrate-lines", "FILE", "--no-refine", "-o", "OUT"]),
    ("obs.json", ["calibrate", "FILE", "--model", "radial2", "-o", "OUT"]),
    ("patterns.json", ["scan", "RIG", "missing-capture", "--patterns", "FILE", "-o", "OUT"]),
]


@pytest.mark.parametrize("kind,argv", VERB_FILES, ids=[f"{a[0]}-{k}" for k, a in VERB_FILES])
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_verbs_on_malformed_files_keep_the_contract(good, tmp_path, kind, argv, data):
    """Exit 0, or exit 2 with one ``error:`` line and no output; never exit 1 or a traceback; the input intact."""
    bad = data.draw(mutated(json.loads((good / kind).read_text())))
    f = tmp_path / f"in-{kind}"
    f.write_text(json.dumps(bad))
    out = tmp_path / "out"
    if out.is_dir():
        import shutil

        shutil.rmtree(out)
    elif out.exists():
        out.unlink()
    before = digest([f])
    sub = {"FILE": str(f), "OUT": str(out), "RIG": str(good / "rig.json")}
    rc, _, err = invoke([sub.get(a, a) for a in argv])
    assert digest([f]) == before
    if rc != 0:
        assert_bad_input(rc, err)
        assert not out.exists() or (out.is_dir() and not any(p.is_file() for p in out.rglob("*"))), err


def test_quiet_verbose_and_progress_lines_off_a_terminal(tmp_path):
    imgs = [tmp_path / "a.png", tmp_path / "b.png"]
    argv = ["detect", *imgs, "--target", "checkerboard:9x6:30", "-o", tmp_path / "o.json"]
    try:
        rc, _, err = invoke(argv)
        assert rc == 2 and "detect 2/2 done: b.png" in err               # a line per step, not a bar
        rc, _, err = invoke(["-q", *argv])
        assert rc == 2 and [l for l in err.splitlines() if l] == [err.strip()] and err.startswith("error:")
        rc, _, err = invoke(["-v", *argv])
        assert rc == 2 and "input path(s) protected" in err
    finally:
        invoke(["detect", "--help"])                         # back to the default verbosity
        from sightline.cli._helpers import set_verbosity

        set_verbosity(0)


def test_reproduce_progress_names_the_running_step_with_the_true_total(tmp_path):
    """Off a terminal: a line per step with the experiment's own total (no guess) and the step now running."""
    rc, out, err = invoke(["reproduce", "echigo", "--trials", "2", "--json", tmp_path / "e.json"])
    assert rc == 0, err
    lines = [ln for ln in err.splitlines() if ln.startswith("reproduce echigo ")]
    assert lines[0] == "reproduce echigo 0/6 running: ±1 px trial 0", lines
    assert all("/6 running: " in ln for ln in lines), lines
    from sightline.experiments import EXPERIMENTS, FINISHED_LABELS

    assert FINISHED_LABELS <= set(EXPERIMENTS)


def test_liu_and_scheimpflug_progress_name_the_step_before_it_runs(monkeypatch):
    """Every experiment's progress names the step now running (``done`` = the steps finished before it)."""
    from sightline.experiments import FINISHED_LABELS, liu

    seen = []

    def fake_simulate(seed, cam, render, tick):
        tick("a")
        seen.append("ran a")
        tick("b")
        seen.append("ran b")

    monkeypatch.setattr(liu, "simulate", fake_simulate)
    monkeypatch.setattr(liu, "calibrate_routes", lambda cam, data, methods, tick: {})
    liu._trial(0, lambda done, total, label: seen.append((done, total, label)), 0, 2)
    assert seen == [(0, 2, "a"), "ran a", (1, 2, "b"), "ran b"]
    assert not FINISHED_LABELS


@pytest.mark.parametrize("brk", ["\n", "\r", "\r\n", "\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x85", "\u2028", "\u2029"])
def test_error_line_escapes_every_line_boundary(brk):
    """A name quoted in a message with any character str.splitlines breaks at stays on one line."""
    from sightline.cli import _one_line

    out = _one_line(f"camera file: unknown parameter 'a{brk}b'")
    assert len(out.splitlines()) == 1 and out.startswith("camera file: unknown parameter 'a\\")
