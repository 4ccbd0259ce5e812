"""``detect_images(jobs=N)``: this process works beside N-1 workers, forked or spawned (issue 12).

The images are claimed from both ends (this process from the front, the workers from the back); the
outcome must equal the serial one, in input order, with failed images reported.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sightline.detect import detect_images
from sightline.detect.chessboard import detect_chessboard
from sightline.detect.each import _detect_file, _detect_parallel, _names
from sightline.targets import Checkerboard

DATA = Path(__file__).parents[1] / ".." / "shared" / "data" / "opencv-stereo-chessboard"
LEFT = sorted(DATA.glob("left*.jpg"))
needs_real = pytest.mark.skipif(len(LEFT) != 13, reason=f"real stereo chessboard images not found in {DATA}")
BOARD = Checkerboard(9, 6, 30.0)


def crash_outside(img, parent, target):
    """Detect in the process ``parent``; kill any other process (a worker) outright."""
    if os.getpid() != parent:
        os._exit(3)
    return detect_chessboard(img, target)


def slow_detect(img, target):
    """The detector, 0.1 s slower an image: the worker's start (imports, seconds on a loaded CI
    machine) is then short beside this process's share, so both ends get images."""
    import time

    time.sleep(0.1)
    return detect_chessboard(img, target)


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x[0], str):
            assert x == y
        else:
            np.testing.assert_array_equal(x[0].pixels, y[0].pixels)
            assert x[1:] == y[1:]


@needs_real
def test_both_ends_share_the_images_and_match_serial(tmp_path):
    paths = [Path(shutil.copyfile(p, tmp_path / f"{i:02d}_{p.name}")) for i, p in enumerate(LEFT * 3)]
    bad = tmp_path / "corrupt.jpg"
    bad.write_bytes(b"not a jpeg")
    paths[7:7] = [tmp_path / "missing.jpg", bad]
    one = functools.partial(slow_detect, target=BOARD)
    serial = [_detect_file(p, functools.partial(detect_chessboard, target=BOARD)) for p in paths]
    seen = []
    out, n_workers = _detect_parallel(paths, _names(paths), one, 2, lambda i, n, name: seen.append((i, n, name)))
    _same(out, serial)
    assert [s[:2] for s in seen] == [(i, len(paths)) for i in range(1, len(paths) + 1)]
    assert sorted(s[2] for s in seen) == sorted(_names(paths))
    # the worker started while this process worked, and both did some of the images
    assert 1 <= n_workers <= len(paths) - 2
    assert out[7][0] == "file not found" and out[8][0] == "unreadable or corrupt image"


@needs_real
def test_public_jobs_2_equals_serial():
    paths = LEFT[:6] + [DATA / "missing.jpg"]
    serial, par = detect_images(paths, BOARD), detect_images(paths, BOARD, jobs=2)
    assert [v.name for v in par.views] == [v.name for v in serial.views]
    for a, b in zip(serial.views, par.views):
        np.testing.assert_array_equal(a.pixels, b.pixels)
    assert par.rejected == serial.rejected == (("missing.jpg", "file not found"),)


@needs_real
def test_a_dead_worker_leaves_its_images_to_this_process():
    """The worker dies on the first image it claims (the last one); this process detects it too."""
    paths = LEFT * 2
    one = functools.partial(crash_outside, parent=os.getpid(), target=BOARD)
    out, n_workers = _detect_parallel(paths, _names(paths), one, 2)
    assert n_workers == 0
    _same(out, [_detect_file(p, one) for p in paths])


@needs_real
def test_two_images_two_jobs():
    paths = LEFT[:2]
    one = functools.partial(detect_chessboard, target=BOARD)
    out, n_workers = _detect_parallel(paths, _names(paths), one, 2)
    _same(out, [_detect_file(p, one) for p in paths])
    assert n_workers <= 1


def test_a_lock_left_held_by_a_dead_worker_does_not_hang_this_process():
    """The lock stays taken (a worker killed inside it): with no worker alive, claims go on without it."""
    import multiprocessing

    from sightline.detect import each

    ctx = multiprocessing.get_context("spawn")
    lock = ctx.Lock()
    front, back = ctx.RawValue("q", 0), ctx.RawValue("q", 3)
    lock.acquire()                                           # as if a dead worker held it

    class Dead:
        def is_alive(self):
            return False

    state = {}
    assert [each._claim_front(lock, front, back, [Dead()], state) for _ in range(4)] == [0, 1, 2, None]
    assert front.value == 3 and state == {"lock_lost": True}


# ------------------------------------------------------------------ forked workers (a process with one thread)
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="threads counted in /proc/self/task")

FORK_SCRIPT = r"""
import functools, json, os, shutil, sys, threading
from pathlib import Path
import cv2
from sightline.detect.chessboard import detect_chessboard
from sightline.detect.each import _detect_file, _detect_parallel, _names, _thread_count, start_method
from sightline.targets import Checkerboard

def crash_outside(img, parent, target):
    if os.getpid() != parent:
        os._exit(3)
    return detect_chessboard(img, target)

def key(outcomes):
    return [o[0] if isinstance(o[0], str) else [o[0].pixels.tolist(), o[1], o[2]] for o in outcomes]

if __name__ == "__main__":
    left, tmp = [Path(p) for p in json.loads(sys.argv[1])], Path(sys.argv[2])
    board = Checkerboard(9, 6, 30.0)
    one = functools.partial(detect_chessboard, target=board)
    paths = [Path(shutil.copyfile(p, tmp / f"{i:02d}_{p.name}")) for i, p in enumerate(left * 3)]
    (tmp / "corrupt.jpg").write_bytes(b"not a jpeg")
    paths[7:7] = [tmp / "missing.jpg", tmp / "corrupt.jpg"]
    serial = [_detect_file(p, one) for p in paths]         # OpenCV's pool has run here (default threads)
    out = {"threads_after_serial": _thread_count()}
    cv2.setNumThreads(1)
    out["method"] = start_method()
    cv2.setNumThreads(2)
    par, out["n_workers"] = _detect_parallel(paths, _names(paths), one, 2)
    out["equal"] = key(par) == key(serial)
    crash = functools.partial(crash_outside, parent=os.getpid(), target=board)
    # readable images only: a worker's first claim must reach the crash (a missing or unreadable file
    # fails before the detector is called, and the worker would report it before dying)
    par, out["n_workers_dead"] = _detect_parallel(paths[:7], _names(paths[:7]), crash, 2)
    out["equal_dead"] = key(par) == key(serial[:7])
    t = threading.Thread(target=threading.Event().wait, args=(5,), daemon=True)
    t.start()
    out["method_with_a_thread"] = start_method()
    print(json.dumps(out))
"""


@needs_real
@linux_only
def test_a_one_thread_process_forks_its_workers_and_matches_serial(tmp_path):
    """With OpenBLAS on one thread and OpenCV's pool shrunk, the process has one thread: the workers
    are forked; results equal serial, a dying forked worker's images are detected here; a Python
    thread running makes it spawn."""
    script = tmp_path / "fork_check.py"
    script.write_text(FORK_SCRIPT)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(sys.path))
    run = subprocess.run([sys.executable, str(script), json.dumps([str(p) for p in LEFT]), str(tmp_path)],
                         env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.splitlines()[-1])
    assert out["threads_after_serial"] >= (2 if (os.cpu_count() or 1) > 1 else 1)   # OpenCV's pool had run
    assert out["method"] == "fork"
    assert out["equal"] and out["equal_dead"]
    assert 1 <= out["n_workers"] and out["n_workers_dead"] == 0
    assert out["method_with_a_thread"] == "spawn"


def test_this_process_with_other_threads_spawns(monkeypatch):
    """A thread besides the main one (here a Python thread) means spawned workers."""
    import threading

    from sightline.detect import each

    # the test process has other threads already (OpenBLAS's, xdist's), which alone would give "spawn":
    # count the kernel's threads from those that are there now, as one, so that the Python thread decides
    real, before = each._thread_count, each._thread_count()
    if before is None:
        pytest.skip("no /proc/self/task: the thread count is unknown, always spawn")
    monkeypatch.setattr(each, "_thread_count", lambda: real() - before + 1)
    assert each.start_method() == "fork"             # so that "spawn" below is the thread's doing
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    try:
        assert each.start_method() == "spawn"
    finally:
        stop.set()
        t.join()
    monkeypatch.setattr(each, "START_METHOD", "spawn")
    assert each.start_method() == "spawn"


@needs_real
@linux_only
def test_cli_detect_jobs_2_forks_and_equals_jobs_1(tmp_path):
    """``sightline detect --jobs 2`` keeps its process at one thread up to the detection (numpy and
    OpenCV loaded with one BLAS thread, the progress display started after the first image): the
    worker is forked, and the observations equal those of ``--jobs 1``."""
    imgs = [str(shutil.copyfile(p, tmp_path / f"{i:02d}_{p.name}")) for i, p in enumerate(LEFT * 2)]
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                            "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = os.pathsep.join(sys.path)
    outs = {}
    for jobs in (1, 2):
        out = tmp_path / f"obs{jobs}.json"
        run = subprocess.run([sys.executable, "-m", "sightline", "-v", "detect", *imgs, "--target", "checkerboard:9x6:30",
                              "-o", str(out), "--jobs", str(jobs)], env=env, capture_output=True, text=True,
                             timeout=300)
        assert run.returncode == 0, run.stderr
        outs[jobs] = (json.loads(out.read_text()), run.stderr)
    assert "1 worker process(es) started by fork" in outs[2][1]
    assert "started by" not in outs[1][1]
    a, b = outs[1][0], outs[2][0]
    assert a["views"] == b["views"] and a.get("rejected") == b.get("rejected")
    assert len(a["views"]) == 26
    # the files' bytes are equal but for the provenance (the command line and the time)
    texts = {j: (tmp_path / f"obs{j}.json").read_text() for j in (1, 2)}
    for j in (1, 2):
        for key in ("command", "time"):
            texts[j] = texts[j].replace(json.dumps(outs[j][0]["provenance"][key]), '"-"')
    assert texts[1] == texts[2]


FAULTS_SCRIPT = r"""
import json, resource, sys
import numpy as np
from sightline.cli._helpers import keep_freed_image_memory

def faults():
    r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(40):                      # one image's worth of arrays (4.9 MB), freed, again
        a = np.ones((1280, 960), np.float32)
        b = a * 2.0
        del a, b
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0

set_here = keep_freed_image_memory() if sys.argv[1] == "keep" else None
faults()                                     # the first image may fault its pages in
print(json.dumps({"set": set_here, "faults": faults()}))
"""


@linux_only
def test_the_image_verbs_keep_freed_array_memory(tmp_path):
    """glibc maps and unmaps every array above 128 KiB by default, faulting its pages in again for every
    image; with :func:`keep_freed_image_memory` the later images reuse them (a few faults, not
    thousands), and a user's own ``MALLOC_*`` setting is left alone."""
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("glibc's allocator only")
    script = tmp_path / "faults.py"
    script.write_text(FAULTS_SCRIPT)
    base = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "GLIBC_TUNABLES"}
    base["PYTHONPATH"] = os.pathsep.join(sys.path)
    out = {}
    for how, extra in (("default", {}), ("keep", {}), ("user", {"MALLOC_TOP_PAD_": "0"})):
        run = subprocess.run([sys.executable, str(script), "default" if how == "default" else "keep"],
                             env=dict(base, **extra), capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        out[how] = json.loads(run.stdout)
    assert out["keep"]["set"] is True and out["user"]["set"] is False
    # by default most of the 40 rounds fault pages in (30 000 to 55 000 faults seen), here next to none
    assert out["keep"]["faults"] < 200 and 20 * out["keep"]["faults"] < out["default"]["faults"]


def test_the_detect_verb_keeps_freed_memory_before_its_first_image(monkeypatch, tmp_path):
    """``detect`` calls :func:`keep_freed_image_memory` (tested above) before it reads an image."""
    import cv2
    from click.testing import CliRunner

    from sightline.cli import calibration, cli

    calls = []
    monkeypatch.setattr(calibration, "keep_freed_image_memory", lambda: calls.append("keep"))
    monkeypatch.setattr(calibration, "load_with_one_blas_thread", lambda name: calls.append(name))
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((64, 64), 128, np.uint8))
    CliRunner().invoke(cli, ["detect", str(tmp_path / "blank.png"), "--target", "checkerboard:9x6:30",
                             "-o", str(tmp_path / "obs.json"), "--jobs", "1"])
    assert calls[:2] == ["keep", "cv2"]


def test_the_detect_verb_skips_the_exit_collection(monkeypatch, tmp_path):
    """``detect`` registers the exit's ``gc.freeze`` (as ``calibrate`` does), before its work."""
    from click.testing import CliRunner

    from sightline.cli import calibration, cli

    calls = []
    monkeypatch.setattr(calibration, "freeze_objects_at_exit", lambda: calls.append("freeze"))
    res = CliRunner().invoke(cli, ["detect", str(tmp_path / "missing.png"), "--target", "checkerboard:9x6:30",
                                   "-o", str(tmp_path / "obs.json")])
    assert res.exit_code != 0 and calls == ["freeze"]


def test_the_cli_progress_display_starts_at_the_first_image(monkeypatch):
    """The bar (a thread on a terminal) is made at the first image done, after the workers started."""
    from sightline.cli import calibration

    made, seen, stopped = [], [], []

    def fake_progress(total, label):
        made.append((total, label))
        return (lambda *a: seen.append(a)), (lambda: stopped.append(True))

    monkeypatch.setattr(calibration, "progress", fake_progress)
    cb, stop = calibration._lazy_progress(40, "detect")
    assert made == []
    cb(1, 40, "a.png")
    cb(2, 40, "b.png")
    assert made == [(40, "detect")] and seen == [(1, 40, "a.png"), (2, 40, "b.png")]
    stop()
    assert stopped == [True]
    cb2, stop2 = calibration._lazy_progress(40, "detect")
    stop2()                                      # no image done: nothing was made, nothing to stop
    assert len(made) == 1 and stopped == [True]
