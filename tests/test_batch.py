"""Batches (sightline.cli._batch): serial and Dask runs give the same outputs; a failed item is reported, the rest complete.

The Dask runs start a 2-worker local cluster (processes, 127.0.0.1 only, no dashboard) that the
command closes itself; each run is bounded by the cluster's own timeouts.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sightline.cli import main
from sightline.cli._batch import dask_client, run_items
from sightline.errors import SightlineError
from sightline.synth import default_camera, default_target, render_dataset

distributed = pytest.importorskip("distributed")


def _square(x):
    if x < 0:
        raise SightlineError(f"negative: {x}")
    return x * x


def _doc(path):
    d = json.loads(Path(path).read_text())
    d.pop("provenance", None)
    return d


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("batch_render")
    render_dataset(d, default_camera(), default_target(), 5, seed=5, noise=0.5, blur=0.7, supersample=2)
    paths = sorted(d.glob("view_*.png"))
    (d / "corrupt.png").write_bytes(b"not a png")
    blank = d / "blank.png"
    import cv2

    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    return paths[:2] + [d / "corrupt.png"] + paths[2:] + [blank]


def test_run_items_serial_and_on_a_two_worker_cluster(images):
    items = [(3,), (-1,), (5,), (0,)]
    names = ["a", "b", "c", "d"]
    serial = run_items(_square, items, names)
    with dask_client(workers=2) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        dasked = run_items(_square, items, names, client=client)
    assert serial == dasked
    assert [o.value for o in serial] == [9, None, 25, 0]
    assert [o.error for o in serial] == [None, "negative: -1", None, None]


def test_detect_and_calibrate_on_dask_equal_serial(images, tmp_path, capsys):
    args = [str(p) for p in images] + ["--target", "checkerboard:9x6:30"]
    assert main(["detect", *args, "-o", str(tmp_path / "serial.json")]) == 0
    assert main(["detect", *args, "-o", str(tmp_path / "dask.json"), "--workers", "2"]) == 0
    serial, dasked = _doc(tmp_path / "serial.json"), _doc(tmp_path / "dask.json")
    assert serial == dasked
    assert len(serial["views"]) == 5 and {r["name"] for r in serial["rejected"]} == {"corrupt.png", "blank.png"}
    capsys.readouterr()

    # several observation files -> one camera each; a missing one is reported and the rest are written
    second = tmp_path / "second.json"
    d = json.loads((tmp_path / "serial.json").read_text())
    d["views"] = d["views"][:4]
    second.write_text(json.dumps(d))
    inputs = [str(tmp_path / "serial.json"), str(second), str(tmp_path / "missing.json")]
    assert main(["calibrate", *inputs, "-o", str(tmp_path / "cams_serial")]) == 2
    err = capsys.readouterr().err
    assert "missing.json: observations file" in err and "1 of 3 observations files failed" in err
    assert main(["calibrate", *inputs, "-o", str(tmp_path / "cams_dask"), "--workers", "2"]) == 2
    for stem in ("serial", "second"):
        a, b = _doc(tmp_path / "cams_serial" / f"{stem}.json"), _doc(tmp_path / "cams_dask" / f"{stem}.json")
        assert a == b and a["schema"].startswith("sightline.camera")
    assert not (tmp_path / "cams_dask" / "missing.json").exists()


def test_scan_several_capture_sets(tmp_path, capsys):
    out = tmp_path / "sf"
    assert main(["synth", "fringe", "--out", str(out), "--camera-size", "160x128", "--projector", "320x200",
                 "--scene", "step"]) == 0
    import shutil

    shutil.copytree(out / "capture", tmp_path / "second")
    (tmp_path / "empty").mkdir()
    rig = str(out / "rig.json")
    assert main(["scan", rig, str(out / "capture"), "-o", str(tmp_path / "one.ply")]) == 0
    capsys.readouterr()
    rc = main(["scan", rig, str(out / "capture"), str(tmp_path / "second"), str(tmp_path / "empty"),
               "-o", str(tmp_path / "clouds"), "--json"])
    cap = capsys.readouterr()
    assert rc == 2 and "1 of 3 capture sets failed" in cap.err
    scans = json.loads(cap.out)["scans"]
    assert [("error" in s) for s in scans] == [False, False, True]
    def body(p):                # the PLY without its comment lines (they hold the time written)
        data = Path(p).read_bytes()                       # binary PLY: the header (less comments) and the body
        head, _, rest = data.partition(b"end_header\n")
        return [ln for ln in head.split(b"\n") if not ln.startswith(b"comment")], rest

    one = body(tmp_path / "one.ply")
    assert len(one[1]) > 100 * 32
    assert body(tmp_path / "clouds" / "capture.ply") == one
    assert body(tmp_path / "clouds" / "second.ply") == one
    # the same capture sets on a 2-worker cluster: the same clouds, the same failure
    rc = main(["scan", rig, str(out / "capture"), str(tmp_path / "second"), str(tmp_path / "empty"),
               "-o", str(tmp_path / "clouds_dask"), "--workers", "2"])
    assert rc == 2 and "1 of 3 capture sets failed" in capsys.readouterr().err
    for name in ("capture", "second"):
        assert body(tmp_path / "clouds_dask" / f"{name}.ply") == one
