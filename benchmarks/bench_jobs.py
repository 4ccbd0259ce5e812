"""``--jobs 2`` vs ``--jobs 1`` on 40 real images (docs/benchmarks.md, "Real images", issue 12).

Image sets (copied into a temporary folder so that every view has its own file and name):

- ``small``: 40 of 640×480 JPEG, the 26 OpenCV stereo images (left and right, 9×6) and the first
  14 of them again;
- ``large``: 40 of 1280×1024 PNG, the five white-lit procam-graycode views
  (``capture_*/graycode_40.png``, 9×7) eight times each.

Ways of timing, each run ``--repeats`` times with jobs 1 and 2 alternating (so that a change of
the machine's load hits both), medians reported:

- ``api``: :func:`sightline.detect.detect_images` in this process (a fresh worker per call, its
  start included); the views of jobs 2 are checked equal to those of jobs 1. This process loads
  numpy and OpenCV with one OpenBLAS thread, as the ``detect`` verb does, so it has one thread when
  the workers start and they are forked (:func:`sightline.detect.each.start_method`);
- ``api-spawn``: the same with the workers spawned (``each.START_METHOD = "spawn"``: what a process
  with other threads gets);
- ``cli``: whole ``sightline detect ... --jobs N`` processes (``python -c`` running the
  ``sightline`` module as ``python -m sightline`` does, which also writes down the CPU time of the
  process's finished children, i.e. the worker).

Besides the wall time each run records the CPU time (user + system: this process's own and its
finished children's, ``resource.getrusage``) and the 1-minute load average when it started. On a
machine whose cores are busy with other work, jobs 2 cannot get two cores (with the kernel's
autogroup scheduling a session's processes share one session's part of the machine however many
they are, so the wall ratio tends to the CPU ratio); the CPU times show what it would take on an
idle one. ``serial part``: the CPU of the jobs-2 process outside its detection (``cli``: start-up,
imports, writing the file, exit; ``api``: none); ``cpu bound`` = jobs-1 CPU / (serial part + half
of the rest of jobs 2's CPU, this process's and the worker's, + half an image), the wall ratio two
free cores would give with the work split evenly (the two ends meet within an image).

Peak memory (the largest over the repeats): ``api``: this process's peak resident size over the
call (the peak reset before it) and the worker's (its ``VmHWM``, which the worker writes after each
image it sends: ``_peak.worker_loop_with_peak`` in place of ``each._worker_loop``); ``cli``: the
``sightline`` process's own ``VmHWM`` at exit and its worker's, the same way. A forked worker's
resident size counts the pages it still shares with the process it was forked from.

``cli`` also times, in each repeat, a ``sightline detect --jobs 1`` of the set's first image alone
(``1 image``: wall and CPU of the whole process): the serial part measured from outside, with one
image's detection in it.

``--before REV``: the ``cli`` runs also for the ``src`` tree of git revision ``REV`` (extracted with
``git archive`` into the temporary folder), alternating with this tree's in every repeat, reported on
a line of its own (``cli@REV``): before and after under the same load. The ``cli`` mode compiles
each tree's bytecode first (``compileall``), so that no run pays compiling a module whose cached
bytecode is missing or stale (with ``PYTHONDONTWRITEBYTECODE`` set nothing would write it). ``REV`` needs the hook the
``cli`` runs use (``sightline.cli.calibration.load_with_one_blas_thread``, 2026-12-17 on).

Run ``python benchmarks/bench_jobs.py [--sets small,large] [--modes api,api-spawn,cli] [--repeats 3]
[--before REV] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
SRC = Path(__file__).resolve().parents[1] / "src"
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _peak import WORKER_PEAK_DIR_ENV, install_worker_peak, peak_rss_mb, reset_peak, worker_peaks_mb  # noqa: E402


def _sets():
    stereo = sorted((DATA / "opencv-stereo-chessboard").glob("*.jpg"))
    procam = sorted((DATA / "procam-graycode").glob("capture_*/graycode_40.png"))
    return {"small": ((stereo + stereo)[:40], "checkerboard:9x6:30", "640x480 JPEG: the 26 stereo images + 14 again"),
            "large": (procam * 8, "checkerboard:9x7:75", "1280x1024 PNG: the 5 procam graycode_40 views x 8")}


def _copy(files, folder: Path) -> list[Path]:
    out = []
    for i, f in enumerate(files):
        dst = folder / f"img{i:02d}{f.suffix}"
        shutil.copyfile(f, dst)
        out.append(dst)
    return out


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run_api(paths, spec, jobs, start=None, peak_dir=None):
    from sightline.detect import detect_images, each
    from sightline.targets import parse_target

    target = parse_target(spec)
    load = os.getloadavg()[0]
    each.START_METHOD = start
    if peak_dir is not None:
        install_worker_peak(peak_dir)
    reset_peak()
    try:
        c0, k0, t0 = time.process_time(), _children_cpu(), time.perf_counter()
        obs = detect_images(paths, target, jobs=jobs)
        wall = time.perf_counter() - t0
    finally:
        each.START_METHOD = None
    peak = peak_rss_mb()
    workers = worker_peaks_mb(peak_dir) if peak_dir is not None else []
    return {"wall_s": wall, "cpu_self_s": time.process_time() - c0, "cpu_workers_s": _children_cpu() - k0,
            "cpu_serial_s": 0.0, "load": load, "peak_self_mb": peak,
            "peak_workers_mb": max(workers, default=0.0)}, obs


#: runs the ``sightline`` module as ``python -m sightline`` does, and writes to the file named first
#: the CPU time of its finished children (the detection worker) and this process's CPU time when the
#: detection (``detect_each``) starts and ends; ``detect_each`` is wrapped once the CLI has loaded
#: OpenCV (by hooking the CLI's loader, so that nothing is imported earlier than in a plain run);
#: also the process's peak resident size (VmHWM) at the end, and, through ``_peak`` (the folder
#: named second), the worker's
_CLI = """import json, resource, runpy, sys, time
out = sys.argv.pop(1)
bench_dir = sys.argv.pop(1)
sys.path.append(bench_dir)
sys.argv[0] = "sightline"
marks = {}
import sightline.cli.calibration as cal
load = cal.load_with_one_blas_thread
def load_and_mark(module="numpy"):
    loaded = load(module)
    if module != "cv2":
        return loaded
    import os
    import _peak
    _peak.install_worker_peak(os.environ[_peak.WORKER_PEAK_DIR_ENV])
    import sightline.detect.images as images
    inner = images.detect_each
    def detect_each(*args, **kwargs):
        marks["detect_start"] = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            marks["detect_end"] = time.process_time()
    images.detect_each = detect_each
    return loaded
cal.load_with_one_blas_thread = load_and_mark
try:
    runpy.run_module("sightline", run_name="__main__", alter_sys=True)
finally:
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    marks["workers"] = c.ru_utime + c.ru_stime
    import _peak
    marks["peak_mb"] = _peak.hwm_mb()
    with open(out, "w") as f:
        json.dump(marks, f)
"""


def _src_env(src: Path) -> dict:
    """This environment with ``src`` first on PYTHONPATH (the tree a ``sightline`` process runs)."""
    return dict(os.environ, PYTHONPATH=str(src) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _run_cli(paths, spec, jobs, out: Path, peak_dir: Path, src: Path = SRC):
    env = _src_env(src)
    env[WORKER_PEAK_DIR_ENV] = str(peak_dir)
    cpu_file = out.with_suffix(".cpu")
    cmd = [sys.executable, "-c", _CLI, str(cpu_file), str(HERE), "detect", *map(str, paths), "--target", spec, "-o", str(out),
           "--jobs", str(jobs)]
    load = os.getloadavg()[0]
    k0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - k0
    marks = json.loads(cpu_file.read_text())
    own = cpu - marks["workers"]
    detect = marks["detect_end"] - marks["detect_start"]
    workers = worker_peaks_mb(peak_dir)
    return {"wall_s": wall, "cpu_self_s": own, "cpu_workers_s": marks["workers"], "cpu_serial_s": own - detect,
            "load": load, "peak_self_mb": marks["peak_mb"], "peak_workers_mb": max(workers, default=0.0)}


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def _extract_src(rev: str, folder: Path) -> Path:
    """The ``src`` tree of git revision ``rev`` of this repository, extracted under ``folder``."""
    repo = HERE.parent
    folder.mkdir(parents=True, exist_ok=True)
    tar = subprocess.run(["git", "-C", str(repo), "archive", rev, "src"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=tar, check=True)
    return folder / "src"


def _summary(res: dict, n_images: int) -> dict:
    runs = res["runs"]
    med = {j: {k: _median([r[k] for r in runs[j]]) for k in runs[j][0]} for j in runs}
    res["median"] = med
    res["peak_mb"] = {j: {k: max(r[k] for r in runs[j]) for k in ("peak_self_mb", "peak_workers_mb")} for j in runs}
    res["wall_ratio"] = med[1]["wall_s"] / med[2]["wall_s"]
    cpu1 = med[1]["cpu_self_s"] + med[1]["cpu_workers_s"]
    detect2 = med[2]["cpu_self_s"] + med[2]["cpu_workers_s"] - med[2]["cpu_serial_s"]
    image = (cpu1 - med[1]["cpu_serial_s"]) / n_images      # one image's CPU, serial
    res["idle_wall_2_s"] = med[2]["cpu_serial_s"] + (detect2 + image) / 2
    res["cpu_bound_ratio"] = cpu1 / res["idle_wall_2_s"]
    # the cli mode's jobs-1 runs also time a 1-image process
    res["one_image"] = (med[1]["one_image_wall_s"], med[1]["one_image_cpu_s"]) if "one_image_wall_s" in med[1] else None
    return res


def bench(set_name: str, mode: str, repeats: int, before: str | None = None) -> list[dict]:
    """Time jobs 1 and 2 (alternating, ``repeats`` each) on one image set in one mode.

    Parameters
    ----------
    set_name : {"small", "large"}
        The image set (see the module docstring).
    mode : {"api", "api-spawn", "cli"}
        ``detect_images`` in this process (workers as :func:`sightline.detect.each.start_method`
        decides, or spawned), or whole ``sightline detect`` processes.
    repeats : int
        Runs per job count.
    before : str, optional
        With ``mode`` ``"cli"``: a git revision whose ``src`` tree is timed too, alternating.

    Returns
    -------
    list of dict
        Per tree (this one, then ``before``'s): the runs, the median wall and CPU times per job
        count, the wall ratio, the CPU-bound ratio and the 1-image process (``cli``).
    """
    files, spec, what = _sets()[set_name]
    trees = {"": SRC}
    runs = {"": {1: [], 2: []}}
    with tempfile.TemporaryDirectory() as tmp:
        paths = _copy(files, Path(tmp))
        peak_dir = Path(tmp) / "peaks"
        peak_dir.mkdir()
        if mode == "cli" and before:
            trees[before] = _extract_src(before, Path(tmp) / "before")
            runs[before] = {1: [], 2: []}
        if mode == "cli":   # bytecode for every tree: with PYTHONDONTWRITEBYTECODE set, a module without
            for src in trees.values():   # it would be compiled again in every process
                subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True,
                               stdout=subprocess.DEVNULL)
        if mode != "cli":
            _run_api(paths[:2], spec, 1)  # imports and first-call costs out of the timing
        for _ in range(repeats):
            if mode == "cli":
                for tree, src in trees.items():
                    _bench_cli_once(paths, spec, Path(tmp), peak_dir, src, runs[tree])
                continue
            for jobs in (1, 2):
                r, obs = _run_api(paths, spec, jobs, "spawn" if mode == "api-spawn" else None, peak_dir)
                if jobs == 1:
                    ref = obs
                else:  # the same views as serial
                    assert [v.name for v in obs.views] == [v.name for v in ref.views]
                    assert all((a.pixels == b.pixels).all() for a, b in zip(obs.views, ref.views))
                    assert obs.rejected == ref.rejected
                runs[""][jobs].append(r)
    return [_summary({"set": set_name, "images": what, "mode": mode if not tree else f"{mode}@{tree}",
                      "runs": runs[tree]}, len(files)) for tree in trees]


def _bench_cli_once(paths, spec, tmp: Path, peak_dir: Path, src: Path, runs: dict) -> None:
    """One repeat of the ``cli`` mode for the tree ``src``: jobs 1, jobs 2 (their observations files
    checked equal but for the provenance), then the 1-image process (its figures added to jobs 1's run)."""
    outs = {}
    for jobs in (1, 2):
        outs[jobs] = tmp / f"obs{jobs}.json"
        runs[jobs].append(_run_cli(paths, spec, jobs, outs[jobs], peak_dir, src))
    a, b = (json.loads(outs[j].read_text()) for j in (1, 2))
    a.pop("provenance", None)
    b.pop("provenance", None)
    assert a == b, "--jobs 2 wrote other observations than --jobs 1"
    k0, t0 = _children_cpu(), time.perf_counter()
    env = _src_env(src)
    subprocess.run([sys.executable, "-m", "sightline", "detect", str(paths[0]), "--target", spec, "-o",
                    str(tmp / "one.json"), "--jobs", "1"], env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    runs[1][-1]["one_image_wall_s"] = time.perf_counter() - t0
    runs[1][-1]["one_image_cpu_s"] = _children_cpu() - k0


def _load_libraries():
    """numpy and OpenCV loaded here with one OpenBLAS thread each, as ``sightline detect`` loads them
    (the variable is set for the imports only: the ``cli`` runs get the environment as it was)."""
    set_here = not any(v in os.environ for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"))
    if set_here:
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        for name in ("numpy", "cv2"):
            importlib.import_module(name)
    finally:
        if set_here:
            del os.environ["OPENBLAS_NUM_THREADS"]


def _line(set_name: str, r: dict) -> str:
    """One result as the line the script prints."""
    med, pk = r["median"], r["peak_mb"]
    loads = [x["load"] for j in (1, 2) for x in r["runs"][j]]
    line = (f"{set_name:5s} {r['mode']}: jobs1 {med[1]['wall_s']:.2f} s, jobs2 {med[2]['wall_s']:.2f} s, "
            f"ratio {r['wall_ratio']:.2f}; load {min(loads):.1f}-{max(loads):.1f}")
    line += (f"; CPU jobs1 {med[1]['cpu_self_s'] + med[1]['cpu_workers_s']:.2f} s, jobs2 "
             f"{med[2]['cpu_self_s']:.2f} + worker {med[2]['cpu_workers_s']:.2f} s (serial part "
             f"{med[2]['cpu_serial_s']:.2f} s), cpu bound {r['cpu_bound_ratio']:.2f}")
    line += (f"; peak RSS jobs1 {pk[1]['peak_self_mb']:.0f} MB, jobs2 {pk[2]['peak_self_mb']:.0f} + worker "
             f"{pk[2]['peak_workers_mb']:.0f} MB")
    if r["one_image"] is not None:
        line += f"; 1 image: {r['one_image'][0]:.3f} s wall, {r['one_image'][1]:.3f} s CPU"
    return line


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="small,large")
    ap.add_argument("--modes", default="api,api-spawn,cli")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--before", default=None, help="git revision whose src tree the cli mode also times")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    _load_libraries()
    out = []
    for s in args.sets.split(","):
        for mode in args.modes.split(","):
            for r in bench(s, mode, args.repeats, args.before):
                out.append(r)
                print(_line(s, r), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
