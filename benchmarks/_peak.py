"""The peak resident size of this process, for the benchmark tables (stdlib only)."""

from __future__ import annotations


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, MB (``VmHWM``; ``ru_maxrss`` where /proc is absent).

    Returns
    -------
    float
        Megabytes (10^6 bytes).
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM"):
                    return int(line.split()[1]) * 1024 / 1e6
    except OSError:
        pass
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
