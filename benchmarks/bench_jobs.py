"""``--jobs 2`` vs ``--jobs 1`` on 40 real images (docs/benchmarks.md, "Real images", issue 12).

Image sets (copied into a temporary folder so that every view has its own file and name):

- ``small``: 40 of 640×480 JPEG, the 26 OpenCV stereo images (left and right, 9×6) and the first
  14 of them again;
- ``large``: 40 of 1280×1024 PNG, the five white-lit procam-graycode views
  (``capture_*/graycode_40.png``, 9×7) eight times each.

Two ways of timing, each run ``--repeats`` times with jobs 1 and 2 alternating (so that a change of
the machine's load hits both), medians reported:

- ``api``: :func:`sightline.detect.detect_images` in this process (a fresh worker pool per call, its
  start-up included); the views of jobs 2 are checked equal to those of jobs 1;
- ``cli``: whole ``python -m sightline detect ... --jobs N`` processes.

Besides the wall time each run records the CPU time (this process's own and its finished children's,
``resource.getrusage``) and the 1-minute load average when it started. On a machine whose cores are
busy with other work, jobs 2 cannot get two cores; the CPU times show what it would take on an idle
one: for ``api`` the busier of the two processes (this one and the worker) is reported, and
``cpu bound`` = jobs-1 CPU / that busier process's CPU is the speed-up two free cores would give.

Run ``python benchmarks/bench_jobs.py [--sets small,large] [--modes api,cli] [--repeats 3] [--json OUT]``.
"""

from __future__ import annotations

import argparse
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


def _run_api(paths, spec, jobs):
    from sightline.detect import detect_images
    from sightline.targets import parse_target

    target = parse_target(spec)
    load = os.getloadavg()[0]
    c0, k0, t0 = time.process_time(), _children_cpu(), time.perf_counter()
    obs = detect_images(paths, target, jobs=jobs)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "cpu_self_s": time.process_time() - c0, "cpu_workers_s": _children_cpu() - k0,
            "load": load}, obs


def _run_cli(paths, spec, jobs, out: Path):
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "sightline", "detect", *map(str, paths), "--target", spec, "-o", str(out),
           "--jobs", str(jobs)]
    load = os.getloadavg()[0]
    k0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": _children_cpu() - k0, "load": load}


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def bench(set_name: str, mode: str, repeats: int) -> dict:
    """Time jobs 1 and 2 (alternating, ``repeats`` each) on one image set in one mode.

    Parameters
    ----------
    set_name : {"small", "large"}
        The image set (see the module docstring).
    mode : {"api", "cli"}
        ``detect_images`` in this process, or whole ``sightline detect`` processes.
    repeats : int
        Runs per job count.

    Returns
    -------
    dict
        The runs, the median wall and CPU times per job count, the wall ratio and (``api``) the
        CPU-bound ratio.
    """
    files, spec, what = _sets()[set_name]
    runs = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        paths = _copy(files, Path(tmp))
        if mode == "api":
            _run_api(paths[:2], spec, 1)  # imports and first-call costs out of the timing
        for _ in range(repeats):
            for jobs in (1, 2):
                if mode == "api":
                    r, obs = _run_api(paths, spec, jobs)
                    if jobs == 1:
                        ref = obs
                    else:  # the same views as serial
                        assert [v.name for v in obs.views] == [v.name for v in ref.views]
                        assert all((a.pixels == b.pixels).all() for a, b in zip(obs.views, ref.views))
                        assert obs.rejected == ref.rejected
                else:
                    r = _run_cli(paths, spec, jobs, Path(tmp) / "obs.json")
                runs[jobs].append(r)
    res = {"set": set_name, "images": what, "mode": mode, "runs": runs}
    med = {j: {k: _median([r[k] for r in runs[j]]) for k in runs[j][0]} for j in runs}
    res["median"] = med
    res["wall_ratio"] = med[1]["wall_s"] / med[2]["wall_s"]
    if mode == "api":
        busier = max(med[2]["cpu_self_s"], med[2]["cpu_workers_s"])
        res["cpu_bound_ratio"] = (med[1]["cpu_self_s"] + med[1]["cpu_workers_s"]) / busier
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="small,large")
    ap.add_argument("--modes", default="api,cli")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out = []
    for s in args.sets.split(","):
        for m in args.modes.split(","):
            r = bench(s, m, args.repeats)
            out.append(r)
            med = r["median"]
            line = (f"{s:5s} {m}: jobs1 {med[1]['wall_s']:.2f} s, jobs2 {med[2]['wall_s']:.2f} s, "
                    f"ratio {r['wall_ratio']:.2f}; load {min(x['load'] for j in (1, 2) for x in r['runs'][j]):.1f}"
                    f"-{max(x['load'] for j in (1, 2) for x in r['runs'][j]):.1f}")
            if m == "api":
                line += (f"; CPU jobs1 {med[1]['cpu_self_s'] + med[1]['cpu_workers_s']:.2f} s, jobs2 this "
                         f"{med[2]['cpu_self_s']:.2f} + worker {med[2]['cpu_workers_s']:.2f} s, "
                         f"cpu bound {r['cpu_bound_ratio']:.2f}")
            else:
                line += f"; CPU jobs1 {med[1]['cpu_s']:.2f} s, jobs2 {med[2]['cpu_s']:.2f} s"
            print(line, flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
