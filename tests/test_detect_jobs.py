"""``detect_images(jobs=N)``: this process works beside N-1 spawned workers (issue 12).

The images are claimed from both ends (this process from the front, the workers from the back); the
outcome must equal the serial one, in input order, with failed images reported.
"""

from __future__ import annotations

import functools
import os
import shutil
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
