"""The peak resident size of this process, for the benchmark tables (stdlib only)."""

from __future__ import annotations

import os


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, MB (``VmHWM``; ``ru_maxrss`` where /proc is absent).

    Returns
    -------
    float
        Megabytes (10^6 bytes).
    """
    peak = hwm_mb()
    if peak is not None:
        return peak
    import resource
    import sys

    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1e6 if sys.platform == "darwin" else r * 1024 / 1e6


def reset_peak() -> bool:
    """Reset this process's peak resident size to the current one, so that :func:`peak_rss_mb` measures
    from here (Linux: ``/proc/self/clear_refs``).

    Returns
    -------
    bool
        False where the peak cannot be reset (then :func:`peak_rss_mb` keeps the whole run's peak).
    """
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def hwm_mb(status_path: str = "/proc/self/status") -> float | None:
    """``VmHWM`` of a process, MB, read from its ``/proc/PID/status``; None where it cannot be read.

    Parameters
    ----------
    status_path : str
        The status file (``/proc/self/status`` for this process).

    Returns
    -------
    float or None
        Megabytes (10^6 bytes), or None (no /proc, or the process has gone).
    """
    try:
        with open(status_path) as f:
            for line in f:
                if line.startswith("VmHWM"):
                    return int(line.split()[1]) * 1024 / 1e6
    except OSError:
        pass
    return None


def child_peak_mb(cmd, env=None) -> float | None:
    """Peak resident size of one more (untimed) run of ``cmd`` as a whole process, MB.

    Runs it under ``/usr/bin/time -f %M``: GNU time forks the command from its own small process and
    reads the child's ``ru_maxrss`` with ``wait4``. Reading ``ru_maxrss`` of a child of *this*
    process would not do: Python starts children with vfork, and Linux carries the parent's peak
    into the child's ``ru_maxrss`` at ``exec`` (a ``python -c pass`` started by a 300 MB process
    reads 311 MB that way, 8 MB under ``time``).

    Parameters
    ----------
    cmd : list of str
        The command line.
    env : dict, optional
        Its environment (this process's by default).

    Returns
    -------
    float or None
        Megabytes (10^6 bytes); None where ``/usr/bin/time`` is absent or the command failed.
    """
    import subprocess
    import tempfile

    if not os.path.exists("/usr/bin/time"):
        return None
    fd, path = tempfile.mkstemp(prefix="peak-")
    os.close(fd)
    try:
        r = subprocess.run(["/usr/bin/time", "-o", path, "-f", "%M", *cmd], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if r.returncode != 0:
            return None
        with open(path) as f:
            return int(f.read().split()[-1]) * 1024 / 1e6
    except (OSError, ValueError, IndexError):
        return None
    finally:
        os.unlink(path)


#: folder where :func:`worker_loop_with_peak` leaves each detection worker's ``VmHWM`` (set by the benchmark)
WORKER_PEAK_DIR_ENV = "SIGHTLINE_BENCH_WORKER_PEAK_DIR"


class _PeakQueue:
    """A worker's results queue that writes the worker's ``VmHWM`` to a file after every result sent."""

    def __init__(self, queue, path):
        self._queue, self._path = queue, path

    def put(self, item):
        self._queue.put(item)
        peak = hwm_mb()
        if peak is not None:                  # written whole, then renamed: the parent reads the
            tmp = self._path + ".tmp"           # last figure even if it stops this worker mid-write
            with open(tmp, "w") as f:
                f.write(str(peak))
            os.replace(tmp, self._path)


def worker_loop_with_peak(paths, detect_one, lock, front, back, results):
    """``sightline.detect.each._worker_loop`` that also records the worker's peak resident size.

    The benchmark puts it in place of ``each._worker_loop`` (it is importable by name, so a spawned
    worker finds it too); after each image sent the worker writes its ``VmHWM`` (MB) to
    ``$SIGHTLINE_BENCH_WORKER_PEAK_DIR/worker-PID`` (after every image, not at the end, because the
    parent may terminate a worker that has delivered everything before it returns).

    Parameters
    ----------
    paths, detect_one, lock, front, back, results
        As ``_worker_loop`` takes them.

    Returns
    -------
    None
    """

    from sightline.detect import each

    path = os.path.join(os.environ[WORKER_PEAK_DIR_ENV], f"worker-{os.getpid()}")
    loop = getattr(each, "_ORIGINAL_WORKER_LOOP", each._worker_loop)  # a spawned worker's module is unpatched
    return loop(paths, detect_one, lock, front, back, _PeakQueue(results, path))


def install_worker_peak(folder) -> None:
    """Make the detection workers started from here on record their peak (:func:`worker_loop_with_peak`).

    Parameters
    ----------
    folder : str or path
        Where the workers write it (``$SIGHTLINE_BENCH_WORKER_PEAK_DIR`` is set to it, so that spawned
        workers see it too).

    Returns
    -------
    None
    """

    from sightline.detect import each

    os.environ[WORKER_PEAK_DIR_ENV] = str(folder)
    if not hasattr(each, "_ORIGINAL_WORKER_LOOP"):
        each._ORIGINAL_WORKER_LOOP = each._worker_loop
        each._worker_loop = worker_loop_with_peak


def worker_peaks_mb(folder) -> list[float]:
    """The peaks (MB) the workers left in ``folder``, and the files removed (one figure per worker).

    Parameters
    ----------
    folder : str or path
        As given to :func:`install_worker_peak`.

    Returns
    -------
    list of float
        One per worker that sent at least one image.
    """

    out = []
    for name in sorted(os.listdir(folder)):
        if name.startswith("worker-") and not name.endswith(".tmp"):
            p = os.path.join(folder, name)
            with open(p) as f:
                out.append(float(f.read()))
            os.unlink(p)
    return out
