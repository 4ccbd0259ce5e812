"""Reading image files and running a one-image detector over many of them (in processes if asked).

Partial failure is the rule: an unreadable image or one without the target is a named rejection and
the rest goes on; only when no image is usable is it an error.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import multiprocessing
import os
import queue
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from sightline.errors import ImageReadError, SightlineError, TargetNotFoundError
from sightline.io.quiet import decode_image_file, stderr_silenced
from sightline.observations import Observations

REASON_MISSING = "file not found"
REASON_FOLDER = "a folder, not an image file"
REASON_UNREADABLE = "unreadable or corrupt image"
REASON_NOT_FOUND = "target not found"


@contextlib.contextmanager
def _quiet_opencv():
    """Silence OpenCV's own log lines and the image libraries' stderr (``libpng error: ...``) for the block.

    The codecs write to file descriptor 2 directly, so it points at ``/dev/null`` for the block;
    sightline reports the failure in its own one line.
    """
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    old = log.getLogLevel() if log is not None else None
    if log is not None:
        log.setLogLevel(log.LOG_LEVEL_SILENT)
    try:
        with stderr_silenced():
            yield
    finally:
        if log is not None:
            log.setLogLevel(old)


def read_gray(path) -> np.ndarray:
    """Read an image file as grey, keeping 16-bit depth where the file has it.

    Parameters
    ----------
    path : str or os.PathLike
        The image file (any format OpenCV decodes).

    Returns
    -------
    ndarray (H, W)
        uint8 or uint16.

    Raises
    ------
    ImageReadError
        The file does not exist, cannot be read, or does not decode as an image.
    """
    p = Path(path)
    if p.is_dir():
        raise ImageReadError(f"{p}: {REASON_FOLDER}")
    if not p.is_file():
        raise ImageReadError(f"{p}: {REASON_MISSING}")
    try:
        img = decode_image_file(p, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH, _quiet_opencv)
    except OSError as exc:
        raise ImageReadError(f"{p}: cannot read file ({exc.strerror or exc})") from None
    if img is None or img.ndim != 2 or img.size == 0:
        raise ImageReadError(f"{p}: {REASON_UNREADABLE}")
    return img


def rejection_reason(path: Path, exc: ImageReadError) -> str:
    """The reason listed in ``Observations.rejected`` for an image :func:`read_gray` refused (no path prefix).

    Parameters
    ----------
    path : Path
        The image that was refused (looked at again to tell a folder or missing file apart).
    exc : ImageReadError
        What :func:`read_gray` raised.

    Returns
    -------
    str
        A folder / missing / unreadable reason, else the exception's own message.
    """
    if path.is_dir():
        return REASON_FOLDER
    if not path.is_file():
        return REASON_MISSING
    return REASON_UNREADABLE if REASON_UNREADABLE in str(exc) else str(exc)


def _names(paths: list[Path]) -> list[str]:
    """View names: the file names, or the paths as given where file names repeat."""
    base = [p.name for p in paths]
    counts = Counter(base)
    return [b if counts[b] == 1 else str(p) for b, p in zip(base, paths)]


def pick_views(paths, observations, views: int) -> list:
    """Up to ``views`` of ``observations``' views spread evenly over those with an image in ``paths``
    (matched by name, as :func:`detect_each` names them), each with its path.

    Parameters
    ----------
    paths : list of path-like
        The image files the observations came from.
    observations : Observations
        The detected views.
    views : int
        How many to pick (≥ 1).

    Returns
    -------
    list of (View, Path)
    """
    paths = [Path(p) for p in paths]
    by_name = dict(zip(_names(paths), paths))
    found = [v for v in observations.views if v.name in by_name]
    if not found:
        return []
    idx = np.unique(np.linspace(0, len(found) - 1, min(int(views), len(found))).round().astype(int))
    return [(found[i], by_name[found[i].name]) for i in idx]


def _detect_file(path: Path, detect_one):
    """One image: ``(detection or rejection reason, (w, h) or None, whether it was read)``."""
    try:
        img = read_gray(path)
    except ImageReadError as exc:
        return rejection_reason(path, exc), None, False
    try:
        det = detect_one(img)
    except TargetNotFoundError as exc:
        msg = str(exc)
        detail = msg.split("; ", 1)[1] if "; " in msg else ""
        return REASON_NOT_FOUND + (f" ({detail})" if detail else ""), None, True
    except SightlineError as exc:
        return str(exc), None, True
    return det, (int(img.shape[1]), int(img.shape[0])), True


def _worker_init():
    """Worker processes run one OpenCV thread each (the processes are the parallelism) and ignore Ctrl-C.

    The parent alone handles the interrupt (``error: interrupted``, exit 130), so the workers
    print no KeyboardInterrupt tracebacks of their own.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)


def _worker_loop(paths, detect_one, lock, front, back, results):
    """A worker process: claim images from the back (``back`` counts down, ``front`` is this side's
    limit, both guarded by ``lock``) and send each outcome; return when the two ends meet."""
    _worker_init()
    while True:
        with lock:
            k = back.value - 1
            if k < front.value:
                return
            back.value = k
        results.put((k, _detect_file(paths[k], detect_one)))


#: how worker processes start: None = :func:`start_method` decides; ``"fork"`` or ``"spawn"`` to
#: force one (benchmarks/bench_jobs.py compares them; a forced fork skips the single-thread check)
START_METHOD: str | None = None


def _thread_count() -> int | None:
    """Threads of this process as the kernel counts them (C libraries' threads too); None where unknown."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return None


def start_method() -> str:
    """How :func:`detect_each` starts its worker processes here and now: ``"fork"`` or ``"spawn"``.

    A forked worker starts in a few milliseconds with everything this process has imported; a
    spawned one is a new interpreter that imports numpy, OpenCV and the detector first (≈ 0.25 s of
    CPU, docs/benchmarks.md §7). Fork is chosen only where it is safe: the platform has it and this
    process has **one thread** (counted by the kernel, ``/proc/self/task``, so that the threads of
    C libraries count as Python's do). A fork copies only the calling thread; a lock
    or a thread pool that another thread was using would be left unusable in the child (forked
    children of a process whose OpenCV pool was running deadlocked in it, and CPython 3.12 warns
    about a fork in a multi-threaded process for the same reason). With one thread no lock can be
    held by a thread the child lacks and no library has a worker thread the child would wait for.
    :func:`detect_each` shrinks OpenCV's pool to no threads (``cv2.setNumThreads(1)``) before it
    asks; the OpenBLAS copies of numpy and OpenCV start a thread each at load unless
    ``OPENBLAS_NUM_THREADS=1`` is set then (the ``detect`` and ``calibrate`` verbs load them so);
    anything else (other threads, no ``/proc``) gets spawned workers.

    Returns
    -------
    str
        ``"fork"`` or ``"spawn"`` (:data:`START_METHOD` where set).
    """
    if START_METHOD is not None:
        return START_METHOD
    if "fork" not in multiprocessing.get_all_start_methods():
        return "spawn"
    return "fork" if _thread_count() == 1 else "spawn"      # (a Python thread is one of the kernel's)


#: seconds this process waits for the shared lock before it checks that a worker is still alive
LOCK_WAIT_S = 0.5


def _claim_front(lock, front, back, workers, state):
    """The next image index from the front (``front`` advanced), or None when the ends have met.

    A worker killed while it held the lock would hold it for ever: when the lock stays taken for
    :data:`LOCK_WAIT_S` and no worker is alive, nobody can be changing the counters, so this process
    claims without it from then on (``state["lock_lost"]``; an image such a worker had claimed is
    detected here at the end).
    """
    locked = False
    while not locked and not state.get("lock_lost"):
        locked = lock.acquire(timeout=LOCK_WAIT_S)
        if not locked and not any(w.is_alive() for w in workers):
            state["lock_lost"] = True
    try:
        k = front.value
        if k >= back.value:
            return None
        front.value = k + 1
        return k
    finally:
        if locked:
            lock.release()


def _detect_parallel(paths: list[Path], names: list[str], detect_one, n_jobs: int, progress=None):
    """:func:`_detect_file` over ``paths`` in this process and ``n_jobs - 1`` worker processes.

    The workers are forked where that is safe (:func:`start_method`: this process has one thread),
    then they start in milliseconds with what this process has imported; else they are spawned,
    and a spawned worker's imports (numpy, OpenCV, the detector) cost ≈ 0.25 s of CPU, more on a
    loaded machine. Either way this process does not wait for them: the images are claimed one at a time
    from both ends under one shared lock, this process from the front, the workers from the back,
    until the ends meet. No core idles while the workers start, a slow image on one side does not
    stall the other, and with few images the workers may get none (they are then stopped, not
    waited for). An image a worker claimed but never delivered (the worker died) is detected here.

    Parameters
    ----------
    paths : list of Path
        The image files, in view order.
    names : list of str
        Their view names (for ``progress``).
    detect_one : callable
        ``gray_image -> detection``, picklable (spawned workers get it pickled).
    n_jobs : int
        Processes in all, this one included (≥ 2).
    progress : callable, optional
        ``progress(i, n, name)`` after each image, in the order they finish.

    Returns
    -------
    outcomes : list
        :func:`_detect_file`'s outcome per image, in the order of ``paths``.
    n_workers : int
        How many of them the workers detected.
    """
    n = len(paths)
    outcomes: list = [None] * n
    got = [False] * n
    n_done = n_workers = 0

    def finished(k, outcome, by_worker=False):
        nonlocal n_done, n_workers
        outcomes[k], got[k] = outcome, True
        n_done += 1
        n_workers += by_worker
        if progress is not None:
            progress(n_done, n, names[k])

    def drain(timeout=None):
        """Record the workers' outcomes that have arrived (waiting up to ``timeout`` s for one)."""
        try:
            while True:
                k, outcome = results.get(timeout=timeout) if timeout else results.get_nowait()
                timeout = None
                finished(k, outcome, by_worker=True)
        except queue.Empty:
            pass

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # one OpenCV thread here while the workers run beside it (and its pool's threads ended)
    workers: list = []
    results = None
    try:
        method = start_method()
        if method == "fork":
            # what the detectors load on their first image, loaded once here instead of in this
            # process and again in every worker: np.median's first call imports numpy.ma for its
            # NaN check (≈ 12 ms of CPU, most of the first image's extra cost; docs/benchmarks.md §7)
            importlib.import_module("numpy.ma")
        # a spawned worker imports the caller's main module (``python -m`` and console scripts are
        # fine; a script needs the usual ``if __name__ == "__main__"`` guard)
        ctx = multiprocessing.get_context(method)
        lock = ctx.Lock()
        front, back = ctx.RawValue("q", 0), ctx.RawValue("q", n)  # next image here; first image a worker took
        results = ctx.Queue()
        workers = [ctx.Process(target=_worker_loop, args=(paths, detect_one, lock, front, back, results),
                               daemon=True) for _ in range(n_jobs - 1)]
        for w in workers:
            w.start()
        logging.getLogger("sightline").info(f"detect: {n_jobs - 1} worker process(es) started by {method}")
        claim_state: dict = {}
        while True:
            k = _claim_front(lock, front, back, workers, claim_state)
            if k is None:
                break
            finished(k, _detect_file(paths[k], detect_one))
            drain()
        # the ends have met: the workers hold the images from ``back`` on (no more claims)
        while not all(got[back.value:]):
            drain(timeout=0.05)
            if not any(w.is_alive() for w in workers):
                drain()
                break
    finally:
        for w in workers:  # each has delivered what it claimed; one still starting has claimed nothing
            if w.is_alive():
                w.terminate()
        for w in workers:
            if w.pid is not None:
                w.join()
        if results is not None:
            results.close()
        cv2.setNumThreads(threads)
    for k in range(n):  # claimed by a worker that died before delivering it: detect it here
        if not got[k]:
            finished(k, _detect_file(paths[k], detect_one))
    return outcomes, n_workers


def resolve_jobs(jobs, n_images: int) -> int:
    """Worker count for ``n_images``: ``jobs`` (``None`` = core count), at most one per image.

    Parameters
    ----------
    jobs : int or None
        Requested number of processes.
    n_images : int
        How many images there are to detect.

    Returns
    -------
    int
        At least 1, and no more than ``n_images`` when there are any.

    Raises
    ------
    SightlineError
        ``jobs`` is not a positive whole number or None.
    """
    if jobs is None:
        jobs = os.cpu_count() or 1
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise SightlineError(f"jobs must be a positive whole number of processes, got {jobs!r}")
    return int(max(1, min(jobs, n_images)))


def detect_each(paths, target, detect_one, progress=None,
                not_found: str = "target not found in any of the {n_read} readable images",
                jobs: int | None = 1) -> Observations:
    """Run a one-image detector over image files, collecting views and named rejections.

    ``detect_one(gray_image)`` returns a detection with ``to_view(name)`` or raises
    :class:`TargetNotFoundError` / :class:`SightlineError` (that image is then rejected with the
    reason). The image size is the most common size among the images where the target was found;
    images of another size are rejected. ``not_found`` is the message when no image has the target
    (``{n_read}`` is filled in). With ``jobs`` > 1 (``None``: the core count) the images are
    detected in that many processes (``detect_one`` must then pickle: a module-level function or
    a ``functools.partial`` of one); the result is the same as serial.

    Parameters
    ----------
    paths : sequence of str or os.PathLike
        The image files, in view order.
    target : Target
        Stored as the observations' target.
    detect_one : callable
        ``gray_image -> detection`` as described above.
    progress : callable, optional
        Called as ``progress(i, n, name)`` after each image (in completion order when parallel).
    not_found : str
        Message of the error when the target is found nowhere.
    jobs : int or None, default 1
        Worker processes (see :func:`resolve_jobs`).

    Returns
    -------
    Observations
        One view per image where the target was found at the common size; the rest in ``rejected``.

    Raises
    ------
    ImageReadError
        No paths, or none of the images could be read.
    TargetNotFoundError
        Images were read but the target was found in none.
    SightlineError
        A bad ``jobs``.
    """
    if isinstance(paths, (str, bytes, os.PathLike)):  # one path, not its characters
        paths = [paths]
    if paths is None:
        raise ImageReadError("no images given")
    paths = [Path(os.fsdecode(p)) for p in paths]
    if not paths:
        raise ImageReadError("no images given")
    names = _names(paths)
    n_jobs = resolve_jobs(jobs, len(paths))
    outcomes: list = [None] * len(paths)
    if n_jobs == 1:
        for i, (p, name) in enumerate(zip(paths, names), start=1):
            outcomes[i - 1] = _detect_file(p, detect_one)
            if progress is not None:
                progress(i, len(paths), name)
    else:
        outcomes, _ = _detect_parallel(paths, names, detect_one, n_jobs, progress)
    results: list[tuple[str, object]] = []  # (name, detection or rejection reason)
    sizes: dict[str, tuple[int, int]] = {}
    n_read = 0
    for name, (r, size, was_read) in zip(names, outcomes):
        n_read += was_read
        results.append((name, r))
        if size is not None:
            sizes[name] = size

    if not sizes:
        if n_read == 0:
            raise ImageReadError(f"none of the {len(paths)} images could be read "
                                 f"(first: {results[0][0]}: {results[0][1]})")
        raise TargetNotFoundError(not_found.format(n_read=n_read))
    counts = Counter(sizes.values())
    top = max(counts.values())
    size = next(s for s in sizes.values() if counts[s] == top)
    views, rejected = [], []
    for name, r in results:
        if isinstance(r, str):
            rejected.append((name, r))
        elif sizes[name] != size:
            w, h = sizes[name]
            rejected.append((name, f"image size {w}x{h} differs from {size[0]}x{size[1]} of the other images"))
        else:
            views.append(r.to_view(name))
    return Observations(target, size, tuple(views), tuple(rejected))
